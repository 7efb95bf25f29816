//! The predictor with measured inputs and its directional sensitivities (module docs of
//! [`super`]): over `theta = (A, C, K, B, D)` ([`super::coords::Layout`]),
//!
//! ```text
//! e_k = y_k - C x^_k - D u_k,   x^_{k+1} = A x^_k + B u_k + K e_k = (A - K C) x^_k + (B - K D) u_k + K y_k,
//! ```
//!
//! `x^_0 = 0`, and along a direction `q = (dA, dC, dK, dB, dD)` (`dD = 0` without feedthrough)
//! with `xi_k = d x^_k / d s_q`,
//!
//! ```text
//! d e_k / d s_q = -C xi_k - dC x^_k - dD u_k,
//! xi_{k+1} = (A - K C) xi_k + (dA - K dC) x^_k + dK e_k + (dB - K dD) u_k,   xi_0 = 0.
//! ```
//!
//! Without inputs these are the recursions of [`super::recursion`], which keeps its own code:
//! the output-only path never comes here.

use faer::linalg::matmul::matmul;
use faer::{Accum, Mat, MatRef, Par};

use super::coords::{unpack, Layout};
use super::recursion::Problem;
use super::Linearisation;
use crate::linalg::symmetrize;

/// Steps per block of the Gauss-Newton products in [`Problem::linearise_inputs`].
const CHUNK: usize = 64;

/// Row-major copy of a `T x cols` matrix.
fn row_major(x: MatRef<'_, f64>) -> Vec<f64> {
    let mut v = Vec::with_capacity(x.nrows() * x.ncols());
    for k in 0..x.nrows() {
        for j in 0..x.ncols() {
            v.push(x[(k, j)]);
        }
    }
    v
}

/// `M` row-major.
fn rows_of(x: &Mat<f64>) -> Vec<f64> {
    row_major(x.as_ref())
}

