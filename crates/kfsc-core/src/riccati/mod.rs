//! The stabilizing solution of the filtering discrete algebraic Riccati equation (DARE)
//! with cross term, equation (4) of "Sample Complexity of Kalman Filtering for Unknown
//! Systems" in its general noise-form version (method.md sections 1 and 3):
//!
//! ```text
//! P = A P A' + Q - (A P C' + S)(C P C' + R)^{-1}(C P A' + S'),
//! L = (A P C' + S)(C P C' + R)^{-1},        rho(A - L C) < 1.
//! ```
//!
//! `A` is `n x n`, `C` `m x n`, `[[Q, S], [S', R]]` the joint covariance of the process and
//! measurement noise (`R` positive definite; `Q` may be singular). On the paper's
//! certainty-equivalent path `Q = K R K'` and `S = K R`, so that `Q - S R^{-1} S' = 0`
//! exactly while `A - K C` may be unstable.
//!
//! Method. Removing the cross term with `Abar = A - S R^{-1} C`,
//! `Qbar = Q - S R^{-1} S'` and `G = C' R^{-1} C` gives the equivalent equation
//! `P = Abar P (I + G P)^{-1} Abar' + Qbar` (`reduced`), whose solutions are the
//! `n`-dimensional deflating subspaces `span [U1; U2]` of the symplectic pencil `lambda N - M`,
//!
//! ```text
//! M = [[Abar', 0], [-Qbar, I]],    N = [[I, G], [0, Abar]],    M [U1; U2] = N [U1; U2] Lambda,
//! ```
//!
//! through `P = U2 U1^{-1}`. Indeed the first block row gives
//! `U1 Lambda U1^{-1} = (I + G P)^{-1} Abar'`, the second `P - Qbar = Abar P U1 Lambda U1^{-1}`,
//! and `Lambda` is similar to `(A - L C)'`: the stabilizing solution is the subspace of the
//! `n` eigenvalues inside the unit circle. Its eigenvalues come in pairs
//! `(lambda, 1 / conj(lambda))`, so it exists only when none is on the circle (Lemma 5), and
//! with `Qbar = 0` they are those of `Abar` and their reciprocals. Unlike the structured
//! doubling algorithm, this does not break down when `Qbar = 0` and `Abar` is unstable.
//!
//! Routes, cheapest first; every candidate is refined by Newton's method (`newton`: Hewer's
//! iteration in defect-correction form, each step one discrete Lyapunov solve) and verified
//! (residual, positive semidefiniteness, closed-loop stability) before it is returned:
//!
//! 1. fast (`fast`): for `Qbar = 0` (to rounding: the certainty-equivalent path) `P` from the
//!    `n x n` eigendecomposition of `Abar`; otherwise the structured doubling algorithm,
//!    which converges quadratically whenever the noise reaches every unstable mode. A fast
//!    result is accepted only with a closed loop clear of the unit circle by `1e-8`.
//! 2. ordered Schur (`ordered`, over the QZ reordering of `schur`): for `Qbar = 0`, the
//!    unstable invariant subspace of `Abar` from its ordered Schur form, with a triangular
//!    Stein equation for `P^{-1}` on it; then, for any `Qbar`, the stable deflating subspace
//!    of the `2n x 2n` pencil from its ordered QZ decomposition. Orthonormal bases, so a
//!    defective (Jordan) closed loop does not cost the basis its accuracy, as it does the
//!    eigenvectors of route 1 (issue 12: `A - K C` a 3 x 3 Jordan block at `1 + 1e-6`).
//!    The `n x n` form comes first for `Qbar = 0` because the pencil's two eigenvalue
//!    clusters `lambda` and `1 / lambda` merge when `|lambda|` is near 1: a Jordan block of
//!    size `k` at `1 + delta` becomes one of size `2k` in the pencil, whose eigenvalues
//!    rounding moves by `eps^(1/2k)`, far more than `delta`; `Abar`'s own move by
//!    `eps^(1/k)`.
//!
//! The unit circle (method.md section 3). A pencil eigenvalue with `| |lambda| - 1 | <= 1e-8`
//! means no stabilizing solution ([`Error::NoStabilizingSolution`]). With `Qbar = 0` the
//! rule is one-sided on the eigenvalues of `Abar = A - K C`: `|lambda| < 1` is a stable mode
//! the filter keeps (the solution vanishes on it), `1 <= |lambda| <= 1 + 1e-8` is the error,
//! so a stable `A - K C` is always solved by `P = 0`, `L = K`.

