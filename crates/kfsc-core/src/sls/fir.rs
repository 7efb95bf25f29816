//! Running the FIR filter of problem (7) over data, with or without a measured input.
//!
//! With an input (`x+ = A x + B u + K e`, `y = C x + D u + e`) the predictor is
//!
//! ```text
//! x~_k = - sum_{t=1}^{T_h} Phi_v,t y_{k-t} + sum_{t=1}^{T_h} Gamma_t u_{k-t},
//! Gamma_t = Phi_w,t B + Phi_v,t D
//! ```
//!
//! Why these taps: the model's deterministic response is `x_k = sum_{s>=1} A^{s-1} B u_{k-s}`,
//! and the recursion of problem (7) gives `Phi_w,s = A^{s-1} + sum_{t<s} Phi_v,t C A^{s-1-t}`,
//! so the coefficient of `u_{k-s}` in `x_k - x~_k`, which is
//! `A^{s-1} B + sum_{t<s} Phi_v,t C A^{s-t-1} B + Phi_v,s D - Gamma_s`, is zero for `s <= T_h`,
//! and for `s > T_h` it is
//! `(Phi_w,T_h A + Phi_v,T_h C) A^{s-T_h-1} B = 0` by the terminal constraint. The input
//! therefore cancels exactly from the estimation error of the exact model: problem (7) is
//! unchanged, and the error depends on the noise only.

use faer::{Mat, MatRef};

/// Runs the FIR filter of problem (7) over outputs `y` (T x m, one row per time step):
///
/// ```text
/// x~_k = - sum_{t=1}^{T_h} Phi_v,t y_{k-t},    y_j = 0 for j < 0,
/// ```
///
/// returned as a T x n matrix with row `k` holding `x~_k'`.
///
/// # Panics
///
/// If the `Phi_v,t` do not all have the same shape with `y.ncols()` columns; responses
/// from [`super::solve_sls`] or [`super::design_robust`] always match outputs of their model.
pub fn fir_predict_state(phi_v: &[Mat<f64>], y: MatRef<'_, f64>) -> Mat<f64> {
    let (samples, m) = y.shape();
    let n = phi_v.first().map_or(0, Mat::nrows);
    assert!(
        phi_v.iter().all(|p| p.nrows() == n && p.ncols() == m),
        "every Phi_v,t must be {n} x {m} to filter {m} outputs"
    );
    let mut x = Mat::zeros(samples, n);
    for k in 0..samples {
        for (t, p) in phi_v.iter().enumerate().take(k) {
            // Tap t + 1 acts on y_{k-t-1}.
            let row = k - t - 1;
            for j in 0..m {
                let yj = y[(row, j)];
                for i in 0..n {
                    x[(k, i)] -= p[(i, j)] * yj;
                }
            }
        }
    }
    x
}

/// The input taps `Gamma_t = Phi_w,t B + Phi_v,t D`, `t = 1 .. T_h` (each `n x m_u`).
pub fn fir_input_taps(phi_w: &[Mat<f64>], phi_v: &[Mat<f64>], b: MatRef<'_, f64>, d: MatRef<'_, f64>) -> Vec<Mat<f64>> {
    phi_w.iter().zip(phi_v).map(|(w, v)| w * b + v * d).collect()
}

/// Adds the input part `sum_{t=1}^{T_h} Gamma_t u_{k-t}` (`u_j = 0` for `j < 0`) to the
/// state predictions `x` (T x n) of [`fir_predict_state`].
///
/// # Panics
///
/// If a tap is not `x.ncols() x u.ncols()` or `u` has not `x.nrows()` rows; callers check.
pub fn fir_add_input_part(taps: &[Mat<f64>], u: MatRef<'_, f64>, x: &mut Mat<f64>) {
    let (samples, mu) = u.shape();
    let n = x.ncols();
    assert!(
        x.nrows() == samples && taps.iter().all(|g| g.nrows() == n && g.ncols() == mu),
        "input taps must be n x m_u"
    );
    for k in 0..samples {
        for (t, g) in taps.iter().enumerate().take(k) {
            let row = k - t - 1;
            for j in 0..mu {
                let uj = u[(row, j)];
                for i in 0..n {
                    x[(k, i)] += g[(i, j)] * uj;
                }
            }
        }
    }
}
