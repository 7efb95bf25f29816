//! An ordered complex generalized Schur (QZ) decomposition of a real pencil `lambda N - M`:
//!
//! ```text
//! Q^H M Z = S,   Q^H N Z = T,   S, T upper triangular,   Q, Z unitary,
//! ```
//!
//! with the eigenvalues `lambda_i = S_ii / T_ii` chosen by a predicate moved to the leading
//! positions, so that the first `k` columns of `Z` are an orthonormal basis of the deflating
//! subspace of those eigenvalues: `M Z_1 = N Z_1 (T_11^{-1} S_11)`.
//!
//! faer 0.24 exposes the pieces of the QZ algorithm (the reduction to generalized Hessenberg
//! form and the complex QZ iteration) but not the reordering, which is done here as LAPACK's
//! `ztgsen`/`ztgex2` do, by swaps of adjacent eigenvalues. Swapping `(s11, t11)` and
//! `(s22, t22)` of a 2 x 2 triangular pair: the vector `x` with `(t22 S - s22 T) x = 0` (the
//! right eigenvector of the second eigenvalue) becomes the first column of the right
//! rotation, after which the first columns of the pair are parallel and the left rotation
//! that maps them onto `e_1` restores the triangular form with the eigenvalues exchanged.
//! Unitary transformations only: unlike a basis of eigenvectors, the basis stays
//! orthonormal when eigenvalues are defective (Jordan blocks), which is what makes it the
//! robust route to a deflating subspace.

use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::evd::ComputeEigenvectors;
use faer::linalg::gevd::gen_hessenberg::{generalized_hessenberg, generalized_hessenberg_scratch};
use faer::linalg::gevd::qz_cplx::{hessenberg_to_qz, hessenberg_to_qz_scratch};
use faer::linalg::gevd::GevdParams;
use faer::{Mat, MatRef, Par, Spec};

use crate::error::{Error, Result};
use crate::linalg::C64;

/// The ordered generalized Schur form of a pencil, with the right basis `Z`.
pub(super) struct OrderedSchur {
    /// `S = Q^H M Z`, upper triangular.
    pub s: Mat<C64>,
    /// `T = Q^H N Z`, upper triangular.
    pub t: Mat<C64>,
    /// `Z`, unitary.
    pub z: Mat<C64>,
    /// How many eigenvalues the predicate chose: they are `S_ii / T_ii`, `i < leading`.
    pub leading: usize,
}

