//! `kfsc.evaluate`: the exact error `J` of a filter against a true system (Sec. 6).

use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;

use kfsc_core::evaluate::alignment;

use crate::errors::{core_call_sized, to_py};
use crate::filter::PyFilter;
use crate::model::innovations_of;

/// The exact mean-square prediction error of a filter against the true system (the error
/// ``J`` of (3), Sec. 6).
///
/// With ``x_k`` the true innovations-form state (the optimal one-step prediction) and
/// ``x~_k`` the filter's,
///
/// .. math::
///
///     J_state  = sqrt( lim (1/T) sum ||x_k - S x~_k||^2 )
///     J_output = sqrt( lim (1/T) sum ||C x_k - C^ x~_k||^2 )
///
/// computed exactly from stationary covariances (a Lyapunov equation for the static filter,
/// a closed form for the FIR filter), not by simulation. ``J_output`` is basis-free: the
/// excess one-step output prediction error over the optimal Kalman filter. ``S`` maps the
/// filter's state basis to the true one: ``S = O_f^+ O^_f`` (28) with ``O^_f`` of the
/// identification when the filter was designed on an :class:`IdentifiedModel`;
/// ``S = I`` with ``basis="true"``; otherwise ``S = O_f^+ O_f(A^, C^)`` from the model's
/// own matrices on ``f = max(n, n^) + 1`` block rows.
///
/// Parameters
/// ----------
/// true_model : InnovationsModel or NoiseModel
///     The true system (a noise model is converted to innovations form through (4)).
/// filter : Filter
///     A filter from :func:`ce_filter` or :func:`robust_filter`.
/// basis : {None, "true"}, default None
///     ``"true"`` when the filter's model is in the true state basis (``S = I``; the
///     orders must agree).
/// input_covariance : array_like, shape (m_u, m_u), optional
///     For a true system with measured inputs (``B``): the covariance of a white Gaussian
///     input; ``J^2`` is then the noise part plus the input part, which depends on
///     ``B - S B^`` and ``D - D^`` (zero for the exact model; docs/inputs.md).
/// input_prbs : (float, int), optional
///     Instead of ``input_covariance``: the input is a stationary (random-phase) PRBS of this
///     ``(amplitude, period)``, each input column independent; ``J`` is exact for it (it
///     depends on the input's autocovariance ``amplitude^2 (1 - |tau|/period)`` only).
///
/// Returns
/// -------
/// dict
///     ``{"j_state": float, "j_output": float, "stable": bool, "basis": str}``; both J are
///     ``math.inf`` (and ``stable`` is False) when the joint system of truth and filter is
///     not stable. ``basis`` says which alignment was used: ``"observability"``, ``"true"``
///     or ``"model"``.
///
/// Raises
/// ------
/// ValueError
///     The filter and the truth have different output counts, ``basis="true"`` with
///     different orders, or an unknown ``basis``.
/// RiccatiError
///     A noise-form truth without a stabilizing Riccati solution.
#[pyfunction]
#[pyo3(signature = (true_model, filter, basis = None, input_covariance = None, input_prbs = None))]
pub(crate) fn evaluate<'py>(
    py: Python<'py>,
    true_model: &Bound<'py, PyAny>,
    filter: PyRef<'py, PyFilter>,
    basis: Option<&str>,
    input_covariance: Option<&Bound<'py, PyAny>>,
    input_prbs: Option<&Bound<'py, PyAny>>,
) -> PyResult<Bound<'py, PyDict>> {
    let truth = innovations_of("true_model", true_model)?;
    let model = &filter.source.model;
    if model.m() != truth.m() {
        return Err(PyValueError::new_err(format!(
            "the filter has m = {} outputs, the true system {}",
            model.m(),
            truth.m()
        )));
    }
    let true_basis = match basis {
        None => false,
        Some("true") => true,
        Some(other) => {
            return Err(PyValueError::new_err(format!("`basis` = {other:?}; the only value allowed is \"true\"")))
        }
    };
    let observability = filter.source.observability.as_ref().map(|o| o.as_ref());
    let (s, basis) = alignment(&truth, model, observability, true_basis, None).map_err(to_py)?;
    let basis = basis.name();
    let predictor = &filter.predictor;
    // A Lyapunov equation of the joint state (static filter), or O(T_h^2) products (FIR).
    let joint = (truth.n() + model.n()) as f64;
    let work = match predictor {
        kfsc_core::Predictor::Static(_) => 100.0 * joint.powi(3),
        kfsc_core::Predictor::Fir(f) => 10.0 * (f.phi_v.len() as f64).powi(2) * joint.powi(2),
    };
    if let Some(prbs) = input_prbs {
        if input_covariance.is_some() {
            return Err(PyValueError::new_err("pass one of `input_covariance` and `input_prbs`, not both"));
        }
        let pair: (Bound<'py, PyAny>, Bound<'py, PyAny>) = prbs.extract().map_err(|_| {
            pyo3::exceptions::PyTypeError::new_err("`input_prbs` must be a pair (amplitude, period), e.g. (1.0, 3)")
        })?;
        let amplitude = crate::convert::real("input_prbs[0] (amplitude)", &pair.0)?;
        let period = crate::convert::count("input_prbs[1] (period)", &pair.1, 1)?;
        // The doubling of the weighted power sums: about 4 log2(P) products of the joint size.
        let work = work * (2.0 + 4.0 * (period as f64 + 1.0).log2());
        let prbs = kfsc_core::evaluate::Prbs { amplitude, period };
        let j = core_call_sized(py, work, || {
            kfsc_core::evaluate::evaluate_with_prbs(&truth, predictor, s.as_ref(), &prbs)
        })?;
        let out = PyDict::new(py);
        out.set_item("j_state", j.j_state)?;
        out.set_item("j_output", j.j_output)?;
        out.set_item("stable", j.stable)?;
        out.set_item("basis", basis)?;
        return Ok(out);
    }
    let j = match (input_covariance, truth.inputs()) {
        (None, 0) => core_call_sized(py, work, || kfsc_core::evaluate(&truth, predictor, s.as_ref()))?,
        (None, mu) => {
            return Err(PyValueError::new_err(format!(
                "the true system has {mu} measured inputs: pass `input_prbs` (amplitude, period) or `input_covariance` ({mu}, {mu}), the covariance of a \
                 white input"
            )))
        }
        (Some(cov), _) => {
            let cov = crate::convert::matrix("input_covariance", cov, "(m_u, m_u)")?;
            core_call_sized(py, work, || {
                kfsc_core::evaluate::evaluate_with_inputs(&truth, predictor, s.as_ref(), cov.as_ref())
            })?
        }
    };
    let out = PyDict::new(py);
    out.set_item("j_state", j.j_state)?;
    out.set_item("j_output", j.j_output)?;
    out.set_item("stable", j.stable)?;
    out.set_item("basis", basis)?;
    Ok(out)
}