impl Problem {
    /// The problem with the inputs `u_i` (`T_i x m_u`, the rows of `y_i`) that drove the
    /// outputs; `D` a parameter only with `feedthrough`.
    pub(super) fn with_inputs(
        trajectories: &[MatRef<'_, f64>],
        inputs: &[MatRef<'_, f64>],
        n: usize,
        m: usize,
        feedthrough: bool,
        burn_in: usize,
    ) -> Self {
        let mut problem = Self::new(trajectories, n, m, burn_in);
        let mu = inputs.first().map_or(0, |u| u.ncols());
        problem.inputs = inputs.iter().map(|u| row_major(*u)).collect();
        problem.layout = Layout { n, m, mu, feedthrough };
        problem
    }

    /// [`Problem::run`] with inputs: `visit(e_k, x^_k)` for every counted sample.
    pub(super) fn run_inputs(&self, theta: &[f64], mut visit: impl FnMut(&[f64], &[f64])) {
        let (n, m, mu) = (self.n, self.m, self.layout.mu);
        let (a, c, k) = unpack(theta, n, m);
        let (b, d) = self.layout.unpack_inputs(theta);
        let (a_rows, c_rows, k_rows, b_rows, d_rows) =
            (rows_of(&a), rows_of(&c), rows_of(&k), rows_of(&b), rows_of(&d));
        let dot = |x: &[f64], y: &[f64]| x.iter().zip(y).map(|(u, v)| u * v).sum::<f64>();
        let mut x = vec![0.0; n];
        let mut next = vec![0.0; n];
        let mut e = vec![0.0; m];
        for (y, u) in self.data.iter().zip(&self.inputs) {
            x.iter_mut().for_each(|v| *v = 0.0);
            for (step, (yk, uk)) in y.chunks_exact(m).zip(u.chunks_exact(mu)).enumerate() {
                for (r, er) in e.iter_mut().enumerate() {
                    *er = yk[r] - dot(&c_rows[r * n..(r + 1) * n], &x) - dot(&d_rows[r * mu..(r + 1) * mu], uk);
                }
                if step >= self.burn_in {
                    visit(&e, &x);
                }
                for (i, ni) in next.iter_mut().enumerate() {
                    *ni = dot(&a_rows[i * n..(i + 1) * n], &x)
                        + dot(&b_rows[i * mu..(i + 1) * mu], uk)
                        + dot(&k_rows[i * m..(i + 1) * m], &e);
                }
                std::mem::swap(&mut x, &mut next);
            }
        }
    }

    /// [`Problem::linearise`] with inputs (module docs): the sensitivities state-major
    /// (`xi[i d + q]`), the whitened Jacobian rows of [`CHUNK`] steps in one block, all buffers
    /// allocated before the pass.
    pub(super) fn linearise_inputs(
        &self,
        theta: &[f64],
        whiten: MatRef<'_, f64>,
        basis: MatRef<'_, f64>,
    ) -> Linearisation {
        let (n, m, mu) = (self.n, self.m, self.layout.mu);
        let d = basis.ncols();
        // z_k = [x^_k; e_k; u_k].
        let nz = n + m + mu;
        let (a, c, k) = unpack(theta, n, m);
        let (b, dd) = self.layout.unpack_inputs(theta);
        let f = &a - &k * &c;
        let uc = whiten * &c;
        let (f_rows, c_rows, uc_rows, k_rows) = (rows_of(&f), rows_of(&c), rows_of(&uc), rows_of(&k));
        let (a_rows, b_rows, d_rows) = (rows_of(&a), rows_of(&b), rows_of(&dd));
        let u_rows: Vec<f64> = (0..m * m).map(|i| whiten[(i / m, i % m)]).collect();
        // forcing[(i nz + l) d + q] = [dA_q - K dC_q, dK_q, dB_q - K dD_q]_{il} (acting on z_k);
        // udc[(r n + j) d + q] = (U dC_q)_{rj}, udd[(r mu + l) d + q] = (U dD_q)_{rl}.
        let mut forcing = vec![0.0; n * nz * d];
        let mut udc = vec![0.0; m * n * d];
        let mut udd = vec![0.0; m * mu * d];
        for q in 0..d {
            let dir: Vec<f64> = (0..basis.nrows()).map(|i| basis[(i, q)]).collect();
            let (da, dc, dk) = unpack(&dir, n, m);
            let (db, ddd) = self.layout.unpack_inputs(&dir);
            let g = &da - &k * &dc;
            let h = &db - &k * &ddd;
            let wc = whiten * &dc;
            let wd = whiten * &ddd;
            for i in 0..n {
                for l in 0..n {
                    forcing[(i * nz + l) * d + q] = g[(i, l)];
                }
                for l in 0..m {
                    forcing[(i * nz + n + l) * d + q] = dk[(i, l)];
                }
                for l in 0..mu {
                    forcing[(i * nz + n + m + l) * d + q] = h[(i, l)];
                }
            }
            for r in 0..m {
                for j in 0..n {
                    udc[(r * n + j) * d + q] = wc[(r, j)];
                }
                for l in 0..mu {
                    udd[(r * mu + l) * d + q] = wd[(r, l)];
                }
            }
        }
        let rows = CHUNK * m;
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
        let dot = |x: &[f64], y: &[f64]| x.iter().zip(y).map(|(u, v)| u * v).sum::<f64>();
        for (y, u) in self.data.iter().zip(&self.inputs) {
            z.iter_mut().for_each(|v| *v = 0.0);
            xi.iter_mut().for_each(|v| *v = 0.0);
            for (step, (yk, uk)) in y.chunks_exact(m).zip(u.chunks_exact(mu)).enumerate() {
                z[n + m..].copy_from_slice(uk);
                // e = y - C x^ - D u.
                for r in 0..m {
                    z[n + r] =
                        yk[r] - dot(&c_rows[r * n..(r + 1) * n], &z[..n]) - dot(&d_rows[r * mu..(r + 1) * mu], uk);
                }
                if step >= self.burn_in {
                    // U e and U d e / d s = -U C xi - U dC x^ - U dD u.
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
                        for (l, &ul) in uk.iter().enumerate() {
                            for (v, w) in row.iter_mut().zip(&udd[(r * mu + l) * d..(r * mu + l + 1) * d]) {
                                *v -= ul * w;
                            }
                        }
                    }
                    filled += m;
                    if filled == rows {
                        flush(&jac, &res, filled, &mut hessian, &mut grad);
                        filled = 0;
                    }
                }
                // xi_{k+1} = F xi_k + [dA - K dC, dK, dB - K dD] z_k.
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
                // x^_{k+1} = A x^_k + B u_k + K e_k, as in [`Problem::run_inputs`].
                for (i, xn) in x_next.iter_mut().enumerate() {
                    *xn = dot(&a_rows[i * n..(i + 1) * n], &z[..n])
                        + dot(&b_rows[i * mu..(i + 1) * mu], uk)
                        + dot(&k_rows[i * m..(i + 1) * m], &z[n..n + m]);
                }
                z[..n].copy_from_slice(&x_next);
            }
        }
        if filled > 0 {
            flush(&jac, &res, filled, &mut hessian, &mut grad);
        }
        let scale = 1.0 / self.counted as f64;
        Linearisation {
            cost: cost * scale,
            gradient: (0..d).map(|q| 2.0 * scale * grad[(q, 0)]).collect(),
            hessian: symmetrize(hessian.as_ref()) * (2.0 * scale),
        }
    }
}

#[cfg(test)]
#[path = "inputs_tests.rs"]
mod tests;
