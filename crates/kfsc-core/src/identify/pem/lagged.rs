//! The prediction-error cost as a quadratic form in the lagged sample covariances of the data,
//! so that an iteration costs `O((L m)^2 (d + 1) m + L d n m (n + m))`, independent of `T`.
//!
//! With `x^_0 = 0` the predictor's residual is a linear filter of the past outputs,
//!
//! ```text
//! e_t = y_t - sum_{k=1}^{t} h_k y_{t-k},   h_k = C F^{k-1} K,   F = A - K C,
//! ```
//!
//! so with `z_t = [y_t; y_{t-1}; ...; y_{t-L}]` (`y_s = 0` for `s < 0`: the start-up transient
//! of `x^_0 = 0` is reproduced exactly, not approximated), `H = [I, -h_1, ..., -h_L]` and the
//! exact lagged products `Sigma = (1/N) sum_t z_t z_t'` over the counted samples
//! (`t >= burn_in`, no Toeplitz approximation),
//!
//! ```text
//! V_L(theta) = tr(U H Sigma H' U'),   V(theta) - V_L(theta): e_t - e^L_t = -C F^L x^_{t-L},
//! ```
//!
//! `U` the whitening of [`super::whitening`]. The truncation error is zero for `t <= L`, and
//! `|V - V_L| <= 2 sqrt(V_L rho) + rho` with `rho = (1/N) sum ||U C F^L x^_{t-L}||^2
//! <= ||U C F^L||^2 x_rms^2`; lags are added until `||U C F^L||_F x_rms <= 1e-10 sqrt(m)`
//! (`x_rms` the start's predictor-state size, `V` starts at `m`), i.e. a relative error of
//! `V` of about `2e-10`, far below the loop's tolerance. With `L >= T - 1` the form is exact.
//! The refinement verifies the result against the exact recursion
//! ([`super::recursion::Problem::cost`]).
//!
//! `Sigma`'s blocks follow from its first block row by the shift
//! `Sigma_{i,j} = Sigma_{i-1,j-1} + y_{b-i} y_{b-j}' - y_{T-i} y_{T-j}'` (`b` the burn-in):
//! `O(T L m^2)` once per fit, then `O(L^2 m^2)`.
//!
//! Derivatives, along a direction `q = (dA, dC, dK)`, from `P_k = U C F^k`:
//! `U h_k = P_{k-1} K`, `P_k = P_{k-1} F`, `dF = dA - dK C - K dC`,
//!
//! ```text
//! dP_0 = U dC,  dP_k = dP_{k-1} F + P_{k-1} dF,  U dh_k = dP_{k-1} K + P_{k-1} dK,
//! grad_q V_L = 2 <D_q, U H Sigma>,   H_qr = 2 <D_q Sigma, D_r>,   D_q = U dH_q.
//! ```
//!
//! The Gauss-Newton matrix only shapes the step (the gradient fixes the stationary point), so
//! it is truncated earlier, at `||U C F^L||_F x_rms <= 1e-5 sqrt(m)`: a perturbation far
//! smaller than the second-order terms the Gauss-Newton matrix leaves out anyway.

use std::cell::{Ref, RefCell};

use faer::linalg::matmul::matmul;
use faer::{Accum, Mat, MatRef, Par};

use super::coords::{unpack, Layout};
use super::lagged_inputs::joint_samples;
use super::recursion::Problem;
use super::Linearisation;
use crate::linalg::{dot, symmetrize};

/// Truncation of the cost: `||U C F^L||_F x_rms <= COST_TAIL sqrt(m)`.
pub(super) const COST_TAIL: f64 = 1e-10;
/// Truncation of the Gauss-Newton matrix.
const HESSIAN_TAIL: f64 = 1e-5;

/// `Sigma` for up to `lags` lags and the truncation thresholds on `||U C F^L||_F`.
pub(super) struct Lagged {
    pub(super) n: usize,
    pub(super) m: usize,
    /// Lags held in `sigma`.
    pub(super) lags: usize,
    /// Lags at which the form is exact (`T_max - 1`).
    pub(super) exact_lags: usize,
    /// `Sigma`, materialised only as far as an evaluation has needed (at most `lags`); with
    /// inputs, the lagged products of `[u_t; y_t]` ([`super::lagged_inputs`]).
    products: RefCell<Products>,
    pub(super) cost_tail: f64,
    pub(super) hessian_tail: f64,
    /// The layout of `theta` (`mu = 0` without inputs).
    pub(super) layout: Layout,
}

