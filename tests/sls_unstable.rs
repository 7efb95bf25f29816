//! Problem (7) on unstable identified models (issue 12), against a dense reference written
//! here: every entry of `Phi_w` and `Phi_v` is a variable and the FIR equalities are the rows
//! of one matrix `E` (`Phi_w,1 = I`, the recursion, the terminal constraint), with no
//! elimination and no recursion shared with the library.
//!
//! * `C_min`: the least-norm solution of `E x = f_i` for each row `i`, from a QR
//!   factorisation of `E'`.
//! * Optimality: at the multiplier `mu` the library reports, the minimiser of
//!   `||D x||^2 + mu ||x||^2` subject to `E x = f_i` (`D x` the deviations `Phi_w,t K + Phi_v,t`)
//!   from one dense KKT solve. With the library's norm equal to `C` (or `mu = 0` and the norm
//!   below it), these are the KKT conditions of (7), so agreement proves optimality.
//! * The Clarabel solver (`SlsSolver::Clarabel`) against the same KKT solution.

use faer::linalg::solvers::Solve;
use faer::{mat, Mat};
use kfsc_core::linalg::spectral_radius;
use kfsc_core::sls::{c_min, design_robust, FirResponses, RobustOptions, SlsSolver};

/// The issue's model: `rho(A^) = l`.
fn issue_model(l: f64) -> (Mat<f64>, Mat<f64>, Mat<f64>) {
    (mat![[l, 1.0, 0.0], [0.0, 0.9, 1.0], [0.0, 0.0, 0.5]], mat![[1.0, 0.5, 0.2]], mat![[0.3], [0.2], [0.1]])
}

/// Two outputs, `rho(A^) = l`.
fn two_output_model(l: f64) -> (Mat<f64>, Mat<f64>, Mat<f64>) {
    (
        mat![[l, 0.3, 0.0], [-0.2, 0.6, 0.4], [0.1, 0.0, -0.5]],
        mat![[1.0, 0.0, 0.5], [0.0, 1.0, -0.3]],
        mat![[0.4, 0.1], [0.0, 0.3], [0.2, -0.1]],
    )
}

/// One row's variables `x = [w_1 .. w_T, v_1 .. v_T]` (row vectors, flattened) and the maps
/// `E` (FIR equalities, `E x = f_i` with `f_i = [e_i; 0]`) and `D` (deviations).
struct Dense {
    n: usize,
    m: usize,
    horizon: usize,
    e: Mat<f64>,
    d: Mat<f64>,
}

impl Dense {
    fn new(a: &Mat<f64>, c: &Mat<f64>, k: &Mat<f64>, horizon: usize) -> Self {
        let (n, m) = (a.nrows(), c.nrows());
        let vars = (n + m) * horizon;
        let w = |t: usize, j: usize| t * n + j;
        let v = |t: usize, j: usize| n * horizon + t * m + j;
        let mut e = Mat::zeros(n * (horizon + 1), vars);
        for j in 0..n {
            e[(j, w(0, j))] = 1.0;
        }
        for t in 0..horizon {
            // Row block t + 1: w_{t+1} - w_t A - v_t C = 0 (w_{T+1} = 0: the terminal constraint).
            for j in 0..n {
                let r = n * (t + 1) + j;
                if t + 1 < horizon {
                    e[(r, w(t + 1, j))] = 1.0;
                }
                for q in 0..n {
                    e[(r, w(t, q))] -= a[(q, j)];
                }
                for l in 0..m {
                    e[(r, v(t, l))] -= c[(l, j)];
                }
            }
        }
        let mut d = Mat::zeros(m * horizon, vars);
        for t in 0..horizon {
            for j in 0..m {
                d[(t * m + j, v(t, j))] = 1.0;
                for q in 0..n {
                    d[(t * m + j, w(t, q))] = k[(q, j)];
                }
            }
        }
        Self { n, m, horizon, e, d }
    }

    /// The right-hand sides `f_i` as columns.
    fn rhs(&self) -> Mat<f64> {
        Mat::from_fn(self.e.nrows(), self.n, |r, i| if r == i { 1.0 } else { 0.0 })
    }

    /// Row `i` of the responses from column `i` of `x`.
    fn responses(&self, x: &Mat<f64>) -> FirResponses {
        let (n, m, horizon) = (self.n, self.m, self.horizon);
        FirResponses {
            phi_w: (0..horizon).map(|t| Mat::from_fn(n, n, |i, j| x[(t * n + j, i)])).collect(),
            phi_v: (0..horizon).map(|t| Mat::from_fn(n, m, |i, j| x[(n * horizon + t * m + j, i)])).collect(),
        }
    }

    /// Least-norm solutions of `E x = f_i`: `E' = Q R` gives `x = Q R^{-T} f`.
    fn least_norm(&self) -> FirResponses {
        let et = self.e.transpose().to_owned();
        let qr = et.qr();
        let r = qr.thin_R().to_owned();
        let mut y = self.rhs();
        faer::linalg::triangular_solve::solve_lower_triangular_in_place(r.transpose(), y.as_mut(), faer::Par::Seq);
        self.responses(&(qr.compute_thin_Q() * y))
    }

