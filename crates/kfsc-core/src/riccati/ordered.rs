//! The robust routes to the stabilizing solution, through orthonormal bases from ordered
//! Schur decompositions ([`super::schur`]) rather than eigenvectors, so that defective or
//! nearly defective eigenvalues (Jordan blocks) cost no accuracy in the basis:
//!
//! * `Qbar = 0` (the certainty-equivalent equation): `P` lives on the invariant subspace of
//!   the unstable eigenvalues of `Abar`. With `U1` an orthonormal basis of it
//!   (`Abar U1 = U1 Lambda`, `Lambda` upper triangular, from the ordered Schur form of
//!   `Abar`), `P = U1 Y^{-1} U1^H` where `Y` solves the Stein equation
//!   `Lambda^H Y Lambda - Y = U1^H G U1`, triangular and solved by substitution, and
//!   positive definite exactly when the unstable modes are observable. (From
//!   `P (I + G P)^{-1} = U1 (Y + H)^{-1} U1^H` with `H = U1^H G U1`, the reduced equation
//!   `P = Abar P (I + G P)^{-1} Abar'` becomes `Y^{-1} = Lambda (Y + H)^{-1} Lambda^H`.) Through
//!   the Cholesky factor `Y = L L^H` it is formed as `Re(W^H W)`, `W = L^{-1} U1^H`: symmetric
//!   positive semidefinite by construction.
//! * general `Qbar`: the stable deflating subspace `span [U1; U2]` of the symplectic pencil
//!   `lambda N - M` (module documentation of [`super`]) from its ordered QZ decomposition,
//!   `P = Re(U2 U1^{-1})`, as LAPACK-based solvers (`scipy.linalg.solve_discrete_are`) do.

use faer::linalg::solvers::Solve;
use faer::linalg::triangular_solve::{solve_lower_triangular_in_place, solve_upper_triangular_in_place};
use faer::{Mat, MatRef, Par, Side};

use super::reduced::Reduced;
use super::schur::OrderedSchur;
use super::UNIT_CIRCLE_TOLERANCE;
use crate::error::{Error, Result};
use crate::linalg::C64;
use crate::lyapunov::symmetrize_in_place;

fn complex(a: MatRef<'_, f64>) -> Mat<C64> {
    Mat::from_fn(a.nrows(), a.ncols(), |i, j| C64::new(a[(i, j)], 0.0))
}

impl Reduced {
    /// The certainty-equivalent case `Qbar = 0` from the ordered Schur form of `Abar`
    /// (module documentation). `Ok(None)` when `Y` is not positive definite (an unstable
    /// mode is unobservable) or `P` is not finite.
    ///
    /// The eigenvalues of `Abar` are the closed loop's stable ones and the mirror images of
    /// its unstable ones, so with `Qbar = 0` the rule of the unit circle is one-sided: an
    /// eigenvalue with `|lambda| < 1` is a stable mode the filter keeps (`P` vanishes on it),
    /// however close to the circle, and `1 <= |lambda| <= 1 + 1e-8` is
    /// [`Error::NoStabilizingSolution`] (its mirror image would be on the circle, or not
    /// numerically separable from it).
    pub(super) fn ordered_unstable_solution(&self) -> Result<Option<Mat<f64>>> {
        let n = self.abar.nrows();
        let identity = Mat::<f64>::identity(n, n);
        let unstable = |alpha: C64, beta: C64| alpha.norm() > (1.0 + UNIT_CIRCLE_TOLERANCE) * beta.norm();
        let qz = OrderedSchur::new(self.abar.as_ref(), identity.as_ref(), unstable)?;
        for i in 0..n {
            let lambda = qz.s[(i, i)] / qz.t[(i, i)];
            let modulus = lambda.norm();
            if !modulus.is_finite() {
                return Err(Error::Decomposition { what: "ordered Schur form of A - S R^{-1} C".into() });
            }
            if (1.0..=1.0 + UNIT_CIRCLE_TOLERANCE).contains(&modulus) {
                return Err(Error::NoStabilizingSolution { re: lambda.re, im: lambda.im, modulus });
            }
        }
        let k = qz.leading;
        if k == 0 {
            return Ok(Some(Mat::zeros(n, n)));
        }
        // Lambda = T11^{-1} S11, upper triangular: Abar U1 = U1 Lambda.
        let mut lambda = qz.s.as_ref().submatrix(0, 0, k, k).to_owned();
        solve_upper_triangular_in_place(qz.t.as_ref().submatrix(0, 0, k, k), lambda.as_mut(), Par::Seq);
        let u1 = qz.z.as_ref().subcols(0, k);
        let h = u1.adjoint() * complex(self.g.as_ref()) * u1;
        let Some(y) = triangular_stein(lambda.as_ref(), h.as_ref()) else {
            return Ok(None);
        };
        let Ok(llt) = y.llt(Side::Lower) else {
            return Ok(None);
        };
        let mut w = u1.adjoint().to_owned();
        solve_lower_triangular_in_place(llt.L(), w.as_mut(), Par::Seq);
        let wtw = w.adjoint() * &w;
        let mut p = Mat::from_fn(n, n, |i, j| wtw[(i, j)].re);
        if !p.is_all_finite() {
            return Ok(None);
        }
        symmetrize_in_place(&mut p);
        Ok(Some(p))
    }

