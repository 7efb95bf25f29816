//! `kfsc.InnovationsModel` and `kfsc.NoiseModel`: immutable wrappers of the core's models,
//! with seeded simulation. Properties return new arrays; pickling rebuilds (and so
//! re-validates) the model from its matrices.

use numpy::PyArray2;
use pyo3::exceptions::PyTypeError;
use pyo3::prelude::*;
use pyo3::types::PyTuple;

use faer::Mat;
use kfsc_core::simulate::{simulate_innovations, simulate_noise, simulate_with_inputs};
use kfsc_core::{InnovationsModel, NoiseModel, SystemModel};

use crate::convert::{array2, count, matrix};
use crate::errors::{core_call, to_py};

/// A linear stochastic model in innovations form (2).
///
/// .. math::
///
///     x_{k+1} = A x_k + K e_k,   y_k = C x_k + e_k,   e_k ~ N(0, R) i.i.d.,   x_0 = 0
///
/// ``x`` is the optimal one-step prediction (n states), ``y`` the output (m outputs).
/// Assumption 1 of the paper asks for ``(A, C)`` observable, ``rho(A) < 1`` and
/// ``rho(A - K C) < 1``; the model is built without them (simulation runs for any ``A``),
/// and evaluation reports an infinite error when they fail.
///
/// Parameters
/// ----------
/// A : array_like, shape (n, n)
///     State matrix.
/// C : array_like, shape (m, n)
///     Output matrix.
/// K : array_like, shape (n, m)
///     Kalman gain.
/// R : array_like, shape (m, m)
///     Innovation covariance, symmetric positive definite.
/// B : array_like, shape (n, m_u), optional
///     Input matrix of a measured input ``u``: ``x_{k+1} = A x_k + B u_k + K e_k``.
/// D : array_like, shape (m, m_u), optional
///     Feedthrough, ``y_k = C x_k + D u_k + e_k`` (default zero; only with ``B``).
///
/// Raises
/// ------
/// ValueError
///     A shape that does not fit, a non-finite entry, or ``R`` not symmetric positive
///     definite; the message names the matrix.
///
/// Examples
/// --------
/// >>> import kfsc
/// >>> truth = kfsc.InnovationsModel(
/// ...     A=[[0.8, 1.0, 0.0], [0.0, 0.9, 1.0], [0.0, 0.0, 0.9]], C=[[1.0, 0.0, 0.0]],
/// ...     K=[[1.5320], [0.9401], [0.1923]], R=[[10.6414]])
/// >>> truth.simulate(1000, seed=1).shape
/// (1000, 1)
#[pyclass(frozen, module = "kfsc", name = "InnovationsModel")]
pub(crate) struct PyInnovationsModel {
    pub(crate) inner: InnovationsModel,
}

#[pymethods]
impl PyInnovationsModel {
    #[new]
    #[pyo3(signature = (A, C, K, R, B = None, D = None))]
    #[allow(non_snake_case)]
    fn new(
        A: &Bound<'_, PyAny>,
        C: &Bound<'_, PyAny>,
        K: &Bound<'_, PyAny>,
        R: &Bound<'_, PyAny>,
        B: Option<&Bound<'_, PyAny>>,
        D: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Self> {
        let model = InnovationsModel::new(
            matrix("A", A, "(n, n)")?,
            matrix("C", C, "(m, n)")?,
            matrix("K", K, "(n, m)")?,
            matrix("R", R, "(m, m)")?,
        )
        .map_err(to_py)?;
        let inner = match input_matrices(B, D, model.m())? {
            Some((b, d)) => model.with_inputs(b, d).map_err(to_py)?,
            None => model,
        };
        Ok(Self { inner })
    }

    /// Input matrix ``B``, shape (n, m_u) (``m_u = 0`` without a measured input).
    #[getter(B)]
    fn b<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        array2(py, self.inner.b())
    }

