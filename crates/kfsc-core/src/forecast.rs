//! Forecasting `h` steps past the end of the data, with the model's error covariance.
//!
//! After outputs `y_0 .. y_{T-1}` the predictor's state `x~_T` predicts `x_T` with error
//! covariance `Sigma` ([`crate::validate::predicted_error`]). With no further outputs the
//! model `x+ = A x + K e`, `y = C x + e` gives, for `i = 0 .. h-1`,
//!
//! ```text
//! y^_{T+i} = C A^i x~_T
//! P_0 = Sigma,   P_{i+1} = A P_i A' + K R K'
//! cov(y_{T+i} - y^_{T+i}) = C P_i C' + R
//! ```
//!
//! (the innovations after `T` are independent of the data and of the state error at `T`).
//! `Sigma` is the stationary error covariance: for a record ending in a long gap of missing
//! entries the true error at `T` is larger than it says.
//!
//! With measured inputs ([`forecast_with_inputs`]: `x+ = A x + B u + K e`, `y = C x + D u + e`)
//! the state after the data comes from the outputs and the inputs `u_0 .. u_{T-1}`, and the
//! future inputs `u_T .. u_{T+h-1}`, known, move the mean only:
//!
//! ```text
//! y^_{T+i} = C x^_{T+i} + D u_{T+i},   x^_{T+i+1} = A x^_{T+i} + B u_{T+i},   x^_T = x~_T
//! ```
//!
//! with the same covariances.

use faer::linalg::matmul::matmul;
use faer::{Accum, Mat, MatRef, Par};

use crate::error::{Error, Result};
use crate::filter::Predictor;
use crate::filter_missing::predict_states_missing_with_inputs;
use crate::linalg::symmetrize;
use crate::model::InnovationsModel;
use crate::validate::predicted_error;

/// Steps a forecast may ask for (the covariances are `h` small matrices; this bounds the
/// allocation a user can request).
pub const MAX_STEPS: usize = 1_000_000;

/// An `h`-step forecast.
#[derive(Debug, Clone, PartialEq)]
pub struct Forecast {
    /// `y^_{T+i}`, row `i` (`h x m`).
    pub mean: Mat<f64>,
    /// `cov(y_{T+i} - y^_{T+i})`, one `m x m` matrix per step.
    pub covariance: Vec<Mat<f64>>,
    /// Square roots of the covariances' diagonals (`h x m`): the one-sigma band's half-width.
    pub std: Mat<f64>,
    /// `x~_T`, the state after the data (`n`).
    pub state: Vec<f64>,
}

impl Forecast {
    /// Adds `y_mean` to every step's mean: the forecast of data that were centred by the
    /// means identification recorded (`detrend = "mean"`), back in the data's units.
    pub fn add_mean(&mut self, y_mean: &[f64]) {
        for i in 0..self.mean.nrows() {
            for (j, v) in y_mean.iter().enumerate() {
                self.mean[(i, j)] += v;
            }
        }
    }
}

/// The `steps`-step forecast after `y` (`T x m`, NaN = missing) of `predictor`, designed on
/// `model` (module docs).
///
/// Errors with [`Error::InvalidOption`] unless `1 <= steps <= MAX_STEPS` or when the model
/// has measured inputs (use [`forecast_with_inputs`]), with [`Error::OverBudget`] when the
/// forecast's `steps` covariances would not fit the memory budget ([`crate::budget`]), and as
/// [`crate::filter_missing::predict_states_missing`] and
/// [`crate::validate::predicted_error`] do.
pub fn forecast(model: &InnovationsModel, predictor: &Predictor, y: MatRef<'_, f64>, steps: usize) -> Result<Forecast> {
    check_steps(steps, model.m())?;
    crate::validate::check_pair(model, predictor)?;
    if model.inputs() > 0 {
        return Err(Error::invalid(
            "filter",
            format!("a filter whose model has {} measured input(s)", model.inputs()),
            "an output-only filter: a forecast with inputs needs the past and the future inputs \
             (forecast_with_inputs; docs/inputs.md)",
        ));
    }
    let (t, m) = (y.nrows(), model.m());
    crate::linalg::check_shape("y", y, t, m, &format!("T x {m} (one column per output)"))?;
    after_data(model, predictor, y, Mat::<f64>::zeros(t, 0).as_ref(), Mat::<f64>::zeros(steps, 0).as_ref())
}

