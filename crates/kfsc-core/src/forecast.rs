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

use faer::{Mat, MatRef};

use crate::error::{Error, Result};
use crate::filter::Predictor;
use crate::filter_missing::predict_states_missing;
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

/// The `steps`-step forecast after `y` (`T x m`, NaN = missing) of `predictor`, designed on
/// `model` (module docs).
///
/// Errors with [`Error::InvalidOption`] unless `1 <= steps <= MAX_STEPS`, and as
/// [`crate::filter_missing::predict_states_missing`] and
/// [`crate::validate::predicted_error`] do.
pub fn forecast(model: &InnovationsModel, predictor: &Predictor, y: MatRef<'_, f64>, steps: usize) -> Result<Forecast> {
    if steps == 0 || steps > MAX_STEPS {
        return Err(Error::invalid("steps", steps, format!("an integer with 1 <= steps <= {MAX_STEPS}")));
    }
    crate::validate::check_pair(model, predictor)?;
    if model.inputs() > 0 {
        return Err(Error::invalid(
            "filter",
            format!("a filter whose model has {} measured input(s)", model.inputs()),
            "an output-only filter: a forecast with inputs needs the future inputs, which forecasting does not take \
             yet (docs/inputs.md)",
        ));
    }
    let (t, m) = (y.nrows(), model.m());
    crate::linalg::check_shape("y", y, t, m, &format!("T x {m} (one column per output)"))?;
    // One more (missing) row: its state row is x~_T, computed from y_0 .. y_{T-1} only.
    let padded = Mat::from_fn(t + 1, m, |i, j| if i < t { y[(i, j)] } else { f64::NAN });
    let states = predict_states_missing(model, predictor, padded.as_ref())?;
    let n = model.n();
    let mut x = Mat::from_fn(n, 1, |i, _| states[(t, i)]);
    let state = (0..n).map(|i| x[(i, 0)]).collect();
    let (a, c, k, r) = (model.a(), model.c(), model.k(), model.r());
    let krk = symmetrize((k * r * k.transpose()).as_ref());
    let mut p = predicted_error(model, predictor)?.state;
    let mut mean = Mat::zeros(steps, m);
    let mut std = Mat::zeros(steps, m);
    let mut covariance = Vec::with_capacity(steps);
    for i in 0..steps {
        let yi = c * &x;
        let cov = symmetrize((c * &p * c.transpose() + r).as_ref());
        for j in 0..m {
            mean[(i, j)] = yi[(j, 0)];
            std[(i, j)] = cov[(j, j)].max(0.0).sqrt();
        }
        covariance.push(cov);
        x = a * &x;
        p = symmetrize((a * &p * a.transpose() + &krk).as_ref());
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
        assert!(e.contains("measured input") && e.contains("future inputs"), "{e}");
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