mod fast;
mod newton;
mod ordered;
mod reduced;
mod schur;
#[cfg(test)]
mod tests;

use faer::{Mat, MatRef, Side};

use crate::error::{Error, Result};
use crate::linalg::{
    check_finite, check_positive_definite, check_shape, check_symmetric, eigenvalues, symmetric_eigenvalues, C64,
};
use newton::{polish, Workspace};
use reduced::Reduced;

/// Distance from the unit circle, `| |lambda| - 1 |`, within which a pencil eigenvalue
/// counts as on the circle (method.md section 3): the stable and unstable subspaces are
/// then not numerically separable and no stabilizing solution is reported.
const UNIT_CIRCLE_TOLERANCE: f64 = 1e-8;

/// Largest accepted relative residual `||res||_F / max(1, ||P||_F)` (method.md section 3).
const RESIDUAL_TOLERANCE: f64 = 1e-9;

/// Relative tolerance of the positive semidefiniteness check: the smallest eigenvalue of
/// `P` may be as low as `-1e-9 max(1, ||P||_F)`, rounding of a singular `P`.
const PSD_TOLERANCE: f64 = 1e-9;

/// `Qbar = Q - S R^{-1} S'` counts as zero, and the equation as the certainty-equivalent one
/// of method.md section 3, when `||Qbar||_F <= QBAR_NEGLIGIBLE ||Q||_F`: with `Q = K R K'`
/// and `S = K R` it is rounding, a few units of `eps ||Q||_F`. The routes that treat it
/// as zero are refined by Newton's method on the equation as given, so a small `Qbar` only
/// costs a step.
const QBAR_NEGLIGIBLE: f64 = 1e-12;

/// Smallest singular value of `[lambda I - A; C]`, relative to `max(1, ||[A; C]||_F)`, below
/// which the mode `lambda` counts as unobservable. Generous, because an eigenvalue in a
/// Jordan block is only accurate to about the square root of the unit round-off, and the
/// test only runs after the solver has already failed, to name the reason.
const PBH_TOLERANCE: f64 = 1e-6;

/// The stabilizing solution of the filtering Riccati equation (4),
/// `P = A P A' + Q - (A P C' + S)(C P C' + R)^{-1}(C P A' + S')`, with its gain and
/// closed loop.
#[derive(Debug, Clone, PartialEq)]
pub struct DareSolution {
    /// `P` (`n x n`, symmetric positive semidefinite): the stationary one-step prediction
    /// error covariance of the Kalman filter.
    pub p: Mat<f64>,
    /// The Kalman gain `L = (A P C' + S)(C P C' + R)^{-1}` (`n x m`).
    pub gain: Mat<f64>,
    /// The innovation covariance `C P C' + R` (`m x m`, symmetric positive definite).
    pub innovation_covariance: Mat<f64>,
    /// The eigenvalues of the closed loop `A - L C`, all inside the unit circle.
    pub closed_loop_eigenvalues: Vec<C64>,
    /// The relative residual `||res||_F / max(1, ||P||_F)` of (4), where
    /// `res = A P A' + Q - (A P C' + S)(C P C' + R)^{-1}(C P A' + S') - P`.
    pub residual: f64,
}

