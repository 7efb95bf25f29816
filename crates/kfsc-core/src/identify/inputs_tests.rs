//! Tests of identification with measured inputs: noise-free recovery, consistency, errors.

use faer::{mat, Mat, MatRef};
use rand::rngs::StdRng;
use rand::SeedableRng;
use rand_distr::{Distribution, StandardNormal};

use super::*;
use crate::identify::{markov_parameters, Refine};
use crate::model::SystemModel;
use crate::simulate::simulate_with_inputs;

use crate::test_systems::{siso_with_input as siso, white_input as white};

/// Two outputs, two inputs, 3 states, with feedthrough.
fn mimo() -> InnovationsModel {
    crate::test_systems::mimo_with_inputs(true)
}

/// The noise-free response `x+ = A x + B u`, `y = C x + D u` from `x_0`.
fn noise_free(model: &InnovationsModel, u: MatRef<'_, f64>, x0: &[f64]) -> Mat<f64> {
    let (a, b, c, d) = (model.a(), model.b(), model.c(), model.d());
    let mut x = Mat::from_fn(model.n(), 1, |i, _| x0[i]);
    let mut y = Mat::zeros(u.nrows(), model.m());
    for k in 0..u.nrows() {
        let uk = u.row(k).transpose().as_mat().to_owned();
        let yk = c * &x + d * &uk;
        for i in 0..model.m() {
            y[(k, i)] = yk[(i, 0)];
        }
        x = a * &x + b * &uk;
    }
    y
}

fn options(n: usize, p: usize) -> IdentifyOptions {
    IdentifyOptions { past: p, future: p, refine: Refine::None, ..IdentifyOptions::with_order(Order::Fixed(n)) }
}

/// Largest error of `C A^k B` (k < 10) and of `D`, relative to the largest true one.
fn input_markov_error(
    truth: &InnovationsModel,
    a: MatRef<'_, f64>,
    b: MatRef<'_, f64>,
    c: MatRef<'_, f64>,
    d: MatRef<'_, f64>,
) -> f64 {
    let t = markov_parameters(truth.a(), truth.c(), truth.b(), 10);
    let e = markov_parameters(a, c, b, 10);
    let scale = t.iter().map(|m| m.norm_max()).fold(truth.d().norm_max(), f64::max);
    let markov = t.iter().zip(&e).map(|(x, y)| (x - y).norm_max()).fold(0.0, f64::max);
    markov.max((truth.d() - d).norm_max()) / scale
}

#[test]
fn noise_free_data_give_the_markov_parameters_to_rounding() {
    for (truth, p) in [(siso(), 6), (mimo(), 4)] {
        let u = white(3000, truth.inputs(), 1);
        // A nonzero initial state, estimated with B, D.
        let x0 = [1.0, -2.0, 0.5];
        let y = noise_free(&truth, u.as_ref(), &x0);
        for weighting in [Weighting::Moesp, Weighting::Identity] {
            let opts = IdentifyOptions { weighting, ..options(3, p) };
            let real = identify_deterministic(&[y.as_ref()], &[u.as_ref()], &opts, &InputOptions::default()).unwrap();
            let e = input_markov_error(&truth, real.a.as_ref(), real.b.as_ref(), real.c.as_ref(), real.d.as_ref());
            assert!(e < 1e-9, "m = {}, {weighting}: Markov error {e:e}", truth.m());
            // x_0 in the identified basis: C x_0 and C A x_0 are basis-free.
            let x0_hat = &real.report.initial_states.as_ref().unwrap()[0];
            let x0_hat = Mat::from_fn(3, 1, |i, _| x0_hat[i]);
            let x0 = Mat::from_fn(3, 1, |i, _| x0[i]);
            let want = truth.c() * truth.a() * &x0;
            let got = &real.c * &real.a * &x0_hat;
            assert!((&want - &got).norm_max() < 1e-8, "C A x_0: {want:?} vs {got:?}");
            assert_eq!(real.report.excitation_rank, truth.inputs() * 2 * p);
        }
    }
}

