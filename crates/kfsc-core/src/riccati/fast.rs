//! The two fast routes to the stabilizing solution, tried before the ordered Schur
//! decompositions (module documentation of [`super`]): the eigendecomposition of `Abar`
//! alone when `Qbar = 0`, and the structured doubling algorithm otherwise.

use faer::diag::Diag;
use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::evd::{evd_real, evd_scratch, ComputeEigenvectors};
use faer::linalg::lu::partial_pivoting::factor::{lu_in_place, lu_in_place_scratch};
use faer::linalg::lu::partial_pivoting::solve::{
    solve_in_place as lu_solve_in_place, solve_in_place_scratch as lu_solve_in_place_scratch,
};
use faer::linalg::matmul::matmul;
use faer::linalg::triangular_solve::solve_lower_triangular_in_place;
use faer::{Accum, Mat, Par, Side};

use super::reduced::Reduced;
use super::UNIT_CIRCLE_TOLERANCE;
use crate::linalg::C64;
use crate::lyapunov::symmetrize_in_place;

/// Step cap of the structured doubling algorithm, which converges quadratically: its error
/// falls like `rho^(2^k)` with `rho` the closed loop's spectral radius, so 40 steps cover any
/// `rho < 1 - 1e-8`. More mean it is not converging, and the pencil method takes over.
const MAX_SDA_STEPS: usize = 40;

impl Reduced {
    /// The certainty-equivalent case `Qbar = 0` from the eigendecomposition of `Abar` alone
    /// (`n x n`, not the `2n x 2n` pencil); `None` when an eigenvalue is within the unit
    /// circle tolerance of the circle, the decomposition fails, or the basis is singular.
    ///
    /// With `Qbar = 0` the stabilizing `P` vanishes on the stable modes of `Abar` and lives on
    /// the span of the eigenvectors `W_u` of its `k` eigenvalues `lambda_i` outside the
    /// circle: `P = W_u X W_u^*`. On that span the equation is
    /// `X = Lambda (X^{-1} + W_u^* G W_u)^{-1} Lambda^*`, so `Y = X^{-1}` solves the Stein
    /// equation `Y = Lambda^{-*} (Y + W_u^* G W_u) Lambda^{-1}`, which is diagonal:
    /// `Y_ij = (W_u^* G W_u)_ij / (conj(lambda_i) lambda_j - 1)`. `Y` is Hermitian positive
    /// definite exactly when the unstable modes are observable. In the real basis `V_u`
    /// (real and imaginary parts of conjugate pairs), `P = V_u Y_r^{-1} V_u'` with the real
    /// `Y_r = T^{-*} Y T^{-1}`, and through the Cholesky factor `L L' = Y_r` it is
    /// formed as `Z' Z`, `Z = L^{-1} V_u'`, symmetric positive semidefinite by construction.
    /// (The real basis is `V_u = W_u T^{-1}`, i.e. `W_u = V_u T` with `T = [[1, 1], [i, -i]]`
    /// on a pair.)
    pub(super) fn unstable_subspace_solution(&self) -> Option<Mat<f64>> {
        let n = self.abar.nrows();
        let mut vectors = Mat::<f64>::zeros(n, n);
        let mut s_re = Diag::<f64>::zeros(n);
        let mut s_im = Diag::<f64>::zeros(n);
        let mut buffer = MemBuffer::new(evd_scratch::<f64>(
            n,
            ComputeEigenvectors::No,
            ComputeEigenvectors::Yes,
            Par::Seq,
            Default::default(),
        ));
        evd_real(
            self.abar.as_ref(),
            s_re.as_mut(),
            s_im.as_mut(),
            None,
            Some(vectors.as_mut()),
            Par::Seq,
            MemStack::new(&mut buffer),
            Default::default(),
        )
        .ok()?;
        let (s_re, s_im) = (s_re.column_vector(), s_im.column_vector());
        // Unstable columns of the real eigenvector matrix, with their eigenvalues; a
        // conjugate pair is two columns (real and imaginary part of the eigenvector of
        // re + i im), the second eigenvalue its conjugate.
        let mut columns = Vec::with_capacity(n);
        let mut lambdas = Vec::with_capacity(n);
        let mut j = 0;
        while j < n {
            let width = if s_im[j] != 0.0 && j + 1 < n { 2 } else { 1 };
            let modulus = s_re[j].hypot(s_im[j]);
            if !modulus.is_finite() || (modulus - 1.0).abs() <= UNIT_CIRCLE_TOLERANCE {
                return None;
            }
            if modulus > 1.0 {
                columns.extend(j..j + width);
                lambdas.push(C64::new(s_re[j], s_im[j]));
                if width == 2 {
                    lambdas.push(C64::new(s_re[j], -s_im[j]));
                }
            }
            j += width;
        }
        let k = columns.len();
        if k == 0 {
            return Some(Mat::zeros(n, n));
        }
        let v = Mat::from_fn(n, k, |i, c| vectors[(i, columns[c])]);
        let gv = &self.g * &v;
        let h = v.transpose() * &gv;
        let mut yr = if lambdas.iter().all(|l| l.im == 0.0) {
            // Real eigenvalues: T = I and everything stays real.
            Mat::from_fn(k, k, |i, j| h[(i, j)] / (lambdas[i].re * lambdas[j].re - 1.0))
        } else {
            // T (k x k, block diagonal): W_u = V_u T, with [[1, 1], [i, -i]] on a pair.
            let mut t = Mat::<C64>::zeros(k, k);
            let mut c = 0;
            while c < k {
                if lambdas[c].im != 0.0 {
                    t[(c, c)] = C64::new(1.0, 0.0);
                    t[(c, c + 1)] = C64::new(1.0, 0.0);
                    t[(c + 1, c)] = C64::new(0.0, 1.0);
                    t[(c + 1, c + 1)] = C64::new(0.0, -1.0);
                    c += 2;
                } else {
                    t[(c, c)] = C64::new(1.0, 0.0);
                    c += 1;
                }
            }
            let h = Mat::<C64>::from_fn(k, k, |i, j| C64::new(h[(i, j)], 0.0));
            let gt = t.adjoint() * &h * &t;
            let y = Mat::<C64>::from_fn(k, k, |i, j| gt[(i, j)] / (lambdas[i].conj() * lambdas[j] - 1.0));
            // P = W_u Y^{-1} W_u^* = V_u (T^{-*} Y T^{-1})^{-1} V_u', where T^{-1} = T^* / 2 on
            // a pair and 1 on a real eigenvalue; T^{-*} Y T^{-1} is real up to rounding.
            let t_inv = Mat::<C64>::from_fn(k, k, |i, j| {
                let half = if lambdas[j].im != 0.0 { 0.5 } else { 1.0 };
                t[(j, i)].conj() * half
            });
            let yr = t_inv.adjoint() * &y * &t_inv;
            Mat::<f64>::from_fn(k, k, |i, j| yr[(i, j)].re)
        };
        symmetrize_in_place(&mut yr);
        let llt = yr.llt(Side::Lower).ok()?;
        let mut z = v.transpose().to_owned();
        solve_lower_triangular_in_place(llt.L(), z.as_mut(), Par::Seq);
        let mut p = z.transpose() * &z;
        if !p.is_all_finite() {
            return None;
        }
        symmetrize_in_place(&mut p);
        Some(p)
    }