impl DareSolution {
    /// The spectral radius `rho(A - L C)` of the closed loop, below 1.
    pub fn closed_loop_spectral_radius(&self) -> f64 {
        self.closed_loop_eigenvalues.iter().map(|z| z.norm()).fold(0.0, f64::max)
    }
}

/// The stabilizing solution `P` of the filtering Riccati equation with cross term,
/// equation (4) of the paper in noise form:
///
/// ```text
/// P = A P A' + Q - (A P C' + S)(C P C' + R)^{-1}(C P A' + S'),
/// ```
///
/// the one with `rho(A - L C) < 1` for the gain `L = (A P C' + S)(C P C' + R)^{-1}`.
///
/// Shapes: `A` is `n x n`, `C` `m x n` (`n, m >= 1`), `Q` `n x n` symmetric (positive
/// semidefinite as a covariance; singular and even zero is fine), `R` `m x m` symmetric
/// positive definite, `S` `n x m` (`None` means `S = 0`). With `Q = K R K'` and `S = K R`
/// this is the certainty-equivalent filter of Section 3 (method.md section 3), where
/// `Q - S R^{-1} S' = 0`.
///
/// Method (module documentation): a stable invariant or deflating subspace, from an
/// eigendecomposition, structured doubling, or an ordered Schur form, refined by Newton's
/// method, then verified. A stabilizing solution exists if and only if
/// `(A, C)` is detectable and the pencil has no eigenvalue on the unit circle (Lemma 5;
/// with `Q - S R^{-1} S' = 0` these are the eigenvalues of `A - S R^{-1} C`).
///
/// # Errors
/// * [`Error::Shape`], [`Error::NonFinite`], [`Error::NotSymmetric`] and
///   [`Error::NotPositiveDefinite`] name the offending argument (`A`, `C`, `Q`, `R`, `S`).
/// * [`Error::NotDetectable`] with the unobservable mode of modulus `>= 1`.
/// * [`Error::NoStabilizingSolution`] with the pencil eigenvalue within `1e-8` of the unit
///   circle; with `Q - S R^{-1} S' = 0`, with the eigenvalue of `A - S R^{-1} C` of modulus
///   in `[1, 1 + 1e-8]` (one-sided: a stable mode is kept however close to the circle).
/// * [`Error::Verification`] when the result fails its checks: relative residual below
///   `1e-9`, `P` positive semidefinite, `rho(A - L C) < 1`.
/// * [`Error::Decomposition`] when an eigendecomposition does not converge.
pub fn dare(
    a: MatRef<'_, f64>,
    c: MatRef<'_, f64>,
    q: MatRef<'_, f64>,
    r: MatRef<'_, f64>,
    s: Option<MatRef<'_, f64>>,
) -> Result<DareSolution> {
    let zero_s;
    let s = match s {
        Some(s) => s,
        None => {
            zero_s = Mat::zeros(a.nrows(), c.nrows());
            zero_s.as_ref()
        }
    };
    let problem = Problem::validated(a, c, q, r, s)?;
    problem.solve().map_err(|failure| {
        // Every failure of a detectable system has its own cause; an undetectable one fails
        // somewhere (singular basis, unstable closed loop), and the unobservable mode is
        // the better message. A success implies detectability, so only failures pay.
        match check_detectable(a, c) {
            Err(e @ Error::NotDetectable { .. }) => e,
            _ => failure,
        }
    })
}