/// The lags a model needs: the first `L` with `||U C F^L||_F <= tail`, or `exact` (at which
/// the form is exact), whichever comes first; `None` beyond `cap`.
pub(super) fn lags_needed(
    theta: &[f64],
    whiten: MatRef<'_, f64>,
    n: usize,
    m: usize,
    tail: f64,
    exact: usize,
    cap: usize,
) -> Option<usize> {
    let (a, c, k) = unpack(theta, n, m);
    let f = &a - &k * &c;
    let uc = whiten * &c;
    // Plain loops: the matrices are m x n, too small for a library call per lag.
    let f_rows: Vec<f64> = (0..n * n).map(|i| f[(i / n, i % n)]).collect();
    let mut p: Vec<f64> = (0..m * n).map(|i| uc[(i / n, i % n)]).collect();
    let mut next = vec![0.0; m * n];
    for lag in 1..=cap {
        for r in 0..m {
            for i in 0..n {
                next[r * n + i] = (0..n).map(|j| p[r * n + j] * f_rows[j * n + i]).sum();
            }
        }
        std::mem::swap(&mut p, &mut next);
        if lag >= exact || p.iter().map(|v| v * v).sum::<f64>().sqrt() <= tail {
            return Some(lag);
        }
    }
    None
}

impl Lagged {
    /// Thresholds from the start's predictor-state size `x_rms` (`V` starts at `m`).
    pub(super) fn tails(x_rms: f64, m: usize) -> (f64, f64) {
        let scale = (m as f64).sqrt() / x_rms;
        (COST_TAIL * scale, HESSIAN_TAIL * scale)
    }

    pub(super) fn new(problem: &Problem, lags: usize, x_rms: f64) -> Self {
        let (n, m) = (problem.n, problem.m);
        let exact_lags = problem.data.iter().map(|y| y.len() / m).max().unwrap_or(1).saturating_sub(1).max(1);
        let (cost_tail, hessian_tail) = Self::tails(x_rms, m);
        let products = if problem.layout.mu > 0 {
            Products::new(&joint_samples(problem), m + problem.layout.mu, problem.burn_in, problem.counted)
        } else {
            Products::new(&problem.data, m, problem.burn_in, problem.counted)
        };
        Self {
            n,
            m,
            lags,
            exact_lags,
            products: RefCell::new(products),
            cost_tail,
            hessian_tail,
            layout: problem.layout,
        }
    }

    /// Raises the lags held to `lags` (the products materialised so far are kept).
    pub(super) fn grow(&mut self, lags: usize) {
        self.lags = lags;
    }

