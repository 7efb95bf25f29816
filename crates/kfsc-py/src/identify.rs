//! `kfsc.identify` (Algorithm 1) and its result, `kfsc.IdentifiedModel`.

use faer::MatRef;
use numpy::{PyArray1, PyArray2};
use pyo3::prelude::*;
use pyo3::types::PyTuple;

use kfsc_core::identify::{
    identify_with_inputs, AutoRefine, ConsistencyCheck, Detrend, InputOptions, InputReport, OrderSelection, PemReport,
    Refine,
};
use kfsc_core::{IdentifiedModel, IdentifyOptions, InnovationsModel, Weighting};

use crate::convert::{array1, array2, count, matrix, trajectories, trajectory_views};
use crate::errors::{core_call, to_py};
use crate::model::PyInnovationsModel;

/// Identifies an innovations model (2) from output data by stochastic subspace
/// identification (Algorithm 1 of the paper, App. D).
///
/// With past and future stacks ``Y-_k = [y_{k-p}; ...; y_{k-1}]`` and
/// ``Y+_k = [y_k; ...; y_{k+f-1}]`` over ``N = T - p - f + 1`` columns:
///
/// .. math::
///
///     G^ = (sum Y+_k Y-_k') (sum Y-_k Y-_k')^{-1}                     (19)
///     G^ W = U diag(s) V',  keep the n largest: U1, S1, V1              (25)
///     O^_f = U1 S1^{1/2},   K^_p = S1^{1/2} V1' W^{-1}                  (26)
///
/// ``C^`` is the first block row of ``O^_f``, ``K^`` the last block column of ``K^_p``,
/// ``A^ = (O^_f upper)^+ (O^_f lower)``, and ``R^`` the covariance of the residual of the
/// first block row of the regression. ``W = Sigma^{1/2}``, the square root of the
/// normalised past covariance (``"moesp"``), or ``I`` (``"identity"``). Several
/// trajectories of one system sum their stacks' products. Releases the GIL.
///
/// Parameters
/// ----------
/// y : array_like, shape (T, m), or list of such arrays
///     One output trajectory (a 1-D array is read as ``(T, 1)``), or a list of numpy
///     arrays, several trajectories of one system.
/// order : int or "auto"
///     The state dimension ``n``, or ``"auto"`` to choose it from the canonical
///     correlations of past and future with an information criterion.
/// past : int, default 5
///     Past horizon ``p``.
/// future : int, default 5
///     Future horizon ``f``.
/// weighting : {"moesp", "identity"}, default "moesp"
///     The weighting ``W``.
/// noise : {"covariance", "algorithm1"}, default "covariance"
///     How ``K^, R^`` are obtained: from the residual covariances ``Q, S, R`` of the
///     estimated state sequence and the regular Riccati equation (``"covariance"``), or as
///     Algorithm 1 states them (``"algorithm1"``, the paper's).
/// refine : {"auto", "pem", "none"}, optional
///     Prediction-error refinement of ``(A, C, K)`` (with ``u``: ``(A, C, K, B, D)``, ``D``
///     held at 0 without feedthrough) from the subspace estimate (Levenberg-Marquardt), or
///     none (the paper's). ``"auto"`` refines when the record holds at least
///     :data:`AUTO_SAMPLES_PER_PARAMETER` (100) counted output values per free parameter
///     (``N m >= 100 d``, ``d = 2 n m`` plus the input parameters) and, without ``u``, the
///     order is at most one above the order ``a`` the canonical correlations support (the
///     choice of ``order="auto"``); shorter records, and orders above ``a + 1``, keep the
///     subspace estimate, which is the more accurate there (docs/accuracy.md). See
///     ``refinement`` and ``auto_refine`` of the result. Default (``None``) ``"auto"``,
///     with or without ``u``.
/// u : array_like, shape (T, m_u), or list of such arrays, optional
///     The measured inputs that drove ``y`` (one array per output trajectory, the same
///     rows): identifies ``x+ = A x + B u + K e``, ``y = C x + D u + e`` by PO-MOESP, ``B, D``
///     by least squares and ``K, R`` by the covariance route (docs/inputs.md).
/// feedthrough : bool, default True
///     With ``u``: estimate ``D``; False fixes ``D = 0``.
/// detrend : {"none", "mean"}, default "none"
///     With ``u``: ``"mean"`` removes the means of ``y`` and ``u`` and records them
///     (``y_mean``, ``u_mean``); the filters' ``predict`` applies them.
/// balance_outputs : bool, default True
///     Identify on the outputs multiplied per channel by powers of two, so that each
///     output's root mean square is within a factor two of the largest one's, and map the
///     model back to the units given (recorded as ``output_scales``; with ``u`` also ``D``
///     and ``y_mean``). The estimate then does not depend on the outputs' relative units.
///     False uses them as given; a single-output record is never changed.
///
/// Returns
/// -------
/// IdentifiedModel
///     ``A^, C^, K^, R^`` with the singular values, ``O^_f`` and the settings.
///
/// Raises
/// ------
/// ValueError
///     An array that is not ``(T, m)``, infinite data (NaN, or a masked entry of a
///     ``numpy.ma.MaskedArray``, is a missing value: Hankel windows containing one are
///     dropped, and too few complete windows is this error), too few samples for the horizons
///     (``N >= m p`` is needed), an order above ``min(m p, m (f - 1))``, constant or zero
///     data (a singular past covariance), an unknown weighting.
///
/// Examples
/// --------
/// >>> import numpy as np, kfsc
/// >>> y = np.random.default_rng(0).standard_normal((2000, 1)).cumsum(axis=0) * 0.01
/// >>> kfsc.identify(y, order=1).A.shape
/// (1, 1)
#[pyfunction]
#[pyo3(
    signature = (
        y, order, past = None, future = None, weighting = "moesp", noise = "covariance", refine = None, u = None,
        feedthrough = true, detrend = "none", balance_outputs = true
    ),
    text_signature = "(y, order, past=5, future=5, weighting='moesp', noise='covariance', refine=None, u=None, \
                      feedthrough=True, detrend='none', balance_outputs=True)"
)]
#[allow(clippy::too_many_arguments)]
pub(crate) fn identify(
    py: Python<'_>,
    y: &Bound<'_, PyAny>,
    order: &Bound<'_, PyAny>,
    past: Option<&Bound<'_, PyAny>>,
    future: Option<&Bound<'_, PyAny>>,
    weighting: &str,
    noise: &str,
    refine: Option<&str>,
    u: Option<&Bound<'_, PyAny>>,
    feedthrough: bool,
    detrend: &str,
    balance_outputs: bool,
) -> PyResult<PyIdentifiedModel> {
    // Masked entries are NaN, missing values (trajectory_view unmasks).
    let data = trajectory_views("y", y)?;
    let refine = match refine {
        Some(r) => r.parse().map_err(to_py)?,
        None => Refine::Auto,
    };
    let options = IdentifyOptions {
        order: crate::convert::order(order)?,
        past: past.map_or(Ok(5), |p| count("past", p, 1))?,
        future: future.map_or(Ok(5), |f| count("future", f, 1))?,
        weighting: weighting.parse().map_err(to_py)?,
        noise: noise.parse().map_err(to_py)?,
        refine,
        balance_outputs,
    };
    let detrend: Detrend = detrend.parse().map_err(to_py)?;
    let m = data.first().map_or(1, |y| y.ncols());
    kfsc_core::budget::check_identification(m, options.past, options.future, "past / future").map_err(to_py)?;
    let views: Vec<MatRef<'_, f64>> = data.iter().map(|m| m.view()).collect();
    let inner = match u {
        None => {
            if !feedthrough || detrend != Detrend::None {
                return Err(pyo3::exceptions::PyValueError::new_err(
                    "`feedthrough` and `detrend` apply to identification with measured inputs `u`",
                ));
            }
            // NaN (or a masked entry) is a missing value: windows with one are dropped (issue 15).
            core_call(py, || kfsc_core::identify::identify_with_gaps(&views, &options).map(|(id, _)| id))?
        }
        Some(u) => {
            let inputs = trajectories("u", u)?;
            let input_views: Vec<MatRef<'_, f64>> = inputs.iter().map(|m| m.as_ref()).collect();
            let input_opts = InputOptions { feedthrough, detrend, initial_state: true };
            core_call(py, || identify_with_inputs(&views, &input_views, &options, &input_opts))?
        }
    };
    Ok(PyIdentifiedModel { inner })
}

