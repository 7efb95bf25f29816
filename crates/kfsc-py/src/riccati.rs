//! `kfsc.dare`: the filtering Riccati equation (4), and its result `kfsc.DareSolution`.

use numpy::{Complex64, PyArray1, PyArray2};
use pyo3::prelude::*;

use kfsc_core::riccati::DareSolution;

use crate::convert::{array2, complex_array1, matrix_arg};
use crate::errors::core_call_sized;

/// Solves the filtering discrete algebraic Riccati equation (4) with cross term ``S``.
///
/// .. math::
///
///     P = A P A' + Q - (A P C' + S)(C P C' + R)^{-1}(C P A' + S')
///
/// for its stabilizing solution ``P``: the one for which ``A - L C`` is stable, with the
/// gain ``L = (A P C' + S)(C P C' + R)^{-1}``. ``Q`` may be singular, including
/// ``Q - S R^{-1} S' = 0``, the case of the certainty-equivalent filter. The solver works on
/// the stable deflating subspace of the symplectic pencil and verifies its result (relative
/// residual, symmetry, semidefiniteness, closed-loop stability).
///
/// The control-form equation of ``scipy.linalg.solve_discrete_are(a, b, q, r, s=s)`` is the
/// same equation with ``a = A'``, ``b = C'``.
///
/// Parameters
/// ----------
/// A : array_like, shape (n, n)
///     State matrix.
/// C : array_like, shape (m, n)
///     Output matrix.
/// Q : array_like, shape (n, n)
///     Symmetric (process noise covariance).
/// R : array_like, shape (m, m)
///     Symmetric positive definite (measurement noise covariance).
/// S : array_like, shape (n, m), optional
///     Cross term; ``None`` means zero.
///
/// Returns
/// -------
/// DareSolution
///     ``P``, the gain ``L``, ``C P C' + R``, the eigenvalues of ``A - L C`` and the residual.
///
/// Raises
/// ------
/// ValueError
///     Shapes that do not fit, a non-finite entry, ``Q`` not symmetric, ``R`` not positive
///     definite.
/// RiccatiError
///     No stabilizing solution exists: ``A - S R^{-1} C`` has an eigenvalue on the unit
///     circle (Lemma 5), or ``(A, C)`` is not detectable.
#[pyfunction]
#[pyo3(signature = (A, C, Q, R, S = None))]
#[allow(non_snake_case)]
pub(crate) fn dare(
    py: Python<'_>,
    A: &Bound<'_, PyAny>,
    C: &Bound<'_, PyAny>,
    Q: &Bound<'_, PyAny>,
    R: &Bound<'_, PyAny>,
    S: Option<&Bound<'_, PyAny>>,
) -> PyResult<PyDareSolution> {
    let (a, c) = (matrix_arg("A", A, "(n, n)")?, matrix_arg("C", C, "(m, n)")?);
    let (q, r) = (matrix_arg("Q", Q, "(n, n)")?, matrix_arg("R", R, "(m, m)")?);
    let s = S.map(|s| matrix_arg("S", s, "(n, m)")).transpose()?;
    let s = s.as_ref().map(|s| s.view());
    let (a, c, q, r) = (a.view(), c.view(), q.view(), r.view());
    // About 200 n^3 operations: the GIL is kept below n = 10 (tens of microseconds).
    let work = 200.0 * (a.nrows() as f64).powi(3);
    let inner = core_call_sized(py, work, || kfsc_core::riccati::dare(a, c, q, r, s))?;
    Ok(PyDareSolution { inner })
}

/// The stabilizing solution of the Riccati equation (4), from :func:`dare`.
#[pyclass(frozen, module = "kfsc", name = "DareSolution")]
pub(crate) struct PyDareSolution {
    inner: DareSolution,
}

#[pymethods]
impl PyDareSolution {
    /// The stabilizing solution ``P``, shape (n, n), symmetric positive semidefinite.
    #[getter(P)]
    fn p<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        array2(py, self.inner.p.as_ref())
    }

    /// The gain ``L = (A P C' + S)(C P C' + R)^{-1}``, shape (n, m).
    #[getter]
    fn gain<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        array2(py, self.inner.gain.as_ref())
    }

    /// ``C P C' + R``, shape (m, m): the innovation covariance when (4) is a noise model's.
    #[getter]
    fn innovation_covariance<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        array2(py, self.inner.innovation_covariance.as_ref())
    }

    /// Eigenvalues of ``A - L C``, all inside the unit circle, complex, shape (n,).
    #[getter]
    fn closed_loop_eigenvalues<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<Complex64>> {
        complex_array1(py, &self.inner.closed_loop_eigenvalues)
    }

    /// The relative residual ``||res||_F / max(1, ||P||_F)`` of (4) at ``P``.
    #[getter]
    fn residual(&self) -> f64 {
        self.inner.residual
    }

    fn __repr__(&self) -> String {
        format!(
            "DareSolution(n={}, rho_closed_loop={:.6}, residual={:.3e})",
            self.inner.p.nrows(),
            self.inner.closed_loop_spectral_radius(),
            self.inner.residual
        )
    }
}
