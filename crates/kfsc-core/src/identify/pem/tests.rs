//! Tests of the refinement: gradients, DDLC, monotone cost, the true model, guards.

use super::coords::similarity_tangent;
use super::*;
use crate::simulate::simulate_innovations;
use crate::test_systems::paper;
use faer::mat;

fn two_output() -> InnovationsModel {
    InnovationsModel::new(
        mat![[0.9, 0.3, 0.0], [-0.3, 0.9, 0.0], [0.0, 0.0, 0.6]],
        mat![[1.0, 0.0, 1.0], [0.0, 1.0, 0.5]],
        mat![[0.5, 0.1], [0.0, 0.4], [0.3, 0.0]],
        mat![[1.0, 0.2], [0.2, 0.8]],
    )
    .unwrap()
}

/// A point away from the optimum (so that the gradient is not small), its data and weight.
fn perturbed(truth: &InnovationsModel, seed: u64) -> (Problem, Vec<f64>, Mat<f64>) {
    let y = simulate_innovations(truth, 400, seed, false).unwrap().outputs;
    let problem = Problem::new(&[y.as_ref()], truth.n(), truth.m(), 3);
    let mut theta = pack(truth.a(), truth.c(), truth.k());
    for (i, t) in theta.iter_mut().enumerate() {
        *t += 0.02 * ((i * 7 % 5) as f64 - 2.0);
    }
    assert!(problem.spectral_radius(&theta).unwrap() < 1.0);
    (problem, theta, whitening(truth.r()).unwrap())
}

#[test]
fn the_gradient_matches_finite_differences() {
    // In the full coordinates (Q = I, every entry of A, C, K) and in the DDLC ones.
    for (truth, seed) in [(paper(), 1), (two_output(), 2)] {
        let (n, m) = (truth.n(), truth.m());
        let (problem, theta, whiten) = perturbed(&truth, seed);
        let np = theta.len();
        let full = Mat::<f64>::identity(np, np);
        let ddlc = ddlc_basis(&theta, n, m).unwrap();
        let lin_full = problem.linearise(&theta, whiten.as_ref(), full.as_ref());
        let scale = lin_full.gradient.iter().map(|g| g.abs()).fold(0.0, f64::max);
        for basis in [full.as_ref(), ddlc.as_ref()] {
            let lin = problem.linearise(&theta, whiten.as_ref(), basis);
            assert!((lin.cost - problem.cost(&theta, whiten.as_ref())).abs() < 1e-12 * lin.cost);
            for q in 0..basis.ncols() {
                let h = 1e-6;
                let up: Vec<f64> = theta.iter().enumerate().map(|(p, t)| t + h * basis[(p, q)]).collect();
                let down: Vec<f64> = theta.iter().enumerate().map(|(p, t)| t - h * basis[(p, q)]).collect();
                let fd = (problem.cost(&up, whiten.as_ref()) - problem.cost(&down, whiten.as_ref())) / (2.0 * h);
                assert!(
                    (fd - lin.gradient[q]).abs() < 1e-6 * scale,
                    "m = {m}, direction {q} of {}: analytic {} vs central difference {fd}",
                    basis.ncols(),
                    lin.gradient[q]
                );
            }
        }
    }
}

#[test]
fn the_ddlc_step_is_orthogonal_to_the_similarity_tangent_space() {
    for (truth, seed) in [(paper(), 3), (two_output(), 4)] {
        let (n, m) = (truth.n(), truth.m());
        let (problem, theta, whiten) = perturbed(&truth, seed);
        let np = theta.len();
        let tangent = similarity_tangent(&theta, n, m);
        let tangent_size = tangent.norm_max();
        // V is invariant along the orbit (x^_0 = 0 maps to 0), so the full gradient is
        // orthogonal to every tangent direction: a check of the tangent's formula.
        let full = Mat::<f64>::identity(np, np);
        let g = problem.linearise(&theta, whiten.as_ref(), full.as_ref()).gradient;
        let g_size = g.iter().map(|v| v * v).sum::<f64>().sqrt();
        for j in 0..n * n {
            let along: f64 = (0..np).map(|p| g[p] * tangent[(p, j)]).sum();
            assert!(along.abs() < 1e-9 * g_size * tangent_size * np as f64, "tangent {j}: g' t = {along:e}");
        }
        // An orthonormal basis of the complement, of dimension 2 n m for a minimal model.
        let basis = ddlc_basis(&theta, n, m).unwrap();
        assert_eq!(basis.ncols(), 2 * n * m);
        let gram = basis.transpose() * &basis;
        assert!((&gram - Mat::<f64>::identity(2 * n * m, 2 * n * m)).norm_max() < 1e-12);
        assert!((tangent.transpose() * &basis).norm_max() < 1e-12 * tangent_size);
        // And the Levenberg-Marquardt steps lie in it, at every damping.
        let lin = problem.linearise(&theta, whiten.as_ref(), basis.as_ref());
        for lambda in [0.0, 1e-3, 1.0, 1e3] {
            let step = lm_step(&lin, basis.as_ref(), lambda).unwrap();
            let step_size = step.iter().map(|v| v * v).sum::<f64>().sqrt();
            assert!(step_size > 0.0);
            for j in 0..n * n {
                let along: f64 = (0..np).map(|p| step[p] * tangent[(p, j)]).sum();
                assert!(
                    along.abs() < 1e-12 * step_size * tangent_size * np as f64,
                    "lambda {lambda}, tangent {j}: step' t = {along:e} for |step| = {step_size:e}"
                );
            }
        }
    }
}

