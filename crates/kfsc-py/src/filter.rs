//! `kfsc.ce_filter`, `kfsc.robust_filter` and their result `kfsc.Filter`.

use faer::Mat;
use numpy::{PyArray2, PyArray3};
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;

use kfsc_core::experiment::policy_name;
use kfsc_core::filter::{design_ce, design_robust, CeFilter, RobustFilter};
use kfsc_core::sls::{InfeasiblePolicy, RobustOptions, SlsSolver, SolveStatus};
use kfsc_core::{InnovationsModel, Predictor};

use crate::convert::{array2, array3, count, real, trajectory_view};
use crate::errors::{core_call, core_call_sized, to_py};
use crate::identify::PyIdentifiedModel;
use crate::model::PyInnovationsModel;

/// The model a filter is designed on, with `O^_f` when it came from [`kfsc_core::identify()`].
pub(crate) struct DesignModel {
    pub(crate) model: InnovationsModel,
    pub(crate) observability: Option<Mat<f64>>,
    /// `(y_mean, u_mean)` recorded by identification with inputs, applied by `predict`.
    pub(crate) means: Option<(Vec<f64>, Vec<f64>)>,
}

fn design_model(obj: &Bound<'_, PyAny>) -> PyResult<DesignModel> {
    if let Ok(id) = obj.cast::<PyIdentifiedModel>() {
        let id = &id.get().inner;
        return Ok(DesignModel {
            model: id.model.clone(),
            observability: Some(id.observability.clone()),
            means: id.inputs.as_ref().map(|r| (r.y_mean.clone(), r.u_mean.clone())),
        });
    }
    if let Ok(m) = obj.cast::<PyInnovationsModel>() {
        return Ok(DesignModel { model: m.get().inner.clone(), observability: None, means: None });
    }
    Err(PyTypeError::new_err(format!(
        "`model` must be an InnovationsModel or an IdentifiedModel, not {}",
        obj.get_type().name()?
    )))
}

/// How a filter was designed.
enum Design {
    Ce(Box<CeFilter>),
    Robust(Box<RobustFilter>),
}

/// The certainty-equivalent Kalman filter of an innovations model (Sec. 3, Lemma 5).
///
/// From ``(A^, C^, K^, R^)``: ``L = K^`` when ``rho(A^ - K^ C^) < 1``; otherwise ``L`` is
/// the stabilizing gain of the Riccati equation (4) with ``Q^ = K^ R^ K^'`` and
/// ``S^ = K^ R^`` (a singular case, ``Q^ - S^ R^-1 S^' = 0``), so that
/// ``rho(A^ - L C^) < 1``. The filter is
///
/// .. math::
///
///     x~_{k+1} = A^ x~_k + L (y_k - C^ x~_k),   x~_0 = 0,   y^_k = C^ x~_k
///
/// Parameters
/// ----------
/// model : InnovationsModel or IdentifiedModel
///     The model; an :class:`IdentifiedModel` also lends ``O^_f`` to :func:`evaluate`.
///
/// Returns
/// -------
/// Filter
///     ``kind == "ce"``, with the static ``gain``.
///
/// Raises
/// ------
/// RiccatiError
///     ``A^ - K^ C^`` has an eigenvalue on the unit circle, or ``(A^, C^)`` is not
///     detectable: no stabilizing gain exists, and there is no silent fallback.
#[pyfunction]
pub(crate) fn ce_filter(py: Python<'_>, model: &Bound<'_, PyAny>) -> PyResult<PyFilter> {
    let source = design_model(model)?;
    // At most a Riccati equation: about 200 n^3 operations.
    let work = 200.0 * (source.model.n() as f64).powi(3);
    let ce = core_call_sized(py, work, || design_ce(&source.model))?;
    Ok(PyFilter { predictor: Predictor::Static(ce.predictor.clone()), design: Design::Ce(Box::new(ce)), source })
}

