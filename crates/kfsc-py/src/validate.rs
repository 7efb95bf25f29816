//! `kfsc.validate`: a filter on held-out data (whiteness, NIS, fit percent), as a dict with
//! the JSON field names of `kfsc validate --json`; and the reading of trajectories with
//! missing values (NaN, or the masked entries of a `numpy.ma.MaskedArray`).

use faer::Mat;
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};
use serde_json::Value;

use kfsc_core::validate::{report::to_json, validate_with_inputs, ValidateOptions};

use crate::convert::{count, trajectory};
use crate::errors::core_call;
use crate::filter::PyFilter;

/// An output trajectory in which NaN means "not observed"; the masked entries of a
/// `numpy.ma.MaskedArray` are read as NaN too. Checks the width against `m`.
pub(crate) fn trajectory_with_gaps(name: &str, obj: &Bound<'_, PyAny>, m: usize) -> PyResult<Mat<f64>> {
    let y = trajectory(name, obj)?;
    if y.ncols() != m {
        return Err(PyValueError::new_err(format!(
            "`{name}` must have shape (T, {m}) for this filter's m = {m} outputs, got ({}, {})",
            y.nrows(),
            y.ncols()
        )));
    }
    Ok(y)
}

/// A JSON value as Python objects; the strings `"inf"`, `"-inf"` and `"nan"` (the JSON
/// stand-ins for non-finite numbers) become floats.
pub(crate) fn to_python<'py>(py: Python<'py>, v: &Value) -> PyResult<Bound<'py, PyAny>> {
    Ok(match v {
        Value::Null => py.None().into_bound(py),
        Value::Bool(b) => b.into_pyobject(py)?.to_owned().into_any(),
        Value::Number(n) => match n.as_u64() {
            Some(u) => u.into_pyobject(py)?.into_any(),
            None => n.as_f64().unwrap_or(f64::NAN).into_pyobject(py)?.into_any(),
        },
        Value::String(s) => match s.as_str() {
            "inf" => f64::INFINITY.into_pyobject(py)?.into_any(),
            "-inf" => f64::NEG_INFINITY.into_pyobject(py)?.into_any(),
            "nan" => f64::NAN.into_pyobject(py)?.into_any(),
            other => other.into_pyobject(py)?.into_any(),
        },
        Value::Array(items) => {
            let list = PyList::empty(py);
            for item in items {
                list.append(to_python(py, item)?)?;
            }
            list.into_any()
        }
        Value::Object(map) => {
            let dict = PyDict::new(py);
            for (k, item) in map {
                dict.set_item(k, to_python(py, item)?)?;
            }
            dict.into_any()
        }
    })
}

