//! Tests of the refinement with measured inputs: gradients, the tangent space, monotone
//! cost, the true model, `D = 0` held, agreement with the output-only recursions, and the
//! input response after refinement.

use faer::{Mat, MatRef};

use super::super::coords::Layout;
use super::super::lagged::{self, Lagged};
use super::super::recursion::Problem;
use super::super::{refine, refine_general, refine_with_inputs, whitening, PemOptions};
use crate::identify::{identify_with_inputs, markov_parameters, IdentifyOptions, InputOptions, Order, Refine};
use crate::model::{InnovationsModel, SystemModel};
use crate::simulate::simulate_with_inputs;

use crate::test_systems::{mimo_with_inputs as mimo, siso_with_input as siso, white_input as white};

fn data(truth: &InnovationsModel, t: usize, seed: u64) -> (Mat<f64>, Mat<f64>) {
    let u = white(t, truth.inputs(), seed);
    let y = simulate_with_inputs(&SystemModel::Innovations(truth.clone()), u.as_ref(), seed, false).unwrap().outputs;
    (y, u)
}

fn layout(truth: &InnovationsModel, feedthrough: bool) -> Layout {
    Layout { n: truth.n(), m: truth.m(), mu: truth.inputs(), feedthrough }
}

/// A point away from the optimum, its problem and weight.
fn perturbed(truth: &InnovationsModel, feedthrough: bool, seed: u64) -> (Problem, Vec<f64>, Mat<f64>) {
    let (y, u) = data(truth, 400, seed);
    let problem = Problem::with_inputs(&[y.as_ref()], &[u.as_ref()], truth.n(), truth.m(), feedthrough, 3);
    let lay = layout(truth, feedthrough);
    let mut theta = lay.pack(truth.a(), truth.c(), truth.k(), truth.b(), truth.d());
    for (i, t) in theta.iter_mut().enumerate() {
        *t += 0.02 * ((i * 7 % 5) as f64 - 2.0);
    }
    assert!(problem.spectral_radius(&theta).unwrap() < 1.0);
    (problem, theta, whitening(truth.r()).unwrap())
}

/// The starting model of identification with inputs (the covariance route, no refinement);
/// `None` where the subspace step fails (since `B, D` of an `A^` with `rho(A^) >= 1` come
/// from the state-sequence route, no seed of the tests does).
fn try_subspace(
    y: MatRef<'_, f64>,
    u: MatRef<'_, f64>,
    n: usize,
    feedthrough: bool,
) -> Option<crate::identify::IdentifiedModel> {
    let opts =
        IdentifyOptions { past: 6, future: 6, refine: Refine::None, ..IdentifyOptions::with_order(Order::Fixed(n)) };
    identify_with_inputs(&[y], &[u], &opts, &InputOptions { feedthrough, ..InputOptions::default() }).ok()
}

fn subspace(y: MatRef<'_, f64>, u: MatRef<'_, f64>, n: usize, feedthrough: bool) -> crate::identify::IdentifiedModel {
    try_subspace(y, u, n, feedthrough).unwrap()
}

#[test]
fn the_gradient_with_inputs_matches_finite_differences() {
    // Full coordinates (every entry of A, C, K, B, D) and DDLC; with and without D.
    for (truth, feedthrough, seed) in [(siso(), true, 1), (mimo(true), true, 2), (mimo(false), false, 3)] {
        let (problem, theta, whiten) = perturbed(&truth, feedthrough, seed);
        let np = theta.len();
        assert_eq!(np, layout(&truth, feedthrough).len());
        let full = Mat::<f64>::identity(np, np);
        let ddlc = problem.basis(&theta).unwrap();
        let scale = problem
            .linearise(&theta, whiten.as_ref(), full.as_ref())
            .gradient
            .iter()
            .map(|g| g.abs())
            .fold(0.0, f64::max);
        assert!(scale > 1e-3, "the point is not away from the optimum: |g| = {scale:e}");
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
                    "m = {}, m_u = {}, direction {q} of {}: analytic {} vs central difference {fd}",
                    truth.m(),
                    truth.inputs(),
                    basis.ncols(),
                    lin.gradient[q]
                );
            }
        }
    }
}