    /// `Sigma` holding at least `lags <= self.lags` lags (its leading `(lags + 1) q` block).
    pub(super) fn sigma(&self, lags: usize) -> Ref<'_, Products> {
        debug_assert!(lags <= self.lags);
        self.products.borrow_mut().extend(lags, self.lags);
        self.products.borrow()
    }

    /// `V_L(theta)`; `None` if `theta` needs more lags than `sigma` holds.
    pub(super) fn cost(&self, theta: &[f64], whiten: MatRef<'_, f64>) -> Option<f64> {
        self.evaluate(theta, whiten, None).map(|lin| lin.cost)
    }

    /// `V_L`, its gradient and Gauss-Newton matrix in the coordinates of `basis`; `None` if
    /// `theta` needs more lags than `sigma` holds.
    pub(super) fn linearise(
        &self,
        theta: &[f64],
        whiten: MatRef<'_, f64>,
        basis: MatRef<'_, f64>,
    ) -> Option<Linearisation> {
        self.evaluate(theta, whiten, Some(basis))
    }

    fn evaluate(
        &self,
        theta: &[f64],
        whiten: MatRef<'_, f64>,
        basis: Option<MatRef<'_, f64>>,
    ) -> Option<Linearisation> {
        if self.layout.mu > 0 {
            return self.evaluate_inputs(theta, whiten, basis);
        }
        let (n, m) = (self.n, self.m);
        let d = basis.map_or(0, |b| b.ncols());
        let width = (self.lags + 1) * m;
        let (a, c, k) = unpack(theta, n, m);
        let f = &a - &k * &c;
        let f_rows: Vec<f64> = (0..n * n).map(|i| f[(i / n, i % n)]).collect();
        let k_rows: Vec<f64> = (0..n * m).map(|i| k[(i / m, i % m)]).collect();
        let uc = whiten * &c;
        // p[a n + j] = (U C F^{k-1})_{aj}; uh row-major m x width: U H.
        let mut p: Vec<f64> = (0..m * n).map(|i| uc[(i / n, i % n)]).collect();
        let mut p_next = vec![0.0; m * n];
        let mut uh = vec![0.0; m * width];
        for r in 0..m {
            for s in 0..=r {
                uh[r * width + s] = whiten[(r, s)];
            }
        }
        // Directions, state-major over q: df[(j n + i) d + q], dk[(j m + b) d + q],
        // dp[(a n + j) d + q]; dh[(a width + col) d + q] = (U dH_q)_{a, col} (column-major
        // d x width per output row a).
        let mut df = vec![0.0; n * n * d];
        let mut dk = vec![0.0; n * m * d];
        let mut dp = vec![0.0; m * n * d];
        let mut dp_next = vec![0.0; m * n * d];
        let mut dh = vec![0.0; m * width * d];
        if let Some(basis) = basis {
            // dF = dA - dK C - K dC and U dC, entry by entry from the packed direction
            // (theta = [vec_r A; vec_r C; vec_r K]): no temporaries per direction.
            let (oc, ok) = (n * n, n * n + m * n);
            for q in 0..d {
                let dir = |p: usize| basis[(p, q)];
                for j in 0..n {
                    for i in 0..n {
                        let mut v = dir(j * n + i);
                        for b in 0..m {
                            v -= dir(ok + j * m + b) * c[(b, i)] + k_rows[j * m + b] * dir(oc + b * n + i);
                        }
                        df[(j * n + i) * d + q] = v;
                    }
                    for b in 0..m {
                        dk[(j * m + b) * d + q] = dir(ok + j * m + b);
                    }
                }
                for r in 0..m {
                    for j in 0..n {
                        dp[(r * n + j) * d + q] = (0..=r).map(|s| whiten[(r, s)] * dir(oc + s * n + j)).sum();
                    }
                }
            }
        }
        let mut lags = None;
        let mut hessian_lags = None;
        for lag in 1..=self.lags {
            // U h_k = P_{k-1} K and U dh_k = dP_{k-1} K + P_{k-1} dK, with the sign of H.
            for r in 0..m {
                let pr = &p[r * n..(r + 1) * n];
                for b in 0..m {
                    let col = lag * m + b;
                    uh[r * width + col] = -(0..n).map(|j| pr[j] * k_rows[j * m + b]).sum::<f64>();
                    if d > 0 {
                        let out = &mut dh[(r * width + col) * d..(r * width + col + 1) * d];
                        for j in 0..n {
                            let (kj, pj) = (k_rows[j * m + b], pr[j]);
                            let (dpj, dkj) =
                                (&dp[(r * n + j) * d..(r * n + j + 1) * d], &dk[(j * m + b) * d..(j * m + b + 1) * d]);
                            for ((v, s), t) in out.iter_mut().zip(dpj).zip(dkj) {
                                *v -= s * kj + pj * t;
                            }
                        }
                    }
                }
            }
            // P_k = P_{k-1} F and dP_k = dP_{k-1} F + P_{k-1} dF.
            for r in 0..m {
                for i in 0..n {
                    p_next[r * n + i] = (0..n).map(|j| p[r * n + j] * f_rows[j * n + i]).sum();
                    if d > 0 {
                        let out = &mut dp_next[(r * n + i) * d..(r * n + i + 1) * d];
                        out.iter_mut().for_each(|v| *v = 0.0);
                        for j in 0..n {
                            let (fji, pj) = (f_rows[j * n + i], p[r * n + j]);
                            let (dpj, dfj) =
                                (&dp[(r * n + j) * d..(r * n + j + 1) * d], &df[(j * n + i) * d..(j * n + i + 1) * d]);
                            for ((v, s), t) in out.iter_mut().zip(dpj).zip(dfj) {
                                *v += s * fji + pj * t;
                            }
                        }
                    }
                }
            }
            std::mem::swap(&mut p, &mut p_next);
            std::mem::swap(&mut dp, &mut dp_next);
            let size = p.iter().map(|v| v * v).sum::<f64>().sqrt();
            if hessian_lags.is_none() && (size <= self.hessian_tail || lag >= self.exact_lags) {
                hessian_lags = Some(lag);
            }
            if size <= self.cost_tail || lag >= self.exact_lags {
                lags = Some(lag);
                break;
            }
        }
        let lags = lags?;
        let used = (lags + 1) * m;
        let held = self.sigma(lags);
        let sigma = held.view(used);
        let uh = MatRef::from_row_major_slice(&uh, m, width).subcols(0, used);
        // Bt = Sigma (U H)' (used x m); V_L = <U H, Bt'>.
        let mut bt = Mat::<f64>::zeros(used, m);
        matmul(bt.as_mut(), Accum::Replace, sigma, uh.transpose(), 1.0, Par::Seq);
        let cost: f64 = (0..m).map(|r| (0..used).map(|col| uh[(r, col)] * bt[(col, r)]).sum::<f64>()).sum();
        if d == 0 {
            return Some(Linearisation { cost, gradient: Vec::new(), hessian: Mat::zeros(0, 0) });
        }
        let h_used = (hessian_lags.unwrap_or(lags) + 1) * m;
        let sigma_h = sigma.submatrix(0, 0, h_used, h_used);
        let mut grad = Mat::<f64>::zeros(d, 1);
        let mut hessian = Mat::<f64>::zeros(d, d);
        let mut e = Mat::<f64>::zeros(d, h_used);
        for r in 0..m {
            let dr = MatRef::from_column_major_slice(&dh[r * width * d..(r + 1) * width * d], d, width);
            matmul(grad.as_mut(), Accum::Add, dr.subcols(0, used), bt.as_ref().subcols(r, 1), 2.0, Par::Seq);
            let dr_h = dr.subcols(0, h_used);
            matmul(e.as_mut(), Accum::Replace, dr_h, sigma_h, 1.0, Par::Seq);
            matmul(hessian.as_mut(), Accum::Add, e.as_ref(), dr_h.transpose(), 2.0, Par::Seq);
        }
        Some(Linearisation {
            cost,
            gradient: (0..d).map(|q| grad[(q, 0)]).collect(),
            hessian: symmetrize(hessian.as_ref()),
        })
    }
}

