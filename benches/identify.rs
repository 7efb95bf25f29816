//! `identify`: Algorithm 1 for T = 1e4, 1e5, 1e6 samples, with one output (the paper's
//! system, p = f = 10) and two outputs (`noise2x3`, p = f = 10), order 3.
//!
//! `identify_pem`: one fit of the covariance route, then the prediction-error refinement
//! (`refine = pem`; the default `auto` does the same from 100 counted output values per
//! parameter) as the accuracy benchmark (`benches/accuracy/compare.py`) runs it: true order,
//! p = f = 5, T = 500, 2000, 10000, on the paper's system and on `noise2x4` (2 outputs,
//! 4 states). `identify_cov` is the same without the refinement, so the difference is the
//! PEM's cost.
//!
//! `identify_inputs`: identification with a measured input (PO-MOESP, `B, D` by least
//! squares, the covariance route) on the paper's system with `B = [1, 0.5, 0.2]'`, `D = 0.3`
//! and a white unit input, p = f = 10, T = 1e4, 1e5, 1e6: `m1_mu1_p10` without refinement,
//! `m1_mu1_p10_pem` with the prediction-error refinement over `A, C, K, B, D` (with inputs
//! the default `auto` always refines).

mod common;

use std::hint::black_box;

use criterion::{BenchmarkId, Criterion, Throughput};
use faer::mat;
use kfsc_core::identify::{identify_with_inputs, InputOptions, NoiseRoute, Refine};
use kfsc_core::simulate::{input_seed, simulate_with_inputs, white_input};
use kfsc_core::{identify, IdentifyOptions, NoiseModel, Order, SystemModel};

fn bench(c: &mut Criterion) {
    let systems =
        [("m1_p10", SystemModel::Innovations(common::paper())), ("m2_p10", SystemModel::Noise(common::noise2x3()))];
    let opts = common::options(3, 10);
    let mut group = c.benchmark_group("identify");
    for (name, system) in &systems {
        for samples in [10_000usize, 100_000, 1_000_000] {
            let y = common::outputs(system, samples, 1);
            group.throughput(Throughput::Bytes((samples * y.ncols() * 8) as u64));
            group.bench_with_input(BenchmarkId::new(*name, samples), &y, |b, y| {
                b.iter(|| identify(&[black_box(y.as_ref())], &opts).unwrap())
            });
        }
    }
    group.finish();
}

/// `noise2x4` of `benches/accuracy/compare.py`.
fn noise2x4() -> NoiseModel {
    NoiseModel::new(
        mat![[0.9, 0.3, 0.0, 0.0], [-0.3, 0.9, 0.0, 0.0], [0.0, 0.0, 0.6, 0.0], [0.0, 0.0, 0.0, -0.7]],
        mat![[1.0, 0.0, 1.0, 0.5], [0.0, 1.0, 0.5, 1.0]],
        mat![[0.2, 0.0, 0.0, 0.0], [0.0, 0.2, 0.0, 0.0], [0.0, 0.0, 0.5, 0.0], [0.0, 0.0, 0.0, 0.3]],
        mat![[0.5, 0.1], [0.1, 0.8]],
        None,
    )
    .expect("noise2x4 is valid")
}

fn bench_pem(c: &mut Criterion) {
    let systems =
        [("paper", SystemModel::Innovations(common::paper()), 3), ("noise2x4", SystemModel::Noise(noise2x4()), 4)];
    for (group_name, refine) in [("identify_pem", Refine::Pem), ("identify_cov", Refine::None)] {
        let mut group = c.benchmark_group(group_name);
        for (name, system, order) in &systems {
            let opts =
                IdentifyOptions { past: 5, future: 5, refine, ..IdentifyOptions::with_order(Order::Fixed(*order)) };
            for samples in [500usize, 2000, 10_000] {
                let y = common::outputs(system, samples, 1);
                group.bench_with_input(BenchmarkId::new(*name, samples), &y, |b, y| {
                    b.iter(|| identify(&[black_box(y.as_ref())], &opts).unwrap())
                });
            }
        }
        group.finish();
    }
}

fn bench_inputs(c: &mut Criterion) {
    let truth = common::paper().with_inputs(mat![[1.0], [0.5], [0.2]], mat![[0.3]]).expect("valid B, D");
    let system = SystemModel::Innovations(truth);
    let opts = IdentifyOptions { refine: Refine::None, noise: NoiseRoute::Covariance, ..common::options(3, 10) };
    let mut group = c.benchmark_group("identify_inputs");
    for samples in [10_000usize, 100_000, 1_000_000] {
        let u = white_input(mat![[1.0]].as_ref(), samples, input_seed(1)).expect("white input");
        let y = simulate_with_inputs(&system, u.as_ref(), 1, false).expect("simulation").outputs;
        group.throughput(Throughput::Bytes((samples * 2 * 8) as u64));
        let data = (y, u);
        group.bench_with_input(BenchmarkId::new("m1_mu1_p10", samples), &data, |b, (y, u)| {
            b.iter(|| {
                identify_with_inputs(&[black_box(y.as_ref())], &[u.as_ref()], &opts, &InputOptions::default()).unwrap()
            })
        });
        let pem = IdentifyOptions { refine: Refine::Pem, ..opts };
        group.bench_with_input(BenchmarkId::new("m1_mu1_p10_pem", samples), &data, |b, (y, u)| {
            b.iter(|| {
                identify_with_inputs(&[black_box(y.as_ref())], &[u.as_ref()], &pem, &InputOptions::default()).unwrap()
            })
        });
    }
    group.finish();
}

fn main() {
    let mut criterion = common::config();
    bench(&mut criterion);
    bench_pem(&mut criterion);
    bench_inputs(&mut criterion);
    criterion.final_summary();
}