/// The robust Kalman filter of problem (7), by System Level Synthesis (Sec. 4).
///
/// Over FIR closed-loop responses ``Phi_w,t`` (n x n) and ``Phi_v,t`` (n x m),
/// ``t = 1 .. T_h``:
///
/// .. math::
///
///     minimise    sum_t ||Phi_w,t K^ + Phi_v,t||_F^2
///     subject to  sum_t (||Phi_w,t||_F^2 + ||Phi_v,t||_F^2) <= C^2,
///                 Phi_w,1 = I,  Phi_w,t+1 = Phi_w,t A^ + Phi_v,t C^,
///                 0 = Phi_w,T_h A^ + Phi_v,T_h C^
///
/// a second-order cone program, solved by default with the structured Lagrangian solver (one
/// constrained Riccati recursion per multiplier: exact, linear in ``T_h``), or with Clarabel
/// on request; both results are verified identically. The filter is the FIR predictor
/// ``x~_k = - sum_t Phi_v,t y_{k-t}``, ``y^_k = C^ x~_k``. When ``C`` is below the least
/// feasible bound ``C_min``, ``on_infeasible`` decides. Releases the GIL.
///
/// Parameters
/// ----------
/// model : InnovationsModel or IdentifiedModel
///     The model ``(A^, C^, K^, R^)``.
/// regularization : float or "auto", default 10.0
///     The bound ``C`` (the paper's 10), or ``"auto"``: Theorem 3's admissible ``C`` on the
///     model (``relax_factor * C_min`` when ``rho(A^ - K^ C^) >= 1``), as in the CLI.
/// horizon : int, default 30
///     The FIR horizon ``T_h`` (the paper's 30; at most 100000, and within the memory
///     budget of ``kfsc_core::budget``).
/// on_infeasible : {"relax", "error", "ce"}, default "relax"
///     When ``C < C_min``: solve at ``relax_factor * C_min`` (``"relax"``), raise
///     :class:`SolverError` (``"error"``), or return the CE filter (``"ce"``, with
///     ``policy_applied == "ce"``).
/// relax_factor : float, default 2.0
///     The factor of ``"relax"``, above 1.
/// solver : {"structured", "clarabel"}, default "structured"
///     The solver of problem (7). ``"clarabel"`` solves the explicit SOCP, far slower, and
///     is refused (``ValueError``) above ``n (n + m) T_h = 200000``.
///
/// Returns
/// -------
/// Filter
///     ``kind == "robust"``, with ``phi_v``, ``phi_w`` and the design report; after a
///     fallback of ``on_infeasible="ce"``, ``kind == "ce"`` (what was designed) with
///     ``policy_applied == "ce"``.
///
/// Raises
/// ------
/// ValueError
///     An invalid option (``C <= 0``, ``horizon < 1``, ``relax_factor <= 1``, an unknown
///     policy or solver, a model too large for ``solver="clarabel"``).
/// SolverError
///     The solver stopped without a solution; ``C < C_min`` under ``"error"``; or the
///     horizon is below the observability index of ``(A^, C^)`` (``C_min`` infinite),
///     under every policy.
#[pyfunction]
#[pyo3(
    signature = (
        model, regularization = None, horizon = None, on_infeasible = "relax", relax_factor = None,
        solver = "structured"
    ),
    text_signature = "(model, regularization=10.0, horizon=30, on_infeasible='relax', relax_factor=2.0, \
                      solver='structured')"
)]
pub(crate) fn robust_filter(
    py: Python<'_>,
    model: &Bound<'_, PyAny>,
    regularization: Option<&Bound<'_, PyAny>>,
    horizon: Option<&Bound<'_, PyAny>>,
    on_infeasible: &str,
    relax_factor: Option<&Bound<'_, PyAny>>,
    solver: &str,
) -> PyResult<PyFilter> {
    let source = design_model(model)?;
    let defaults = RobustOptions::default();
    let auto = match regularization {
        Some(r) if r.is_instance_of::<pyo3::types::PyString>() => {
            let text: String = r.extract()?;
            if text != "auto" {
                return Err(PyValueError::new_err(format!(
                    "`regularization` must be a positive number or \"auto\", got {text:?}"
                )));
            }
            true
        }
        _ => false,
    };
    let mut options = RobustOptions {
        regularization: match regularization {
            Some(r) if !auto => real("regularization", r)?,
            _ => defaults.regularization,
        },
        horizon: horizon.map_or(Ok(defaults.horizon), |h| count("horizon", h, 1))?,
        on_infeasible: on_infeasible.parse::<InfeasiblePolicy>().map_err(to_py)?,
        relax_factor: relax_factor.map_or(Ok(defaults.relax_factor), |f| real("relax_factor", f))?,
        solver: solver.parse::<SlsSolver>().map_err(to_py)?,
    };
    options.validate().map_err(to_py)?;
    kfsc_core::budget::check_sls(source.model.n(), source.model.m(), options.horizon, "horizon").map_err(to_py)?;
    if auto {
        options.regularization =
            core_call(py, || kfsc_core::bounds::auto_regularization(&source.model, &options))?.value;
    }
    let robust = core_call(py, || design_robust(&source.model, &options))?;
    Ok(PyFilter { predictor: robust.predictor.clone(), design: Design::Robust(Box::new(robust)), source })
}