impl OrderedSchur {
    /// The decomposition of `lambda N - M` (real, square, of one size), with the eigenvalues
    /// `(alpha, beta)` (`lambda = alpha / beta`, `beta = 0` an infinite eigenvalue) for which
    /// `select(alpha, beta)` holds first. `select` sees the eigenvalues as computed by the QZ
    /// iteration, before any swap, and decides which are moved.
    ///
    /// Errors: [`Error::Decomposition`] when the pencil is not finite or the iteration leaves
    /// non-finite entries.
    pub fn new(m: MatRef<'_, f64>, n: MatRef<'_, f64>, select: impl Fn(C64, C64) -> bool) -> Result<Self> {
        let dim = m.nrows();
        let failed = || Error::Decomposition { what: "generalized Schur (QZ) decomposition".into() };
        if !(m.is_all_finite() && n.is_all_finite()) {
            return Err(failed());
        }
        // N = Q0 R first (the QZ iteration starts from a triangular N), and M <- Q0' M.
        let qr = n.qr();
        let q0 = qr.compute_Q();
        let m1 = q0.transpose() * m;
        let r = qr.R();
        let mut s = Mat::<C64>::from_fn(dim, dim, |i, j| C64::new(m1[(i, j)], 0.0));
        let mut t = Mat::<C64>::from_fn(dim, dim, |i, j| C64::new(if i <= j { r[(i, j)] } else { 0.0 }, 0.0));
        let mut z = Mat::<C64>::identity(dim, dim);
        let mut params: Spec<GevdParams, C64> = Default::default();
        // The unblocked QZ (LAPACK's ZHGEQZ): faer 0.24's blocked variant is not robust on
        // pencils of the Riccati form (its aggressive early deflation misindexes), and the
        // sizes here are small.
        params.schur.blocking_threshold = usize::MAX;
        let mut buffer = MemBuffer::new(
            generalized_hessenberg_scratch::<C64>(dim, params.hessenberg).or(hessenberg_to_qz_scratch::<C64>(
                dim,
                Par::Seq,
                params.schur,
            )),
        );
        generalized_hessenberg(
            s.as_mut(),
            t.as_mut(),
            None,
            Some(z.as_mut()),
            Par::Seq,
            MemStack::new(&mut buffer),
            params.hessenberg,
        );
        let mut alpha = Mat::<C64>::zeros(dim, 1);
        let mut beta = Mat::<C64>::zeros(dim, 1);
        hessenberg_to_qz(
            s.as_mut(),
            t.as_mut(),
            None,
            Some(z.as_mut()),
            alpha.col_mut(0),
            beta.col_mut(0),
            ComputeEigenvectors::Yes,
            Par::Seq,
            params.schur,
            MemStack::new(&mut buffer),
        );
        // The iteration leaves the triangular pair; what is below the diagonal is rounding.
        for j in 0..dim {
            for i in j + 1..dim {
                s[(i, j)] = C64::new(0.0, 0.0);
                t[(i, j)] = C64::new(0.0, 0.0);
            }
        }
        if !(s.is_all_finite() && t.is_all_finite() && z.is_all_finite()) {
            return Err(failed());
        }
        let chosen: Vec<bool> = (0..dim).map(|i| select(s[(i, i)], t[(i, i)])).collect();
        let mut schur = OrderedSchur { s, t, z, leading: 0 };
        for (j, &take) in chosen.iter().enumerate() {
            if take {
                // Bubble the eigenvalue at j up to the end of the leading block.
                for i in (schur.leading..j).rev() {
                    schur.swap(i);
                }
                schur.leading += 1;
            }
        }
        Ok(schur)
    }