/// The relative residual `||res||_F / max(1, ||P||_F)` of the filtering Riccati equation
/// (4), where `res = A P A' + Q - (A P C' + S)(C P C' + R)^{-1}(C P A' + S') - P`
/// (`S = None` means `S = 0`).
///
/// Shapes that do not fit ([`dare`]'s, with `P` `n x n`), or a singular `C P C' + R`, give
/// `f64::INFINITY`, so that any tolerance test on the result fails rather than passes.
pub fn riccati_residual(
    a: MatRef<'_, f64>,
    c: MatRef<'_, f64>,
    q: MatRef<'_, f64>,
    r: MatRef<'_, f64>,
    s: Option<MatRef<'_, f64>>,
    p: MatRef<'_, f64>,
) -> f64 {
    let (n, m) = (a.nrows(), c.nrows());
    let fits = |x: MatRef<'_, f64>, rows, cols| x.nrows() == rows && x.ncols() == cols;
    let s_fits = s.is_none_or(|s| fits(s, n, m));
    if !(fits(a, n, n) && fits(c, m, n) && fits(q, n, n) && fits(r, m, m) && fits(p, n, n) && s_fits) {
        return f64::INFINITY;
    }
    let zero_s;
    let s = match s {
        Some(s) => s,
        None => {
            zero_s = Mat::zeros(n, m);
            zero_s.as_ref()
        }
    };
    let problem = Problem { a, c, q, r, s };
    Workspace::new(n, m).evaluate(&problem, p)
}

/// The validated data of one equation.
struct Problem<'a> {
    a: MatRef<'a, f64>,
    c: MatRef<'a, f64>,
    q: MatRef<'a, f64>,
    r: MatRef<'a, f64>,
    s: MatRef<'a, f64>,
}

impl<'a> Problem<'a> {
    fn validated(
        a: MatRef<'a, f64>,
        c: MatRef<'a, f64>,
        q: MatRef<'a, f64>,
        r: MatRef<'a, f64>,
        s: MatRef<'a, f64>,
    ) -> Result<Self> {
        let (n, m) = (a.nrows(), c.nrows());
        check_shape("A", a, n, n, "n x n")?;
        check_shape("C", c, m, n, "m x n")?;
        // An empty system has no filter to compute; rejecting it keeps the pencil and the
        // innovation covariance non-empty.
        for (name, x, what) in [("A", a, "n x n with n >= 1"), ("C", c, "m x n with m >= 1")] {
            if x.nrows() == 0 {
                return Err(Error::Shape {
                    name: name.into(),
                    expected: what.into(),
                    got: format!("{} x {}", x.nrows(), x.ncols()),
                });
            }
        }
        check_shape("Q", q, n, n, "n x n")?;
        check_shape("R", r, m, m, "m x m")?;
        check_shape("S", s, n, m, "n x m")?;
        for (name, x) in [("A", a), ("C", c), ("Q", q), ("R", r), ("S", s)] {
            check_finite(name, x)?;
        }
        check_symmetric("Q", q)?;
        check_positive_definite("R", r)?;
        Ok(Problem { a, c, q, r, s })
    }

    fn solve(&self) -> Result<DareSolution> {
        let (n, m) = (self.a.nrows(), self.c.nrows());
        let reduced = Reduced::new(self)?;
        let certainty_equivalent = reduced.qbar.norm_l2() <= QBAR_NEGLIGIBLE * self.q.norm_l2();
        let mut ws = Workspace::new(n, m);
        let mut doubling = None;
        let mut accept = |p0: Mat<f64>| {
            let (p, residual) = polish(self, &mut ws, &mut doubling, p0);
            verify(&ws, p, residual)
        };
        // Route 1 (module documentation). Its result must also keep the closed loop clear of
        // the unit circle by the tolerance the other routes apply to their eigenvalues;
        // anything else is left to them, which also name the reason of a failure.
        let fast =
            if certainty_equivalent { reduced.unstable_subspace_solution() } else { reduced.doubling_solution() };
        if let Some(sol) = fast.and_then(|p0| accept(p0).ok()) {
            if sol.closed_loop_spectral_radius() < 1.0 - UNIT_CIRCLE_TOLERANCE {
                return Ok(sol);
            }
        }
        let singular = || Error::Verification {
            what: "Riccati solver (dare)".into(),
            detail: "the basis U1 of the stable deflating subspace is singular".into(),
        };
        // Route 2, n x n for Qbar = 0. Its unit-circle verdict is final (one-sided rule).
        let mut failure = None;
        if certainty_equivalent {
            match reduced.ordered_unstable_solution()? {
                Some(p0) => match accept(p0) {
                    Ok(sol) => return Ok(sol),
                    Err(e) => failure = Some(e),
                },
                None => failure = Some(singular()),
            }
        }
        // Route 2, the pencil.
        let pencil = match reduced.stable_subspace_solution() {
            Ok(Some(p0)) => accept(p0),
            Ok(None) => Err(singular()),
            Err(e) => Err(e),
        };
        match (pencil, failure) {
            (Ok(sol), _) => Ok(sol),
            // With Qbar = 0 the n x n route's failure is the better-founded one.
            (Err(_), Some(e)) => Err(e),
            (Err(e), None) => Err(e),
        }
    }
}

