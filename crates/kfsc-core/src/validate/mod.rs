//! Validation of a filter on held-out data: is the learned filter any good on *these* data?
//!
//! Over outputs `y_0 .. y_{T-1}` that the model was not fitted to, the filter's one-step
//! predictions `y^_k = C^ x~_k` give the innovations `y_k - y^_k`. Under the model they are
//! white with covariance `S = C^ Sigma C^' + R^` ([`predicted_error`]; `S = R^` for the CE
//! filter with `L = K^`), so the normalised innovations `nu_k = S^{-1/2} (y_k - y^_k)` are
//! white with identity covariance, and
//!
//! * their autocorrelations at lags `1 .. L` lie within `+- 2.576 / sqrt(T)` (99%) but for
//!   about 1% of them, and the portmanteau statistic ([`portmanteau()`]) is `chi2(m^2 L)`;
//! * the normalised innovation squared `NIS_k = ||nu_k||^2` is `chi2(m)`: mean `m`, and 1% of
//!   the steps outside the central 99% interval `[q_0.005, q_0.995]`;
//! * fit percent ([`fit`]) says how much of the output's variation the one-step and k-step
//!   predictions explain.
//!
//! The first `skip` steps (the filter's start from `x~_0 = 0`) are left out of every number.
//! Missing entries (NaN) are handled by [`crate::filter_missing`]; the innovation statistics
//! then use the complete rows only (a row with a gap has no full innovation), normalised by
//! the stationary `S` (which understates the error for a few steps after a long gap), and
//! fit percent leaves out the missing entries. A portmanteau test over complete rows that
//! were not consecutive treats them as if they were.
//!
//! With measured inputs ([`validate_with_inputs`]): the predictions are
//! `y^_k = C^ x~_k + D^ u_k` (the k-step ones propagate `B^ u`), and the cross-correlation of
//! the normalised innovations with the inputs at lags `0 .. L` ([`cross`]) has the same 99%
//! band: outside it, the model's `B^`, `D^` miss part of the input's effect.

pub mod chi2;
pub mod cross;
pub mod fit;
pub mod information;
pub mod portmanteau;
pub mod predicted;
pub mod report;

use faer::{Mat, MatRef};

use crate::error::{Error, Result};
use crate::filter::Predictor;
use crate::filter_missing::predict_states_missing_with_inputs;
use crate::jacobi::graded_symmetric_function;
use crate::linalg::symmetric_function;
use crate::model::InnovationsModel;

pub use cross::{cross_correlation, CrossCorrelation};
pub use fit::{fit_percent, k_step_predictions};
pub use portmanteau::{autocorrelation, autocovariances, portmanteau, Portmanteau, Z_995};
pub use predicted::{check_pair, predicted_error, PredictedError};

/// Options of [`validate`].
#[derive(Debug, Clone, PartialEq)]
pub struct ValidateOptions {
    /// Lags `L` of the autocorrelations and the portmanteau test (default 20).
    pub lags: usize,
    /// Horizon `k` of the k-step prediction (default 5).
    pub horizon: usize,
    /// Leading steps left out of every statistic (the filter's transient; default 0).
    pub skip: usize,
}

impl Default for ValidateOptions {
    fn default() -> Self {
        ValidateOptions { lags: 20, horizon: 5, skip: 0 }
    }
}

/// The normalised innovation squared against `chi2(m)`.
#[derive(Debug, Clone, PartialEq)]
pub struct Nis {
    /// Mean of `NIS_k` over the steps used.
    pub mean: f64,
    /// Its expectation `m` under the model.
    pub expected: f64,
    /// Fraction of the steps with `NIS_k` outside `[q_0.005, q_0.995]` of `chi2(m)`
    /// (0.01 under the model).
    pub fraction_outside_99: f64,
}

/// Fit percent per output.
#[derive(Debug, Clone, PartialEq)]
pub struct FitPercent {
    /// One-step prediction.
    pub one_step: Vec<f64>,
    /// `k`-step prediction.
    pub k_step: Vec<f64>,
    /// `k`.
    pub horizon: usize,
}