    /// Feedthrough ``D``, shape (m, m_u).
    #[getter(D)]
    fn d<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        array2(py, self.inner.d())
    }

    /// State matrix ``A``, shape (n, n).
    #[getter(A)]
    fn a<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        array2(py, self.inner.a())
    }

    /// Output matrix ``C``, shape (m, n).
    #[getter(C)]
    fn c<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        array2(py, self.inner.c())
    }

    /// Kalman gain ``K``, shape (n, m).
    #[getter(K)]
    fn k<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        array2(py, self.inner.k())
    }

    /// Innovation covariance ``R``, shape (m, m).
    #[getter(R)]
    fn r<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        array2(py, self.inner.r())
    }

    /// State dimension ``n``.
    #[getter]
    fn n(&self) -> usize {
        self.inner.n()
    }

    /// Output dimension ``m``.
    #[getter]
    fn m(&self) -> usize {
        self.inner.m()
    }

    /// Spectral radius ``rho(A)``; Assumption 1 asks for ``< 1``.
    #[getter]
    fn rho_a(&self) -> PyResult<f64> {
        self.inner.rho_a().map_err(to_py)
    }

    /// Spectral radius ``rho(A - K C)`` of the model's own optimal predictor; Assumption 1
    /// asks for ``< 1``.
    #[getter]
    fn rho_closed_loop(&self) -> PyResult<f64> {
        self.inner.rho_closed_loop().map_err(to_py)
    }

    /// The model in innovations form (2): the model itself.
    ///
    /// Returns
    /// -------
    /// InnovationsModel
    ///     ``self`` (models are immutable).
    fn to_innovations(slf: Py<Self>) -> Py<Self> {
        slf
    }

    /// Simulates form (2) for ``samples`` steps from ``x_0 = 0``.
    ///
    /// The noise is ``e_k = L n_k`` with ``L L' = R`` and ``n_k`` standard normal from a
    /// generator seeded with ``seed``: the same seed gives the same trajectory, on any
    /// machine. A system with ``rho(A) >= 1`` is refused unless ``allow_unstable=True``; a
    /// trajectory that leaves the finite numbers raises ``ValueError`` naming the step and
    /// ``rho(A)``. Releases the GIL.
    ///
    /// Parameters
    /// ----------
    /// samples : int
    ///     Trajectory length ``T >= 0``.
    /// seed : int, default 0
    ///     Seed in ``[0, 2**64)``.
    /// allow_unstable : bool, default False
    ///     Simulate a system with ``rho(A) >= 1``.
    ///
    /// Returns
    /// -------
    /// numpy.ndarray, shape (T, m)
    ///     Row ``k`` is ``y_k``.
    #[pyo3(
        signature = (samples, seed = None, allow_unstable = false, u = None),
        text_signature = "($self, samples, seed=0, allow_unstable=False, u=None)"
    )]
    fn simulate<'py>(
        &self,
        py: Python<'py>,
        samples: &Bound<'py, PyAny>,
        seed: Option<&Bound<'py, PyAny>>,
        allow_unstable: bool,
        u: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let rho = self.inner.rho_a().map_err(to_py)?;
        let system = SystemModel::Innovations(self.inner.clone());
        let u = checked_input(u, self.inner.inputs())?;
        checked_simulation(py, rho, samples, seed, allow_unstable, |t, s| match &u {
            None => simulate_innovations(&self.inner, t, s, false),
            Some(u) => simulate_with_inputs(&system, input_rows(u, t)?, s, false),
        })
    }

    fn __reduce__<'py>(slf: &Bound<'py, Self>) -> PyResult<Bound<'py, PyTuple>> {
        let py = slf.py();
        let m = &slf.get().inner;
        let (b, d) = reduce_inputs(py, m.b(), m.d());
        let args = (array2(py, m.a()), array2(py, m.c()), array2(py, m.k()), array2(py, m.r()), b, d);
        (slf.get_type(), args).into_pyobject(py)
    }

    fn __repr__(&self) -> String {
        let rho = |r: kfsc_core::Result<f64>| r.map_or("nan".to_string(), |v| format!("{v:.6}"));
        format!(
            "InnovationsModel(n={}, m={}, rho_a={}, rho_closed_loop={})",
            self.inner.n(),
            self.inner.m(),
            rho(self.inner.rho_a()),
            rho(self.inner.rho_closed_loop())
        )
    }
}

