//! The lagged form of [`super::lagged`] with measured inputs. With `x^_0 = 0` the residual of
//! the predictor of [`super::inputs`] is a linear filter of the joint samples
//! `w_t = [u_t; y_t]` (`q = m_u + m` entries):
//!
//! ```text
//! e_t = [-D, I] w_t - sum_{k=1}^{t} C F^{k-1} M w_{t-k},   M = [B - K D, K],   F = A - K C,
//! ```
//!
//! so with `z_t = [w_t; ...; w_{t-L}]`, `H = [[-D, I], -C M, -C F M, ..., -C F^{L-1} M]` and
//! the exact lagged products `Sigma = (1/N) sum_t z_t z_t'`, `V_L = tr(U H Sigma H' U')`, the
//! truncation `e_t - e^L_t = -C F^L x^_{t-L}` and its bound are those of the output-only form
//! (the same lags). Along a direction `(dA, dC, dK, dB, dD)`, with `P_k = U C F^k`:
//!
//! ```text
//! U dH_0 = [-U dD, 0],   U dH_k = -(dP_{k-1} M + P_{k-1} dM),   dM = [dB - dK D - K dD, dK],
//! dP_0 = U dC,   dP_k = dP_{k-1} F + P_{k-1} dF,   dF = dA - dK C - K dC.
//! ```

use faer::linalg::matmul::matmul;
use faer::{Accum, Mat, MatRef, Par};

use super::coords::unpack;
use super::lagged::Lagged;
use super::recursion::Problem;
use super::Linearisation;
use crate::linalg::symmetrize;

/// The joint samples `[u_t; y_t]` of each trajectory, row-major (`m_u + m` entries a sample),
/// whose lagged products are `Sigma`.
pub(super) fn joint_samples(problem: &Problem) -> Vec<Vec<f64>> {
    let (m, mu) = (problem.m, problem.layout.mu);
    problem
        .data
        .iter()
        .zip(&problem.inputs)
        .map(|(y, u)| {
            let mut w = Vec::with_capacity(y.len() + u.len());
            for (yk, uk) in y.chunks_exact(m).zip(u.chunks_exact(mu)) {
                w.extend_from_slice(uk);
                w.extend_from_slice(yk);
            }
            w
        })
        .collect()
}

impl Lagged {
    /// [`Lagged`]'s evaluation with inputs (module docs); `None` if `theta` needs more lags
    /// than `sigma` holds.
    pub(super) fn evaluate_inputs(
        &self,
        theta: &[f64],
        whiten: MatRef<'_, f64>,
        basis: Option<MatRef<'_, f64>>,
    ) -> Option<Linearisation> {
        let (n, m, mu) = (self.n, self.m, self.layout.mu);
        let q = m + mu;
        let d = basis.map_or(0, |b| b.ncols());
        let width = (self.lags + 1) * q;
        let (a, c, k) = unpack(theta, n, m);
        let (b, dd) = self.layout.unpack_inputs(theta);
        let f = &a - &k * &c;
        let f_rows: Vec<f64> = (0..n * n).map(|i| f[(i / n, i % n)]).collect();
        // M = [B - K D, K], row-major n x q.
        let bkd = &b - &k * &dd;
        let m_rows: Vec<f64> =
            (0..n * q).map(|i| if i % q < mu { bkd[(i / q, i % q)] } else { k[(i / q, i % q - mu)] }).collect();
        let uc = whiten * &c;
        let ud = whiten * &dd;
        let mut p: Vec<f64> = (0..m * n).map(|i| uc[(i / n, i % n)]).collect();
        let mut p_next = vec![0.0; m * n];
        // U H, row-major m x width; lag 0: U [-D, I].
        let mut uh = vec![0.0; m * width];
        for r in 0..m {
            for l in 0..mu {
                uh[r * width + l] = -ud[(r, l)];
            }
            for s in 0..=r {
                uh[r * width + mu + s] = whiten[(r, s)];
            }
        }
        // Per direction (state-major over the directions): df[(j n + i) d + dq],
        // dm[(j q + l) d + dq], dp[(r n + j) d + dq]; dh[(r width + col) d + dq] = (U dH)_{r,col}.
        let mut df = vec![0.0; n * n * d];
        let mut dm = vec![0.0; n * q * d];
        let mut dp = vec![0.0; m * n * d];
        let mut dp_next = vec![0.0; m * n * d];
        let mut dh = vec![0.0; m * width * d];
        if let Some(basis) = basis {
            for dq in 0..d {
                let dir: Vec<f64> = (0..basis.nrows()).map(|i| basis[(i, dq)]).collect();
                let (da, dc, dk) = unpack(&dir, n, m);
                let (db, ddd) = self.layout.unpack_inputs(&dir);
                let dfm = &da - &dk * &c - &k * &dc;
                let dbm = &db - &dk * &dd - &k * &ddd;
                let udc = whiten * &dc;
                let udd = whiten * &ddd;
                for j in 0..n {
                    for i in 0..n {
                        df[(j * n + i) * d + dq] = dfm[(j, i)];
                    }
                    for l in 0..mu {
                        dm[(j * q + l) * d + dq] = dbm[(j, l)];
                    }
                    for l in 0..m {
                        dm[(j * q + mu + l) * d + dq] = dk[(j, l)];
                    }
                }
                for r in 0..m {
                    for j in 0..n {
                        dp[(r * n + j) * d + dq] = udc[(r, j)];
                    }
                    for l in 0..mu {
                        dh[(r * width + l) * d + dq] = -udd[(r, l)];
                    }
                }
            }
        }
        let mut lags = None;
        let mut hessian_lags = None;
        for lag in 1..=self.lags {
            // U H_k = -P_{k-1} M and U dH_k = -(dP_{k-1} M + P_{k-1} dM).
            for r in 0..m {
                let pr = &p[r * n..(r + 1) * n];
                for l in 0..q {
                    let col = lag * q + l;
                    uh[r * width + col] = -(0..n).map(|j| pr[j] * m_rows[j * q + l]).sum::<f64>();
                    if d > 0 {
                        let out = &mut dh[(r * width + col) * d..(r * width + col + 1) * d];
                        for j in 0..n {
                            let (mj, pj) = (m_rows[j * q + l], pr[j]);
                            let (dpj, dmj) =
                                (&dp[(r * n + j) * d..(r * n + j + 1) * d], &dm[(j * q + l) * d..(j * q + l + 1) * d]);
                            for ((v, s), t) in out.iter_mut().zip(dpj).zip(dmj) {
                                *v -= s * mj + pj * t;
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
        let used = (lags + 1) * q;
        let held = self.sigma(lags);
        let sigma = held.view(used);
        let uh = MatRef::from_row_major_slice(&uh, m, width).subcols(0, used);
        let mut bt = Mat::<f64>::zeros(used, m);
        matmul(bt.as_mut(), Accum::Replace, sigma, uh.transpose(), 1.0, Par::Seq);
        let cost: f64 = (0..m).map(|r| (0..used).map(|col| uh[(r, col)] * bt[(col, r)]).sum::<f64>()).sum();
        if d == 0 {
            return Some(Linearisation { cost, gradient: Vec::new(), hessian: Mat::zeros(0, 0) });
        }
        let h_used = (hessian_lags.unwrap_or(lags) + 1) * q;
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