/// A non-minimal model (a second state that the output never sees and the innovations never
/// drive) has a rank-deficient similarity tangent: the complement is larger than `2 n m`, of
/// the dimension the tangent's singular values give (an independent rank), and still
/// orthonormal and orthogonal to the tangent.
#[test]
fn the_ddlc_basis_of_a_non_minimal_model_has_the_dimension_of_the_complement() {
    let (n, m) = (2, 1);
    let theta = pack(mat![[0.8, 0.0], [0.0, 0.5]].as_ref(), mat![[1.0, 0.0]].as_ref(), mat![[0.4], [0.0]].as_ref());
    let np = theta.len();
    let tangent = similarity_tangent(&theta, n, m);
    let sv = tangent.singular_values().unwrap();
    let rank = sv.iter().filter(|&&s| s > 1e-10 * sv[0]).count();
    assert!(rank < n * n, "the example must be rank-deficient (rank {rank})");
    let basis = ddlc_basis(&theta, n, m).unwrap();
    assert_eq!(basis.ncols(), np - rank);
    assert!(basis.ncols() > 2 * n * m);
    let gram = basis.transpose() * &basis;
    assert!((&gram - Mat::<f64>::identity(np - rank, np - rank)).norm_max() < 1e-12);
    assert!((tangent.transpose() * &basis).norm_max() < 1e-12 * tangent.norm_max());
}

/// On an exact parabola the step-length correction lands on its minimiser (the defining
/// identity), clamped to `[0.1, 4]`; an ascent direction or a concave profile gives none.
#[test]
fn the_step_length_is_the_minimiser_of_the_parabola_through_the_trial() {
    for (slope, curvature) in [(-2.0, 4.0), (-1.0, 0.7), (-3.0, 2.5), (-0.01, 3.0)] {
        let parabola = |a: f64| 5.0 + a * slope + 0.5 * a * a * curvature;
        let alpha = step_length(parabola(0.0), parabola(1.0), slope).unwrap();
        let exact: f64 = -slope / curvature;
        assert!((alpha - exact.clamp(0.1, 4.0)).abs() < 1e-12, "slope {slope}, curvature {curvature}: {alpha}");
        if (0.1..=4.0).contains(&exact) {
            assert!(parabola(alpha) <= parabola(alpha + 1e-6) && parabola(alpha) <= parabola(alpha - 1e-6));
        }
    }
    assert_eq!(step_length(5.0, 6.0, 1.0), None);
    assert_eq!(step_length(5.0, 3.0, -1.0), None);
}

#[test]
fn the_cost_never_increases() {
    let truth = paper();
    for seed in 0..20 {
        let y = simulate_innovations(&truth, 500, 100 + seed, false).unwrap().outputs;
        let opts = crate::identify::IdentifyOptions {
            refine: crate::identify::Refine::None,
            ..crate::identify::IdentifyOptions::with_order(crate::identify::Order::Fixed(3))
        };
        let id = crate::identify::identify(&[y.as_ref()], &opts).unwrap();
        let (model, report) = refine(&[y.as_ref()], &id.model, &PemOptions::default()).unwrap();
        assert!(report.cost_after <= report.cost_before, "seed {seed}: {report:?}");
        assert!((report.cost_before - 1.0).abs() < 1e-12, "V starts at m = 1: {report:?}");
        assert!(report.log_det_after <= report.log_det_before + 1e-12, "seed {seed}: {report:?}");
        assert!(model.rho_closed_loop().unwrap() < 1.0);
        // The result's R is the residual covariance, and V is its ratio to the start's.
        let r_ratio = model.r()[(0, 0)] / report.log_det_before.exp();
        assert!((r_ratio - report.cost_after).abs() < 1e-9, "{r_ratio} vs {}", report.cost_after);
    }
}

