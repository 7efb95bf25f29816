//! Prediction-error refinement of an innovations model (`refine = "pem"`).
//!
//! The one-step predictor of an innovations model (2) over data `y_0 .. y_{T-1}`:
//!
//! ```text
//! x^_{k+1} = (A - K C) x^_k + K y_k,   e_k = y_k - C x^_k,   x^_0 = 0
//! ```
//!
//! Minimised over `theta = (A, C, K)` (fully parametrised: `n^2 + 2 n m` entries), from the
//! subspace estimate, is the weighted sample mean square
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
//! Gradient and Gauss-Newton matrix come from the sensitivity recursions (exact, not finite
//! differences): with `F = A - K C` and `xi = d x^ / d theta_i`,
//!
//! ```text
//! xi_{k+1} = F xi_k + b_k,   d e_k / d theta_i = -C xi_k - (dC/d theta_i) x^_k
//! b_k = E_ab x^_k           for theta_i = A_ab,
//! b_k = -K E_ab x^_k        for theta_i = C_ab,
//! b_k = E_ab e_k            for theta_i = K_ab,
//! grad V = (2/N) sum J_k' W e_k,   H = (2/N) sum J_k' W J_k   (J_k = d e_k / d theta).
//! ```
//!
//! The loop is Levenberg-Marquardt: `(H + lambda D) delta = -grad V` with `D` the diagonal of
//! `H` (floored at `1e-12` of its largest entry), which also damps the `n^2` directions of a
//! change of state basis, along which `V` is flat (the full parametrisation is redundant but
//! well conditioned, unlike canonical forms). A step is taken only when `V` decreases and
//! `rho(A - K C) <= max(rho_0, 1 - 10 / T_min)` (`rho_0` the start's, `T_min` the shortest
//! trajectory): stable, with a memory well inside the record, since a nearly cancelled
//! pole-zero pair near the unit circle lowers `V` by a trace and wrecks the filter. So the
//! cost never increases. One linearisation costs about
//! `N (P n^2 + P n m + P^2 m^2 / 2)` flops for `P = n^2 + 2 n m` parameters; the iterations
//! are capped by [`PemOptions::max_iterations`] and by [`PemOptions::max_work`].

use faer::linalg::matmul::matmul;
use faer::linalg::solvers::Solve;
use faer::{Accum, Mat, MatRef, Par};

