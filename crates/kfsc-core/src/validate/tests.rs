use faer::{mat, Mat};

use super::*;
use crate::evaluate::evaluate;
use crate::filter::{design_ce, design_robust};
use crate::identify::{identify, IdentifyOptions, Order};
use crate::simulate::simulate_innovations;
use crate::sls::RobustOptions;
use crate::test_systems::paper;

fn ce(model: &InnovationsModel) -> Predictor {
    Predictor::Static(design_ce(model).unwrap().predictor)
}

/// A two-output system, stable with `rho(A - K C) < 1`.
fn two_outputs() -> InnovationsModel {
    InnovationsModel::new(
        mat![[0.7, 0.2], [-0.1, 0.5]],
        mat![[1.0, 0.0], [0.3, 1.0]],
        mat![[0.4, 0.1], [0.0, 0.3]],
        mat![[1.0, 0.2], [0.2, 0.5]],
    )
    .unwrap()
}

#[test]
fn true_model_passes_the_portmanteau_test_at_about_the_nominal_rate() {
    // 200 independent trajectories at the 5% level: the rejection count is Binomial(200, 0.05),
    // mean 10, sd 3.1; [2, 20] holds it with probability above 0.997.
    for (truth, name) in [(paper(), "paper"), (two_outputs(), "two outputs")] {
        let filter = ce(&truth);
        let opts = ValidateOptions { lags: 10, horizon: 1, skip: 0 };
        let rejections = (0..200u64)
            .filter(|&seed| {
                let y = simulate_innovations(&truth, 2000, 1000 + seed, false).unwrap().outputs;
                validate(&truth, &filter, y.as_ref(), &opts).unwrap().ljung_box.p_value < 0.05
            })
            .count();
        assert!((2..=20).contains(&rejections), "{name}: {rejections} of 200 rejected at 5%");
    }
}

#[test]
fn under_ordered_model_fails_the_portmanteau_test() {
    let truth = paper();
    let train = simulate_innovations(&truth, 5000, 7, false).unwrap().outputs;
    let held_out = simulate_innovations(&truth, 5000, 8, false).unwrap().outputs;
    let id1 = identify(&[train.as_ref()], &IdentifyOptions::with_order(Order::Fixed(1))).unwrap();
    let id3 = identify(&[train.as_ref()], &IdentifyOptions::with_order(Order::Fixed(3))).unwrap();
    let opts = ValidateOptions::default();
    let v1 = validate(&id1.model, &ce(&id1.model), held_out.as_ref(), &opts).unwrap();
    let v3 = validate(&id3.model, &ce(&id3.model), held_out.as_ref(), &opts).unwrap();
    assert!(v1.ljung_box.p_value < 1e-6, "order 1: p = {}", v1.ljung_box.p_value);
    assert!(v3.ljung_box.p_value > 1e-3, "order 3: p = {}", v3.ljung_box.p_value);
    assert!(v3.fit_percent.one_step[0] > v1.fit_percent.one_step[0]);
}

#[test]
fn nis_of_the_true_model_matches_its_expectation() {
    for truth in [paper(), two_outputs()] {
        let m = truth.m() as f64;
        let t = 40_000;
        let y = simulate_innovations(&truth, t, 11, false).unwrap().outputs;
        let v = validate(&truth, &ce(&truth), y.as_ref(), &ValidateOptions::default()).unwrap();
        // mean of chi2(m): sd sqrt(2m / T); the 1% tail fraction: sd sqrt(0.0099 / T). 4 sd each.
        let sd_mean = (2.0 * m / t as f64).sqrt();
        assert!((v.nis.mean - m).abs() < 4.0 * sd_mean, "NIS mean {} for m = {m}", v.nis.mean);
        assert_eq!(v.nis.expected, m);
        let sd_frac = (0.01 * 0.99 / t as f64).sqrt();
        assert!((v.nis.fraction_outside_99 - 0.01).abs() < 4.0 * sd_frac, "{}", v.nis.fraction_outside_99);
        // A filter that claims half the true innovation covariance fails NIS.
        let shrunk = InnovationsModel::new(
            truth.a().to_owned(),
            truth.c().to_owned(),
            truth.k().to_owned(),
            truth.r().to_owned() * 0.5,
        )
        .unwrap();
        let w = validate(&shrunk, &ce(&shrunk), y.as_ref(), &ValidateOptions::default()).unwrap();
        assert!((w.nis.mean - 2.0 * m).abs() < 8.0 * sd_mean, "{}", w.nis.mean);
    }
}