/// The result of :func:`identify`: the innovations model ``(A^, C^, K^, R^)`` in its own
/// state basis, with what evaluation and diagnosis need.
///
/// ``observability`` is the factor ``O^_f`` (``m f x n``) that aligns the identified basis
/// with a true one, ``S = O_f^+ O^_f`` (28); :func:`evaluate` uses it. Immutable and
/// picklable. Pass it to :func:`ce_filter` or :func:`robust_filter`, or take ``.model``.
#[pyclass(frozen, module = "kfsc", name = "IdentifiedModel")]
pub(crate) struct PyIdentifiedModel {
    pub(crate) inner: IdentifiedModel,
}

#[pymethods]
impl PyIdentifiedModel {
    /// The identified model as an :class:`InnovationsModel`.
    #[getter]
    fn model(&self) -> PyInnovationsModel {
        PyInnovationsModel { inner: self.inner.model.clone() }
    }

    /// ``A^``, shape (n, n).
    #[getter(A)]
    fn a<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        array2(py, self.inner.model.a())
    }

    /// ``C^``, shape (m, n).
    #[getter(C)]
    fn c<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        array2(py, self.inner.model.c())
    }

    /// ``K^``, shape (n, m).
    #[getter(K)]
    fn k<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        array2(py, self.inner.model.k())
    }

    /// ``R^``, the innovation covariance, shape (m, m).
    #[getter(R)]
    fn r<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        array2(py, self.inner.model.r())
    }

    /// All singular values ``s`` of ``G^ W`` (25), descending, shape (min(m f, m p),).
    #[getter]
    fn singular_values<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        array1(py, &self.inner.singular_values)
    }

    /// ``O^_f = U1 S1^{1/2}`` (26), shape (m f, n).
    #[getter]
    fn observability<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        array2(py, self.inner.observability.as_ref())
    }

    /// The order ``n``.
    #[getter]
    fn order(&self) -> usize {
        self.inner.model.n()
    }

    /// Past horizon ``p``.
    #[getter]
    fn past(&self) -> usize {
        self.inner.past
    }

    /// Future horizon ``f``.
    #[getter]
    fn future(&self) -> usize {
        self.inner.future
    }

    /// The weighting, ``"moesp"`` or ``"identity"``.
    #[getter]
    fn weighting(&self) -> String {
        self.inner.weighting.to_string()
    }

    /// Outputs used, in total over the trajectories.
    #[getter]
    fn samples(&self) -> usize {
        self.inner.samples
    }

    /// Regression columns ``N``, in total over the trajectories.
    #[getter]
    fn columns(&self) -> usize {
        self.inner.columns
    }

    /// How ``K^, R^`` were obtained, ``"covariance"`` or ``"algorithm1"``.
    #[getter]
    fn noise(&self) -> String {
        self.inner.noise.to_string()
    }

    /// The prediction-error refinement's report (when it ran: ``refine="pem"``, or ``"auto"``
    /// on a long enough record, see ``auto_refine``), a dict with
    /// ``iterations``, ``iteration_cap``, ``evaluations``, ``cost_before``, ``cost_after``
    /// (the weighted mean square ``V``), ``log_det_before``, ``log_det_after``,
    /// ``converged``, and the consistency check's ``gain`` (``N (V_before - V_after)``),
    /// ``shift`` (the refined predictor's excess error, in the same units, were the start
    /// model the truth) and ``accepted`` (``shift <= 1.5 gain``; if ``False`` the model is the
    /// unrefined start) — these three ``None`` where the check does not apply (with inputs,
    /// or an unstable start ``A``); ``None`` without refinement.
    #[getter]
    fn refinement<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, pyo3::types::PyDict>>> {
        self.inner.refinement.as_ref().map(|r| refinement_dict(py, r)).transpose()
    }

    /// What ``refine="auto"`` (the default) decided: a dict with ``samples_per_parameter``
    /// (the counted output values per free parameter of the refinement, ``N m / d``),
    /// ``supported_order`` (the order ``a`` the canonical correlations support, the choice of
    /// ``order="auto"``; ``None`` unless ``samples_per_parameter`` reached the threshold on
    /// output-only data) and ``refined`` (whether the refinement ran: at least
    /// :data:`AUTO_SAMPLES_PER_PARAMETER` and ``n <= a + 1``); ``None`` when ``refine`` was
    /// ``"pem"`` or ``"none"``.
    #[getter]
    fn auto_refine<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, pyo3::types::PyDict>>> {
        use pyo3::types::PyDictMethods;
        self.inner
            .auto_refine
            .map(|a| {
                let d = pyo3::types::PyDict::new(py);
                d.set_item("samples_per_parameter", a.samples_per_parameter)?;
                d.set_item("supported_order", a.supported_order)?;
                d.set_item("refined", a.refined)?;
                Ok(d)
            })
            .transpose()
    }

    /// ``B^``, shape (n, m_u) (``m_u = 0`` without measured inputs).
    #[getter(B)]
    fn b<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        array2(py, self.inner.model.b())
    }

    /// ``D^``, shape (m, m_u).
    #[getter(D)]
    fn d<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        array2(py, self.inner.model.d())
    }

    /// The output means removed with ``detrend="mean"`` (zeros with ``"none"``); ``None``
    /// without measured inputs.
    #[getter]
    fn y_mean<'py>(&self, py: Python<'py>) -> Option<Bound<'py, PyArray1<f64>>> {
        self.inner.inputs.as_ref().map(|r| array1(py, &r.y_mean))
    }

    /// The input means removed with ``detrend="mean"``; ``None`` without measured inputs.
    #[getter]
    fn u_mean<'py>(&self, py: Python<'py>) -> Option<Bound<'py, PyArray1<f64>>> {
        self.inner.inputs.as_ref().map(|r| array1(py, &r.u_mean))
    }

    /// How ``B^, D^`` were estimated: ``"simulation"`` (least squares on the simulated
    /// responses of ``(A^, C^)``) or ``"state_sequence"`` (on the estimated states, for an
    /// ``A^`` with ``rho(A^) >= 1``); ``None`` without measured inputs.
    #[getter]
    fn bd_route(&self) -> Option<String> {
        self.inner.inputs.as_ref().map(|r| r.bd_route.to_string())
    }

    /// The power-of-two factors by which each output was multiplied for identification
    /// (``balance_outputs``; the model is in the units given), or ``None`` when the outputs
    /// were used as given (balancing off, or every factor 1).
    #[getter]
    fn output_scales(&self) -> Option<Vec<f64>> {
        self.inner.output_scales.clone()
    }

    /// How ``order="auto"`` chose the order; ``None`` for a fixed order.
    #[getter]
    fn order_selection(&self) -> Option<PyOrderSelection> {
        self.inner.order_selection.clone().map(|inner| PyOrderSelection { inner })
    }

    fn __reduce__<'py>(slf: &Bound<'py, Self>) -> PyResult<Bound<'py, PyTuple>> {
        let py = slf.py();
        let id = &slf.get().inner;
        let m = &id.model;
        let selection = id
            .order_selection
            .as_ref()
            .map(|s| (array1(py, &s.canonical_correlations), array1(py, &s.criterion), s.order));
        let state = (
            (array2(py, m.a()), array2(py, m.c()), array2(py, m.k()), array2(py, m.r())),
            array1(py, &id.singular_values),
            array2(py, id.observability.as_ref()),
            (id.past, id.future, id.weighting.to_string(), id.samples, id.columns),
            selection,
            (id.noise.to_string(), id.refinement.as_ref().map(refinement_tuple)),
            id.inputs.as_ref().map(|r| {
                (
                    (array2(py, m.b()), array2(py, m.d())),
                    (r.detrend.to_string(), r.y_mean.clone(), r.u_mean.clone(), r.feedthrough),
                    (r.initial_states.clone(), r.excitation_rank, r.bd_route.to_string()),
                )
            }),
            id.refinement.as_ref().and_then(|r| r.check).map(|c| (c.gain, c.shift, c.accepted)),
            id.auto_refine.map(|a| (a.samples_per_parameter, a.refined)),
            id.output_scales.clone(),
            id.auto_refine.and_then(|a| a.supported_order),
        );
        let restore = py.import("kfsc._kfsc")?.getattr("_restore_identified_model")?;
        (restore, state).into_pyobject(py)
    }

    fn __repr__(&self) -> String {
        let id = &self.inner;
        format!(
            "IdentifiedModel(order={}, m={}, past={}, future={}, weighting='{}', samples={}, columns={})",
            id.model.n(),
            id.model.m(),
            id.past,
            id.future,
            id.weighting,
            id.samples,
            id.columns
        )
    }
}