/// A one-step output predictor designed by :func:`ce_filter` or :func:`robust_filter`.
///
/// ``kind`` is what was designed: ``"ce"`` (static gain; also when ``on_infeasible="ce"``
/// acted, with ``policy_applied == "ce"``) or ``"robust"`` (FIR responses of problem (7)). The design report's attributes that do not
/// apply to a filter are ``None``. Immutable.
#[pyclass(frozen, module = "kfsc", name = "Filter")]
pub(crate) struct PyFilter {
    pub(crate) predictor: Predictor,
    design: Design,
    pub(crate) source: DesignModel,
}

impl PyFilter {
    fn robust(&self) -> Option<&RobustFilter> {
        match &self.design {
            Design::Robust(r) => Some(r),
            Design::Ce(_) => None,
        }
    }

    /// The CE design: the filter's own, or the fallback of a robust design.
    fn ce(&self) -> Option<&CeFilter> {
        match &self.design {
            Design::Ce(ce) => Some(ce),
            Design::Robust(r) => r.fallback.as_ref(),
        }
    }

    fn solution(&self) -> Option<&kfsc_core::sls::SlsSolution> {
        self.robust().and_then(|r| r.solution.as_ref())
    }
}

#[pymethods]
impl PyFilter {
    /// One-step output predictions over data ``y``.
    ///
    /// Row ``k`` of the result is ``y^_k = C^ x~_k``, computed from ``y_0 .. y_{k-1}`` with
    /// ``x~_0 = 0``: the recursion ``x~_{k+1} = A^ x~_k + L (y_k - C^ x~_k)`` of the static
    /// filter, or ``x~_k = - sum_{t=1}^{T_h} Phi_v,t y_{k-t}`` (``y_j = 0`` for ``j < 0``)
    /// of the FIR filter. Releases the GIL.
    ///
    /// With measured inputs (a model with ``B``) ``u`` is required, and the predictions are
    /// ``y^_k = C^ x~_k + D^ u_k`` with the input terms ``B^ u`` (static) or the input taps
    /// ``Phi_w,t B^ + Phi_v,t D^`` (FIR); means recorded by ``identify(..., detrend="mean")``
    /// are removed from ``y`` and ``u`` and ``y_mean`` added to the predictions.
    ///
    /// A NaN in ``y`` (or a masked entry of a ``numpy.ma.MaskedArray``) is "not observed": the
    /// filter skips the measurement update for it (a per-element Kalman update with the
    /// observed rows of ``C``; the FIR filter uses the model's prediction in its place), and
    /// every row still gets a finite prediction. Infinity is an error, as is a missing input.
    ///
    /// Parameters
    /// ----------
    /// y : array_like, shape (T, m)
    ///     Outputs, one row per time step (a 1-D array is read as ``(T, 1)``); NaN or masked
    ///     entries are missing.
    /// u : array_like, shape (T, m_u), optional
    ///     The measured inputs, for a filter on a model with inputs.
    ///
    /// Returns
    /// -------
    /// numpy.ndarray, shape (T, m)
    ///     The predictions.
    #[pyo3(signature = (y, u = None))]
    fn predict<'py>(
        &self,
        py: Python<'py>,
        y: &Bound<'py, PyAny>,
        u: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let m = self.predictor.outputs();
        // NaN or a masked entry is a missing value (issue 15; trajectory_view unmasks); a
        // float64 array is borrowed.
        let y = trajectory_view("y", y)?;
        if y.ncols() != m {
            return Err(PyValueError::new_err(format!(
                "`y` must have shape (T, {m}) for this filter's m = {m} outputs, got ({}, {})",
                y.nrows(),
                y.ncols()
            )));
        }
        let y = y.view();
        // Per step: the state update (static) or the T_h-long convolution (FIR).
        let (n, mf) = (self.predictor.order() as f64, m as f64);
        let per_step = match &self.predictor {
            Predictor::Static(_) => 2.0 * n * (n + 2.0 * mf),
            Predictor::Fir(f) => 2.0 * f.phi_v.len() as f64 * n * mf,
        };
        let model = &self.source.model;
        let out = match (u, self.predictor.inputs()) {
            (None, 0) if !kfsc_core::filter_missing::has_missing(y) => {
                core_call_sized(py, per_step * y.nrows() as f64, || self.predictor.predict_outputs(y))?
            }
            (None, 0) => {
                let x = core_call(py, || kfsc_core::filter_missing::predict_states_missing(model, &self.predictor, y))?;
                x * self.predictor.c().transpose()
            }
            _ => {
                // The same checks of `u` and the same recorded means as `validate` and
                // `forecast`.
                let (yc, uc) = crate::validate::centred_with_inputs(self, y.to_owned(), u)?;
                let (y_mean, _) = crate::validate::input_means(self);
                let pred = core_call(py, || {
                    kfsc_core::filter_missing::predict_outputs_missing_with_inputs(
                        model,
                        &self.predictor,
                        yc.as_ref(),
                        uc.as_ref(),
                    )
                })?;
                Mat::from_fn(pred.nrows(), m, |k, j| pred[(k, j)] + y_mean[j])
            }
        };
        Ok(array2(py, out.as_ref()))
    }

    /// ``"ce"`` or ``"robust"``.
    #[getter]
    fn kind(&self) -> &'static str {
        match &self.design {
            Design::Ce(_) => "ce",
            // What was designed: a fallback of `on_infeasible="ce"` is the CE filter.
            Design::Robust(r) if r.fallback.is_some() => "ce",
            Design::Robust(_) => "robust",
        }
    }

    /// The model the filter was designed on.
    #[getter]
    fn model(&self) -> PyInnovationsModel {
        PyInnovationsModel { inner: self.source.model.clone() }
    }

    /// The static gain ``L``, shape (n, m); ``None`` for an FIR filter.
    #[getter]
    fn gain<'py>(&self, py: Python<'py>) -> Option<Bound<'py, PyArray2<f64>>> {
        match &self.predictor {
            Predictor::Static(s) => Some(array2(py, s.gain.as_ref())),
            Predictor::Fir(_) => None,
        }
    }

    /// ``Phi_v,t`` for ``t = 1 .. T_h``, shape (T_h, n, m); ``None`` without FIR responses.
    #[getter]
    fn phi_v<'py>(&self, py: Python<'py>) -> Option<Bound<'py, PyArray3<f64>>> {
        self.solution().map(|s| array3(py, &s.responses.phi_v))
    }

    /// ``Phi_w,t`` for ``t = 1 .. T_h`` (``Phi_w,1 = I``), shape (T_h, n, n); ``None``
    /// without FIR responses.
    #[getter]
    fn phi_w<'py>(&self, py: Python<'py>) -> Option<Bound<'py, PyArray3<f64>>> {
        self.solution().map(|s| array3(py, &s.responses.phi_w))
    }

    /// Whether the CE gain came from the Riccati equation (4) (``rho(A^ - K^ C^) >= 1``);
    /// ``None`` without a CE design.
    #[getter]
    fn used_riccati(&self) -> Option<bool> {
        self.ce().map(|ce| ce.used_riccati)
    }

    /// ``rho(A^ - L C^)`` of the static filter, below 1; ``None`` for an FIR filter.
    #[getter]
    fn rho_closed_loop(&self) -> Option<f64> {
        self.ce().map(|ce| ce.rho_closed_loop)
    }

    /// The optimal objective ``||Phi_w K^ + Phi_v||_H2`` of (7); ``None`` without FIR
    /// responses.
    #[getter]
    fn objective(&self) -> Option<f64> {
        self.solution().map(|s| s.objective)
    }

    /// The achieved ``||[Phi_w Phi_v]||_H2``, at most ``regularization_used``; ``None``
    /// without FIR responses.
    #[getter]
    fn response_norm(&self) -> Option<f64> {
        self.solution().map(|s| s.response_norm)
    }

    /// ``C_min``, the least feasible bound on this horizon; ``None`` for a CE filter.
    #[getter]
    fn c_min(&self) -> Option<f64> {
        self.robust().map(|r| r.c_min)
    }

    /// The solver's status, ``"solved"`` or ``"almost_solved"`` (reduced accuracy, accepted
    /// with a warning); ``None`` without FIR responses.
    #[getter]
    fn status(&self) -> Option<&'static str> {
        self.solution().map(|s| match s.status {
            SolveStatus::Solved => "solved",
            SolveStatus::AlmostSolved => "almost_solved",
        })
    }

    /// The solver of problem (7) that produced the responses, ``"structured"`` or
    /// ``"clarabel"`` (the ``solver`` argument); ``None`` without FIR responses.
    #[getter]
    fn solver(&self) -> Option<String> {
        self.solution().map(|s| s.solver.to_string())
    }

    /// What the infeasibility policy did: ``"none"`` (solved at ``regularization``),
    /// ``"relax"`` (solved at ``relax_factor * C_min``) or ``"ce"`` (fell back to the CE
    /// filter), the names of the experiment's rows; ``None`` for a CE filter.
    #[getter]
    fn policy_applied(&self) -> Option<&'static str> {
        self.robust().map(|r| policy_name(&r.policy_applied))
    }

    /// The bound ``C`` problem (7) was solved at (``regularization``, or the relaxed bound);
    /// ``None`` without FIR responses.
    #[getter]
    fn regularization_used(&self) -> Option<f64> {
        self.solution().map(|s| s.regularization)
    }

    /// The forecast after outputs ``y``: ``kfsc.forecast(self, y, steps, u, u_future)``.
    #[pyo3(signature = (y, steps = None, u = None, u_future = None))]
    fn forecast<'py>(
        slf: &Bound<'py, Self>,
        y: &Bound<'py, PyAny>,
        steps: Option<&Bound<'py, PyAny>>,
        u: Option<&Bound<'py, PyAny>>,
        u_future: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<Bound<'py, pyo3::types::PyDict>> {
        crate::forecast::forecast(slf.py(), slf, y, steps, u, u_future)
    }

    fn __repr__(&self) -> String {
        let (n, m) = (self.predictor.order(), self.predictor.outputs());
        match (&self.design, self.solution()) {
            (Design::Ce(ce), _) => {
                format!("Filter(kind='ce', n={n}, m={m}, rho_closed_loop={:.6})", ce.rho_closed_loop)
            }
            (Design::Robust(r), Some(s)) => format!(
                "Filter(kind='robust', n={n}, m={m}, horizon={}, objective={:.3e}, c_min={:.6}, policy_applied='{}')",
                s.responses.phi_v.len(),
                s.objective,
                r.c_min,
                self.policy_applied().unwrap_or("none")
            ),
            (Design::Robust(r), None) => {
                format!("Filter(kind='robust', n={n}, m={m}, c_min={:.6}, policy_applied='ce')", r.c_min)
            }
        }
    }
}