#[test]
fn no_feedthrough_fixes_d_at_zero() {
    let truth = siso();
    let strict = truth.clone().with_inputs(truth.b().to_owned(), mat![[0.0]]).unwrap();
    let u = white(2000, 1, 2);
    let y = noise_free(&strict, u.as_ref(), &[0.0; 3]);
    let io = InputOptions { feedthrough: false, ..InputOptions::default() };
    let real = identify_deterministic(&[y.as_ref()], &[u.as_ref()], &options(3, 6), &io).unwrap();
    assert_eq!(real.d[(0, 0)], 0.0);
    let e = input_markov_error(&strict, real.a.as_ref(), real.b.as_ref(), real.c.as_ref(), real.d.as_ref());
    assert!(e < 1e-9, "{e:e}");
}

/// Median over seeds of the relative errors in `(C A^k B, D)` and in `C A^k K` (k < 10).
fn errors_at(truth: &InnovationsModel, t: usize, seeds: std::ops::Range<u64>) -> (f64, f64) {
    let (mut io, mut noise) = (Vec::new(), Vec::new());
    let sys = SystemModel::Innovations(truth.clone());
    for seed in seeds {
        let u = white(t, truth.inputs(), 1000 + seed);
        let y = simulate_with_inputs(&sys, u.as_ref(), seed, false).unwrap().outputs;
        let id = identify_with_inputs(&[y.as_ref()], &[u.as_ref()], &options(3, 10), &InputOptions::default()).unwrap();
        let m = &id.model;
        io.push(input_markov_error(truth, m.a(), m.b(), m.c(), m.d()));
        let want = markov_parameters(truth.a(), truth.c(), truth.k(), 10);
        let got = markov_parameters(m.a(), m.c(), m.k(), 10);
        let scale = want.iter().map(|x| x.norm_max()).fold(0.0, f64::max);
        noise.push(want.iter().zip(&got).map(|(x, y)| (x - y).norm_max()).fold(0.0, f64::max) / scale);
    }
    let median = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    (median(&mut io), median(&mut noise))
}

fn slope(ts: &[f64], es: &[f64]) -> f64 {
    let xs: Vec<f64> = ts.iter().map(|t| t.ln()).collect();
    let ys: Vec<f64> = es.iter().map(|e| e.ln()).collect();
    let (mx, my) = (xs.iter().sum::<f64>() / xs.len() as f64, ys.iter().sum::<f64>() / ys.len() as f64);
    let sxy: f64 = xs.iter().zip(&ys).map(|(x, y)| (x - mx) * (y - my)).sum();
    let sxx: f64 = xs.iter().map(|x| (x - mx) * (x - mx)).sum();
    sxy / sxx
}

#[test]
fn errors_fall_like_one_over_root_t() {
    // p = f = 10: the truncation bias rho(A - K C)^p = 4e-4 is below the errors at these T.
    let truth = siso();
    let ts = [2000.0, 8000.0, 32000.0, 128000.0];
    let (mut io, mut noise) = (Vec::new(), Vec::new());
    for &t in &ts {
        let (a, b) = errors_at(&truth, t as usize, 0..15);
        io.push(a);
        noise.push(b);
    }
    let (s_io, s_noise) = (slope(&ts, &io), slope(&ts, &noise));
    // A median of 15 over a factor 64 in T: the slope's sampling error is about 0.1.
    assert!((-0.7..-0.3).contains(&s_io), "input Markov errors {io:?}: slope {s_io}");
    assert!((-0.7..-0.3).contains(&s_noise), "noise Markov errors {noise:?}: slope {s_noise}");
}

#[test]
fn mimo_identification_with_two_trajectories_and_auto_order() {
    let truth = mimo();
    let sys = SystemModel::Innovations(truth.clone());
    let u1 = white(20_000, 2, 11);
    let u2 = white(15_000, 2, 12);
    let y1 = simulate_with_inputs(&sys, u1.as_ref(), 1, false).unwrap().outputs;
    let y2 = simulate_with_inputs(&sys, u2.as_ref(), 2, false).unwrap().outputs;
    let opts = IdentifyOptions { order: Order::Auto, ..options(3, 6) };
    let id =
        identify_with_inputs(&[y1.as_ref(), y2.as_ref()], &[u1.as_ref(), u2.as_ref()], &opts, &InputOptions::default())
            .unwrap();
    assert_eq!(id.order_selection.as_ref().unwrap().order, 3);
    assert_eq!(id.samples, 35_000);
    assert_eq!(id.inputs.as_ref().unwrap().initial_states.as_ref().unwrap().len(), 2);
    let m = &id.model;
    let e = input_markov_error(&truth, m.a(), m.b(), m.c(), m.d());
    assert!(e < 0.05, "Markov error {e}");
    assert!((m.r() - truth.r()).norm_max() < 0.05, "R {:?}", m.r());
    assert!(id.refinement.is_none());
    // The noise covariances are PSD and the gain solves the regular Riccati equation.
    let noise = id.noise_covariances.as_ref().unwrap();
    assert!(noise.min_eigenvalue >= -1e-12 * noise.r.norm_max());
    assert!(m.rho_closed_loop().unwrap() < 1.0);
}

