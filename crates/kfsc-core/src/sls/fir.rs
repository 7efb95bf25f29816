//! Running the FIR filter of problem (7) over data.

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
