//! Problem (7) as an explicit second-order cone program, solved by Clarabel.
//!
//! Every entry of the responses is a variable, and so is every entry of the deviation
//! `D_t = Phi_w,t K^ + Phi_v,t`. Per row `i` of the responses and tap `t` the variables form
//! one block `[Phi_w,t[i, :], Phi_v,t[i, :], D_t[i, :]]` of `n + 2m` numbers, the blocks
//! ordered by row, then tap, so that the equalities are banded:
//!
//! ```text
//! minimise    sum_t ||D_t||_F^2                                  (P = 2 I on the D entries)
//! subject to  Phi_w,1 = I
//!             Phi_w,t+1 - Phi_w,t A^ - Phi_v,t C^ = 0           t = 1 .. T-1
//!             Phi_w,T A^ + Phi_v,T C^ = 0                       (FIR terminal constraint)
//!             D_t - Phi_w,t K^ - Phi_v,t = 0                    t = 1 .. T     (zero cone)
//!             (C, vec[Phi_w Phi_v]) in the second-order cone    (||[Phi_w Phi_v]||_H2 <= C)
//! ```
//!
//! With `k = None` the same equalities and the objective `sum_t ||Phi_w,t||^2 + ||Phi_v,t||^2`
//! without the cone give the least-norm problem of `C_min` (used by the unit tests only:
//! production takes `C_min` from the exact recursion for both solvers).
//!
//! The multiplier of the squared bound, `mu` of the Lagrangian in the module documentation,
//! is recovered from the cone's dual `z_0` (the weight of `||Phi|| <= C`): stationarity gives
//! `z_0 Phi / ||Phi|| = 2 mu Phi`, so `mu = z_0 / (2 C)` at an active bound.
//!
//! The formulation has `n (n + 2m) T` variables and does not use that the `n` rows share
//! their matrices, so it is far slower than the recursion: at `n = 50, m = 10, T = 30`,
//! 14 s at the production tolerances 1e-9 (22 s at 1e-11) against 0.04 to 0.07 s.
//! [`MAX_RESPONSE_ENTRIES`] caps its size.

use clarabel::algebra::CscMatrix;
use clarabel::solver::{DefaultSettings, DefaultSolver, IPSolver, SolverStatus, SupportedConeT};
use faer::{Mat, MatRef};

use crate::error::{Error, Result};

use super::{FirResponses, SolveStatus};

/// Largest `n (n + m) T` (entries of the responses) the Clarabel solver accepts. At
/// `n = 50, m = 10, T = 30` (90 000 entries) Clarabel takes about 14 s, 29 s at `T = 60`
/// (180 000 entries); the limit keeps a solve within about half a minute and its sparse
/// factorisation within memory.
pub const MAX_RESPONSE_ENTRIES: usize = 200_000;

/// Clarabel's feasibility and gap tolerances, a decade below its defaults (1e-8): the
/// verification of `sls/verify.rs` asks 1e-9 of the equalities and the bound. Tighter
/// (1e-10, 1e-11) ends most active-bound solves as `AlmostSolved` on the test models.
const TOL: f64 = 1e-9;

/// [`Error::InvalidOption`] naming `solver` when the explicit formulation of an
/// `n`-state, `m`-output model on `horizon` taps exceeds [`MAX_RESPONSE_ENTRIES`].
pub(super) fn check_size(n: usize, m: usize, horizon: usize) -> Result<()> {
    let entries = n.checked_add(m).and_then(|w| w.checked_mul(n)).and_then(|e| e.checked_mul(horizon));
    match entries {
        Some(e) if e <= MAX_RESPONSE_ENTRIES => Ok(()),
        _ => Err(Error::invalid(
            "solver",
            "clarabel",
            format!(
                "\"structured\" for this size: the explicit SOCP has n (n + m) T = {n} x {} x {horizon} response \
                 entries, above the limit {MAX_RESPONSE_ENTRIES} of the Clarabel solver",
                n + m
            ),
        )),
    }
}

/// Clarabel's answer, before verification.
pub(super) struct Explicit {
    pub responses: FirResponses,
    pub status: SolveStatus,
    pub iterations: u32,
    /// `mu = z_0 / (2 C)` (0 without a bound).
    pub multiplier: f64,
    /// Clarabel's primal minus dual objective (of the squared objective), at least 0.
    pub duality_gap: f64,
}

