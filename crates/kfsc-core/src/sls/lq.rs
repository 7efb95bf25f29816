//! One Lagrangian of problem (7): a finite-horizon LQ problem with a terminal equality
//! constraint, solved exactly by a constrained Riccati recursion.
//!
//! Row `i` of the responses is a trajectory: with `x_t = Phi_w,t[i, :]'` (n) and
//! `u_t = Phi_v,t[i, :]'` (m), the FIR equalities of (7) are
//!
//! ```text
//! x_1 = e_i,   x_{t+1} = A^' x_t + C^' u_t  (t = 1..T),   x_{T+1} = 0,
//! ```
//!
//! and for weights `(a, b) = (1/(1+mu), mu/(1+mu))` the stage cost of the Lagrangian
//! `||Phi_w K^ + Phi_v||^2 + mu ||[Phi_w Phi_v]||^2` (scaled by `1/(1+mu)`) is
//!
//! ```text
//! a ||K^' x + u||^2 + b (||x||^2 + ||u||^2) = [x; u]' [[Q, S], [S', I]] [x; u],
//! Q = a K^ K^' + b I,   S = a K^.
//! ```
//!
//! The input weight is the identity for every `mu`, so each stage is strictly convex in `u`.
//! The matrices are the same for every row; only `x_1` differs, so one backward pass serves
//! all `n` rows, and the forward pass runs them together as the matrices `Phi_w,t`, `Phi_v,t`.
//!
//! Backward pass (t = T .. 1), carrying a cost-to-go `V_{t+1}(x) = x' P x` valid on the set
//! `H x = 0` (`H` with orthonormal rows; `H = I` at `T + 1`, which is the FIR constraint):
//! the constraint on the next state, `H (F x + B u) = 0` with `F = A^'`, `B = C^'`, splits by
//! the SVD `H B = U diag(s) V'` into the part `u` can meet, `V1' u = -diag(s1)^{-1} U1' H F x`
//! (singular values above a relative tolerance), and the part it cannot, `U2' H F x = 0`,
//! which becomes the constraint at `t` (orthonormalised, numerically dependent rows
//! dropped). With `u = L x + V2 z`, `L = -V1 diag(s1)^{-1} U1' H F`, the free part `z` is
//! minimised in closed form; `P` and the gain `u = G_t x` follow. A constraint left at
//! `t = 1` cannot hold for every `x_1 = e_i`: the horizon is below the observability index.
//!
//! Every quantity is a cost-to-go or a gain of a bounded optimal trajectory, never a power
//! of `A^`, so the numbers stay bounded however unstable `A^` is; cost `O(T (n^3 + n^2 m))`,
//! memory `O(T n m)` for the gains.

use faer::linalg::matmul::matmul;
use faer::linalg::solvers::Solve;
use faer::{Accum, Mat, MatRef, Par, Side};

use crate::error::{Error, Result};
use crate::lyapunov::symmetrize_in_place;

use super::FirResponses;

/// Singular values below this fraction of `||C^||_F` (for `H B`) or `||A^||_F` (for the
/// constraint rows `H F`) are zero: the neglected part of a constraint is at most this
/// fraction of the size of the terms it balances.
const RANK_TOL: f64 = 1e-11;

/// The model and horizon of problem (7).
#[derive(Clone, Copy)]
pub(super) struct Problem<'a> {
    pub a: MatRef<'a, f64>,
    pub c: MatRef<'a, f64>,
    /// `K^`; `None` for the least-norm problem (no objective).
    pub k: Option<MatRef<'a, f64>>,
    pub horizon: usize,
}

/// The Lagrangian minimiser for one multiplier.
pub(super) struct LqSolution {
    pub responses: FirResponses,
    /// `sum_t ||Phi_w,t||_F^2 + ||Phi_v,t||_F^2`.
    pub norm2: f64,
}

