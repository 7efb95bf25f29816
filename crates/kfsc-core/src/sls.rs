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
//! How it is solved. The recursion eliminates `Phi_w`:
//! `Phi_w,t = A^{t-1} + sum_{s<t} Phi_v,s C^ A^{t-1-s}`, affine in `Phi_v`. Every map acts on
//! the responses from the right, so row `i` of all the `Phi`s depends on row `i` of the
//! `Phi_v`s alone: with `phi_i` (length `mT`) the rows `i` of `Phi_v,1..T` stacked, the
//! objective is `sum_i ||M phi_i + c_i||^2`, the terminal constraint `E phi_i = h_i` and the
//! squared response norm `n + sum_i ||[N; I] phi_i + [d_i; 0]||^2`, with `M`, `E`, `N` the
//! same for every row and only the offsets (rows of `A^{t-1} K^` and `A^{t-1}`) depending on
//! `i`. One QR factorisation `[N; I] = Q R` turns the norm into `constant + sum_i ||y_i||^2`
//! in the coordinates `y_i = R phi_i + Q'[d_i; 0]`. The Clarabel program in `y` has `n m T`
//! variables, a quadratic objective of `n` identical dense `mT x mT` blocks, `n^2`
//! equalities (a zero cone) and one second-order cone `[C; sqrt(constant); y]` of
//! `n m T + 2` entries, which is the norm bound on every entry of the responses; only that
//! cone couples the rows. `C_min` ([`c_min`]) is then the least-norm solution of the
//! terminal constraint in `y`, separable by row and solved exactly.

use std::fmt;
use std::str::FromStr;

use clarabel::algebra::CscMatrix;
use clarabel::solver::{DefaultSettings, DefaultSolver, IPSolver, SolverStatus, SupportedConeT};
use faer::linalg::triangular_solve::{solve_lower_triangular_in_place, solve_upper_triangular_in_place};
use faer::{Mat, MatRef, Par};

use crate::error::{Error, Result};
use crate::linalg::{check_finite, check_shape};
use crate::lyapunov::symmetrize_in_place;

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
}