#[test]
fn the_cost_is_flat_along_the_similarity_tangent_with_inputs() {
    for (truth, feedthrough, seed) in [(siso(), true, 4), (mimo(false), false, 5)] {
        let (n, m, mu) = (truth.n(), truth.m(), truth.inputs());
        let (problem, theta, whiten) = perturbed(&truth, feedthrough, seed);
        let lay = layout(&truth, feedthrough);
        let tangent = lay.similarity_tangent(&theta);
        let np = theta.len();
        let full = Mat::<f64>::identity(np, np);
        let g = problem.linearise(&theta, whiten.as_ref(), full.as_ref()).gradient;
        let g_size = g.iter().map(|v| v * v).sum::<f64>().sqrt();
        let t_size = tangent.norm_max();
        for j in 0..n * n {
            let along: f64 = (0..np).map(|p| g[p] * tangent[(p, j)]).sum();
            assert!(along.abs() < 1e-9 * g_size * t_size * np as f64, "tangent {j}: g' t = {along:e}");
        }
        // The complement: orthonormal, of dimension 2 n m + n m_u (+ m m_u).
        let basis = problem.basis(&theta).unwrap();
        let want = 2 * n * m + n * mu + if feedthrough { m * mu } else { 0 };
        assert_eq!(basis.ncols(), want);
        assert!((basis.transpose() * &basis - Mat::<f64>::identity(want, want)).norm_max() < 1e-12);
        assert!((tangent.transpose() * &basis).norm_max() < 1e-12 * t_size);
    }
}

/// With `B = 0` and `D = 0` the input predictor is the output-only one: the same cost and the
/// same gradient along `(A, C, K)` from the two independent codes.
#[test]
fn with_zero_input_matrices_the_input_predictor_is_the_output_only_one() {
    let truth = mimo(true);
    let (n, m) = (truth.n(), truth.m());
    let (y, u) = data(&truth, 300, 6);
    let with = Problem::with_inputs(&[y.as_ref()], &[u.as_ref()], n, m, true, 2);
    let without = Problem::new(&[y.as_ref()], n, m, 2);
    let zero = Mat::<f64>::zeros(n, 2);
    let lay = layout(&truth, true);
    let theta = lay.pack(truth.a(), truth.c(), truth.k(), zero.as_ref(), Mat::<f64>::zeros(m, 2).as_ref());
    let head = n * n + 2 * n * m;
    let whiten = whitening(truth.r()).unwrap();
    let (a, b) = (with.cost(&theta, whiten.as_ref()), without.cost(&theta[..head], whiten.as_ref()));
    assert!((a - b).abs() < 1e-12 * b, "{a} vs {b}");
    let basis = Mat::<f64>::from_fn(theta.len(), head, |i, j| if i == j { 1.0 } else { 0.0 });
    let ga = with.linearise(&theta, whiten.as_ref(), basis.as_ref()).gradient;
    let gb = without.linearise(&theta[..head], whiten.as_ref(), Mat::<f64>::identity(head, head).as_ref()).gradient;
    let size = gb.iter().map(|g| g.abs()).fold(0.0, f64::max);
    for (p, (x, z)) in ga.iter().zip(&gb).enumerate() {
        assert!((x - z).abs() < 1e-10 * size, "entry {p}: {x} vs {z}");
    }
}