    /// Exchanges the eigenvalues at positions `j` and `j + 1` (module documentation).
    fn swap(&mut self, j: usize) {
        let dim = self.s.nrows();
        let (s, t) = (&mut self.s, &mut self.t);
        let (s11, s12, s22) = (s[(j, j)], s[(j, j + 1)], s[(j + 1, j + 1)]);
        let (t11, t12, t22) = (t[(j, j)], t[(j, j + 1)], t[(j + 1, j + 1)]);
        // (t22 S - s22 T) restricted to the block is [[m11, m12], [0, 0]]; x = [m12, -m11].
        let m11 = t22 * s11 - s22 * t11;
        let m12 = t22 * s12 - s22 * t12;
        let norm = m11.norm().hypot(m12.norm());
        if norm == 0.0 {
            // The same eigenvalue twice (with a zero coupling): nothing to exchange.
            return;
        }
        let (x1, x2) = (m12 / norm, -m11 / norm);
        // Right rotation [[x1, -conj(x2)], [x2, conj(x1)]] on columns j, j + 1.
        let rotate_columns = |a: &mut Mat<C64>, rows: usize| {
            for i in 0..rows {
                let (u, v) = (a[(i, j)], a[(i, j + 1)]);
                a[(i, j)] = u * x1 + v * x2;
                a[(i, j + 1)] = v * x1.conj() - u * x2.conj();
            }
        };
        rotate_columns(s, j + 2);
        rotate_columns(t, j + 2);
        rotate_columns(&mut self.z, dim);
        // The new first columns of the blocks are parallel; rotate the larger onto e_1.
        let (su, sv) = (s[(j, j)], s[(j + 1, j)]);
        let (tu, tv) = (t[(j, j)], t[(j + 1, j)]);
        let (u1, u2) = if su.norm().hypot(sv.norm()) >= tu.norm().hypot(tv.norm()) { (su, sv) } else { (tu, tv) };
        let size = u1.norm().hypot(u2.norm());
        let (q1, q2) = (u1 / size, u2 / size);
        // Q^H = [[conj(q1), conj(q2)], [-q2, q1]] on rows j, j + 1.
        let rotate_rows = |a: &mut Mat<C64>| {
            for k in j..dim {
                let (u, v) = (a[(j, k)], a[(j + 1, k)]);
                a[(j, k)] = q1.conj() * u + q2.conj() * v;
                a[(j + 1, k)] = q1 * v - q2 * u;
            }
            a[(j + 1, j)] = C64::new(0.0, 0.0);
        };
        rotate_rows(s);
        rotate_rows(t);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use faer::linalg::solvers::{DenseSolveCore, Solve};

    fn real(rows: &[&[f64]]) -> Mat<f64> {
        Mat::from_fn(rows.len(), rows[0].len(), |i, j| rows[i][j])
    }

    fn complex(a: &Mat<f64>) -> Mat<C64> {
        Mat::from_fn(a.nrows(), a.ncols(), |i, j| C64::new(a[(i, j)], 0.0))
    }

    /// The defining identities: `Z` unitary, the chosen eigenvalues leading, the leading
    /// columns of `Z` a deflating subspace (`M Z_1 = N Z_1 T_11^{-1} S_11`), and
    /// `M Z = Q S`, `N Z = Q T` with `Q` unitary.
    #[test]
    fn ordered_qz_satisfies_its_defining_identities() {
        let m = real(&[&[0.5, 1.0, 0.0, 0.2], &[0.0, 1.5, 1.0, -0.3], &[0.1, 0.0, 0.9, 1.0], &[0.0, 0.4, 0.0, -2.0]]);
        let n = real(&[&[1.0, 0.2, 0.0, 0.0], &[0.0, 1.0, 0.3, 0.0], &[0.0, 0.0, 1.0, 0.1], &[0.5, 0.0, 0.0, 1.0]]);
        let stable = |a: C64, b: C64| a.norm() < b.norm();
        let qz = OrderedSchur::new(m.as_ref(), n.as_ref(), stable).unwrap();
        let dim = 4;
        let zz = qz.z.adjoint() * &qz.z;
        assert!((&zz - Mat::<C64>::identity(dim, dim)).norm_l2() < 1e-14);
        let moduli: Vec<f64> = (0..dim).map(|i| (qz.s[(i, i)] / qz.t[(i, i)]).norm()).collect();
        assert!(qz.leading >= 1 && qz.leading < dim, "{moduli:?}");
        for (i, modulus) in moduli.iter().enumerate() {
            assert_eq!(*modulus < 1.0, i < qz.leading, "eigenvalue moduli in order: {moduli:?}");
        }
        let k = qz.leading;
        let z1 = qz.z.as_ref().subcols(0, k).to_owned();
        let s11 = qz.s.as_ref().submatrix(0, 0, k, k).to_owned();
        let t11 = qz.t.as_ref().submatrix(0, 0, k, k).to_owned();
        let lambda = t11.partial_piv_lu().solve(&s11);
        let lhs = complex(&m) * &z1;
        let rhs = complex(&n) * &z1 * &lambda;
        assert!((&lhs - &rhs).norm_l2() < 1e-13 * m.norm_l2(), "deflating subspace residual");
        // The whole decomposition, with Q from N Z = Q T (N is invertible here).
        let q = complex(&n) * &qz.z * qz.t.partial_piv_lu().inverse();
        assert!((complex(&m) * &qz.z - &q * &qz.s).norm_l2() < 1e-13 * m.norm_l2());
        assert!((q.adjoint() * &q - Mat::<C64>::identity(dim, dim)).norm_l2() < 1e-13);
    }
}