#[test]
fn detrending_removes_and_records_the_means() {
    let truth = siso();
    let sys = SystemModel::Innovations(truth.clone());
    let u = white(5000, 1, 3);
    let y = simulate_with_inputs(&sys, u.as_ref(), 3, false).unwrap().outputs;
    let shifted_u = Mat::from_fn(5000, 1, |k, _| u[(k, 0)] + 2.5);
    let shifted_y = Mat::from_fn(5000, 1, |k, _| y[(k, 0)] - 7.0);
    let io = InputOptions { detrend: Detrend::Mean, ..InputOptions::default() };
    let a = identify_with_inputs(&[shifted_y.as_ref()], &[shifted_u.as_ref()], &options(3, 6), &io).unwrap();
    let b = identify_with_inputs(&[y.as_ref()], &[u.as_ref()], &options(3, 6), &io).unwrap();
    let (ra, rb) = (a.inputs.as_ref().unwrap(), b.inputs.as_ref().unwrap());
    assert!((ra.u_mean[0] - rb.u_mean[0] - 2.5).abs() < 1e-12);
    assert!((ra.y_mean[0] - rb.y_mean[0] + 7.0).abs() < 1e-12);
    // Same data after mean removal: the same model up to rounding (basis-free check).
    let e = input_markov_error(&b.model, a.model.a(), a.model.b(), a.model.c(), a.model.d());
    assert!(e < 1e-8, "{e:e}");
    // Without detrending the offsets are not removed and the recorded means are zero.
    let none = identify_with_inputs(&[y.as_ref()], &[u.as_ref()], &options(3, 6), &InputOptions::default()).unwrap();
    assert_eq!(none.inputs.as_ref().unwrap().y_mean, vec![0.0]);
}

#[test]
fn bad_inputs_are_clear_errors() {
    let truth = siso();
    let u = white(1000, 1, 4);
    let y = noise_free(&truth, u.as_ref(), &[0.0; 3]);
    let opts = options(3, 5);
    let io = InputOptions::default();
    let run = |y: MatRef<'_, f64>, u: MatRef<'_, f64>| identify_deterministic(&[y], &[u], &opts, &io).unwrap_err();
    // Wrong number of rows.
    let e = run(y.as_ref(), u.as_ref().subrows(0, 999));
    assert!(matches!(&e, Error::Shape { name, .. } if name == "u"), "{e}");
    // NaN.
    let mut nan = u.clone();
    nan[(17, 0)] = f64::NAN;
    let e = run(y.as_ref(), nan.as_ref());
    assert!(
        matches!(&e, Error::NonFinite { name, location, .. } if name == "u" && location == "row 17, column 0"),
        "{e}"
    );
    // A constant input: rank 1 of 10 (rank 0 once detrended).
    let constant = Mat::from_fn(1000, 1, |_, _| 1.0);
    let e = run(y.as_ref(), constant.as_ref());
    assert!(matches!(&e, Error::InsufficientExcitation { name, rank: 1, needed: 10, .. } if name == "u"), "{e}");
    let detrend = InputOptions { detrend: Detrend::Mean, ..io };
    let e = identify_deterministic(&[y.as_ref()], &[constant.as_ref()], &opts, &detrend).unwrap_err();
    assert!(matches!(&e, Error::InsufficientExcitation { rank: 0, .. }), "{e}");
    // A single sinusoid: rank 2.
    let sine = Mat::from_fn(1000, 1, |k, _| (0.3 * k as f64).sin());
    let e = run(y.as_ref(), sine.as_ref());
    assert!(matches!(&e, Error::InsufficientExcitation { rank: 2, .. }), "{e}");
    assert!(e.to_string().contains("rank 2"), "{e}");
    // Two input columns, the second a copy of the first: named as a combination.
    let twice = Mat::from_fn(1000, 2, |k, _| u[(k, 0)]);
    let e = run(y.as_ref(), twice.as_ref());
    assert!(matches!(&e, Error::InsufficientExcitation { name, rank: 10, needed: 20, .. } if name == "u"), "{e}");
    // One good column, one constant one: the constant column is named.
    let mixed = Mat::from_fn(1000, 2, |k, j| if j == 0 { u[(k, 0)] } else { 3.0 });
    let e = run(y.as_ref(), mixed.as_ref());
    assert!(matches!(&e, Error::InsufficientExcitation { name, .. } if name == "u column 1"), "{e}");
    // More input files than output files.
    let e = identify_deterministic(&[y.as_ref()], &[u.as_ref(), u.as_ref()], &opts, &io).unwrap_err();
    assert!(matches!(&e, Error::InvalidOption { name, .. } if name == "inputs"), "{e}");
    // Algorithm 1's noise route is an error, not silently replaced.
    let alg1 = IdentifyOptions { noise: NoiseRoute::Algorithm1, ..opts };
    let e = identify_with_inputs(&[y.as_ref()], &[u.as_ref()], &alg1, &io).unwrap_err();
    assert!(matches!(&e, Error::InvalidOption { name, .. } if name == "noise"), "{e}");
    assert!(e.is_input_error());
    assert!("linear".parse::<Detrend>().is_err());
}