    /// Minimisers of `||D x||^2 + mu ||x||^2` subject to `E x = f_i`, from the KKT system.
    fn lagrangian(&self, mu: f64) -> FirResponses {
        let (vars, eq) = (self.e.ncols(), self.e.nrows());
        let h = self.d.transpose() * &self.d + Mat::<f64>::identity(vars, vars) * mu;
        let kkt = Mat::from_fn(vars + eq, vars + eq, |r, q| match (r < vars, q < vars) {
            (true, true) => h[(r, q)],
            (true, false) => self.e[(q - vars, r)],
            (false, true) => self.e[(r - vars, q)],
            (false, false) => 0.0,
        });
        let f = self.rhs();
        let rhs = Mat::from_fn(vars + eq, self.n, |r, i| if r < vars { 0.0 } else { f[(r - vars, i)] });
        let x = kkt.partial_piv_lu().solve(&rhs);
        self.responses(&Mat::from_fn(vars, self.n, |r, i| x[(r, i)]))
    }
}

fn distance(x: &FirResponses, y: &FirResponses) -> f64 {
    let d = x.phi_w.iter().zip(&y.phi_w).chain(x.phi_v.iter().zip(&y.phi_v));
    d.map(|(p, q)| (p - q).squared_norm_l2()).sum::<f64>().sqrt()
}

fn terminal(r: &FirResponses, a: &Mat<f64>, c: &Mat<f64>) -> f64 {
    let last = r.phi_w.len() - 1;
    (&r.phi_w[last] * a + &r.phi_v[last] * c).norm_l2()
}

fn check(a: &Mat<f64>, c: &Mat<f64>, k: &Mat<f64>, horizon: usize) {
    let label = format!("rho(A) = {:.3}, m = {}, T = {horizon}", spectral_radius(a.as_ref()).unwrap(), c.nrows());
    let dense = Dense::new(a, c, k, horizon);
    let scale = a.norm_l2() + c.norm_l2();

    let least = c_min(a.as_ref(), c.as_ref(), horizon).unwrap();
    let reference = dense.least_norm();
    let ref_c_min = reference.response_norm();
    assert!((least.c_min - ref_c_min).abs() < 1e-10 * ref_c_min, "{label}: C_min {} vs {ref_c_min}", least.c_min);
    assert!(distance(&least.responses, &reference) < 1e-8 * ref_c_min, "{label}: least-norm responses differ");
    let (ours, theirs) = (terminal(&least.responses, a, c), terminal(&reference, a, c));
    assert!(ours < 1e-12 * scale * ref_c_min, "{label}: C_min terminal residual {ours:e} (reference {theirs:e})");

    let opts = RobustOptions { horizon, ..RobustOptions::default() };
    let design = design_robust(a.as_ref(), c.as_ref(), k.as_ref(), &opts).unwrap();
    let sol = design.solution.unwrap();
    assert_eq!(design.c_min, least.c_min);
    let mu = sol.multiplier;
    assert!(mu.is_finite() && mu >= 0.0, "{label}: multiplier {mu}");
    // Complementary slackness: the bound is active, or the multiplier is zero.
    if mu > 0.0 {
        let slack = (sol.response_norm / sol.regularization - 1.0).abs();
        assert!(slack < 1e-9, "{label}: mu = {mu} but the norm misses the bound by {slack:e}");
    } else {
        assert!(sol.response_norm <= sol.regularization);
    }
    let reference = dense.lagrangian(mu);
    let size = reference.response_norm();
    let d = distance(&sol.responses, &reference);
    assert!(d < 1e-8 * size, "{label}: responses differ from the KKT solution by {d:e} (mu = {mu})");
    let ref_obj = reference.deviation_norm(k.as_ref());
    assert!(
        (sol.objective - ref_obj).abs() < 1e-9 * ref_obj.max(1e-6),
        "{label}: objective {} vs {ref_obj}",
        sol.objective
    );
    let (ours, theirs) = (terminal(&sol.responses, a, c), terminal(&reference, a, c));
    assert!(ours < 1e-12 * scale * size, "{label}: terminal residual {ours:e} (reference {theirs:e})");
    assert!(sol.checks.terminal_residual < 1e-12 && sol.checks.recursion_residual < 1e-12, "{label}: {:?}", sol.checks);
}

#[test]
fn issue_cases_match_the_dense_reference() {
    // l = 2.9 is left out: its mode 0.9 is unobservable (C v = 0), so no FIR response exists
    // (checked in the next test).
    for l in [1.7, 2.5, 2.8, 3.0, 5.0, 10.0] {
        let (a, c, k) = issue_model(l);
        for horizon in [30, 60, 200] {
            check(&a, &c, &k, horizon);
        }
    }
}

