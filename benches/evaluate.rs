//! `evaluate`: the exact J of the CE filter (one Lyapunov solve of the joint state) and
//! of the robust FIR filter (closed form, T_h = 30), on identified models.

mod common;

use std::hint::black_box;

use criterion::{BenchmarkId, Criterion};
use kfsc_core::evaluate::{alignment_from_observability, evaluate};
use kfsc_core::filter::{design_ce, design_robust};
use kfsc_core::sls::RobustOptions;
use kfsc_core::Predictor;

fn bench(c: &mut Criterion) {
    let mut group = c.benchmark_group("evaluate");
    for name in ["n3", "n3_riccati", "n10"] {
        let case = common::case(name);
        let s = alignment_from_observability(&case.truth, case.id.observability.as_ref()).unwrap();
        let ce = Predictor::Static(design_ce(&case.id.model).unwrap().predictor);
        let fir = design_robust(&case.id.model, &RobustOptions::default()).unwrap().predictor;
        group.bench_function(BenchmarkId::new("ce", name), |b| {
            b.iter(|| evaluate(black_box(&case.truth), &ce, s.as_ref()).unwrap())
        });
        group.bench_function(BenchmarkId::new("fir", name), |b| {
            b.iter(|| evaluate(black_box(&case.truth), &fir, s.as_ref()).unwrap())
        });
        group.bench_function(BenchmarkId::new("alignment", name), |b| {
            b.iter(|| alignment_from_observability(black_box(&case.truth), case.id.observability.as_ref()).unwrap())
        });
    }
    group.finish();
}

fn main() {
    let mut criterion = common::config();
    bench(&mut criterion);
    criterion.final_summary();
}
