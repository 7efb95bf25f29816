//! `identify`: Algorithm 1 for T = 1e4, 1e5, 1e6 samples, with one output (the paper's
//! system, p = f = 10) and two outputs (`noise2x3`, p = f = 10), order 3.

mod common;

use std::hint::black_box;

use criterion::{BenchmarkId, Criterion, Throughput};
use kfsc_core::{identify, SystemModel};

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

fn main() {
    let mut criterion = common::config();
    bench(&mut criterion);
    criterion.final_summary();
}
