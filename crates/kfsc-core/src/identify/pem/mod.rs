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
//! tangent space's orthogonal complement (from a column-pivoted QR), `d = 2 n m` for a minimal model. The
//! steps then never move along the orbit, the Gauss-Newton matrix is `d x d` and regular
//! rather than `P x P` with an `n^2`-dimensional null space, and the minimisers are those of
//! the full parametrisation (the gradient is orthogonal to the orbit anyway).
//!
//! Gradient and Gauss-Newton matrix come from the directional sensitivity recursions (exact,
//! not finite differences, `pem/recursion.rs`): with `F = A - K C`, a direction
//! `q = (dA, dC, dK)` (a column of `Q`) and `xi = d x^ / d s_q`,
//!
//! ```text
//! xi_{k+1} = F xi_k + (dA - K dC) x^_k + dK e_k,   d e_k / d s_q = -C xi_k - dC x^_k,
//! grad V = (2/N) sum J_k' W e_k,   H = (2/N) sum J_k' W J_k   (J_k = d e_k / d s),
//! ```
//!
//! one pass over the data, about `N (d n (2 n + 3 m) + d^2 m)` flops (the full
//! parametrisation's `P = n^2 + 2 n m` directions would cost `N (P n (n + m) + P^2 m)`).
//! Where it is cheaper, the same cost and derivatives come instead from the quadratic form of
//! `pem/lagged.rs`: `e_t` is a linear filter `y_t - sum_k h_k y_{t-k}` of the past outputs, so with
//! the exact lagged sample products of the data, computed once, an iteration costs
//! `O(L d m n (n + m) + (d + 1) m (L m)^2)` for `L` lags, independent of `T`. The truncation
//! at `L` is chosen per model for a relative error of `V` of about `2e-10`, and the result's
//! `V` is checked against the exact recursion (else the loop continues with it).
//!
//! The loop is Levenberg-Marquardt: `(H + mu D) s = -grad V` with `D` the diagonal of
//! `H` (floored at `1e-12` of its largest entry), and the step `Q s`; `mu` follows the gain
//! ratio of the actual to the predicted decrease (Nielsen 1999). When that ratio is outside
//! `[0.75, 1.25]` the step's length is corrected once: the minimiser `a` of the parabola
//! through `V`, the slope `g' s` and the trial `V(theta + s)` (within `[0.1, 4]`) is costed
//! and kept if lower. A step is taken only
//! when `V` decreases and
//! `rho(A - K C) <= max(rho_0, 1 - 10 / T_min)` (`rho_0` the start's, `T_min` the shortest
//! trajectory): stable, with a memory well inside the record, since a nearly cancelled
//! pole-zero pair near the unit circle lowers `V` by a trace and wrecks the filter. So the
//! cost never increases (the reported costs are the exact recursion's). The iterations are
//! capped by [`PemOptions::max_iterations`] and by [`PemOptions::max_work`] (charged at the
//! exact recursion's cost).
//!
//! The loop stops when a step's decrease of `V` falls below `tolerance * V`, or when the
//! undamped Gauss-Newton model's predicted decrease (what is left to gain) falls below
//! `tolerance * V` (numerical) or below `statistical_tolerance / N` (`N` the counted
//! residuals). The second is the statistical
//! resolution of the record: with `W = R_0^{-1}`, `N (V_1 - V_2)` is about the
//! likelihood-ratio statistic `2 (log L_2 - log L_1)` of Gaussian innovations, whose sampling
//! spread is `sqrt(2 d)` (`d = 2 n m`). A remaining gain of `0.03` of those units is small
//! against the refined model's own expected excess error (about `d` units, Akaike's FPE); on
//! fresh seeds of the accuracy benchmark's systems this stop halves the evaluations at
//! `T = 500` with the same distribution of `J_output` (docs/accuracy.md, "Tails at small
//! T"). After an accepted step of trusted length the statistical threshold is also applied
//! to an estimate of the next prediction, `|1 - gain| pred_step + (pred_full - pred_step)`,
//! which saves the confirming linearisation (docs/method-notes.md).
//!
//! With measured inputs ([`refine_with_inputs`], `pem/inputs.rs`) the predictor is
//! `x^_{k+1} = (A - K C) x^_k + (B - K D) u_k + K y_k`, `e_k = y_k - C x^_k - D u_k`, over
//! `theta = (A, C, K, B, D)` (`D` not a parameter without feedthrough, so it stays 0), the
//! orbit's tangent `(A X - X A, C X, -X K, -X B, 0)`, `d = 2 n m + n m_u (+ m m_u)`, and the
//! same loop, stability rule and work cap; the lagged form over the joint samples `[u; y]`
//! (`pem/lagged_inputs.rs`) where it is the cheaper. The output-only path (`m_u = 0`) is
//! unchanged: it never enters `pem/inputs.rs` or `pem/lagged_inputs.rs`.

