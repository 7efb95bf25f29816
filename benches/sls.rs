//! `sls`: the robust filter of problem (7) on identified models, at `C = 10`.
//!
//! `design/*`: `design_robust` with the default relax policy (`C_min`, then the SOCP):
//! what a trial runs. `solve/*`: one SOCP at the bound (`solve_sls`), what the Python
//! formulations of `benches/peers/compare.py` solve.

mod common;

use std::hint::black_box;

use criterion::{BenchmarkId, Criterion};
use kfsc_core::sls::{design_robust, solve_sls, RobustOptions};

fn bench(c: &mut Criterion) {
    let mut group = c.benchmark_group("sls");
    for (name, horizon) in [("n3", 30), ("n3", 100), ("n3_riccati", 30), ("n10", 30)] {
        let case = common::case(name);
        let model = &case.id.model;
        let opts = RobustOptions { horizon, ..RobustOptions::default() };
        let id = format!("{name}_T{horizon}");
        group.bench_function(BenchmarkId::new("design", &id), |b| {
            b.iter(|| design_robust(black_box(model.a()), model.c(), model.k(), &opts).unwrap())
        });
        if name == "n3" && horizon == 30 {
            group.bench_function(BenchmarkId::new("solve", &id), |b| {
                b.iter(|| solve_sls(black_box(model.a()), model.c(), model.k(), 10.0, horizon).unwrap())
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
