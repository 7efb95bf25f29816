//! Robust Kalman filter by System Level Synthesis: problem (7) of the paper, on an FIR
//! horizon.
//!
//! Given a model `(A^, C^, K^)` with `n` states and `m` outputs, the closed-loop responses
//! `Phi_w,t` (n x n) and `Phi_v,t` (n x m), `t = 1..T`, solve
//!
//! ```text
//! minimise    sum_t ||Phi_w,t K^ + Phi_v,t||_F^2                 (= ||Phi_w K^ + Phi_v||_H2^2)
//! subject to  sum_t (||Phi_w,t||_F^2 + ||Phi_v,t||_F^2) <= C^2    (||[Phi_w Phi_v]||_H2 <= C)
//!             Phi_w,1   = I
//!             Phi_w,t+1 = Phi_w,t A^ + Phi_v,t C^                 t = 1 .. T-1
//!             0         = Phi_w,T A^ + Phi_v,T C^                  (FIR terminal constraint)
//! ```
//!
//! the truncation to `T` taps of the affine constraint `Phi_w (zI - A^) - Phi_v C^ = I` of
//! problem (7). The filter it defines is `x~_k = - sum_t Phi_v,t y_{k-t}`
//! ([`fir_predict_state`]). Theorem 3 bounds its error for `C` large enough; when the CE
//! responses `Phi_w,t = (A^ - K^ C^)^{t-1}`, `Phi_v,t = -(A^ - K^ C^)^{t-1} K^` are feasible
//! they are optimal and the robust filter is the CE filter, up to the truncation.
//!
//! # How it is solved
//!
//! Problem (7) is a convex program with one convex quadratic constraint, strictly convex in
//! `Phi_v` (the objective is `||M phi + c||^2` with `M` unit lower block-triangular), and
//! strictly feasible for `C > C_min`. Its optimum is therefore the minimiser of the
//! Lagrangian
//!
//! ```text
//! L_mu(Phi) = ||Phi_w K^ + Phi_v||_H2^2 + mu ||[Phi_w Phi_v]||_H2^2    over the FIR equalities
//! ```
//!
//! for the multiplier `mu >= 0` with `mu = 0` if that minimiser meets the bound, otherwise
//! `||[Phi_w Phi_v]||_H2 = C` (complementary slackness). Every map acts on the responses
//! from the right, so row `i` of all the `Phi`s is an LQ trajectory with state
//! `x_t = Phi_w,t[i, :]'`, input `u_t = Phi_v,t[i, :]'`, dynamics `x_{t+1} = A^' x_t + C^' u_t`,
//! `x_1 = e_i` and terminal state `x_{T+1} = 0`; the rows share all matrices and differ only
//! in `x_1`. One constrained Riccati recursion per multiplier (`sls/lq.rs`) minimises `L_mu` for
//! all rows together, exactly up to rounding, in `O(T (n^3 + n^2 m))` operations: linear in
//! `T`. It works with cost-to-go matrices and gains of bounded optimal trajectories, never
//! with powers of `A^`, so its numbers stay bounded for any `A^` (the previous elimination of
//! `Phi_w` in powers of `A^` lost the terminal constraint for `rho(A^)` above about 2 at
//! `T = 30`).
//!
//! `C_min` ([`c_min`]) is the same recursion with the norm alone (`mu = infinity`), the
//! finite-horizon least-norm problem with terminal constraint of each row. With it, the
//! multiplier is found by a bracketed search on the secular function
//! `psi(mu) = (||Phi(mu)||^2 - C_min^2)^{-1/2}`, which is nearly linear in `mu` (exactly
//! linear when one mode dominates: in coordinates that diagonalise the objective against the
//! norm on the affine set, `||Phi(mu)||^2 - C_min^2 = sum_j q_j^2 / (lambda_j + mu)^2`), by
//! regula falsi with the Illinois modification; the norm decreases monotonically in `mu`
//! from its value at `mu = 0` to `C_min`. The search stops when the norm is within `1e-10`
//! of `C` relative; the duality gap of that point, `mu (C^2 - ||Phi||^2)`, is reported.
//!
//! Every solution is verified after the solve (`sls/verify.rs`): the recursion and terminal
//! residuals relative to the size of the responses, and the norm bound; a failed check is an
//! [`Error::Verification`] with its numbers. The same holds for `C_min`'s minimiser.
//!
//! # Clarabel, on request
//!
//! Problem (7) is also a second-order cone program, and [`SlsSolver::Clarabel`] solves it as
//! one (`sls/clarabel.rs`): all of `Phi_w`, `Phi_v` as variables, the banded equalities in a
//! zero cone, the norm bound as one second-order cone. With a single cone an interior-point
//! method factors the same stage-structured systems as the recursion, but without knowing
//! that the `n` rows share them: at `n = 50, m = 10, T = 30` it takes 14 to 22 s where the
//! recursion takes 0.04 s, so the recursion ([`SlsSolver::Structured`]) is the default and
//! Clarabel is refused above [`MAX_CLARABEL_RESPONSE_ENTRIES`] entries `n (n + m) T`. Both
//! solvers share `C_min` (the exact recursion), the infeasibility policy and the
//! verification above.