/// A linear stochastic model in noise form (1).
///
/// .. math::
///
///     z_{k+1} = A z_k + w_k,   y_k = C z_k + v_k,   cov([w; v]) = [[Q, S], [S', R]]
///
/// It has the output statistics of the innovations form (2) that :meth:`to_innovations`
/// returns, through the stabilizing solution ``P`` of the filtering Riccati equation (4)
/// ``P = A P A' + Q - (A P C' + S)(C P C' + R)^{-1}(C P A' + S')``.
///
/// Parameters
/// ----------
/// A : array_like, shape (n, n)
///     State matrix.
/// C : array_like, shape (m, n)
///     Output matrix.
/// Q : array_like, shape (n, n)
///     Process noise covariance, symmetric.
/// R : array_like, shape (m, m)
///     Measurement noise covariance, symmetric positive definite.
/// S : array_like, shape (n, m), optional
///     Cross covariance ``E[w v']``; ``None`` means zero.
/// B : array_like, shape (n, m_u), optional
///     Input matrix of a measured input ``u``: ``z_{k+1} = A z_k + B u_k + w_k``.
/// D : array_like, shape (m, m_u), optional
///     Feedthrough, ``y_k = C z_k + D u_k + v_k`` (default zero; only with ``B``).
///
/// Raises
/// ------
/// ValueError
///     A shape that does not fit, a non-finite entry, ``Q`` not symmetric, ``R`` not
///     positive definite or ``[[Q, S], [S', R]]`` not positive semidefinite.
#[pyclass(frozen, module = "kfsc", name = "NoiseModel")]
pub(crate) struct PyNoiseModel {
    inner: NoiseModel,
}

#[pymethods]
impl PyNoiseModel {
    #[new]
    #[pyo3(signature = (A, C, Q, R, S = None, B = None, D = None))]
    #[allow(non_snake_case, clippy::too_many_arguments)]
    fn new(
        A: &Bound<'_, PyAny>,
        C: &Bound<'_, PyAny>,
        Q: &Bound<'_, PyAny>,
        R: &Bound<'_, PyAny>,
        S: Option<&Bound<'_, PyAny>>,
        B: Option<&Bound<'_, PyAny>>,
        D: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Self> {
        let s = S.map(|s| matrix("S", s, "(n, m)")).transpose()?;
        let model = NoiseModel::new(
            matrix("A", A, "(n, n)")?,
            matrix("C", C, "(m, n)")?,
            matrix("Q", Q, "(n, n)")?,
            matrix("R", R, "(m, m)")?,
            s,
        )
        .map_err(to_py)?;
        let inner = match input_matrices(B, D, model.m())? {
            Some((b, d)) => model.with_inputs(b, d).map_err(to_py)?,
            None => model,
        };
        Ok(Self { inner })
    }

    /// Input matrix ``B``, shape (n, m_u) (``m_u = 0`` without a measured input).
    #[getter(B)]
    fn b<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        array2(py, self.inner.b())
    }

