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
//! `P = Abar P (I + G P)^{-1} Abar' + Qbar`, whose solutions are the `n`-dimensional
//! deflating subspaces `span [U1; U2]` of the symplectic pencil `lambda N - M`,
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
//! The subspace comes from the pencil's eigenvectors, which are ill-conditioned when
//! eigenvalues are close or defective, so the result is refined by Newton's method
//! (Hewer's iteration, in defect-correction form), each step one discrete Lyapunov solve,
//! and then verified: residual, positive semidefiniteness and closed-loop stability.
//!
//! Fast paths. The `2n x 2n` generalized eigenproblem costs most of the solve (an unblocked
//! QZ with eigenvectors), so two cheaper routes to the same stabilizing solution are tried
//! first, and their result goes through the same refinement and verification:
//!
//! * `Qbar = 0` (to rounding: the certainty-equivalent path): the pencil is block
//!   triangular, and `P` comes from the `n x n` eigendecomposition of `Abar` alone. It
//!   vanishes on the stable modes of `Abar`, and on the unstable ones its inverse solves a
//!   Stein equation that is diagonal in the eigenbasis (`Reduced::unstable_subspace_solution`).
//! * otherwise: the structured doubling algorithm (`Reduced::doubling_solution`), which
//!   converges quadratically whenever the noise reaches every unstable mode (the case where it
//!   breaks down, `Qbar = 0` with `Abar` unstable, is the one the first path covers).
//!
//! A fast result is accepted only if it passes the verification with a closed loop clear of
//! the unit circle by the tolerance the pencil method applies to its eigenvalues (the
//! closed-loop eigenvalues are the pencil's stable ones). Otherwise, and for defective or
//! nearly defective cases, the pencil method runs as the only method did before, so it
//! decides every failure and names its reason.

use faer::diag::Diag;
use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::evd::{evd_real, evd_scratch};
use faer::linalg::gevd::{gevd_real, gevd_scratch, ComputeEigenvectors, GevdParams};
use faer::linalg::lu::partial_pivoting::factor::{lu_in_place, lu_in_place_scratch};
use faer::linalg::lu::partial_pivoting::solve::{
    solve_in_place as lu_solve_in_place, solve_in_place_scratch as lu_solve_in_place_scratch,
};
use faer::linalg::matmul::matmul;
use faer::linalg::solvers::Solve;
use faer::linalg::triangular_solve::solve_lower_triangular_in_place;
use faer::{Accum, Mat, MatRef, Par, Side, Spec};

use crate::error::{Error, Result};
use crate::linalg::{
    check_finite, check_positive_definite, check_shape, check_symmetric, eigenvalues, symmetric_eigenvalues, C64,
};
use crate::lyapunov::{symmetrize_in_place, Doubling};

/// Distance from the unit circle, `| |lambda| - 1 |`, within which a pencil eigenvalue
/// counts as on the circle (method.md section 3): the stable and unstable subspaces are
/// then not numerically separable and no stabilizing solution is reported.
const UNIT_CIRCLE_TOLERANCE: f64 = 1e-8;

/// Largest accepted relative residual `||res||_F / max(1, ||P||_F)` (method.md section 3).
const RESIDUAL_TOLERANCE: f64 = 1e-9;

/// Relative tolerance of the positive semidefiniteness check: the smallest eigenvalue of
/// `P` may be as low as `-1e-9 max(1, ||P||_F)`, rounding of a singular `P`.
const PSD_TOLERANCE: f64 = 1e-9;

/// Relative residual, in units of `n` times the unit round-off, from which Newton
/// refinement is not attempted: evaluating the residual itself rounds at about that level,
/// so a step cannot improve it and would only cost a Lyapunov solve.
const NEWTON_TARGET: f64 = 16.0;

/// Size of the perturbation `Qbar + delta I`, relative to `max(1, ||Q||_F, ||Qbar||_F)`, of
/// the equation that gives a starting gain when the eigenvector basis fails.
const REGULARIZATION: f64 = 1e-8;

/// Newton converges quadratically from a stabilizing gain; more steps than this only
/// happen from a poor start, where the refinement is not what makes the result.
const MAX_NEWTON_STEPS: usize = 8;

/// `Qbar = Q - S R^{-1} S'` counts as zero, and the equation as the certainty-equivalent one
/// of method.md section 3, when `||Qbar||_F <= QBAR_NEGLIGIBLE ||Q||_F`: with `Q = K R K'`
/// and `S = K R` it is rounding, a few units of `eps ||Q||_F`. The fast path that treats it
/// as zero is refined by Newton's method on the equation as given, so a small `Qbar` only
/// costs a step.
const QBAR_NEGLIGIBLE: f64 = 1e-12;