#[test]
fn two_output_unstable_models_match_the_dense_reference() {
    for l in [1.5, 4.0, 10.0] {
        let (a, c, k) = two_output_model(l);
        for horizon in [30, 200] {
            check(&a, &c, &k, horizon);
        }
    }
}

/// The Clarabel solver (the explicit SOCP) against the dense KKT solution at the structured
/// solver's multiplier, the exact optimum: the same objective to `1e-6`, feasible, and
/// responses close to the optimum.
fn check_clarabel(a: &Mat<f64>, c: &Mat<f64>, k: &Mat<f64>, horizon: usize, factor: Option<f64>) {
    let label = format!(
        "Clarabel, rho(A) = {:.3}, m = {}, T = {horizon}, factor {factor:?}",
        spectral_radius(a.as_ref()).unwrap(),
        c.nrows()
    );
    let least = c_min(a.as_ref(), c.as_ref(), horizon).unwrap().c_min;
    let regularization = factor.map_or(10.0, |f| f * least);
    let opts = RobustOptions { horizon, regularization, ..RobustOptions::default() };
    let structured = design_robust(a.as_ref(), c.as_ref(), k.as_ref(), &opts).unwrap().solution.unwrap();
    let clarabel = RobustOptions { solver: SlsSolver::Clarabel, ..opts };
    let sol = design_robust(a.as_ref(), c.as_ref(), k.as_ref(), &clarabel).unwrap().solution.unwrap();
    assert_eq!(sol.solver, SlsSolver::Clarabel);
    assert_eq!(sol.regularization, structured.regularization, "{label}: the same policy");
    let reference = Dense::new(a, c, k, horizon).lagrangian(structured.multiplier);
    let ref_obj = reference.deviation_norm(k.as_ref());
    assert!(
        (sol.objective - ref_obj).abs() <= 1e-6 * ref_obj.max(1e-3),
        "{label}: objective {} vs dense {ref_obj}",
        sol.objective
    );
    assert!(sol.response_norm <= sol.regularization * (1.0 + 1e-9), "{label}: {}", sol.response_norm);
    let scale = a.norm_l2() + c.norm_l2();
    let t = terminal(&sol.responses, a, c);
    assert!(t <= 1e-9 * scale * sol.response_norm, "{label}: terminal residual {t:e}");
    let d = distance(&sol.responses, &reference) / reference.response_norm();
    assert!(d < 1e-4, "{label}: responses {d:e} from the KKT solution (relative)");
    eprintln!("{label}: objective {} vs {ref_obj}, distance {d:e}, {:?}", sol.objective, sol.status);
}

#[test]
fn clarabel_solver_matches_the_dense_reference() {
    for factor in [None, Some(1.001), Some(1.2)] {
        for l in [0.7, 2.5, 5.0] {
            let (a, c, k) = issue_model(l);
            for horizon in [30, 60] {
                check_clarabel(&a, &c, &k, horizon, factor);
            }
        }
        for l in [0.7, 1.5, 4.0] {
            let (a, c, k) = two_output_model(l);
            check_clarabel(&a, &c, &k, 30, factor);
        }
    }
}

#[test]
fn unobservable_mode_has_no_fir_response() {
    let (a, c, k) = issue_model(2.9);
    for horizon in [30, 60, 200] {
        let got = design_robust(a.as_ref(), c.as_ref(), k.as_ref(), &RobustOptions { horizon, ..Default::default() });
        assert!(matches!(got, Err(kfsc_core::Error::HorizonTooShort { .. })), "T = {horizon}: {got:?}");
    }
}

#[test]
fn a_paper_trial_the_old_formulation_failed_on_matches_the_dense_reference() {
    // Sample length 500, trial seed 2 (p = f = 5, MOESP): rho(A^) = 4.77. The eliminated
    // formulation reported "blocks overflow" at T_h = 30 and 60.
    use kfsc_core::{identify, simulate, IdentifyOptions, InnovationsModel, Order, SystemModel, Weighting};
    let paper = InnovationsModel::new(
        mat![[0.8, 1.0, 0.0], [0.0, 0.9, 1.0], [0.0, 0.0, 0.9]],
        mat![[1.0, 0.0, 0.0]],
        mat![[1.5320], [0.9401], [0.1923]],
        mat![[10.6414]],
    )
    .unwrap();
    let y = simulate::simulate(&SystemModel::Innovations(paper), 500, 2, false).unwrap().outputs;
    let opts =
        IdentifyOptions { past: 5, future: 5, weighting: Weighting::Moesp, ..IdentifyOptions::paper(Order::Fixed(3)) };
    let model = identify(&[y.as_ref()], &opts).unwrap().model;
    let (a, c, k) = (model.a().to_owned(), model.c().to_owned(), model.k().to_owned());
    assert!(spectral_radius(a.as_ref()).unwrap() > 4.0);
    for horizon in [30, 60] {
        check(&a, &c, &k, horizon);
    }
}
