//! `dare`: the stabilizing Riccati solution at n = 3, 10, 50.
//!
//! `ce/*`: the certainty-equivalent equation of identified models whose `A^ - K^ C^` is
//! unstable (`Q = K^ R^ K^'`, `S = K^ R^`, singular in `Q`): what `design_ce` solves.
//! `noise/*`: the conversion of a true noise-form system to innovations form (method.md
//! section 1): `noise2x3` (n = 3, with a cross term), `sys10`, `sys50`.
//! `ordered/jordan3`: the CE equation with `A - K C` a 3 x 3 Jordan block at `1 + 1e-6`,
//! which the fast path cannot take and the ordered Schur route solves (issue 12).

mod common;

use std::hint::black_box;

use criterion::{BenchmarkId, Criterion};
use faer::mat;
use kfsc_core::riccati::dare;

fn bench(c: &mut Criterion) {
    let mut group = c.benchmark_group("dare");
    for (name, n) in [("n3_riccati", 3), ("n10", 10), ("n50", 50)] {
        let case = common::case(name);
        let model = &case.id.model;
        let (q, s) = common::ce_riccati_data(model);
        group.bench_function(BenchmarkId::new("ce", n), |b| {
            b.iter(|| dare(black_box(model.a()), model.c(), q.as_ref(), model.r(), Some(s.as_ref())).unwrap())
        });
    }
    for (n, system) in [(3, common::noise2x3()), (10, common::data_system("sys10")), (50, common::data_system("sys50"))]
    {
        group.bench_function(BenchmarkId::new("noise", n), |b| {
            b.iter(|| dare(black_box(system.a()), system.c(), system.q(), system.r(), Some(system.s())).unwrap())
        });
    }
    let l = 1.0 + 1e-6;
    let c = mat![[1.0, 0.5, 0.25]];
    let k = mat![[0.5], [0.0], [0.0]];
    let a = mat![[l, 1.0, 0.0], [0.0, l, 1.0], [0.0, 0.0, l]] + &k * &c;
    let r = mat![[2.0]];
    let (q, s) = (&k * &r * k.transpose(), &k * &r);
    group.bench_function(BenchmarkId::new("ordered", "jordan3"), |b| {
        b.iter(|| dare(black_box(a.as_ref()), c.as_ref(), q.as_ref(), r.as_ref(), Some(s.as_ref())).unwrap())
    });
    group.finish();
}

fn main() {
    let mut criterion = common::config();
    bench(&mut criterion);
    criterion.final_summary();
}
