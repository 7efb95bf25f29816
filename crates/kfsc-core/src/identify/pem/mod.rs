//! Prediction-error refinement of an innovations model (`refine = "pem"`).
//!
//! The one-step predictor of an innovations model (2) over data `y_0 .. y_{T-1}`:
//!
//! ```text
//! x^_{k+1} = (A - K C) x^_k + K y_k,   e_k = y_k - C x^_k,   x^_0 = 0
//! ```
//!
//! Minimised over `theta = (A, C, K)` (`P = n^2 + 2 n m` entries), from the subspace
//! estimate, is the weighted sample mean square
//!
//! ```text
//! V(theta) = (1/N) sum_k e_k' W e_k,   W = R_0^{-1},
//! ```
//!
//! the sum over every sample past a burn-in of each trajectory (each starts at `x^_0 = 0`),
//! `N` the number of terms, and `R_0` the
//! residual covariance of the starting model, so that `V` starts at `m`. For `m = 1` the
//! weight is a constant and `V` is the mean square error; for `m > 1` it is the first
//! Gauss-Newton step of the log-determinant criterion `log det (1/N) sum e_k e_k'` (whose
//! gradient is that of `V` with `W` the current residual covariance's inverse), kept fixed
//! so that the cost of the loop is one function. The result's `R` is the residual covariance
//! `(1/N) sum e_k e_k'` at the optimum.
//!
//! The parametrisation is redundant: a change of state basis `(T^{-1} A T, C T, T^{-1} K)`
//! leaves the predictor's output, hence `V`, unchanged, so `V` is flat along the `n^2`
//! directions of the similarity orbit's tangent space at `theta`,
//!
//! ```text
//! { (A X - X A, C X, -X K) : X in R^{n x n} }.
//! ```
//!
//! Each linearisation therefore works in data-driven local coordinates (DDLC, McKelvey,
//! Helmersson & Ribarits 2004): `theta + Q s` with `Q` (`P x d`) an orthonormal basis of that
//! tangent space's orthogonal complement (from an SVD), `d = 2 n m` for a minimal model. The
//! steps then never move along the orbit, the Gauss-Newton matrix is `d x d` and regular
//! rather than `P x P` with an `n^2`-dimensional null space, and the minimisers are those of
//! the full parametrisation (the gradient is orthogonal to the orbit anyway).
//!
//! Gradient and Gauss-Newton matrix come from the directional sensitivity recursions (exact,
//! not finite differences): with `F = A - K C`, a direction `q = (dA, dC, dK)` (a column of
//! `Q`) and `xi = d x^ / d s_q`,
//!
//! ```text
//! xi_{k+1} = F xi_k + (dA - K dC) x^_k + dK e_k,   d e_k / d s_q = -C xi_k - dC x^_k,
//! grad V = (2/N) sum J_k' W e_k,   H = (2/N) sum J_k' W J_k   (J_k = d e_k / d s).
//! ```
//!
//! The loop is Levenberg-Marquardt: `(H + lambda D) s = -grad V` with `D` the diagonal of
//! `H` (floored at `1e-12` of its largest entry), and the step `Q s`. A step is taken only
//! when `V` decreases and
//! `rho(A - K C) <= max(rho_0, 1 - 10 / T_min)` (`rho_0` the start's, `T_min` the shortest
//! trajectory): stable, with a memory well inside the record, since a nearly cancelled
//! pole-zero pair near the unit circle lowers `V` by a trace and wrecks the filter. So the
//! cost never increases. One linearisation costs about `N (d n (2 n + 3 m) + d^2 m)` flops
//! (the full parametrisation's `P = n^2 + 2 n m` directions would cost
//! `N (P n (n + m) + P^2 m)`); the iterations are capped by [`PemOptions::max_iterations`]
//! and by [`PemOptions::max_work`].

use faer::linalg::solvers::Solve;
use faer::{Mat, MatRef};

use crate::error::{Error, Result};
use crate::linalg::{check_finite, symmetrize};
use crate::model::InnovationsModel;

mod coords;
mod recursion;

use coords::{ddlc_basis, pack, unpack};
use recursion::Problem;