/// Checks the solution `p` (with `ws` evaluated at it) and packages it.
fn verify(ws: &Workspace, p: Mat<f64>, residual: f64) -> Result<DareSolution> {
    let failed = |detail: String| Error::Verification { what: "Riccati solver (dare)".into(), detail };
    if residual >= RESIDUAL_TOLERANCE {
        return Err(failed(format!("relative residual {residual:e} exceeds {RESIDUAL_TOLERANCE:e}")));
    }
    let closed_loop_eigenvalues = eigenvalues(ws.closed_loop.as_ref())?;
    let rho = closed_loop_eigenvalues.iter().map(|z| z.norm()).fold(0.0, f64::max);
    if rho >= 1.0 {
        return Err(failed(format!("the closed loop A - L C is not stable: spectral radius {rho}")));
    }
    let bound = -PSD_TOLERANCE * p.norm_l2().max(1.0);
    // The smallest eigenvalue is above `bound` exactly when `P - bound I` is positive
    // definite, which a Cholesky factorisation decides at a fraction of the cost of the
    // eigenvalues; those are computed only to judge (and name) a failure.
    let mut shifted = p.clone();
    for i in 0..shifted.nrows() {
        shifted[(i, i)] -= bound;
    }
    if shifted.llt(Side::Lower).is_err() {
        let min_eigenvalue = symmetric_eigenvalues(p.as_ref())?.first().copied().unwrap_or(0.0);
        if min_eigenvalue < bound {
            return Err(failed(format!(
                "P is not positive semidefinite: smallest eigenvalue {min_eigenvalue:e} is below {bound:e}"
            )));
        }
    }
    Ok(DareSolution {
        p,
        gain: ws.gain.clone(),
        innovation_covariance: ws.sigma.clone(),
        closed_loop_eigenvalues,
        residual,
    })
}

/// Errors with [`Error::NotDetectable`] at an eigenvalue `lambda` of `A` with
/// `|lambda| >= 1 - 1e-8` that fails the PBH test: `[lambda I - A; C]` rank deficient.
fn check_detectable(a: MatRef<'_, f64>, c: MatRef<'_, f64>) -> Result<()> {
    let (n, m) = (a.nrows(), c.nrows());
    let scale = a.norm_l2().hypot(c.norm_l2()).max(1.0);
    for lambda in eigenvalues(a)? {
        let modulus = lambda.norm();
        if modulus < 1.0 - UNIT_CIRCLE_TOLERANCE {
            continue;
        }
        let pbh = Mat::<C64>::from_fn(n + m, n, |i, j| match (i < n, i == j) {
            (true, true) => C64::new(lambda.re - a[(i, j)], lambda.im),
            (true, false) => C64::new(-a[(i, j)], 0.0),
            (false, _) => C64::new(c[(i - n, j)], 0.0),
        });
        let singular_values =
            pbh.singular_values().map_err(|_| Error::Decomposition { what: "singular value decomposition".into() })?;
        let smallest = singular_values.iter().copied().fold(f64::INFINITY, f64::min);
        if smallest <= PBH_TOLERANCE * scale {
            return Err(Error::NotDetectable { re: lambda.re, im: lambda.im, modulus });
        }
    }
    Ok(())
}