/// Validates a filter on held-out outputs ``y`` that its model was not fitted to.
///
/// The normalised innovations ``nu_k = S^-1/2 (y_k - y^_k)``, with ``S = C^ Sigma C^' + R^``
/// the filter's own innovation covariance under its model (``R^`` for the CE filter with
/// ``L = K^``), are white with identity covariance if the model is right. Reported:
///
/// * ``ljung_box``: the portmanteau test over lags ``1 .. lags`` (Ljung-Box for one output,
///   Hosking's multivariate test otherwise): ``{"statistic", "dof", "p_value", "lags"}``,
///   ``dof = m^2 lags``;
/// * ``autocorrelation``: each component's autocorrelation at lags ``0 .. lags``
///   (``values``), the 99% band ``band_99 = 2.576 / sqrt(T)`` and the fraction outside it;
/// * ``nis``: the normalised innovation squared ``||nu_k||^2`` against ``chi2(m)``:
///   ``{"mean", "expected", "fraction_outside_99"}`` (``expected = m``; 1% outside the
///   central 99% interval under the model);
/// * ``fit_percent``: ``100 (1 - ||y - y^|| / ||y - mean(y)||)`` per output (MATLAB's
///   ``compare``) for the one-step and the ``horizon``-step prediction.
///
/// * ``input_cross_correlation`` (with inputs ``u`` only): the cross-correlation of each
///   normalised innovation with each input at lags ``0 .. lags`` (the input leading),
///   ``values[i][j][l]``, with the same 99% band ``band_99`` and the fraction outside it; a
///   wrong ``B^`` or ``D^`` shows as large values.
///
/// Missing values (NaN, or masked entries of a ``numpy.ma.MaskedArray``) are skipped by a
/// per-element update; the innovation statistics use the complete rows. With inputs, the
/// means recorded by ``identify(..., detrend="mean")`` are removed from ``y`` and ``u`` first
/// (as :meth:`Filter.predict` does). Releases the GIL.
///
/// Parameters
/// ----------
/// filter : Filter
///     From :func:`ce_filter` or :func:`robust_filter`.
/// y : array_like, shape (T, m)
///     Held-out outputs, one row per time step.
/// u : array_like, shape (T, m_u), optional
///     The measured inputs that drove ``y`` (complete), for a filter on a model with inputs.
/// lags : int, default 20
///     Lags of the autocorrelations and the portmanteau test.
/// horizon : int, default 5
///     Steps ahead of the k-step prediction.
/// skip : int, default 0
///     Leading steps left out of every statistic (the filter's start from ``x~_0 = 0``).
///
/// Returns
/// -------
/// dict
///     With the keys of ``kfsc validate --json``: ``samples``, ``rows_used``, ``skip``,
///     ``innovation_covariance``, ``ljung_box``, ``autocorrelation``, ``nis``,
///     ``fit_percent`` (and ``input_cross_correlation`` with inputs).
#[pyfunction]
#[pyo3(signature = (filter, y, u = None, lags = None, horizon = None, skip = None), text_signature = "(filter, y, u=None, lags=20, horizon=5, skip=0)")]
#[allow(clippy::too_many_arguments)]
pub(crate) fn validate<'py>(
    py: Python<'py>,
    filter: &Bound<'py, PyFilter>,
    y: &Bound<'py, PyAny>,
    u: Option<&Bound<'py, PyAny>>,
    lags: Option<&Bound<'py, PyAny>>,
    horizon: Option<&Bound<'py, PyAny>>,
    skip: Option<&Bound<'py, PyAny>>,
) -> PyResult<Bound<'py, PyAny>> {
    let f = filter.get();
    let y = trajectory_with_gaps("y", y, f.predictor.outputs())?;
    let (y, u) = centred_with_inputs(f, y, u)?;
    let defaults = ValidateOptions::default();
    let opts = ValidateOptions {
        lags: lags.map_or(Ok(defaults.lags), |v| count("lags", v, 1))?,
        horizon: horizon.map_or(Ok(defaults.horizon), |v| count("horizon", v, 1))?,
        skip: skip.map_or(Ok(defaults.skip), |v| count("skip", v, 0))?,
    };
    let v = core_call(py, || validate_with_inputs(&f.source.model, &f.predictor, y.as_ref(), u.as_ref(), &opts))?;
    to_python(py, &to_json(&v))
}

/// `y` and the inputs `u` of a call on `f` (required exactly when `f`'s model has inputs,
/// `T x m_u` and complete), less the means its model records (``detrend="mean"``); `u` is
/// `T x 0` without inputs.
pub(crate) fn centred_with_inputs(
    f: &PyFilter,
    y: Mat<f64>,
    u: Option<&Bound<'_, PyAny>>,
) -> PyResult<(Mat<f64>, Mat<f64>)> {
    let (m, mu) = (f.predictor.outputs(), f.predictor.inputs());
    match (u, mu) {
        (None, 0) => {
            let rows = y.nrows();
            Ok((y, Mat::zeros(rows, 0)))
        }
        (None, _) => Err(PyValueError::new_err(format!(
            "this filter's model has {mu} measured inputs: pass `u` with shape (T, {mu})"
        ))),
        (Some(_), 0) => Err(PyValueError::new_err("`u` was given but this filter's model has no input")),
        (Some(u), _) => {
            let u = trajectory("u", u)?;
            if u.ncols() != mu || u.nrows() != y.nrows() {
                return Err(PyValueError::new_err(format!(
                    "`u` must have shape ({}, {mu}), got ({}, {})",
                    y.nrows(),
                    u.nrows(),
                    u.ncols()
                )));
            }
            let (y_mean, u_mean) = input_means(f);
            Ok((
                Mat::from_fn(y.nrows(), m, |k, j| y[(k, j)] - y_mean[j]),
                Mat::from_fn(u.nrows(), mu, |k, j| u[(k, j)] - u_mean[j]),
            ))
        }
    }
}

/// `(y_mean, u_mean)` recorded with `f`'s model (zeros when none were).
pub(crate) fn input_means(f: &PyFilter) -> (Vec<f64>, Vec<f64>) {
    let (m, mu) = (f.predictor.outputs(), f.predictor.inputs());
    f.source.means.clone().unwrap_or_else(|| (vec![0.0; m], vec![0.0; mu]))
}