    /// Feedthrough ``D``, shape (m, m_u).
    #[getter(D)]
    fn d<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        array2(py, self.inner.d())
    }

    /// State matrix ``A``, shape (n, n).
    #[getter(A)]
    fn a<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        array2(py, self.inner.a())
    }

    /// Output matrix ``C``, shape (m, n).
    #[getter(C)]
    fn c<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        array2(py, self.inner.c())
    }

    /// Process noise covariance ``Q``, shape (n, n).
    #[getter(Q)]
    fn q<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        array2(py, self.inner.q())
    }

    /// Measurement noise covariance ``R``, shape (m, m).
    #[getter(R)]
    fn r<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        array2(py, self.inner.r())
    }

    /// Cross covariance ``S = E[w v']``, shape (n, m) (zero when not given).
    #[getter(S)]
    fn s<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        array2(py, self.inner.s())
    }

    /// State dimension ``n``.
    #[getter]
    fn n(&self) -> usize {
        self.inner.a().nrows()
    }

    /// Output dimension ``m``.
    #[getter]
    fn m(&self) -> usize {
        self.inner.c().nrows()
    }

    /// Spectral radius ``rho(A)``.
    #[getter]
    fn rho_a(&self) -> PyResult<f64> {
        self.inner.rho_a().map_err(to_py)
    }

    /// Spectral radius ``rho(A - K C)`` of the optimal predictor, with ``K`` the Kalman gain
    /// of :meth:`to_innovations` (so it solves the Riccati equation (4)).
    ///
    /// Raises
    /// ------
    /// RiccatiError
    ///     When (4) has no stabilizing solution.
    #[getter]
    fn rho_closed_loop(&self) -> PyResult<f64> {
        self.inner.to_innovations().and_then(|m| m.rho_closed_loop()).map_err(to_py)
    }

    /// The equivalent innovations form (2).
    ///
    /// With ``P`` the stabilizing solution of the filtering Riccati equation (4),
    /// ``K = (A P C' + S)(C P C' + R)^{-1}`` and the innovation covariance is
    /// ``C P C' + R``.
    ///
    /// Returns
    /// -------
    /// InnovationsModel
    ///     ``(A, C, K, C P C' + R)``.
    ///
    /// Raises
    /// ------
    /// RiccatiError
    ///     When (4) has no stabilizing solution (Lemma 5).
    fn to_innovations(&self) -> PyResult<PyInnovationsModel> {
        Ok(PyInnovationsModel { inner: self.inner.to_innovations().map_err(to_py)? })
    }

    /// Simulates form (1) for ``samples`` steps from ``z_0 = 0``.
    ///
    /// ``[w_k; v_k] ~ N(0, [[Q, S], [S', R]])`` from a generator seeded with ``seed``.
    /// Releases the GIL.
    ///
    /// Parameters
    /// ----------
    /// samples : int
    ///     Trajectory length ``T >= 0``.
    /// seed : int, default 0
    ///     Seed in ``[0, 2**64)``.
    /// allow_unstable : bool, default False
    ///     Simulate a system with ``rho(A) >= 1``.
    ///
    /// Returns
    /// -------
    /// numpy.ndarray, shape (T, m)
    ///     Row ``k`` is ``y_k``.
    #[pyo3(
        signature = (samples, seed = None, allow_unstable = false, u = None),
        text_signature = "($self, samples, seed=0, allow_unstable=False, u=None)"
    )]
    fn simulate<'py>(
        &self,
        py: Python<'py>,
        samples: &Bound<'py, PyAny>,
        seed: Option<&Bound<'py, PyAny>>,
        allow_unstable: bool,
        u: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let rho = self.inner.rho_a().map_err(to_py)?;
        let system = SystemModel::Noise(self.inner.clone());
        let u = checked_input(u, self.inner.inputs())?;
        checked_simulation(py, rho, samples, seed, allow_unstable, |t, s| match &u {
            None => simulate_noise(&self.inner, t, s, false),
            Some(u) => simulate_with_inputs(&system, input_rows(u, t)?, s, false),
        })
    }

    fn __reduce__<'py>(slf: &Bound<'py, Self>) -> PyResult<Bound<'py, PyTuple>> {
        let py = slf.py();
        let m = &slf.get().inner;
        let (b, d) = reduce_inputs(py, m.b(), m.d());
        let args =
            (array2(py, m.a()), array2(py, m.c()), array2(py, m.q()), array2(py, m.r()), array2(py, m.s()), b, d);
        (slf.get_type(), args).into_pyobject(py)
    }

    fn __repr__(&self) -> String {
        format!("NoiseModel(n={}, m={})", self.n(), self.m())
    }
}