#[test]
fn predicted_error_is_r_for_the_true_kalman_gain_and_matches_evaluate() {
    let truth = paper();
    let p = predicted_error(&truth, &ce(&truth)).unwrap();
    assert!(p.state.norm_l2() < 1e-12);
    assert!((&p.output - truth.r()).norm_l2() < 1e-12);
    // A suboptimal gain and an FIR filter: tr(Sigma) = J_state^2 of evaluate (S = I), an
    // independent closed form.
    let identity = Mat::<f64>::identity(3, 3);
    let half = Predictor::Static(crate::filter::StaticPredictor::output_only(
        truth.a().to_owned(),
        truth.c().to_owned(),
        truth.k().to_owned() * 0.5,
    ));
    let robust = design_robust(&truth, &RobustOptions::default()).unwrap().predictor;
    // A short horizon and a tight bound, so that the FIR filter is far from the Kalman
    // filter and Sigma is not negligible.
    let short = RobustOptions { horizon: 6, regularization: 1.0, ..RobustOptions::default() };
    let robust_short = design_robust(&truth, &short).unwrap().predictor;
    assert!(matches!(robust_short, Predictor::Fir(_)));
    for (i, f) in [half, robust, robust_short].into_iter().enumerate() {
        let p = predicted_error(&truth, &f).unwrap();
        let j = evaluate(&truth, &f, identity.as_ref()).unwrap().j_state;
        if i != 1 {
            assert!(j > 0.1, "case {i}: J = {j} too small to test Sigma");
        }
        let trace = (0..3).map(|i| p.state[(i, i)]).sum::<f64>();
        assert!((trace - j * j).abs() < 1e-8 * (1.0 + j * j), "tr Sigma = {trace}, J^2 = {}", j * j);
        let cs = truth.c() * &p.state * truth.c().transpose() + truth.r();
        assert!((&p.output - cs).norm_l2() < 1e-12 * p.output.norm_l2());
    }
}

#[test]
fn k_step_fit_degrades_with_the_horizon_and_one_step_equals_horizon_one() {
    let truth = paper();
    let y = simulate_innovations(&truth, 5000, 21, false).unwrap().outputs;
    let f = ce(&truth);
    let fits: Vec<f64> = [1, 2, 5, 20]
        .iter()
        .map(|&h| {
            let v = validate(&truth, &f, y.as_ref(), &ValidateOptions { horizon: h, ..Default::default() }).unwrap();
            if h == 1 {
                assert_eq!(v.fit_percent.k_step, v.fit_percent.one_step);
            }
            v.fit_percent.k_step[0]
        })
        .collect();
    assert!(fits.windows(2).all(|w| w[0] > w[1]), "{fits:?}");
}

#[test]
fn bad_options_are_errors() {
    let truth = paper();
    let y = simulate_innovations(&truth, 30, 1, false).unwrap().outputs;
    let f = ce(&truth);
    for opts in [
        ValidateOptions { lags: 0, ..Default::default() },
        ValidateOptions { horizon: 0, ..Default::default() },
        ValidateOptions { lags: 40, ..Default::default() },
        ValidateOptions { skip: 25, ..Default::default() },
        ValidateOptions { horizon: 30, ..Default::default() },
        ValidateOptions { horizon: usize::MAX, ..Default::default() },
        // lags + 2 overflowed: a panic (capacity overflow) before, found by fuzzing.
        ValidateOptions { lags: usize::MAX, ..Default::default() },
        ValidateOptions { lags: usize::MAX - 1, ..Default::default() },
    ] {
        assert!(matches!(validate(&truth, &f, y.as_ref(), &opts), Err(Error::InvalidOption { .. })), "{opts:?}");
    }
    let wrong = Mat::<f64>::zeros(30, 2);
    assert!(matches!(validate(&truth, &f, wrong.as_ref(), &ValidateOptions::default()), Err(Error::Shape { .. })));
}