/// Options of the prediction-error refinement.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PemOptions {
    /// Cap on accepted Levenberg-Marquardt steps (default 30).
    pub max_iterations: usize,
    /// Stop when a step lowers `V` by less than `tolerance * V` (default `1e-7`).
    pub tolerance: f64,
    /// Cap on the estimated work, in flops, of the linearisations (default `2e10`, a few
    /// seconds): the iteration cap is lowered to fit it, to zero for models too large.
    pub max_work: f64,
    /// Samples at the start of each trajectory run through the predictor but left out of
    /// `V`, so that the transient of `x^_0 = 0` does not bias the fit (default 0;
    /// [`crate::identify::identify`] uses the past horizon `p`, the samples Algorithm 1's
    /// regression also leaves out).
    pub burn_in: usize,
}

impl Default for PemOptions {
    fn default() -> Self {
        Self { max_iterations: 30, tolerance: 1e-7, max_work: 2e10, burn_in: 0 }
    }
}

/// What the refinement did.
#[derive(Debug, Clone, PartialEq)]
pub struct PemReport {
    /// Accepted Levenberg-Marquardt steps.
    pub iterations: usize,
    /// The iteration cap that applied (the smaller of `max_iterations` and the work cap).
    pub iteration_cap: usize,
    /// Passes over the data (linearisations and trial costs).
    pub evaluations: usize,
    /// `V` at the starting model (`m` by the choice of `W`).
    pub cost_before: f64,
    /// `V` at the result, at most `cost_before`.
    pub cost_after: f64,
    /// `log det` of the residual covariance at the start.
    pub log_det_before: f64,
    /// `log det` of the residual covariance at the result.
    pub log_det_after: f64,
    /// Whether the loop stopped by the tolerance or for want of a descent step (rather than
    /// at the iteration cap).
    pub converged: bool,
}

/// Refines `start` (with `rho(A - K C) < 1`) by minimising the prediction error over the
/// trajectories (each `T_i x m`); returns the refined model and the report.
pub fn refine(
    trajectories: &[MatRef<'_, f64>],
    start: &InnovationsModel,
    options: &PemOptions,
) -> Result<(InnovationsModel, PemReport)> {
    if !(options.tolerance.is_finite() && options.tolerance >= 0.0) {
        return Err(Error::invalid("tolerance", options.tolerance, "a finite number >= 0"));
    }
    if options.max_work.is_nan() || options.max_work < 0.0 {
        return Err(Error::invalid("max_work", options.max_work, "a number >= 0"));
    }
    let (n, m) = (start.n(), start.m());
    if trajectories.is_empty() {
        return Err(Error::invalid("trajectories", "an empty list", "at least one trajectory"));
    }
    for (i, y) in trajectories.iter().enumerate() {
        let name = if trajectories.len() == 1 { "y".to_string() } else { format!("y[{i}]") };
        crate::linalg::check_shape(&name, *y, y.nrows(), m, "T x m (the model's output count)")?;
        check_finite(&name, *y)?;
    }
    let rho = start.rho_closed_loop()?;
    if rho >= 1.0 {
        return Err(Error::invalid("start", format!("a model with rho(A - K C) = {rho}"), "rho(A - K C) < 1"));
    }
    let problem = Problem::new(trajectories, n, m, options.burn_in);
    if problem.counted == 0 {
        return Err(Error::invalid(
            "trajectories",
            "no samples past the burn-in",
            format!("more than burn_in = {} samples", options.burn_in),
        ));
    }
    let mut theta = pack(start.a(), start.c(), start.k());
    let r0 = problem.residual_covariance(&theta);
    let whiten = whitening(r0.as_ref())?;
    let log_det_before = log_det(r0.as_ref())?;
    let mut basis = ddlc_basis(&theta, n, m)?;
    let d = basis.ncols();
    let per_linearisation = problem.counted as f64 * (d * n * (2 * n + 3 * m) + d * d * m + 1) as f64;
    let iteration_cap = options.max_iterations.min((options.max_work / per_linearisation).floor() as usize);

    // The predictor's memory 1 / (1 - rho) must stay well inside the record: a pole of
    // A - K C near the unit circle, nearly cancelled by one of A, barely changes V (the data
    // cannot tell it from a slow drift) but makes a poor filter. Steps beyond
    // rho_max = max(rho_0, 1 - 10 / T_min) are rejected like unstable ones.
    let rho_max = rho.max(1.0 - 10.0 / problem.shortest() as f64).min(1.0 - 1e-9);
    // Without an iteration to take (a model too large for the work cap), only the cost.
    let mut lin = if iteration_cap > 0 {
        problem.linearise(&theta, whiten.as_ref(), basis.as_ref())
    } else {
        Linearisation { cost: problem.cost(&theta, whiten.as_ref()), gradient: Vec::new(), hessian: Mat::zeros(0, 0) }
    };
    let cost_before = lin.cost;
    let mut cost = cost_before;
    let mut evaluations = 1;
    let mut iterations = 0;
    let mut converged = false;
    let mut lambda = 1e-3;
    'outer: while iterations < iteration_cap {
        loop {
            if let Some(step) = lm_step(&lin, basis.as_ref(), lambda) {
                let candidate: Vec<f64> = theta.iter().zip(&step).map(|(t, s)| t + s).collect();
                if candidate.iter().all(|v| v.is_finite()) && problem.spectral_radius(&candidate)? <= rho_max {
                    let trial = problem.cost(&candidate, whiten.as_ref());
                    evaluations += 1;
                    if trial < cost {
                        let decrease = cost - trial;
                        theta = candidate;
                        cost = trial;
                        iterations += 1;
                        lambda = (lambda * 0.2).max(1e-12);
                        if decrease <= options.tolerance * cost {
                            converged = true;
                            break 'outer;
                        }
                        break;
                    }
                }
            }
            lambda *= 10.0;
            if lambda > 1e12 {
                // No step of any length lowers the cost: a (numerically) stationary point.
                converged = true;
                break 'outer;
            }
        }
        if iterations < iteration_cap {
            basis = ddlc_basis(&theta, n, m)?;
            lin = problem.linearise(&theta, whiten.as_ref(), basis.as_ref());
            evaluations += 1;
        }
    }
    let (a, c, k) = unpack(&theta, n, m);
    let r = problem.residual_covariance(&theta);
    let log_det_after = log_det(r.as_ref())?;
    let model = InnovationsModel::new(a, c, k, r)?;
    let report = PemReport {
        iterations,
        iteration_cap,
        evaluations,
        cost_before,
        cost_after: cost,
        log_det_before,
        log_det_after,
        converged,
    };
    Ok((model, report))
}