use faer::linalg::solvers::Solve;
use faer::{Mat, MatRef};

use crate::error::{Error, Result};
use crate::linalg::{check_finite, symmetrize};
use crate::model::InnovationsModel;

pub(crate) mod consistency;
mod coords;
mod inputs;
mod lagged;
mod lagged_inputs;
mod recursion;
mod units;

pub use consistency::ConsistencyCheck;
#[cfg(test)]
use coords::ddlc_basis;
use coords::{pack, unpack};
use lagged::Lagged;
use recursion::Problem;

/// Options of the prediction-error refinement.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PemOptions {
    /// Cap on accepted Levenberg-Marquardt steps (default 30).
    pub max_iterations: usize,
    /// Stop when a step lowers `V` by less than `tolerance * V`, or when the undamped
    /// Gauss-Newton model predicts less than that (default `1e-7`).
    pub tolerance: f64,
    /// Also stop when the undamped Gauss-Newton model predicts that less than this is left to
    /// gain in `N V` (`N` the counted residuals; default `0.03`, `0` for the numerical
    /// tolerance alone). With `V` normalised by `R_0`, `N dV` is about twice
    /// the change of the Gaussian log-likelihood, the scale of the likelihood-ratio statistic
    /// (spread `sqrt(2 d)`, `d = 2 n m`): what is left to gain is then far below what the data
    /// resolve, and further steps move along directions the record does not determine.
    pub statistical_tolerance: f64,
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
        Self { max_iterations: 30, tolerance: 1e-7, statistical_tolerance: 0.03, max_work: 2e10, burn_in: 0 }
    }
}

/// What the refinement did.
#[derive(Debug, Clone, PartialEq)]
pub struct PemReport {
    /// Accepted Levenberg-Marquardt steps.
    pub iterations: usize,
    /// The iteration cap that applied (the smaller of `max_iterations` and the work cap).
    pub iteration_cap: usize,
    /// Linearisations and trial costs (each a pass over the data by the exact recursions,
    /// or an evaluation of the lagged form).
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
    /// The consistency check of [`crate::identify::refine_identified`] ([`ConsistencyCheck`]):
    /// `None` from [`refine`] itself, with measured inputs, and when the start model has
    /// `rho(A) >= 1`. When it did not accept the result, the identification returned the
    /// start model (the costs above are still the refinement's).
    pub check: Option<ConsistencyCheck>,
}