#[test]
fn started_at_the_truth_with_long_data_it_stays_near() {
    // The minimiser of the sample cost is within O(1/sqrt(T)) of the truth; at T = 1e5 the
    // Markov parameters (basis-free) move by a few 1e-3 of their size, R by less.
    for (truth, seed) in [(paper(), 7), (two_output(), 8)] {
        let y = simulate_innovations(&truth, 100_000, seed, false).unwrap().outputs;
        let (model, report) = refine(&[y.as_ref()], &truth, &PemOptions::default()).unwrap();
        assert!(report.cost_after <= report.cost_before);
        let want = crate::identify::markov_parameters(truth.a(), truth.c(), truth.k(), 10);
        let got = crate::identify::markov_parameters(model.a(), model.c(), model.k(), 10);
        let size = want.iter().map(|w| w.norm_max()).fold(0.0, f64::max);
        let err = want.iter().zip(&got).map(|(w, g)| (w - g).norm_max()).fold(0.0, f64::max);
        assert!(err < 2e-2 * size, "Markov error {err:e} of {size}");
        let r_err = (model.r() - truth.r()).norm_max() / truth.r().norm_max();
        assert!(r_err < 1e-2, "R error {r_err:e}");
        // The truth is already near-optimal: the cost falls by O(P / T) only.
        assert!(report.cost_before - report.cost_after < 1e-3 * report.cost_before, "{report:?}");
    }
}

#[test]
fn a_near_unit_pole_zero_cancellation_is_not_taken() {
    // The trial of the accuracy benchmark (arma22, T = 2000, seed 854771084) where an
    // unconstrained PEM moved an eigenvalue of A - K C to 0.9999999 (nearly cancelled by
    // one of A) for a 0.4 % lower cost and a J_output 100x the start's.
    let truth =
        InnovationsModel::new(mat![[1.48, 1.0], [-0.49, 0.0]], mat![[1.0, 0.0]], mat![[1.18], [-0.67]], mat![[1.0]])
            .unwrap();
    let y = simulate_innovations(&truth, 2000, 854_771_084, false).unwrap().outputs;
    let opts = crate::identify::IdentifyOptions::with_order(crate::identify::Order::Fixed(2));
    let start = crate::identify::identify(
        &[y.as_ref()],
        &crate::identify::IdentifyOptions { refine: crate::identify::Refine::None, ..opts },
    )
    .unwrap();
    let id = crate::identify::identify(&[y.as_ref()], &opts).unwrap();
    let rho = id.model.rho_closed_loop().unwrap();
    assert!(rho <= 1.0 - 10.0 / 2000.0 + 1e-12, "rho(A - K C) = {rho}");
    let j = |m: &InnovationsModel| {
        let p = crate::filter::Predictor::Static(crate::filter::design_ce(m).unwrap().predictor);
        let s = crate::evaluate::alignment(&truth, m, None, false, None).unwrap().0;
        crate::evaluate::evaluate(&truth, &p, s.as_ref()).unwrap().j_output
    };
    let (j0, j1) = (j(&start.model), j(&id.model));
    assert!(j1 < 3.0 * j0, "J_output {j1} after PEM against {j0} before");
}

#[test]
fn a_work_cap_too_small_for_one_iteration_returns_the_start() {
    let truth = paper();
    let y = simulate_innovations(&truth, 1000, 4, false).unwrap().outputs;
    let opts = PemOptions { max_work: 1.0, ..PemOptions::default() };
    let (model, report) = refine(&[y.as_ref()], &truth, &opts).unwrap();
    assert_eq!((report.iteration_cap, report.iterations, report.evaluations), (0, 0, 1));
    assert_eq!((model.a(), model.c(), model.k()), (truth.a(), truth.c(), truth.k()));
    assert_eq!(report.cost_before, report.cost_after);
    assert!(!report.converged);
}