#[test]
fn gaps_are_left_out_and_the_statistics_stay_finite() {
    let truth = two_outputs();
    let mut y = simulate_innovations(&truth, 3000, 5, false).unwrap().outputs;
    for k in 500..800 {
        y[(k, 1)] = f64::NAN;
    }
    y[(1000, 0)] = f64::NAN;
    let v = validate(&truth, &ce(&truth), y.as_ref(), &ValidateOptions::default()).unwrap();
    assert_eq!(v.steps.len(), 3000 - 301);
    assert!(v.ljung_box.statistic.is_finite() && v.nis.mean.is_finite());
    assert!(v.fit_percent.one_step.iter().all(|f| f.is_finite()));
    assert!((0..3000).all(|k| v.one_step[(k, 0)].is_finite() && v.one_step[(k, 1)].is_finite()));
}

/// The paper's system with a scalar measured input.
fn paper_with_input(b: Mat<f64>) -> InnovationsModel {
    paper().with_inputs(b, mat![[0.7]]).unwrap()
}

fn input_run(seed: u64, samples: usize) -> (Mat<f64>, Mat<f64>) {
    use crate::model::SystemModel;
    use crate::simulate::{simulate_with_inputs, white_input};
    let truth = paper_with_input(mat![[1.0], [0.5], [-0.2]]);
    let u = white_input(mat![[1.0]].as_ref(), samples, 1000 + seed).unwrap();
    let y = simulate_with_inputs(&SystemModel::Innovations(truth), u.as_ref(), seed, false).unwrap().outputs;
    (y, u)
}

#[test]
fn exact_model_with_a_white_input_has_cross_correlations_in_the_band_at_about_the_nominal_rate() {
    // 50 trajectories x 21 lags = 1050 correlations, each outside the 99% band with
    // probability about 0.01: Binomial(1050, 0.01), mean 10.5, sd 3.2; [1, 25] holds it with
    // probability above 0.999.
    let truth = paper_with_input(mat![[1.0], [0.5], [-0.2]]);
    let p = ce(&truth);
    let opts = ValidateOptions { lags: 20, horizon: 3, skip: 50 };
    let mut outside = 0usize;
    for seed in 0..50 {
        let (y, u) = input_run(seed, 2000);
        let v = validate_with_inputs(&truth, &p, y.as_ref(), u.as_ref(), &opts).unwrap();
        let x = v.input_cross_correlation.unwrap();
        assert_eq!((x.values.len(), x.values[0].len(), x.values[0][0].len()), (1, 1, 21));
        assert!((x.band_99 - Z_995 / (1950f64).sqrt()).abs() < 1e-15);
        outside += x.values[0][0].iter().filter(|r| r.abs() > x.band_99).count();
    }
    eprintln!("exact model with input: {outside} of 1050 cross-correlations outside the 99% band");
    assert!((1..=25).contains(&outside), "{outside} of 1050 outside the 99% band");
}

#[test]
fn a_wrong_input_matrix_is_clearly_outside_the_band() {
    // B_1 off by 2 (the noise has R = 10.6; an error of 0.7 in B_1 gives a largest |r| of about 3 bands).
    let wrong = paper_with_input(mat![[-1.0], [0.5], [-0.2]]);
    let p = ce(&wrong);
    let (y, u) = input_run(3, 2000);
    let opts = ValidateOptions { lags: 20, horizon: 3, skip: 50 };
    let v = validate_with_inputs(&wrong, &p, y.as_ref(), u.as_ref(), &opts).unwrap();
    let x = v.input_cross_correlation.unwrap();
    let worst = x.values[0][0].iter().fold(0.0f64, |a, r| a.max(r.abs()));
    eprintln!("wrong B: largest |r| {worst}, band {}, outside {}", x.band_99, x.fraction_outside_band);
    assert!(worst > 5.0 * x.band_99, "largest |r| {worst}, band {}", x.band_99);
    assert!(x.fraction_outside_band > 0.1, "{}", x.fraction_outside_band);
}