#[test]
fn the_cost_with_inputs_never_increases() {
    let truth = siso();
    let mut used = 0;
    for seed in 0..20 {
        let (y, u) = data(&truth, 500, 100 + seed);
        let Some(start) = try_subspace(y.as_ref(), u.as_ref(), 3, true) else { continue };
        let start = start.model;
        used += 1;
        let opts = PemOptions { burn_in: 6, ..PemOptions::default() };
        let (model, report) = refine_with_inputs(&[y.as_ref()], &[u.as_ref()], &start, true, &opts).unwrap();
        assert!(report.cost_after <= report.cost_before, "seed {seed}: {report:?}");
        assert!((report.cost_before - 1.0).abs() < 1e-12, "V starts at m = 1: {report:?}");
        assert!(report.iterations > 0, "seed {seed}: {report:?}");
        assert!(model.rho_closed_loop().unwrap() < 1.0);
        assert_eq!(model.inputs(), 1);
        let r_ratio = model.r()[(0, 0)] / report.log_det_before.exp();
        assert!((r_ratio - report.cost_after).abs() < 1e-9, "{r_ratio} vs {}", report.cost_after);
    }
    assert!(used >= 15, "the subspace step failed on {} of 20 seeds", 20 - used);
}

/// Started at the truth with long data it stays near: the input response `D, C A^k B` and
/// the noise response `C A^k K` move by a few 1e-3 of their size at `T = 1e5`.
#[test]
fn started_at_the_truth_with_inputs_it_stays_near() {
    for (truth, feedthrough, seed) in [(siso(), true, 7), (mimo(false), false, 8)] {
        let (y, u) = data(&truth, 100_000, seed);
        let (model, report) =
            refine_with_inputs(&[y.as_ref()], &[u.as_ref()], &truth, feedthrough, &PemOptions::default()).unwrap();
        assert!(report.cost_after <= report.cost_before);
        assert!(report.cost_before - report.cost_after < 1e-3 * report.cost_before, "{report:?}");
        for (want_b, got_b) in [(truth.k(), model.k()), (truth.b(), model.b())] {
            let want = markov_parameters(truth.a(), truth.c(), want_b, 10);
            let got = markov_parameters(model.a(), model.c(), got_b, 10);
            let size = want.iter().map(|w| w.norm_max()).fold(0.0, f64::max);
            let err = want.iter().zip(&got).map(|(w, g)| (w - g).norm_max()).fold(0.0, f64::max);
            assert!(err < 2e-2 * size, "Markov error {err:e} of {size}");
        }
        assert!((model.d() - truth.d()).norm_max() < 2e-2, "D {:?}", model.d());
        let r_err = (model.r() - truth.r()).norm_max() / truth.r().norm_max();
        assert!(r_err < 1e-2, "R error {r_err:e}");
    }
}

#[test]
fn without_feedthrough_d_stays_exactly_zero() {
    let truth = mimo(false);
    let (y, u) = data(&truth, 1000, 9);
    let id = subspace(y.as_ref(), u.as_ref(), 3, false);
    assert_eq!(id.model.d().norm_max(), 0.0);
    let (model, report) =
        refine_with_inputs(&[y.as_ref()], &[u.as_ref()], &id.model, false, &PemOptions::default()).unwrap();
    assert!(report.iterations > 0 && report.cost_after < report.cost_before, "{report:?}");
    let d = model.d();
    assert!((0..2).all(|i| (0..2).all(|j| d[(i, j)].to_bits() == 0)), "D {d:?}");
    assert!((model.b() - id.model.b()).norm_max() > 0.0, "B moved");
    // A start with D != 0 and feedthrough = false is refused, naming it.
    let e = refine_with_inputs(&[y.as_ref()], &[u.as_ref()], &mimo(true), false, &PemOptions::default()).unwrap_err();
    assert!(e.to_string().contains("start"), "{e}");
}