/// Solves the explicit formulation (module documentation): problem (7) at `bound` when `k`
/// is given, the least-norm problem (bound ignored) when not.
///
/// Errors: [`Error::Solver`] with Clarabel's status unless it is `Solved` or `AlmostSolved`
/// (reported as [`SolveStatus::AlmostSolved`]), or when Clarabel rejects the data.
pub(super) fn solve_explicit(
    a: MatRef<'_, f64>,
    c: MatRef<'_, f64>,
    k: Option<MatRef<'_, f64>>,
    bound: f64,
    horizon: usize,
) -> Result<Explicit> {
    let (n, m) = (a.nrows(), c.nrows());
    let md = if k.is_some() { m } else { 0 };
    let blk = n + m + md;
    let var = |i: usize, t: usize| (i * horizon + t) * blk;
    let vars = n * horizon * blk;
    // Nonzeros: per row and tap n (n + m) + n of the recursion, m (n + 2) of the deviation.
    let nnz = n * horizon * (n * (n + m + 1) + md * (n + 2)) + n * n + vars;
    let (mut ri, mut ci, mut vals) = (Vec::with_capacity(nnz), Vec::with_capacity(nnz), Vec::with_capacity(nnz));
    let mut b = Vec::with_capacity(n * horizon * (n + md) + n * n + vars + 1);
    let mut row = 0;
    let mut push = |r: usize, col: usize, v: f64| {
        ri.push(r);
        ci.push(col);
        vals.push(v);
    };
    for i in 0..n {
        // Phi_w,1[i, :] = e_i'.
        for j in 0..n {
            push(row, var(i, 0) + j, 1.0);
            b.push(if i == j { 1.0 } else { 0.0 });
            row += 1;
        }
        for t in 0..horizon {
            // Phi_w,t+1 - Phi_w,t A - Phi_v,t C = 0; at t + 1 = T the terminal constraint.
            for j in 0..n {
                if t + 1 < horizon {
                    push(row, var(i, t + 1) + j, 1.0);
                }
                for q in 0..n {
                    push(row, var(i, t) + q, -a[(q, j)]);
                }
                for l in 0..m {
                    push(row, var(i, t) + n + l, -c[(l, j)]);
                }
                b.push(0.0);
                row += 1;
            }
            if let Some(k) = k {
                // D_t - Phi_w,t K - Phi_v,t = 0.
                for j in 0..m {
                    push(row, var(i, t) + n + m + j, 1.0);
                    for q in 0..n {
                        push(row, var(i, t) + q, -k[(q, j)]);
                    }
                    push(row, var(i, t) + n + j, -1.0);
                    b.push(0.0);
                    row += 1;
                }
            }
        }
    }
    let zero_rows = row;
    let mut cones = vec![SupportedConeT::ZeroConeT(zero_rows)];
    if k.is_some() {
        // s = b - A x = (C, vec[Phi_w Phi_v]) in the second-order cone.
        b.push(bound);
        row += 1;
        for x in (0..vars).filter(|x| x % blk < n + m) {
            push(row, x, -1.0);
            b.push(0.0);
            row += 1;
        }
        cones.push(SupportedConeT::SecondOrderConeT(row - zero_rows));
    }
    // The objective 1/2 x' P x: the squared deviation, or the squared norm without K.
    let penalised: Vec<usize> = (0..vars).filter(|x| (x % blk >= n + m) == k.is_some()).collect();
    let twos = vec![2.0; penalised.len()];
    let p = CscMatrix::new_from_triplets(vars, vars, penalised.clone(), penalised, twos);
    let amat = CscMatrix::new_from_triplets(row, vars, ri, ci, vals);
    let q = vec![0.0; vars];
    let settings = DefaultSettings {
        verbose: false,
        tol_gap_abs: TOL,
        tol_gap_rel: TOL,
        tol_feas: TOL,
        ..DefaultSettings::default()
    };
    let mut solver = DefaultSolver::new(&p, &q, &amat, &b, &cones, settings)
        .map_err(|e| Error::Solver { status: format!("Clarabel rejected problem (7): {e}"), iterations: 0 })?;
    solver.solve();
    let sol = &solver.solution;
    let status = match sol.status {
        SolverStatus::Solved => SolveStatus::Solved,
        SolverStatus::AlmostSolved => SolveStatus::AlmostSolved,
        other => {
            return Err(Error::Solver { status: format!("Clarabel: {other:?}"), iterations: sol.iterations });
        }
    };
    let x = &sol.x;
    let phi_w = (0..horizon).map(|t| Mat::from_fn(n, n, |i, j| x[var(i, t) + j])).collect();
    let phi_v = (0..horizon).map(|t| Mat::from_fn(n, m, |i, j| x[var(i, t) + n + j])).collect();
    let multiplier = if k.is_some() { (sol.z[zero_rows] / (2.0 * bound)).max(0.0) } else { 0.0 };
    Ok(Explicit {
        responses: FirResponses { phi_w, phi_v },
        status,
        iterations: sol.iterations,
        multiplier,
        duality_gap: (sol.obj_val - sol.obj_val_dual).max(0.0),
    })
}
