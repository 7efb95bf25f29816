//! Fit in percent (MATLAB `compare`'s definition) and k-step predictions.
//!
//! ```text
//! fit_i = 100 (1 - ||y_i - y^_i|| / ||y_i - mean(y_i)||)      (per output i, over the rows used)
//! y^_{t|t-k} = C A^{k-1} x~_{t-k+1}                             (k-step prediction, t >= k - 1)
//! ```
//!
//! `x~_{t-k+1}` is the one-step predictor's state, computed from `y_0 .. y_{t-k}`; the model's
//! `A` propagates it `k - 1` steps without the outputs in between (the innovations' mean is
//! zero). `k = 1` is the one-step prediction `C x~_t`.

use faer::{Mat, MatRef};

/// The k-step output predictions from one-step states `x` (`T x n`, row `t` = `x~_t`):
/// row `t` of the result is `y^_{t|t-k}`, NaN for the first `k - 1` rows (not predicted).
pub fn k_step_predictions(a: MatRef<'_, f64>, c: MatRef<'_, f64>, x: MatRef<'_, f64>, k: usize) -> Mat<f64> {
    let mut map = c.to_owned();
    for _ in 1..k {
        map = &map * a;
    }
    let (t, n) = x.shape();
    let m = c.nrows();
    let mut out = Mat::from_fn(t, m, |_, _| f64::NAN);
    for row in (k - 1)..t {
        let src = row + 1 - k;
        for i in 0..m {
            let mut acc = 0.0;
            for j in 0..n {
                acc += map[(i, j)] * x[(src, j)];
            }
            out[(row, i)] = acc;
        }
    }
    out
}

/// Fit in percent per output over rows `from ..` (module docs); entries where `y` or the
/// prediction is NaN (missing, or not predicted) are left out of both norms and the mean.
/// An output that is constant over the rows gives `-inf` or NaN (MATLAB's `compare` alike).
pub fn fit_percent(y: MatRef<'_, f64>, y_hat: MatRef<'_, f64>, from: usize) -> Vec<f64> {
    (0..y.ncols())
        .map(|i| {
            let rows = || (from..y.nrows()).filter(move |&t| !y[(t, i)].is_nan() && !y_hat[(t, i)].is_nan());
            let count = rows().count();
            if count == 0 {
                return f64::NAN;
            }
            let mean = rows().map(|t| y[(t, i)]).sum::<f64>() / count as f64;
            let err = rows().map(|t| (y[(t, i)] - y_hat[(t, i)]).powi(2)).sum::<f64>().sqrt();
            let spread = rows().map(|t| (y[(t, i)] - mean).powi(2)).sum::<f64>().sqrt();
            100.0 * (1.0 - err / spread)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use faer::mat;

    #[test]
    fn fit_percent_by_hand() {
        // Output 0: y = [1, 2, 3, 4] (mean 2.5, ||y - mean|| = sqrt(5)), y^ = [1, 2, 3, 5]
        // (||y - y^|| = 1): fit = 100 (1 - 1/sqrt 5). Output 1: a perfect prediction gives 100,
        // the mean gives 0.
        let y = mat![[1.0, 0.0], [2.0, 1.0], [3.0, 0.0], [4.0, 1.0]];
        let y_hat = mat![[1.0, 0.5], [2.0, 0.5], [3.0, 0.5], [5.0, 0.5]];
        let fit = fit_percent(y.as_ref(), y_hat.as_ref(), 0);
        assert!((fit[0] - 100.0 * (1.0 - 1.0 / 5f64.sqrt())).abs() < 1e-12);
        assert!(fit[1].abs() < 1e-12);
        assert!((fit_percent(y.as_ref(), y.as_ref(), 0)[0] - 100.0).abs() < 1e-12);
        // Rows from 2 on: y = [3, 4], y^ = [3, 5]: 100 (1 - 1 / sqrt(0.5)).
        let late = fit_percent(y.as_ref(), y_hat.as_ref(), 2);
        assert!((late[0] - 100.0 * (1.0 - 1.0 / 0.5f64.sqrt())).abs() < 1e-12);
    }

    #[test]
    fn missing_entries_are_left_out() {
        let y = mat![[1.0], [f64::NAN], [3.0], [4.0], [2.0]];
        let y_hat = mat![[1.0], [7.0], [3.0], [5.0], [f64::NAN]];
        // Rows 0, 2, 3: y = [1, 3, 4], mean 8/3.
        let spread =
            ((1.0 - 8.0 / 3.0f64).powi(2) + (3.0 - 8.0 / 3.0f64).powi(2) + (4.0 - 8.0 / 3.0f64).powi(2)).sqrt();
        let fit = fit_percent(y.as_ref(), y_hat.as_ref(), 0);
        assert!((fit[0] - 100.0 * (1.0 - 1.0 / spread)).abs() < 1e-12);
    }

    #[test]
    fn k_step_propagates_with_a() {
        let a = mat![[0.5, 1.0], [0.0, 0.25]];
        let c = mat![[1.0, 2.0]];
        let x = Mat::from_fn(6, 2, |t, j| (t + 2 * j) as f64 * 0.3 - 0.4);
        let one = k_step_predictions(a.as_ref(), c.as_ref(), x.as_ref(), 1);
        let three = k_step_predictions(a.as_ref(), c.as_ref(), x.as_ref(), 3);
        let a2 = &a * &a;
        for t in 0..6 {
            let direct = (&c * Mat::from_fn(2, 1, |j, _| x[(t, j)]))[(0, 0)];
            assert!((one[(t, 0)] - direct).abs() < 1e-14);
            if t < 2 {
                assert!(three[(t, 0)].is_nan());
            } else {
                let want = (&c * &a2 * Mat::from_fn(2, 1, |j, _| x[(t - 2, j)]))[(0, 0)];
                assert!((three[(t, 0)] - want).abs() < 1e-14);
            }
        }
    }
}
