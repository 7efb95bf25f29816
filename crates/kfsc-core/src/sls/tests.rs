//! Unit tests of problem (7): defining identities, the policies, and independent references
//! (a dense per-row KKT solve with bisection; the explicit formulation solved by Clarabel,
//! which is also the production `SlsSolver::Clarabel`).

use super::*;
use crate::linalg::{observability_matrix, solve_left, spectral_radius};

fn mat(rows: &[&[f64]]) -> Mat<f64> {
    Mat::from_fn(rows.len(), rows[0].len(), |i, j| rows[i][j])
}

/// The paper's true system (Sec. 6) in innovations form.
fn paper() -> (Mat<f64>, Mat<f64>, Mat<f64>) {
    (
        mat(&[&[0.8, 1.0, 0.0], &[0.0, 0.9, 1.0], &[0.0, 0.0, 0.9]]),
        mat(&[&[1.0, 0.0, 0.0]]),
        mat(&[&[1.5320], &[0.9401], &[0.1923]]),
    )
}

/// Responses of the static gain `L`, truncated: `Phi_w,t = (A - L C)^{t-1}`,
/// `Phi_v,t = -(A - L C)^{t-1} L`.
fn static_gain_responses(a: &Mat<f64>, c: &Mat<f64>, l: &Mat<f64>, horizon: usize) -> FirResponses {
    let closed = a - l * c;
    let mut phi_w = vec![Mat::identity(a.nrows(), a.nrows())];
    for t in 1..horizon {
        let next = &phi_w[t - 1] * &closed;
        phi_w.push(next);
    }
    let phi_v = phi_w.iter().map(|w| -(w * l)).collect();
    FirResponses { phi_w, phi_v }
}

/// Largest residuals of `Phi_w,1 = I` with the recursion, and of the terminal constraint.
fn equality_residuals(r: &FirResponses, a: &Mat<f64>, c: &Mat<f64>) -> (f64, f64) {
    let n = a.nrows();
    let mut recursion = (&r.phi_w[0] - Mat::<f64>::identity(n, n)).norm_l2();
    for t in 1..r.phi_w.len() {
        recursion = recursion.max((&r.phi_w[t] - (&r.phi_w[t - 1] * a + &r.phi_v[t - 1] * c)).norm_l2());
    }
    let last = r.phi_w.len() - 1;
    (recursion, (&r.phi_w[last] * a + &r.phi_v[last] * c).norm_l2())
}

/// `||[X_w X_v] - [Y_w Y_v]||_H2`.
fn distance(x: &FirResponses, y: &FirResponses) -> f64 {
    let d = x.phi_w.iter().zip(&y.phi_w).chain(x.phi_v.iter().zip(&y.phi_v));
    d.map(|(p, q)| (p - q).squared_norm_l2()).sum::<f64>().sqrt()
}

/// The deadbeat observer gain by Ackermann's formula, `L = A^n O_n^{-1} e_n` (one output):
/// `(A - L C)^n = 0`, so its responses meet the FIR constraint for every `T >= n`.
fn deadbeat_gain(a: &Mat<f64>, c: &Mat<f64>) -> Mat<f64> {
    let n = a.nrows();
    let o = observability_matrix(a.as_ref(), c.as_ref(), n);
    let e_n = Mat::from_fn(n, 1, |i, _| if i == n - 1 { 1.0 } else { 0.0 });
    let mut a_n = Mat::<f64>::identity(n, n);
    for _ in 0..n {
        a_n = &a_n * a;
    }
    &a_n * solve_left(o.as_ref(), e_n.as_ref())
}

fn assert_solution_identities(sol: &SlsSolution, a: &Mat<f64>, c: &Mat<f64>, k: &Mat<f64>) {
    let (recursion, terminal) = equality_residuals(&sol.responses, a, c);
    assert!(recursion < 1e-12, "recursion residual {recursion:e}");
    assert!(terminal < 1e-8, "terminal residual {terminal:e}");
    assert!(sol.response_norm <= sol.regularization * (1.0 + 1e-7), "{} > {}", sol.response_norm, sol.regularization);
    assert!((sol.response_norm - sol.responses.response_norm()).abs() < 1e-12 * sol.response_norm);
    assert!((sol.objective - sol.responses.deviation_norm(k.as_ref())).abs() < 1e-12 * (1.0 + sol.objective));
}

#[test]
fn ce_responses_are_optimal_when_feasible() {
    // Theorem 3's remark: feasible CE responses are optimal. rho(A - K C) < 1 makes the
    // truncation (A - K C)^T negligible at T = 60, so the FIR optimum is the CE filter.
    let (a, c, k) = paper();
    let horizon = 60;
    let closed = &a - &k * &c;
    let rho = spectral_radius(closed.as_ref()).unwrap();
    let ce = static_gain_responses(&a, &c, &k, horizon);
    let (_, truncation) = equality_residuals(&ce, &a, &c);
    assert!(rho < 1.0 && truncation < 1e-9, "rho {rho}, truncation {truncation:e}");
    let bound = 10.0_f64.max(1.5 * ce.response_norm());
    let sol = solve_sls(a.as_ref(), c.as_ref(), k.as_ref(), bound, horizon).unwrap();
    assert_solution_identities(&sol, &a, &c, &k);
    assert!(sol.objective < 1e-5, "objective {:e}", sol.objective);
    assert!(sol.response_norm < bound, "the bound is inactive");
    let worst = ce.phi_v.iter().zip(&sol.responses.phi_v).map(|(p, q)| (p - q).norm_l2()).fold(0.0, f64::max);
    assert!(worst < 1e-5, "Phi_v differs from the CE response by {worst:e}");
}