use crate::error::{Error, Result};
use crate::linalg::{check_finite, spectral_radius, symmetrize};
use crate::model::InnovationsModel;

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
    let np = theta.len();
    let per_linearisation = problem.counted as f64 * (np * n * n + np * n * m + np * np * m * m / 2 + 1) as f64;
    let iteration_cap = options.max_iterations.min((options.max_work / per_linearisation).floor() as usize);

    // The predictor's memory 1 / (1 - rho) must stay well inside the record: a pole of
    // A - K C near the unit circle, nearly cancelled by one of A, barely changes V (the data
    // cannot tell it from a slow drift) but makes a poor filter. Steps beyond
    // rho_max = max(rho_0, 1 - 10 / T_min) are rejected like unstable ones.
    let rho_max = rho.max(1.0 - 10.0 / problem.shortest() as f64).min(1.0 - 1e-9);
    let mut lin = Linearisation::new(np);
    // Without an iteration to take (a model too large for the work cap), only the cost.
    let cost_before = if iteration_cap > 0 {
        problem.linearise(&theta, whiten.as_ref(), &mut lin);
        lin.cost
    } else {
        problem.cost(&theta, whiten.as_ref())
    };
    let mut cost = cost_before;
    let mut evaluations = 1;
    let mut iterations = 0;
    let mut converged = false;
    let mut lambda = 1e-3;
    'outer: while iterations < iteration_cap {
        let floor = 1e-12 * (0..np).map(|i| lin.hessian[(i, i)]).fold(0.0, f64::max).max(f64::MIN_POSITIVE);
        loop {
            let damped = Mat::from_fn(np, np, |i, j| {
                lin.hessian[(i, j)] + if i == j { lambda * lin.hessian[(i, i)].max(floor) } else { 0.0 }
            });
            let step = damped.llt(faer::Side::Lower).ok().map(|llt| {
                let rhs = Mat::from_fn(np, 1, |i, _| -lin.gradient[i]);
                llt.solve(rhs.as_ref())
            });
            if let Some(step) = step {
                let candidate: Vec<f64> = theta.iter().enumerate().map(|(i, t)| t + step[(i, 0)]).collect();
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
            problem.linearise(&theta, whiten.as_ref(), &mut lin);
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

/// `theta = [vec_r A; vec_r C; vec_r K]` (row-major entries).
fn pack(a: MatRef<'_, f64>, c: MatRef<'_, f64>, k: MatRef<'_, f64>) -> Vec<f64> {
    let mut theta = Vec::with_capacity(a.nrows() * a.ncols() + c.nrows() * c.ncols() + k.nrows() * k.ncols());
    for x in [a, c, k] {
        for i in 0..x.nrows() {
            for j in 0..x.ncols() {
                theta.push(x[(i, j)]);
            }
        }
    }
    theta
}

fn unpack(theta: &[f64], n: usize, m: usize) -> (Mat<f64>, Mat<f64>, Mat<f64>) {
    let a = Mat::from_fn(n, n, |i, j| theta[i * n + j]);
    let c = Mat::from_fn(m, n, |i, j| theta[n * n + i * n + j]);
    let k = Mat::from_fn(n, m, |i, j| theta[n * n + m * n + i * m + j]);
    (a, c, k)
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

/// The cost, gradient and Gauss-Newton matrix at one `theta`.
struct Linearisation {
    cost: f64,
    gradient: Vec<f64>,
    hessian: Mat<f64>,
}

impl Linearisation {
    fn new(np: usize) -> Self {
        Self { cost: 0.0, gradient: vec![0.0; np], hessian: Mat::zeros(np, np) }
    }
}

/// The data, row-major per trajectory, and the sizes.
struct Problem {
    data: Vec<Vec<f64>>,
    n: usize,
    m: usize,
    /// Samples of each trajectory whose residuals are not counted.
    burn_in: usize,
    /// Residuals counted, over all trajectories.
    counted: usize,
}

impl Problem {
    fn new(trajectories: &[MatRef<'_, f64>], n: usize, m: usize, burn_in: usize) -> Self {
        let data: Vec<Vec<f64>> = trajectories
            .iter()
            .map(|y| {
                let mut v = Vec::with_capacity(y.nrows() * m);
                for k in 0..y.nrows() {
                    for j in 0..m {
                        v.push(y[(k, j)]);
                    }
                }
                v
            })
            .collect();
        let counted = trajectories.iter().map(|y| y.nrows().saturating_sub(burn_in)).sum();
        Self { data, n, m, burn_in, counted }
    }

    fn closed_loop(&self, theta: &[f64]) -> Mat<f64> {
        let (a, c, k) = unpack(theta, self.n, self.m);
        &a - &k * &c
    }

    fn spectral_radius(&self, theta: &[f64]) -> Result<f64> {
        spectral_radius(self.closed_loop(theta).as_ref())
    }

    /// The shortest trajectory's length.
    fn shortest(&self) -> usize {
        self.data.iter().map(|y| y.len() / self.m).min().unwrap_or(0)
    }

    /// Runs the predictor; `visit(e_k)` for every counted sample (past the burn-in).
    fn run(&self, theta: &[f64], mut visit: impl FnMut(&[f64])) {
        let (n, m) = (self.n, self.m);
        let f = self.closed_loop(theta);
        let (_, c, k) = unpack(theta, n, m);
        let f_rows: Vec<f64> = (0..n * n).map(|i| f[(i / n, i % n)]).collect();
        let c_rows: Vec<f64> = (0..m * n).map(|i| c[(i / n, i % n)]).collect();
        let k_rows: Vec<f64> = (0..n * m).map(|i| k[(i / m, i % m)]).collect();
        let mut x = vec![0.0; n];
        let mut next = vec![0.0; n];
        let mut e = vec![0.0; m];
        for y in &self.data {
            x.iter_mut().for_each(|v| *v = 0.0);
            for (step, yk) in y.chunks_exact(m).enumerate() {
                for r in 0..m {
                    let mut acc = yk[r];
                    for j in 0..n {
                        acc -= c_rows[r * n + j] * x[j];
                    }
                    e[r] = acc;
                }
                if step >= self.burn_in {
                    visit(&e);
                }
                for i in 0..n {
                    let mut acc = 0.0;
                    for j in 0..n {
                        acc += f_rows[i * n + j] * x[j];
                    }
                    for j in 0..m {
                        acc += k_rows[i * m + j] * yk[j];
                    }
                    next[i] = acc;
                }
                std::mem::swap(&mut x, &mut next);
            }
        }
    }

    /// `V(theta) = (1/N) sum ||U e_k||^2`.
    fn cost(&self, theta: &[f64], whiten: MatRef<'_, f64>) -> f64 {
        let m = self.m;
        let u_rows: Vec<f64> = (0..m * m).map(|i| whiten[(i / m, i % m)]).collect();
        let mut acc = 0.0;
        self.run(theta, |e| {
            for r in 0..m {
                let mut w = 0.0;
                for j in 0..=r {
                    w += u_rows[r * m + j] * e[j];
                }
                acc += w * w;
            }
        });
        acc / self.counted as f64
    }

    /// `(1/N) sum e_k e_k'`.
    fn residual_covariance(&self, theta: &[f64]) -> Mat<f64> {
        let m = self.m;
        let mut acc = Mat::<f64>::zeros(m, m);
        self.run(theta, |e| {
            for i in 0..m {
                for j in 0..m {
                    acc[(i, j)] += e[i] * e[j];
                }
            }
        });
        symmetrize((acc * (1.0 / self.counted as f64)).as_ref())
    }

    /// Cost, gradient and Gauss-Newton matrix by the sensitivity recursions (module docs).
    ///
    /// The whitened rows `U J_k` of [`CHUNK`] steps are collected in a column-major block,
    /// and `H += J' J`, `g += J' (U e)` are one matrix product per block.
    fn linearise(&self, theta: &[f64], whiten: MatRef<'_, f64>, out: &mut Linearisation) {
        let (n, m) = (self.n, self.m);
        let np = theta.len();
        let (off_c, off_k) = (n * n, n * n + m * n);
        let f = self.closed_loop(theta);
        let (_, c, k) = unpack(theta, n, m);
        // Row-major copies for the inner loops; U C and U (lower triangular) whiten.
        let uc = whiten * &c;
        let f_rows: Vec<f64> = (0..n * n).map(|i| f[(i / n, i % n)]).collect();
        let c_rows: Vec<f64> = (0..m * n).map(|i| c[(i / n, i % n)]).collect();
        let uc_rows: Vec<f64> = (0..m * n).map(|i| uc[(i / n, i % n)]).collect();
        let u_rows: Vec<f64> = (0..m * m).map(|i| whiten[(i / m, i % m)]).collect();
        let k_rows: Vec<f64> = (0..n * m).map(|i| k[(i / m, i % m)]).collect();
        let rows = CHUNK * m;
        let mut jac = vec![0.0; rows * np];
        let mut res = vec![0.0; rows];
        let mut filled = 0;
        let mut x = vec![0.0; n];
        let mut x_next = vec![0.0; n];
        let mut e = vec![0.0; m];
        // xi[p n + i] = d x^_i / d theta_p.
        let mut xi = vec![0.0; np * n];
        let mut xi_next = vec![0.0; np * n];
        let mut cost = 0.0;
        out.hessian.fill(0.0);
        let mut grad = Mat::<f64>::zeros(np, 1);
        let flush = |jac: &[f64], res: &[f64], filled: usize, h: &mut Mat<f64>, g: &mut Mat<f64>| {
            let j = MatRef::from_column_major_slice(jac, rows, np).subrows(0, filled);
            let r = MatRef::from_column_major_slice(res, rows, 1).subrows(0, filled);
            matmul(h.as_mut(), Accum::Add, j.transpose(), j, 1.0, Par::Seq);
            matmul(g.as_mut(), Accum::Add, j.transpose(), r, 1.0, Par::Seq);
        };
        for y in &self.data {
            x.iter_mut().for_each(|v| *v = 0.0);
            xi.iter_mut().for_each(|v| *v = 0.0);
            for (step, yk) in y.chunks_exact(m).enumerate() {
                for r in 0..m {
                    let mut acc = yk[r];
                    for j in 0..n {
                        acc -= c_rows[r * n + j] * x[j];
                    }
                    e[r] = acc;
                }
                if step >= self.burn_in {
                    // U e and U d e / d theta_p = -U C xi_p, and -U_ra x^_b for theta_p = C_ab.
                    for r in 0..m {
                        let mut acc = 0.0;
                        for j in 0..=r {
                            acc += u_rows[r * m + j] * e[j];
                        }
                        res[filled + r] = acc;
                        cost += acc * acc;
                    }
                    for p in 0..np {
                        let xp = &xi[p * n..(p + 1) * n];
                        let col = &mut jac[p * rows + filled..p * rows + filled + m];
                        for r in 0..m {
                            let mut acc = 0.0;
                            for j in 0..n {
                                acc -= uc_rows[r * n + j] * xp[j];
                            }
                            col[r] = acc;
                        }
                    }
                    for a in 0..m {
                        for b in 0..n {
                            let p = off_c + a * n + b;
                            for r in a..m {
                                jac[p * rows + filled + r] -= u_rows[r * m + a] * x[b];
                            }
                        }
                    }
                    filled += m;
                    if filled == rows {
                        flush(&jac, &res, filled, &mut out.hessian, &mut grad);
                        filled = 0;
                    }
                }
                // xi_{k+1} = F xi_k + b_k.
                for p in 0..np {
                    let xp = &xi[p * n..(p + 1) * n];
                    let out_p = &mut xi_next[p * n..(p + 1) * n];
                    for i in 0..n {
                        let fi = &f_rows[i * n..(i + 1) * n];
                        let mut acc = 0.0;
                        for j in 0..n {
                            acc += fi[j] * xp[j];
                        }
                        out_p[i] = acc;
                    }
                }
                for a in 0..n {
                    for b in 0..n {
                        xi_next[(a * n + b) * n + a] += x[b];
                    }
                }
                for a in 0..m {
                    for b in 0..n {
                        let p = off_c + a * n + b;
                        for i in 0..n {
                            xi_next[p * n + i] -= k_rows[i * m + a] * x[b];
                        }
                    }
                }
                for a in 0..n {
                    for b in 0..m {
                        xi_next[(off_k + a * m + b) * n + a] += e[b];
                    }
                }
                std::mem::swap(&mut xi, &mut xi_next);
                for i in 0..n {
                    let mut acc = 0.0;
                    for j in 0..n {
                        acc += f_rows[i * n + j] * x[j];
                    }
                    for j in 0..m {
                        acc += k_rows[i * m + j] * yk[j];
                    }
                    x_next[i] = acc;
                }
                std::mem::swap(&mut x, &mut x_next);
            }
        }
        if filled > 0 {
            flush(&jac, &res, filled, &mut out.hessian, &mut grad);
        }
        let scale = 1.0 / self.counted as f64;
        out.cost = cost * scale;
        for p in 0..np {
            out.gradient[p] = 2.0 * scale * grad[(p, 0)];
        }
        // Symmetric by construction up to rounding; H = (2/N) J' J.
        let h = symmetrize(out.hessian.as_ref());
        out.hessian = h * (2.0 * scale);
    }
}

/// Steps per block of the Gauss-Newton products in [`Problem::linearise`].
const CHUNK: usize = 64;

#[cfg(test)]
mod tests {
    use super::*;
    use crate::simulate::simulate_innovations;
    use crate::test_systems::paper;
    use faer::mat;

    fn two_output() -> InnovationsModel {
        InnovationsModel::new(
            mat![[0.9, 0.3, 0.0], [-0.3, 0.9, 0.0], [0.0, 0.0, 0.6]],
            mat![[1.0, 0.0, 1.0], [0.0, 1.0, 0.5]],
            mat![[0.5, 0.1], [0.0, 0.4], [0.3, 0.0]],
            mat![[1.0, 0.2], [0.2, 0.8]],
        )
        .unwrap()
    }

    #[test]
    fn the_gradient_matches_finite_differences() {
        for (truth, seed) in [(paper(), 1), (two_output(), 2)] {
            let y = simulate_innovations(&truth, 400, seed, false).unwrap().outputs;
            let (n, m) = (truth.n(), truth.m());
            let problem = Problem::new(&[y.as_ref()], n, m, 3);
            // A point away from the optimum, so that the gradient is not small.
            let mut theta = pack(truth.a(), truth.c(), truth.k());
            for (i, t) in theta.iter_mut().enumerate() {
                *t += 0.02 * ((i * 7 % 5) as f64 - 2.0);
            }
            assert!(problem.spectral_radius(&theta).unwrap() < 1.0);
            let whiten = whitening(truth.r()).unwrap();
            let mut lin = Linearisation::new(theta.len());
            problem.linearise(&theta, whiten.as_ref(), &mut lin);
            assert!((lin.cost - problem.cost(&theta, whiten.as_ref())).abs() < 1e-12 * lin.cost);
            let scale = lin.gradient.iter().map(|g| g.abs()).fold(0.0, f64::max);
            for i in 0..theta.len() {
                let h = 1e-6;
                let (mut up, mut down) = (theta.clone(), theta.clone());
                up[i] += h;
                down[i] -= h;
                let fd = (problem.cost(&up, whiten.as_ref()) - problem.cost(&down, whiten.as_ref())) / (2.0 * h);
                assert!(
                    (fd - lin.gradient[i]).abs() < 1e-6 * scale,
                    "m = {m}, parameter {i}: analytic {} vs central difference {fd}",
                    lin.gradient[i]
                );
            }
        }
    }

    #[test]
    fn the_cost_never_increases() {
        let truth = paper();
        for seed in 0..20 {
            let y = simulate_innovations(&truth, 500, 100 + seed, false).unwrap().outputs;
            let opts = crate::identify::IdentifyOptions {
                refine: crate::identify::Refine::None,
                ..crate::identify::IdentifyOptions::with_order(crate::identify::Order::Fixed(3))
            };
            let id = crate::identify::identify(&[y.as_ref()], &opts).unwrap();
            let (model, report) = refine(&[y.as_ref()], &id.model, &PemOptions::default()).unwrap();
            assert!(report.cost_after <= report.cost_before, "seed {seed}: {report:?}");
            assert!((report.cost_before - 1.0).abs() < 1e-12, "V starts at m = 1: {report:?}");
            assert!(report.log_det_after <= report.log_det_before + 1e-12, "seed {seed}: {report:?}");
            assert!(model.rho_closed_loop().unwrap() < 1.0);
            // The result's R is the residual covariance, and V is its ratio to the start's.
            let r_ratio = model.r()[(0, 0)] / report.log_det_before.exp();
            assert!((r_ratio - report.cost_after).abs() < 1e-9, "{r_ratio} vs {}", report.cost_after);
        }
    }

    #[test]
    fn started_at_the_truth_with_long_data_it_stays_near() {
        // The minimiser of the sample cost is within O(1/sqrt(T)) of the truth; at T = 1e5 the
        // Markov parameters (basis-free) move by a few 1e-3 of their size, R by less.
        for (truth, seed) in [(paper(), 7), (two_output(), 8)] {
            let y = simulate_innovations(&truth, 100_000, seed, false).unwrap().outputs;
            let (model, report) = refine(&[y.as_ref()], &truth, &PemOptions::default()).unwrap();
            assert!(report.cost_after <= report.cost_before);
            let want = crate::identify::markov_parameters(truth.a(), truth.c(), truth.k(), 10);
            let got = crate::identify::markov_parameters(model.a(), model.c(), model.k(), 10);
            let size = want.iter().map(|w| w.norm_max()).fold(0.0, f64::max);
            let err = want.iter().zip(&got).map(|(w, g)| (w - g).norm_max()).fold(0.0, f64::max);
            assert!(err < 2e-2 * size, "Markov error {err:e} of {size}");
            let r_err = (model.r() - truth.r()).norm_max() / truth.r().norm_max();
            assert!(r_err < 1e-2, "R error {r_err:e}");
            // The truth is already near-optimal: the cost falls by O(P / T) only.
            assert!(report.cost_before - report.cost_after < 1e-3 * report.cost_before, "{report:?}");
        }
    }

    #[test]
    fn a_near_unit_pole_zero_cancellation_is_not_taken() {
        // The trial of the accuracy benchmark (arma22, T = 2000, seed 854771084) where an
        // unconstrained PEM moved an eigenvalue of A - K C to 0.9999999 (nearly cancelled by
        // one of A) for a 0.4 % lower cost and a J_output 100x the start's.
        let truth = InnovationsModel::new(
            mat![[1.48, 1.0], [-0.49, 0.0]],
            mat![[1.0, 0.0]],
            mat![[1.18], [-0.67]],
            mat![[1.0]],
        )
        .unwrap();
        let y = simulate_innovations(&truth, 2000, 854_771_084, false).unwrap().outputs;
        let opts = crate::identify::IdentifyOptions::with_order(crate::identify::Order::Fixed(2));
        let start = crate::identify::identify(
            &[y.as_ref()],
            &crate::identify::IdentifyOptions { refine: crate::identify::Refine::None, ..opts },
        )
        .unwrap();
        let id = crate::identify::identify(&[y.as_ref()], &opts).unwrap();
        let rho = id.model.rho_closed_loop().unwrap();
        assert!(rho <= 1.0 - 10.0 / 2000.0 + 1e-12, "rho(A - K C) = {rho}");
        let j = |m: &InnovationsModel| {
            let p = crate::filter::Predictor::Static(crate::filter::design_ce(m).unwrap().predictor);
            let s = crate::evaluate::alignment(&truth, m, None, false, None).unwrap().0;
            crate::evaluate::evaluate(&truth, &p, s.as_ref()).unwrap().j_output
        };
        let (j0, j1) = (j(&start.model), j(&id.model));
        assert!(j1 < 3.0 * j0, "J_output {j1} after PEM against {j0} before");
    }

    #[test]
    fn a_work_cap_too_small_for_one_iteration_returns_the_start() {
        let truth = paper();
        let y = simulate_innovations(&truth, 1000, 4, false).unwrap().outputs;
        let opts = PemOptions { max_work: 1.0, ..PemOptions::default() };
        let (model, report) = refine(&[y.as_ref()], &truth, &opts).unwrap();
        assert_eq!((report.iteration_cap, report.iterations, report.evaluations), (0, 0, 1));
        assert_eq!((model.a(), model.c(), model.k()), (truth.a(), truth.c(), truth.k()));
        assert_eq!(report.cost_before, report.cost_after);
        assert!(!report.converged);
    }

    #[test]
    fn bad_inputs_are_named() {
        let truth = paper();
        let y = Mat::<f64>::zeros(10, 2);
        assert!(matches!(refine(&[y.as_ref()], &truth, &PemOptions::default()), Err(Error::Shape { .. })));
        let y = Mat::<f64>::from_fn(10, 1, |k, _| k as f64);
        let bad = PemOptions { tolerance: f64::NAN, ..PemOptions::default() };
        assert!(matches!(refine(&[y.as_ref()], &truth, &bad), Err(Error::InvalidOption { .. })));
        let unstable = InnovationsModel::new(mat![[1.5]], mat![[1.0]], mat![[0.1]], mat![[1.0]]).unwrap();
        let y1 = Mat::<f64>::from_fn(10, 1, |k, _| (k as f64).sin());
        assert!(matches!(refine(&[y1.as_ref()], &unstable, &PemOptions::default()), Err(Error::InvalidOption { .. })));
    }
}
