//! The exact predictor recursions over the data: cost, residual covariance, and the
//! cost, gradient and Gauss-Newton matrix from the directional sensitivity recursions
//! (module docs of [`super`]). Each call is one pass over the data, `O(T)`.

use faer::linalg::matmul::matmul;
use faer::{Accum, Mat, MatRef, Par};

use super::coords::{ddlc_basis, unpack, Layout};
use super::Linearisation;
use crate::error::Result;
use crate::linalg::{spectral_radius, symmetrize};

/// The data, row-major per trajectory, and the sizes.
pub(super) struct Problem {
    pub(super) data: Vec<Vec<f64>>,
    pub(super) n: usize,
    pub(super) m: usize,
    /// Samples of each trajectory whose residuals are not counted.
    pub(super) burn_in: usize,
    /// Residuals counted, over all trajectories.
    pub(super) counted: usize,
    /// The measured inputs, row-major per trajectory (empty without inputs, [`super::inputs`]).
    pub(super) inputs: Vec<Vec<f64>>,
    /// The layout of `theta` (`mu = 0` without inputs).
    pub(super) layout: Layout,
}

impl Problem {
    pub(super) fn new(trajectories: &[MatRef<'_, f64>], n: usize, m: usize, burn_in: usize) -> Self {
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
        let counted = crate::identify::counted_residuals(trajectories, burn_in);
        let layout = Layout { n, m, mu: 0, feedthrough: false };
        Self { data, n, m, burn_in, counted, inputs: Vec::new(), layout }
    }

    pub(super) fn closed_loop(&self, theta: &[f64]) -> Mat<f64> {
        let (a, c, k) = unpack(theta, self.n, self.m);
        &a - &k * &c
    }

    pub(super) fn spectral_radius(&self, theta: &[f64]) -> Result<f64> {
        spectral_radius(self.closed_loop(theta).as_ref())
    }

    /// The DDLC basis at `theta` for this problem's layout ([`super::coords`]).
    pub(super) fn basis(&self, theta: &[f64]) -> Result<Mat<f64>> {
        if self.layout.mu > 0 {
            self.layout.ddlc_basis(theta)
        } else {
            ddlc_basis(theta, self.n, self.m)
        }
    }

    /// The shortest trajectory's length.
    pub(super) fn shortest(&self) -> usize {
        self.data.iter().map(|y| y.len() / self.m).min().unwrap_or(0)
    }

    /// Runs the predictor; `visit(e_k, x^_k)` for every counted sample (past the burn-in).
    /// Small orders with one or two outputs run a loop of fixed size (unrolled, its state in
    /// registers; the arithmetic in the same order, so the same numbers as the general loop).
    pub(super) fn run(&self, theta: &[f64], visit: impl FnMut(&[f64], &[f64])) {
        if self.layout.mu > 0 {
            return self.run_inputs(theta, visit);
        }
        match (self.n, self.m) {
            (1, 1) => self.run_fixed::<1, 1>(theta, visit),
            (2, 1) => self.run_fixed::<2, 1>(theta, visit),
            (3, 1) => self.run_fixed::<3, 1>(theta, visit),
            (4, 1) => self.run_fixed::<4, 1>(theta, visit),
            (2, 2) => self.run_fixed::<2, 2>(theta, visit),
            (3, 2) => self.run_fixed::<3, 2>(theta, visit),
            (4, 2) => self.run_fixed::<4, 2>(theta, visit),
            _ => self.run_any(theta, visit),
        }
    }

    /// [`Self::run`] for `n = N`, `m = M`.
    pub(super) fn run_fixed<const N: usize, const M: usize>(
        &self,
        theta: &[f64],
        mut visit: impl FnMut(&[f64], &[f64]),
    ) {
        debug_assert!(self.n == N && self.m == M);
        let f = self.closed_loop(theta);
        let (_, c, k) = unpack(theta, N, M);
        let f_rows: [[f64; N]; N] = std::array::from_fn(|i| std::array::from_fn(|j| f[(i, j)]));
        let c_rows: [[f64; N]; M] = std::array::from_fn(|r| std::array::from_fn(|j| c[(r, j)]));
        let k_rows: [[f64; M]; N] = std::array::from_fn(|i| std::array::from_fn(|j| k[(i, j)]));
        for y in &self.data {
            let mut x = [0.0; N];
            for (step, yk) in y.chunks_exact(M).enumerate() {
                let mut e = [0.0; M];
                for r in 0..M {
                    let mut acc = 0.0;
                    for j in 0..N {
                        acc += c_rows[r][j] * x[j];
                    }
                    e[r] = yk[r] - acc;
                }
                if step >= self.burn_in {
                    visit(&e, &x);
                }
                let mut next = [0.0; N];
                for i in 0..N {
                    let (mut fx, mut ky) = (0.0, 0.0);
                    for j in 0..N {
                        fx += f_rows[i][j] * x[j];
                    }
                    for j in 0..M {
                        ky += k_rows[i][j] * yk[j];
                    }
                    next[i] = fx + ky;
                }
                x = next;
            }
        }
    }

    /// [`Self::run`] for any `n`, `m`.
    pub(super) fn run_any(&self, theta: &[f64], mut visit: impl FnMut(&[f64], &[f64])) {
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
                // Zipped slices rather than indices: no bounds checks in the loop that
                // every exact pass over the data runs.
                for ((er, &yr), cr) in e.iter_mut().zip(yk).zip(c_rows.chunks_exact(n)) {
                    *er = yr - cr.iter().zip(&x).map(|(u, v)| u * v).sum::<f64>();
                }
                if step >= self.burn_in {
                    visit(&e, &x);
                }
                for ((ni, fi), ki) in next.iter_mut().zip(f_rows.chunks_exact(n)).zip(k_rows.chunks_exact(m)) {
                    *ni = fi.iter().zip(&x).map(|(u, v)| u * v).sum::<f64>()
                        + ki.iter().zip(yk).map(|(u, v)| u * v).sum::<f64>();
                }
                std::mem::swap(&mut x, &mut next);
            }
        }
    }

    /// `V(theta) = (1/N) sum ||U e_k||^2`.
    pub(super) fn cost(&self, theta: &[f64], whiten: MatRef<'_, f64>) -> f64 {
        let m = self.m;
        let u_rows: Vec<f64> = (0..m * m).map(|i| whiten[(i / m, i % m)]).collect();
        let mut acc = 0.0;
        self.run(theta, |e, _| {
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

    /// The root mean square `sqrt((1/N) sum ||x^_k||^2)` of the predictor's state over the
    /// counted samples (the scale of the truncation bound of [`super::lagged`]).
    #[cfg(test)]
    pub(super) fn state_rms(&self, theta: &[f64]) -> f64 {
        let mut acc = 0.0;
        self.run(theta, |_, x| acc += x.iter().map(|v| v * v).sum::<f64>());
        (acc / self.counted as f64).sqrt()
    }

    /// [`Self::residual_covariance`] and [`Self::state_rms`] in one pass over the data.
    pub(super) fn residual_covariance_and_state_rms(&self, theta: &[f64]) -> (Mat<f64>, f64) {
        let m = self.m;
        let mut acc = Mat::<f64>::zeros(m, m);
        let mut xx = 0.0;
        self.run(theta, |e, x| {
            for i in 0..m {
                for j in 0..m {
                    acc[(i, j)] += e[i] * e[j];
                }
            }
            xx += x.iter().map(|v| v * v).sum::<f64>();
        });
        let scale = 1.0 / self.counted as f64;
        (symmetrize((acc * scale).as_ref()), (xx * scale).sqrt())
    }

    /// `(1/N) sum e_k e_k'`.
    pub(super) fn residual_covariance(&self, theta: &[f64]) -> Mat<f64> {
        let m = self.m;
        let mut acc = Mat::<f64>::zeros(m, m);
        self.run(theta, |e, _| {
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
    pub(super) fn linearise(&self, theta: &[f64], whiten: MatRef<'_, f64>, basis: MatRef<'_, f64>) -> Linearisation {
        if self.layout.mu > 0 {
            return self.linearise_inputs(theta, whiten, basis);
        }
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
