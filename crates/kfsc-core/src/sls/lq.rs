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
//! `P` is carried as its factor `R` (`P = R' R`) in the Joseph form, every Gram matrix from
//! an orthogonal triangularisation or a Cholesky factor (`sls/factor.rs`, [`Problem::backward`]),
//! so that it stays positive semidefinite in floating point however the outputs are scaled.
//!
//! Every quantity is a cost-to-go or a gain of a bounded optimal trajectory, never a power
//! of `A^`, so the numbers stay bounded however unstable `A^` is; cost `O(T (n^3 + n^2 m))`,
//! memory `O(T n m)` for the gains.

use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::cholesky::llt::factor::{cholesky_in_place, cholesky_in_place_scratch};
use faer::linalg::matmul::matmul;
use faer::{Accum, Mat, MatRef, Par};

use crate::error::{Error, Result};

use super::{factor, FirResponses};

/// Singular values below this fraction of `||B D||_F` (for `H B D`, `D` equilibrating the
/// columns of `B = C^'`, [`split_constraint`]) or of `||A^||_F` (for the constraint rows
/// `H F`) are zero: the neglected part of a constraint is at most this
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
    /// The cost-to-go's factor `R` (n x n), `P = R' R`.
    r: Mat<f64>,
    /// `P B = R' X` (n x m).
    pb: Mat<f64>,
    /// `X = R B` (n x m).
    x: Mat<f64>,
    /// `J_xz = S + F' P B` (n x m).
    jxz: Mat<f64>,
    /// `gz = (I + X' X)^{-1} J_xz'` (m x n); the gain is `u = -gz x`.
    gz: Mat<f64>,
    /// `F + B G` (n x n).
    closed: Mat<f64>,
    /// `[I; X]` ((m + n) x m), triangularised to the factor of `I + B' P B`.
    hessian: Mat<f64>,
    hessian_qr: factor::Triangularizer,
    /// The Joseph form's factor `[R (F + B G); sqrt(wo) (K^' + G); sqrt(wn) I; sqrt(1 - wo) G]`
    /// ((2 n + 2 m) x n), triangularised to the next `R`.
    joseph: Mat<f64>,
    joseph_qr: factor::Triangularizer,
    /// `M' M` of the Joseph stack (n x n), factored in place.
    gram: Mat<f64>,
    chol_stack: MemBuffer,
    w: Mat<f64>,
    w_next: Mat<f64>,
    v: Mat<f64>,
}

impl Workspace {
    pub fn new(n: usize, m: usize, horizon: usize) -> Self {
        Self {
            gains: vec![Mat::zeros(m, n); horizon],
            r: Mat::zeros(n, n),
            pb: Mat::zeros(n, m),
            x: Mat::zeros(n, m),
            jxz: Mat::zeros(n, m),
            gz: Mat::zeros(m, n),
            closed: Mat::zeros(n, n),
            hessian: Mat::zeros(m + n, m),
            hessian_qr: factor::Triangularizer::new(m + n, m),
            joseph: Mat::zeros(2 * n + 2 * m, n),
            joseph_qr: factor::Triangularizer::new(2 * n + 2 * m, n),
            gram: Mat::zeros(n, n),
            chol_stack: MemBuffer::new(cholesky_in_place_scratch::<f64>(n, Par::Seq, Default::default())),
            w: Mat::zeros(n, n),
            w_next: Mat::zeros(n, n),
            v: Mat::zeros(n, m),
        }
    }
}

/// The stage cost of problem (7)'s Lagrangian at weights `(wo, wn)`:
/// `wo ||K^' x + u||^2 + wn ||x||^2 + (1 - wo) ||u||^2` (without `K^`: `wn ||x||^2 + ||u||^2`),
/// i.e. `[x; u]' [[Q, S], [S', I]] [x; u]` with `Q = wo K^ K^' + wn I`, `S = wo K^`.
struct Stage<'a> {
    /// `K^'` (m x n) when the objective is on.
    kt: Option<MatRef<'a, f64>>,
    /// `S = wo K^` (n x m).
    s: Mat<f64>,
    wo: f64,
    wn: f64,
    /// The weight of `||u||^2` left after the objective's: `1 - wo` (1 without `K^`).
    u_weight: f64,
}