#[test]
fn active_bound_is_met_with_equality() {
    let (a, c, k) = paper();
    let horizon = 30;
    let least = c_min(a.as_ref(), c.as_ref(), horizon).unwrap();
    let ce_norm = static_gain_responses(&a, &c, &k, horizon).response_norm();
    assert!(least.c_min < ce_norm, "C_min {} vs CE norm {ce_norm}", least.c_min);
    let bound = 0.5 * (least.c_min + ce_norm);
    let sol = solve_sls(a.as_ref(), c.as_ref(), k.as_ref(), bound, horizon).unwrap();
    assert_solution_identities(&sol, &a, &c, &k);
    assert!((sol.response_norm - bound).abs() < 1e-6 * bound, "{} vs {bound}", sol.response_norm);
    // Both endpoints of the segment to the minimiser are feasible; the optimum beats them.
    assert!(sol.objective <= least.responses.deviation_norm(k.as_ref()) + 1e-7);
    assert!(sol.objective > 1e-3, "CE is infeasible at this bound, so the objective is positive");
    // Against the exact optimum: the SOCP point is feasible, so it cannot beat it, and it
    // is within Clarabel's default tolerances of it.
    let reference = lagrangian_reference(&a, &c, &k, bound, horizon);
    assert!((reference.response_norm() - bound).abs() < 1e-12 * bound);
    let best = reference.deviation_norm(k.as_ref());
    assert!(sol.objective >= best * (1.0 - 1e-12) && sol.objective - best < 1e-6, "{} vs {best}", sol.objective);
    let worst = reference.phi_v.iter().zip(&sol.responses.phi_v).map(|(p, q)| (p - q).norm_l2()).fold(0.0, f64::max);
    assert!(worst < 1e-5, "Phi_v differs from the Lagrangian reference by {worst:e}");
}

/// Problem (7) for one row `i` of the responses, as dense affine maps of that row's
/// `phi` (entry `t m + j` = `Phi_v,t+1[i, j]`), built by running the recursion on unit
/// vectors rather than from the module's assembly: `(M, c)` of the objective residual,
/// `(E, e)` of the terminal value, `(W, g)` of all response entries.
fn row_maps(a: &Mat<f64>, c: &Mat<f64>, k: &Mat<f64>, i: usize, horizon: usize) -> [(Mat<f64>, Mat<f64>); 3] {
    let (n, m) = (a.nrows(), c.nrows());
    let len = m * horizon;
    let eval = |phi: &Mat<f64>| {
        let mut w = Mat::from_fn(1, n, |_, j| if j == i { 1.0 } else { 0.0 });
        let (mut obj, mut all) = (Vec::new(), Vec::new());
        for t in 0..horizon {
            let v = Mat::from_fn(1, m, |_, j| phi[(t * m + j, 0)]);
            let r = &w * k + &v;
            obj.extend((0..m).map(|j| r[(0, j)]));
            all.extend((0..n).map(|j| w[(0, j)]).chain((0..m).map(|j| v[(0, j)])));
            w = &w * a + &v * c;
        }
        [obj, (0..n).map(|j| w[(0, j)]).collect(), all]
    };
    let zero = eval(&Mat::zeros(len, 1));
    let columns: Vec<_> =
        (0..len).map(|p| eval(&Mat::from_fn(len, 1, |r, _| if r == p { 1.0 } else { 0.0 }))).collect();
    std::array::from_fn(|q| {
        let rows = zero[q].len();
        (Mat::from_fn(rows, len, |r, p| columns[p][q][r] - zero[q][r]), Mat::from_fn(rows, 1, |r, _| zero[q][r]))
    })
}