/// Refines `start` (with `rho(A - K C) < 1`) by minimising the prediction error over the
/// trajectories (each `T_i x m`); returns the refined model and the report.
pub fn refine(
    trajectories: &[MatRef<'_, f64>],
    start: &InnovationsModel,
    options: &PemOptions,
) -> Result<(InnovationsModel, PemReport)> {
    if start.inputs() > 0 {
        return Err(Error::invalid(
            "start",
            format!("a model with {} inputs", start.inputs()),
            "an output-only model (with inputs use refine_with_inputs)",
        ));
    }
    refine_with(trajectories, start, options, true)
}

/// [`refine`] for a model with measured inputs (`start` with `B`, `D`; `u_i` the `T_i x m_u`
/// inputs that drove the outputs `y_i`): the predictor of `pem/inputs.rs` over
/// `theta = (A, C, K, B, D)`, with `D` held at 0 unless `feedthrough`; the lagged form of
/// `pem/lagged_inputs.rs` where it is the cheaper, as without inputs. The loop runs on the
/// inputs scaled per channel by powers of two towards a unit root mean square
/// (`pem/units.rs`, exact), so that its path does not depend on the inputs' units beyond a
/// factor of two.
pub fn refine_with_inputs(
    trajectories: &[MatRef<'_, f64>],
    inputs: &[MatRef<'_, f64>],
    start: &InnovationsModel,
    feedthrough: bool,
    options: &PemOptions,
) -> Result<(InnovationsModel, PemReport)> {
    let mu = start.inputs();
    if mu == 0 {
        return Err(Error::invalid("start", "a model without inputs", "a model with B, D (without inputs use refine)"));
    }
    if !feedthrough && start.d().norm_max() != 0.0 {
        return Err(Error::invalid(
            "start",
            format!("a model with D != 0 (max |D| = {:e})", start.d().norm_max()),
            "D = 0 when feedthrough = false",
        ));
    }
    if inputs.len() != trajectories.len() {
        return Err(Error::invalid(
            "inputs",
            format!("{} input matrices for {} output trajectories", inputs.len(), trajectories.len()),
            "one input matrix per output trajectory",
        ));
    }
    for (i, (u, y)) in inputs.iter().zip(trajectories).enumerate() {
        let name = if inputs.len() == 1 { "u".to_string() } else { format!("u[{i}]") };
        crate::linalg::check_shape(
            &name,
            *u,
            y.nrows(),
            mu,
            "T x m_u (a row per output row, the model's input count)",
        )?;
        check_finite(&name, *u)?;
    }
    // The loop runs with the inputs scaled towards a unit root mean square by powers of two
    // (`pem/units.rs`; a scale of 1 leaves a channel as it is, bit for bit).
    let su = units::input_scales(inputs, mu);
    let u = units::scaled(inputs, &su);
    let u_refs: Vec<MatRef<'_, f64>> = u.iter().map(|x| x.as_ref()).collect();
    let start_scaled = units::in_input_units(start, &su)?;
    let (model, report) = refine_general(trajectories, Some((&u_refs, feedthrough)), &start_scaled, options, true)?;
    Ok((units::in_input_units(&model, &units::reciprocal(&su))?, report))
}

/// [`refine`], with the lagged form ([`lagged`]) where it is the cheaper or, for
/// `lagged_form = false`, the exact recursions throughout (a reference for the tests).
fn refine_with(
    trajectories: &[MatRef<'_, f64>],
    start: &InnovationsModel,
    options: &PemOptions,
    lagged_form: bool,
) -> Result<(InnovationsModel, PemReport)> {
    refine_general(trajectories, None, start, options, lagged_form)
}

/// The refinement, output-only (`inputs = None`: exactly the path of [`refine_with`]) or with
/// the inputs and whether `D` is a parameter.
fn refine_general(
    trajectories: &[MatRef<'_, f64>],
    inputs: Option<(&[MatRef<'_, f64>], bool)>,
    start: &InnovationsModel,
    options: &PemOptions,
    lagged_form: bool,
) -> Result<(InnovationsModel, PemReport)> {
    if !(options.tolerance.is_finite() && options.tolerance >= 0.0) {
        return Err(Error::invalid("tolerance", options.tolerance, "a finite number >= 0"));
    }
    if !(options.statistical_tolerance.is_finite() && options.statistical_tolerance >= 0.0) {
        return Err(Error::invalid("statistical_tolerance", options.statistical_tolerance, "a finite number >= 0"));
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
    let problem = match inputs {
        None => Problem::new(trajectories, n, m, options.burn_in),
        Some((u, feedthrough)) => Problem::with_inputs(trajectories, u, n, m, feedthrough, options.burn_in),
    };
    let layout = problem.layout;
    if problem.counted == 0 {
        return Err(Error::invalid(
            "trajectories",
            "no samples past the burn-in",
            format!("more than burn_in = {} samples", options.burn_in),
        ));
    }
    let theta0 = if layout.mu > 0 {
        layout.pack(start.a(), start.c(), start.k(), start.b(), start.d())
    } else {
        pack(start.a(), start.c(), start.k())
    };
    let (r0, x_rms) = problem.residual_covariance_and_state_rms(&theta0);
    let whiten = whitening(r0.as_ref())?;
    let log_det_before = log_det(r0.as_ref())?;
    // V at the start, exactly: tr(U R_0 U') = m up to rounding.
    let cost_before = weighted_trace(whiten.as_ref(), r0.as_ref());
    let d = layout.ddlc_dimension();
    let mu = layout.mu;
    // With inputs, the sensitivities' forcing also acts on u_k and the Jacobian rows take
    // U dD u_k: d (2 n mu + m mu) more per sample (zero without inputs).
    let exact_per_linearisation =
        problem.counted as f64 * (d * n * (2 * n + 3 * m) + d * mu * (2 * n + m) + d * d * m + 1) as f64;
    let iteration_cap = options.max_iterations.min((options.max_work / exact_per_linearisation).floor() as usize);
    // The predictor's memory 1 / (1 - rho) must stay well inside the record: a pole of
    // A - K C near the unit circle, nearly cancelled by one of A, barely changes V (the data
    // cannot tell it from a slow drift) but makes a poor filter. Steps beyond
    // rho_max = max(rho_0, 1 - 10 / T_min) are rejected like unstable ones.
    let rho_max = rho.max(1.0 - 10.0 / problem.shortest() as f64).min(1.0 - 1e-9);
    let stop = Stop { relative: options.tolerance, absolute: options.statistical_tolerance / problem.counted as f64 };
    let mut eval = Evaluator::new(&problem, whiten.as_ref(), &theta0, x_rms, d, exact_per_linearisation);
    if !lagged_form {
        eval.lagged = None;
    }
    let mut state = Loop { theta: theta0.clone(), cost: cost_before, iterations: 0, evaluations: 1, converged: false };
    if iteration_cap > 0 {
        state.cost = eval.cost(&state.theta)?;
        run_lm(&mut state, &mut eval, iteration_cap, stop, rho_max)?;
    }
    let mut r = problem.residual_covariance(&state.theta);
    let mut cost = weighted_trace(whiten.as_ref(), r.as_ref());
    if eval.lagged.is_some() && (cost - state.cost).abs() > VERIFY * cost.max(f64::MIN_POSITIVE) {
        // The truncation's estimate failed (the lagged cost and the exact one disagree):
        // continue with the exact recursions from the result.
        eval.lagged = None;
        state.converged = false;
        state.cost = cost;
        if state.iterations < iteration_cap {
            run_lm(&mut state, &mut eval, iteration_cap, stop, rho_max)?;
        }
        r = problem.residual_covariance(&state.theta);
        cost = weighted_trace(whiten.as_ref(), r.as_ref());
    }
    let mut theta = state.theta;
    if cost > cost_before {
        // Only within the truncation's tolerance, and never returned: V never increases.
        theta = theta0;
        r = r0;
        cost = cost_before;
    }
    let (a, c, k) = unpack(&theta, n, m);
    let log_det_after = log_det(r.as_ref())?;
    let mut model = InnovationsModel::new(a, c, k, r)?;
    if layout.mu > 0 {
        let (b, dd) = layout.unpack_inputs(&theta);
        model = model.with_inputs(b, dd)?;
    }
    let report = PemReport {
        iterations: state.iterations,
        iteration_cap,
        evaluations: state.evaluations,
        cost_before,
        cost_after: cost,
        log_det_before,
        log_det_after,
        converged: state.converged,
        check: None,
    };
    Ok((model, report))
}

/// Largest relative difference between the lagged cost and the exact one accepted at the
/// result (the truncation aims at about `2e-10`, [`lagged`]).
const VERIFY: f64 = 1e-8;

/// `tr(U R U')`: `V` from a residual covariance `R`.
fn weighted_trace(whiten: MatRef<'_, f64>, r: MatRef<'_, f64>) -> f64 {
    let w = whiten * r * whiten.transpose();
    (0..w.nrows()).map(|i| w[(i, i)]).sum()
}

/// The state of the Levenberg-Marquardt loop.
struct Loop {
    theta: Vec<f64>,
    cost: f64,
    iterations: usize,
    evaluations: usize,
    converged: bool,
}

/// Cost and linearisation by the lagged form ([`lagged`]) while it holds enough lags and is
/// the cheaper, else by the exact recursions ([`recursion`]); once exact, exact to the end.
struct Evaluator<'a> {
    problem: &'a Problem,
    whiten: MatRef<'a, f64>,
    lagged: Option<Lagged>,
    /// Most lags worth holding: beyond, the exact recursions are cheaper.
    lag_cap: usize,
    x_rms: f64,
}

impl<'a> Evaluator<'a> {
    fn new(problem: &'a Problem, whiten: MatRef<'a, f64>, theta: &[f64], x_rms: f64, d: usize, exact: f64) -> Self {
        let (n, m) = (problem.n, problem.m);
        let longest = problem.data.iter().map(|y| y.len() / m).max().unwrap_or(1);
        // Lagged linearisation: the Markov sensitivities, the cost, the gradient and the d
        // products with Sigma of the Gauss-Newton matrix, truncated at about L / 2 lags (its
        // tail 1e-5 against the cost's 1e-10), so a quarter of the cost each; it is used while
        // cheaper than the exact pass (whose trial costs are a pass over the data too).
        // With inputs the lagged samples are [u_t; y_t], q = m_u + m entries (q = m without).
        let q = m + problem.layout.mu;
        let lagged_cost = |lags: usize| {
            let w = ((lags + 1) * q) as f64;
            (lags * d * 2 * m * n * (n + q)) as f64 + (1.0 + d as f64 / 4.0) * m as f64 * w * w
        };
        let mut lag_cap = 0;
        while lag_cap < longest.saturating_sub(1) && lagged_cost(lag_cap + 1) <= exact {
            lag_cap += 1;
        }
        // x_rms: the predictor-state size at `theta` (from the start's pass over the data).
        let mut eval = Self { problem, whiten, lagged: None, lag_cap, x_rms };
        if x_rms > 0.0 && x_rms.is_finite() {
            if let Some(need) = eval.lags_needed(theta) {
                // Room for the memory to grow along the path without rebuilding Sigma (the
                // lags needed grow by 1.4x from rho = 0.58 to 0.68, typical of noise2x4).
                let lags = (need + need / 2 + 10).min(lag_cap);
                eval.lagged = Some(Lagged::new(problem, lags, x_rms));
            }
        }
        eval
    }

    fn lags_needed(&self, theta: &[f64]) -> Option<usize> {
        let (n, m) = (self.problem.n, self.problem.m);
        let (tail, _) = Lagged::tails(self.x_rms, m);
        let longest = self.problem.data.iter().map(|y| y.len() / m).max().unwrap_or(1);
        lagged::lags_needed(theta, self.whiten, n, m, tail, longest.saturating_sub(1).max(1), self.lag_cap)
    }

    /// Makes `sigma` hold the lags `theta` needs, raising what it may hold if fewer (the
    /// products materialised so far are kept: the extension computes only the new blocks,
    /// the same numbers as a rebuild); `false` if `theta` needs more than `lag_cap` (or the
    /// lagged form is off).
    fn prepare(&mut self, theta: &[f64]) -> bool {
        let Some(held) = self.lagged.as_ref().map(|l| l.lags) else { return false };
        match self.lags_needed(theta) {
            Some(need) => {
                if need > held {
                    if let Some(l) = self.lagged.as_mut() {
                        l.grow((need + need / 2).min(self.lag_cap));
                    }
                }
                true
            }
            None => false,
        }
    }

    /// `V(theta)`. A trial point beyond the lags held (a longer memory, often a step that
    /// will be rejected) is costed by the exact recursion, one `O(T n (n + m))` pass, rather
    /// than by rebuilding `Sigma`; the linearisation at an accepted such point rebuilds it
    /// (or, beyond `lag_cap`, leaves the lagged form). The lagged cost finds the lags `theta`
    /// needs as it goes and declines (`None`) past those held, at the price of the test
    /// [`Self::prepare`] would make; a linearisation, which carries the `d` directions
    /// along, is prepared first.
    fn cost(&mut self, theta: &[f64]) -> Result<f64> {
        if let Some(v) = self.lagged.as_ref().and_then(|l| l.cost(theta, self.whiten)) {
            return Ok(v);
        }
        Ok(self.problem.cost(theta, self.whiten))
    }

    fn linearise(&mut self, theta: &[f64], basis: MatRef<'_, f64>) -> Result<Linearisation> {
        if self.prepare(theta) {
            if let Some(lin) = self.lagged.as_ref().and_then(|l| l.linearise(theta, self.whiten, basis)) {
                return Ok(lin);
            }
        }
        self.lagged = None;
        Ok(self.problem.linearise(theta, self.whiten, basis))
    }
}

/// When the loop stops ([`PemOptions::tolerance`] as `relative`,
/// [`PemOptions::statistical_tolerance`] over `N` as `absolute`).
#[derive(Debug, Clone, Copy)]
struct Stop {
    relative: f64,
    absolute: f64,
}

impl Stop {
    /// An accepted step's decrease: numerically nothing left. Only the relative test: a small
    /// achieved decrease may be a short, damped step in a long slow descent, which says
    /// nothing about what is left to gain (with the statistical threshold here too, one
    /// benchmark trial stopped 1.2 likelihood units short of the optimum).
    fn step_small(&self, decrease: f64, cost: f64) -> bool {
        decrease <= self.relative * cost
    }

    /// The undamped Gauss-Newton model's predicted decrease, an estimate of all that is left
    /// to gain: numerically nothing, or less than the data resolve.
    fn gain_left_small(&self, predicted: f64, cost: f64) -> bool {
        predicted <= self.relative * cost || predicted <= self.absolute
    }

    /// An estimate of what is left to gain after an accepted step, without a new
    /// linearisation: only the statistical threshold (zero, so never, in the numerical mode).
    fn left_small(&self, estimate: f64) -> bool {
        estimate < self.absolute
    }
}

/// Levenberg-Marquardt from `state` until the tolerance, the cap or no descent step.
fn run_lm(state: &mut Loop, eval: &mut Evaluator<'_>, iteration_cap: usize, stop: Stop, rho_max: f64) -> Result<()> {
    let mut basis = eval.problem.basis(&state.theta)?;
    let mut lin = eval.linearise(&state.theta, basis.as_ref())?;
    state.evaluations += 1;
    let mut lagged = eval.lagged.is_some();
    if !lagged {
        state.cost = lin.cost;
    }
    // Marquardt's damping mu diag(H), updated by the gain ratio (Nielsen 1999; Madsen,
    // Nielsen and Tingleff 2004, sec. 3.2): a step that does as the model predicts shrinks mu,
    // a failed one grows it by a doubling factor.
    let mut lambda = 1e-3;
    let mut grow = 2.0;
    'outer: while state.iterations < iteration_cap {
        // The undamped Gauss-Newton model's decrease bounds what is left to gain.
        let mut pred_full = f64::INFINITY;
        if let Some(full) = lm_step(&lin, basis.as_ref(), 0.0) {
            pred_full = predicted_decrease(&lin, basis.as_ref(), &full);
            if stop.gain_left_small(pred_full, state.cost) {
                state.converged = true;
                break 'outer;
            }
        }
        loop {
            if let Some(step) = lm_step(&lin, basis.as_ref(), lambda) {
                let candidate: Vec<f64> = state.theta.iter().zip(&step).map(|(t, s)| t + s).collect();
                if admissible(eval.problem, &candidate, rho_max)? {
                    let trial = eval.cost(&candidate)?;
                    state.evaluations += 1;
                    if trial < state.cost {
                        let (slope, quad) = model_along(&lin, basis.as_ref(), &step);
                        let pred_step = -(slope + 0.5 * quad);
                        let gain = (state.cost - trial) / pred_step.max(f64::MIN_POSITIVE);
                        let (mut candidate, mut trial) = (candidate, trial);
                        // The Gauss-Newton model misjudged this step's length (PEM's residuals
                        // are not small, so `H` leaves out curvature): try the minimiser of
                        // the parabola through V(0), its slope and V(1) along the step.
                        let length = (!(GAIN_TRUSTED.0..=GAIN_TRUSTED.1).contains(&gain))
                            .then(|| step_length(state.cost, trial, slope))
                            .flatten();
                        if let Some(alpha) = length {
                            let other: Vec<f64> = state.theta.iter().zip(&step).map(|(t, s)| t + alpha * s).collect();
                            if admissible(eval.problem, &other, rho_max)? {
                                let v = eval.cost(&other)?;
                                state.evaluations += 1;
                                if v < trial {
                                    (candidate, trial) = (other, v);
                                }
                            }
                        }
                        let decrease = state.cost - trial;
                        state.theta = candidate;
                        state.cost = trial;
                        state.iterations += 1;
                        lambda = (lambda * (1.0 / 3.0f64).max(1.0 - (2.0 * gain - 1.0).powi(3))).max(1e-12);
                        grow = 2.0;
                        if stop.step_small(decrease, trial) {
                            state.converged = true;
                            break 'outer;
                        }
                        // A step of trusted length (no correction needed) leaves about what the
                        // model missed of its own prediction plus what the damping held back
                        // of the undamped one; below the statistical threshold the next
                        // linearisation would only confirm the stop, so it is not made.
                        if length.is_none()
                            && stop.left_small((1.0 - gain).abs() * pred_step + (pred_full - pred_step).max(0.0))
                        {
                            state.converged = true;
                            break 'outer;
                        }
                        break;
                    }
                }
            }
            lambda *= grow;
            grow *= 2.0;
            if lambda > 1e12 {
                // No step of any length lowers the cost: a (numerically) stationary point.
                state.converged = true;
                break 'outer;
            }
        }
        if state.iterations < iteration_cap {
            basis = eval.problem.basis(&state.theta)?;
            lin = eval.linearise(&state.theta, basis.as_ref())?;
            state.evaluations += 1;
            if lagged && eval.lagged.is_none() {
                // Switched to the exact recursions: compare like with like from here on.
                lagged = false;
                state.cost = lin.cost;
            }
        }
    }
    Ok(())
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

/// Gain ratios within which an accepted step's length is taken as it is.
const GAIN_TRUSTED: (f64, f64) = (0.75, 1.25);

/// The minimiser of the parabola `V(a) = cost + a slope + a^2 c / 2` with `V(1) = trial`,
/// within `[0.1, 4]`; `None` unless the parabola is convex and the step a descent direction.
fn step_length(cost: f64, trial: f64, slope: f64) -> Option<f64> {
    let curvature = 2.0 * (trial - cost - slope);
    (slope < 0.0 && curvature > 0.0 && curvature.is_finite()).then(|| (-slope / curvature).clamp(0.1, 4.0))
}

/// A point the loop may move to: finite, with `rho(A - K C) <= rho_max`.
fn admissible(problem: &Problem, theta: &[f64], rho_max: f64) -> Result<bool> {
    Ok(theta.iter().all(|v| v.is_finite()) && problem.spectral_radius(theta)? <= rho_max)
}

/// The Gauss-Newton model along the full-coordinate step `step = Q s`: the slope `g' s` and
/// the curvature `s' H s`.
fn model_along(lin: &Linearisation, basis: MatRef<'_, f64>, step: &[f64]) -> (f64, f64) {
    let d = basis.ncols();
    let s: Vec<f64> = (0..d).map(|q| (0..basis.nrows()).map(|p| basis[(p, q)] * step[p]).sum()).collect();
    let h = &lin.hessian;
    let quad: f64 = (0..d).map(|i| s[i] * (0..d).map(|j| h[(i, j)] * s[j]).sum::<f64>()).sum();
    (lin.gradient.iter().zip(&s).map(|(g, v)| g * v).sum::<f64>(), quad)
}

/// The decrease `-(g' s + s' H s / 2)` the Gauss-Newton model predicts for the full-coordinate
/// step `step = Q s`.
fn predicted_decrease(lin: &Linearisation, basis: MatRef<'_, f64>, step: &[f64]) -> f64 {
    let (slope, quad) = model_along(lin, basis, step);
    -(slope + 0.5 * quad)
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

/// `log det R` of a residual covariance, by Cholesky (unit-invariant; [`crate::linalg::log_det_cholesky`]),
/// its eigenvalues floored at the smallest positive number where that fails.
fn log_det(r: MatRef<'_, f64>) -> Result<f64> {
    if let Some(v) = crate::linalg::log_det_cholesky(r) {
        return Ok(v);
    }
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