/// An unstable truth: poles 1.02 and 0.5 (SISO, `D = 0.3`), `K` with `rho(A - K C) < 1`.
fn unstable() -> InnovationsModel {
    InnovationsModel::new(mat![[1.02, 0.1], [0.0, 0.5]], mat![[1.0, 1.0]], mat![[0.6], [0.1]], mat![[1.0]])
        .unwrap()
        .with_inputs(mat![[1.0], [1.0]], mat![[0.3]])
        .unwrap()
}

/// `x+ = A x + B u + K e`, `y = C x + D u + e` from `x_0 = 0`, `e ~ N(0, sigma^2)`
/// (written out here: the library's simulator is for stable systems).
fn with_innovations(model: &InnovationsModel, u: MatRef<'_, f64>, sigma: f64, seed: u64) -> Mat<f64> {
    let mut rng = StdRng::seed_from_u64(seed);
    let (a, b, c, d, k) = (model.a(), model.b(), model.c(), model.d(), model.k());
    let mut x = Mat::<f64>::zeros(model.n(), 1);
    let mut y = Mat::zeros(u.nrows(), model.m());
    for t in 0..u.nrows() {
        let uk = u.row(t).transpose().as_mat().to_owned();
        let e = Mat::from_fn(model.m(), 1, |_, _| {
            let z: f64 = StandardNormal.sample(&mut rng);
            sigma * z
        });
        let yt = c * &x + d * &uk + &e;
        for i in 0..model.m() {
            y[(t, i)] = yt[(i, 0)];
        }
        x = a * &x + b * &uk + k * &e;
    }
    y
}

#[test]
fn an_unstable_truth_takes_the_state_sequence_route_and_recovers_the_input_response() {
    // Noise-free data from x_0 = 0 over a short record (1.02^300 ~ 400): the PO-MOESP
    // state estimate K_p W-_k is then the state in the basis of O^_f (exactly, up to
    // rounding), so the state-sequence regression is exact and D, C A^k B come out to
    // rounding; 1e-8 relative allows for the growth of the data and the condition of the
    // window covariance (the stable test's bound is 1e-9; measured 8e-12 moesp, 3e-10
    // identity, 4e-11 without feedthrough).
    let truth = unstable();
    let u = white(300, 1, 11);
    let y = noise_free(&truth, u.as_ref(), &[0.0, 0.0]);
    for weighting in [Weighting::Moesp, Weighting::Identity] {
        let opts = IdentifyOptions { weighting, ..options(2, 4) };
        let real = identify_deterministic(&[y.as_ref()], &[u.as_ref()], &opts, &InputOptions::default()).unwrap();
        assert_eq!(real.report.bd_route, BdRoute::StateSequence);
        assert!(spectral_radius(real.a.as_ref()).unwrap() >= 1.0);
        let err = input_markov_error(&truth, real.a.as_ref(), real.b.as_ref(), real.c.as_ref(), real.d.as_ref());
        assert!(err < 1e-8, "{weighting:?}: input Markov error {err:e}");
        assert!(real.report.initial_states.is_none());
    }
    // Without feedthrough D is exactly 0 (the truth's D = 0 here) and B is still recovered.
    let strictly_proper = unstable().with_inputs(mat![[1.0], [1.0]], mat![[0.0]]).unwrap();
    let y = noise_free(&strictly_proper, u.as_ref(), &[0.0, 0.0]);
    let io = InputOptions { feedthrough: false, ..InputOptions::default() };
    let real = identify_deterministic(&[y.as_ref()], &[u.as_ref()], &options(2, 4), &io).unwrap();
    assert_eq!(real.report.bd_route, BdRoute::StateSequence);
    assert_eq!(real.d[(0, 0)], 0.0);
    let err = input_markov_error(&strictly_proper, real.a.as_ref(), real.b.as_ref(), real.c.as_ref(), real.d.as_ref());
    assert!(err < 1e-8, "no feedthrough: input Markov error {err:e}");
}

