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

use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::cholesky::llt::factor::{cholesky_in_place, cholesky_in_place_scratch};
use faer::linalg::cholesky::llt::solve::solve_in_place as llt_solve_in_place;
use faer::linalg::matmul::matmul;
use faer::linalg::solvers::Solve;
use faer::{Accum, Mat, MatRef, Par, Side};

use crate::error::{Error, Result};
use crate::linalg::symmetrize;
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

/// Work space of the recursion, allocated once per solve and reused by every multiplier.
pub(super) struct Workspace {
    /// `G_t` (m x n), t = 1..T.
    gains: Vec<Mat<f64>>,
    p: Mat<f64>,
    next_p: Mat<f64>,
    pf: Mat<f64>,
    pb: Mat<f64>,
    jxz: Mat<f64>,
    jzz: Mat<f64>,
    gz: Mat<f64>,
    w: Mat<f64>,
    w_next: Mat<f64>,
    v: Mat<f64>,
    stack: MemBuffer,
}

impl Workspace {
    pub fn new(n: usize, m: usize, horizon: usize) -> Self {
        Self {
            gains: vec![Mat::zeros(m, n); horizon],
            p: Mat::zeros(n, n),
            next_p: Mat::zeros(n, n),
            pf: Mat::zeros(n, n),
            pb: Mat::zeros(n, m),
            jxz: Mat::zeros(n, m),
            jzz: Mat::zeros(m, m),
            gz: Mat::zeros(m, n),
            w: Mat::zeros(n, n),
            w_next: Mat::zeros(n, n),
            v: Mat::zeros(n, m),
            stack: MemBuffer::new(cholesky_in_place_scratch::<f64>(m, Par::Seq, Default::default())),
        }
    }
}

impl Problem<'_> {
    fn n(&self) -> usize {
        self.a.nrows()
    }

    fn m(&self) -> usize {
        self.c.nrows()
    }

    /// Minimises `a ||Phi_w K^ + Phi_v||^2 + b ||[Phi_w Phi_v]||^2` over the FIR equalities,
    /// `(a, b) = (objective_weight, norm_weight)`, `a + b = 1`, and returns the minimiser.
    pub fn solve(&self, objective_weight: f64, norm_weight: f64) -> Result<FirResponses> {
        let mut ws = Workspace::new(self.n(), self.m(), self.horizon);
        self.backward(objective_weight, norm_weight, &mut ws)?;
        Ok(self.responses(&ws))
    }

    /// As [`Problem::solve`], but returns only the squared response norm of the minimiser
    /// (the gains stay in `ws` for [`Problem::responses`]); nothing is allocated in the loops.
    pub fn norm2(&self, objective_weight: f64, norm_weight: f64, ws: &mut Workspace) -> Result<f64> {
        self.backward(objective_weight, norm_weight, ws)?;
        Ok(self.forward_norm2(ws))
    }

    /// Leaves the gains `G_t` (m x n), `u_t = G_t x_t`, in `ws.gains` (index 0 is t = 1).
    fn backward(&self, wo: f64, wn: f64, ws: &mut Workspace) -> Result<()> {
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

        ws.p.fill(0.0);
        let mut h = Mat::<f64>::identity(n, n);
        let mut t = horizon;
        // Constrained stages (at most n for an observable pair): u = L x + V2 z meets this
        // stage's share of the constraint H x_{t+1} = 0.
        while t > 0 && h.nrows() > 0 {
            t -= 1;
            if horizon - t > n {
                // For an observable pair the constraint is absorbed within n stages (the
                // observability index is at most n); one that outlives them belongs to an
                // unobservable mode that is not nilpotent, and no horizon suffices. (Carried
                // on, rounding in its direction grows like the unstable modes of A^ until the
                // rank test mistakes it for a real, tiny input direction.)
                return Err(Error::HorizonTooShort { horizon });
            }
            let (l, v2, h_next) = split_constraint(h.as_ref(), f, b, tol_d, tol_e)?;
            // F_L = F + B L; J_xx = Q + S L + L' S' + L' L + F_L' P F_L.
            let fl = f + b * &l;
            let pfl = &ws.p * &fl;
            let mut jxx = &q + &s * &l + l.transpose() * s.transpose() + l.transpose() * &l + fl.transpose() * &pfl;
            let free = v2.ncols();
            let mut g = l;
            if free > 0 {
                // J_xz = (S + L') V2 + F_L' P B V2, J_zz = I + (B V2)' P (B V2).
                let bv2 = b * &v2;
                let pbv2 = &ws.p * &bv2;
                let jxz = (&s + g.transpose()) * &v2 + fl.transpose() * &pbv2;
                let jzz = Mat::<f64>::identity(free, free) + bv2.transpose() * &pbv2;
                let llt = symmetrize(jzz.as_ref()).llt(Side::Lower).map_err(|_| not_positive(t, &ws.p))?;
                let gz = llt.solve(jxz.transpose()); // free x n
                jxx -= &jxz * &gz;
                g -= &v2 * &gz;
            }
            symmetrize_in_place(&mut jxx);
            ws.p = jxx;
            ws.gains[t] = g;
            h = h_next;
            check_finite_cost(t, &ws.p)?;
        }
        // Left over: H x_1 = 0 for x_1 = e_i, every i, i.e. H = 0; H has orthonormal rows.
        if h.nrows() > 0 {
            return Err(Error::HorizonTooShort { horizon });
        }
        // Unconstrained stages: P <- Q + F'PF - (S + F'PB)(I + B'PB)^{-1}(S + F'PB)'.
        while t > 0 {
            t -= 1;
            let Workspace { gains, p, next_p, pf, pb, jxz, jzz, gz, stack, .. } = ws;
            matmul(pf.as_mut(), Accum::Replace, p.as_ref(), f, 1.0, Par::Seq);
            matmul(pb.as_mut(), Accum::Replace, p.as_ref(), b, 1.0, Par::Seq);
            next_p.copy_from(&q);
            matmul(next_p.as_mut(), Accum::Add, f.transpose(), pf.as_ref(), 1.0, Par::Seq);
            jxz.copy_from(&s);
            matmul(jxz.as_mut(), Accum::Add, f.transpose(), pb.as_ref(), 1.0, Par::Seq);
            jzz.fill(0.0);
            for j in 0..m {
                jzz[(j, j)] = 1.0;
            }
            matmul(jzz.as_mut(), Accum::Add, b.transpose(), pb.as_ref(), 1.0, Par::Seq);
            symmetrize_in_place(jzz);
            cholesky_in_place(jzz.as_mut(), Default::default(), Par::Seq, MemStack::new(stack), Default::default())
                .map_err(|_| not_positive(t, p))?;
            // gz = J_zz^{-1} J_xz' (m x n); the gain is u = -gz x.
            gz.copy_from(jxz.transpose());
            llt_solve_in_place(jzz.as_ref(), gz.as_mut(), Par::Seq, MemStack::new(stack));
            matmul(next_p.as_mut(), Accum::Add, jxz.as_ref(), gz.as_ref(), -1.0, Par::Seq);
            symmetrize_in_place(next_p);
            std::mem::swap(p, next_p);
            let g = &mut gains[t];
            g.copy_from(&*gz);
            *g *= faer::Scale(-1.0);
            check_finite_cost(t, p)?;
        }
        Ok(())
    }

    /// The responses of the gains in `ws`: `Phi_w,1 = I`, `Phi_v,t = Phi_w,t G_t'`,
    /// `Phi_w,t+1 = Phi_w,t A^ + Phi_v,t C^`.
    pub fn responses(&self, ws: &Workspace) -> FirResponses {
        let n = self.n();
        let mut phi_w: Vec<Mat<f64>> = Vec::with_capacity(self.horizon);
        let mut phi_v: Vec<Mat<f64>> = Vec::with_capacity(self.horizon);
        let mut w = Mat::<f64>::identity(n, n);
        for g in &ws.gains {
            let mut v = &w * g.transpose();
            let mut next = &w * self.a + &v * self.c;
            flush_tiny(&mut v);
            flush_tiny(&mut next);
            phi_w.push(std::mem::replace(&mut w, next));
            phi_v.push(v);
        }
        FirResponses { phi_w, phi_v }
    }

    /// `||[Phi_w Phi_v]||_H2^2` of the gains in `ws`, in its buffers.
    fn forward_norm2(&self, ws: &mut Workspace) -> f64 {
        let Workspace { gains, w, w_next, v, .. } = ws;
        let mut norm2 = 0.0;
        w.fill(0.0);
        for i in 0..w.nrows() {
            w[(i, i)] = 1.0;
        }
        for g in gains.iter() {
            matmul(v.as_mut(), Accum::Replace, w.as_ref(), g.transpose(), 1.0, Par::Seq);
            norm2 += w.squared_norm_l2() + v.squared_norm_l2();
            matmul(w_next.as_mut(), Accum::Replace, w.as_ref(), self.a, 1.0, Par::Seq);
            matmul(w_next.as_mut(), Accum::Add, v.as_ref(), self.c, 1.0, Par::Seq);
            flush_tiny(w_next);
            std::mem::swap(w, w_next);
        }
        norm2
    }
}