impl Default for RobustOptions {
    fn default() -> Self {
        Self { regularization: 10.0, horizon: 30, on_infeasible: InfeasiblePolicy::Relax, relax_factor: 2.0 }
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
    fn response_norm(&self) -> f64 {
        self.phi_w.iter().chain(&self.phi_v).map(|p| p.squared_norm_l2()).sum::<f64>().sqrt()
    }

    /// `||Phi_w K^ + Phi_v||_H2 = sqrt(sum_t ||Phi_w,t K^ + Phi_v,t||_F^2)`, the objective of (7).
    fn deviation_norm(&self, k: MatRef<'_, f64>) -> f64 {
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
}

/// The least bound for which problem (7) is feasible on horizon `T`:
///
/// ```text
/// C_min = min sqrt(sum_t ||Phi_w,t||_F^2 + ||Phi_v,t||_F^2)
///         s.t. Phi_w,1 = I,  Phi_w,t+1 = Phi_w,t A^ + Phi_v,t C^,  0 = Phi_w,T A^ + Phi_v,T C^
/// ```
///
/// An equality-constrained least-squares problem, separable by row of the responses and
/// solved exactly with dense linear algebra (no conic solver): in the coordinates of the
/// module documentation the minimiser is the least-norm solution of the terminal
/// constraint, from one QR factorisation and one SVD shared by all rows. Also returns the
/// minimiser, the point the solutions of problem (7) approach as `C` decreases to `C_min`.
///
/// Errors: [`Error::HorizonTooShort`] when `horizon` is below the observability index of
/// `(A^, C^)`, so that no FIR response meets the terminal constraint; [`Error::Shape`],
/// [`Error::NonFinite`], [`Error::InvalidOption`] (`horizon` = 0) for bad input.
pub fn c_min(a: MatRef<'_, f64>, c: MatRef<'_, f64>, horizon: usize) -> Result<LeastNorm> {
    check_horizon(horizon)?;
    check_model(a, c, None)?;
    Fir::new(a, c, horizon)?.least_norm()
}

/// How well the conic solver converged.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SolveStatus {
    /// Converged to the default tolerances.
    Solved,
    /// Converged to Clarabel's reduced tolerances only; the result deserves a warning.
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
    /// The solver's convergence.
    pub status: SolveStatus,
    /// Interior-point iterations.
    pub iterations: u32,
    /// Clarabel's solve time, in seconds.
    pub solve_time: f64,
}

/// Solves problem (7) once, at the bound `C = regularization`, on horizon `T = horizon`:
///
/// ```text
/// min ||Phi_w K^ + Phi_v||_H2  s.t.  ||[Phi_w Phi_v]||_H2 <= C,
///     Phi_w,1 = I,  Phi_w,t+1 = Phi_w,t A^ + Phi_v,t C^,  0 = Phi_w,T A^ + Phi_v,T C^
/// ```
///
/// as a second-order cone program in `n m T` variables, the entries of `Phi_v` in the
/// coordinates of the module documentation. Clarabel's "almost solved" is accepted and
/// flagged in [`SlsSolution::status`].
///
/// Errors: [`Error::Infeasible`] (carrying `C_min`) when the solve fails with `C` below
/// `C_min`, or the solver finds the problem infeasible at the boundary; [`Error::HorizonTooShort`] when no FIR
/// response exists at all; [`Error::Solver`] for any other solver outcome (iteration
/// limit, numerical error); [`Error::Shape`], [`Error::NonFinite`], [`Error::InvalidOption`]
/// for bad input.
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
    let fir = Fir::new(a, c, horizon)?;
    match fir.solve(k, regularization) {
        // A failed solve is explained by C_min, computed on this path alone: below it the
        // problem is infeasible whatever the solver's status (next to the boundary it may
        // stall rather than certify). A horizon that is too short is the more precise diagnosis.
        Err(e @ (Error::Infeasible { .. } | Error::Solver { .. })) => {
            let c_min = fir.least_norm()?.c_min;
            if regularization < c_min || matches!(e, Error::Infeasible { .. }) {
                Err(Error::Infeasible { regularization, c_min })
            } else {
                Err(e)
            }
        }
        other => other,
    }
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
/// at `C`. When `C < C_min`, or the solver finds (7) infeasible at a bound at or above
/// `C_min` (the boundary, to numerical accuracy), `opts.on_infeasible` decides: `Error` fails
/// with [`Error::Infeasible`] carrying `C_min`, `Relax` solves once at
/// `relax_factor * C_min` (reported as [`PolicyApplied::Relaxed`]), `Ce` returns no
/// solution ([`PolicyApplied::FellBackToCe`]). Theorem 3 guarantees feasibility for
/// `C >= 2 (1 + ||K||_2) ||R_{A-KC}||_H2` when the model is accurate enough.
///
/// Errors: [`Error::HorizonTooShort`] under every policy; otherwise as [`solve_sls`].
pub fn design_robust(
    a: MatRef<'_, f64>,
    c: MatRef<'_, f64>,
    k: MatRef<'_, f64>,
    opts: &RobustOptions,
) -> Result<RobustDesign> {
    opts.validate()?;
    check_model(a, c, Some(k))?;
    let fir = Fir::new(a, c, opts.horizon)?;
    let c_min = fir.least_norm()?.c_min;
    let bound = opts.regularization;
    if bound >= c_min {
        match fir.solve(k, bound) {
            Ok(solution) => {
                return Ok(RobustDesign { c_min, policy_applied: PolicyApplied::None, solution: Some(solution) })
            }
            // Infeasible at or above C_min: the bound sits on the boundary of the feasible
            // set to solver accuracy; the policy decides as for C < C_min.
            Err(Error::Infeasible { .. }) => {}
            Err(e) => return Err(e),
        }
    }
    match opts.on_infeasible {
        InfeasiblePolicy::Error => Err(Error::Infeasible { regularization: bound, c_min }),
        InfeasiblePolicy::Relax => {
            let relaxed = opts.relax_factor * c_min;
            let solution = fir.solve(k, relaxed).map_err(|e| match e {
                Error::Infeasible { .. } => Error::Infeasible { regularization: relaxed, c_min },
                e => e,
            })?;
            Ok(RobustDesign {
                c_min,
                policy_applied: PolicyApplied::Relaxed { bound: relaxed },
                solution: Some(solution),
            })
        }
        InfeasiblePolicy::Ce => Ok(RobustDesign { c_min, policy_applied: PolicyApplied::FellBackToCe, solution: None }),
    }
}

/// Runs the FIR filter of problem (7) over outputs `y` (T x m, one row per time step):
///
/// ```text
/// x~_k = - sum_{t=1}^{T_h} Phi_v,t y_{k-t},    y_j = 0 for j < 0,
/// ```
///
/// returned as a T x n matrix with row `k` holding `x~_k'`.
///
/// # Panics
///
/// If the `Phi_v,t` do not all have the same shape with `y.ncols()` columns; responses
/// from [`solve_sls`] or [`design_robust`] always match outputs of their model.
pub fn fir_predict_state(phi_v: &[Mat<f64>], y: MatRef<'_, f64>) -> Mat<f64> {
    let (samples, m) = y.shape();
    let n = phi_v.first().map_or(0, Mat::nrows);
    assert!(
        phi_v.iter().all(|p| p.nrows() == n && p.ncols() == m),
        "every Phi_v,t must be {n} x {m} to filter {m} outputs"
    );
    let mut x = Mat::zeros(samples, n);
    for k in 0..samples {
        for (t, p) in phi_v.iter().enumerate().take(k) {
            // Tap t + 1 acts on y_{k-t-1}.
            let row = k - t - 1;
            for j in 0..m {
                let yj = y[(row, j)];
                for i in 0..n {
                    x[(k, i)] -= p[(i, j)] * yj;
                }
            }
        }
    }
    x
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

/// Problem (7) for one model and horizon, in the coordinates Clarabel solves it in.
///
/// Row `i` of `Phi_w,2..T` and `Phi_v,1..T` is `[N; I] phi_i + [d_i; 0]`, so it contributes
/// `||N phi_i + d_i||^2 + ||phi_i||^2` to the squared response norm. With the QR
/// factorisation `[N; I] = Q R` this is `||y_i||^2 + r_i`, where `y_i = R phi_i + g_i`,
/// `g_i = Q' [d_i; 0]` and `r_i >= 0` is its minimum over `phi_i`. In `y` the norm bound is a
/// cone of `n m T + 2` entries (`C`, one constant, `y`) rather than the
/// `n (n (T-1) + m T) + 2` entries of the responses themselves, and the cone's block of the
/// constraint matrix is an identity instead of the Toeplitz blocks of `N`, which keeps the
/// KKT system Clarabel factors at every iteration small. The QR factorisation (rather than a
/// Cholesky factorisation of `R'R = I + N'N`) keeps the conditioning of `R` at the square root
/// of that of `I + N'N`, which matters when `A^` is unstable and `N` grows like `A^T`;
/// `R'R >= I`, so `R` is never singular.
struct Fir<'a> {
    a: MatRef<'a, f64>,
    c: MatRef<'a, f64>,
    horizon: usize,
    /// `A^k`, k = 0..=T.
    a_pow: Vec<Mat<f64>>,
    /// `C^ A^k`, k = 0..T-1.
    ca_pow: Vec<Mat<f64>>,
    /// `h_i = -(A^T)' e_i` as columns (n x n): the terminal constraint of row `i` is `E phi_i = h_i`.
    h: Mat<f64>,
    /// `||E||_F`.
    e_norm: f64,
    /// The triangular factor `R` (mT x mT).
    r: Mat<f64>,
    /// The offsets `g_i` as columns (mT x n).
    g: Mat<f64>,
    /// `n + sum_i r_i`: the squared response norm not carried by `y` (`Phi_w,1 = I` gives `n`).
    constant: f64,
    /// `(E R^{-1})'` (mT x n): the terminal constraint in `y` is `(E R^{-1}) y_i = h_i + E R^{-1} g_i`.
    e_white_t: Mat<f64>,
    /// The right-hand sides `h_i + E R^{-1} g_i` as columns (n x n).
    e_white_rhs: Mat<f64>,
}

impl<'a> Fir<'a> {
    fn new(a: MatRef<'a, f64>, c: MatRef<'a, f64>, horizon: usize) -> Result<Self> {
        let (n, m) = (a.nrows(), c.nrows());
        let len = m * horizon;
        let mut a_pow = Vec::with_capacity(horizon + 1);
        a_pow.push(Mat::identity(n, n));
        for t in 0..horizon {
            let next = &a_pow[t] * a;
            a_pow.push(next);
        }
        let ca_pow: Vec<Mat<f64>> = a_pow[..horizon].iter().map(|p| c * p).collect();

        // E (n x mT): Phi_w,T A + Phi_v,T C = A^T + sum_s Phi_v,s C A^{T-s}, row by row.
        let e = Mat::from_fn(n, len, |k, col| ca_pow[horizon - 1 - col / m][(col % m, k)]);
        let h = Mat::from_fn(n, n, |k, i| -a_pow[horizon][(i, k)]);
        // [N; I] and [d_i; 0] as columns: Phi_w,t+1 = A^t + sum_{s<=t} Phi_v,s C A^{t-s}.
        let n_w = n * (horizon - 1);
        let stacked = Mat::from_fn(n_w + len, len, |r, col| {
            if r >= n_w {
                return if r - n_w == col { 1.0 } else { 0.0 };
            }
            let (t, k, s, j) = (r / n + 1, r % n, col / m, col % m);
            if s < t {
                ca_pow[t - 1 - s][(j, k)]
            } else {
                0.0
            }
        });
        let offsets = Mat::from_fn(n_w + len, n, |r, i| if r < n_w { a_pow[r / n + 1][(i, r % n)] } else { 0.0 });

        let qr = stacked.qr();
        let r = qr.thin_R().to_owned();
        let g = qr.compute_thin_Q().transpose() * &offsets;
        // r_i is attained at phi = -R^{-1} g_i; summing the squares there avoids the
        // cancellation of ||d_i||^2 - ||g_i||^2.
        let phi_min = solve_r(r.as_ref(), -&g);
        let constant = n as f64 + (&stacked * &phi_min + &offsets).squared_norm_l2();
        let e_white_t = solve_rt(r.as_ref(), e.transpose().to_owned());
        let e_white_rhs = &h + e_white_t.transpose() * &g;
        // With an unstable A^ the blocks grow like A^T; far enough out the triangular solves
        // overflow, and no double-precision answer exists.
        if !(constant.is_finite() && e_white_t.is_all_finite() && e_white_rhs.is_all_finite()) {
            return Err(Error::Verification {
                what: "problem (7)".into(),
                detail: format!(
                    "its blocks overflow at horizon {horizon}, where ||A^T||_F = {:e}; use a shorter horizon",
                    a_pow[horizon].norm_l2()
                ),
            });
        }
        let e_norm = e.norm_l2();
        Ok(Self { a, c, horizon, a_pow, ca_pow, h, e_norm, r, g, constant, e_white_t, e_white_rhs })
    }