#[test]
fn an_unstable_truth_with_noise_identifies_and_refines_with_the_route_recorded() {
    // Low noise (sigma = 0.05 against a unit input): the whole pipeline (state-sequence B, D,
    // the covariance route's K, R, the predictor's x_0, PEM) accepts the unstable model. The
    // bound 0.01 on the relative input-response error is 4 sigma / sqrt(T) = 4 * 0.0025, the
    // scale of a consistent estimate's error (measured 1.1e-3 unrefined, 2.4e-3 refined).
    let truth = unstable();
    let u = white(400, 1, 12);
    let y = with_innovations(&truth, u.as_ref(), 0.05, 13);
    for refine in [Refine::None, Refine::Pem] {
        let opts = IdentifyOptions { refine, ..options(2, 4) };
        let id = identify_with_inputs(&[y.as_ref()], &[u.as_ref()], &opts, &InputOptions::default()).unwrap();
        let report = id.inputs.as_ref().unwrap();
        assert_eq!(report.bd_route, BdRoute::StateSequence, "{refine:?}");
        assert_eq!(report.initial_states.as_ref().unwrap().len(), 1);
        let m = &id.model;
        assert!(spectral_radius(m.closed_loop().as_ref()).unwrap() < 1.0, "{refine:?}");
        let err = input_markov_error(&truth, m.a(), m.b(), m.c(), m.d());
        assert!(err < 0.01, "{refine:?}: input Markov error {err:e}");
    }
}

#[test]
fn a_stable_truth_keeps_the_simulation_route() {
    let truth = siso();
    let u = white(400, 1, 3);
    let y = noise_free(&truth, u.as_ref(), &[0.5, -0.2, 0.1]);
    let real = identify_deterministic(&[y.as_ref()], &[u.as_ref()], &options(3, 6), &InputOptions::default()).unwrap();
    assert_eq!(real.report.bd_route, BdRoute::Simulation);
    assert!(real.report.initial_states.is_some());
}

#[test]
fn auto_refinement_with_inputs_always_refines_and_counts_the_input_parameters() {
    // Two outputs, two inputs, n = 3 with feedthrough: d = 2 n m + n m_u + m m_u = 22, so
    // T = 300 with p = 4 is 296 * 2 / 22 = 26.9 samples per parameter, far below the
    // output-only threshold; with inputs `auto` refines anyway, as `pem` does.
    let truth = mimo();
    let input_opts = InputOptions::default();
    assert!(input_opts.feedthrough);
    let u = white(300, 2, 21);
    let y = with_innovations(&truth, u.as_ref(), 0.3, 22);
    let auto = IdentifyOptions { refine: Refine::Auto, ..options(3, 4) };
    let id = identify_with_inputs(&[y.as_ref()], &[u.as_ref()], &auto, &input_opts).unwrap();
    let decision = id.auto_refine.unwrap();
    assert!(decision.refined);
    assert_eq!(decision.samples_per_parameter, (296 * 2) as f64 / 22.0);
    let pem = IdentifyOptions { refine: Refine::Pem, ..options(3, 4) };
    let same = identify_with_inputs(&[y.as_ref()], &[u.as_ref()], &pem, &input_opts).unwrap();
    assert_eq!((&id.model, &id.refinement), (&same.model, &same.refinement));
    assert!(id.refinement.is_some() && same.auto_refine.is_none());
}
