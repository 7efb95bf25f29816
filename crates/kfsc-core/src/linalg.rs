//! Small dense helpers shared by the algorithms: validation of user matrices, spectral
//! radius, symmetric square roots, observability matrices and conversions between
//! row-major nested vectors (the file format) and `faer::Mat`.

use faer::{Mat, MatRef, Side};

use crate::error::{Error, Result};

/// A complex number, as faer returns eigenvalues.
pub type C64 = faer::c64;

/// Builds a matrix from row-major nested rows; every row must have the same length.
///
/// `name` is used in the error when the rows are ragged or a value is not finite.
pub fn mat_from_rows(name: &str, rows: &[Vec<f64>]) -> Result<Mat<f64>> {
    let nrows = rows.len();
    let ncols = rows.first().map_or(0, Vec::len);
    if let Some((i, r)) = rows.iter().enumerate().find(|(_, r)| r.len() != ncols) {
        return Err(Error::Shape {
            name: name.to_string(),
            expected: format!("every row of length {ncols} (row 0's length)"),
            got: format!("row {i} of length {}", r.len()),
        });
    }
    let m = Mat::from_fn(nrows, ncols, |i, j| rows[i][j]);
    check_finite(name, m.as_ref())?;
    Ok(m)
}

/// The matrix as row-major nested rows.
pub fn mat_to_rows(m: MatRef<'_, f64>) -> Vec<Vec<f64>> {
    (0..m.nrows()).map(|i| (0..m.ncols()).map(|j| m[(i, j)]).collect()).collect()
}

/// Errors with [`Error::NonFinite`] at the first NaN or infinity.
pub fn check_finite(name: &str, m: MatRef<'_, f64>) -> Result<()> {
    for j in 0..m.ncols() {
        for i in 0..m.nrows() {
            let v = m[(i, j)];
            if !v.is_finite() {
                return Err(Error::NonFinite {
                    name: name.to_string(),
                    value: v.to_string(),
                    location: format!("row {i}, column {j}"),
                });
            }
        }
    }
    Ok(())
}

/// Errors with [`Error::Shape`] unless `m` is `rows x cols`; `what` names the dimensions
/// in words (for example `"n x n"`).
pub fn check_shape(name: &str, m: MatRef<'_, f64>, rows: usize, cols: usize, what: &str) -> Result<()> {
    if m.nrows() != rows || m.ncols() != cols {
        return Err(Error::Shape {
            name: name.to_string(),
            expected: format!("{rows} x {cols} ({what})"),
            got: format!("{} x {}", m.nrows(), m.ncols()),
        });
    }
    Ok(())
}

/// Errors with [`Error::NotSymmetric`] when `|m_ij - m_ji|` exceeds a relative tolerance
/// of `1e-9 * max(1, max |m|)`.
pub fn check_symmetric(name: &str, m: MatRef<'_, f64>) -> Result<()> {
    let scale = m.norm_max().max(1.0);
    let mut worst = (0, 0, 0.0);
    for j in 0..m.ncols() {
        for i in 0..j {
            let d = (m[(i, j)] - m[(j, i)]).abs();
            if d > worst.2 {
                worst = (i, j, d);
            }
        }
    }
    if worst.2 > 1e-9 * scale {
        return Err(Error::NotSymmetric { name: name.to_string(), i: worst.0, j: worst.1, difference: worst.2 });
    }
    Ok(())
}

/// `(M + M') / 2`.
pub fn symmetrize(m: MatRef<'_, f64>) -> Mat<f64> {
    Mat::from_fn(m.nrows(), m.ncols(), |i, j| 0.5 * (m[(i, j)] + m[(j, i)]))
}

/// Eigenvalues of a symmetric matrix, ascending.
pub fn symmetric_eigenvalues(m: MatRef<'_, f64>) -> Result<Vec<f64>> {
    let mut ev = m
        .self_adjoint_eigenvalues(Side::Lower)
        .map_err(|_| Error::Decomposition { what: "symmetric eigendecomposition".into() })?;
    ev.sort_by(f64::total_cmp);
    Ok(ev)
}