/// The forecast of a filter on a model with measured inputs (module docs): after outputs `y`
/// (`T x m`, NaN = missing) driven by the inputs `u` (`T x m_u`, complete), over the future
/// inputs `future` (`h x m_u`, complete; `h = future.nrows()` steps).
///
/// Errors with [`Error::InvalidOption`] unless `1 <= h <= MAX_STEPS` or when the model has
/// no input (use [`forecast`]), with [`Error::Shape`] or [`Error::NonFinite`] for `u` or
/// `future` of the wrong shape or with a non-finite entry, and as
/// [`crate::filter_missing::predict_states_missing_with_inputs`] and
/// [`crate::validate::predicted_error`] do.
pub fn forecast_with_inputs(
    model: &InnovationsModel,
    predictor: &Predictor,
    y: MatRef<'_, f64>,
    u: MatRef<'_, f64>,
    future: MatRef<'_, f64>,
) -> Result<Forecast> {
    let steps = future.nrows();
    check_steps(steps, model.m())?;
    crate::validate::check_pair(model, predictor)?;
    let mu = model.inputs();
    if mu == 0 {
        return Err(Error::invalid(
            "filter",
            "a filter whose model has no measured input",
            "a filter on a model with inputs (an output-only filter is forecast by forecast, without inputs)",
        ));
    }
    let (t, m) = (y.nrows(), model.m());
    crate::linalg::check_shape("y", y, t, m, &format!("T x {m} (one column per output)"))?;
    crate::linalg::check_shape("u", u, t, mu, &format!("{t} x {mu} (a row per row of y)"))?;
    crate::linalg::check_shape("future inputs", future, steps, mu, &format!("h x {mu} (a row per step)"))?;
    crate::linalg::check_finite("future inputs", future)?;
    after_data(model, predictor, y, u, future)
}

/// `1 <= steps <= MAX_STEPS`, and the forecast's memory within the budget: per step an
/// `m x m` covariance, the mean and the band (with a matrix header), counted twice for the
/// copy a caller makes of it (the CLI's text, Python's arrays).
fn check_steps(steps: usize, m: usize) -> Result<()> {
    if steps == 0 || steps > MAX_STEPS {
        return Err(Error::invalid("steps", steps, format!("an integer with 1 <= steps <= {MAX_STEPS}")));
    }
    let per_step = m.checked_mul(m).and_then(|mm| mm.checked_add(2 * m + 8));
    let bytes = per_step.and_then(|b| (b as u64).checked_mul(16)).and_then(|b| b.checked_mul(steps as u64));
    crate::budget::check_bytes(
        &format!("a forecast of {steps} steps x {m} outputs (a covariance per step)"),
        bytes,
        "steps",
    )
}