use std::fmt;
use std::str::FromStr;
use std::time::Instant;

use faer::{Mat, MatRef};

use crate::error::{Error, Result};
use crate::linalg::{check_finite, check_shape};

mod clarabel;
mod factor;
mod fir;
mod lq;
mod verify;

#[cfg(test)]
mod tests;

pub use clarabel::MAX_RESPONSE_ENTRIES as MAX_CLARABEL_RESPONSE_ENTRIES;
pub use fir::{fir_add_input_part, fir_input_taps, fir_predict_state};
pub use verify::ResponseChecks;

use lq::{Problem, Workspace};

/// What [`design_robust`] does when problem (7) is infeasible, `C < C_min`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum InfeasiblePolicy {
    /// Fail with [`Error::Infeasible`], which carries `C_min`.
    Error,
    /// Solve at `relax_factor * C_min` instead and report the bound used (the default).
    #[default]
    Relax,
    /// Design nothing and report that the caller should use the CE filter.
    Ce,
}

impl FromStr for InfeasiblePolicy {
    type Err = Error;

    /// Parses `error`, `relax` or `ce`.
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "error" => Ok(Self::Error),
            "relax" => Ok(Self::Relax),
            "ce" => Ok(Self::Ce),
            _ => Err(Error::invalid("on_infeasible", s, "one of `error`, `relax`, `ce`")),
        }
    }
}

impl fmt::Display for InfeasiblePolicy {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Self::Error => "error",
            Self::Relax => "relax",
            Self::Ce => "ce",
        })
    }
}

/// The solver of problem (7) in [`design_robust`] (module documentation).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum SlsSolver {
    /// The constrained Riccati recursion with a multiplier search (the default): exact,
    /// linear in `T`, bounded numbers for any `A^`.
    #[default]
    Structured,
    /// The explicit second-order cone program in Clarabel, for
    /// `n (n + m) T <= MAX_CLARABEL_RESPONSE_ENTRIES`.
    Clarabel,
}

impl FromStr for SlsSolver {
    type Err = Error;

    /// Parses `structured` or `clarabel`.
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "structured" => Ok(Self::Structured),
            "clarabel" => Ok(Self::Clarabel),
            _ => Err(Error::invalid("solver", s, "one of `structured`, `clarabel`")),
        }
    }
}

impl fmt::Display for SlsSolver {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Self::Structured => "structured",
            Self::Clarabel => "clarabel",
        })
    }
}

/// Options of the robust design, problem (7).
#[derive(Debug, Clone, PartialEq)]
pub struct RobustOptions {
    /// The bound `C` on `||[Phi_w Phi_v]||_H2` (Theorem 3's regularization). Default 10, the paper's.
    pub regularization: f64,
    /// The FIR horizon `T`, the number of taps of `Phi_w` and `Phi_v`. Default 30, the paper's.
    pub horizon: usize,
    /// What to do when `C < C_min`. Default [`InfeasiblePolicy::Relax`].
    pub on_infeasible: InfeasiblePolicy,
    /// The relaxed bound is `relax_factor * C_min`. Default 2.
    pub relax_factor: f64,
    /// The solver of problem (7). Default [`SlsSolver::Structured`].
    pub solver: SlsSolver,
}

impl Default for RobustOptions {
    fn default() -> Self {
        Self {
            regularization: 10.0,
            horizon: 30,
            on_infeasible: InfeasiblePolicy::Relax,
            relax_factor: 2.0,
            solver: SlsSolver::Structured,
        }
    }
}