#[test]
fn cross_correlation_matches_its_definition_on_hand_made_data() {
    // nu = [1, -1, 2, 0], steps 0..4, u = [0, 1, 0, 3]; lag 1 pairs (nu_1,u_0), (nu_2,u_1), (nu_3,u_2).
    let nu = mat![[1.0], [-1.0], [2.0], [0.0]];
    let u = mat![[0.0], [1.0], [0.0], [3.0]];
    let x = cross_correlation(nu.as_ref(), &[0, 1, 2, 3], u.as_ref(), 1);
    let (nm, um) = (0.5, 1.0);
    let nsd = ((0.25 + 2.25 + 2.25 + 0.25) / 4.0f64).sqrt();
    let usd = ((1.0 + 0.0 + 1.0 + 4.0) / 4.0f64).sqrt();
    let nuv = [1.0, -1.0, 2.0, 0.0];
    let uv = [0.0, 1.0, 0.0, 3.0];
    let r0: f64 = (0..4).map(|k| (nuv[k] - nm) * (uv[k] - um)).sum::<f64>() / (4.0 * nsd * usd);
    let r1: f64 = (1..4).map(|k| (nuv[k] - nm) * (uv[k - 1] - um)).sum::<f64>() / (4.0 * nsd * usd);
    assert!((x.values[0][0][0] - r0).abs() < 1e-14 && (x.values[0][0][1] - r1).abs() < 1e-14);
}

#[test]
fn k_step_with_inputs_at_one_step_is_the_one_step_prediction_and_matches_a_loop() {
    let truth = paper_with_input(mat![[1.0], [0.5], [-0.2]]);
    let p = ce(&truth);
    let (y, u) = input_run(1, 300);
    let x = p.predict_states_with_inputs(y.as_ref(), u.as_ref()).unwrap();
    let one = p.predict_outputs_with_inputs(y.as_ref(), u.as_ref()).unwrap();
    let k1 =
        cross::k_step_predictions_with_inputs(truth.a(), truth.b(), truth.c(), truth.d(), x.as_ref(), u.as_ref(), 1);
    assert!((&k1 - &one).norm_l2() <= 1e-12 * one.norm_l2());
    // k = 3 at t = 10: C (A^2 x~_8 + A B u_8 + B u_9) + D u_10.
    let k3 =
        cross::k_step_predictions_with_inputs(truth.a(), truth.b(), truth.c(), truth.d(), x.as_ref(), u.as_ref(), 3);
    let x8 = Mat::from_fn(3, 1, |i, _| x[(8, i)]);
    let z = truth.a() * truth.a() * &x8 + truth.a() * truth.b() * u[(8, 0)] + truth.b() * u[(9, 0)];
    let want = (truth.c() * &z)[(0, 0)] + 0.7 * u[(10, 0)];
    assert!((k3[(10, 0)] - want).abs() <= 1e-12 * (1.0 + want.abs()));
    assert!(k3[(1, 0)].is_nan());
}

/// Outputs in units 1e12 apart (the filter's model in the same units): the innovation
/// covariance's eigenvalues span about 1e24, which the tridiagonal eigensolver cannot
/// resolve; the Jacobi route whitens it. The scale-free statistics, NIS and Hosking's
/// portmanteau, equal those of the data in their own units.
#[test]
fn outputs_in_very_different_units_validate_to_the_same_statistics() {
    let truth = two_outputs();
    let y = simulate_innovations(&truth, 3000, 5, false).unwrap().outputs;
    let units = [1e6, 1e-6];
    let scaled_y = Mat::from_fn(y.nrows(), 2, |k, j| y[(k, j)] * units[j]);
    let scaled = crate::test_systems::in_output_units(&truth, &units);
    let options = ValidateOptions::default();
    let plain = validate(&truth, &ce(&truth), y.as_ref(), &options).unwrap();
    let ours = validate(&scaled, &ce(&scaled), scaled_y.as_ref(), &options).unwrap();
    let relative = |a: f64, b: f64| (a - b).abs() / b.abs();
    let (nis, q) =
        (relative(ours.nis.mean, plain.nis.mean), relative(ours.ljung_box.statistic, plain.ljung_box.statistic));
    println!("NIS mean {nis:.1e}, Hosking's Q {q:.1e} relative difference");
    assert!(nis < 1e-9 && q < 1e-9, "NIS {nis:e}, Q {q:e}");
    assert_eq!(ours.nis.fraction_outside_99, plain.nis.fraction_outside_99);
}