/// The forecast over `future` (`h x m_u`; `h x 0` without inputs) after `y` and `u`
/// (`T x m_u`), both checked by the caller.
fn after_data(
    model: &InnovationsModel,
    predictor: &Predictor,
    y: MatRef<'_, f64>,
    u: MatRef<'_, f64>,
    future: MatRef<'_, f64>,
) -> Result<Forecast> {
    let (t, n, m, mu, steps) = (y.nrows(), model.n(), model.m(), model.inputs(), future.nrows());
    // One more (missing) output row: its state row is x~_T, from y_0 .. y_{T-1} and
    // u_0 .. u_{T-1}; its input row (u_T, the first future input) enters only the
    // prediction of y_T.
    let padded = Mat::from_fn(t + 1, m, |i, j| if i < t { y[(i, j)] } else { f64::NAN });
    let u_padded = Mat::from_fn(t + 1, mu, |i, j| if i < t { u[(i, j)] } else { future[(0, j)] });
    let states = predict_states_missing_with_inputs(model, predictor, padded.as_ref(), u_padded.as_ref())?;
    let state: Vec<f64> = (0..n).map(|i| states[(t, i)]).collect();
    let mut x = Mat::from_fn(n, 1, |i, _| state[i]);
    let (a, b, c, d, k, r) = (model.a(), model.b(), model.c(), model.d(), model.k(), model.r());
    let krk = symmetrize((k * r * k.transpose()).as_ref());
    let mut p = predicted_error(model, predictor)?.state;
    let mut mean = Mat::zeros(steps, m);
    let mut std = Mat::zeros(steps, m);
    let mut covariance = Vec::with_capacity(steps);
    // Work buffers of the recursion, written by `matmul` (the products the operators make,
    // without an allocation per step): C x, D u, C P, C P C', A x, B u, A P, A P A'.
    let (mut cx, mut du, mut cp, mut cpc) = (Mat::zeros(m, 1), Mat::zeros(m, 1), Mat::zeros(m, n), Mat::zeros(m, m));
    let (mut ax, mut bu, mut ap, mut apa) = (Mat::zeros(n, 1), Mat::zeros(n, 1), Mat::zeros(n, n), Mat::zeros(n, n));
    let product = |out: &mut Mat<f64>, lhs: MatRef<'_, f64>, rhs: MatRef<'_, f64>| {
        matmul(out.as_mut(), Accum::Replace, lhs, rhs, 1.0, Par::Seq);
    };
    for i in 0..steps {
        // (Without inputs B and D have no columns and `ui` no rows: their product is zero.)
        let ui = future.row(i).transpose().as_mat();
        product(&mut cx, c, x.as_ref());
        product(&mut du, d, ui);
        product(&mut cp, c, p.as_ref());
        product(&mut cpc, cp.as_ref(), c.transpose());
        // cov = sym(C P C' + R), as `symmetrize` forms it.
        let cov = Mat::from_fn(m, m, |j, l| 0.5 * ((cpc[(j, l)] + r[(j, l)]) + (cpc[(l, j)] + r[(l, j)])));
        if !(0..m).all(|j| (cx[(j, 0)] + du[(j, 0)]).is_finite() && (0..m).all(|l| cov[(j, l)].is_finite())) {
            // An unstable model's forecast grows as rho(A)^i: past some step it is not a
            // number, and its band would come out as 0 (NaN.max(0)); refuse, with where.
            let rho = model.rho_a()?;
            return Err(Error::invalid(
                "steps",
                steps,
                format!(
                    "at most {i} for this model: rho(A) = {rho:.6}, and its forecast overflows f64 at step {}",
                    i + 1
                ),
            ));
        }
        for j in 0..m {
            mean[(i, j)] = cx[(j, 0)] + du[(j, 0)];
            std[(i, j)] = cov[(j, j)].max(0.0).sqrt();
        }
        covariance.push(cov);
        product(&mut ax, a, x.as_ref());
        product(&mut bu, b, ui);
        product(&mut ap, a, p.as_ref());
        product(&mut apa, ap.as_ref(), a.transpose());
        for j in 0..n {
            x[(j, 0)] = ax[(j, 0)] + bu[(j, 0)];
            for l in 0..n {
                p[(j, l)] = 0.5 * ((apa[(j, l)] + krk[(j, l)]) + (apa[(l, j)] + krk[(l, j)]));
            }
        }
    }
    Ok(Forecast { mean, covariance, std, state })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::filter::{design_ce, StaticPredictor};
    use crate::simulate::simulate_innovations;
    use crate::test_systems::paper;
    use faer::mat;

    /// Forecast errors over `reps` independent trajectories of `truth` (`t` data steps, then
    /// `h` steps forecast): the sample covariance of `y_{T+i} - y^_{T+i}` per step.
    fn monte_carlo(
        truth: &InnovationsModel,
        f: &Predictor,
        t: usize,
        h: usize,
        reps: u64,
    ) -> (Forecast, Vec<Mat<f64>>) {
        let m = truth.m();
        let mut sums = vec![Mat::<f64>::zeros(m, m); h];
        let mut first = None;
        for rep in 0..reps {
            let y = simulate_innovations(truth, t + h, 9000 + rep, false).unwrap().outputs;
            let fc = forecast(truth, f, y.as_ref().subrows(0, t), h).unwrap();
            for (i, s) in sums.iter_mut().enumerate() {
                let e = Mat::from_fn(m, 1, |j, _| y[(t + i, j)] - fc.mean[(i, j)]);
                *s += &e * e.transpose();
            }
            first.get_or_insert(fc);
        }
        (first.unwrap(), sums.into_iter().map(|s| s * (1.0 / reps as f64)).collect())
    }

    #[test]
    fn a_filter_with_inputs_is_refused_not_forecast_without_them() {
        let model = crate::test_systems::paper_with_inputs();
        let ce = Predictor::Static(design_ce(&model).unwrap().predictor);
        let e = forecast(&model, &ce, Mat::zeros(20, 1).as_ref(), 5).unwrap_err().to_string();
        assert!(e.contains("measured input") && e.contains("forecast_with_inputs"), "{e}");
        // And the converse: an output-only filter has no inputs to forecast with.
        let truth = paper();
        let f = Predictor::Static(design_ce(&truth).unwrap().predictor);
        let (y, u, fut) = (Mat::zeros(20, 1), Mat::zeros(20, 2), Mat::zeros(5, 2));
        let e = forecast_with_inputs(&truth, &f, y.as_ref(), u.as_ref(), fut.as_ref()).unwrap_err().to_string();
        assert!(e.contains("no measured input"), "{e}");
    }

    /// Outputs of `truth` (with inputs) over `t + h` steps driven by white inputs of seed `seed`
    /// for the first `t` steps and, for the last `h`, the fixed inputs `2 (-1)^j` (input `j`),
    /// so that a forecast that ignored them would be biased.
    fn with_inputs_run(truth: &InnovationsModel, t: usize, h: usize, seed: u64) -> (Mat<f64>, Mat<f64>) {
        let mut u = crate::simulate::white_input(Mat::<f64>::identity(2, 2).as_ref(), t + h, seed + 1).unwrap();
        for i in t..t + h {
            for j in 0..2 {
                u[(i, j)] = if j % 2 == 0 { 2.0 } else { -2.0 };
            }
        }
        let system = crate::model::SystemModel::Innovations(truth.clone());
        let y = crate::simulate::simulate_with_inputs(&system, u.as_ref(), seed, false).unwrap().outputs;
        (y, u)
    }

    #[test]
    fn with_inputs_the_mean_follows_the_model_over_the_future_inputs() {
        let truth = crate::test_systems::paper_with_inputs();
        let f = Predictor::Static(design_ce(&truth).unwrap().predictor);
        let (y, u) = with_inputs_run(&truth, 120, 6, 31);
        let (past, fut) = (u.as_ref().subrows(0, 100), u.as_ref().subrows(100, 6));
        let fc = forecast_with_inputs(&truth, &f, y.as_ref().subrows(0, 100), past, fut).unwrap();
        // x~_T = A x~_{T-1} + B u_{T-1} + K (y_{T-1} - C x~_{T-1} - D u_{T-1}), then the model.
        let states = f.predict_states_with_inputs(y.as_ref().subrows(0, 100), past).unwrap();
        let last = Mat::from_fn(3, 1, |i, _| states[(99, i)]);
        let u_last = past.row(99).transpose().as_mat().to_owned();
        let innov = y[(99, 0)] - (truth.c() * &last + truth.d() * &u_last)[(0, 0)];
        let mut x = truth.a() * &last + truth.b() * &u_last + truth.k() * innov;
        for i in 0..6 {
            let ui = fut.row(i).transpose().as_mat().to_owned();
            let want = (truth.c() * &x + truth.d() * &ui)[(0, 0)];
            assert!(
                (want - fc.mean[(i, 0)]).abs() < 1e-12 * (1.0 + want.abs()),
                "step {i}: {want} vs {}",
                fc.mean[(i, 0)]
            );
            x = truth.a() * &x + truth.b() * &ui;
        }
        // The covariances are the output-only model's: the future inputs are known.
        let f0 = Predictor::Static(design_ce(&paper()).unwrap().predictor);
        let fc0 = forecast(&paper(), &f0, y.as_ref().subrows(0, 100), 6).unwrap();
        for (a, b) in fc.covariance.iter().zip(&fc0.covariance) {
            assert!((a[(0, 0)] - b[(0, 0)]).abs() < 1e-12 * b[(0, 0)]);
        }
    }

    #[test]
    fn with_inputs_the_errors_are_unbiased_with_the_model_covariance() {
        // Monte Carlo over independent runs, each with its own inputs: the forecast errors
        // have mean zero (the future inputs' effect is in the mean) and the model's variance.
        let truth = crate::test_systems::paper_with_inputs();
        let f = Predictor::Static(design_ce(&truth).unwrap().predictor);
        let (t, h, reps) = (200, 8, 3000u64);
        let mut sum = vec![0.0; h];
        let mut sq = vec![0.0; h];
        let mut first = None;
        for rep in 0..reps {
            let (y, u) = with_inputs_run(&truth, t, h, 7000 + 2 * rep);
            let fc = forecast_with_inputs(
                &truth,
                &f,
                y.as_ref().subrows(0, t),
                u.as_ref().subrows(0, t),
                u.as_ref().subrows(t, h),
            )
            .unwrap();
            for i in 0..h {
                let e = y[(t + i, 0)] - fc.mean[(i, 0)];
                sum[i] += e;
                sq[i] += e * e;
            }
            first.get_or_insert(fc);
        }
        let fc = first.unwrap();
        for i in 0..h {
            let var = fc.covariance[i][(0, 0)];
            let mean = sum[i] / reps as f64;
            let second = sq[i] / reps as f64;
            // 4 sampling sd of a mean and of a Gaussian second moment (sd sqrt(2) var / sqrt(N)).
            assert!(mean.abs() < 4.0 * (var / reps as f64).sqrt(), "step {i}: mean error {mean}, var {var}");
            assert!(
                (second - var).abs() < 4.0 * 2f64.sqrt() * var / (reps as f64).sqrt(),
                "step {i}: {second} vs {var}"
            );
        }
    }

    #[test]
    fn with_inputs_bad_shapes_and_values_are_errors_naming_them() {
        let truth = crate::test_systems::paper_with_inputs();
        let f = Predictor::Static(design_ce(&truth).unwrap().predictor);
        let y = Mat::<f64>::zeros(20, 1);
        let call = |u: Mat<f64>, fut: Mat<f64>| {
            forecast_with_inputs(&truth, &f, y.as_ref(), u.as_ref(), fut.as_ref()).unwrap_err().to_string()
        };
        let e = call(Mat::zeros(19, 2), Mat::zeros(3, 2));
        assert!(e.contains("u:") || e.contains("`u`"), "{e}");
        assert!(call(Mat::zeros(20, 2), Mat::zeros(3, 1)).contains("future inputs"));
        assert!(call(Mat::zeros(20, 2), Mat::zeros(0, 2)).contains("steps"));
        let mut bad = Mat::<f64>::zeros(3, 2);
        bad[(1, 0)] = f64::NAN;
        assert!(call(Mat::zeros(20, 2), bad).contains("future inputs"));
    }

    #[test]
    fn covariance_matches_a_monte_carlo_of_the_true_model() {
        let reps = 4000;
        let two = InnovationsModel::new(
            mat![[0.7, 0.2], [-0.1, 0.5]],
            mat![[1.0, 0.0], [0.3, 1.0]],
            mat![[0.4, 0.1], [0.0, 0.3]],
            mat![[1.0, 0.2], [0.2, 0.5]],
        )
        .unwrap();
        let truth = paper();
        let optimal = Predictor::Static(design_ce(&truth).unwrap().predictor);
        let half = Predictor::Static(StaticPredictor::output_only(
            truth.a().to_owned(),
            truth.c().to_owned(),
            truth.k().to_owned() * 0.5,
        ));
        let two_ce = Predictor::Static(design_ce(&two).unwrap().predictor);
        for (model, f) in [(&truth, &optimal), (&truth, &half), (&two, &two_ce)] {
            let (fc, empirical) = monte_carlo(model, f, 300, 12, reps);
            for (i, (want, got)) in fc.covariance.iter().zip(&empirical).enumerate() {
                for a in 0..model.m() {
                    for b in 0..model.m() {
                        // Sampling sd of a covariance entry: sqrt((S_aa S_bb + S_ab^2) / N); 4 sd.
                        let sd = ((want[(a, a)] * want[(b, b)] + want[(a, b)].powi(2)) / reps as f64).sqrt();
                        assert!(
                            (got[(a, b)] - want[(a, b)]).abs() < 4.0 * sd,
                            "step {i} entry ({a}, {b}): Monte Carlo {} vs model {}",
                            got[(a, b)],
                            want[(a, b)]
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn an_unstable_model_s_overflowing_forecast_is_an_error_naming_the_step() {
        let model =
            InnovationsModel::new(mat![[1.2, 0.0], [0.0, 0.5]], mat![[1.0, 1.0]], mat![[0.9], [0.1]], mat![[1.0]])
                .unwrap();
        let f = Predictor::Static(design_ce(&model).unwrap().predictor);
        let y = simulate_innovations(&paper(), 50, 3, false).unwrap().outputs;
        let fc = forecast(&model, &f, y.as_ref(), 100).unwrap();
        assert!(fc.mean.col(0).iter().chain(fc.std.col(0).iter()).all(|v| v.is_finite()));
        let e = forecast(&model, &f, y.as_ref(), 5000).unwrap_err().to_string();
        assert!(e.contains("`steps` = 5000") && e.contains("rho(A) = 1.2") && e.contains("overflows"), "{e}");
    }

    #[test]
    fn mean_follows_the_model_from_the_last_state() {
        let truth = paper();
        let f = Predictor::Static(design_ce(&truth).unwrap().predictor);
        let y = simulate_innovations(&truth, 100, 2, false).unwrap().outputs;
        let fc = forecast(&truth, &f, y.as_ref(), 4).unwrap();
        let states = f.predict_states(y.as_ref()).unwrap();
        // x~_T = A x~_{T-1} + K (y_{T-1} - C x~_{T-1}).
        let last = Mat::from_fn(3, 1, |i, _| states[(99, i)]);
        let innov = y[(99, 0)] - (truth.c() * &last)[(0, 0)];
        let mut x = truth.a() * &last + truth.k() * innov;
        for i in 0..4 {
            assert!(((truth.c() * &x)[(0, 0)] - fc.mean[(i, 0)]).abs() < 1e-12);
            x = truth.a() * &x;
        }
        assert!((fc.covariance[0][(0, 0)] - truth.r()[(0, 0)]).abs() < 1e-12);
        assert!(forecast(&truth, &f, y.as_ref(), 0).is_err());
    }
}