impl RobustOptions {
    /// Errors with [`Error::InvalidOption`] naming the field unless `regularization` is
    /// positive and finite, `horizon >= 1` and `relax_factor` is finite and above 1.
    pub fn validate(&self) -> Result<()> {
        check_regularization(self.regularization)?;
        check_horizon(self.horizon)?;
        if !(self.relax_factor.is_finite() && self.relax_factor > 1.0) {
            return Err(Error::invalid("relax_factor", self.relax_factor, "a finite number above 1"));
        }
        Ok(())
    }
}

/// FIR closed-loop responses; index 0 holds `t = 1`.
#[derive(Debug, Clone, PartialEq)]
pub struct FirResponses {
    /// `Phi_w,t` (n x n), `t = 1..T`; `phi_w[0]` is the identity.
    pub phi_w: Vec<Mat<f64>>,
    /// `Phi_v,t` (n x m), `t = 1..T`.
    pub phi_v: Vec<Mat<f64>>,
}

impl FirResponses {
    /// `||[Phi_w Phi_v]||_H2 = sqrt(sum_t ||Phi_w,t||_F^2 + ||Phi_v,t||_F^2)`.
    pub fn response_norm(&self) -> f64 {
        self.phi_w.iter().chain(&self.phi_v).map(|p| p.squared_norm_l2()).sum::<f64>().sqrt()
    }

    /// `||Phi_w K^ + Phi_v||_H2 = sqrt(sum_t ||Phi_w,t K^ + Phi_v,t||_F^2)`, the objective of (7).
    pub fn deviation_norm(&self, k: MatRef<'_, f64>) -> f64 {
        self.phi_w.iter().zip(&self.phi_v).map(|(w, v)| (w * k + v).squared_norm_l2()).sum::<f64>().sqrt()
    }
}

/// The least achievable response bound and the responses that achieve it.
#[derive(Debug, Clone, PartialEq)]
pub struct LeastNorm {
    /// `C_min = min ||[Phi_w Phi_v]||_H2` over the FIR equalities of problem (7).
    pub c_min: f64,
    /// The minimiser.
    pub responses: FirResponses,
    /// Its verified residuals.
    pub checks: ResponseChecks,
}

/// The least bound for which problem (7) is feasible on horizon `T`:
///
/// ```text
/// C_min = min sqrt(sum_t ||Phi_w,t||_F^2 + ||Phi_v,t||_F^2)
///         s.t. Phi_w,1 = I,  Phi_w,t+1 = Phi_w,t A^ + Phi_v,t C^,  0 = Phi_w,T A^ + Phi_v,T C^
/// ```
///
/// Per row of the responses a finite-horizon LQ problem with terminal constraint, solved
/// exactly by one constrained Riccati recursion shared by all rows (module documentation),
/// in `O(T n^3)` operations and bounded numbers for any `A^`. Also returns the minimiser,
/// verified, the point the solutions of problem (7) approach as `C` decreases to `C_min`.
///
/// Errors: [`Error::HorizonTooShort`] when `horizon` is below the observability index of
/// `(A^, C^)`, so that no FIR response meets the terminal constraint;
/// [`Error::Verification`] when the minimiser fails its checks; [`Error::Shape`],
/// [`Error::NonFinite`], [`Error::InvalidOption`] (`horizon` = 0) for bad input.
pub fn c_min(a: MatRef<'_, f64>, c: MatRef<'_, f64>, horizon: usize) -> Result<LeastNorm> {
    check_horizon(horizon)?;
    check_model(a, c, None)?;
    check_size(horizon, a.nrows(), c.nrows())?;
    least_norm(a, c, horizon)
}

/// How well the solve converged.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SolveStatus {
    /// Structured: the norm meets the bound to `1e-10` relative (or the bound is inactive).
    /// Clarabel: its status `Solved`.
    Solved,
    /// Structured: the search stopped at its iteration limit at a feasible point whose norm
    /// is within `1e-6` of the bound. Clarabel: its status `AlmostSolved` (reduced accuracy).
    /// The result passed verification but deserves a warning.
    AlmostSolved,
}

