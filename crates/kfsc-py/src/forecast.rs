//! `kfsc.forecast`: the h-step forecast after the data, with the model's error covariance.

use numpy::PyArray3;
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::convert::{array1, array2, array3, count};
use crate::errors::core_call;
use crate::filter::PyFilter;
use crate::validate::trajectory_with_gaps;

/// The ``steps``-step forecast after outputs ``y`` (NaN or masked entries: not observed).
///
/// From the filter's state ``x~_T`` after the data, ``y^_{T+i} = C^ A^^i x~_T`` with error
/// covariance ``C^ P_i C^' + R^``, ``P_0 = Sigma`` (the filter's stationary state error
/// covariance under its model) and ``P_{i+1} = A^ P_i A^' + K^ R^ K^'``. Releases the GIL.
///
/// Parameters
/// ----------
/// filter : Filter
///     From :func:`ce_filter` or :func:`robust_filter`.
/// y : array_like, shape (T, m)
///     Outputs up to the forecast's start.
/// steps : int
///     Steps ``h`` to forecast (1 .. 1000000).
///
/// Returns
/// -------
/// dict
///     ``mean`` (h, m), ``std`` (h, m; one sigma), ``covariance`` (h, m, m) and ``state``
///     (n,), the filter's state after the data.
#[pyfunction]
#[pyo3(signature = (filter, y, steps))]
pub(crate) fn forecast<'py>(
    py: Python<'py>,
    filter: &Bound<'py, PyFilter>,
    y: &Bound<'py, PyAny>,
    steps: &Bound<'py, PyAny>,
) -> PyResult<Bound<'py, PyDict>> {
    let f = filter.get();
    let y = trajectory_with_gaps("y", y, f.predictor.outputs())?;
    let steps = count("steps", steps, 1)?;
    let fc = core_call(py, || kfsc_core::forecast(&f.source.model, &f.predictor, y.as_ref(), steps))?;
    let out = PyDict::new(py);
    out.set_item("mean", array2(py, fc.mean.as_ref()))?;
    out.set_item("std", array2(py, fc.std.as_ref()))?;
    let cov: Bound<'py, PyArray3<f64>> = array3(py, &fc.covariance);
    out.set_item("covariance", cov)?;
    out.set_item("state", array1(py, &fc.state))?;
    Ok(out)
}