    /// `P = Re(U2 U1^{-1})` from the ordered QZ decomposition of the symplectic pencil, its
    /// `n` eigenvalues inside the unit circle leading; `Ok(None)` when `U1` is numerically singular (non-finite `P`).
    ///
    /// Errors: [`Error::NoStabilizingSolution`] with the pencil eigenvalue nearest the unit
    /// circle when it is within `1e-8` of it; [`Error::Verification`] when the pencil does
    /// not have `n` eigenvalues inside.
    pub(super) fn stable_subspace_solution(&self) -> Result<Option<Mat<f64>>> {
        let n = self.abar.nrows();
        let dim = 2 * n;
        let mut pencil_m = Mat::<f64>::zeros(dim, dim);
        let mut pencil_n = Mat::<f64>::zeros(dim, dim);
        pencil_m.as_mut().submatrix_mut(0, 0, n, n).copy_from(self.abar.transpose());
        pencil_n.as_mut().submatrix_mut(0, n, n, n).copy_from(&self.g);
        pencil_n.as_mut().submatrix_mut(n, n, n, n).copy_from(&self.abar);
        for j in 0..n {
            for i in 0..n {
                pencil_m[(n + i, j)] = -self.qbar[(i, j)];
            }
            pencil_m[(n + j, n + j)] = 1.0;
            pencil_n[(j, j)] = 1.0;
        }
        let stable = |alpha: C64, beta: C64| alpha.norm() < beta.norm();
        let qz = OrderedSchur::new(pencil_m.as_ref(), pencil_n.as_ref(), stable)?;
        let mut nearest: Option<(C64, f64)> = None;
        for i in 0..dim {
            let (alpha, beta) = (qz.s[(i, i)], qz.t[(i, i)]);
            // A zero beta is an infinite eigenvalue (modulus infinity, outside).
            let distance = (alpha.norm() / beta.norm() - 1.0).abs();
            if nearest.is_none_or(|(_, d)| distance < d) {
                nearest = Some((alpha / beta, distance));
            }
        }
        if let Some((lambda, distance)) = nearest {
            if distance <= UNIT_CIRCLE_TOLERANCE {
                return Err(Error::NoStabilizingSolution { re: lambda.re, im: lambda.im, modulus: lambda.norm() });
            }
        }
        if qz.leading != n {
            return Err(Error::Verification {
                what: "Riccati solver (dare)".into(),
                detail: format!(
                    "the symplectic pencil has {} eigenvalues inside the unit circle, expected n = {n}",
                    qz.leading
                ),
            });
        }
        // P = U2 U1^{-1}, that is U1' P' = U2' (plain transposes: P is real).
        let u1 = qz.z.as_ref().submatrix(0, 0, n, n);
        let u2 = qz.z.as_ref().submatrix(n, 0, n, n);
        let pt = u1.transpose().partial_piv_lu().solve(u2.transpose());
        let mut p = Mat::from_fn(n, n, |i, j| pt[(j, i)].re);
        if !p.is_all_finite() {
            return Ok(None);
        }
        symmetrize_in_place(&mut p);
        Ok(Some(p))
    }
}

/// `Y` with `Lambda^H Y Lambda - Y = H` for an upper triangular `Lambda` whose eigenvalues
/// are all outside the unit circle, Hermitian part returned; `None` when a divisor
/// `conj(lambda_i) lambda_j - 1` vanishes or the result is not finite.
///
/// Column `j`: `(lambda_jj Lambda^H - I) y_j = h_j - Lambda^H sum_{q<j} y_q Lambda_qj`, a lower
/// triangular system solved by forward substitution, O(k^3) in all.
fn triangular_stein(lambda: MatRef<'_, C64>, h: MatRef<'_, C64>) -> Option<Mat<C64>> {
    let k = lambda.nrows();
    let zero = C64::new(0.0, 0.0);
    let mut y = Mat::<C64>::zeros(k, k);
    let mut r = vec![zero; k];
    let mut rhs = vec![zero; k];
    for j in 0..k {
        for (i, ri) in r.iter_mut().enumerate() {
            *ri = (0..j).fold(zero, |acc, q| acc + y[(i, q)] * lambda[(q, j)]);
        }
        for (i, rhs_i) in rhs.iter_mut().enumerate() {
            let w = (0..=i).fold(zero, |acc, p| acc + lambda[(p, i)].conj() * r[p]);
            *rhs_i = h[(i, j)] - w;
        }
        let ljj = lambda[(j, j)];
        for i in 0..k {
            let coupled = (0..i).fold(zero, |acc, p| acc + lambda[(p, i)].conj() * y[(p, j)]);
            let divisor = ljj * lambda[(i, i)].conj() - C64::new(1.0, 0.0);
            if divisor.norm() == 0.0 {
                return None;
            }
            y[(i, j)] = (rhs[i] - ljj * coupled) / divisor;
        }
    }
    let y = Mat::from_fn(k, k, |i, j| (y[(i, j)] + y[(j, i)].conj()) * 0.5);
    y.is_all_finite().then_some(y)
}
