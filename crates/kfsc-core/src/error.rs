//! The one error type of kfsc-core.
//!
//! Variants fall in two classes, told apart by [`Error::is_input_error`]: problems with
//! what the caller passed (shapes, values, options, too little data), and algorithmic
//! failures of well-formed input (no stabilizing Riccati solution, an infeasible or
//! failed convex program). The CLI maps the first class to exit code 2, the second to 1.

use thiserror::Error;

/// Result alias used throughout kfsc-core.
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// Everything that can go wrong in kfsc-core.
#[derive(Debug, Clone, PartialEq, Error)]
#[non_exhaustive]
pub enum Error {
    /// A matrix or array has the wrong shape.
    #[error("`{name}` has shape {got}, expected {expected}")]
    Shape {
        /// The argument or key.
        name: String,
        /// The expected shape, in words (for example `3 x 3 (n x n)`).
        expected: String,
        /// The shape that was passed.
        got: String,
    },
    /// A value is NaN or infinite.
    #[error("`{name}` contains a non-finite value ({value}) at {location}; all entries must be finite")]
    NonFinite {
        /// The argument or key.
        name: String,
        /// The offending value as printed.
        value: String,
        /// Where it is (for example `row 3, column 1`).
        location: String,
    },
    /// A matrix that must be symmetric is not.
    #[error("`{name}` must be symmetric; entries ({i}, {j}) and ({j}, {i}) differ by {difference:e}")]
    NotSymmetric {
        /// The argument or key.
        name: String,
        /// Row of the worst asymmetry (0-based).
        i: usize,
        /// Column of the worst asymmetry (0-based).
        j: usize,
        /// The absolute difference.
        difference: f64,
    },
    /// A covariance that must be positive definite is not.
    #[error("`{name}` must be positive definite; its smallest eigenvalue is {min_eigenvalue:e}")]
    NotPositiveDefinite {
        /// The argument or key.
        name: String,
        /// Its smallest eigenvalue.
        min_eigenvalue: f64,
    },
    /// A covariance that must be positive semidefinite is not.
    #[error("`{name}` must be positive semidefinite; its smallest eigenvalue is {min_eigenvalue:e}")]
    NotPositiveSemidefinite {
        /// The argument or key.
        name: String,
        /// Its smallest eigenvalue.
        min_eigenvalue: f64,
    },
    /// An option or parameter has an invalid value.
    #[error("invalid `{name}` = {value}: expected {expected}")]
    InvalidOption {
        /// The option.
        name: String,
        /// The value that was passed.
        value: String,
        /// What is allowed, in words.
        expected: String,
    },
    /// The data are too short for the requested horizons.
    #[error(
        "too few samples: {samples} time steps give N = {columns} regression columns for past = {past}, \
         future = {future}, but at least {needed} columns (m * past) are needed; use at least {min_samples} samples \
         or shorter horizons"
    )]
    TooFewSamples {
        /// Samples supplied (in total over trajectories).
        samples: usize,
        /// Regression columns they give.
        columns: usize,
        /// Past horizon.
        past: usize,
        /// Future horizon.
        future: usize,
        /// Columns needed.
        needed: usize,
        /// Samples needed (for one trajectory).
        min_samples: usize,
    },
    /// The requested order does not fit the horizons.
    #[error("order n = {order} is invalid for m = {outputs}, past = {past}, future = {future}: {reason}")]
    OrderTooLarge {
        /// Requested order.
        order: usize,
        /// Output dimension.
        outputs: usize,
        /// Past horizon.
        past: usize,
        /// Future horizon.
        future: usize,
        /// Which bound failed.
        reason: String,
    },
    /// A sample covariance is singular (constant or zero data, or too few columns).
    #[error("the {what} is singular (reciprocal condition number {rcond:e}); constant, zero or collinear data cannot be identified")]
    SingularCovariance {
        /// Which covariance.
        what: String,
        /// Its reciprocal condition number.
        rcond: f64,
    },
    /// The Riccati equation has no stabilizing solution because a closed-loop eigenvalue
    /// of the pencil lies on the unit circle.
    #[error(
        "no stabilizing Riccati solution: eigenvalue {re:.6}{im:+.6}i has modulus {modulus:.10}, on the unit circle \
         (Lemma 5: a stabilizing solution exists iff A - S R^-1 C has no eigenvalue on the unit circle and (A, C) is detectable)"
    )]
    NoStabilizingSolution {
        /// Real part of the offending eigenvalue.
        re: f64,
        /// Imaginary part.
        im: f64,
        /// Its modulus.
        modulus: f64,
    },
    /// `(A, C)` is not detectable: an unstable mode is invisible in the output.
    #[error("(A, C) is not detectable: the unobservable mode {re:.6}{im:+.6}i has modulus {modulus:.6} >= 1, so no stabilizing filter exists")]
    NotDetectable {
        /// Real part of the mode.
        re: f64,
        /// Imaginary part.
        im: f64,
        /// Its modulus.
        modulus: f64,
    },
    /// A computed solution failed its own verification (residual, symmetry, stability).
    #[error("{what} failed verification: {detail}")]
    Verification {
        /// Which routine.
        what: String,
        /// What failed, with the number.
        detail: String,
    },
    /// A dense factorisation did not converge.
    #[error("{what} did not converge")]
    Decomposition {
        /// Which factorisation.
        what: String,
    },
    /// The FIR horizon is below the observability index: the terminal constraint of
    /// problem (7) has no solution and `C_min` is infinite. (Also when `(A^, C^)` has an
    /// unobservable mode away from 0, which no horizon can meet.)
    #[error(
        "horizon {horizon} too short: no FIR response meets the terminal constraint Phi_w,T A + Phi_v,T C = 0 \
         (C_min is infinite); use a horizon of at least the observability index of (A^, C^) \
         (if (A^, C^) has an unobservable mode away from 0, no horizon suffices)"
    )]
    HorizonTooShort {
        /// The horizon.
        horizon: usize,
    },
    /// The response bound `C` is below the least achievable `C_min`.
    #[error(
        "problem (7) is infeasible: regularization C = {regularization} is below C_min = {c_min:.6}, \
         the smallest achievable ||[Phi_w Phi_v]||_H2; use C >= C_min or the `relax` policy"
    )]
    Infeasible {
        /// The bound that was asked for.
        regularization: f64,
        /// The least achievable bound.
        c_min: f64,
    },
    /// A request needs more memory than the budget ([`crate::budget`]).
    #[error(
        "{what} would need {}, over the memory budget of {} ({origin}); reduce {argument}, \
         or set KFSC_MEMORY_LIMIT (bytes, or 64G) if the machine has more",
        crate::budget::human_needed(*.needed),
        crate::budget::human(*.budget)
    )]
    OverBudget {
        /// What was asked for.
        what: String,
        /// Bytes it would need (`None`: more than 2^64).
        needed: Option<u64>,
        /// The budget in bytes.
        budget: u64,
        /// Where the budget came from.
        origin: &'static str,
        /// Which argument to change.
        argument: String,
    },
    /// A simulation left the finite numbers (an unstable `A`, or an absurd scale).
    #[error(
        "the simulation of `{name}` produced a non-finite value at step {step} (rho(A) = {rho:.6}); \
         an unstable system grows without bound: simulate fewer samples or a stable system"
    )]
    Diverged {
        /// What was simulated.
        name: String,
        /// The first step with a non-finite value.
        step: usize,
        /// Spectral radius of `A`.
        rho: f64,
    },
    /// The solver of problem (7) stopped without a solution: the structured solver's
    /// multiplier search did not converge, or Clarabel ended with a status other than
    /// solved or almost solved.
    #[error("the solver of problem (7) stopped without a solution after {iterations} iterations: {status}")]
    Solver {
        /// What stopped it: the multiplier search's state, or Clarabel's status as printed.
        status: String,
        /// Iterations taken.
        iterations: u32,
    },
    /// Missing entries leave too few complete Hankel windows for identification.
    #[error(
        "too few complete windows: missing entries in {rows_with_gaps} rows leave {kept} of {total} Hankel columns \
         (windows of past + future = {window} consecutive complete rows), but at least {needed} (m * past) are needed; \
         use shorter horizons or a record with fewer gaps"
    )]
    TooFewCompleteWindows {
        /// Columns kept.
        kept: usize,
        /// Columns without gaps.
        total: usize,
        /// Columns needed.
        needed: usize,
        /// Rows with a missing entry.
        rows_with_gaps: usize,
        /// Window length `p + f`.
        window: usize,
    },
    /// A measured input is not persistently exciting of the order identification needs.
    #[error(
        "input `{name}` is not persistently exciting of order {order}: the covariance of its windows of {order} \
         samples has rank {rank}, but {needed} is needed (a constant or a single sinusoid is not enough; use a \
         richer input, such as white noise or a PRBS, or shorter horizons)"
    )]
    InsufficientExcitation {
        /// The input (`u`, or `u column j`).
        name: String,
        /// The order of persistence of excitation needed (`past + future`).
        order: usize,
        /// The numerical rank found.
        rank: usize,
        /// The rank needed (`m_u (past + future)`, or `past + future` for one column).
        needed: usize,
    },
}

impl Error {
    /// Whether the error is the caller's input (exit code 2), rather than an
    /// algorithmic failure on valid input (exit code 1).
    pub fn is_input_error(&self) -> bool {
        matches!(
            self,
            Error::Shape { .. }
                | Error::NonFinite { .. }
                | Error::NotSymmetric { .. }
                | Error::NotPositiveDefinite { .. }
                | Error::NotPositiveSemidefinite { .. }
                | Error::InvalidOption { .. }
                | Error::TooFewSamples { .. }
                | Error::OrderTooLarge { .. }
                | Error::SingularCovariance { .. }
                | Error::OverBudget { .. }
                | Error::Diverged { .. }
                | Error::TooFewCompleteWindows { .. }
                | Error::InsufficientExcitation { .. }
        )
    }

    /// Shorthand for an [`Error::InvalidOption`].
    pub fn invalid(name: impl Into<String>, value: impl ToString, expected: impl Into<String>) -> Self {
        Error::InvalidOption { name: name.into(), value: value.to_string(), expected: expected.into() }
    }
}