/// A solution of problem (7).
#[derive(Debug, Clone, PartialEq)]
pub struct SlsSolution {
    /// The optimal responses.
    pub responses: FirResponses,
    /// `||Phi_w K^ + Phi_v||_H2`, computed from `responses`.
    pub objective: f64,
    /// `||[Phi_w Phi_v]||_H2`, computed from `responses`; at most `regularization`, equal to
    /// it when the bound is active.
    pub response_norm: f64,
    /// The bound `C` actually used.
    pub regularization: f64,
    /// The solver that produced `responses`.
    pub solver: SlsSolver,
    /// The convergence of the solve.
    pub status: SolveStatus,
    /// Structured: Riccati recursions run (Lagrangians minimised), `C_min`'s included.
    /// Clarabel: its interior-point iterations.
    pub iterations: u32,
    /// Wall-clock time of the solve, in seconds.
    pub solve_time: f64,
    /// The multiplier `mu` of the norm bound: 0 when the bound is inactive, infinite when
    /// `C = C_min` leaves only the least-norm point. Clarabel: `z_0 / (2 C)` from the dual
    /// of the cone.
    pub multiplier: f64,
    /// The duality gap `objective^2 - min L_mu = mu (C^2 - ||[Phi_w Phi_v]||_H2^2)` of the
    /// squared objective (0 when the bound is inactive or met exactly). Clarabel: its
    /// primal minus dual objective.
    pub duality_gap: f64,
    /// The verified residuals of `responses`.
    pub checks: ResponseChecks,
}

/// Solves problem (7) once, at the bound `C = regularization`, on horizon `T = horizon`:
///
/// ```text
/// min ||Phi_w K^ + Phi_v||_H2  s.t.  ||[Phi_w Phi_v]||_H2 <= C,
///     Phi_w,1 = I,  Phi_w,t+1 = Phi_w,t A^ + Phi_v,t C^,  0 = Phi_w,T A^ + Phi_v,T C^
/// ```
///
/// through its Lagrangian (module documentation): `C_min` first, then a search over the
/// multiplier, each step one Riccati recursion. The result is verified.
///
/// Errors: [`Error::Infeasible`] (carrying `C_min`) when `C < C_min`;
/// [`Error::HorizonTooShort`] when no FIR response exists at all; [`Error::Verification`]
/// when the responses fail their checks; [`Error::Solver`] when the multiplier search does
/// not converge; [`Error::Shape`], [`Error::NonFinite`], [`Error::InvalidOption`] for bad input.
pub fn solve_sls(
    a: MatRef<'_, f64>,
    c: MatRef<'_, f64>,
    k: MatRef<'_, f64>,
    regularization: f64,
    horizon: usize,
) -> Result<SlsSolution> {
    check_regularization(regularization)?;
    check_horizon(horizon)?;
    check_model(a, c, Some(k))?;
    check_size(horizon, a.nrows(), c.nrows())?;
    let start = Instant::now();
    let least = least_norm(a, c, horizon)?;
    solve_above(Problem { a, c, k: Some(k), horizon }, &least, regularization, start)
}

/// What [`design_robust`] did about infeasibility.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum PolicyApplied {
    /// Problem (7) was solved at the requested bound.
    None,
    /// The problem was solved at `bound = relax_factor * C_min` instead.
    Relaxed {
        /// The bound used.
        bound: f64,
    },
    /// Nothing was designed; the caller should use the CE filter.
    FellBackToCe,
}

/// The outcome of [`design_robust`].
#[derive(Debug, Clone, PartialEq)]
pub struct RobustDesign {
    /// The least achievable bound `C_min` on this horizon.
    pub c_min: f64,
    /// What was done about infeasibility.
    pub policy_applied: PolicyApplied,
    /// The solution of problem (7); `None` exactly when the policy fell back to the CE filter.
    pub solution: Option<SlsSolution>,
}