/// Everything [`validate`] computes.
#[derive(Debug, Clone, PartialEq)]
pub struct Validation {
    /// Rows of the data `T`.
    pub samples: usize,
    /// Leading steps left out.
    pub skip: usize,
    /// The filter's innovation covariance `S` under its model (`m x m`).
    pub innovation_covariance: Mat<f64>,
    /// Normalised innovations `S^{-1/2} (y_k - y^_k)` of the rows used (steps `>= skip`,
    /// complete rows), one row per step.
    pub innovations: Mat<f64>,
    /// The time step of each row of `innovations`.
    pub steps: Vec<usize>,
    /// Autocorrelation of each normalised innovation component at lags `0 .. L`.
    pub autocorrelation: Vec<Vec<f64>>,
    /// Half-width of the 99% band of a white autocorrelation, `2.576 / sqrt(T_used)`.
    pub band_99: f64,
    /// Fraction of the autocorrelations at lags `1 .. L` outside the band.
    pub fraction_outside_band: f64,
    /// The portmanteau test (Ljung-Box for `m = 1`, Hosking for `m > 1`).
    pub ljung_box: Portmanteau,
    /// NIS against its expectation.
    pub nis: Nis,
    /// Fit percent of the one-step and k-step predictions.
    pub fit_percent: FitPercent,
    /// One-step predictions `y^_k` (`T x m`).
    pub one_step: Mat<f64>,
    /// `k`-step predictions `y^_{k|k-h}` (`T x m`; NaN for the first `h - 1` rows).
    pub k_step: Mat<f64>,
    /// Cross-correlation of the normalised innovations with the inputs (`None` without
    /// inputs).
    pub input_cross_correlation: Option<CrossCorrelation>,
}

/// Validates `predictor`, designed on `model`, on held-out outputs `y` (`T x m`; NaN marks a
/// missing entry): module docs.
///
/// Most multiply-adds the k-step predictions with inputs may take (a few seconds).
const MAX_K_STEP_WORK: f64 = 2e9;

/// Errors with [`Error::InvalidOption`] for `lags` or `horizon` 0, `horizon` of at least the
/// number of rows, or when fewer than
/// `lags + 2` complete rows remain after `skip`; [`Error::Shape`] when `y`, the predictor and
/// the model disagree; [`Error::NonFinite`] for an infinite entry.
pub fn validate(
    model: &InnovationsModel,
    predictor: &Predictor,
    y: MatRef<'_, f64>,
    options: &ValidateOptions,
) -> Result<Validation> {
    let u = Mat::<f64>::zeros(y.nrows(), 0);
    validate_with_inputs(model, predictor, y, u.as_ref(), options)
}