#[test]
fn bad_inputs_are_named() {
    let truth = paper();
    let y = Mat::<f64>::zeros(10, 2);
    assert!(matches!(refine(&[y.as_ref()], &truth, &PemOptions::default()), Err(Error::Shape { .. })));
    let y = Mat::<f64>::from_fn(10, 1, |k, _| k as f64);
    let bad = PemOptions { tolerance: f64::NAN, ..PemOptions::default() };
    assert!(matches!(refine(&[y.as_ref()], &truth, &bad), Err(Error::InvalidOption { .. })));
    for v in [f64::NAN, -1.0, f64::INFINITY] {
        let bad = PemOptions { statistical_tolerance: v, ..PemOptions::default() };
        assert!(matches!(refine(&[y.as_ref()], &truth, &bad), Err(Error::InvalidOption { .. })), "{v}");
    }
    let unstable = InnovationsModel::new(mat![[1.5]], mat![[1.0]], mat![[0.1]], mat![[1.0]]).unwrap();
    let y1 = Mat::<f64>::from_fn(10, 1, |k, _| (k as f64).sin());
    assert!(matches!(refine(&[y1.as_ref()], &unstable, &PemOptions::default()), Err(Error::InvalidOption { .. })));
}

/// `Sigma` of [`lagged::lagged_products`] against the direct sum of `z_t z_t'`.
#[test]
fn the_lagged_products_are_the_sample_sums() {
    let truth = two_output();
    let ys: Vec<Mat<f64>> =
        [(40, 11), (25, 12)].iter().map(|&(t, s)| simulate_innovations(&truth, t, s, false).unwrap().outputs).collect();
    let refs: Vec<MatRef<'_, f64>> = ys.iter().map(|y| y.as_ref()).collect();
    // Fewer lags than either record, and more than the shorter one.
    for lags in [7, 30] {
        let (m, burn) = (2, 3);
        let problem = Problem::new(&refs, 3, m, burn);
        let sigma = lagged::lagged_products(&problem, lags);
        let width = (lags + 1) * m;
        let mut direct = Mat::<f64>::zeros(width, width);
        for y in &ys {
            for t in burn..y.nrows() {
                let z = Mat::from_fn(width, 1, |i, _| {
                    let (k, a) = (i / m, i % m);
                    if t >= k {
                        y[(t - k, a)]
                    } else {
                        0.0
                    }
                });
                direct += &z * z.transpose();
            }
        }
        direct *= 1.0 / problem.counted as f64;
        let err = (&sigma - &direct).norm_max();
        assert!(err < 1e-12 * direct.norm_max(), "{lags} lags: {err:e}");
    }
}

/// The lagged cost against the exact recursion's, and its gradient against central differences
/// of itself, in the full and the DDLC coordinates.
#[test]
fn the_lagged_cost_and_gradient_match() {
    for (truth, seed) in [(paper(), 21), (two_output(), 22)] {
        let (n, m) = (truth.n(), truth.m());
        let (problem, theta, whiten) = perturbed(&truth, seed);
        let x_rms = problem.state_rms(&theta);
        let (tail, _) = lagged::Lagged::tails(x_rms, m);
        let need = lagged::lags_needed(&theta, whiten.as_ref(), n, m, tail, 399, 399).unwrap();
        assert!(need < 200, "{need} lags");
        let form = lagged::Lagged::new(&problem, need + 20, x_rms);
        let exact = problem.cost(&theta, whiten.as_ref());
        let approx = form.cost(&theta, whiten.as_ref()).unwrap();
        assert!((exact - approx).abs() < 1e-9 * exact, "exact {exact} vs lagged {approx}");
        // Too few lags held: no answer rather than a wrong one.
        assert!(lagged::Lagged::new(&problem, need / 2, x_rms).cost(&theta, whiten.as_ref()).is_none());
        let np = theta.len();
        let full = Mat::<f64>::identity(np, np);
        let ddlc = ddlc_basis(&theta, n, m).unwrap();
        let exact_lin = problem.linearise(&theta, whiten.as_ref(), ddlc.as_ref());
        for basis in [full.as_ref(), ddlc.as_ref()] {
            let lin = form.linearise(&theta, whiten.as_ref(), basis).unwrap();
            assert!((lin.cost - approx).abs() < 1e-14 * approx);
            let scale = lin.gradient.iter().map(|g| g.abs()).fold(0.0, f64::max);
            for q in 0..basis.ncols() {
                let h = 1e-6;
                let up: Vec<f64> = theta.iter().enumerate().map(|(p, t)| t + h * basis[(p, q)]).collect();
                let down: Vec<f64> = theta.iter().enumerate().map(|(p, t)| t - h * basis[(p, q)]).collect();
                let fd =
                    (form.cost(&up, whiten.as_ref()).unwrap() - form.cost(&down, whiten.as_ref()).unwrap()) / (2.0 * h);
                assert!(
                    (fd - lin.gradient[q]).abs() < 1e-6 * scale,
                    "m = {m}, direction {q} of {}: analytic {} vs central difference {fd}",
                    basis.ncols(),
                    lin.gradient[q]
                );
            }
        }
        // And the same gradient and (up to its earlier truncation) Gauss-Newton matrix as the
        // exact recursions.
        let lin = form.linearise(&theta, whiten.as_ref(), ddlc.as_ref()).unwrap();
        let g_size = exact_lin.gradient.iter().map(|g| g.abs()).fold(0.0, f64::max);
        for (a, b) in lin.gradient.iter().zip(&exact_lin.gradient) {
            assert!((a - b).abs() < 1e-8 * g_size, "gradient {a} vs exact {b}");
        }
        let h_err = (&lin.hessian - &exact_lin.hessian).norm_max() / exact_lin.hessian.norm_max();
        assert!(h_err < 1e-3, "Gauss-Newton matrix relative error {h_err:e}");
    }
}