/// Over seeds, the input response `D, C A^k B` after refinement is no worse than before it:
/// the mean error over 20 seeds at T = 500 and 2000 (SISO with `D`, 2x2 without).
#[test]
fn the_input_response_after_refinement_is_no_worse_on_average() {
    let error = |truth: &InnovationsModel, m: &InnovationsModel| {
        let want = markov_parameters(truth.a(), truth.c(), truth.b(), 15);
        let got = markov_parameters(m.a(), m.c(), m.b(), 15);
        let markov: f64 = want.iter().zip(&got).map(|(w, g)| (w - g).squared_norm_l2()).sum();
        (markov + (truth.d() - m.d()).squared_norm_l2()).sqrt()
    };
    for (truth, feedthrough) in [(siso(), true), (mimo(false), false)] {
        for t in [500, 2000] {
            let (mut before, mut after, mut used) = (0.0, 0.0, 0);
            for seed in 0..20 {
                let (y, u) = data(&truth, t, 1000 + seed);
                let Some(start) = try_subspace(y.as_ref(), u.as_ref(), 3, feedthrough) else { continue };
                let start = start.model;
                used += 1;
                let opts = PemOptions { burn_in: 6, ..PemOptions::default() };
                let (model, _) = refine_with_inputs(&[y.as_ref()], &[u.as_ref()], &start, feedthrough, &opts).unwrap();
                before += error(&truth, &start);
                after += error(&truth, &model);
            }
            assert!(used >= 15, "the subspace step failed on {} of 20 seeds", 20 - used);
            let n = used as f64;
            assert!(
                after <= before,
                "m = {}, T = {t}: mean error {} after against {} before",
                truth.m(),
                after / n,
                before / n
            );
            eprintln!(
                "m = {}, T = {t}: mean input-response error {} before, {} after ({used} seeds)",
                truth.m(),
                before / n,
                after / n
            );
        }
    }
}

#[test]
fn bad_arguments_with_inputs_are_named() {
    let truth = siso();
    let (y, u) = data(&truth, 200, 10);
    let opts = PemOptions::default();
    // The output-only entry refuses a model with inputs; the input one a model without.
    assert!(refine(&[y.as_ref()], &truth, &opts).unwrap_err().to_string().contains("refine_with_inputs"));
    let plain =
        InnovationsModel::new(truth.a().to_owned(), truth.c().to_owned(), truth.k().to_owned(), truth.r().to_owned())
            .unwrap();
    assert!(refine_with_inputs(&[y.as_ref()], &[u.as_ref()], &plain, true, &opts).is_err());
    let e = refine_with_inputs(&[y.as_ref()], &[u.as_ref().subrows(0, 199)], &truth, true, &opts).unwrap_err();
    assert!(e.to_string().contains('u'), "{e}");
    let e = refine_with_inputs(&[y.as_ref()], &[u.as_ref(), u.as_ref()], &truth, true, &opts).unwrap_err();
    assert!(e.to_string().contains("inputs"), "{e}");
    let mut nan = u.clone();
    nan[(5, 0)] = f64::NAN;
    assert!(refine_with_inputs(&[y.as_ref()], &[nan.as_ref()], &truth, true, &opts).is_err());
}