/// The robust Kalman filter of problem (7) with the infeasibility policy of `opts`.
///
/// Computes `C_min` first ([`c_min`]). When `C = opts.regularization >= C_min` it solves (7)
/// at `C`. When `C < C_min`, `opts.on_infeasible` decides: `Error` fails with
/// [`Error::Infeasible`] carrying `C_min`, `Relax` solves once at `relax_factor * C_min`
/// (reported as [`PolicyApplied::Relaxed`]), `Ce` returns no solution
/// ([`PolicyApplied::FellBackToCe`]). Theorem 3 guarantees feasibility for
/// `C >= 2 (1 + ||K||_2) ||R_{A-KC}||_H2` when the model is accurate enough. `C_min` is
/// exact (no solver tolerance), so there is no boundary case between the two.
///
/// `opts.solver` chooses the solver of (7) (module documentation); `C_min`, the policy and
/// the verification are the same for both.
///
/// Errors: [`Error::HorizonTooShort`] under every policy; [`Error::InvalidOption`] naming
/// `solver` when [`SlsSolver::Clarabel`] is asked for more than
/// [`MAX_CLARABEL_RESPONSE_ENTRIES`] entries `n (n + m) T` (checked first); with Clarabel,
/// [`Error::Solver`] carrying its status when it neither solves nor almost solves;
/// otherwise as [`solve_sls`].
pub fn design_robust(
    a: MatRef<'_, f64>,
    c: MatRef<'_, f64>,
    k: MatRef<'_, f64>,
    opts: &RobustOptions,
) -> Result<RobustDesign> {
    opts.validate()?;
    check_model(a, c, Some(k))?;
    check_size(opts.horizon, a.nrows(), c.nrows())?;
    if opts.solver == SlsSolver::Clarabel {
        clarabel::check_size(a.nrows(), c.nrows(), opts.horizon)?;
    }
    let start = Instant::now();
    let least = least_norm(a, c, opts.horizon)?;
    let c_min = least.c_min;
    let problem = Problem { a, c, k: Some(k), horizon: opts.horizon };
    let bound = opts.regularization;
    if bound >= c_min {
        let solution = solve_with(opts.solver, problem, &least, bound, start)?;
        return Ok(RobustDesign { c_min, policy_applied: PolicyApplied::None, solution: Some(solution) });
    }
    match opts.on_infeasible {
        InfeasiblePolicy::Error => Err(Error::Infeasible { regularization: bound, c_min }),
        InfeasiblePolicy::Relax => {
            let relaxed = opts.relax_factor * c_min;
            let solution = solve_with(opts.solver, problem, &least, relaxed, start)?;
            Ok(RobustDesign {
                c_min,
                policy_applied: PolicyApplied::Relaxed { bound: relaxed },
                solution: Some(solution),
            })
        }
        InfeasiblePolicy::Ce => Ok(RobustDesign { c_min, policy_applied: PolicyApplied::FellBackToCe, solution: None }),
    }
}

fn check_regularization(regularization: f64) -> Result<()> {
    if !(regularization.is_finite() && regularization > 0.0) {
        return Err(Error::invalid("regularization", regularization, "a positive finite number"));
    }
    Ok(())
}

fn check_horizon(horizon: usize) -> Result<()> {
    if horizon == 0 {
        return Err(Error::invalid("horizon", horizon, "an integer of at least 1"));
    }
    Ok(())
}

/// The responses of `horizon` taps (`T n (n + m)` numbers, and as many for the gains and the
/// least-norm copy) must have a size that can be allocated.
fn check_size(horizon: usize, n: usize, m: usize) -> Result<()> {
    let bytes = n
        .checked_add(m)
        .and_then(|w| w.checked_mul(n))
        .and_then(|b| b.checked_mul(horizon))
        .and_then(|b| b.checked_mul(8 * 4));
    match bytes {
        Some(bytes) if bytes <= isize::MAX as usize => Ok(()),
        _ => {
            Err(Error::invalid("horizon", horizon, format!("a horizon whose {n} x {} responses fit in memory", n + m)))
        }
    }
}

/// Shapes `A^` n x n, `C^` m x n, `K^` n x m with `n, m >= 1`, and finite entries.
fn check_model(a: MatRef<'_, f64>, c: MatRef<'_, f64>, k: Option<MatRef<'_, f64>>) -> Result<()> {
    let (n, m) = (a.nrows(), c.nrows());
    for (name, dim, mat) in [("A", "n x n with n >= 1", a), ("C", "m x n with m >= 1", c)] {
        if mat.nrows() == 0 {
            let got = format!("{} x {}", mat.nrows(), mat.ncols());
            return Err(Error::Shape { name: name.to_string(), expected: dim.to_string(), got });
        }
    }
    check_shape("A", a, n, n, "n x n")?;
    check_shape("C", c, m, n, "m x n")?;
    check_finite("A", a)?;
    check_finite("C", c)?;
    if let Some(k) = k {
        check_shape("K", k, n, m, "n x m")?;
        check_finite("K", k)?;
    }
    Ok(())
}

