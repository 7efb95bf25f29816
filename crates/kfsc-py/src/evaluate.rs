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
/// input_signal : array_like, shape (N, m_u), optional
///     Instead: one recorded input (a fixed design). ``J^2`` is the noise part plus
///     ``(1/N) sum_k ||d_k||^2``, ``d`` the noise-free error of the filter on the true system
///     driven by this signal from rest (what ``kfsc run`` uses for ``[input] kind = "file"``).
///
/// Returns
/// -------
/// dict
///     ``{"j_state": float, "j_output": float, "stable": bool, "basis": str, "method": str}``;
///     both J are ``math.inf`` (and ``stable`` is False) when the joint system of truth and
///     filter is not stable. ``basis`` says which alignment was used: ``"observability"``,
///     ``"true"`` or ``"model"``; ``method`` how J was computed: ``"error_coordinates"``,
///     ``"direct_coordinates"`` (a static filter whose alignment could not be inverted, or
///     whose error-coordinate solve failed its check), ``"fir_closed_form"`` or ``"unstable"``.
///
/// Raises
/// ------
/// ValueError
///     The filter and the truth have different output counts, ``basis="true"`` with
///     different orders, or an unknown ``basis``.
/// RiccatiError
///     A noise-form truth without a stabilizing Riccati solution.
#[pyfunction]
#[pyo3(signature = (true_model, filter, basis = None, input_covariance = None, input_prbs = None, input_signal = None))]
pub(crate) fn evaluate<'py>(
    py: Python<'py>,
    true_model: &Bound<'py, PyAny>,
    filter: PyRef<'py, PyFilter>,
    basis: Option<&str>,
    input_covariance: Option<&Bound<'py, PyAny>>,
    input_prbs: Option<&Bound<'py, PyAny>>,
    input_signal: Option<&Bound<'py, PyAny>>,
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
    let given: Vec<&str> = [
        ("`input_covariance`", input_covariance.is_some()),
        ("`input_prbs`", input_prbs.is_some()),
        ("`input_signal`", input_signal.is_some()),
    ]
    .iter()
    .filter_map(|(name, g)| g.then_some(*name))
    .collect();
    if given.len() > 1 {
        return Err(PyValueError::new_err(format!(
            "{} were given: pass one input description, not both",
            given.join(" and ")
        )));
    }
    let j = if let Some(prbs) = input_prbs {
        let pair: (Bound<'py, PyAny>, Bound<'py, PyAny>) = prbs.extract().map_err(|_| {
            pyo3::exceptions::PyTypeError::new_err("`input_prbs` must be a pair (amplitude, period), e.g. (1.0, 3)")
        })?;
        let amplitude = crate::convert::real("input_prbs[0] (amplitude)", &pair.0)?;
        let period = crate::convert::count("input_prbs[1] (period)", &pair.1, 1)?;
        // The doubling of the weighted power sums: about 4 log2(P) products of the joint size.
        let work = work * (2.0 + 4.0 * (period as f64 + 1.0).log2());
        let prbs = kfsc_core::evaluate::Prbs { amplitude, period };
        core_call_sized(py, work, || kfsc_core::evaluate::evaluate_with_prbs(&truth, predictor, s.as_ref(), &prbs))?
    } else if let Some(signal) = input_signal {
        let u = crate::convert::trajectory("input_signal", signal)?;
        kfsc_core::linalg::check_finite("input_signal", u.as_ref()).map_err(to_py)?;
        if u.nrows() == 0 {
            return Err(PyValueError::new_err("`input_signal` has 0 rows; expected shape (N, m_u) with N >= 1"));
        }
        if u.ncols() != truth.inputs() {
            return Err(PyValueError::new_err(format!(
                "`input_signal` has {} columns; the true system has {} measured inputs (shape (N, m_u))",
                u.ncols(),
                truth.inputs()
            )));
        }
        // One pass of the noise-free error system over the signal (an FIR filter's taps
        // per row), on top of the noise part.
        let taps = match predictor {
            kfsc_core::Predictor::Static(_) => 1.0,
            kfsc_core::Predictor::Fir(f) => f.phi_v.len() as f64,
        };
        let work = work + 4.0 * u.nrows() as f64 * joint * (joint + u.ncols() as f64) * taps;
        core_call_sized(py, work, || {
            kfsc_core::evaluate::evaluate_with_input_signal(&truth, predictor, s.as_ref(), u.as_ref())
        })?
    } else {
        match (input_covariance, truth.inputs()) {
            (None, 0) => core_call_sized(py, work, || kfsc_core::evaluate(&truth, predictor, s.as_ref()))?,
            (None, mu) => {
                return Err(PyValueError::new_err(format!(
                    "the true system has {mu} measured inputs: pass `input_covariance` ({mu}, {mu}), the covariance \
                     of a white input, `input_prbs` (amplitude, period) or `input_signal` (N, {mu}), a recorded input"
                )))
            }
            (Some(cov), _) => {
                let cov = crate::convert::matrix("input_covariance", cov, "(m_u, m_u)")?;
                core_call_sized(py, work, || {
                    kfsc_core::evaluate::evaluate_with_inputs(&truth, predictor, s.as_ref(), cov.as_ref())
                })?
            }
        }
    };
    let out = PyDict::new(py);
    out.set_item("j_state", j.j_state)?;
    out.set_item("j_output", j.j_output)?;
    out.set_item("stable", j.stable)?;
    out.set_item("basis", basis)?;
    out.set_item("method", j.method.name())?;
    Ok(out)
}