/// How ``order="auto"`` chose the order: the canonical correlations between past and future
/// (descending) and the criterion ``s_{n+1}^2 + 2 m n log(N) / N`` for ``n = 1, 2, ...``,
/// whose minimiser is ``order``.
#[pyclass(frozen, module = "kfsc", name = "OrderSelection")]
pub(crate) struct PyOrderSelection {
    inner: OrderSelection,
}

#[pymethods]
impl PyOrderSelection {
    /// Canonical correlations of past and future, descending.
    #[getter]
    fn canonical_correlations<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        array1(py, &self.inner.canonical_correlations)
    }

    /// The criterion for ``n = 1, 2, ...`` (entry ``n - 1``).
    #[getter]
    fn criterion<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        array1(py, &self.inner.criterion)
    }

    /// The order chosen.
    #[getter]
    fn order(&self) -> usize {
        self.inner.order
    }

    fn __repr__(&self) -> String {
        format!("OrderSelection(order={})", self.inner.order)
    }
}

type Matrices<'py> = (Bound<'py, PyAny>, Bound<'py, PyAny>, Bound<'py, PyAny>, Bound<'py, PyAny>);
type Settings = (usize, usize, String, usize, usize);
type Selection = Option<(Vec<f64>, Vec<f64>, usize)>;
type RefinementState = (usize, usize, usize, f64, f64, f64, f64, bool);
type Extras = (String, Option<RefinementState>);
type InputState<'py> = (
    (Bound<'py, PyAny>, Bound<'py, PyAny>),
    (String, Vec<f64>, Vec<f64>, bool),
    (Option<Vec<Vec<f64>>>, usize, String),
);

