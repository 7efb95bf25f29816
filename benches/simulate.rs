//! `simulate`: the paper's system for T = 1e4 and 1e6 outputs.

mod common;

use std::hint::black_box;

use criterion::{BenchmarkId, Criterion, Throughput};
use kfsc_core::simulate::simulate_innovations;

fn bench(c: &mut Criterion) {
    let truth = common::paper();
    let mut group = c.benchmark_group("simulate");
    for samples in [10_000usize, 1_000_000] {
        group.throughput(Throughput::Elements(samples as u64));
        group.bench_with_input(BenchmarkId::new("paper", samples), &samples, |b, &t| {
            b.iter(|| simulate_innovations(black_box(&truth), t, 7, false).unwrap())
        });
    }
    group.finish();
}

fn main() {
    let mut criterion = common::config();
    bench(&mut criterion);
    criterion.final_summary();
}