/// The solution of problem (7) with an active bound from its Lagrangian: for a multiplier
/// `mu`, each row minimises `||M phi + c||^2 + mu ||W phi + g||^2` subject to
/// `E phi + e = 0` (one dense KKT solve); `mu` is bisected until the norm equals `C`.
fn lagrangian_reference(a: &Mat<f64>, c: &Mat<f64>, k: &Mat<f64>, bound: f64, horizon: usize) -> FirResponses {
    let n = a.nrows();
    let maps: Vec<_> = (0..n).map(|i| row_maps(a, c, k, i, horizon)).collect();
    let solve = |mu: f64| -> (f64, Vec<Mat<f64>>) {
        let mut norm2 = 0.0;
        let mut rows = Vec::new();
        for [(mm, cc), (e, e0), (w, g)] in &maps {
            let len = mm.ncols();
            let hess = mm.transpose() * mm + w.transpose() * w * mu;
            let grad = mm.transpose() * cc + w.transpose() * g * mu;
            let kkt = Mat::from_fn(len + n, len + n, |r, q| match (r < len, q < len) {
                (true, true) => hess[(r, q)],
                (true, false) => e[(q - len, r)],
                (false, true) => e[(r - len, q)],
                (false, false) => 0.0,
            });
            let rhs = Mat::from_fn(len + n, 1, |r, _| if r < len { -grad[(r, 0)] } else { -e0[(r - len, 0)] });
            let x = solve_left(kkt.as_ref(), rhs.as_ref());
            let phi = Mat::from_fn(len, 1, |r, _| x[(r, 0)]);
            norm2 += (w * &phi + g).squared_norm_l2();
            rows.push(phi);
        }
        (norm2.sqrt(), rows)
    };
    let (mut lo, mut hi) = (0.0, 1.0);
    while solve(hi).0 > bound {
        hi *= 2.0;
    }
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if solve(mid).0 > bound {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    let rows = solve(hi).1;
    let m = c.nrows();
    let phi_v: Vec<Mat<f64>> = (0..horizon).map(|t| Mat::from_fn(n, m, |i, j| rows[i][(t * m + j, 0)])).collect();
    let mut phi_w = vec![Mat::identity(n, n)];
    for t in 1..horizon {
        let next = &phi_w[t - 1] * a + &phi_v[t - 1] * c;
        phi_w.push(next);
    }
    FirResponses { phi_w, phi_v }
}

#[test]
fn least_norm_minimiser_is_feasible_and_minimal() {
    let (a, c, _) = paper();
    for horizon in [3, 5, 30] {
        let least = c_min(a.as_ref(), c.as_ref(), horizon).unwrap();
        let (recursion, terminal) = equality_residuals(&least.responses, &a, &c);
        assert!(recursion < 1e-12 && terminal < 1e-9, "T = {horizon}: {recursion:e}, {terminal:e}");
        assert!((least.c_min - least.responses.response_norm()).abs() < 1e-14 * least.c_min);
        // The deadbeat responses are feasible, and so is every point of the line through
        // them and the minimiser: the norm along it is smallest at the minimiser.
        let deadbeat = static_gain_responses(&a, &c, &deadbeat_gain(&a, &c), horizon);
        let (_, terminal) = equality_residuals(&deadbeat, &a, &c);
        assert!(terminal < 1e-9, "deadbeat terminal residual {terminal:e}");
        for lambda in [-0.5, -0.01, 0.01, 0.5, 1.0] {
            let mix = |x: &[Mat<f64>], y: &[Mat<f64>]| -> Vec<Mat<f64>> {
                x.iter().zip(y).map(|(p, q)| p * (1.0 - lambda) + q * lambda).collect()
            };
            let point = FirResponses {
                phi_w: mix(&least.responses.phi_w, &deadbeat.phi_w),
                phi_v: mix(&least.responses.phi_v, &deadbeat.phi_v),
            };
            assert!(point.response_norm() >= least.c_min * (1.0 - 1e-14), "T = {horizon}, lambda = {lambda}");
        }
    }
}

#[test]
fn socp_just_above_c_min_reaches_the_minimiser() {
    let (a, c, k) = paper();
    let horizon = 30;
    let least = c_min(a.as_ref(), c.as_ref(), horizon).unwrap();
    let bound = least.c_min * (1.0 + 1e-4);
    let sol = solve_sls(a.as_ref(), c.as_ref(), k.as_ref(), bound, horizon).unwrap();
    assert_solution_identities(&sol, &a, &c, &k);
    assert!((sol.response_norm - bound).abs() < 1e-6 * bound, "{} vs {bound}", sol.response_norm);
    // The squared norm is a quadratic with Hessian >= I around its minimiser over the
    // affine set, so ||Phi - Phi*||_H2^2 <= C^2 - C_min^2.
    let radius = (bound * bound - least.c_min * least.c_min).sqrt();
    let d = distance(&sol.responses, &least.responses);
    assert!(d <= radius * (1.0 + 1e-3), "distance {d:e} > {radius:e}");
}

#[test]
fn policies_below_c_min() {
    let (a, c, k) = paper();
    let least = c_min(a.as_ref(), c.as_ref(), 30).unwrap().c_min;
    let bound = 0.5 * least;
    let opts = |on_infeasible| RobustOptions { regularization: bound, on_infeasible, ..RobustOptions::default() };
    let design = |p| design_robust(a.as_ref(), c.as_ref(), k.as_ref(), &opts(p));

    match design(InfeasiblePolicy::Error) {
        Err(Error::Infeasible { regularization, c_min }) => {
            assert_eq!(regularization, bound);
            assert_eq!(c_min, least);
        }
        other => panic!("expected Infeasible, got {other:?}"),
    }

    let relaxed = design(InfeasiblePolicy::Relax).unwrap();
    assert_eq!(relaxed.c_min, least);
    assert_eq!(relaxed.policy_applied, PolicyApplied::Relaxed { bound: 2.0 * least });
    let sol = relaxed.solution.unwrap();
    assert_eq!(sol.regularization, 2.0 * least);
    assert_solution_identities(&sol, &a, &c, &k);

    let ce = design(InfeasiblePolicy::Ce).unwrap();
    assert_eq!(ce.policy_applied, PolicyApplied::FellBackToCe);
    assert!(ce.solution.is_none());

    // A single solve below C_min fails as infeasible, with C_min, also just below it
    // where the solver stalls rather than certifies.
    for below in [bound, least * (1.0 - 1e-10)] {
        match solve_sls(a.as_ref(), c.as_ref(), k.as_ref(), below, 30) {
            Err(Error::Infeasible { regularization, c_min }) => {
                assert_eq!(regularization, below);
                assert!((c_min - least).abs() < 1e-12 * least);
            }
            other => panic!("expected Infeasible at {below}, got {other:?}"),
        }
    }
}

#[test]
fn feasible_bound_applies_no_policy() {
    let (a, c, k) = paper();
    let design = design_robust(a.as_ref(), c.as_ref(), k.as_ref(), &RobustOptions::default()).unwrap();
    assert!(design.c_min <= 10.0);
    assert_eq!(design.policy_applied, PolicyApplied::None);
    let sol = design.solution.unwrap();
    assert_eq!(sol.regularization, 10.0);
    assert_solution_identities(&sol, &a, &c, &k);
}

#[test]
fn horizon_below_observability_index_is_reported_under_every_policy() {
    let (a, c, k) = paper();
    assert!(matches!(c_min(a.as_ref(), c.as_ref(), 2), Err(Error::HorizonTooShort { horizon: 2 })));
    assert!(matches!(
        solve_sls(a.as_ref(), c.as_ref(), k.as_ref(), 10.0, 2),
        Err(Error::HorizonTooShort { horizon: 2 })
    ));
    for on_infeasible in [InfeasiblePolicy::Error, InfeasiblePolicy::Relax, InfeasiblePolicy::Ce] {
        let opts = RobustOptions { horizon: 2, on_infeasible, ..RobustOptions::default() };
        let got = design_robust(a.as_ref(), c.as_ref(), k.as_ref(), &opts);
        assert!(matches!(got, Err(Error::HorizonTooShort { horizon: 2 })), "{on_infeasible}: {got:?}");
    }
    // At the observability index the FIR response is unique (the deadbeat one).
    let least = c_min(a.as_ref(), c.as_ref(), 3).unwrap();
    let deadbeat = static_gain_responses(&a, &c, &deadbeat_gain(&a, &c), 3);
    assert!(distance(&least.responses, &deadbeat) < 1e-10 * least.c_min);
    let opts = RobustOptions { horizon: 3, ..RobustOptions::default() };
    let design = design_robust(a.as_ref(), c.as_ref(), k.as_ref(), &opts).unwrap();
    assert_solution_identities(design.solution.as_ref().unwrap(), &a, &c, &k);
}

#[test]
fn two_output_model_meets_the_identities() {
    let a = mat(&[&[0.7, 0.3, 0.0], &[-0.2, 0.6, 0.4], &[0.1, 0.0, 0.5]]);
    let c = mat(&[&[1.0, 0.0, 0.5], &[0.0, 1.0, -0.3]]);
    let k = mat(&[&[0.4, 0.1], &[0.0, 0.3], &[0.2, -0.1]]);
    assert!(spectral_radius((&a - &k * &c).as_ref()).unwrap() < 1.0);
    let least = c_min(a.as_ref(), c.as_ref(), 30).unwrap();
    let (recursion, terminal) = equality_residuals(&least.responses, &a, &c);
    assert!(recursion < 1e-12 && terminal < 1e-9);
    for bound in [least.c_min * 1.01, 10.0] {
        let sol = solve_sls(a.as_ref(), c.as_ref(), k.as_ref(), bound, 30).unwrap();
        assert_solution_identities(&sol, &a, &c, &k);
        assert!(sol.objective <= least.responses.deviation_norm(k.as_ref()) + 1e-7);
    }
}

#[test]
fn unstable_model_meets_the_identities() {
    // An identified A^ can be unstable (the Riccati path of Sec. 3): the blocks then grow
    // like A^T and must cancel. C_min cannot grow with T, since appending a zero tap to
    // a feasible response keeps it feasible with the same norm.
    let a = mat(&[&[1.13, 1.0, 0.0], &[0.0, 0.96, 0.09], &[0.0, -0.09, 0.96]]);
    let c = mat(&[&[1.0, 0.5, 0.2]]);
    let k = mat(&[&[0.1], &[0.4], &[0.3]]);
    assert!(spectral_radius((&a - &k * &c).as_ref()).unwrap() > 1.0);
    let mut previous = f64::INFINITY;
    for horizon in [3, 10, 30, 100] {
        let least = c_min(a.as_ref(), c.as_ref(), horizon).unwrap();
        assert!(least.c_min <= previous * (1.0 + 1e-12), "T = {horizon}: {} > {previous}", least.c_min);
        previous = least.c_min;
        let opts = RobustOptions { horizon, ..RobustOptions::default() };
        let design = design_robust(a.as_ref(), c.as_ref(), k.as_ref(), &opts).unwrap();
        let sol = design.solution.unwrap();
        assert_solution_identities(&sol, &a, &c, &k);
        assert!(sol.objective <= least.responses.deviation_norm(k.as_ref()) + 1e-7);
    }
}

#[test]
fn options_are_validated() {
    let field = |opts: RobustOptions| match opts.validate() {
        Err(Error::InvalidOption { name, .. }) => name,
        other => panic!("expected InvalidOption, got {other:?}"),
    };
    let base = RobustOptions::default();
    assert!(base.validate().is_ok());
    for bad in [0.0, -1.0, f64::NAN, f64::INFINITY] {
        assert_eq!(field(RobustOptions { regularization: bad, ..base.clone() }), "regularization");
    }
    assert_eq!(field(RobustOptions { horizon: 0, ..base.clone() }), "horizon");
    for bad in [1.0, 0.5, f64::NAN, f64::INFINITY] {
        assert_eq!(field(RobustOptions { relax_factor: bad, ..base.clone() }), "relax_factor");
    }
    let (a, c, k) = paper();
    let bad = RobustOptions { regularization: -1.0, ..base.clone() };
    assert!(matches!(design_robust(a.as_ref(), c.as_ref(), k.as_ref(), &bad), Err(Error::InvalidOption { .. })));
    assert!(matches!(solve_sls(a.as_ref(), c.as_ref(), k.as_ref(), f64::NAN, 30), Err(Error::InvalidOption { .. })));
    assert!(matches!(c_min(a.as_ref(), c.as_ref(), 0), Err(Error::InvalidOption { .. })));
    // A horizon whose responses cannot be allocated is an error, not an abort.
    for horizon in [usize::MAX, usize::MAX / 16] {
        assert!(matches!(
            c_min(a.as_ref(), c.as_ref(), horizon),
            Err(Error::InvalidOption { name, .. }) if name == "horizon"
        ));
        let opts = RobustOptions { horizon, ..base.clone() };
        assert!(matches!(
            design_robust(a.as_ref(), c.as_ref(), k.as_ref(), &opts),
            Err(Error::InvalidOption { name, .. }) if name == "horizon"
        ));
    }
    let k_wrong = Mat::<f64>::zeros(3, 2);
    assert!(matches!(
        design_robust(a.as_ref(), c.as_ref(), k_wrong.as_ref(), &base),
        Err(Error::Shape { name, .. }) if name == "K"
    ));
    let mut a_nan = a.clone();
    a_nan[(1, 2)] = f64::NAN;
    assert!(matches!(c_min(a_nan.as_ref(), c.as_ref(), 30), Err(Error::NonFinite { .. })));
    let empty = Mat::<f64>::zeros(0, 0);
    assert!(matches!(c_min(empty.as_ref(), c.as_ref(), 30), Err(Error::Shape { .. })));
}

#[test]
fn policy_parses_and_prints() {
    for p in [InfeasiblePolicy::Error, InfeasiblePolicy::Relax, InfeasiblePolicy::Ce] {
        assert_eq!(p.to_string().parse::<InfeasiblePolicy>().unwrap(), p);
    }
    assert_eq!(InfeasiblePolicy::default(), InfeasiblePolicy::Relax);
    assert!(matches!(
        "Relax".parse::<InfeasiblePolicy>(),
        Err(Error::InvalidOption { name, .. }) if name == "on_infeasible"
    ));
}

#[test]
fn fir_filter_impulse_response_is_minus_phi_v() {
    let (a, c, k) = paper();
    let phi_v = static_gain_responses(&a, &c, &k, 4).phi_v;
    // y_0 = 1, y_j = 0 otherwise: x~_k = -Phi_v,k y_0 for k = 1..4, then 0.
    let y = Mat::from_fn(7, 1, |k, _| if k == 0 { 1.0 } else { 0.0 });
    let x = fir_predict_state(&phi_v, y.as_ref());
    assert_eq!(x.shape(), (7, 3));
    for k in 0..7 {
        for i in 0..3 {
            let expected = if (1..=4).contains(&k) { -phi_v[k - 1][(i, 0)] } else { 0.0 };
            assert_eq!(x[(k, i)], expected, "k = {k}, i = {i}");
        }
    }
    // Linearity and time invariance: a delayed, scaled impulse gives the delayed response.
    let y2 = Mat::from_fn(7, 1, |k, _| if k == 2 { -3.0 } else { 0.0 });
    let x2 = fir_predict_state(&phi_v, y2.as_ref());
    for k in 2..7 {
        for i in 0..3 {
            assert!((x2[(k, i)] + 3.0 * x[(k - 2, i)]).abs() < 1e-15);
        }
    }
}

/// The explicit formulation of problem (7) (`sls/clarabel.rs`), independent of the Riccati
/// recursion: every entry of `Phi_w`, `Phi_v` (and of the deviation `D_t = Phi_w,t K + Phi_v,t`)
/// is a variable, the FIR equalities are rows of a zero cone, and Clarabel solves either the
/// least-norm problem (`k = None`) or problem (7) at `bound` (the second-order cone
/// `[C; Phi_w; Phi_v]`). Unverified: the callers check its answer themselves.
fn explicit_reference(a: &Mat<f64>, c: &Mat<f64>, k: Option<&Mat<f64>>, bound: f64, horizon: usize) -> FirResponses {
    let k = k.map(|k| k.as_ref());
    clarabel::solve_explicit(a.as_ref(), c.as_ref(), k, bound, horizon).unwrap().responses
}

/// The issue's model: `rho(A^) = l`, `rho(A^ - K^ C^)` close to it.
fn issue_model(l: f64) -> (Mat<f64>, Mat<f64>, Mat<f64>) {
    (
        mat(&[&[l, 1.0, 0.0], &[0.0, 0.9, 1.0], &[0.0, 0.0, 0.5]]),
        mat(&[&[1.0, 0.5, 0.2]]),
        mat(&[&[0.3], &[0.2], &[0.1]]),
    )
}

/// A two-output model with `rho(A^) = l`.
fn two_output_model(l: f64) -> (Mat<f64>, Mat<f64>, Mat<f64>) {
    (
        mat(&[&[l, 0.3, 0.0], &[-0.2, 0.6, 0.4], &[0.1, 0.0, -0.5]]),
        mat(&[&[1.0, 0.0, 0.5], &[0.0, 1.0, -0.3]]),
        mat(&[&[0.4, 0.1], &[0.0, 0.3], &[0.2, -0.1]]),
    )
}

/// `design_robust` (default options, relax policy) against the explicit reference: `C_min`,
/// the objective at the bound used, and both terminal residuals.
fn check_against_explicit(a: &Mat<f64>, c: &Mat<f64>, k: &Mat<f64>, horizon: usize) -> (f64, f64) {
    let opts = RobustOptions { horizon, ..RobustOptions::default() };
    let design = design_robust(a.as_ref(), c.as_ref(), k.as_ref(), &opts).unwrap();
    let sol = design.solution.as_ref().unwrap();
    assert_solution_identities(sol, a, c, k);
    let least = explicit_reference(a, c, None, 0.0, horizon);
    let ref_c_min = least.response_norm();
    let label = format!("rho(A) {:.3}, T = {horizon}", spectral_radius(a.as_ref()).unwrap());
    assert!((design.c_min - ref_c_min).abs() <= 1e-7 * ref_c_min, "{label}: C_min {} vs {ref_c_min}", design.c_min);
    let reference = explicit_reference(a, c, Some(k), sol.regularization, horizon);
    let (_, ref_terminal) = equality_residuals(&reference, a, c);
    let (_, terminal) = equality_residuals(&sol.responses, a, c);
    let ref_obj = reference.deviation_norm(k.as_ref());
    // The reference meets the bound to its tolerance only; ours is exact, so it can be no
    // worse than the reference beyond that tolerance.
    assert!(
        (sol.objective - ref_obj).abs() <= 1e-6 * ref_obj.max(1e-3),
        "{label}: objective {} vs reference {ref_obj}",
        sol.objective
    );
    assert!(reference.response_norm() <= sol.regularization * (1.0 + 1e-8));
    let scale = sol.response_norm * (a.norm_l2() + c.norm_l2());
    assert!(terminal <= 1e-12 * scale, "{label}: terminal residual {terminal:e} (reference {ref_terminal:e})");
    (design.c_min, sol.objective)
}

#[test]
fn unstable_models_agree_with_the_explicit_formulation() {
    // The issue's cases: the eliminated formulation was wrong from l = 2.5 at T = 30, solved
    // an infeasible point at 2.8 and failed from 2.9; at T = 60 it failed from 1.7.
    // (l = 2.9 itself is unobservable: see the next test.)
    for l in [1.7, 2.5, 2.8, 2.85, 2.95, 3.0, 5.0, 10.0] {
        let (a, c, k) = issue_model(l);
        let mut previous = f64::INFINITY;
        for horizon in [30, 60, 200] {
            let (c_min, objective) = check_against_explicit(&a, &c, &k, horizon);
            eprintln!("l = {l}, T = {horizon}: C_min = {c_min}, objective = {objective}");
            // Appending a zero tap keeps a response feasible with the same norm.
            assert!(c_min <= previous * (1.0 + 1e-10), "l = {l}: C_min grew with T");
            previous = c_min;
        }
    }
    for l in [3.0, 10.0] {
        let (a, c, k) = two_output_model(l);
        for horizon in [30, 200] {
            check_against_explicit(&a, &c, &k, horizon);
        }
    }
}

#[test]
fn stable_models_agree_with_the_explicit_formulation() {
    let (a, c, k) = paper();
    for horizon in [3, 10, 30] {
        check_against_explicit(&a, &c, &k, horizon);
    }
    let (a, c, k) = two_output_model(0.7);
    check_against_explicit(&a, &c, &k, 30);
}

#[test]
fn issue_model_at_2_9_has_no_fir_response() {
    // At l = 2.9 the mode 0.9 of A^ is unobservable: v = (1, -(l - 0.9), 0) has A v = 0.9 v
    // and C v = 1 - 0.5 (l - 0.9) = 0. Then Phi_w(z) v (z - 0.9) = v, which no FIR Phi_w
    // meets: C_min is infinite for every horizon.
    let (a, c, k) = issue_model(2.9);
    let v = mat(&[&[1.0], &[-(2.9 - 0.9)], &[0.0]]);
    assert!((&a * &v - &v * 0.9).norm_l2() < 1e-15 && (&c * &v).norm_l2() < 1e-15);
    for horizon in [3, 30, 60, 200] {
        assert!(matches!(c_min(a.as_ref(), c.as_ref(), horizon), Err(Error::HorizonTooShort { .. })));
        let opts = RobustOptions { horizon, ..RobustOptions::default() };
        let got = design_robust(a.as_ref(), c.as_ref(), k.as_ref(), &opts);
        assert!(matches!(got, Err(Error::HorizonTooShort { .. })), "T = {horizon}: {got:?}");
    }
    // Nearby, the mode is weakly observable and C_min large but finite.
    let (a, c, _) = issue_model(2.9 + 1e-3);
    let least = c_min(a.as_ref(), c.as_ref(), 30).unwrap();
    assert!(least.c_min > 100.0, "C_min {}", least.c_min);
}

/// Times the explicit formulation in Clarabel against the recursion on the bench model
/// (`benches/sls.rs`: n = 50, m = 10, rho(A^) = 1.2): the measurement behind the choice of
/// formulation. Slow; run with `--ignored --nocapture`.
#[test]
#[ignore]
fn explicit_formulation_timing() {
    let (n, m) = (50, 10);
    let entry = |i: usize, j: usize, s: f64| ((i as f64 * 12.9898 + j as f64 * 78.233 + s).sin() * 43758.5453).fract();
    let a = Mat::from_fn(n, n, |i, j| entry(i, j, 0.1));
    let a = &a * faer::Scale(1.2 / spectral_radius(a.as_ref()).unwrap());
    let c = Mat::from_fn(m, n, |i, j| entry(i, j, 0.5));
    let k = Mat::from_fn(n, m, |i, j| 0.1 * entry(i, j, 0.9));
    for horizon in [30, 60] {
        let opts = RobustOptions { horizon, ..RobustOptions::default() };
        let start = std::time::Instant::now();
        let ours = design_robust(a.as_ref(), c.as_ref(), k.as_ref(), &opts).unwrap().solution.unwrap();
        let t_ours = start.elapsed();
        let start = std::time::Instant::now();
        let reference = explicit_reference(&a, &c, Some(&k), ours.regularization, horizon);
        let t_ref = start.elapsed();
        let ref_obj = reference.deviation_norm(k.as_ref());
        eprintln!(
            "T = {horizon}: recursion {t_ours:?} (objective {}), explicit Clarabel {t_ref:?} (objective {ref_obj})",
            ours.objective
        );
        assert!((ours.objective - ref_obj).abs() < 1e-6 * ref_obj);
    }
}

#[test]
fn multiplier_search_converges_from_the_boundary_to_an_inactive_bound() {
    // Bounds from just above C_min to beyond the unconstrained optimum's norm, on a stable,
    // a mildly and a strongly unstable model: always solved, the norm at the bound when the
    // multiplier is positive, the objective decreasing in C, few recursions.
    for (a, c, k) in [paper(), issue_model(2.5), issue_model(10.0), two_output_model(4.0)] {
        let least = c_min(a.as_ref(), c.as_ref(), 30).unwrap().c_min;
        let mut previous = f64::INFINITY;
        for factor in [1.0, 1.0 + 1e-12, 1.0 + 1e-8, 1.0 + 1e-4, 1.01, 1.1, 1.5, 2.0, 5.0, 20.0, 100.0] {
            let bound = least * factor;
            let sol = solve_sls(a.as_ref(), c.as_ref(), k.as_ref(), bound, 30).unwrap();
            assert_solution_identities(&sol, &a, &c, &k);
            assert_eq!(sol.status, SolveStatus::Solved, "factor {factor}");
            assert!(sol.iterations <= 40, "factor {factor}: {} recursions", sol.iterations);
            if sol.multiplier > 0.0 {
                assert!((sol.response_norm / bound - 1.0).abs() <= 1e-10, "factor {factor}: {}", sol.response_norm);
            }
            assert!(sol.objective <= previous * (1.0 + 1e-9), "factor {factor}: objective rose");
            previous = sol.objective;
        }
    }
}

/// The contract's checks (`sls/verify.rs` tolerances), recomputed here: an interior-point
/// answer meets the equalities to its tolerance, not to rounding as the recursion does.
fn assert_clarabel_identities(sol: &SlsSolution, a: &Mat<f64>, c: &Mat<f64>, k: &Mat<f64>) {
    let (recursion, terminal) = equality_residuals(&sol.responses, a, c);
    let scale = sol.response_norm * (a.norm_l2() + c.norm_l2());
    assert!(recursion <= 1e-9 * scale, "recursion residual {recursion:e} (scale {scale:e})");
    assert!(terminal <= 1e-9 * scale, "terminal residual {terminal:e} (scale {scale:e})");
    assert!(sol.response_norm <= sol.regularization * (1.0 + 1e-9), "{} > {}", sol.response_norm, sol.regularization);
    assert!((sol.response_norm - sol.responses.response_norm()).abs() < 1e-12 * sol.response_norm);
    assert!((sol.objective - sol.responses.deviation_norm(k.as_ref())).abs() < 1e-12 * (1.0 + sol.objective));
}

fn clarabel_options(horizon: usize) -> RobustOptions {
    RobustOptions { horizon, solver: SlsSolver::Clarabel, ..RobustOptions::default() }
}

#[test]
fn clarabel_solver_agrees_with_the_structured_solver() {
    // Stable and unstable, one and two outputs; default bound 10 (relaxed where C_min > 10,
    // by the shared policy). Both pass the same verification inside design_robust.
    let cases = [
        ("paper", paper()),
        ("issue 2.5", issue_model(2.5)),
        ("issue 5", issue_model(5.0)),
        ("two-output 0.7", two_output_model(0.7)),
        ("two-output 3", two_output_model(3.0)),
    ];
    let (mut active, mut almost) = (0, 0);
    for (label, (a, c, k)) in cases {
        for (horizon, factor) in
            [(10, None), (30, None), (10, Some(1.001)), (30, Some(1.001)), (30, Some(1.05)), (30, Some(1.5))]
        {
            // The default bound (mostly inactive), or factor * C_min (active).
            let regularization = match factor {
                Some(f) => f * c_min(a.as_ref(), c.as_ref(), horizon).unwrap().c_min,
                None => 10.0,
            };
            let structured = RobustOptions { horizon, regularization, ..RobustOptions::default() };
            let clarabel = RobustOptions { solver: SlsSolver::Clarabel, ..structured.clone() };
            let s = design_robust(a.as_ref(), c.as_ref(), k.as_ref(), &structured).unwrap();
            let z = design_robust(a.as_ref(), c.as_ref(), k.as_ref(), &clarabel).unwrap();
            assert_eq!(s.c_min, z.c_min, "{label}: C_min is the recursion's for both");
            assert_eq!(s.policy_applied, z.policy_applied, "{label}");
            let (s, z) = (s.solution.unwrap(), z.solution.unwrap());
            assert_eq!((s.solver, z.solver), (SlsSolver::Structured, SlsSolver::Clarabel));
            // AlmostSolved is Clarabel's reduced accuracy: flagged, and verified like Solved.
            almost += usize::from(z.status == SolveStatus::AlmostSolved);
            assert_clarabel_identities(&z, &a, &c, &k);
            assert!(
                (s.objective - z.objective).abs() <= 1e-6 * s.objective.max(1e-3),
                "{label}, T = {horizon}, C = {regularization}: structured {} vs Clarabel {}",
                s.objective,
                z.objective
            );
            // The multiplier from the cone's dual matches the recursion's where the bound is active.
            if s.multiplier > 0.0 && s.multiplier.is_finite() {
                active += 1;
                let rel = (z.multiplier / s.multiplier - 1.0).abs();
                assert!(rel < 1e-4, "{label}, T = {horizon}: mu {} vs {}", s.multiplier, z.multiplier);
            }
            eprintln!(
                "{label}, T = {horizon}, C = {regularization}: objective {} / {}, mu {:e} / {:e}, Clarabel residuals {:e} {:e} norm excess {:e}, {} its, {:?}",
                s.objective,
                z.objective,
                s.multiplier,
                z.multiplier,
                z.checks.recursion_residual,
                z.checks.terminal_residual,
                z.checks.norm_excess,
                z.iterations,
                z.status
            );
        }
    }
    eprintln!("{active} cases with an active bound, {almost} almost solved by Clarabel");
    assert!(active >= 10, "only {active} cases with an active bound");
}

#[test]
fn clarabel_solver_shares_the_policies() {
    let (a, c, k) = paper();
    let least = c_min(a.as_ref(), c.as_ref(), 30).unwrap().c_min;
    let opts = |on_infeasible| RobustOptions { regularization: 0.5 * least, on_infeasible, ..clarabel_options(30) };
    let design = |p| design_robust(a.as_ref(), c.as_ref(), k.as_ref(), &opts(p));
    assert!(matches!(design(InfeasiblePolicy::Error), Err(Error::Infeasible { c_min, .. }) if c_min == least));
    let relaxed = design(InfeasiblePolicy::Relax).unwrap();
    assert_eq!(relaxed.policy_applied, PolicyApplied::Relaxed { bound: 2.0 * least });
    assert_eq!(relaxed.solution.as_ref().unwrap().solver, SlsSolver::Clarabel);
    assert_clarabel_identities(relaxed.solution.as_ref().unwrap(), &a, &c, &k);
    assert_eq!(design(InfeasiblePolicy::Ce).unwrap().policy_applied, PolicyApplied::FellBackToCe);
    // The horizon check comes before any solve.
    let short = RobustOptions { horizon: 2, ..clarabel_options(2) };
    assert!(matches!(
        design_robust(a.as_ref(), c.as_ref(), k.as_ref(), &short),
        Err(Error::HorizonTooShort { horizon: 2 })
    ));
}

#[test]
fn clarabel_solver_refuses_large_problems_before_building_them() {
    // n (n + m) T = 3 * 4 * 16667 = 200004 > 200000; 16666 taps give 199992, accepted by the
    // guard (not solved here: too slow for a unit test).
    let (a, c, k) = paper();
    assert!(clarabel::check_size(3, 1, 16666).is_ok());
    let got = design_robust(a.as_ref(), c.as_ref(), k.as_ref(), &clarabel_options(16667));
    match got {
        Err(Error::InvalidOption { name, expected, .. }) => {
            assert_eq!(name, "solver");
            assert!(expected.contains("structured") && expected.contains("200000"), "{expected}");
        }
        other => panic!("expected InvalidOption naming solver, got {other:?}"),
    }
    // Overflowing sizes are refused too, not wrapped.
    assert!(clarabel::check_size(usize::MAX / 2, 3, 2).is_err());
    assert_eq!(MAX_CLARABEL_RESPONSE_ENTRIES, 200_000);
}

#[test]
fn solver_parses_and_prints() {
    for s in [SlsSolver::Structured, SlsSolver::Clarabel] {
        assert_eq!(s.to_string().parse::<SlsSolver>().unwrap(), s);
    }
    assert_eq!(SlsSolver::default(), SlsSolver::Structured);
    assert_eq!(RobustOptions::default().solver, SlsSolver::Structured);
    assert!(matches!(
        "Clarabel".parse::<SlsSolver>(),
        Err(Error::InvalidOption { name, .. }) if name == "solver"
    ));
}

#[test]
fn robust_design_holds_with_outputs_in_units_far_apart() {
    // The same two-output model with its second output in units 1e8-1e12 times smaller
    // (C -> D C, K -> K D^{-1}): the difference form of the Riccati recursion lost the
    // definiteness of its cost-to-go here ("stage Hessian not positive definite"); the
    // square-root form designs, and the design meets the identities (the terminal residual
    // in absolute terms, so that the large row of C^ cannot hide a miss; with the constraint
    // split's rank test unequilibrated it was 1.4e-6 at 1e12). Problem (7) is posed in the
    // user's units, so the responses differ from the unscaled model's.
    let (a, c, k) = two_output_model(0.7);
    for scale in [1e8, 1e10, 1e12] {
        let d = [1.0, scale];
        let cs = Mat::from_fn(2, 3, |i, j| d[i] * c[(i, j)]);
        let ks = Mat::from_fn(3, 2, |i, j| k[(i, j)] / d[j]);
        for horizon in [30, 200] {
            let opts = RobustOptions { horizon, ..RobustOptions::default() };
            let design = design_robust(a.as_ref(), cs.as_ref(), ks.as_ref(), &opts)
                .unwrap_or_else(|e| panic!("scale {scale:e}, T = {horizon}: {e}"));
            assert_solution_identities(design.solution.as_ref().unwrap(), &a, &cs, &ks);
        }
    }
}

#[test]
fn a_zero_state_matrix_designs_with_both_solvers() {
    // A^ = 0: the least-norm responses are Phi_w = (I, 0, ...), Phi_v = 0, so C_min = sqrt(n)
    // exactly (Phi_w,1 = I in every feasible point), and every term of the equalities is
    // zero, their scale too; the verification must not divide 0 by 0 (a fuzzing find).
    for n in [1usize, 2] {
        let a = Mat::<f64>::zeros(n, n);
        let c = Mat::from_fn(1, n, |_, j| 1.0 + j as f64);
        let k = Mat::from_fn(n, 1, |i, _| 0.5 / (1.0 + i as f64));
        let least = c_min(a.as_ref(), c.as_ref(), 30).unwrap();
        assert!((least.c_min - (n as f64).sqrt()).abs() < 1e-15, "n = {n}: C_min {}", least.c_min);
        assert!(least.responses.phi_v.iter().all(|v| v.norm_l2() == 0.0));
        for solver in [SlsSolver::Structured, SlsSolver::Clarabel] {
            let opts = RobustOptions { horizon: 30, solver, ..RobustOptions::default() };
            let design = design_robust(a.as_ref(), c.as_ref(), k.as_ref(), &opts).unwrap();
            let sol = design.solution.unwrap();
            let (recursion, terminal) = equality_residuals(&sol.responses, &a, &c);
            assert!(recursion < 1e-9 && terminal < 1e-9, "n = {n}, {solver:?}: {recursion:e}, {terminal:e}");
            assert!(sol.response_norm <= sol.regularization * (1.0 + 1e-9));
        }
    }
}