    fn n(&self) -> usize {
        self.a.nrows()
    }

    fn m(&self) -> usize {
        self.c.nrows()
    }

    /// Length `mT` of one row's variables `phi_i`, entry `t m + j` = `Phi_v,t+1[i, j]`.
    fn row_len(&self) -> usize {
        self.m() * self.horizon
    }

    /// The responses from the whitened rows (`y_i` the columns of `y`): `phi_i = R^{-1} (y_i - g_i)`,
    /// then `Phi_w` by the recursion `Phi_w,1 = I`, `Phi_w,t+1 = Phi_w,t A + Phi_v,t C`.
    fn responses(&self, y: Mat<f64>) -> FirResponses {
        let (n, m) = (self.n(), self.m());
        let phi = solve_r(self.r.as_ref(), y - &self.g);
        let phi_v: Vec<Mat<f64>> = (0..self.horizon).map(|t| Mat::from_fn(n, m, |i, j| phi[(t * m + j, i)])).collect();
        let mut phi_w = Vec::with_capacity(self.horizon);
        phi_w.push(Mat::identity(n, n));
        for t in 1..self.horizon {
            let next = &phi_w[t - 1] * self.a + &phi_v[t - 1] * self.c;
            phi_w.push(next);
        }
        FirResponses { phi_w, phi_v }
    }

    /// `C_min` and its minimiser. In `y` the squared response norm is `constant + ||y||^2`, so
    /// the minimiser is the least-norm solution `y_i = (E R^{-1})^+ (h_i + E R^{-1} g_i)` of
    /// the terminal constraint, from one SVD shared by all rows.
    fn least_norm(&self) -> Result<LeastNorm> {
        let (n, len) = (self.n(), self.row_len());
        let svd = self.e_white_t.transpose().thin_svd().map_err(|_| Error::Decomposition {
            what: "singular value decomposition of the FIR terminal map".into(),
        })?;
        let (u, v, s) = (svd.U(), svd.V(), svd.S().column_vector());
        let s_max = (0..s.nrows()).map(|p| s[p]).fold(0.0, f64::max);
        let tol = n.max(len) as f64 * f64::EPSILON * s_max;
        let mut y = Mat::zeros(len, n);
        for p in (0..s.nrows()).filter(|&p| s[p] > tol) {
            let coef = u.col(p).transpose() * &self.e_white_rhs;
            for i in 0..n {
                let scale = coef[i] / s[p];
                for r in 0..len {
                    y[(r, i)] += v[(r, p)] * scale;
                }
            }
        }
        let responses = self.responses(y);
        // E phi_i = h_i has no solution when the horizon is below the observability index;
        // the least-squares solution then misses it by the distance of h_i from the range of
        // E. "Met" is judged by backward error, relative to ||h_i|| + ||E|| ||phi_i||: with an
        // unstable A^ the terms of E phi_i grow like A^T and cancel.
        let last = self.horizon - 1;
        let terminal = &responses.phi_w[last] * self.a + &responses.phi_v[last] * self.c;
        for i in 0..n {
            let miss = terminal.row(i).norm_l2();
            let phi_i = responses.phi_v.iter().map(|p| p.row(i).squared_norm_l2()).sum::<f64>().sqrt();
            if miss > 1e-9 * (1.0 + self.h.col(i).norm_l2() + self.e_norm * phi_i) {
                return Err(Error::HorizonTooShort { horizon: self.horizon });
            }
        }
        Ok(LeastNorm { c_min: responses.response_norm(), responses })
    }