/// The true system of an evaluation: either model, as innovations form (2).
pub(crate) fn innovations_of(name: &str, obj: &Bound<'_, PyAny>) -> PyResult<InnovationsModel> {
    if let Ok(m) = obj.cast::<PyInnovationsModel>() {
        return Ok(m.get().inner.clone());
    }
    if let Ok(m) = obj.cast::<PyNoiseModel>() {
        return m.get().inner.to_innovations().map_err(to_py);
    }
    Err(PyTypeError::new_err(format!(
        "`{name}` must be an InnovationsModel or a NoiseModel, not {}",
        obj.get_type().name()?
    )))
}

/// `Model.simulate` of either form: the arguments converted with their names, a system with
/// `rho(A) >= 1` refused unless `allow_unstable`, then `run(samples, seed)` without the GIL.
fn checked_simulation<'py>(
    py: Python<'py>,
    rho: f64,
    samples: &Bound<'py, PyAny>,
    seed: Option<&Bound<'py, PyAny>>,
    allow_unstable: bool,
    run: impl FnOnce(usize, u64) -> kfsc_core::Result<kfsc_core::simulate::Trajectory> + Send,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let (samples, seed) = (count("samples", samples, 0)?, seed.map_or(Ok(0), crate::convert::seed)?);
    if rho >= 1.0 && !allow_unstable {
        return Err(pyo3::exceptions::PyValueError::new_err(format!(
            "`A` has rho(A) = {rho:.6} >= 1: its outputs grow without bound; pass allow_unstable=True to simulate it"
        )));
    }
    let trajectory = core_call(py, || run(samples, seed))?;
    Ok(array2(py, trajectory.outputs.as_ref()))
}

/// `B` and `D` of a constructor (`D` defaults to zero; `D` without `B` is an error).
pub(crate) fn input_matrices(
    b: Option<&Bound<'_, PyAny>>,
    d: Option<&Bound<'_, PyAny>>,
    m: usize,
) -> PyResult<Option<(Mat<f64>, Mat<f64>)>> {
    match (b, d) {
        (None, None) => Ok(None),
        (None, Some(_)) => {
            Err(pyo3::exceptions::PyValueError::new_err("`D` was given without `B`: pass B (n, m_u) too"))
        }
        (Some(b), d) => {
            let b = matrix("B", b, "(n, m_u)")?;
            let d = match d {
                Some(d) => matrix("D", d, "(m, m_u)")?,
                None => Mat::zeros(m, b.ncols()),
            };
            Ok(Some((b, d)))
        }
    }
}

/// An optional matrix argument of a constructor, as pickled.
type MaybeArray<'py> = Option<Bound<'py, PyArray2<f64>>>;

/// `(B, D)` for pickling: `None` for a model without inputs.
fn reduce_inputs<'py>(
    py: Python<'py>,
    b: faer::MatRef<'_, f64>,
    d: faer::MatRef<'_, f64>,
) -> (MaybeArray<'py>, MaybeArray<'py>) {
    if b.ncols() == 0 {
        (None, None)
    } else {
        (Some(array2(py, b)), Some(array2(py, d)))
    }
}

/// The input `u` of `simulate`: required exactly when the model has inputs.
fn checked_input(u: Option<&Bound<'_, PyAny>>, inputs: usize) -> PyResult<Option<Mat<f64>>> {
    match (u, inputs) {
        (None, 0) => Ok(None),
        (None, mu) => Err(pyo3::exceptions::PyValueError::new_err(format!(
            "the model has {mu} measured inputs: pass `u` with shape (samples, {mu})"
        ))),
        (Some(_), 0) => Err(pyo3::exceptions::PyValueError::new_err(
            "`u` was given but the model has no input (build it with B=...)",
        )),
        (Some(u), _) => Ok(Some(crate::convert::trajectory("u", u)?)),
    }
}

/// The first `samples` rows of the input, which must have them.
fn input_rows(u: &Mat<f64>, samples: usize) -> kfsc_core::Result<faer::MatRef<'_, f64>> {
    if u.nrows() != samples {
        return Err(kfsc_core::Error::Shape {
            name: "u".into(),
            expected: format!("({samples}, m_u): a row per simulated step"),
            got: format!("({}, {})", u.nrows(), u.ncols()),
        });
    }
    Ok(u.as_ref())
}
