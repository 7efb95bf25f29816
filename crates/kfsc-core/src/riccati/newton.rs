//! Evaluation of the Riccati residual at a candidate `P`, and Newton's method (Hewer's
//! iteration in defect-correction form) that refines a candidate from any of the solution
//! routes before it is verified.

use faer::linalg::matmul::matmul;
use faer::linalg::solvers::Solve;
use faer::{Accum, Mat, MatRef, Par};

use super::Problem;
use crate::lyapunov::{symmetrize_in_place, Doubling};

/// Relative residual, in units of `n` times the unit round-off, from which Newton
/// refinement is not attempted: evaluating the residual itself rounds at about that level,
/// so a step cannot improve it and would only cost a Lyapunov solve.
const NEWTON_TARGET: f64 = 16.0;

/// Newton converges quadratically from a stabilizing gain; more steps than this only
/// happen from a poor start, where the refinement is not what makes the result.
const MAX_NEWTON_STEPS: usize = 8;

/// Buffers of one residual evaluation, reused by every Newton step.
pub(super) struct Workspace {
    /// `P C'` (`n x m`).
    pc: Mat<f64>,
    /// `A P C' + S` (`n x m`).
    cross: Mat<f64>,
    /// `C P C' + R` (`m x m`).
    pub sigma: Mat<f64>,
    /// `L = (A P C' + S)(C P C' + R)^{-1}` (`n x m`).
    pub gain: Mat<f64>,
    /// `A P` (`n x n`).
    ap: Mat<f64>,
    /// The residual `A P A' + Q - L (A P C' + S)' - P` (`n x n`).
    pub res: Mat<f64>,
    /// The closed loop `A - L C` (`n x n`).
    pub closed_loop: Mat<f64>,
}

impl Workspace {
    pub fn new(n: usize, m: usize) -> Self {
        Workspace {
            pc: Mat::zeros(n, m),
            cross: Mat::zeros(n, m),
            sigma: Mat::zeros(m, m),
            gain: Mat::zeros(n, m),
            ap: Mat::zeros(n, n),
            res: Mat::zeros(n, n),
            closed_loop: Mat::zeros(n, n),
        }
    }

    /// Fills the buffers for `P` and returns the relative residual
    /// `||res||_F / max(1, ||P||_F)`, infinite when it cannot be formed.
    pub fn evaluate(&mut self, pr: &Problem<'_>, p: MatRef<'_, f64>) -> f64 {
        matmul(&mut self.pc, Accum::Replace, p, pr.c.transpose(), 1.0, Par::Seq);
        self.cross.copy_from(pr.s);
        matmul(&mut self.cross, Accum::Add, pr.a, &self.pc, 1.0, Par::Seq);
        self.sigma.copy_from(pr.r);
        matmul(&mut self.sigma, Accum::Add, pr.c, &self.pc, 1.0, Par::Seq);
        symmetrize_in_place(&mut self.sigma);
        // Sigma is symmetric, so L' = Sigma^{-1} (A P C' + S)'.
        let gain_t = self.sigma.partial_piv_lu().solve(self.cross.transpose());
        self.gain.copy_from(gain_t.transpose());
        matmul(&mut self.ap, Accum::Replace, pr.a, p, 1.0, Par::Seq);
        self.res.copy_from(pr.q);
        matmul(&mut self.res, Accum::Add, &self.ap, pr.a.transpose(), 1.0, Par::Seq);
        matmul(&mut self.res, Accum::Add, &self.gain, self.cross.transpose(), -1.0, Par::Seq);
        self.res -= p;
        symmetrize_in_place(&mut self.res);
        self.closed_loop.copy_from(pr.a);
        matmul(&mut self.closed_loop, Accum::Add, &self.gain, pr.c, -1.0, Par::Seq);
        let relative = self.res.norm_l2() / p.norm_l2().max(1.0);
        if relative.is_finite() {
            relative
        } else {
            f64::INFINITY
        }
    }
}

/// Newton's method for (4) from `p0`, in defect-correction form: with the residual
/// `res(P)` and closed loop `A - L(P) C` of the current iterate, the step `X` solves the
/// Lyapunov equation `X = (A - L C) X (A - L C)' + res(P)` and `P <- P + X`. This is
/// Hewer's iteration (`P+ = (A - L C) P+ (A - L C)' + [I, -L] [[Q, S], [S', R]] [I, -L]'`)
/// written for the correction, which keeps the small update accurate when `P` is large.
///
/// Stops at the rounding level, when neither the residual nor the step shrinks any more,
/// after [`MAX_NEWTON_STEPS`], or when the Lyapunov solve fails (closed loop not stable).
/// Returns the iterate of least residual and that residual, with `ws` evaluated at it.
pub(super) fn polish(
    pr: &Problem<'_>,
    ws: &mut Workspace,
    doubling: &mut Option<Doubling>,
    p0: Mat<f64>,
) -> (Mat<f64>, f64) {
    let target = NEWTON_TARGET * p0.nrows() as f64 * f64::EPSILON;
    let mut residual = ws.evaluate(pr, p0.as_ref());
    let mut best = p0.clone();
    let mut best_residual = residual;
    let mut current = p0;
    // Whether `ws` holds the evaluation of `best` (it holds the one of `current`).
    let mut at_best = true;
    let mut last_step = f64::INFINITY;
    for _ in 0..MAX_NEWTON_STEPS {
        if residual <= target {
            break;
        }
        // The Lyapunov buffers are only allocated when a step is taken.
        let n = ws.res.nrows();
        let doubling = doubling.get_or_insert_with(|| Doubling::new(n));
        if doubling.solve(ws.closed_loop.as_ref(), ws.res.as_ref()).is_err() {
            break;
        }
        let step = doubling.x.norm_l2();
        current += &doubling.x;
        let previous = residual;
        residual = ws.evaluate(pr, current.as_ref());
        at_best = residual < best_residual;
        if at_best {
            best.copy_from(&current);
            best_residual = residual;
        }
        // From a distant stabilizing gain Newton converges although its residual may grow
        // for a step; its steps shrink. When neither shrinks, rounding has taken over.
        if !(residual < previous || step < last_step) {
            break;
        }
        last_step = step;
    }
    if !at_best {
        ws.evaluate(pr, best.as_ref());
    }
    (best, best_residual)
}
