//! Running a predictor over outputs with missing entries (NaN = not observed).
//!
//! Static gain (the CE filter): the time-varying Kalman filter of the model
//! `x+ = A x + K e`, `y = C x + e`, `e ~ N(0, R)` (so `Q = K R K'`, `S = K R` in (4)), whose
//! measurement update at step `k` uses only the observed rows `o` of `C`:
//!
//! ```text
//! G_k = (A P_k C_o' + K R_{:,o}) (C_o P_k C_o' + R_oo)^{-1}
//! x~_{k+1} = A x~_k + G_k (y_{k,o} - C_o x~_k)
//! P_{k+1} = A P_k A' + K R K' - G_k (C_o P_k C_o' + R_oo) G_k'
//! ```
//!
//! (no update at all when nothing is observed), started from the predictor's stationary error
//! covariance `P_0 = Sigma` ([`crate::validate::predicted_error`]). For the CE filter `Sigma`
//! is the fixed point whose gain is `L` (`Sigma = 0`, `G = K^` when `L = K^`; the stabilizing
//! Riccati solution of (4) otherwise), so on complete rows the recursion is the static
//! predictor itself: it runs with `L` directly until the first gap, and again once `P` is
//! back at `Sigma` (to 1e-12 relative) after one.
//!
//! FIR (the robust filter): `x~_k = - sum_t Phi_v,t y_{k-t}` with a missing `y_{k-t,j}`
//! replaced by the model's prediction `(C^ x~_{k-t})_j`.
//!
//! Infinite entries stay an error; only NaN means missing.

use faer::{Mat, MatRef};

use crate::error::{Error, Result};
use crate::filter::{Predictor, StaticPredictor};
use crate::linalg::{solve_right, symmetrize};
use crate::model::InnovationsModel;
use crate::validate::predicted_error;

/// Whether any entry of `y` is NaN (missing).
pub fn has_missing(y: MatRef<'_, f64>) -> bool {
    (0..y.ncols()).any(|j| (0..y.nrows()).any(|i| y[(i, j)].is_nan()))
}

/// Errors with [`Error::NonFinite`] at the first infinite entry of `y`: NaN means missing,
/// infinity is never data.
pub fn check_no_infinity(name: &str, y: MatRef<'_, f64>) -> Result<()> {
    for i in 0..y.nrows() {
        for j in 0..y.ncols() {
            if y[(i, j)].is_infinite() {
                return Err(Error::NonFinite {
                    name: name.into(),
                    value: y[(i, j)].to_string(),
                    location: format!("row {i}, column {j}"),
                });
            }
        }
    }
    Ok(())
}

/// State predictions `x~_k` (row `k`, from `y_0 .. y_{k-1}`) over outputs `y` (`T x m`) with
/// missing entries (module docs); on complete data, [`Predictor::predict_states`].
pub fn predict_states_missing(model: &InnovationsModel, predictor: &Predictor, y: MatRef<'_, f64>) -> Result<Mat<f64>> {
    crate::linalg::check_shape("y", y, y.nrows(), predictor.outputs(), "T x m")?;
    check_no_infinity("y", y)?;
    if !has_missing(y) {
        return predictor.predict_states(y);
    }
    crate::validate::check_pair(model, predictor)?;
    match predictor {
        Predictor::Static(s) => run_static_missing(model, s, y),
        Predictor::Fir(f) => {
            let (t, m) = y.shape();
            let n = predictor.order();
            let mut filled = y.to_owned();
            let mut x = Mat::<f64>::zeros(t, n);
            for k in 0..t {
                for (tap, p) in f.phi_v.iter().enumerate().take(k) {
                    let row = k - tap - 1;
                    for j in 0..m {
                        let yj = filled[(row, j)];
                        for i in 0..n {
                            x[(k, i)] -= p[(i, j)] * yj;
                        }
                    }
                }
                for j in 0..m {
                    if filled[(k, j)].is_nan() {
                        filled[(k, j)] = (0..n).map(|i| f.c[(j, i)] * x[(k, i)]).sum::<f64>();
                    }
                }
            }
            Ok(x)
        }
    }
}