/// Samples per chunk of the lagged sums (32 KiB of one output).
const CHUNK: usize = 4096;

/// `Sigma = (1/N) sum_t z_t z_t'` over the counted samples of every trajectory
/// (`z_t = [y_t; ...; y_{t-lags}]`, zero before the record), `(lags + 1) m` square.
#[cfg(test)]
pub(super) fn lagged_products(problem: &Problem, lags: usize) -> Mat<f64> {
    let mut products = Products::new(&problem.data, problem.m, problem.burn_in, problem.counted);
    products.extend(lags, lags);
    products.view((lags + 1) * problem.m).to_owned()
}

/// The lagged products of row-major data of `q` entries per sample (with inputs, the joint
/// samples `[u_t; y_t]` of [`super::lagged_inputs`]), materialised a block column at a time:
/// extending them to more lags computes only the new blocks, each by the same operations as
/// a build at once, so the numbers do not depend on how the lags were reached.
pub(super) struct Products {
    q: usize,
    burn_in: usize,
    scale: f64,
    /// Output-major copy of each trajectory longer than the burn-in (`q` series).
    cols: Vec<Vec<Vec<f64>>>,
    /// Per trajectory, its own (unnormalised) blocks `(i, filled)`, `i = 0 ..= filled`, each
    /// `q x q` row-major: where the shift recursion continues from.
    frontier: Vec<Vec<f64>>,
    /// Lags materialised (`None`: none yet).
    filled: Option<usize>,
    /// Scratch of [`Self::extend`]: the new first-row blocks, a trajectory's new block column.
    first: Vec<f64>,
    column: Vec<f64>,
    /// The normalised sums, `(filled + 1) q` square, column-major with columns `stride`
    /// apart (room for the lags the caller may ask for, so that new columns are appended).
    sigma: Vec<f64>,
    stride: usize,
}

impl Products {
    fn new(data: &[Vec<f64>], q: usize, burn_in: usize, counted: usize) -> Self {
        let cols: Vec<Vec<Vec<f64>>> = data
            .iter()
            .filter(|y| y.len() / q > burn_in)
            .map(|y| {
                let len = y.len() / q;
                (0..q).map(|a| (0..len).map(|t| y[t * q + a]).collect()).collect()
            })
            .collect();
        let frontier = vec![Vec::new(); cols.len()];
        Self {
            q,
            burn_in,
            scale: 1.0 / counted as f64,
            cols,
            frontier,
            filled: None,
            first: Vec::new(),
            column: Vec::new(),
            sigma: Vec::new(),
            stride: 0,
        }
    }