/// Errors unless the symmetric matrix `m` is positive definite.
pub fn check_positive_definite(name: &str, m: MatRef<'_, f64>) -> Result<()> {
    check_symmetric(name, m)?;
    let ev = symmetric_eigenvalues(m)?;
    let min = ev.first().copied().unwrap_or(0.0);
    let max = ev.last().copied().unwrap_or(0.0);
    // NaN fails the comparison too, so it is reported rather than accepted.
    let definite = min > 0.0 && min > 1e-14 * max;
    if !definite {
        return Err(Error::NotPositiveDefinite { name: name.to_string(), min_eigenvalue: min });
    }
    Ok(())
}

/// `f(M) = V f(D) V'` for a symmetric positive definite `M`; used for `M^{1/2}` and `M^{-1/2}`.
/// Errors with [`Error::SingularCovariance`] when `M` is numerically singular.
pub fn symmetric_function(m: MatRef<'_, f64>, what: &str, f: impl Fn(f64) -> f64) -> Result<Mat<f64>> {
    let evd = m
        .self_adjoint_eigen(Side::Lower)
        .map_err(|_| Error::Decomposition { what: "symmetric eigendecomposition".into() })?;
    let n = m.nrows();
    let s = evd.S().column_vector();
    let u = evd.U();
    let max = (0..n).map(|i| s[i]).fold(0.0, f64::max);
    let min = (0..n).map(|i| s[i]).fold(f64::INFINITY, f64::min);
    let well_conditioned = min > 1e-13 * max;
    if n > 0 && !well_conditioned {
        return Err(Error::SingularCovariance {
            what: what.to_string(),
            // An eigenvalue rounded below zero is a singular matrix, not a negative ratio.
            rcond: if max > 0.0 { (min / max).max(0.0) } else { 0.0 },
        });
    }
    let mut scaled = u.to_owned();
    for j in 0..n {
        let fj = f(s[j]);
        for i in 0..n {
            scaled[(i, j)] *= fj;
        }
    }
    Ok(&scaled * u.transpose())
}

/// Eigenvalues of a general square matrix.
pub fn eigenvalues(m: MatRef<'_, f64>) -> Result<Vec<C64>> {
    if m.nrows() == 0 {
        return Ok(Vec::new());
    }
    m.eigenvalues().map_err(|_| Error::Decomposition { what: "eigenvalue decomposition".into() })
}

/// Spectral radius `rho(M)`, the largest eigenvalue modulus (0 for an empty matrix).
pub fn spectral_radius(m: MatRef<'_, f64>) -> Result<f64> {
    Ok(eigenvalues(m)?.iter().map(|z| z.norm()).fold(0.0, f64::max))
}

/// Extended observability matrix `O_f = [C; C A; ...; C A^{f-1}]` (`mf x n`).
pub fn observability_matrix(a: MatRef<'_, f64>, c: MatRef<'_, f64>, f: usize) -> Mat<f64> {
    let (m, n) = (c.nrows(), c.ncols());
    let mut o = Mat::zeros(m * f, n);
    let mut block = c.to_owned();
    for i in 0..f {
        o.as_mut().submatrix_mut(i * m, 0, m, n).copy_from(&block);
        block = &block * a;
    }
    o
}

/// Numerical rank from singular values with tolerance `max(r, c) * eps * s_max`.
pub fn rank(m: MatRef<'_, f64>) -> Result<usize> {
    if m.nrows() == 0 || m.ncols() == 0 {
        return Ok(0);
    }
    let s = m.singular_values().map_err(|_| Error::Decomposition { what: "singular value decomposition".into() })?;
    let smax = s.iter().copied().fold(0.0, f64::max);
    let tol = (m.nrows().max(m.ncols()) as f64) * f64::EPSILON * smax;
    Ok(s.iter().filter(|&&v| v > tol).count())
}

/// Whether `(A, C)` is observable (rank of `O_n` equals `n`).
pub fn is_observable(a: MatRef<'_, f64>, c: MatRef<'_, f64>) -> Result<bool> {
    let n = a.nrows();
    Ok(rank(observability_matrix(a, c, n.max(1)).as_ref())? == n)
}