/// Step cap of the structured doubling algorithm, which converges quadratically: its error
/// falls like `rho^(2^k)` with `rho` the closed loop's spectral radius, so 40 steps cover any
/// `rho < 1 - 1e-8`. More mean it is not converging, and the pencil method takes over.
const MAX_SDA_STEPS: usize = 40;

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
/// Method (module documentation): the stable deflating subspace of the symplectic pencil,
/// refined by Newton's method, then verified. A stabilizing solution exists if and only if
/// `(A, C)` is detectable and the pencil has no eigenvalue on the unit circle (Lemma 5;
/// with `Q - S R^{-1} S' = 0` these are the eigenvalues of `A - S R^{-1} C`).
///
/// # Errors
/// * [`Error::Shape`], [`Error::NonFinite`], [`Error::NotSymmetric`] and
///   [`Error::NotPositiveDefinite`] name the offending argument (`A`, `C`, `Q`, `R`, `S`).
/// * [`Error::NotDetectable`] with the unobservable mode of modulus `>= 1`.
/// * [`Error::NoStabilizingSolution`] with the pencil eigenvalue within `1e-8` of the unit
///   circle.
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
        let mut ws = Workspace::new(n, m);
        let mut doubling = None;
        // The fast paths (module documentation) compute the same stabilizing solution
        // without the 2n x 2n pencil. Their result goes through the same refinement and
        // verification, and must also keep its closed loop clear of the unit circle by the
        // tolerance the pencil method applies to its eigenvalues (the closed-loop
        // eigenvalues are the pencil's stable ones); anything else is left to the pencil
        // method, which also names the reason of a failure.
        let fast = if reduced.qbar.norm_l2() <= QBAR_NEGLIGIBLE * self.q.norm_l2() {
            reduced.unstable_subspace_solution()
        } else {
            reduced.doubling_solution()
        };
        if let Some(p0) = fast {
            let (p, residual) = polish(self, &mut ws, &mut doubling, p0);
            if let Ok(sol) = verify(&ws, p, residual) {
                if sol.closed_loop_spectral_radius() < 1.0 - UNIT_CIRCLE_TOLERANCE {
                    return Ok(sol);
                }
            }
        }
        let failure = match reduced.stable_subspace_solution(reduced.qbar.as_ref())? {
            Some(p0) => {
                let (p, residual) = polish(self, &mut ws, &mut doubling, p0);
                match verify(&ws, p, residual) {
                    Ok(sol) => return Ok(sol),
                    Err(e) => e,
                }
            }
            None => Error::Verification {
                what: "Riccati solver (dare)".into(),
                detail: "the basis U1 of the stable deflating subspace is singular".into(),
            },
        };
        // The eigenvector basis fails when the stable eigenvalues are defective (a Jordan
        // block in the closed loop): the computed eigenvectors are nearly parallel and do
        // not span the subspace. Newton's method, though, converges from any stabilizing
        // gain, and one comes from the equation with Qbar + delta I: with a positive
        // definite Qbar a stabilizing solution exists whenever (A, C) is detectable, and
        // the perturbation splits a Jordan block by about delta^(1/k), enough for the
        // eigenvectors, while its gain stays within O(delta) of the one sought, a few
        // Newton steps away. The gain of a P does not involve Q, so Newton on the original
        // equation started at the perturbed P starts from the perturbed gain.
        let delta = REGULARIZATION * self.q.norm_l2().max(reduced.qbar.norm_l2()).max(1.0);
        let mut regularized = reduced.qbar.clone();
        for i in 0..n {
            regularized[(i, i)] += delta;
        }
        if let Ok(Some(p0)) = reduced.stable_subspace_solution(regularized.as_ref()) {
            let (p, residual) = polish(self, &mut ws, &mut doubling, p0);
            if let Ok(sol) = verify(&ws, p, residual) {
                return Ok(sol);
            }
        }
        Err(failure)
    }
}

/// The equation without its cross term: `P = Abar P (I + G P)^{-1} Abar' + Qbar`.
struct Reduced {
    /// `Abar = A - S R^{-1} C`.
    abar: Mat<f64>,
    /// `Qbar = Q - S R^{-1} S'`.
    qbar: Mat<f64>,
    /// `G = C' R^{-1} C`.
    g: Mat<f64>,
}