impl Problem<'_> {
    fn n(&self) -> usize {
        self.a.nrows()
    }

    fn m(&self) -> usize {
        self.c.nrows()
    }

    /// Minimises `a ||Phi_w K^ + Phi_v||^2 + b ||[Phi_w Phi_v]||^2` over the FIR equalities,
    /// `(a, b) = (objective_weight, norm_weight)`, `a + b = 1`.
    pub fn solve(&self, objective_weight: f64, norm_weight: f64) -> Result<LqSolution> {
        let gains = self.backward(objective_weight, norm_weight)?;
        Ok(self.forward(&gains))
    }

    /// The gains `G_t` (m x n), `u_t = G_t x_t`, t = 1..T (index 0 is t = 1).
    fn backward(&self, wo: f64, wn: f64) -> Result<Vec<Mat<f64>>> {
        let (n, m, horizon) = (self.n(), self.m(), self.horizon);
        let f = self.a.transpose();
        let b = self.c.transpose();
        let mut q = Mat::<f64>::identity(n, n) * wn;
        let mut s = Mat::<f64>::zeros(n, m);
        if let Some(k) = self.k.filter(|_| wo > 0.0) {
            matmul(&mut q, Accum::Add, k, k.transpose(), wo, Par::Seq);
            s.copy_from(k);
            s *= faer::Scale(wo);
        }
        let tol_d = RANK_TOL * self.c.norm_l2();
        let tol_e = RANK_TOL * self.a.norm_l2();

        let mut p = Mat::<f64>::zeros(n, n);
        let mut h = Mat::<f64>::identity(n, n);
        let mut gains = vec![Mat::<f64>::zeros(m, n); horizon];
        // Buffers reused across stages.
        let mut fl = Mat::<f64>::zeros(n, n);
        let mut pfl = Mat::<f64>::zeros(n, n);
        let mut jxx = Mat::<f64>::zeros(n, n);
        for t in (0..horizon).rev() {
            // u = L x + V2 z meets this stage's share of the constraint H x_{t+1} = 0.
            let (l, v2, h_next) = if h.nrows() > 0 {
                split_constraint(h.as_ref(), f, b, tol_d, tol_e)?
            } else {
                (Mat::zeros(m, n), Mat::identity(m, m), Mat::zeros(0, n))
            };
            // F_L = F + B L; J_xx = Q + S L + L' S' + L' L + F_L' P F_L.
            fl.copy_from(f);
            matmul(&mut fl, Accum::Add, b, &l, 1.0, Par::Seq);
            matmul(&mut pfl, Accum::Replace, &p, &fl, 1.0, Par::Seq);
            jxx.copy_from(&q);
            matmul(&mut jxx, Accum::Add, &s, &l, 1.0, Par::Seq);
            matmul(&mut jxx, Accum::Add, l.transpose(), s.transpose(), 1.0, Par::Seq);
            matmul(&mut jxx, Accum::Add, l.transpose(), &l, 1.0, Par::Seq);
            matmul(&mut jxx, Accum::Add, fl.transpose(), &pfl, 1.0, Par::Seq);
            let free = v2.ncols();
            if free == 0 {
                std::mem::swap(&mut p, &mut jxx);
                gains[t] = l;
            } else {
                // J_xz = (S + L') V2 + F_L' P B V2, J_zz = I + (B V2)' P (B V2).
                let bv2 = b * &v2;
                let pbv2 = &p * &bv2;
                let mut jxz = (&s + l.transpose()) * &v2;
                matmul(&mut jxz, Accum::Add, fl.transpose(), &pbv2, 1.0, Par::Seq);
                let mut jzz = Mat::<f64>::identity(free, free);
                matmul(&mut jzz, Accum::Add, bv2.transpose(), &pbv2, 1.0, Par::Seq);
                symmetrize_in_place(&mut jzz);
                // J_zz >= I in exact arithmetic; a failure is a cost-to-go destroyed by rounding.
                let llt = jzz.llt(Side::Lower).map_err(|_| Error::Verification {
                    what: "problem (7)".into(),
                    detail: format!(
                        "the stage Hessian I + (B V2)' P (B V2) of the Riccati recursion is not positive definite at \
                         tap {} (||P||_F = {:e})",
                        t + 1,
                        p.norm_l2()
                    ),
                })?;
                let gz = llt.solve(jxz.transpose()); // free x n
                matmul(&mut jxx, Accum::Add, &jxz, &gz, -1.0, Par::Seq);
                std::mem::swap(&mut p, &mut jxx);
                let mut g = l;
                matmul(&mut g, Accum::Add, &v2, &gz, -1.0, Par::Seq);
                gains[t] = g;
            }
            symmetrize_in_place(&mut p);
            h = h_next;
            // For an observable pair the constraint is absorbed within n stages (the
            // observability index is at most n); one that outlives them belongs to an
            // unobservable mode that is not nilpotent, and no horizon suffices. (Carried on,
            // rounding in its direction grows like the unstable modes of A^ until the rank
            // test mistakes it for a real, tiny input direction.)
            if h.nrows() > 0 && horizon - t >= n {
                return Err(Error::HorizonTooShort { horizon });
            }
            if !p.is_all_finite() {
                return Err(Error::Verification {
                    what: "problem (7)".into(),
                    detail: format!("the Riccati recursion produced a non-finite cost-to-go at tap {}", t + 1),
                });
            }
        }
        // Left over: H x_1 = 0 for x_1 = e_i, every i, i.e. H = 0; H has orthonormal rows.
        if h.nrows() > 0 {
            return Err(Error::HorizonTooShort { horizon });
        }
        Ok(gains)
    }

    /// Runs all rows forward: `Phi_w,1 = I`, `Phi_v,t = Phi_w,t G_t'`,
    /// `Phi_w,t+1 = Phi_w,t A^ + Phi_v,t C^`.
    fn forward(&self, gains: &[Mat<f64>]) -> LqSolution {
        let (n, m) = (self.n(), self.m());
        let mut phi_w = Vec::with_capacity(self.horizon);
        let mut phi_v = Vec::with_capacity(self.horizon);
        let mut norm2 = 0.0;
        let mut w = Mat::<f64>::identity(n, n);
        for g in gains {
            let mut v = Mat::<f64>::zeros(n, m);
            matmul(&mut v, Accum::Replace, &w, g.transpose(), 1.0, Par::Seq);
            norm2 += w.squared_norm_l2() + v.squared_norm_l2();
            let mut next = Mat::<f64>::zeros(n, n);
            matmul(&mut next, Accum::Replace, &w, self.a, 1.0, Par::Seq);
            matmul(&mut next, Accum::Add, &v, self.c, 1.0, Par::Seq);
            phi_w.push(std::mem::replace(&mut w, next));
            phi_v.push(v);
        }
        LqSolution { responses: FirResponses { phi_w, phi_v }, norm2 }
    }
}