/// Moore-Penrose pseudo-inverse through the SVD.
pub fn pseudo_inverse(m: MatRef<'_, f64>) -> Result<Mat<f64>> {
    let svd = m.thin_svd().map_err(|_| Error::Decomposition { what: "singular value decomposition".into() })?;
    Ok(svd.pseudoinverse())
}

/// Solves `X M = B` for `X` with `M` square, by LU with partial pivoting.
pub fn solve_right(b: MatRef<'_, f64>, m: MatRef<'_, f64>) -> Mat<f64> {
    use faer::linalg::solvers::Solve;
    m.transpose().partial_piv_lu().solve(b.transpose()).transpose().to_owned()
}

/// Solves `M X = B` for `X` with `M` square, by LU with partial pivoting.
pub fn solve_left(m: MatRef<'_, f64>, b: MatRef<'_, f64>) -> Mat<f64> {
    use faer::linalg::solvers::Solve;
    m.partial_piv_lu().solve(b)
}

/// Frobenius norm.
pub fn frobenius(m: MatRef<'_, f64>) -> f64 {
    m.norm_l2()
}

/// Spectral norm `||M||_2` (largest singular value).
pub fn spectral_norm(m: MatRef<'_, f64>) -> Result<f64> {
    if m.nrows() == 0 || m.ncols() == 0 {
        return Ok(0.0);
    }
    let s = m.singular_values().map_err(|_| Error::Decomposition { what: "singular value decomposition".into() })?;
    Ok(s.iter().copied().fold(0.0, f64::max))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn symmetric_square_root_squares_back() {
        let m = Mat::from_fn(3, 3, |i, j| if i == j { 4.0 + i as f64 } else { 0.5 });
        let r = symmetric_function(m.as_ref(), "test", f64::sqrt).unwrap();
        let back = &r * &r;
        assert!((&back - &m).norm_l2() < 1e-13 * m.norm_l2());
        let ri = symmetric_function(m.as_ref(), "test", |x| 1.0 / x.sqrt()).unwrap();
        let id = &r * &ri;
        assert!((&id - Mat::<f64>::identity(3, 3)).norm_l2() < 1e-13);
    }

    #[test]
    fn singular_matrix_is_reported_not_inverted() {
        let m = Mat::from_fn(2, 2, |_, _| 1.0);
        assert!(matches!(
            symmetric_function(m.as_ref(), "past covariance", |x| 1.0 / x.sqrt()),
            Err(Error::SingularCovariance { .. })
        ));
    }

    #[test]
    fn spectral_radius_of_rotation_scaled() {
        let m = Mat::from_fn(2, 2, |i, j| match (i, j) {
            (0, 0) | (1, 1) => 0.0,
            (0, 1) => -0.5,
            _ => 0.5,
        });
        assert!((spectral_radius(m.as_ref()).unwrap() - 0.5).abs() < 1e-14);
    }

    #[test]
    fn observability_detects_hidden_state() {
        let a = Mat::from_fn(2, 2, |i, j| if i == j { 0.5 } else { 0.0 });
        let c_obs = Mat::from_fn(1, 2, |_, _| 1.0);
        let c_hidden = Mat::from_fn(1, 2, |_, j| if j == 0 { 1.0 } else { 0.0 });
        assert!(!is_observable(a.as_ref(), c_obs.as_ref()).unwrap()); // equal eigenvalues
        assert!(!is_observable(a.as_ref(), c_hidden.as_ref()).unwrap());
        let a2 = Mat::from_fn(2, 2, |i, j| if i == j { 0.5 + 0.1 * i as f64 } else { 0.0 });
        assert!(is_observable(a2.as_ref(), c_obs.as_ref()).unwrap());
    }

    #[test]
    fn ragged_rows_are_a_shape_error() {
        let e = mat_from_rows("A", &[vec![1.0, 2.0], vec![3.0]]).unwrap_err();
        assert!(matches!(e, Error::Shape { .. }), "{e}");
    }
}
