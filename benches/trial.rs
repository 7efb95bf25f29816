//! `trial`: one whole Monte Carlo trial of the paper's experiment (simulate, identify,
//! design CE and robust, evaluate both) at T = 5000, p = f = 5, robust defaults.

mod common;

use std::hint::black_box;

use criterion::{BenchmarkId, Criterion};
use kfsc_core::experiment::{run_trial, TrialSettings};
use kfsc_core::sls::RobustOptions;
use kfsc_core::SystemModel;

fn bench(c: &mut Criterion) {
    let truth = common::paper();
    let system = SystemModel::Innovations(truth.clone());
    let settings = TrialSettings {
        identification: common::options(3, 5),
        inputs: kfsc_core::identify::InputOptions::default(),
        robust: RobustOptions::default(),
        auto_regularization: false,
        constants: None,
    };
    let mut group = c.benchmark_group("trial");
    let samples = 5000;
    // A different trial index each iteration, as in the experiment (some need the Riccati
    // equation or a relaxed bound); the cycle of 64 keeps runs comparable.
    let mut trial = 0usize;
    group.bench_function(BenchmarkId::new("paper", samples), |b| {
        b.iter(|| {
            trial = (trial + 1) % 64;
            let row = run_trial(black_box(&system), &truth, &settings, samples, trial, 2020);
            assert!(row.failure.is_none(), "{:?}", row.failure);
            row
        })
    });
    group.finish();
}

fn main() {
    let mut criterion = common::config();
    bench(&mut criterion);
    criterion.final_summary();
}