/// Splits the constraint `H (F x + B u) = 0` (H: r x n, orthonormal rows) into the part the
/// input meets, `u = L x + V2 z` with `z` free, and the state constraint `H_t x = 0` left
/// for the previous stage (orthonormal rows; numerically dependent rows dropped).
fn split_constraint(
    h: MatRef<'_, f64>,
    f: MatRef<'_, f64>,
    b: MatRef<'_, f64>,
    tol_d: f64,
    tol_e: f64,
) -> Result<(Mat<f64>, Mat<f64>, Mat<f64>)> {
    let (r, n, m) = (h.nrows(), f.ncols(), b.ncols());
    let d = h * b; // r x m
    let e = h * f; // r x n
    let svd = d.svd().map_err(|_| Error::Decomposition { what: "SVD of the SLS terminal constraint map".into() })?;
    let (u, v, sv) = (svd.U(), svd.V(), svd.S().column_vector());
    let rank = (0..sv.nrows()).filter(|&p| sv[p] > tol_d).count();
    // L = -V1 diag(s1)^{-1} U1' E.
    let mut coef = u.subcols(0, rank).transpose() * &e; // rank x n
    for p in 0..rank {
        let inv = 1.0 / sv[p];
        for j in 0..n {
            coef[(p, j)] *= -inv;
        }
    }
    let l = v.subcols(0, rank) * &coef;
    let v2 = v.subcols(rank, m - rank).to_owned();
    let rest = u.subcols(rank, r - rank).transpose() * &e; // (r - rank) x n
    let h_next = if rest.nrows() == 0 {
        Mat::zeros(0, n)
    } else {
        let svd = rest.thin_svd().map_err(|_| Error::Decomposition { what: "SVD of the SLS state constraint".into() })?;
        let sv = svd.S().column_vector();
        let keep = (0..sv.nrows()).filter(|&p| sv[p] > tol_e).count();
        svd.V().subcols(0, keep).transpose().to_owned()
    };
    Ok((l, v2, h_next))
}