    /// One Clarabel solve of problem (7) at the bound `regularization`. Infeasibility is
    /// reported with `c_min` NaN; the callers know or compute it.
    ///
    /// The program Clarabel sees is reduced further than `y` (module documentation): the
    /// terminal constraint `E_w y_i = rhs_i` (`E_w = E R^{-1}`) is eliminated through the SVD
    /// of `E_w`, `y_i = y0_i + Z z_i` with `y0_i` the least-norm solution and `Z` an orthonormal
    /// basis of the null space, so `||y_i||^2 = ||y0_i||^2 + ||z_i||^2`; and the objective
    /// `||W y_i + o_i||^2 = ||W Z z_i + a_i||^2` (`W = M R^{-1}`, `a_i = W y0_i + o_i`) is
    /// diagonalised by the SVD `W Z = U S V'` in `u_i = V' z_i`, which keeps the norm:
    /// `||S u_i + U' a_i||^2` plus a constant. Clarabel then solves, in the `n (mT - n)` entries
    /// of `u`, a diagonal quadratic objective under one second-order cone `[C; C_min; u]`
    /// (`C_min^2 = constant + sum_i ||y0_i||^2`, the least squared norm); no equality
    /// constraints are left, and the terminal constraint holds to rounding whatever the
    /// solver's tolerance. Its KKT system is the diagonal plus the cone's rank-2 expansion,
    /// where the problem in `y` had `n` dense `mT x mT` blocks and `n^2` dense equality rows.
    fn solve(&self, k: MatRef<'_, f64>, regularization: f64) -> Result<SlsSolution> {
        let (n, m, big_t, len) = (self.n(), self.m(), self.horizon, self.row_len());

        // Objective sum_i ||M phi_i + c_i||^2, with M block lower-triangular Toeplitz:
        // Phi_w,t K + Phi_v,t = A^{t-1} K + Phi_v,t + sum_{s<t} Phi_v,s C A^{t-1-s} K, transposed.
        let cak: Vec<Mat<f64>> = self.ca_pow[..big_t - 1].iter().map(|p| p * k).collect();
        let mmat = Mat::from_fn(len, len, |r, col| {
            let (t, a, s, b) = (r / m, r % m, col / m, col % m);
            match s.cmp(&t) {
                std::cmp::Ordering::Less => cak[t - 1 - s][(b, a)],
                std::cmp::Ordering::Equal if a == b => 1.0,
                _ => 0.0,
            }
        });
        let ak: Vec<Mat<f64>> = self.a_pow[..big_t].iter().map(|p| p * k).collect();
        let offsets = Mat::from_fn(len, n, |r, i| ak[r / m][(i, r % m)]);
        // In y: M phi_i + c_i = W y_i + (c_i - W g_i) with W = M R^{-1}.
        let w_t = solve_rt(self.r.as_ref(), mmat.transpose().to_owned());
        let residual_offsets = offsets - w_t.transpose() * &self.g;

        // E_w' = e_white_t (len x n) = U_e S_e V_e': its range is spanned by the first `rank`
        // columns of U_e, the null space of E_w by the others.
        let svd = self.e_white_t.svd().map_err(|_| Error::Decomposition {
            what: "singular value decomposition of the FIR terminal map".into(),
        })?;
        let (u_e, v_e, s_e) = (svd.U(), svd.V(), svd.S().column_vector());
        let s_max = (0..s_e.nrows()).map(|p| s_e[p]).fold(0.0, f64::max);
        let tol = n.max(len) as f64 * f64::EPSILON * s_max;
        let rank = (0..s_e.nrows()).filter(|&p| s_e[p] > tol).count();
        // y0_i = U_r S_r^{-1} V_r' rhs_i.
        let coef = v_e.subcols(0, rank).transpose() * &self.e_white_rhs;
        let scaled = Mat::from_fn(rank, n, |p, i| coef[(p, i)] / s_e[p]);
        let y0 = u_e.subcols(0, rank) * &scaled;
        if rank < n {
            // Dependent rows: the least-norm point must still meet the constraint, or no
            // response does (Clarabel would report the equalities infeasible).
            let miss = (self.e_white_t.transpose() * &y0 - &self.e_white_rhs).norm_l2();
            let met = miss <= 1e-9 * (1.0 + self.e_white_rhs.norm_l2());
            if !met {
                return Err(Error::Infeasible { regularization, c_min: f64::NAN });
            }
        }
        let least_squared_norm = self.constant + y0.squared_norm_l2();
        let z_basis = u_e.subcols(rank, len - rank);
        let dim = len - rank;
        let vars = n * dim;

        // (W Z)'(W Z) = V_h diag(lambda) V_h' (symmetric eigendecomposition), and
        // a_i = W y0_i + o_i.
        let wz = w_t.transpose() * z_basis;
        let mut hess = wz.transpose() * &wz;
        symmetrize_in_place(&mut hess);
        let evd = hess
            .self_adjoint_eigen(faer::Side::Lower)
            .map_err(|_| Error::Decomposition { what: "eigendecomposition of (W Z)'(W Z)".into() })?;
        let (v_h, lambda) = (evd.U(), evd.S().column_vector());
        let a_off = w_t.transpose() * &y0 + &residual_offsets;
        let projected = v_h.transpose() * (wz.transpose() * &a_off); // dim x n: V_h' (W Z)' a_i

        // Clarabel minimises x'Px / 2 + q'x:
        // ||W Z V_h u_i + a_i||^2 = u_i' diag(lambda) u_i + 2 (V_h' (W Z)' a_i)' u_i + const.
        let p = CscMatrix::new(
            vars,
            vars,
            (0..=vars).collect(),
            (0..vars).collect(),
            (0..vars).map(|x| 2.0 * lambda[x % dim].max(0.0)).collect(),
        );
        let q: Vec<f64> = (0..vars).map(|x| 2.0 * projected[(x % dim, x / dim)]).collect();
        // Constraints A x + s = b: one second-order cone s = [C; C_min; u].
        let n_rows = vars + 2;
        let amat = CscMatrix::new(n_rows, vars, (0..=vars).collect(), (2..n_rows).collect(), vec![-1.0; vars]);
        let mut b = vec![0.0; n_rows];
        b[0] = regularization;
        b[1] = least_squared_norm.sqrt();
        let (u, status, iterations, solve_time) = if vars == 0 {
            // The horizon leaves a single response (the observability index): nothing to
            // optimise, only the bound to check.
            if b[1] > regularization {
                return Err(Error::Infeasible { regularization, c_min: f64::NAN });
            }
            (Vec::new(), SolveStatus::Solved, 0, 0.0)
        } else {
            let cones = [SupportedConeT::SecondOrderConeT(n_rows)];
            let settings = DefaultSettings { verbose: false, ..DefaultSettings::default() };
            let mut solver = DefaultSolver::new(&p, &q, &amat, &b, &cones, settings)
                .map_err(|e| Error::Solver { status: format!("setup failed: {e}"), iterations: 0 })?;
            solver.solve();
            let sol = &solver.solution;
            let status = match sol.status {
                SolverStatus::Solved => SolveStatus::Solved,
                SolverStatus::AlmostSolved => SolveStatus::AlmostSolved,
                SolverStatus::PrimalInfeasible | SolverStatus::AlmostPrimalInfeasible => {
                    return Err(Error::Infeasible { regularization, c_min: f64::NAN })
                }
                other => return Err(Error::Solver { status: format!("{other:?}"), iterations: sol.iterations }),
            };
            (sol.x.clone(), status, sol.iterations, sol.solve_time)
        };
        // u -> z_i = V_h u_i -> y_i = y0_i + Z z_i.
        let u_mat = Mat::from_fn(dim, n, |r, i| u[i * dim + r]);
        let y = y0 + z_basis * (v_h * &u_mat);
        let responses = self.responses(y);
        Ok(SlsSolution {
            objective: responses.deviation_norm(k),
            response_norm: responses.response_norm(),
            responses,
            regularization,
            status,
            iterations,
            solve_time,
        })
    }
}

/// `R^{-1} x` for upper-triangular `R`.
fn solve_r(r: MatRef<'_, f64>, mut x: Mat<f64>) -> Mat<f64> {
    solve_upper_triangular_in_place(r, x.as_mut(), Par::Seq);
    x
}

/// `R^{-T} x` for upper-triangular `R`.
fn solve_rt(r: MatRef<'_, f64>, mut x: Mat<f64>) -> Mat<f64> {
    solve_lower_triangular_in_place(r.transpose(), x.as_mut(), Par::Seq);
    x
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::linalg::{observability_matrix, solve_left, spectral_radius};

    fn mat(rows: &[&[f64]]) -> Mat<f64> {
        Mat::from_fn(rows.len(), rows[0].len(), |i, j| rows[i][j])
    }

    /// The paper's true system (Sec. 6) in innovations form.
    fn paper() -> (Mat<f64>, Mat<f64>, Mat<f64>) {
        (
            mat(&[&[0.8, 1.0, 0.0], &[0.0, 0.9, 1.0], &[0.0, 0.0, 0.9]]),
            mat(&[&[1.0, 0.0, 0.0]]),
            mat(&[&[1.5320], &[0.9401], &[0.1923]]),
        )
    }

    /// Responses of the static gain `L`, truncated: `Phi_w,t = (A - L C)^{t-1}`,
    /// `Phi_v,t = -(A - L C)^{t-1} L`.
    fn static_gain_responses(a: &Mat<f64>, c: &Mat<f64>, l: &Mat<f64>, horizon: usize) -> FirResponses {
        let closed = a - l * c;
        let mut phi_w = vec![Mat::identity(a.nrows(), a.nrows())];
        for t in 1..horizon {
            let next = &phi_w[t - 1] * &closed;
            phi_w.push(next);
        }
        let phi_v = phi_w.iter().map(|w| -(w * l)).collect();
        FirResponses { phi_w, phi_v }
    }

    /// Largest residuals of `Phi_w,1 = I` with the recursion, and of the terminal constraint.
    fn equality_residuals(r: &FirResponses, a: &Mat<f64>, c: &Mat<f64>) -> (f64, f64) {
        let n = a.nrows();
        let mut recursion = (&r.phi_w[0] - Mat::<f64>::identity(n, n)).norm_l2();
        for t in 1..r.phi_w.len() {
            recursion = recursion.max((&r.phi_w[t] - (&r.phi_w[t - 1] * a + &r.phi_v[t - 1] * c)).norm_l2());
        }
        let last = r.phi_w.len() - 1;
        (recursion, (&r.phi_w[last] * a + &r.phi_v[last] * c).norm_l2())
    }

    /// `||[X_w X_v] - [Y_w Y_v]||_H2`.
    fn distance(x: &FirResponses, y: &FirResponses) -> f64 {
        let d = x.phi_w.iter().zip(&y.phi_w).chain(x.phi_v.iter().zip(&y.phi_v));
        d.map(|(p, q)| (p - q).squared_norm_l2()).sum::<f64>().sqrt()
    }

    /// The deadbeat observer gain by Ackermann's formula, `L = A^n O_n^{-1} e_n` (one output):
    /// `(A - L C)^n = 0`, so its responses meet the FIR constraint for every `T >= n`.
    fn deadbeat_gain(a: &Mat<f64>, c: &Mat<f64>) -> Mat<f64> {
        let n = a.nrows();
        let o = observability_matrix(a.as_ref(), c.as_ref(), n);
        let e_n = Mat::from_fn(n, 1, |i, _| if i == n - 1 { 1.0 } else { 0.0 });
        let mut a_n = Mat::<f64>::identity(n, n);
        for _ in 0..n {
            a_n = &a_n * a;
        }
        &a_n * solve_left(o.as_ref(), e_n.as_ref())
    }

    fn assert_solution_identities(sol: &SlsSolution, a: &Mat<f64>, c: &Mat<f64>, k: &Mat<f64>) {
        let (recursion, terminal) = equality_residuals(&sol.responses, a, c);
        assert!(recursion < 1e-12, "recursion residual {recursion:e}");
        assert!(terminal < 1e-8, "terminal residual {terminal:e}");
        assert!(
            sol.response_norm <= sol.regularization * (1.0 + 1e-7),
            "{} > {}",
            sol.response_norm,
            sol.regularization
        );
        assert!((sol.response_norm - sol.responses.response_norm()).abs() < 1e-12 * sol.response_norm);
        assert!((sol.objective - sol.responses.deviation_norm(k.as_ref())).abs() < 1e-12 * (1.0 + sol.objective));
    }

    #[test]
    fn ce_responses_are_optimal_when_feasible() {
        // Theorem 3's remark: feasible CE responses are optimal. rho(A - K C) < 1 makes the
        // truncation (A - K C)^T negligible at T = 60, so the FIR optimum is the CE filter.
        let (a, c, k) = paper();
        let horizon = 60;
        let closed = &a - &k * &c;
        let rho = spectral_radius(closed.as_ref()).unwrap();
        let ce = static_gain_responses(&a, &c, &k, horizon);
        let (_, truncation) = equality_residuals(&ce, &a, &c);
        assert!(rho < 1.0 && truncation < 1e-9, "rho {rho}, truncation {truncation:e}");
        let bound = 10.0_f64.max(1.5 * ce.response_norm());
        let sol = solve_sls(a.as_ref(), c.as_ref(), k.as_ref(), bound, horizon).unwrap();
        assert_solution_identities(&sol, &a, &c, &k);
        assert!(sol.objective < 1e-5, "objective {:e}", sol.objective);
        assert!(sol.response_norm < bound, "the bound is inactive");
        let worst = ce.phi_v.iter().zip(&sol.responses.phi_v).map(|(p, q)| (p - q).norm_l2()).fold(0.0, f64::max);
        assert!(worst < 1e-5, "Phi_v differs from the CE response by {worst:e}");
    }

    #[test]
    fn active_bound_is_met_with_equality() {
        let (a, c, k) = paper();
        let horizon = 30;
        let least = c_min(a.as_ref(), c.as_ref(), horizon).unwrap();
        let ce_norm = static_gain_responses(&a, &c, &k, horizon).response_norm();
        assert!(least.c_min < ce_norm, "C_min {} vs CE norm {ce_norm}", least.c_min);
        let bound = 0.5 * (least.c_min + ce_norm);
        let sol = solve_sls(a.as_ref(), c.as_ref(), k.as_ref(), bound, horizon).unwrap();
        assert_solution_identities(&sol, &a, &c, &k);
        assert!((sol.response_norm - bound).abs() < 1e-6 * bound, "{} vs {bound}", sol.response_norm);
        // Both endpoints of the segment to the minimiser are feasible; the optimum beats them.
        assert!(sol.objective <= least.responses.deviation_norm(k.as_ref()) + 1e-7);
        assert!(sol.objective > 1e-3, "CE is infeasible at this bound, so the objective is positive");
        // Against the exact optimum: the SOCP point is feasible, so it cannot beat it, and it
        // is within Clarabel's default tolerances of it.
        let reference = lagrangian_reference(&a, &c, &k, bound, horizon);
        assert!((reference.response_norm() - bound).abs() < 1e-12 * bound);
        let best = reference.deviation_norm(k.as_ref());
        assert!(sol.objective >= best * (1.0 - 1e-12) && sol.objective - best < 1e-6, "{} vs {best}", sol.objective);
        let worst =
            reference.phi_v.iter().zip(&sol.responses.phi_v).map(|(p, q)| (p - q).norm_l2()).fold(0.0, f64::max);
        assert!(worst < 1e-5, "Phi_v differs from the Lagrangian reference by {worst:e}");
    }

    /// Problem (7) for one row `i` of the responses, as dense affine maps of that row's
    /// `phi` (entry `t m + j` = `Phi_v,t+1[i, j]`), built by running the recursion on unit
    /// vectors rather than from the module's assembly: `(M, c)` of the objective residual,
    /// `(E, e)` of the terminal value, `(W, g)` of all response entries.
    fn row_maps(a: &Mat<f64>, c: &Mat<f64>, k: &Mat<f64>, i: usize, horizon: usize) -> [(Mat<f64>, Mat<f64>); 3] {
        let (n, m) = (a.nrows(), c.nrows());
        let len = m * horizon;
        let eval = |phi: &Mat<f64>| {
            let mut w = Mat::from_fn(1, n, |_, j| if j == i { 1.0 } else { 0.0 });
            let (mut obj, mut all) = (Vec::new(), Vec::new());
            for t in 0..horizon {
                let v = Mat::from_fn(1, m, |_, j| phi[(t * m + j, 0)]);
                let r = &w * k + &v;
                obj.extend((0..m).map(|j| r[(0, j)]));
                all.extend((0..n).map(|j| w[(0, j)]).chain((0..m).map(|j| v[(0, j)])));
                w = &w * a + &v * c;
            }
            [obj, (0..n).map(|j| w[(0, j)]).collect(), all]
        };
        let zero = eval(&Mat::zeros(len, 1));
        let columns: Vec<_> =
            (0..len).map(|p| eval(&Mat::from_fn(len, 1, |r, _| if r == p { 1.0 } else { 0.0 }))).collect();
        std::array::from_fn(|q| {
            let rows = zero[q].len();
            (Mat::from_fn(rows, len, |r, p| columns[p][q][r] - zero[q][r]), Mat::from_fn(rows, 1, |r, _| zero[q][r]))
        })
    }

    /// The solution of problem (7) with an active bound from its Lagrangian: for a multiplier
    /// `mu`, each row minimises `||M phi + c||^2 + mu ||W phi + g||^2` subject to
    /// `E phi + e = 0` (one dense KKT solve); `mu` is bisected until the norm equals `C`.
    fn lagrangian_reference(a: &Mat<f64>, c: &Mat<f64>, k: &Mat<f64>, bound: f64, horizon: usize) -> FirResponses {
        let n = a.nrows();
        let maps: Vec<_> = (0..n).map(|i| row_maps(a, c, k, i, horizon)).collect();
        let solve = |mu: f64| -> (f64, Vec<Mat<f64>>) {
            let mut norm2 = 0.0;
            let mut rows = Vec::new();
            for [(mm, cc), (e, e0), (w, g)] in &maps {
                let len = mm.ncols();
                let hess = mm.transpose() * mm + w.transpose() * w * mu;
                let grad = mm.transpose() * cc + w.transpose() * g * mu;
                let kkt = Mat::from_fn(len + n, len + n, |r, q| match (r < len, q < len) {
                    (true, true) => hess[(r, q)],
                    (true, false) => e[(q - len, r)],
                    (false, true) => e[(r - len, q)],
                    (false, false) => 0.0,
                });
                let rhs = Mat::from_fn(len + n, 1, |r, _| if r < len { -grad[(r, 0)] } else { -e0[(r - len, 0)] });
                let x = solve_left(kkt.as_ref(), rhs.as_ref());
                let phi = Mat::from_fn(len, 1, |r, _| x[(r, 0)]);
                norm2 += (w * &phi + g).squared_norm_l2();
                rows.push(phi);
            }
            (norm2.sqrt(), rows)
        };
        let (mut lo, mut hi) = (0.0, 1.0);
        while solve(hi).0 > bound {
            hi *= 2.0;
        }
        for _ in 0..200 {
            let mid = 0.5 * (lo + hi);
            if solve(mid).0 > bound {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        let rows = solve(hi).1;
        let m = c.nrows();
        let phi_v: Vec<Mat<f64>> = (0..horizon).map(|t| Mat::from_fn(n, m, |i, j| rows[i][(t * m + j, 0)])).collect();
        let mut phi_w = vec![Mat::identity(n, n)];
        for t in 1..horizon {
            let next = &phi_w[t - 1] * a + &phi_v[t - 1] * c;
            phi_w.push(next);
        }
        FirResponses { phi_w, phi_v }
    }

    #[test]
    fn least_norm_minimiser_is_feasible_and_minimal() {
        let (a, c, _) = paper();
        for horizon in [3, 5, 30] {
            let least = c_min(a.as_ref(), c.as_ref(), horizon).unwrap();
            let (recursion, terminal) = equality_residuals(&least.responses, &a, &c);
            assert!(recursion < 1e-12 && terminal < 1e-9, "T = {horizon}: {recursion:e}, {terminal:e}");
            assert!((least.c_min - least.responses.response_norm()).abs() < 1e-14 * least.c_min);
            // The deadbeat responses are feasible, and so is every point of the line through
            // them and the minimiser: the norm along it is smallest at the minimiser.
            let deadbeat = static_gain_responses(&a, &c, &deadbeat_gain(&a, &c), horizon);
            let (_, terminal) = equality_residuals(&deadbeat, &a, &c);
            assert!(terminal < 1e-9, "deadbeat terminal residual {terminal:e}");
            for lambda in [-0.5, -0.01, 0.01, 0.5, 1.0] {
                let mix = |x: &[Mat<f64>], y: &[Mat<f64>]| -> Vec<Mat<f64>> {
                    x.iter().zip(y).map(|(p, q)| p * (1.0 - lambda) + q * lambda).collect()
                };
                let point = FirResponses {
                    phi_w: mix(&least.responses.phi_w, &deadbeat.phi_w),
                    phi_v: mix(&least.responses.phi_v, &deadbeat.phi_v),
                };
                assert!(point.response_norm() >= least.c_min * (1.0 - 1e-14), "T = {horizon}, lambda = {lambda}");
            }
        }
    }

    #[test]
    fn socp_just_above_c_min_reaches_the_minimiser() {
        let (a, c, k) = paper();
        let horizon = 30;
        let least = c_min(a.as_ref(), c.as_ref(), horizon).unwrap();
        let bound = least.c_min * (1.0 + 1e-4);
        let sol = solve_sls(a.as_ref(), c.as_ref(), k.as_ref(), bound, horizon).unwrap();
        assert_solution_identities(&sol, &a, &c, &k);
        assert!((sol.response_norm - bound).abs() < 1e-6 * bound, "{} vs {bound}", sol.response_norm);
        // The squared norm is a quadratic with Hessian >= I around its minimiser over the
        // affine set, so ||Phi - Phi*||_H2^2 <= C^2 - C_min^2.
        let radius = (bound * bound - least.c_min * least.c_min).sqrt();
        let d = distance(&sol.responses, &least.responses);
        assert!(d <= radius * (1.0 + 1e-3), "distance {d:e} > {radius:e}");
    }

    #[test]
    fn policies_below_c_min() {
        let (a, c, k) = paper();
        let least = c_min(a.as_ref(), c.as_ref(), 30).unwrap().c_min;
        let bound = 0.5 * least;
        let opts = |on_infeasible| RobustOptions { regularization: bound, on_infeasible, ..RobustOptions::default() };
        let design = |p| design_robust(a.as_ref(), c.as_ref(), k.as_ref(), &opts(p));

        match design(InfeasiblePolicy::Error) {
            Err(Error::Infeasible { regularization, c_min }) => {
                assert_eq!(regularization, bound);
                assert_eq!(c_min, least);
            }
            other => panic!("expected Infeasible, got {other:?}"),
        }

        let relaxed = design(InfeasiblePolicy::Relax).unwrap();
        assert_eq!(relaxed.c_min, least);
        assert_eq!(relaxed.policy_applied, PolicyApplied::Relaxed { bound: 2.0 * least });
        let sol = relaxed.solution.unwrap();
        assert_eq!(sol.regularization, 2.0 * least);
        assert_solution_identities(&sol, &a, &c, &k);

        let ce = design(InfeasiblePolicy::Ce).unwrap();
        assert_eq!(ce.policy_applied, PolicyApplied::FellBackToCe);
        assert!(ce.solution.is_none());

        // A single solve below C_min fails as infeasible, with C_min, also just below it
        // where the solver stalls rather than certifies.
        for below in [bound, least * (1.0 - 1e-10)] {
            match solve_sls(a.as_ref(), c.as_ref(), k.as_ref(), below, 30) {
                Err(Error::Infeasible { regularization, c_min }) => {
                    assert_eq!(regularization, below);
                    assert!((c_min - least).abs() < 1e-12 * least);
                }
                other => panic!("expected Infeasible at {below}, got {other:?}"),
            }
        }
    }

    #[test]
    fn feasible_bound_applies_no_policy() {
        let (a, c, k) = paper();
        let design = design_robust(a.as_ref(), c.as_ref(), k.as_ref(), &RobustOptions::default()).unwrap();
        assert!(design.c_min <= 10.0);
        assert_eq!(design.policy_applied, PolicyApplied::None);
        let sol = design.solution.unwrap();
        assert_eq!(sol.regularization, 10.0);
        assert_solution_identities(&sol, &a, &c, &k);
    }

    #[test]
    fn horizon_below_observability_index_is_reported_under_every_policy() {
        let (a, c, k) = paper();
        assert!(matches!(c_min(a.as_ref(), c.as_ref(), 2), Err(Error::HorizonTooShort { horizon: 2 })));
        assert!(matches!(
            solve_sls(a.as_ref(), c.as_ref(), k.as_ref(), 10.0, 2),
            Err(Error::HorizonTooShort { horizon: 2 })
        ));
        for on_infeasible in [InfeasiblePolicy::Error, InfeasiblePolicy::Relax, InfeasiblePolicy::Ce] {
            let opts = RobustOptions { horizon: 2, on_infeasible, ..RobustOptions::default() };
            let got = design_robust(a.as_ref(), c.as_ref(), k.as_ref(), &opts);
            assert!(matches!(got, Err(Error::HorizonTooShort { horizon: 2 })), "{on_infeasible}: {got:?}");
        }
        // At the observability index the FIR response is unique (the deadbeat one).
        let least = c_min(a.as_ref(), c.as_ref(), 3).unwrap();
        let deadbeat = static_gain_responses(&a, &c, &deadbeat_gain(&a, &c), 3);
        assert!(distance(&least.responses, &deadbeat) < 1e-10 * least.c_min);
        let opts = RobustOptions { horizon: 3, ..RobustOptions::default() };
        let design = design_robust(a.as_ref(), c.as_ref(), k.as_ref(), &opts).unwrap();
        assert_solution_identities(design.solution.as_ref().unwrap(), &a, &c, &k);
    }

    #[test]
    fn two_output_model_meets_the_identities() {
        let a = mat(&[&[0.7, 0.3, 0.0], &[-0.2, 0.6, 0.4], &[0.1, 0.0, 0.5]]);
        let c = mat(&[&[1.0, 0.0, 0.5], &[0.0, 1.0, -0.3]]);
        let k = mat(&[&[0.4, 0.1], &[0.0, 0.3], &[0.2, -0.1]]);
        assert!(spectral_radius((&a - &k * &c).as_ref()).unwrap() < 1.0);
        let least = c_min(a.as_ref(), c.as_ref(), 30).unwrap();
        let (recursion, terminal) = equality_residuals(&least.responses, &a, &c);
        assert!(recursion < 1e-12 && terminal < 1e-9);
        for bound in [least.c_min * 1.01, 10.0] {
            let sol = solve_sls(a.as_ref(), c.as_ref(), k.as_ref(), bound, 30).unwrap();
            assert_solution_identities(&sol, &a, &c, &k);
            assert!(sol.objective <= least.responses.deviation_norm(k.as_ref()) + 1e-7);
        }
    }

    #[test]
    fn unstable_model_meets_the_identities() {
        // An identified A^ can be unstable (the Riccati path of Sec. 3): the blocks then grow
        // like A^T and must cancel. C_min cannot grow with T, since appending a zero tap to
        // a feasible response keeps it feasible with the same norm.
        let a = mat(&[&[1.13, 1.0, 0.0], &[0.0, 0.96, 0.09], &[0.0, -0.09, 0.96]]);
        let c = mat(&[&[1.0, 0.5, 0.2]]);
        let k = mat(&[&[0.1], &[0.4], &[0.3]]);
        assert!(spectral_radius((&a - &k * &c).as_ref()).unwrap() > 1.0);
        let mut previous = f64::INFINITY;
        for horizon in [3, 10, 30, 100] {
            let least = c_min(a.as_ref(), c.as_ref(), horizon).unwrap();
            assert!(least.c_min <= previous * (1.0 + 1e-12), "T = {horizon}: {} > {previous}", least.c_min);
            previous = least.c_min;
            let opts = RobustOptions { horizon, ..RobustOptions::default() };
            let design = design_robust(a.as_ref(), c.as_ref(), k.as_ref(), &opts).unwrap();
            let sol = design.solution.unwrap();
            assert_solution_identities(&sol, &a, &c, &k);
            assert!(sol.objective <= least.responses.deviation_norm(k.as_ref()) + 1e-7);
        }
    }

    #[test]
    fn options_are_validated() {
        let field = |opts: RobustOptions| match opts.validate() {
            Err(Error::InvalidOption { name, .. }) => name,
            other => panic!("expected InvalidOption, got {other:?}"),
        };
        let base = RobustOptions::default();
        assert!(base.validate().is_ok());
        for bad in [0.0, -1.0, f64::NAN, f64::INFINITY] {
            assert_eq!(field(RobustOptions { regularization: bad, ..base.clone() }), "regularization");
        }
        assert_eq!(field(RobustOptions { horizon: 0, ..base.clone() }), "horizon");
        for bad in [1.0, 0.5, f64::NAN, f64::INFINITY] {
            assert_eq!(field(RobustOptions { relax_factor: bad, ..base.clone() }), "relax_factor");
        }
        let (a, c, k) = paper();
        let bad = RobustOptions { regularization: -1.0, ..base.clone() };
        assert!(matches!(design_robust(a.as_ref(), c.as_ref(), k.as_ref(), &bad), Err(Error::InvalidOption { .. })));
        assert!(matches!(
            solve_sls(a.as_ref(), c.as_ref(), k.as_ref(), f64::NAN, 30),
            Err(Error::InvalidOption { .. })
        ));
        assert!(matches!(c_min(a.as_ref(), c.as_ref(), 0), Err(Error::InvalidOption { .. })));
        let k_wrong = Mat::<f64>::zeros(3, 2);
        assert!(matches!(
            design_robust(a.as_ref(), c.as_ref(), k_wrong.as_ref(), &base),
            Err(Error::Shape { name, .. }) if name == "K"
        ));
        let mut a_nan = a.clone();
        a_nan[(1, 2)] = f64::NAN;
        assert!(matches!(c_min(a_nan.as_ref(), c.as_ref(), 30), Err(Error::NonFinite { .. })));
        let empty = Mat::<f64>::zeros(0, 0);
        assert!(matches!(c_min(empty.as_ref(), c.as_ref(), 30), Err(Error::Shape { .. })));
    }

    #[test]
    fn policy_parses_and_prints() {
        for p in [InfeasiblePolicy::Error, InfeasiblePolicy::Relax, InfeasiblePolicy::Ce] {
            assert_eq!(p.to_string().parse::<InfeasiblePolicy>().unwrap(), p);
        }
        assert_eq!(InfeasiblePolicy::default(), InfeasiblePolicy::Relax);
        assert!(matches!(
            "Relax".parse::<InfeasiblePolicy>(),
            Err(Error::InvalidOption { name, .. }) if name == "on_infeasible"
        ));
    }

    #[test]
    fn fir_filter_impulse_response_is_minus_phi_v() {
        let (a, c, k) = paper();
        let phi_v = static_gain_responses(&a, &c, &k, 4).phi_v;
        // y_0 = 1, y_j = 0 otherwise: x~_k = -Phi_v,k y_0 for k = 1..4, then 0.
        let y = Mat::from_fn(7, 1, |k, _| if k == 0 { 1.0 } else { 0.0 });
        let x = fir_predict_state(&phi_v, y.as_ref());
        assert_eq!(x.shape(), (7, 3));
        for k in 0..7 {
            for i in 0..3 {
                let expected = if (1..=4).contains(&k) { -phi_v[k - 1][(i, 0)] } else { 0.0 };
                assert_eq!(x[(k, i)], expected, "k = {k}, i = {i}");
            }
        }
        // Linearity and time invariance: a delayed, scaled impulse gives the delayed response.
        let y2 = Mat::from_fn(7, 1, |k, _| if k == 2 { -3.0 } else { 0.0 });
        let x2 = fir_predict_state(&phi_v, y2.as_ref());
        for k in 2..7 {
            for i in 0..3 {
                assert!((x2[(k, i)] + 3.0 * x[(k - 2, i)]).abs() < 1e-15);
            }
        }
    }
}