/// [`validate`] with the measured inputs `u` (`T x m_u`, complete) that drove `y`; `m_u = 0`
/// (a `T x 0` `u`) is [`validate`]. Errors as [`validate`], and with [`Error::Shape`] when
/// `u` does not have a row per row of `y` and the model's `m_u` columns.
pub fn validate_with_inputs(
    model: &InnovationsModel,
    predictor: &Predictor,
    y: MatRef<'_, f64>,
    u: MatRef<'_, f64>,
    options: &ValidateOptions,
) -> Result<Validation> {
    check_pair(model, predictor)?;
    let mu = model.inputs();
    crate::linalg::check_shape("u", u, y.nrows(), mu, &format!("T x {mu} (a row per row of y, one column per input)"))?;
    let m = model.m();
    crate::linalg::check_shape("y", y, y.nrows(), m, &format!("T x {m} (one column per output)"))?;
    if options.horizon == 0 || options.horizon >= y.nrows() {
        // A k-step prediction needs k rows before it: k >= T leaves none to score (and its
        // cost grows with k).
        return Err(Error::invalid(
            "horizon",
            options.horizon,
            format!("a positive integer (steps ahead) below the {} rows of the data", y.nrows()),
        ));
    }
    if options.lags == 0 {
        return Err(Error::invalid("lags", 0, "a positive integer"));
    }
    if mu > 0 {
        // With inputs each k-step prediction runs k steps of the model from its origin.
        let (t, k, n) = (y.nrows() as f64, options.horizon as f64, model.n() as f64);
        let work = (t - k + 1.0) * k * n * (n + mu as f64);
        if work > MAX_K_STEP_WORK {
            return Err(Error::invalid(
                "horizon",
                options.horizon,
                format!(
                    "a horizon whose k-step predictions with inputs cost at most {MAX_K_STEP_WORK:e} multiply-adds \
                     (this one: {work:.2e}; use a shorter horizon or less data)"
                ),
            ));
        }
    }
    let states = predict_states_missing_with_inputs(model, predictor, y, u)?;
    let one_step =
        crate::filter::checked_predictions(&states * predictor.c().transpose() + u * predictor.d().transpose())?;
    let k_step = if mu == 0 {
        k_step_predictions(model.a(), predictor.c(), states.as_ref(), options.horizon)
    } else {
        cross::k_step_predictions_with_inputs(
            model.a(),
            model.b(),
            predictor.c(),
            predictor.d(),
            states.as_ref(),
            u,
            options.horizon,
        )
    };
    // Its first k - 1 rows are NaN by definition (not predicted); the rest must be finite.
    crate::filter::check_predictions(k_step.as_ref(), options.horizon - 1)?;

    let predicted = predicted_error(model, predictor)?;
    let s = predicted.output;
    // The symmetric S^{-1/2}; for outputs in very different units, whose S the tridiagonal
    // eigensolver cannot resolve, by Jacobi rotations (crate::jacobi), which can.
    let what = "filter's innovation covariance";
    let s_inv_half = match symmetric_function(s.as_ref(), what, |v| 1.0 / v.sqrt()) {
        Err(Error::SingularCovariance { .. }) => graded_symmetric_function(s.as_ref(), what, |v| 1.0 / v.sqrt())?,
        other => other?,
    };
    let steps: Vec<usize> = (options.skip..y.nrows()).filter(|&k| (0..m).all(|j| !y[(k, j)].is_nan())).collect();
    if steps.len() < options.lags.saturating_add(2) {
        return Err(Error::invalid(
            "lags",
            options.lags,
            format!(
                "fewer than the {} complete rows after skip = {} (the data have {} rows, {} of them usable); \
                 use fewer lags or more data",
                steps.len(),
                options.skip,
                y.nrows(),
                steps.len()
            ),
        ));
    }
    let raw = Mat::from_fn(steps.len(), m, |i, j| y[(steps[i], j)] - one_step[(steps[i], j)]);
    let innovations = &raw * s_inv_half.transpose();

    let cov = autocovariances(&innovations, options.lags);
    let acf = autocorrelation(&cov);
    let used = steps.len() as f64;
    let band_99 = Z_995 / used.sqrt();
    let outside = acf.iter().flat_map(|r| r.iter().skip(1)).filter(|v| v.abs() > band_99).count();
    let fraction_outside_band = outside as f64 / (m * options.lags) as f64;
    let ljung_box = portmanteau(&innovations, options.lags)?;

    let (lo, hi) = (chi2::chi2_quantile(0.005, m as f64), chi2::chi2_quantile(0.995, m as f64));
    let nis_values: Vec<f64> =
        (0..innovations.nrows()).map(|i| (0..m).map(|j| innovations[(i, j)].powi(2)).sum::<f64>()).collect();
    let nis = Nis {
        mean: nis_values.iter().sum::<f64>() / used,
        expected: m as f64,
        fraction_outside_99: nis_values.iter().filter(|&&v| v < lo || v > hi).count() as f64 / used,
    };

    let fit_percent = FitPercent {
        one_step: fit_percent(y, one_step.as_ref(), options.skip),
        k_step: fit_percent(y, k_step.as_ref(), options.skip),
        horizon: options.horizon,
    };
    let input_cross_correlation = (mu > 0).then(|| cross_correlation(innovations.as_ref(), &steps, u, options.lags));
    Ok(Validation {
        samples: y.nrows(),
        skip: options.skip,
        innovation_covariance: s,
        innovations,
        steps,
        autocorrelation: acf,
        band_99,
        fraction_outside_band,
        ljung_box,
        nis,
        fit_percent,
        one_step,
        k_step,
        input_cross_correlation,
    })
}

#[cfg(test)]
mod tests;