fn refinement_tuple(r: &PemReport) -> RefinementState {
    (
        r.iterations,
        r.iteration_cap,
        r.evaluations,
        r.cost_before,
        r.cost_after,
        r.log_det_before,
        r.log_det_after,
        r.converged,
    )
}

fn refinement_dict<'py>(py: Python<'py>, r: &PemReport) -> PyResult<Bound<'py, pyo3::types::PyDict>> {
    use pyo3::types::PyDictMethods;
    let d = pyo3::types::PyDict::new(py);
    d.set_item("iterations", r.iterations)?;
    d.set_item("iteration_cap", r.iteration_cap)?;
    d.set_item("evaluations", r.evaluations)?;
    d.set_item("cost_before", r.cost_before)?;
    d.set_item("cost_after", r.cost_after)?;
    d.set_item("log_det_before", r.log_det_before)?;
    d.set_item("log_det_after", r.log_det_after)?;
    d.set_item("converged", r.converged)?;
    d.set_item("gain", r.check.map(|c| c.gain))?;
    d.set_item("shift", r.check.map(|c| c.shift))?;
    d.set_item("accepted", r.check.map(|c| c.accepted))?;
    Ok(d)
}

/// Rebuilds an `IdentifiedModel` from the state `__reduce__` gives (pickling only).
#[pyfunction]
#[pyo3(name = "_restore_identified_model")]
#[pyo3(signature = (
    matrices, singular_values, observability, settings, selection, extras, inputs, check = None, auto_refine = None,
    output_scales = None, supported_order = None
))]
#[allow(clippy::too_many_arguments)]
fn restore_identified_model(
    matrices: Matrices<'_>,
    singular_values: Vec<f64>,
    observability: &Bound<'_, PyAny>,
    settings: Settings,
    selection: Selection,
    extras: Extras,
    inputs: Option<InputState<'_>>,
    check: Option<(f64, f64, bool)>,
    auto_refine: Option<(f64, bool)>,
    output_scales: Option<Vec<f64>>,
    supported_order: Option<usize>,
) -> PyResult<PyIdentifiedModel> {
    let (a, c, k, r) = matrices;
    let model = InnovationsModel::new(
        matrix("A", &a, "(n, n)")?,
        matrix("C", &c, "(m, n)")?,
        matrix("K", &k, "(n, m)")?,
        matrix("R", &r, "(m, m)")?,
    )
    .map_err(to_py)?;
    let (model, inputs) = match inputs {
        None => (model, None),
        Some(((b, d), (detrend, y_mean, u_mean, feedthrough), (initial_states, excitation_rank, bd_route))) => {
            let model = model.with_inputs(matrix("B", &b, "(n, m_u)")?, matrix("D", &d, "(m, m_u)")?).map_err(to_py)?;
            let report = InputReport {
                detrend: detrend.parse().map_err(to_py)?,
                y_mean,
                u_mean,
                feedthrough,
                initial_states,
                excitation_rank,
                bd_route: bd_route.parse().map_err(to_py)?,
            };
            (model, Some(report))
        }
    };
    let (past, future, weighting, samples, columns) = settings;
    let weighting: Weighting = weighting.parse().map_err(to_py)?;
    let order_selection = selection.map(|(canonical_correlations, criterion, order)| OrderSelection {
        canonical_correlations,
        criterion,
        order,
    });
    let inner = IdentifiedModel {
        model,
        singular_values,
        observability: matrix("observability", observability, "(m f, n)")?,
        past,
        future,
        weighting,
        samples,
        columns,
        order_selection,
        noise: extras.0.parse().map_err(to_py)?,
        // The covariance route's Q, S, R are not exposed in Python, so not pickled.
        noise_covariances: None,
        refinement: extras.1.map(|r| PemReport {
            iterations: r.0,
            iteration_cap: r.1,
            evaluations: r.2,
            cost_before: r.3,
            cost_after: r.4,
            log_det_before: r.5,
            log_det_after: r.6,
            converged: r.7,
            // Older pickles have no check (the state had seven entries).
            check: check.map(|(gain, shift, accepted)| ConsistencyCheck { gain, shift, accepted }),
        }),
        // Older pickles have no supported order (the order test did not exist).
        auto_refine: auto_refine.map(|(samples_per_parameter, refined)| AutoRefine {
            samples_per_parameter,
            supported_order,
            refined,
        }),
        inputs,
        output_scales,
    };
    Ok(PyIdentifiedModel { inner })
}

/// Registers the restore function, which `__reduce__` names by its module path.
pub(crate) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(restore_identified_model, m)?)
}