/// Entries below this are set to zero in the responses, whose norm is at least
/// `||Phi_w,1||_F = sqrt(n) >= 1`.
const FLUSH: f64 = 1e-200;

/// Zeroes the entries below [`FLUSH`]: with a stable closed loop the responses decay
/// geometrically, and on long horizons they would reach the subnormal range, where every
/// floating-point operation is many times slower. What is removed is below `1e-200` of the
/// responses' size.
fn flush_tiny(m: &mut Mat<f64>) {
    for j in 0..m.ncols() {
        for x in m.col_mut(j).iter_mut() {
            if x.abs() < FLUSH {
                *x = 0.0;
            }
        }
    }
}

/// J_zz >= I in exact arithmetic; a failed factorisation is a cost-to-go destroyed by rounding.
fn not_positive(t: usize, p: &Mat<f64>) -> Error {
    Error::Verification {
        what: "problem (7)".into(),
        detail: format!(
            "the stage Hessian I + B' P B of the Riccati recursion is not positive definite at tap {} (||P||_F = {:e})",
            t + 1,
            p.norm_l2()
        ),
    }
}

fn check_finite_cost(t: usize, p: &Mat<f64>) -> Result<()> {
    if p.is_all_finite() {
        return Ok(());
    }
    Err(Error::Verification {
        what: "problem (7)".into(),
        detail: format!("the Riccati recursion produced a non-finite cost-to-go at tap {}", t + 1),
    })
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
        let svd =
            rest.thin_svd().map_err(|_| Error::Decomposition { what: "SVD of the SLS state constraint".into() })?;
        let sv = svd.S().column_vector();
        let keep = (0..sv.nrows()).filter(|&p| sv[p] > tol_e).count();
        svd.V().subcols(0, keep).transpose().to_owned()
    };
    Ok((l, v2, h_next))
}
