//! Functions of a symmetric positive definite matrix whose entries span many orders of
//! magnitude (a covariance of quantities in very different units), by the cyclic Jacobi
//! method.
//!
//! The symmetric eigendecomposition of [`crate::linalg::symmetric_function`] (tridiagonal
//! reduction) computes every eigenvalue to an absolute error of about `eps ||M||`, so the
//! small eigenvalues of `M = D C D` (`C` a well-conditioned correlation matrix, `D` a
//! diagonal of very different scales) are lost. Two-sided Jacobi rotations, stopped when
//! every off-diagonal entry is below `eps sqrt(|m_pp m_qq|)`, compute them to a relative
//! error of about `eps cond(C)` whatever `D` (Demmel and Veselic, SIAM J. Matrix Anal. Appl.
//! 13, 1992), at `O(n^3)` per sweep: meant for the small `m x m` covariances of the outputs.

use faer::{Mat, MatRef};

use crate::error::{Error, Result};
use crate::linalg::correlation_rcond;

/// Sweeps after which the iteration gives up (it converges quadratically, in well under
/// ten for the sizes it is meant for).
const MAX_SWEEPS: usize = 60;

/// Eigenvalues and eigenvectors (columns of `V`) of the symmetric `m` by cyclic Jacobi.
pub fn jacobi_eigen(m: MatRef<'_, f64>) -> Result<(Vec<f64>, Mat<f64>)> {
    let n = m.nrows();
    let mut a = m.to_owned();
    let mut v = Mat::<f64>::identity(n, n);
    for _ in 0..MAX_SWEEPS {
        let mut rotated = false;
        for p in 0..n {
            for q in p + 1..n {
                let apq = a[(p, q)];
                if apq == 0.0 {
                    continue;
                }
                // The square roots taken apart, so that entries near the ends of the
                // exponent range do not underflow or overflow in the product.
                if apq.abs() <= f64::EPSILON * a[(p, p)].abs().sqrt() * a[(q, q)].abs().sqrt() {
                    a[(p, q)] = 0.0;
                    a[(q, p)] = 0.0;
                    continue;
                }
                rotated = true;
                // The rotation that zeroes a_pq (Golub and Van Loan, Algorithm 8.5.1).
                let theta = (a[(q, q)] - a[(p, p)]) / (2.0 * apq);
                let t = theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt());
                let c = 1.0 / (t * t + 1.0).sqrt();
                let s = t * c;
                for k in 0..n {
                    let (akp, akq) = (a[(k, p)], a[(k, q)]);
                    a[(k, p)] = c * akp - s * akq;
                    a[(k, q)] = s * akp + c * akq;
                }
                for k in 0..n {
                    let (apk, aqk) = (a[(p, k)], a[(q, k)]);
                    a[(p, k)] = c * apk - s * aqk;
                    a[(q, k)] = s * apk + c * aqk;
                }
                for k in 0..n {
                    let (vkp, vkq) = (v[(k, p)], v[(k, q)]);
                    v[(k, p)] = c * vkp - s * vkq;
                    v[(k, q)] = s * vkp + c * vkq;
                }
            }
        }
        if !rotated {
            return Ok(((0..n).map(|i| a[(i, i)]).collect(), v));
        }
    }
    Err(Error::Decomposition { what: format!("Jacobi eigendecomposition ({MAX_SWEEPS} sweeps)") })
}

/// `f(M) = V f(Lambda) V'` for a symmetric positive definite `M` of graded scale (module
/// docs). Errors with [`Error::SingularCovariance`] naming `what` unless the correlation
/// matrix `diag(M)^{-1/2} M diag(M)^{-1/2}` has a reciprocal condition number of at least
/// `1e-13` (the test of [`crate::linalg::symmetric_function`], made free of the scales).
pub fn graded_symmetric_function(m: MatRef<'_, f64>, what: &str, f: impl Fn(f64) -> f64) -> Result<Mat<f64>> {
    let n = m.nrows();
    let singular = |rcond: f64| Error::SingularCovariance { what: what.to_string(), rcond };
    if !m.is_all_finite() {
        return Err(singular(0.0));
    }
    let rcond = if n == 0 { 1.0 } else { correlation_rcond(m)? };
    if rcond <= 1e-13 {
        return Err(singular(rcond));
    }
    let (lambda, v) = jacobi_eigen(m).map_err(|_| Error::Decomposition {
        what: format!("Jacobi eigendecomposition of the {what} (its entries span too many orders of magnitude)"),
    })?;
    if lambda.iter().any(|&x| x.is_nan() || x <= 0.0) {
        return Err(singular(0.0));
    }
    let scaled = Mat::from_fn(n, n, |i, j| v[(i, j)] * f(lambda[j]));
    Ok(&scaled * v.transpose())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::linalg::{scale_rows_cols, symmetric_function};

    /// On a well-scaled matrix it agrees with the tridiagonal route.
    #[test]
    fn agrees_with_the_symmetric_eigendecomposition() {
        let m = Mat::from_fn(4, 4, |i, j| if i == j { 3.0 + i as f64 } else { 0.4 + 0.1 * (i + j) as f64 });
        let ours = graded_symmetric_function(m.as_ref(), "test", |x| 1.0 / x.sqrt()).unwrap();
        let theirs = symmetric_function(m.as_ref(), "test", |x| 1.0 / x.sqrt()).unwrap();
        assert!((&ours - &theirs).norm_max() < 1e-14 * theirs.norm_max(), "{ours:?} against {theirs:?}");
    }

    /// `M = D C D` with scales 1e8 apart: `M^{-1/2} M M^{-1/2} = I` and `M^{-1/2}` is symmetric
    /// and squares to `M^{-1}` (computed as `D^{-1} C^{-1} D^{-1}`), where the tridiagonal
    /// route refuses the matrix as singular.
    #[test]
    fn inverse_square_root_of_a_graded_matrix() {
        let c = Mat::from_fn(3, 3, |i, j| if i == j { 1.0 } else { [0.3, -0.2, 0.5][i + j - 1] });
        let d = [1e4, 1.0, 1e-4];
        let m = scale_rows_cols(c.as_ref(), &d, &d);
        assert!(symmetric_function(m.as_ref(), "test", |x| 1.0 / x.sqrt()).is_err());
        let w = graded_symmetric_function(m.as_ref(), "test", |x| 1.0 / x.sqrt()).unwrap();
        let whitened = &w * &m * &w;
        assert!((&whitened - Mat::<f64>::identity(3, 3)).norm_max() < 1e-12, "{whitened:?}");
        assert!((&w - w.transpose()).norm_max() <= 1e-15 * w.norm_max());
        let inv_d: Vec<f64> = d.iter().map(|x| 1.0 / x).collect();
        let c_inv = symmetric_function(c.as_ref(), "test", |x| 1.0 / x).unwrap();
        let m_inv = scale_rows_cols(c_inv.as_ref(), &inv_d, &inv_d);
        let relative = Mat::from_fn(3, 3, |i, j| ((&w * &w)[(i, j)] - m_inv[(i, j)]) * d[i] * d[j]);
        assert!(relative.norm_max() < 1e-12, "{relative:?}");
    }

    #[test]
    fn a_singular_matrix_is_refused() {
        let m = Mat::from_fn(2, 2, |_, _| 1.0);
        assert!(matches!(
            graded_symmetric_function(m.as_ref(), "test", |x| 1.0 / x.sqrt()),
            Err(Error::SingularCovariance { .. })
        ));
    }
}