fn run_static_missing(model: &InnovationsModel, s: &StaticPredictor, y: MatRef<'_, f64>) -> Result<Mat<f64>> {
    let (a, c, k, r) = (model.a(), model.c(), model.k(), model.r());
    let (t, m) = y.shape();
    let n = s.a.nrows();
    let sigma = predicted_error(model, &Predictor::Static(s.clone()))?.state;
    let krk = symmetrize((k * r * k.transpose()).as_ref());
    let closed = &s.a - &s.gain * &s.c;
    let sigma_scale = sigma.norm_l2().max(1.0);
    let mut p = sigma.clone();
    let mut at_rest = true;
    let mut x = Mat::<f64>::zeros(n, 1);
    let mut out = Mat::<f64>::zeros(t, n);
    for step in 0..t {
        for i in 0..n {
            out[(step, i)] = x[(i, 0)];
        }
        let observed: Vec<usize> = (0..m).filter(|&j| !y[(step, j)].is_nan()).collect();
        if at_rest && observed.len() == m {
            // Complete row with P at its fixed point: the static predictor's step.
            let yk = Mat::from_fn(m, 1, |j, _| y[(step, j)]);
            x = &closed * &x + &s.gain * yk;
            continue;
        }
        let ap = a * &p;
        if observed.is_empty() {
            x = a * &x;
            p = &ap * a.transpose() + &krk;
        } else {
            let o = observed.len();
            let c_o = Mat::from_fn(o, n, |i, j| c[(observed[i], j)]);
            let r_o = Mat::from_fn(o, o, |i, j| r[(observed[i], observed[j])]);
            let kr_o = Mat::from_fn(n, o, |i, j| (0..m).map(|l| k[(i, l)] * r[(l, observed[j])]).sum::<f64>());
            let innov_cov = symmetrize((&c_o * &p * c_o.transpose() + &r_o).as_ref());
            let cross = &ap * c_o.transpose() + &kr_o;
            let gain = solve_right(cross.as_ref(), innov_cov.as_ref());
            let resid = Mat::from_fn(o, 1, |i, _| y[(step, observed[i])]) - &c_o * &x;
            x = a * &x + &gain * resid;
            p = &ap * a.transpose() + &krk - &gain * &innov_cov * gain.transpose();
        }
        p = symmetrize(p.as_ref());
        if !p.norm_l2().is_finite() {
            return Err(Error::Verification {
                what: "missing-data Kalman filter".into(),
                detail: format!("the error covariance left the finite numbers at step {step}"),
            });
        }
        at_rest = observed.len() == m && (&p - &sigma).norm_l2() <= 1e-12 * sigma_scale;
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::filter::design_ce;
    use crate::simulate::simulate_innovations;
    use crate::test_systems::paper;

    #[test]
    fn complete_data_gives_the_static_predictor() {
        let truth = paper();
        let y = simulate_innovations(&truth, 200, 3, false).unwrap().outputs;
        let ce = Predictor::Static(design_ce(&truth).unwrap().predictor);
        let a = predict_states_missing(&truth, &ce, y.as_ref()).unwrap();
        let b = ce.predict_states(y.as_ref()).unwrap();
        assert_eq!(a, b);
    }

    #[test]
    fn a_gap_in_a_scalar_output_propagates_the_model_and_recovers() {
        let truth = paper();
        let y = simulate_innovations(&truth, 300, 4, false).unwrap().outputs;
        let mut gappy = y.clone();
        for k in 100..130 {
            gappy[(k, 0)] = f64::NAN;
        }
        let ce = Predictor::Static(design_ce(&truth).unwrap().predictor);
        let x = predict_states_missing(&truth, &ce, gappy.as_ref()).unwrap();
        let full = ce.predict_states(y.as_ref()).unwrap();
        // Before the gap: the static predictor (to rounding: the products are summed in
        // another order). In the gap: x~_{k+1} = A x~_k.
        for k in 0..=100 {
            for i in 0..3 {
                assert!((x[(k, i)] - full[(k, i)]).abs() <= 1e-12 * (1.0 + full[(k, i)].abs()));
            }
        }
        for k in 101..=130 {
            let prev = Mat::from_fn(3, 1, |i, _| x[(k - 1, i)]);
            let want = truth.a() * &prev;
            for i in 0..3 {
                assert!((x[(k, i)] - want[(i, 0)]).abs() <= 1e-12 * (1.0 + want[(i, 0)].abs()));
            }
        }
        assert!((0..300).all(|k| (0..3).all(|i| x[(k, i)].is_finite())));
        // Long after the gap the two runs agree again (the filter forgets the gap).
        let late = (x.row(299) - full.row(299)).norm_l2();
        assert!(late < 1e-6 * (1.0 + full.row(299).norm_l2()), "difference {late}");
    }

    #[test]
    fn infinity_is_an_error() {
        let truth = paper();
        let mut y = Mat::<f64>::zeros(10, 1);
        y[(3, 0)] = f64::INFINITY;
        let ce = Predictor::Static(design_ce(&truth).unwrap().predictor);
        assert!(matches!(predict_states_missing(&truth, &ce, y.as_ref()), Err(Error::NonFinite { .. })));
    }
}
