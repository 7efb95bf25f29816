//! `sls`: the robust filter of problem (7), at `C = 10`.
//!
//! `design/*`: `design_robust` with the default relax policy (`C_min`, then the multiplier
//! search): what a trial runs, on identified models (`benches/common`). `solve/*`: one solve at
//! the bound (`solve_sls`), what the Python formulations of `benches/peers/compare.py` solve.
//! `design/n50_m10_T*`: a fixed synthetic model with n = 50 states, m = 10 outputs and
//! `rho(A^) = 1.2` (an identified model can be unstable), at horizons 30, 120 and 240: the
//! growth in `T_h` (linear for the Riccati recursion).

mod common;

use std::hint::black_box;

use criterion::{BenchmarkId, Criterion};
use faer::Mat;
use kfsc_core::linalg::spectral_radius;
use kfsc_core::sls::{design_robust, solve_sls, RobustOptions};

/// A deterministic n x m model: pseudo-random entries in (-1, 1) (the fractional part of a
/// scaled sine, a common hash; a plain sine of i and j would give rank-2 matrices), `A`
/// scaled to `rho(A) = rho`.
fn synthetic(n: usize, m: usize, rho: f64) -> (Mat<f64>, Mat<f64>, Mat<f64>) {
    let entry = |i: usize, j: usize, s: f64| ((i as f64 * 12.9898 + j as f64 * 78.233 + s).sin() * 43758.5453).fract();
    let a = Mat::from_fn(n, n, |i, j| entry(i, j, 0.1));
    let scale = rho / spectral_radius(a.as_ref()).expect("eigenvalues");
    let a = a * faer::Scale(scale);
    let c = Mat::from_fn(m, n, |i, j| entry(i, j, 0.5));
    let k = Mat::from_fn(n, m, |i, j| 0.1 * entry(i, j, 0.9));
    (a, c, k)
}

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
    let (a, cm, k) = synthetic(50, 10, 1.2);
    for horizon in [30, 120, 240] {
        let opts = RobustOptions { horizon, ..RobustOptions::default() };
        let id = format!("n50_m10_T{horizon}");
        group.bench_function(BenchmarkId::new("design", &id), |b| {
            b.iter(|| design_robust(black_box(a.as_ref()), cm.as_ref(), k.as_ref(), &opts).unwrap())
        });
    }
    group.finish();
}

fn main() {
    let mut criterion = common::config();
    bench(&mut criterion);
    criterion.final_summary();
}