impl Reduced {
    fn new(pr: &Problem<'_>) -> Result<Self> {
        let llt =
            pr.r.llt(Side::Lower)
                .map_err(|_| Error::NotPositiveDefinite { name: "R".into(), min_eigenvalue: f64::NAN })?;
        let rinv_c = llt.solve(pr.c);
        let rinv_st = llt.solve(pr.s.transpose());
        let mut abar = pr.a.to_owned();
        matmul(&mut abar, Accum::Add, pr.s, &rinv_c, -1.0, Par::Seq);
        let mut qbar = pr.q.to_owned();
        matmul(&mut qbar, Accum::Add, pr.s, &rinv_st, -1.0, Par::Seq);
        symmetrize_in_place(&mut qbar);
        let mut g = Mat::zeros(pr.a.nrows(), pr.a.nrows());
        matmul(&mut g, Accum::Replace, pr.c.transpose(), &rinv_c, 1.0, Par::Seq);
        symmetrize_in_place(&mut g);
        Ok(Reduced { abar, qbar, g })
    }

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
    fn unstable_subspace_solution(&self) -> Option<Mat<f64>> {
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
    fn doubling_solution(&self) -> Option<Mat<f64>> {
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

    /// `P = U2 U1^{-1}` from the eigenvectors of the `n` eigenvalues of the pencil inside
    /// the unit circle, for the equation with `qbar` in place of `Qbar`; `None` when `U1` is
    /// numerically singular (non-finite `P`).
    fn stable_subspace_solution(&self, qbar: MatRef<'_, f64>) -> Result<Option<Mat<f64>>> {
        let n = self.abar.nrows();
        let dim = 2 * n;
        let mut pencil_m = Mat::<f64>::zeros(dim, dim);
        let mut pencil_n = Mat::<f64>::zeros(dim, dim);
        pencil_m.as_mut().submatrix_mut(0, 0, n, n).copy_from(self.abar.transpose());
        pencil_n.as_mut().submatrix_mut(0, n, n, n).copy_from(&self.g);
        pencil_n.as_mut().submatrix_mut(n, n, n, n).copy_from(&self.abar);
        for j in 0..n {
            for i in 0..n {
                pencil_m[(n + i, j)] = -qbar[(i, j)];
            }
            pencil_m[(n + j, n + j)] = 1.0;
            pencil_n[(j, j)] = 1.0;
        }

        let mut vectors = Mat::<f64>::zeros(dim, dim);
        let mut alpha_re = Diag::<f64>::zeros(dim);
        let mut alpha_im = Diag::<f64>::zeros(dim);
        let mut beta = Diag::<f64>::zeros(dim);
        // faer 0.24's blocked QZ (used from dimension 75 on) has an index underflow in its
        // aggressive early deflation that panics (or, without overflow checks, misbehaves)
        // on some pencils of this form; the unblocked QZ, LAPACK's DHGEQZ, is robust and
        // fast enough at the sizes a filter has.
        let mut params: Spec<GevdParams, f64> = Default::default();
        params.schur.blocking_threshold = usize::MAX;
        let mut buffer = MemBuffer::new(gevd_scratch::<f64>(
            dim,
            ComputeEigenvectors::No,
            ComputeEigenvectors::Yes,
            Par::Seq,
            params,
        ));
        gevd_real(
            pencil_m.as_mut(),
            pencil_n.as_mut(),
            alpha_re.as_mut(),
            alpha_im.as_mut(),
            beta.as_mut(),
            None,
            Some(vectors.as_mut()),
            Par::Seq,
            MemStack::new(&mut buffer),
            params,
        )
        .map_err(|_| Error::Decomposition { what: "generalized eigendecomposition of the symplectic pencil".into() })?;

        // Real eigenvectors come as one column; a conjugate pair as two consecutive
        // columns holding the real and imaginary parts, whose real span is the pair's
        // invariant subspace, so the basis and P stay real.
        let (alpha_re, alpha_im, beta) = (alpha_re.column_vector(), alpha_im.column_vector(), beta.column_vector());
        let mut stable = Vec::with_capacity(n);
        let mut nearest: Option<(C64, f64)> = None;
        let mut j = 0;
        while j < dim {
            let width = if alpha_im[j] != 0.0 && j + 1 < dim { 2 } else { 1 };
            // A zero beta is an infinite eigenvalue (modulus infinity, outside).
            let lambda = C64::new(alpha_re[j] / beta[j], alpha_im[j] / beta[j]);
            let modulus = alpha_re[j].hypot(alpha_im[j]) / beta[j].abs();
            let distance = (modulus - 1.0).abs();
            if nearest.is_none_or(|(_, d)| distance < d) {
                nearest = Some((lambda, distance));
            }
            if modulus < 1.0 {
                stable.extend(j..j + width);
            }
            j += width;
        }
        if let Some((lambda, distance)) = nearest {
            if distance <= UNIT_CIRCLE_TOLERANCE {
                return Err(Error::NoStabilizingSolution { re: lambda.re, im: lambda.im, modulus: lambda.norm() });
            }
        }
        if stable.len() != n {
            return Err(Error::Verification {
                what: "Riccati solver (dare)".into(),
                detail: format!(
                    "the symplectic pencil has {} eigenvalues inside the unit circle, expected n = {n}",
                    stable.len()
                ),
            });
        }

        // P = U2 U1^{-1}, that is U1' P' = U2'.
        let u1t = Mat::from_fn(n, n, |i, k| vectors[(k, stable[i])]);
        let u2t = Mat::from_fn(n, n, |i, k| vectors[(n + k, stable[i])]);
        let mut p = u1t.partial_piv_lu().solve(&u2t).transpose().to_owned();
        if !p.is_all_finite() {
            return Ok(None);
        }
        symmetrize_in_place(&mut p);
        Ok(Some(p))
    }
}

/// Buffers of one residual evaluation, reused by every Newton step.
struct Workspace {
    /// `P C'` (`n x m`).
    pc: Mat<f64>,
    /// `A P C' + S` (`n x m`).
    cross: Mat<f64>,
    /// `C P C' + R` (`m x m`).
    sigma: Mat<f64>,
    /// `L = (A P C' + S)(C P C' + R)^{-1}` (`n x m`).
    gain: Mat<f64>,
    /// `A P` (`n x n`).
    ap: Mat<f64>,
    /// The residual `A P A' + Q - L (A P C' + S)' - P` (`n x n`).
    res: Mat<f64>,
    /// The closed loop `A - L C` (`n x n`).
    closed_loop: Mat<f64>,
}

impl Workspace {
    fn new(n: usize, m: usize) -> Self {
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
    fn evaluate(&mut self, pr: &Problem<'_>, p: MatRef<'_, f64>) -> f64 {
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
fn polish(pr: &Problem<'_>, ws: &mut Workspace, doubling: &mut Option<Doubling>, p0: Mat<f64>) -> (Mat<f64>, f64) {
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::linalg::spectral_radius;

    fn mat(rows: &[&[f64]]) -> Mat<f64> {
        Mat::from_fn(rows.len(), rows[0].len(), |i, j| rows[i][j])
    }

    fn scalar(x: f64) -> Mat<f64> {
        Mat::from_fn(1, 1, |_, _| x)
    }

    fn paper_a() -> Mat<f64> {
        mat(&[&[0.8, 1.0, 0.0], &[0.0, 0.9, 1.0], &[0.0, 0.0, 0.9]])
    }

    fn paper_c() -> Mat<f64> {
        mat(&[&[1.0, 0.0, 0.0]])
    }

    /// The certainty-equivalent data `Q = K R K'`, `S = K R` (so `Q - S R^{-1} S' = 0`).
    fn ce_noise(k: &Mat<f64>, r: &Mat<f64>) -> (Mat<f64>, Mat<f64>) {
        (k * r * k.transpose(), k * r)
    }

    /// Runs the Riccati recursion `P <- A P A' + Q - (A P C' + S)(C P C' + R)^{-1}(...)'`
    /// from `P = Q`: the slow fixed point the solver must agree with.
    fn riccati_recursion(
        a: &Mat<f64>,
        c: &Mat<f64>,
        q: &Mat<f64>,
        r: &Mat<f64>,
        s: &Mat<f64>,
        steps: usize,
    ) -> Mat<f64> {
        let mut p = q.clone();
        for _ in 0..steps {
            let cross = a * &p * c.transpose() + s;
            let sigma = c * &p * c.transpose() + r;
            let gain = crate::linalg::solve_right(cross.as_ref(), sigma.as_ref());
            p = a * &p * a.transpose() + q - &gain * cross.transpose();
            symmetrize_in_place(&mut p);
        }
        p
    }

    /// Checks the solution against the contract of [`dare`], independently of its own
    /// verification.
    fn check(sol: &DareSolution, a: &Mat<f64>, c: &Mat<f64>, q: &Mat<f64>, r: &Mat<f64>, s: Option<&Mat<f64>>) {
        let s_ref = s.map(|s| s.as_ref());
        let res = riccati_residual(a.as_ref(), c.as_ref(), q.as_ref(), r.as_ref(), s_ref, sol.p.as_ref());
        assert!(res < 1e-9, "residual {res:e}");
        assert!((res - sol.residual).abs() <= 1e-12, "reported residual {:e} vs {res:e}", sol.residual);
        let closed = a - &sol.gain * c;
        let rho = spectral_radius(closed.as_ref()).unwrap();
        assert!(rho < 1.0, "closed loop spectral radius {rho}");
        assert!((rho - sol.closed_loop_spectral_radius()).abs() < 1e-9);
        let s_full = s.cloned().unwrap_or_else(|| Mat::zeros(a.nrows(), c.nrows()));
        let gain = crate::linalg::solve_right(
            (a * &sol.p * c.transpose() + &s_full).as_ref(),
            (c * &sol.p * c.transpose() + r).as_ref(),
        );
        assert!((&gain - &sol.gain).norm_l2() <= 1e-9 * gain.norm_l2().max(1.0));
        let sigma = c * &sol.p * c.transpose() + r;
        assert!((&sigma - &sol.innovation_covariance).norm_l2() <= 1e-9 * sigma.norm_l2());
        assert_eq!(sol.p, sol.p.transpose().to_owned());
    }

    /// A deterministic dense `n x n` matrix of spectral radius `radius`.
    fn dense_stable(n: usize, radius: f64) -> Mat<f64> {
        let m = Mat::from_fn(n, n, |i, j| ((i * 7 + j * 3 + 1) as f64).sin() + 0.3 * ((i * j + 2) as f64).cos());
        let rho = spectral_radius(m.as_ref()).unwrap();
        Mat::from_fn(n, n, |i, j| m[(i, j)] * radius / rho)
    }

    /// `(A, C, Q, R, S)`.
    type NoiseSystem = (Mat<f64>, Mat<f64>, Mat<f64>, Mat<f64>, Mat<f64>);

    /// Noise-form data of `n` states and `m` outputs with a non-zero cross term:
    /// `[[Q, S], [S', R]] = H H' + 0.1 I`, deterministic.
    fn noise_system(n: usize, m: usize) -> NoiseSystem {
        let a = dense_stable(n, 0.95);
        let c = Mat::from_fn(m, n, |i, j| ((2 * i + 5 * j + 3) as f64).cos());
        let h = Mat::from_fn(n + m, n + m, |i, j| 0.5 * ((3 * i + j * j + 1) as f64).sin());
        let joint = &h * h.transpose() + Mat::<f64>::identity(n + m, n + m) * 0.1;
        let q = joint.as_ref().submatrix(0, 0, n, n).to_owned();
        let s = joint.as_ref().submatrix(0, n, n, m).to_owned();
        let r = joint.as_ref().submatrix(n, n, m, m).to_owned();
        (a, c, q, r, s)
    }

    #[test]
    fn scalar_closed_form() {
        let a = 0.5;
        let sol =
            dare(scalar(a).as_ref(), scalar(1.0).as_ref(), scalar(1.0).as_ref(), scalar(1.0).as_ref(), None).unwrap();
        // P = a^2 P - a^2 P^2 / (P + 1) + 1  <=>  P^2 - a^2 P - 1 = 0.
        let exact = (a * a + (a.powi(4) + 4.0).sqrt()) / 2.0;
        assert!((sol.p[(0, 0)] - exact).abs() < 1e-14, "{} vs {exact}", sol.p[(0, 0)]);
        assert!((sol.gain[(0, 0)] - a * exact / (exact + 1.0)).abs() < 1e-14);
        assert!((sol.innovation_covariance[(0, 0)] - (exact + 1.0)).abs() < 1e-14);
        check(&sol, &scalar(a), &scalar(1.0), &scalar(1.0), &scalar(1.0), None);
    }

    #[test]
    fn certainty_equivalent_path_with_unstable_a_minus_kc() {
        let (a, c, r) = (paper_a(), paper_c(), scalar(10.6414));
        let k = mat(&[&[0.2], &[0.0], &[0.5]]);
        let open = &a - &k * &c;
        let eig = eigenvalues(open.as_ref()).unwrap();
        assert!(eig.iter().any(|z| z.norm() > 1.0), "A - K C must be unstable: {eig:?}");
        assert!(eig.iter().all(|z| (z.norm() - 1.0).abs() > 1e-3), "no unit-circle eigenvalue: {eig:?}");
        let (q, s) = ce_noise(&k, &r);
        let sol = dare(a.as_ref(), c.as_ref(), q.as_ref(), r.as_ref(), Some(s.as_ref())).unwrap();
        check(&sol, &a, &c, &q, &r, Some(&s));
        assert!(sol.closed_loop_spectral_radius() < 1.0);
        assert!(sol.p.norm_l2() > 1e-3, "an unstable A - K C needs a non-zero P");
    }

    #[test]
    fn certainty_equivalent_path_with_stable_a_minus_kc_gives_p_zero() {
        let (a, c, r) = (paper_a(), paper_c(), scalar(10.6414));
        let k = mat(&[&[1.5320], &[0.9401], &[0.1923]]);
        assert!(spectral_radius((&a - &k * &c).as_ref()).unwrap() < 1.0);
        let (q, s) = ce_noise(&k, &r);
        let sol = dare(a.as_ref(), c.as_ref(), q.as_ref(), r.as_ref(), Some(s.as_ref())).unwrap();
        assert!(sol.p.norm_l2() < 1e-10 * q.norm_l2(), "||P|| = {:e}", sol.p.norm_l2());
        assert!((&sol.gain - &k).norm_l2() < 1e-9, "L = {:?}", sol.gain);
        check(&sol, &a, &c, &q, &r, Some(&s));
    }

    #[test]
    fn noise_form_with_cross_term_matches_the_recursion() {
        let (a, c, q, r, s) = noise_system(3, 2);
        assert!(s.norm_l2() > 0.1);
        let sol = dare(a.as_ref(), c.as_ref(), q.as_ref(), r.as_ref(), Some(s.as_ref())).unwrap();
        check(&sol, &a, &c, &q, &r, Some(&s));
        let slow = riccati_recursion(&a, &c, &q, &r, &s, 5000);
        let diff = (&slow - &sol.p).norm_l2() / sol.p.norm_l2();
        assert!(diff < 1e-8, "recursion and solver differ by {diff:e}");
    }

    #[test]
    fn eigenvalue_on_the_unit_circle_has_no_stabilizing_solution() {
        // a - k c = 1 with Q - S R^{-1} S' = 0.
        let (a, c, r, k) = (scalar(2.0), scalar(1.0), scalar(1.0), scalar(1.0));
        let (q, s) = ce_noise(&k, &r);
        let e = dare(a.as_ref(), c.as_ref(), q.as_ref(), r.as_ref(), Some(s.as_ref())).unwrap_err();
        match e {
            Error::NoStabilizingSolution { modulus, .. } => assert!((modulus - 1.0).abs() < 1e-8, "{modulus}"),
            other => panic!("expected NoStabilizingSolution, got {other}"),
        }
        // A complex pair on the circle: a rotation with no noise.
        let rot = mat(&[&[0.0, -1.0], &[1.0, 0.0]]);
        let e = dare(rot.as_ref(), mat(&[&[1.0, 0.0]]).as_ref(), Mat::zeros(2, 2).as_ref(), scalar(1.0).as_ref(), None)
            .unwrap_err();
        assert!(matches!(e, Error::NoStabilizingSolution { im, .. } if im.abs() > 0.5), "{e}");
    }

    #[test]
    fn undetectable_system_is_reported() {
        let a = mat(&[&[1.2, 0.0], &[0.0, 0.5]]);
        let c = mat(&[&[0.0, 1.0]]);
        let e =
            dare(a.as_ref(), c.as_ref(), Mat::<f64>::identity(2, 2).as_ref(), scalar(1.0).as_ref(), None).unwrap_err();
        match e {
            Error::NotDetectable { re, modulus, .. } => {
                assert!((re - 1.2).abs() < 1e-12 && (modulus - 1.2).abs() < 1e-12, "{e}")
            }
            other => panic!("expected NotDetectable, got {other}"),
        }
        // With no noise on the hidden mode as well.
        let q = mat(&[&[0.0, 0.0], &[0.0, 1.0]]);
        let e = dare(a.as_ref(), c.as_ref(), q.as_ref(), scalar(1.0).as_ref(), None).unwrap_err();
        assert!(matches!(e, Error::NotDetectable { .. }), "{e}");
    }

    #[test]
    fn invalid_input_is_named() {
        let (a, c, q, r) = (paper_a(), paper_c(), Mat::<f64>::identity(3, 3), scalar(1.0));
        let name = |e: Error| match e {
            Error::Shape { name, .. } | Error::NonFinite { name, .. } | Error::NotPositiveDefinite { name, .. } => name,
            Error::NotSymmetric { name, .. } => name,
            other => panic!("unexpected {other}"),
        };
        let run = |a: &Mat<f64>, c: &Mat<f64>, q: &Mat<f64>, r: &Mat<f64>, s: Option<&Mat<f64>>| {
            dare(a.as_ref(), c.as_ref(), q.as_ref(), r.as_ref(), s.map(|s| s.as_ref())).unwrap_err()
        };
        assert_eq!(name(run(&Mat::zeros(3, 2), &c, &q, &r, None)), "A");
        assert_eq!(name(run(&Mat::zeros(0, 0), &Mat::zeros(1, 0), &Mat::zeros(0, 0), &r, None)), "A");
        assert_eq!(name(run(&a, &Mat::zeros(1, 2), &q, &r, None)), "C");
        assert_eq!(name(run(&a, &Mat::zeros(0, 3), &q, &Mat::zeros(0, 0), None)), "C");
        assert_eq!(name(run(&a, &c, &Mat::<f64>::identity(2, 2), &r, None)), "Q");
        assert_eq!(name(run(&a, &c, &q, &Mat::<f64>::identity(2, 2), None)), "R");
        assert_eq!(name(run(&a, &c, &q, &r, Some(&Mat::zeros(1, 3)))), "S");
        let mut nan = a.clone();
        nan[(2, 1)] = f64::INFINITY;
        assert_eq!(name(run(&nan, &c, &q, &r, None)), "A");
        let mut asym = q.clone();
        asym[(0, 2)] = 0.5;
        assert_eq!(name(run(&a, &c, &asym, &r, None)), "Q");
        assert_eq!(name(run(&a, &c, &q, &scalar(0.0), None)), "R");
        assert_eq!(name(run(&a, &c, &q, &scalar(-1.0), None)), "R");
        let s_nan = Mat::from_fn(3, 1, |i, _| if i == 1 { f64::NAN } else { 0.0 });
        assert_eq!(name(run(&a, &c, &q, &r, Some(&s_nan))), "S");
        assert!(riccati_residual(a.as_ref(), c.as_ref(), q.as_ref(), r.as_ref(), None, r.as_ref()).is_infinite());
    }

    #[test]
    fn nearly_repeated_closed_loop_eigenvalues() {
        // The paper's A has a Jordan block at 0.9; with little process noise the closed loop
        // stays close to it, so the pencil's stable eigenvalues nearly coincide. (Newton
        // refinement itself is exercised by `larger_systems` at n = 50 and by the defective
        // cases below.)
        let (a, c, r) = (paper_a(), paper_c(), scalar(1.0));
        let q = Mat::<f64>::identity(3, 3) * 1e-6;
        let sol = dare(a.as_ref(), c.as_ref(), q.as_ref(), r.as_ref(), None).unwrap();
        check(&sol, &a, &c, &q, &r, None);
        let slow = riccati_recursion(&a, &c, &q, &r, &Mat::zeros(3, 1), 20000);
        assert!((&slow - &sol.p).norm_l2() < 1e-8 * sol.p.norm_l2(), "{:?} vs {:?}", slow, sol.p);
    }

    #[test]
    fn defective_stable_closed_loop_without_noise() {
        // Q = 0 and A stable: P = 0, L = 0 and the closed loop is A itself, with a Jordan
        // block, so the eigenvector basis of the stable subspace is (nearly) singular.
        let (a, c) = (paper_a(), paper_c());
        let sol = dare(a.as_ref(), c.as_ref(), Mat::zeros(3, 3).as_ref(), scalar(1.0).as_ref(), None).unwrap();
        assert!(sol.p.norm_l2() < 1e-10, "||P|| = {:e}", sol.p.norm_l2());
        assert!(sol.gain.norm_l2() < 1e-9, "L = {:?}", sol.gain);
        check(&sol, &a, &c, &Mat::zeros(3, 3), &scalar(1.0), None);
    }

    /// The observer gain placing the eigenvalues of `A - K C` at `roots` (one output), by
    /// Ackermann's formula `K = p(A) O^{-1} e_n`.
    fn place(a: &Mat<f64>, c: &Mat<f64>, roots: &[f64]) -> Mat<f64> {
        let n = a.nrows();
        let mut poly = Mat::<f64>::identity(n, n);
        for &root in roots {
            poly = &poly * (a - Mat::<f64>::identity(n, n) * root);
        }
        let o = crate::linalg::observability_matrix(a.as_ref(), c.as_ref(), n);
        let e_n = Mat::from_fn(n, 1, |i, _| if i + 1 == n { 1.0 } else { 0.0 });
        poly * crate::linalg::solve_left(o.as_ref(), e_n.as_ref())
    }

    #[test]
    fn defective_unstable_a_minus_kc() {
        // A - K C with a Jordan block at 1.2 (one output: a repeated eigenvalue is one
        // block), so the stabilizing closed loop has a Jordan block at 1 / 1.2 and the
        // eigenvectors of the pencil do not span its stable subspace. Once with a stable A,
        // once with an unstable one, where no stabilizing gain is known beforehand.
        let c = paper_c();
        let r = scalar(2.0);
        for a in [paper_a(), mat(&[&[1.1, 1.0, 0.0], &[0.0, 1.05, 1.0], &[0.0, 0.0, 0.5]])] {
            let k = place(&a, &c, &[1.2, 1.2, 0.5]);
            let (q, s) = ce_noise(&k, &r);
            let sol = dare(a.as_ref(), c.as_ref(), q.as_ref(), r.as_ref(), Some(s.as_ref())).unwrap();
            check(&sol, &a, &c, &q, &r, Some(&s));
            let mut moduli: Vec<f64> = sol.closed_loop_eigenvalues.iter().map(|z| z.norm()).collect();
            moduli.sort_by(f64::total_cmp);
            for (got, want) in moduli.iter().zip([0.5, 1.0 / 1.2, 1.0 / 1.2]) {
                assert!((got - want).abs() < 1e-6, "closed loop moduli {moduli:?}");
            }
        }
    }

    #[test]
    fn defective_closed_loop_with_unstable_open_loop() {
        // No process noise: the closed loop keeps the stable Jordan block of A and mirrors
        // the unstable part. The eigenvector basis of the stable subspace is singular, and
        // as A is unstable no stabilizing gain is known beforehand: the start comes from the
        // regularized equation.
        let cases = [
            (mat(&[&[1.2, 1.0], &[0.0, 1.2]]), mat(&[&[1.0, 0.0]]), vec![1.0 / 1.2, 1.0 / 1.2]),
            (
                mat(&[&[0.5, 1.0, 0.0], &[0.0, 0.5, 0.0], &[0.0, 0.0, 1.5]]),
                mat(&[&[1.0, 0.0, 1.0]]),
                vec![0.5, 0.5, 1.0 / 1.5],
            ),
        ];
        for (a, c, want) in cases {
            let (n, q, r) = (a.nrows(), Mat::zeros(a.nrows(), a.nrows()), scalar(1.0));
            let sol = dare(a.as_ref(), c.as_ref(), q.as_ref(), r.as_ref(), None).unwrap();
            check(&sol, &a, &c, &q, &r, None);
            let mut moduli: Vec<f64> = sol.closed_loop_eigenvalues.iter().map(|z| z.norm()).collect();
            moduli.sort_by(f64::total_cmp);
            let mut want = want;
            want.sort_by(f64::total_cmp);
            for (got, want) in moduli.iter().zip(&want) {
                assert!((got - want).abs() < 1e-6, "n = {n}: closed loop moduli {moduli:?}, expected {want:?}");
            }
        }
    }

    #[test]
    fn singular_reduced_dynamics() {
        // A - K C has eigenvalues 0 and 1.5: the pencil has a zero and an infinite eigenvalue.
        let a = mat(&[&[0.5, 1.0], &[0.0, 1.5]]);
        let c = mat(&[&[1.0, 0.0]]);
        let k = mat(&[&[0.5], &[0.0]]);
        let r = scalar(2.0);
        let (q, s) = ce_noise(&k, &r);
        let sol = dare(a.as_ref(), c.as_ref(), q.as_ref(), r.as_ref(), Some(s.as_ref())).unwrap();
        check(&sol, &a, &c, &q, &r, Some(&s));
    }

    /// `P` by the pencil method alone (eigenvectors of the symplectic pencil, refined).
    fn pencil_solution(a: &Mat<f64>, c: &Mat<f64>, q: &Mat<f64>, r: &Mat<f64>, s: &Mat<f64>) -> Mat<f64> {
        let pr = Problem::validated(a.as_ref(), c.as_ref(), q.as_ref(), r.as_ref(), s.as_ref()).unwrap();
        let reduced = Reduced::new(&pr).unwrap();
        let p0 = reduced.stable_subspace_solution(reduced.qbar.as_ref()).unwrap().unwrap();
        let mut ws = Workspace::new(a.nrows(), c.nrows());
        polish(&pr, &mut ws, &mut None, p0).0
    }

    #[test]
    fn fast_paths_agree_with_the_pencil_method() {
        let mut cases = Vec::new();
        for (n, m) in [(3, 1), (10, 2), (50, 3)] {
            let (a, c, q, r, s) = noise_system(n, m);
            cases.push((a.clone(), c.clone(), q, r.clone(), s, false));
            let k = Mat::from_fn(n, m, |i, j| 0.8 * ((i + 3 * j + 1) as f64).sin());
            let (q, s) = ce_noise(&k, &r);
            cases.push((a, c, q, r, s, true));
        }
        let (a, c, r) = (paper_a(), paper_c(), scalar(10.6414));
        let (q, s) = ce_noise(&mat(&[&[0.2], &[0.0], &[0.5]]), &r);
        cases.push((a, c, q, r, s, true));
        for (a, c, q, r, s, ce) in cases {
            let pr = Problem::validated(a.as_ref(), c.as_ref(), q.as_ref(), r.as_ref(), s.as_ref()).unwrap();
            let reduced = Reduced::new(&pr).unwrap();
            let negligible = reduced.qbar.norm_l2() <= QBAR_NEGLIGIBLE * q.norm_l2();
            assert_eq!(negligible, ce, "n = {}: the CE data take the Qbar = 0 path", a.nrows());
            let fast = if ce { reduced.unstable_subspace_solution() } else { reduced.doubling_solution() };
            assert!(fast.is_some(), "n = {}, ce = {ce}: the fast path gave no solution", a.nrows());
            let sol = dare(a.as_ref(), c.as_ref(), q.as_ref(), r.as_ref(), Some(s.as_ref())).unwrap();
            check(&sol, &a, &c, &q, &r, Some(&s));
            let reference = pencil_solution(&a, &c, &q, &r, &s);
            let diff = (&sol.p - &reference).norm_l2() / reference.norm_l2().max(1.0);
            assert!(diff < 1e-10, "n = {}, ce = {ce}: fast and pencil P differ by {diff:e}", a.nrows());
        }
    }

    #[test]
    fn larger_systems() {
        for (n, m) in [(10, 2), (50, 3)] {
            let (a, c, q, r, s) = noise_system(n, m);
            let sol = dare(a.as_ref(), c.as_ref(), q.as_ref(), r.as_ref(), Some(s.as_ref())).unwrap();
            check(&sol, &a, &c, &q, &r, Some(&s));
            // The certainty-equivalent form of the same size, with A - K C unstable.
            let k = Mat::from_fn(n, m, |i, j| 0.8 * ((i + 3 * j + 1) as f64).sin());
            assert!(spectral_radius((&a - &k * &c).as_ref()).unwrap() > 1.0);
            let (q, s) = ce_noise(&k, &r);
            let sol = dare(a.as_ref(), c.as_ref(), q.as_ref(), r.as_ref(), Some(s.as_ref())).unwrap();
            check(&sol, &a, &c, &q, &r, Some(&s));
        }
    }
}