    /// The leading `used x used` block of `Sigma` (`used <= (filled + 1) q`).
    pub(super) fn view(&self, used: usize) -> MatRef<'_, f64> {
        debug_assert!(self.filled.is_some_and(|f| used <= (f + 1) * self.q));
        MatRef::from_column_major_slice_with_stride(&self.sigma, used, used, self.stride)
    }

    /// Materialises the blocks up to `lags` lags; `held` (at least `lags`) is the most the
    /// caller may ask for, the room reserved.
    ///
    /// First block row: `Sigma_{0, delta} = sum_{t=b}^{len-1} y_t y_{t-delta}'`, summed over
    /// chunks of CHUNK samples with every new lag per chunk, so that a chunk's outputs (and
    /// the lagged ones) stay in cache. Then, block column by block column,
    /// `Sigma_{i, i+delta} = Sigma_{i-1, i-1+delta} + y_{b-i} y_{b-i-delta}' - y_{len-i} y_{len-i-delta}'`
    /// (terms before the record are zero); the blocks below the diagonal are the mirror.
    fn extend(&mut self, lags: usize, held: usize) {
        let start = match self.filled {
            Some(f) if f >= lags => return,
            Some(f) => f + 1,
            None => 0,
        };
        let (q, b) = (self.q, self.burn_in);
        let qq = q * q;
        let width = (lags + 1) * q;
        if width > self.stride {
            // Wider columns: the blocks so far are moved once.
            let stride = (held.max(lags) + 1) * q;
            let old = self.filled.map_or(0, |f| (f + 1) * q);
            let mut wider = vec![0.0; stride * old];
            for col in 0..old {
                wider[col * stride..col * stride + old]
                    .copy_from_slice(&self.sigma[col * self.stride..col * self.stride + old]);
            }
            self.sigma = wider;
            self.stride = stride;
        }
        let ld = self.stride;
        self.sigma.resize(ld * width, 0.0);
        let (first, cur, sigma) = (&mut self.first, &mut self.column, &mut self.sigma);
        first.clear();
        first.resize((lags + 1 - start) * qq, 0.0);
        for (cols, frontier) in self.cols.iter().zip(self.frontier.iter_mut()) {
            let len = cols[0].len();
            for c0 in (b..len).step_by(CHUNK) {
                let c1 = (c0 + CHUNK).min(len);
                for delta in start..=lags {
                    let lo = c0.max(delta);
                    if lo >= c1 {
                        continue;
                    }
                    for r in 0..q {
                        for s in 0..q {
                            first[((delta - start) * q + r) * q + s] +=
                                dot(&cols[r][lo..c1], &cols[s][lo - delta..c1 - delta]);
                        }
                    }
                }
            }
            // `frontier` holds the blocks (i, j - 1), `cur` receives (i, j), i = 0 ..= j. Block
            // (i, j) adds y_{b-i} y_{b-j}' if b >= j and subtracts y_{len-i} y_{len-j}' if
            // len >= j (each in that order, as one expression per entry).
            for j in start..=lags {
                cur.clear();
                cur.resize((j + 1) * qq, 0.0);
                cur[..qq].copy_from_slice(&first[(j - start) * qq..(j - start + 1) * qq]);
                first[(j - start) * qq..(j - start + 1) * qq].iter_mut().for_each(|v| *v = 0.0);
                // (j = 0 has no shifted blocks.)
                let (head, tail) = (j > 0 && b >= j, j > 0 && len >= j);
                for r in 0..q {
                    let yr = &cols[r];
                    for s in 0..q {
                        let ys = &cols[s];
                        let (hs, ts) = (if head { ys[b - j] } else { 0.0 }, if tail { ys[len - j] } else { 0.0 });
                        for i in 1..=j {
                            let mut v = frontier[((i - 1) * q + r) * q + s];
                            if head {
                                v += yr[b - i] * hs;
                            }
                            if tail {
                                v -= yr[len - i] * ts;
                            }
                            cur[(i * q + r) * q + s] = v;
                        }
                    }
                }
                for i in 0..=j {
                    for s in 0..q {
                        let col = &mut sigma[(j * q + s) * ld + i * q..(j * q + s) * ld + (i + 1) * q];
                        for (r, acc) in col.iter_mut().enumerate() {
                            *acc += cur[(i * q + r) * q + s];
                        }
                    }
                }
                std::mem::swap(frontier, cur);
            }
        }
        let scale = self.scale;
        for j in start..=lags {
            for s in 0..q {
                let c = j * q + s;
                for row in 0..(j + 1) * q {
                    let v = sigma[c * ld + row] * scale;
                    sigma[c * ld + row] = v;
                    if row < j * q {
                        sigma[row * ld + c] = v;
                    }
                }
            }
        }
        self.filled = Some(lags);
    }
}
