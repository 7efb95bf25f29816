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

/// The tangent space of the similarity orbit `(T^{-1} A T, C T, T^{-1} K)` at `theta`: the
/// `P x n^2` matrix whose column `(i, j)` is `(A E_ij - E_ij A, C E_ij, -E_ij K)` packed.
fn similarity_tangent(theta: &[f64], n: usize, m: usize) -> Mat<f64> {
    let (a, c, k) = unpack(theta, n, m);
    let mut tangent = Mat::<f64>::zeros(theta.len(), n * n);
    for i in 0..n {
        for j in 0..n {
            // A E_ij puts A[:, i] in column j; E_ij A puts A[j, :] in row i.
            let da = Mat::from_fn(n, n, |r, s| {
                (if s == j { a[(r, i)] } else { 0.0 }) - if r == i { a[(j, s)] } else { 0.0 }
            });
            let dc = Mat::from_fn(m, n, |r, s| if s == j { c[(r, i)] } else { 0.0 });
            let dk = Mat::from_fn(n, m, |r, s| if r == i { -k[(j, s)] } else { 0.0 });
            for (p, v) in pack(da.as_ref(), dc.as_ref(), dk.as_ref()).into_iter().enumerate() {
                tangent[(p, i * n + j)] = v;
            }
        }
    }
    tangent
}

