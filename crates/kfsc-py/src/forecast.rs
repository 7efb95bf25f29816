//! `kfsc.forecast`: the h-step forecast after the data, with the model's error covariance.

use faer::Mat;
use numpy::PyArray3;
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::convert::{array1, array2, array3, count, trajectory};
use crate::errors::core_call;
use crate::filter::PyFilter;
use crate::validate::{centred_with_inputs, input_means, trajectory_with_gaps};

/// The forecast after outputs ``y`` (NaN or masked entries: not observed).
///
/// From the filter's state ``x~_T`` after the data, ``y^_{T+i} = C^ A^^i x~_T`` with error
/// covariance ``C^ P_i C^' + R^``, ``P_0 = Sigma`` (the filter's stationary state error
/// covariance under its model) and ``P_{i+1} = A^ P_i A^' + K^ R^ K^'``. With measured
/// inputs, ``u`` (the inputs that drove ``y``) and ``u_future`` (the inputs over the
/// forecast, known) move the mean: ``y^_{T+i} = C^ x^_{T+i} + D^ u_{T+i}``,
/// ``x^_{T+i+1} = A^ x^_{T+i} + B^ u_{T+i}``; the means recorded by
/// ``identify(..., detrend="mean")`` are removed from ``y``, ``u`` and ``u_future`` and
/// added back to the mean. Releases the GIL.
///
/// Parameters
/// ----------
/// filter : Filter
///     From :func:`ce_filter` or :func:`robust_filter`.
/// y : array_like, shape (T, m)
///     Outputs up to the forecast's start.
/// steps : int, optional
///     Steps ``h`` to forecast (1 .. 1000000); with ``u_future``, its row count (the
///     default; a different ``steps`` is an error).
/// u : array_like, shape (T, m_u), optional
///     The measured inputs that drove ``y`` (complete), for a filter on a model with inputs.
/// u_future : array_like, shape (h, m_u), optional
///     The inputs over the forecast (complete), with ``u``.
///
/// Returns
/// -------
/// dict
///     ``mean`` (h, m), ``std`` (h, m; one sigma), ``covariance`` (h, m, m) and ``state``
///     (n,), the filter's state after the data.
#[pyfunction]
#[pyo3(signature = (filter, y, steps = None, u = None, u_future = None))]
pub(crate) fn forecast<'py>(
    py: Python<'py>,
    filter: &Bound<'py, PyFilter>,
    y: &Bound<'py, PyAny>,
    steps: Option<&Bound<'py, PyAny>>,
    u: Option<&Bound<'py, PyAny>>,
    u_future: Option<&Bound<'py, PyAny>>,
) -> PyResult<Bound<'py, PyDict>> {
    let f = filter.get();
    let y = trajectory_with_gaps("y", y, f.predictor.outputs())?;
    let steps = steps.map(|s| count("steps", s, 1)).transpose()?;
    let mu = f.predictor.inputs();
    let fc = if mu == 0 {
        if u.is_some() || u_future.is_some() {
            return Err(PyValueError::new_err("`u` / `u_future` were given but this filter's model has no input"));
        }
        let steps = steps.ok_or_else(|| PyTypeError::new_err("forecast() missing the argument `steps`"))?;
        core_call(py, || kfsc_core::forecast(&f.source.model, &f.predictor, y.as_ref(), steps))?
    } else {
        let (y, u) = centred_with_inputs(f, y, u)?;
        let future = u_future.ok_or_else(|| {
            PyValueError::new_err(format!(
                "this filter's model has {mu} measured inputs: a forecast needs the inputs over it, \
                 `u_future` with shape (h, {mu})"
            ))
        })?;
        let future = trajectory("u_future", future)?;
        if future.ncols() != mu || steps.is_some_and(|h| h != future.nrows()) {
            let rows = steps.map_or("h".to_string(), |h| h.to_string());
            return Err(PyValueError::new_err(format!(
                "`u_future` must have shape ({rows}, {mu}), got ({}, {})",
                future.nrows(),
                future.ncols()
            )));
        }
        let (y_mean, u_mean) = input_means(f);
        let future = Mat::from_fn(future.nrows(), mu, |k, j| future[(k, j)] - u_mean[j]);
        let mut fc = core_call(py, || {
            kfsc_core::forecast_with_inputs(&f.source.model, &f.predictor, y.as_ref(), u.as_ref(), future.as_ref())
        })?;
        fc.add_mean(&y_mean);
        fc
    };
    let out = PyDict::new(py);
    out.set_item("mean", array2(py, fc.mean.as_ref()))?;
    out.set_item("std", array2(py, fc.std.as_ref()))?;
    let cov: Bound<'py, PyArray3<f64>> = array3(py, &fc.covariance);
    out.set_item("covariance", cov)?;
    out.set_item("state", array1(py, &fc.state))?;
    Ok(out)
}
