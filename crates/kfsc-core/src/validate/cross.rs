//! Cross-correlation of the normalised innovations with the measured inputs.
//!
//! With the normalised innovations `nu_k` at the steps `k` used (complete rows after `skip`,
//! `T_used` of them) and the inputs `u_k`, each demeaned over the rows it enters:
//!
//! ```text
//! r_ij(l) = sum_{k used, k >= l} (nu_{k,i} - nu-bar_i)(u_{k-l,j} - u-bar_j)
//!           / (T_used sd(nu_i) sd(u_j)),          l = 0 .. L
//! ```
//!
//! (MATLAB's `resid`: the input leads by `l` steps). If the model is right, `nu_k` is white
//! and independent of the inputs up to step `k` (open loop), so each `r_ij(l)` is
//! approximately `N(0, 1 / T_used)` whatever the input's spectrum, and lies within the same
//! 99% band `+- 2.576 / sqrt(T_used)` as the autocorrelations but for about 1% of them. A
//! wrong `B` or `D` leaves a part of the input in the innovations: large `r_ij(l)` at the lags
//! where the input's effect is misfitted.

use faer::{Mat, MatRef};

use super::portmanteau::Z_995;

/// The cross-correlations and their band.
#[derive(Debug, Clone, PartialEq)]
pub struct CrossCorrelation {
    /// `values[i][j][l] = r_ij(l)`: output `i`'s normalised innovation, input `j`, lag `l`
    /// (`0 .. L`).
    pub values: Vec<Vec<Vec<f64>>>,
    /// `L`.
    pub lags: usize,
    /// `2.576 / sqrt(T_used)`.
    pub band_99: f64,
    /// Fraction of all the `r_ij(l)`, `l = 0 .. L`, outside the band.
    pub fraction_outside_band: f64,
}

/// The cross-correlation of `nu` (row `r` at step `steps[r]`) with `u` (`T x m_u`) at lags
/// `0 .. lags` (module docs). An input that is constant gives NaN correlations.
pub fn cross_correlation(nu: MatRef<'_, f64>, steps: &[usize], u: MatRef<'_, f64>, lags: usize) -> CrossCorrelation {
    let (used, m) = nu.shape();
    let mu = u.ncols();
    let mean = |f: &dyn Fn(usize) -> f64, count: usize| (0..count).map(f).sum::<f64>() / count as f64;
    let nu_mean: Vec<f64> = (0..m).map(|i| mean(&|r| nu[(r, i)], used)).collect();
    let nu_sd: Vec<f64> = (0..m).map(|i| mean(&|r| (nu[(r, i)] - nu_mean[i]).powi(2), used).sqrt()).collect();
    // The input's moments over the rows that enter some lag: 0 .. last step.
    let rows = steps.last().map_or(0, |&k| k + 1);
    let u_mean: Vec<f64> = (0..mu).map(|j| mean(&|k| u[(k, j)], rows)).collect();
    let u_sd: Vec<f64> = (0..mu).map(|j| mean(&|k| (u[(k, j)] - u_mean[j]).powi(2), rows).sqrt()).collect();
    let values: Vec<Vec<Vec<f64>>> = (0..m)
        .map(|i| {
            (0..mu)
                .map(|j| {
                    (0..=lags)
                        .map(|l| {
                            let sum: f64 = steps
                                .iter()
                                .enumerate()
                                .filter(|(_, &k)| k >= l)
                                .map(|(r, &k)| (nu[(r, i)] - nu_mean[i]) * (u[(k - l, j)] - u_mean[j]))
                                .sum();
                            sum / (used as f64 * nu_sd[i] * u_sd[j])
                        })
                        .collect()
                })
                .collect()
        })
        .collect();
    let band_99 = Z_995 / (used as f64).sqrt();
    let total = m * mu * (lags + 1);
    let outside = values.iter().flatten().flatten().filter(|v| v.abs() > band_99).count();
    CrossCorrelation {
        values,
        lags,
        band_99,
        fraction_outside_band: if total == 0 { 0.0 } else { outside as f64 / total as f64 },
    }
}

/// The k-step output predictions with inputs from one-step states `x` (`T x n`):
/// `y^_{t|t-k} = C z + D u_t`, `z` = `x~_{t-k+1}` propagated `k - 1` steps by
/// `z+ = A z + B u` (the inputs are known; the innovations' mean is zero). NaN for the first
/// `k - 1` rows. Without inputs, [`super::fit::k_step_predictions`].
pub fn k_step_predictions_with_inputs(
    a: MatRef<'_, f64>,
    b: MatRef<'_, f64>,
    c: MatRef<'_, f64>,
    d: MatRef<'_, f64>,
    x: MatRef<'_, f64>,
    u: MatRef<'_, f64>,
    k: usize,
) -> Mat<f64> {
    let (t, n) = x.shape();
    let (m, mu) = (c.nrows(), u.ncols());
    let mut out = Mat::from_fn(t, m, |_, _| f64::NAN);
    let mut z = vec![0.0; n];
    let mut next = vec![0.0; n];
    for row in (k - 1)..t {
        let src = row + 1 - k;
        for (i, zi) in z.iter_mut().enumerate() {
            *zi = x[(src, i)];
        }
        for s in src..row {
            for (i, ni) in next.iter_mut().enumerate() {
                *ni =
                    (0..n).map(|j| a[(i, j)] * z[j]).sum::<f64>() + (0..mu).map(|j| b[(i, j)] * u[(s, j)]).sum::<f64>();
            }
            std::mem::swap(&mut z, &mut next);
        }
        for i in 0..m {
            out[(row, i)] =
                (0..n).map(|j| c[(i, j)] * z[j]).sum::<f64>() + (0..mu).map(|j| d[(i, j)] * u[(row, j)]).sum::<f64>();
        }
    }
    out
}