/// The Levenberg-Marquardt step in full coordinates, `Q s` with
/// `(H + lambda D) s = -g` (`D` the diagonal of `H`, floored at `1e-12` of its largest entry);
/// `None` if the damped matrix is not numerically positive definite.
fn lm_step(lin: &Linearisation, basis: MatRef<'_, f64>, lambda: f64) -> Option<Vec<f64>> {
    let d = basis.ncols();
    let h = &lin.hessian;
    let floor = 1e-12 * (0..d).map(|i| h[(i, i)]).fold(0.0, f64::max).max(f64::MIN_POSITIVE);
    let damped = Mat::from_fn(d, d, |i, j| h[(i, j)] + if i == j { lambda * h[(i, i)].max(floor) } else { 0.0 });
    let llt = damped.llt(faer::Side::Lower).ok()?;
    let s = llt.solve(Mat::from_fn(d, 1, |i, _| -lin.gradient[i]).as_ref());
    let full = basis * &s;
    Some((0..basis.nrows()).map(|p| full[(p, 0)]).collect())
}

/// `U = L^{-1}` for `R_0 = L L'`, so that `||U e||^2 = e' R_0^{-1} e`.
fn whitening(r0: MatRef<'_, f64>) -> Result<Mat<f64>> {
    let m = r0.nrows();
    let llt = symmetrize(r0).llt(faer::Side::Lower).map_err(|_| Error::SingularCovariance {
        what: "residual covariance of the starting model".into(),
        rcond: 0.0,
    })?;
    let l = llt.L().to_owned();
    Ok(crate::linalg::solve_left(l.as_ref(), Mat::<f64>::identity(m, m).as_ref()))
}

fn log_det(r: MatRef<'_, f64>) -> Result<f64> {
    let ev = crate::linalg::symmetric_eigenvalues(r)?;
    Ok(ev.iter().map(|v| v.max(f64::MIN_POSITIVE).ln()).sum())
}

/// The cost, and the gradient and Gauss-Newton matrix in the coordinates of a basis, at one
/// `theta`.
pub(super) struct Linearisation {
    pub(super) cost: f64,
    pub(super) gradient: Vec<f64>,
    pub(super) hessian: Mat<f64>,
}

#[cfg(test)]
mod tests;