    /// The general case (`Qbar` not negligible) by the structured doubling algorithm of Chu,
    /// Fan and Lin (2005) on the reduced equation in control form
    /// `X = A' X (I + G X)^{-1} A + H` with `A = Abar'`, `H = Qbar`:
    ///
    /// ```text
    /// W_k = I + G_k H_k,   A_{k+1} = A_k W_k^{-1} A_k,   G_{k+1} = G_k + A_k W_k^{-1} G_k A_k',
    /// H_{k+1} = H_k + A_k' H_k W_k^{-1} A_k,
    /// ```
    ///
    /// whose `H_k` converge quadratically to `P` when the stabilizing solutions of the
    /// equation and of its dual exist (the dual needs the noise `Qbar` to reach every
    /// unstable mode: the `Qbar = 0` case is exactly where it fails, and has its own path).
    /// `None` when the iteration does not settle within [`MAX_SDA_STEPS`] or overflows.
    pub(super) fn doubling_solution(&self) -> Option<Mat<f64>> {
        let n = self.abar.nrows();
        let mut a = self.abar.transpose().to_owned();
        let mut g = self.g.clone();
        let mut h = self.qbar.clone();
        let mut w = Mat::<f64>::zeros(n, n);
        let mut ath = Mat::<f64>::zeros(n, n);
        let mut dh = Mat::<f64>::zeros(n, n);
        let mut av2 = Mat::<f64>::zeros(n, n);
        let mut next_a = Mat::<f64>::zeros(n, n);
        let mut rhs = Mat::<f64>::zeros(n, 2 * n);
        let identity = Mat::<f64>::identity(n, n);
        // The LU factorisation of W in place, with buffers allocated once for every step.
        let (mut perm, mut perm_inv) = (vec![0usize; n], vec![0usize; n]);
        let mut buffer = MemBuffer::new(
            lu_in_place_scratch::<usize, f64>(n, n, Par::Seq, Default::default())
                .or(lu_solve_in_place_scratch::<usize, f64>(n, 2 * n, Par::Seq)),
        );
        for _ in 0..MAX_SDA_STEPS {
            w.copy_from(&identity);
            matmul(&mut w, Accum::Add, &g, &h, 1.0, Par::Seq);
            // [V1 V2] = W^{-1} [A G].
            rhs.as_mut().subcols_mut(0, n).copy_from(&a);
            rhs.as_mut().subcols_mut(n, n).copy_from(&g);
            let (_, row_perm) = lu_in_place(
                w.as_mut(),
                &mut perm,
                &mut perm_inv,
                Par::Seq,
                MemStack::new(&mut buffer),
                Default::default(),
            );
            lu_solve_in_place(w.as_ref(), w.as_ref(), row_perm, rhs.as_mut(), Par::Seq, MemStack::new(&mut buffer));
            let (v1, v2) = rhs.as_ref().split_at_col(n);
            matmul(&mut ath, Accum::Replace, a.transpose(), &h, 1.0, Par::Seq);
            matmul(&mut dh, Accum::Replace, &ath, v1, 1.0, Par::Seq);
            matmul(&mut av2, Accum::Replace, &a, v2, 1.0, Par::Seq);
            matmul(&mut g, Accum::Add, &av2, a.transpose(), 1.0, Par::Seq);
            matmul(&mut next_a, Accum::Replace, &a, v1, 1.0, Par::Seq);
            std::mem::swap(&mut a, &mut next_a);
            h += &dh;
            symmetrize_in_place(&mut h);
            symmetrize_in_place(&mut g);
            let (step, size) = (dh.norm_l2(), h.norm_l2());
            if !(step.is_finite() && size.is_finite()) {
                return None;
            }
            if step <= f64::EPSILON * size {
                return Some(h);
            }
        }
        None
    }
}