/// `C_min` and its minimiser: the Lagrangian with the norm alone, verified.
fn least_norm(a: MatRef<'_, f64>, c: MatRef<'_, f64>, horizon: usize) -> Result<LeastNorm> {
    let responses = Problem { a, c, k: None, horizon }.solve(0.0, 1.0)?;
    let checks = verify::verify("C_min (least-norm problem of (7))", &responses, a, c, None)?;
    Ok(LeastNorm { c_min: responses.response_norm(), responses, checks })
}

/// Problem (7) at a bound `bound >= C_min` by `solver`.
fn solve_with(
    solver: SlsSolver,
    problem: Problem<'_>,
    least: &LeastNorm,
    bound: f64,
    start: Instant,
) -> Result<SlsSolution> {
    match solver {
        SlsSolver::Structured => solve_above(problem, least, bound, start),
        SlsSolver::Clarabel => solve_clarabel(problem, least, bound, start),
    }
}

/// Problem (7) at a bound `bound >= C_min` by Clarabel (`sls/clarabel.rs`), verified.
fn solve_clarabel(problem: Problem<'_>, least: &LeastNorm, bound: f64, start: Instant) -> Result<SlsSolution> {
    if bound < least.c_min {
        return Err(Error::Infeasible { regularization: bound, c_min: least.c_min });
    }
    let k = problem.k.expect("problem (7) has an objective");
    let explicit = clarabel::solve_explicit(problem.a, problem.c, Some(k), bound, problem.horizon)?;
    let point = Solved {
        responses: explicit.responses,
        solver: SlsSolver::Clarabel,
        status: explicit.status,
        iterations: explicit.iterations,
        multiplier: explicit.multiplier,
        duality_gap: explicit.duality_gap,
    };
    finish(problem, point, bound, start)
}

/// An unverified solution of problem (7).
struct Solved {
    responses: FirResponses,
    solver: SlsSolver,
    status: SolveStatus,
    iterations: u32,
    multiplier: f64,
    duality_gap: f64,
}

/// Verifies `point` (`sls/verify.rs`, the same checks for every solver) and completes the
/// solution from its responses.
fn finish(problem: Problem<'_>, point: Solved, bound: f64, start: Instant) -> Result<SlsSolution> {
    let k = problem.k.expect("problem (7) has an objective");
    let what = match point.solver {
        SlsSolver::Structured => "problem (7)",
        SlsSolver::Clarabel => "problem (7) (Clarabel)",
    };
    let checks = verify::verify(what, &point.responses, problem.a, problem.c, Some(bound))?;
    Ok(SlsSolution {
        objective: point.responses.deviation_norm(k),
        response_norm: point.responses.response_norm(),
        responses: point.responses,
        regularization: bound,
        solver: point.solver,
        status: point.status,
        iterations: point.iterations,
        solve_time: start.elapsed().as_secs_f64(),
        multiplier: point.multiplier,
        duality_gap: point.duality_gap,
        checks,
    })
}

/// Largest number of Lagrangians the multiplier search minimises.
const MAX_SEARCH_STEPS: u32 = 100;
/// The search stops when the norm is within this fraction of the bound.
const SEARCH_TOL: f64 = 1e-10;