/// Data-driven local coordinates: an orthonormal basis `Q` (`P x d`) of the orthogonal
/// complement of [`similarity_tangent`] at `theta`, so that steps `theta + Q s` change the
/// model's input-output behaviour only (`d = 2 n m` for a minimal model, the dimension of the
/// set of `n`-state innovations models).
fn ddlc_basis(theta: &[f64], n: usize, m: usize) -> Result<Mat<f64>> {
    let tangent = similarity_tangent(theta, n, m);
    let np = theta.len();
    let svd =
        tangent.svd().map_err(|_| Error::Decomposition { what: "SVD of the similarity tangent space (PEM)".into() })?;
    let sv = svd.S().column_vector();
    let top = if sv.nrows() > 0 { sv[0] } else { 0.0 };
    let rank = (0..sv.nrows()).filter(|&p| sv[p] > 1e-10 * top).count();
    Ok(svd.U().subcols(rank, np - rank).to_owned())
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
struct Linearisation {
    cost: f64,
    gradient: Vec<f64>,
    hessian: Mat<f64>,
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

    /// Cost, gradient and Gauss-Newton matrix in the coordinates `s` of `theta + Q s`, `Q` =
    /// `basis` (`P x d`), by the directional sensitivity recursions (module docs).
    ///
    /// The sensitivities are kept state-major (`xi[i d + q] = d x^_i / d s_q`), so that every
    /// inner loop runs over the `d` directions at once. The whitened rows `U J_k` of
    /// [`CHUNK`] steps are collected in a row-major block, and `H += J' J`, `g += J' (U e)`
    /// are one matrix product per block. All buffers are allocated before the pass.
    fn linearise(&self, theta: &[f64], whiten: MatRef<'_, f64>, basis: MatRef<'_, f64>) -> Linearisation {
        let (n, m) = (self.n, self.m);
        let d = basis.ncols();
        let nz = n + m;
        let f = self.closed_loop(theta);
        let (_, c, k) = unpack(theta, n, m);
        let uc = whiten * &c;
        let f_rows: Vec<f64> = (0..n * n).map(|i| f[(i / n, i % n)]).collect();
        let c_rows: Vec<f64> = (0..m * n).map(|i| c[(i / n, i % n)]).collect();
        let uc_rows: Vec<f64> = (0..m * n).map(|i| uc[(i / n, i % n)]).collect();
        let u_rows: Vec<f64> = (0..m * m).map(|i| whiten[(i / m, i % m)]).collect();
        let k_rows: Vec<f64> = (0..n * m).map(|i| k[(i / m, i % m)]).collect();
        // forcing[(i nz + l) d + q] = [dA_q - K dC_q, dK_q]_{il} (acting on z_k = [x^_k; e_k]);
        // udc[(r n + j) d + q] = (U dC_q)_{rj}.
        let mut forcing = vec![0.0; n * nz * d];
        let mut udc = vec![0.0; m * n * d];
        for q in 0..d {
            let dir: Vec<f64> = (0..basis.nrows()).map(|i| basis[(i, q)]).collect();
            let (da, dc, dk) = unpack(&dir, n, m);
            let g = &da - &k * &dc;
            let w = whiten * &dc;
            for i in 0..n {
                for l in 0..n {
                    forcing[(i * nz + l) * d + q] = g[(i, l)];
                }
                for l in 0..m {
                    forcing[(i * nz + n + l) * d + q] = dk[(i, l)];
                }
            }
            for r in 0..m {
                for j in 0..n {
                    udc[(r * n + j) * d + q] = w[(r, j)];
                }
            }
        }
        let rows = CHUNK * m;
        // Row-major: row (step, r) of the whitened Jacobian is jac[(step m + r) d ..][..d].
        let mut jac = vec![0.0; rows * d];
        let mut res = vec![0.0; rows];
        let mut filled = 0;
        let mut z = vec![0.0; nz];
        let mut x_next = vec![0.0; n];
        let mut xi = vec![0.0; n * d];
        let mut xi_next = vec![0.0; n * d];
        let mut cost = 0.0;
        let mut hessian = Mat::<f64>::zeros(d, d);
        let mut grad = Mat::<f64>::zeros(d, 1);
        let flush = |jac: &[f64], res: &[f64], filled: usize, h: &mut Mat<f64>, g: &mut Mat<f64>| {
            let j = MatRef::from_row_major_slice(&jac[..filled * d], filled, d);
            let r = MatRef::from_column_major_slice(&res[..filled], filled, 1);
            matmul(h.as_mut(), Accum::Add, j.transpose(), j, 1.0, Par::Seq);
            matmul(g.as_mut(), Accum::Add, j.transpose(), r, 1.0, Par::Seq);
        };
        for y in &self.data {
            z.iter_mut().for_each(|v| *v = 0.0);
            xi.iter_mut().for_each(|v| *v = 0.0);
            for (step, yk) in y.chunks_exact(m).enumerate() {
                // z = [x^; e], e = y - C x^.
                for r in 0..m {
                    let cr = &c_rows[r * n..(r + 1) * n];
                    z[n + r] = yk[r] - cr.iter().zip(&z[..n]).map(|(a, b)| a * b).sum::<f64>();
                }
                if step >= self.burn_in {
                    // U e and U d e / d s = -U C xi - U dC x^ (a row over the directions).
                    for r in 0..m {
                        let w = (0..=r).map(|j| u_rows[r * m + j] * z[n + j]).sum::<f64>();
                        res[filled + r] = w;
                        cost += w * w;
                        let row = &mut jac[(filled + r) * d..(filled + r + 1) * d];
                        row.iter_mut().for_each(|v| *v = 0.0);
                        for j in 0..n {
                            let (a, xj) = (uc_rows[r * n + j], z[j]);
                            let (xi_j, udc_rj) = (&xi[j * d..(j + 1) * d], &udc[(r * n + j) * d..(r * n + j + 1) * d]);
                            for ((v, s), w) in row.iter_mut().zip(xi_j).zip(udc_rj) {
                                *v -= a * s + xj * w;
                            }
                        }
                    }
                    filled += m;
                    if filled == rows {
                        flush(&jac, &res, filled, &mut hessian, &mut grad);
                        filled = 0;
                    }
                }
                // xi_{k+1} = F xi_k + [dA - K dC, dK] z_k.
                for i in 0..n {
                    let out = &mut xi_next[i * d..(i + 1) * d];
                    out.iter_mut().for_each(|v| *v = 0.0);
                    for j in 0..n {
                        let a = f_rows[i * n + j];
                        for (v, s) in out.iter_mut().zip(&xi[j * d..(j + 1) * d]) {
                            *v += a * s;
                        }
                    }
                    for (l, zl) in z.iter().enumerate() {
                        for (v, h) in out.iter_mut().zip(&forcing[(i * nz + l) * d..(i * nz + l + 1) * d]) {
                            *v += zl * h;
                        }
                    }
                }
                std::mem::swap(&mut xi, &mut xi_next);
                // x^_{k+1} = F x^_k + K y_k.
                for i in 0..n {
                    let fi = &f_rows[i * n..(i + 1) * n];
                    let ki = &k_rows[i * m..(i + 1) * m];
                    x_next[i] = fi.iter().zip(&z[..n]).map(|(a, b)| a * b).sum::<f64>()
                        + ki.iter().zip(yk).map(|(a, b)| a * b).sum::<f64>();
                }
                z[..n].copy_from_slice(&x_next);
            }
        }
        if filled > 0 {
            flush(&jac, &res, filled, &mut hessian, &mut grad);
        }
        let scale = 1.0 / self.counted as f64;
        // Symmetric by construction up to rounding; H = (2/N) J' J.
        Linearisation {
            cost: cost * scale,
            gradient: (0..d).map(|q| 2.0 * scale * grad[(q, 0)]).collect(),
            hessian: symmetrize(hessian.as_ref()) * (2.0 * scale),
        }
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

    /// A point away from the optimum (so that the gradient is not small), its data and weight.
    fn perturbed(truth: &InnovationsModel, seed: u64) -> (Problem, Vec<f64>, Mat<f64>) {
        let y = simulate_innovations(truth, 400, seed, false).unwrap().outputs;
        let problem = Problem::new(&[y.as_ref()], truth.n(), truth.m(), 3);
        let mut theta = pack(truth.a(), truth.c(), truth.k());
        for (i, t) in theta.iter_mut().enumerate() {
            *t += 0.02 * ((i * 7 % 5) as f64 - 2.0);
        }
        assert!(problem.spectral_radius(&theta).unwrap() < 1.0);
        (problem, theta, whitening(truth.r()).unwrap())
    }

    #[test]
    fn the_gradient_matches_finite_differences() {
        // In the full coordinates (Q = I, every entry of A, C, K) and in the DDLC ones.
        for (truth, seed) in [(paper(), 1), (two_output(), 2)] {
            let (n, m) = (truth.n(), truth.m());
            let (problem, theta, whiten) = perturbed(&truth, seed);
            let np = theta.len();
            let full = Mat::<f64>::identity(np, np);
            let ddlc = ddlc_basis(&theta, n, m).unwrap();
            let lin_full = problem.linearise(&theta, whiten.as_ref(), full.as_ref());
            let scale = lin_full.gradient.iter().map(|g| g.abs()).fold(0.0, f64::max);
            for basis in [full.as_ref(), ddlc.as_ref()] {
                let lin = problem.linearise(&theta, whiten.as_ref(), basis);
                assert!((lin.cost - problem.cost(&theta, whiten.as_ref())).abs() < 1e-12 * lin.cost);
                for q in 0..basis.ncols() {
                    let h = 1e-6;
                    let up: Vec<f64> = theta.iter().enumerate().map(|(p, t)| t + h * basis[(p, q)]).collect();
                    let down: Vec<f64> = theta.iter().enumerate().map(|(p, t)| t - h * basis[(p, q)]).collect();
                    let fd = (problem.cost(&up, whiten.as_ref()) - problem.cost(&down, whiten.as_ref())) / (2.0 * h);
                    assert!(
                        (fd - lin.gradient[q]).abs() < 1e-6 * scale,
                        "m = {m}, direction {q} of {}: analytic {} vs central difference {fd}",
                        basis.ncols(),
                        lin.gradient[q]
                    );
                }
            }
        }
    }

    #[test]
    fn the_ddlc_step_is_orthogonal_to_the_similarity_tangent_space() {
        for (truth, seed) in [(paper(), 3), (two_output(), 4)] {
            let (n, m) = (truth.n(), truth.m());
            let (problem, theta, whiten) = perturbed(&truth, seed);
            let np = theta.len();
            let tangent = similarity_tangent(&theta, n, m);
            let tangent_size = tangent.norm_max();
            // V is invariant along the orbit (x^_0 = 0 maps to 0), so the full gradient is
            // orthogonal to every tangent direction: a check of the tangent's formula.
            let full = Mat::<f64>::identity(np, np);
            let g = problem.linearise(&theta, whiten.as_ref(), full.as_ref()).gradient;
            let g_size = g.iter().map(|v| v * v).sum::<f64>().sqrt();
            for j in 0..n * n {
                let along: f64 = (0..np).map(|p| g[p] * tangent[(p, j)]).sum();
                assert!(along.abs() < 1e-9 * g_size * tangent_size * np as f64, "tangent {j}: g' t = {along:e}");
            }
            // An orthonormal basis of the complement, of dimension 2 n m for a minimal model.
            let basis = ddlc_basis(&theta, n, m).unwrap();
            assert_eq!(basis.ncols(), 2 * n * m);
            let gram = basis.transpose() * &basis;
            assert!((&gram - Mat::<f64>::identity(2 * n * m, 2 * n * m)).norm_max() < 1e-12);
            assert!((tangent.transpose() * &basis).norm_max() < 1e-12 * tangent_size);
            // And the Levenberg-Marquardt steps lie in it, at every damping.
            let lin = problem.linearise(&theta, whiten.as_ref(), basis.as_ref());
            for lambda in [0.0, 1e-3, 1.0, 1e3] {
                let step = lm_step(&lin, basis.as_ref(), lambda).unwrap();
                let step_size = step.iter().map(|v| v * v).sum::<f64>().sqrt();
                assert!(step_size > 0.0);
                for j in 0..n * n {
                    let along: f64 = (0..np).map(|p| step[p] * tangent[(p, j)]).sum();
                    assert!(
                        along.abs() < 1e-12 * step_size * tangent_size * np as f64,
                        "lambda {lambda}, tangent {j}: step' t = {along:e} for |step| = {step_size:e}"
                    );
                }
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