/// The lagged form and the exact recursions reach the same optimum, and neither increases the
/// exact in-sample cost (the report's `cost_after` is the exact recursion's `V`).
#[test]
fn the_lagged_and_exact_loops_agree() {
    for (truth, seed, samples) in [(paper(), 31, 2000), (two_output(), 32, 2000), (paper(), 33, 500)] {
        let y = simulate_innovations(&truth, samples, seed, false).unwrap().outputs;
        let opts = crate::identify::IdentifyOptions {
            refine: crate::identify::Refine::None,
            ..crate::identify::IdentifyOptions::with_order(crate::identify::Order::Fixed(truth.n()))
        };
        let start = crate::identify::identify(&[y.as_ref()], &opts).unwrap().model;
        // The numerical stop alone: this compares the two forms at one optimum, which the
        // statistical stop (0.03 / N) would leave up to ~1e-4 apart at T = 500.
        let pem = PemOptions { burn_in: 5, statistical_tolerance: 0.0, ..PemOptions::default() };
        let (fast, fast_report) = refine_with(&[y.as_ref()], &start, &pem, true).unwrap();
        let (slow, slow_report) = refine_with(&[y.as_ref()], &start, &pem, false).unwrap();
        assert!(fast_report.cost_after <= fast_report.cost_before, "{fast_report:?}");
        let problem = Problem::new(&[y.as_ref()], truth.n(), truth.m(), 5);
        let whiten = whitening(problem.residual_covariance(&pack(start.a(), start.c(), start.k())).as_ref()).unwrap();
        let exact = problem.cost(&pack(fast.a(), fast.c(), fast.k()), whiten.as_ref());
        assert!((exact - fast_report.cost_after).abs() < 1e-12 * exact, "{exact} vs {fast_report:?}");
        let gap = (fast_report.cost_after - slow_report.cost_after).abs() / slow_report.cost_after;
        assert!(gap < 1e-6, "lagged {fast_report:?} vs exact {slow_report:?}");
        // The same model: Markov parameters (basis-free) agree to the optimum's flatness.
        let want = crate::identify::markov_parameters(slow.a(), slow.c(), slow.k(), 10);
        let got = crate::identify::markov_parameters(fast.a(), fast.c(), fast.k(), 10);
        let size = want.iter().map(|w| w.norm_max()).fold(0.0, f64::max);
        let err = want.iter().zip(&got).map(|(w, g)| (w - g).norm_max()).fold(0.0, f64::max);
        assert!(err < 1e-2 * size, "Markov parameters differ by {err:e} of {size}");
    }
}

/// The start's one-pass statistics equal the two separate passes.
#[test]
fn one_pass_start_statistics_equal_the_separate_passes() {
    for (truth, seed) in [(paper(), 31), (two_output(), 32)] {
        let (problem, theta, _) = perturbed(&truth, seed);
        let (r, x_rms) = problem.residual_covariance_and_state_rms(&theta);
        let r_alone = problem.residual_covariance(&theta);
        assert!((&r - &r_alone).norm_max() <= 1e-14 * r_alone.norm_max());
        let x_alone = problem.state_rms(&theta);
        assert!((x_rms - x_alone).abs() <= 1e-14 * x_alone, "{x_rms} {x_alone}");
        assert!(x_rms > 0.0);
    }
}