/// Problem (7) at a bound `bound >= C_min`, given the least-norm solution: the multiplier
/// search of the module documentation, then verification.
fn solve_above(problem: Problem<'_>, least: &LeastNorm, bound: f64, start: Instant) -> Result<SlsSolution> {
    let c_min = least.c_min;
    if bound < c_min {
        return Err(Error::Infeasible { regularization: bound, c_min });
    }
    let mut iterations = 1u32; // C_min's recursion
    let weights = |mu: f64| (1.0 / (1.0 + mu), mu / (1.0 + mu));
    let mut ws = Workspace::new(problem.a.nrows(), problem.c.nrows(), problem.horizon);
    let unconstrained = problem.norm2(1.0, 0.0, &mut ws)?;
    iterations += 1;
    let (point, mu, status) = if unconstrained.sqrt() <= bound {
        (problem.responses(&ws), 0.0, SolveStatus::Solved)
    } else if bound * bound <= c_min * c_min {
        // Only the least-norm point has norm C = C_min.
        (least.responses.clone(), f64::INFINITY, SolveStatus::Solved)
    } else {
        let c_min2 = c_min * c_min;
        let psi = |norm2: f64| 1.0 / (norm2 - c_min2).max(f64::MIN_POSITIVE).sqrt();
        let target = psi(bound * bound);
        // f(mu) = psi(mu) - target: negative below the root (norm above C), positive above.
        let mut lo = (0.0, psi(unconstrained) - target);
        let mut hi: Option<(f64, f64, f64)> = None; // (mu, f, norm2)
        let mut previous_lo: Option<(f64, f64)> = None;
        let mut kept = 0i32; // Illinois: which endpoint moved last (+1 lo, -1 hi)
        let mut found = None;
        for _ in 0..MAX_SEARCH_STEPS {
            let mu = match hi {
                Some((mu_hi, f_hi, _)) => {
                    // Regula falsi on the (nearly linear) secular function, inside the bracket.
                    let (mu_lo, f_lo) = lo;
                    let x = mu_lo - f_lo * (mu_hi - mu_lo) / (f_hi - f_lo);
                    if x > mu_lo && x < mu_hi {
                        x
                    } else {
                        0.5 * (mu_lo + mu_hi)
                    }
                }
                None => match previous_lo {
                    // Extrapolate the secant of the last two points below the root.
                    Some((mu0, f0)) if lo.1 > f0 => {
                        let x = lo.0 - lo.1 * (lo.0 - mu0) / (lo.1 - f0);
                        x.clamp(2.0 * lo.0, 1e3 * lo.0)
                    }
                    Some(_) => 10.0 * lo.0.max(1.0),
                    None => 1.0,
                },
            };
            let (wo, wn) = weights(mu);
            let norm2 = problem.norm2(wo, wn, &mut ws)?;
            iterations += 1;
            let norm = norm2.sqrt();
            let f = psi(norm2) - target;
            if (norm / bound - 1.0).abs() <= SEARCH_TOL {
                found = Some(mu);
                break;
            }
            if norm > bound {
                previous_lo = Some(lo);
                lo = (mu, f);
                if kept == 1 {
                    if let Some(h) = hi.as_mut() {
                        h.1 *= 0.5;
                    }
                }
                kept = 1;
            } else {
                if kept == -1 {
                    lo.1 *= 0.5;
                }
                kept = -1;
                hi = Some((mu, f, norm2));
            }
            if let Some((mu_hi, _, _)) = hi {
                if mu_hi - lo.0 <= 4.0 * f64::EPSILON * mu_hi {
                    break;
                }
            }
            if hi.is_none() && lo.0 > 1e15 {
                break;
            }
        }
        match (found, hi) {
            // The gains of the last Lagrangian are still in the work space.
            (Some(mu), _) => (problem.responses(&ws), mu, SolveStatus::Solved),
            // The bracket closed (or the limit was hit) on the feasible side.
            (None, Some((mu, _, norm2))) => {
                let gap = 1.0 - norm2.sqrt() / bound;
                if gap > 1e-6 {
                    return Err(Error::Solver {
                        status: format!(
                            "multiplier search stopped at mu = {mu:e} with ||[Phi_w Phi_v]||_H2 = {} below C = {bound} \
                             by {gap:e} relative",
                            norm2.sqrt()
                        ),
                        iterations,
                    });
                }
                let status = if gap <= SEARCH_TOL { SolveStatus::Solved } else { SolveStatus::AlmostSolved };
                let (wo, wn) = weights(mu);
                iterations += 1;
                (problem.solve(wo, wn)?, mu, status)
            }
            // mu beyond 1e15: the least-norm point, within 1e-15 of the optimum.
            (None, None) => (least.responses.clone(), f64::INFINITY, SolveStatus::AlmostSolved),
        }
    };
    let response_norm = point.response_norm();
    let duality_gap = if mu == 0.0 || mu.is_infinite() {
        0.0
    } else {
        (mu * (bound * bound - response_norm * response_norm)).max(0.0)
    };
    let solved =
        Solved { responses: point, solver: SlsSolver::Structured, status, iterations, multiplier: mu, duality_gap };
    finish(problem, solved, bound, start)
}
