//! Whiteness of innovations: sample autocorrelations and the portmanteau test.
//!
//! With `e_0 .. e_{T-1}` in `R^m`, `e-bar` their mean and the sample autocovariances
//! `C_l = (1/T) sum_{t=l}^{T-1} (e_t - e-bar)(e_{t-l} - e-bar)'`:
//!
//! ```text
//! m = 1 (Ljung-Box):  Q = T (T + 2) sum_{l=1}^{L} r_l^2 / (T - l),   r_l = C_l / C_0
//! m > 1 (Hosking):    Q = T^2 sum_{l=1}^{L} tr(C_l' C_0^{-1} C_l C_0^{-1}) / (T - l)
//! ```
//!
//! Under white innovations `Q ~ chi2(m^2 L)` asymptotically; the p-value is its survival
//! function. No degrees of freedom are subtracted for fitted parameters: the test is meant
//! for held-out data, which the model was not fitted to. The 99% band of a single
//! autocorrelation of white noise is `+- z_{0.995} / sqrt(T)`.

use faer::Mat;

use crate::error::{Error, Result};
use crate::linalg::solve_left;

use super::chi2::chi2_sf;

/// `z_{0.995}`, the standard normal's 99.5% quantile (two-sided 99% band).
pub const Z_995: f64 = 2.575_829_303_548_900_4;

/// The portmanteau test's result.
#[derive(Debug, Clone, PartialEq)]
pub struct Portmanteau {
    /// `Q`.
    pub statistic: f64,
    /// `m^2 L`.
    pub dof: usize,
    /// `P(chi2(dof) > Q)`.
    pub p_value: f64,
    /// `L`.
    pub lags: usize,
}

/// The sample autocovariances `C_0 .. C_L` of the rows of `e` (`T x m`), demeaned.
pub fn autocovariances(e: &Mat<f64>, lags: usize) -> Vec<Mat<f64>> {
    let (t, m) = e.shape();
    let mean: Vec<f64> = (0..m).map(|j| (0..t).map(|i| e[(i, j)]).sum::<f64>() / t as f64).collect();
    let centred = Mat::from_fn(t, m, |i, j| e[(i, j)] - mean[j]);
    (0..=lags)
        .map(|l| {
            let mut c = Mat::<f64>::zeros(m, m);
            for s in l..t {
                for i in 0..m {
                    let a = centred[(s, i)];
                    for j in 0..m {
                        c[(i, j)] += a * centred[(s - l, j)];
                    }
                }
            }
            c * (1.0 / t as f64)
        })
        .collect()
}

/// Autocorrelation of each component, `r_ii(l) = C_l(i, i) / C_0(i, i)`, `l = 0 .. L`:
/// one vector per component.
pub fn autocorrelation(cov: &[Mat<f64>]) -> Vec<Vec<f64>> {
    let m = cov[0].nrows();
    (0..m).map(|i| cov.iter().map(|c| c[(i, i)] / cov[0][(i, i)]).collect()).collect()
}

/// The portmanteau test on the rows of `e` (`T x m`) over lags `1 .. L` (module docs).
///
/// Errors with [`Error::InvalidOption`] unless `1 <= L < T`, and with
/// [`Error::SingularCovariance`] when the innovations' covariance is singular.
pub fn portmanteau(e: &Mat<f64>, lags: usize) -> Result<Portmanteau> {
    let (t, m) = e.shape();
    if lags == 0 || lags >= t {
        return Err(Error::InvalidOption {
            name: "lags".into(),
            value: lags.to_string(),
            expected: format!("an integer with 1 <= lags < {t} (the number of innovations)"),
        });
    }
    let cov = autocovariances(e, lags);
    let c0 = &cov[0];
    let scale = (0..m).map(|i| c0[(i, i)]).fold(0.0, f64::max);
    let rcond = crate::linalg::symmetric_eigenvalues(c0.as_ref())?.into_iter().fold(f64::INFINITY, f64::min)
        / scale.max(f64::MIN_POSITIVE);
    if rcond.is_nan() || rcond <= 1e-12 {
        return Err(Error::SingularCovariance { what: "innovations' sample covariance".into(), rcond: rcond.max(0.0) });
    }
    let tf = t as f64;
    let mut statistic = 0.0;
    for (l, cl) in cov.iter().enumerate().skip(1) {
        let term = if m == 1 {
            let r = cl[(0, 0)] / c0[(0, 0)];
            r * r
        } else {
            // tr(C_l' C_0^-1 C_l C_0^-1) = tr(Y X), X = C_0^-1 C_l, Y = C_0^-1 C_l' (cyclic).
            let a = solve_left(c0.as_ref(), cl.as_ref());
            let b = solve_left(c0.as_ref(), cl.transpose());
            (0..m).map(|i| (0..m).map(|j| b[(i, j)] * a[(j, i)]).sum::<f64>()).sum::<f64>()
        };
        statistic += term / (tf - l as f64);
    }
    statistic *= if m == 1 { tf * (tf + 2.0) } else { tf * tf };
    let dof = m * m * lags;
    Ok(Portmanteau { statistic, dof, p_value: chi2_sf(statistic, dof as f64), lags })
}