/// The fixed-size predictor loop gives bit for bit the general loop's residuals and states.
#[test]
fn the_fixed_size_pass_equals_the_general_one() {
    fn visits(problem: &Problem, theta: &[f64], fixed: bool) -> Vec<f64> {
        let mut out = Vec::new();
        let push = |e: &[f64], x: &[f64]| out.extend(e.iter().chain(x));
        match (fixed, problem.n, problem.m) {
            (false, _, _) => problem.run_any(theta, push),
            (true, 3, 1) => problem.run_fixed::<3, 1>(theta, push),
            (true, 3, 2) => problem.run_fixed::<3, 2>(theta, push),
            _ => unreachable!("the test's systems are 3 x 1 and 3 x 2"),
        }
        out
    }
    for (truth, seed) in [(paper(), 41), (two_output(), 42)] {
        let (problem, theta, _) = perturbed(&truth, seed);
        let general = visits(&problem, &theta, false);
        assert_eq!(general.len(), problem.counted * (truth.n() + truth.m()));
        assert!(general.iter().any(|v| *v != 0.0));
        let fixed = visits(&problem, &theta, true);
        assert!(general.iter().zip(&fixed).all(|(a, b)| a.to_bits() == b.to_bits()));
    }
}

/// The statistical stop ends the loop within a small part of a likelihood unit of the
/// numerical optimum, in fewer evaluations: `N (V_stat - V_num)` far below the spread
/// `sqrt(2 d)` of the likelihood-ratio statistic, on every seed.
#[test]
fn the_statistical_stop_is_within_a_fraction_of_a_likelihood_unit() {
    let (mut evals_stat, mut evals_num, mut worst) = (0, 0, 0.0f64);
    for (truth, samples) in [(paper(), 500), (two_output(), 500), (paper(), 2000)] {
        for seed in 0..10 {
            let y = simulate_innovations(&truth, samples, 700 + seed, false).unwrap().outputs;
            let opts = crate::identify::IdentifyOptions {
                refine: crate::identify::Refine::None,
                ..crate::identify::IdentifyOptions::with_order(crate::identify::Order::Fixed(truth.n()))
            };
            let start = crate::identify::identify(&[y.as_ref()], &opts).unwrap().model;
            let stat = PemOptions { burn_in: 5, ..PemOptions::default() };
            let num = PemOptions { statistical_tolerance: 0.0, ..stat };
            let (_, a) = refine(&[y.as_ref()], &start, &stat).unwrap();
            let (_, b) = refine(&[y.as_ref()], &start, &num).unwrap();
            let counted = (samples - 5) as f64;
            let gap = counted * (a.cost_after - b.cost_after);
            worst = worst.max(gap);
            assert!(a.converged && b.converged, "{a:?} {b:?}");
            assert!(gap < 0.5, "n = {}, T = {samples}, seed {seed}: N dV = {gap} ({a:?} vs {b:?})", truth.n());
            evals_stat += a.evaluations;
            evals_num += b.evaluations;
        }
    }
    println!("worst N dV {worst:.3}, evaluations {evals_stat} against {evals_num}");
    assert!(evals_stat < evals_num, "{evals_stat} evaluations against {evals_num}");
}

/// A slow descent is not cut short by the statistical stop: on this trial of the accuracy
/// benchmark (paper, T = 500, trial 1, seed 812025130) a statistical test of each accepted
/// step's decrease stopped after 2 steps, 1.2 likelihood units short of the optimum the
/// numerical stop reaches in 10 (`J_output` 0.77 against 0.69); the statistical threshold
/// applies to the Gauss-Newton model's predicted remaining decrease only.
#[test]
fn the_statistical_stop_does_not_cut_a_slow_descent_short() {
    let truth = paper();
    let y = simulate_innovations(&truth, 500, 812_025_130, false).unwrap().outputs;
    let opts = crate::identify::IdentifyOptions {
        refine: crate::identify::Refine::None,
        ..crate::identify::IdentifyOptions::with_order(crate::identify::Order::Fixed(3))
    };
    let start = crate::identify::identify(&[y.as_ref()], &opts).unwrap().model;
    let stat = PemOptions { burn_in: 5, ..PemOptions::default() };
    let num = PemOptions { statistical_tolerance: 0.0, ..stat };
    let (_, a) = refine(&[y.as_ref()], &start, &stat).unwrap();
    let (_, b) = refine(&[y.as_ref()], &start, &num).unwrap();
    let gap = 495.0 * (a.cost_after - b.cost_after);
    assert!(gap < 0.1, "N dV = {gap}: {a:?} vs {b:?}");
}