impl Stage<'_> {
    /// Writes into `rows` (`(n + m + n + m) x n`, below `top` rows already holding `R (F + B G)`)
    /// the factor rows of the stage cost of the gain `G`: `sqrt(wo) (K^' + G)`, `sqrt(wn) I`,
    /// `sqrt(1 - wo) G`.
    fn factor_rows(&self, mut rows: faer::MatMut<'_, f64>, g: MatRef<'_, f64>, n: usize) {
        let m = g.nrows();
        let (so, sn, su) = (self.wo.sqrt(), self.wn.sqrt(), self.u_weight.sqrt());
        for j in 0..n {
            for i in 0..m {
                let kg = self.kt.map_or(0.0, |kt| kt[(i, j)] + g[(i, j)]);
                rows[(n + i, j)] = so * kg;
                rows[(2 * n + m + i, j)] = su * g[(i, j)];
            }
            for i in 0..n {
                rows[(n + m + i, j)] = if i == j { sn } else { 0.0 };
            }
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
    ///
    /// The cost-to-go is carried as its factor `R` (`P = R' R`), in the Joseph form: each
    /// stage's `P` is the cost of the gain it chose, `(F + B G)' P (F + B G)` plus the stage
    /// cost of `G`, a Gram matrix factored from its stack of factor rows ([`Self::joseph_step`]),
    /// and the stage Hessian `I + B' P B` is factored from `[I; R B]` by Householder
    /// reflections (`sls/factor.rs`). In exact
    /// arithmetic this is the Riccati recursion `Q + F'PF - (S + F'PB)(I + B'PB)^{-1}(S +
    /// F'PB)'`; in floating point it stays positive definite where the difference form
    /// cancels: with outputs whose units are 1e8-1e12 apart (columns of `B = C^'` of very
    /// different sizes) the difference form's `P` lost definiteness and the recursion failed.
    fn backward(&self, wo: f64, wn: f64, ws: &mut Workspace) -> Result<()> {
        debug_assert!((0.0..=1.0).contains(&wo), "objective weight {wo} outside [0, 1]");
        let (n, m, horizon) = (self.n(), self.m(), self.horizon);
        let f = self.a.transpose();
        let b = self.c.transpose();
        let kt = self.k.filter(|_| wo > 0.0).map(|k| k.transpose());
        let stage = Stage {
            kt,
            s: kt.map_or_else(|| Mat::zeros(n, m), |kt| kt.transpose() * faer::Scale(wo)),
            wo,
            wn,
            u_weight: if kt.is_some() { 1.0 - wo } else { 1.0 },
        };
        let tol_e = RANK_TOL * self.a.norm_l2();

        ws.r.fill(0.0);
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
            let (l, v2, h_next) = split_constraint(h.as_ref(), f, b, RANK_TOL, tol_e)?;
            let free = v2.ncols();
            let mut g = l;
            if free > 0 {
                // z minimises (S + L')V2 and the cost-to-go along B V2: with X = R B V2,
                // J_xz = (S + L') V2 + F_L' R' X, J_zz = I + X' X, z = -J_zz^{-1} J_xz' x.
                let fl = f + b * &g;
                let x = &ws.r * (b * &v2);
                let jxz = (&stage.s + g.transpose()) * &v2 + fl.transpose() * (ws.r.transpose() * &x);
                let (mut hess, mut gz) = (Mat::<f64>::zeros(free + n, free), Mat::<f64>::zeros(free, n));
                let mut qr = factor::Triangularizer::new(free + n, free);
                stage_gain(x.as_ref(), jxz.as_ref(), &mut hess, &mut qr, &mut gz);
                g -= &v2 * &gz;
            }
            ws.gains[t].copy_from(&g);
            self.joseph_step(&stage, t, ws)?;
            h = h_next;
        }
        // Left over: H x_1 = 0 for x_1 = e_i, every i, i.e. H = 0; H has orthonormal rows.
        if h.nrows() > 0 {
            return Err(Error::HorizonTooShort { horizon });
        }
        // Unconstrained stages: u = -gz x, gz = (I + X'X)^{-1} J_xz', X = R B, J_xz = S + F' R' X
        // (the cross term does not cancel; the Hessian I + B'PB, which did, is factored from
        // [I; X]).
        while t > 0 {
            t -= 1;
            {
                let Workspace { gains, r, pb, x, jxz, gz, hessian, hessian_qr, .. } = &mut *ws;
                matmul(x.as_mut(), Accum::Replace, r.as_ref(), b, 1.0, Par::Seq);
                matmul(pb.as_mut(), Accum::Replace, r.transpose(), x.as_ref(), 1.0, Par::Seq);
                jxz.copy_from(&stage.s);
                matmul(jxz.as_mut(), Accum::Add, f.transpose(), pb.as_ref(), 1.0, Par::Seq);
                stage_gain(x.as_ref(), jxz.as_ref(), hessian, hessian_qr, gz);
                let g = &mut gains[t];
                g.copy_from(&*gz);
                *g *= faer::Scale(-1.0);
            }
            self.joseph_step(&stage, t, ws)?;
        }
        Ok(())
    }

    /// `R <-` the factor of `(F + B G)' R' R (F + B G)` plus the stage cost of `G = G_t`.
    fn joseph_step(&self, stage: &Stage<'_>, t: usize, ws: &mut Workspace) -> Result<()> {
        let n = self.n();
        let Workspace { gains, r, closed, joseph, joseph_qr, gram, chol_stack, .. } = ws;
        let g = gains[t].as_ref();
        // closed = F + B G = A^' + C^' G.
        closed.copy_from(self.a.transpose());
        matmul(closed.as_mut(), Accum::Add, self.c.transpose(), g, 1.0, Par::Seq);
        matmul(joseph.as_mut().subrows_mut(0, n), Accum::Replace, r.as_ref(), closed.as_ref(), 1.0, Par::Seq);
        stage.factor_rows(joseph.as_mut(), g, n);
        if n < factor::BLOCKED_FROM {
            // Small: the stack's QR by the plain loop.
            joseph_qr.run(joseph);
            r.copy_from(joseph.as_ref().subrows(0, n));
        } else {
            // Large: the stack's Gram matrix P = M' M by blocks (positive semidefinite to
            // rounding, no cancellation; the identity block adds wn I without a product), and
            // R from its Cholesky factor: products and n^3 / 3 flops, where the stack's QR
            // costs 2 n^2 (rows - n / 3) at a lower rate. Where P is too near singular for
            // Cholesky (the norm weight off), the QR of the stack.
            let m = self.m();
            let top = joseph.as_ref().subrows(0, n);
            let (kg, gg) = (joseph.as_ref().subrows(n, m), joseph.as_ref().subrows(2 * n + m, m));
            matmul(gram.as_mut(), Accum::Replace, top.transpose(), top, 1.0, Par::Seq);
            matmul(gram.as_mut(), Accum::Add, kg.transpose(), kg, 1.0, Par::Seq);
            matmul(gram.as_mut(), Accum::Add, gg.transpose(), gg, 1.0, Par::Seq);
            for i in 0..n {
                gram[(i, i)] += stage.wn;
            }
            let factored = cholesky_in_place(
                gram.as_mut(),
                Default::default(),
                Par::Seq,
                MemStack::new(chol_stack),
                Default::default(),
            )
            .is_ok();
            if factored {
                // gram's lower triangle holds L (P = L L'); R = L'.
                for j in 0..n {
                    for i in 0..n {
                        r[(i, j)] = if i <= j { gram[(j, i)] } else { 0.0 };
                    }
                }
            } else {
                joseph_qr.run(joseph);
                r.copy_from(joseph.as_ref().subrows(0, n));
            }
        }
        check_finite_cost(t, r)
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

/// `gz = (I + X' X)^{-1} J_xz'` (`k x n`, `X` `n x k`, `J_xz` `n x k`) from the factor of
/// `[I; X]` (`hess`, `(k + n) x k`, triangularised in place by `qr`): the stage Hessian
/// without forming `X' X`.
fn stage_gain(
    x: MatRef<'_, f64>,
    jxz: MatRef<'_, f64>,
    hess: &mut Mat<f64>,
    qr: &mut factor::Triangularizer,
    gz: &mut Mat<f64>,
) {
    let k = x.ncols();
    hess.fill(0.0);
    for i in 0..k {
        hess[(i, i)] = 1.0;
    }
    hess.subrows_mut(k, x.nrows()).copy_from(x);
    qr.run(hess);
    gz.copy_from(jxz.transpose());
    factor::solve_gram(hess.as_ref(), gz.as_mut());
}

/// Errors unless the cost-to-go's factor is finite.
fn check_finite_cost(t: usize, r: &Mat<f64>) -> Result<()> {
    if r.is_all_finite() {
        return Ok(());
    }
    Err(Error::Verification {
        what: "problem (7)".into(),
        detail: format!("the Riccati recursion produced a non-finite cost-to-go at tap {}", t + 1),
    })
}

/// Splits the constraint `H (F x + B u) = 0` (H: r x n, orthonormal rows) into the part the
/// input meets, `u = L x + V2 z` with `z` free (`V2` orthonormal), and the state constraint
/// `H_t x = 0` left for the previous stage (orthonormal rows; numerically dependent rows
/// dropped).
///
/// The rank of `H B` is decided with the input channels equilibrated: `B`'s columns (the rows
/// of `C^`, one per output) are scaled by powers of two to unit root mean square, `u = D u~`,
/// and the singular values of `H B D` are cut at `rank_tol ||B D||_F`. Then an output in
/// units far smaller than another's (a column of `B` 1e10 times the other's) is not taken for
/// a rounding-level direction; with equal units `D` is a common power of two and the cut is
/// the unscaled one.
fn split_constraint(
    h: MatRef<'_, f64>,
    f: MatRef<'_, f64>,
    b: MatRef<'_, f64>,
    rank_tol: f64,
    tol_e: f64,
) -> Result<(Mat<f64>, Mat<f64>, Mat<f64>)> {
    let (r, n, m) = (h.nrows(), f.ncols(), b.ncols());
    let scales: Vec<f64> =
        (0..m).map(|j| crate::linalg::unit_scale(b.col(j).squared_norm_l2() / n as f64).unwrap_or(1.0)).collect();
    let bd = Mat::from_fn(n, m, |i, j| b[(i, j)] * scales[j]);
    let tol_d = rank_tol * bd.norm_l2();
    let d = h * &bd; // r x m
    let e = h * f; // r x n
    let svd = d.svd().map_err(|_| Error::Decomposition { what: "SVD of the SLS terminal constraint map".into() })?;
    let (u, v, sv) = (svd.U(), svd.V(), svd.S().column_vector());
    let rank = (0..sv.nrows()).filter(|&p| sv[p] > tol_d).count();
    // u~ = L~ x with L~ = -V1 diag(s1)^{-1} U1' E, and u = D u~.
    let mut coef = u.subcols(0, rank).transpose() * &e; // rank x n
    for p in 0..rank {
        let inv = 1.0 / sv[p];
        for j in 0..n {
            coef[(p, j)] *= -inv;
        }
    }
    let mut l = v.subcols(0, rank) * &coef;
    for i in 0..m {
        for j in 0..n {
            l[(i, j)] *= scales[i];
        }
    }
    // The free inputs u = D V2~ z~: an orthonormal basis of their span.
    let v2 = if rank == m {
        Mat::zeros(m, 0)
    } else {
        let dv2 = Mat::from_fn(m, m - rank, |i, j| scales[i] * v[(i, rank + j)]);
        let svd = dv2.thin_svd().map_err(|_| Error::Decomposition { what: "SVD of the SLS free inputs".into() })?;
        svd.U().to_owned()
    };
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

#[cfg(test)]
#[path = "lq_tests.rs"]
mod tests;