/// The lagged form with inputs against the exact recursions: cost, gradient (also against
/// central differences of itself) and Gauss-Newton matrix, SISO with `D` and 2x2 without.
#[test]
fn the_lagged_form_with_inputs_matches_the_exact_recursions() {
    for (truth, feedthrough, seed) in [(siso(), true, 21), (mimo(false), false, 22)] {
        let (n, m) = (truth.n(), truth.m());
        let (problem, theta, whiten) = perturbed(&truth, feedthrough, seed);
        let (_, x_rms) = problem.residual_covariance_and_state_rms(&theta);
        let (tail, _) = Lagged::tails(x_rms, m);
        let need = lagged::lags_needed(&theta, whiten.as_ref(), n, m, tail, 399, 399).unwrap();
        assert!(need < 200, "{need} lags");
        let form = Lagged::new(&problem, need + 20, x_rms);
        let exact = problem.cost(&theta, whiten.as_ref());
        let approx = form.cost(&theta, whiten.as_ref()).unwrap();
        assert!((exact - approx).abs() < 1e-9 * exact, "exact {exact} vs lagged {approx}");
        assert!(Lagged::new(&problem, need / 2, x_rms).cost(&theta, whiten.as_ref()).is_none());
        let np = theta.len();
        let full = Mat::<f64>::identity(np, np);
        let ddlc = problem.basis(&theta).unwrap();
        for basis in [full.as_ref(), ddlc.as_ref()] {
            let lin = form.linearise(&theta, whiten.as_ref(), basis).unwrap();
            let exact_lin = problem.linearise(&theta, whiten.as_ref(), basis);
            let scale = exact_lin.gradient.iter().map(|g| g.abs()).fold(0.0, f64::max);
            for (q, (a, b)) in lin.gradient.iter().zip(&exact_lin.gradient).enumerate() {
                assert!((a - b).abs() < 1e-8 * scale, "direction {q}: lagged {a} vs exact {b}");
                let h = 1e-6;
                let up: Vec<f64> = theta.iter().enumerate().map(|(p, t)| t + h * basis[(p, q)]).collect();
                let down: Vec<f64> = theta.iter().enumerate().map(|(p, t)| t - h * basis[(p, q)]).collect();
                let fd =
                    (form.cost(&up, whiten.as_ref()).unwrap() - form.cost(&down, whiten.as_ref()).unwrap()) / (2.0 * h);
                assert!((fd - a).abs() < 1e-6 * scale, "direction {q}: lagged {a} vs central difference {fd}");
            }
            let h_err = (&lin.hessian - &exact_lin.hessian).norm_max() / exact_lin.hessian.norm_max();
            assert!(h_err < 1e-3, "Gauss-Newton matrix relative error {h_err:e}");
        }
    }
}

/// With inputs the lagged and the exact loops reach the same optimum, and the lagged one's
/// reported cost is the exact recursion's.
#[test]
fn the_lagged_and_exact_loops_with_inputs_agree() {
    for (truth, feedthrough, seed) in [(siso(), true, 31), (mimo(false), false, 32)] {
        let (y, u) = data(&truth, 2000, seed);
        let start = subspace(y.as_ref(), u.as_ref(), 3, feedthrough).model;
        let pem = PemOptions { burn_in: 6, ..PemOptions::default() };
        let inputs = [u.as_ref()];
        let run = |lagged| refine_general(&[y.as_ref()], Some((&inputs, feedthrough)), &start, &pem, lagged).unwrap();
        let ((fast, fast_report), (slow, slow_report)) = (run(true), run(false));
        assert!(fast_report.cost_after <= fast_report.cost_before, "{fast_report:?}");
        let gap = (fast_report.cost_after - slow_report.cost_after).abs() / slow_report.cost_after;
        assert!(gap < 1e-6, "lagged {fast_report:?} vs exact {slow_report:?}");
        let lay = layout(&truth, feedthrough);
        let problem = Problem::with_inputs(&[y.as_ref()], &inputs, 3, truth.m(), feedthrough, 6);
        let theta0 = lay.pack(start.a(), start.c(), start.k(), start.b(), start.d());
        let whiten = whitening(problem.residual_covariance(&theta0).as_ref()).unwrap();
        let exact = problem.cost(&lay.pack(fast.a(), fast.c(), fast.k(), fast.b(), fast.d()), whiten.as_ref());
        assert!((exact - fast_report.cost_after).abs() < 1e-12 * exact, "{exact} vs {fast_report:?}");
        for (x, z) in [(fast.b(), slow.b()), (fast.k(), slow.k())] {
            let want = markov_parameters(slow.a(), slow.c(), z, 10);
            let got = markov_parameters(fast.a(), fast.c(), x, 10);
            let size = want.iter().map(|w| w.norm_max()).fold(0.0, f64::max);
            let err = want.iter().zip(&got).map(|(w, g)| (w - g).norm_max()).fold(0.0, f64::max);
            assert!(err < 1e-2 * size, "Markov parameters differ by {err:e} of {size}");
        }
    }
}
