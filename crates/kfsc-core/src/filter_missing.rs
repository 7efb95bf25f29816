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
//! With measured inputs (complete: a missing input is an error, the model cannot predict
//! it): the static recursion adds `B u_k` to the time update and uses `y_{k,o} - C_o x~_k -
//! D_o u_k` as the residual; the FIR predictor adds `sum_t Gamma_t u_{k-t}` and fills a
//! missing output with `(C^ x~_{k-t} + D^ u_{k-t})_j`.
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
    if predictor.inputs() > 0 {
        // The same error as the complete-data path: the model needs its inputs.
        return predictor.predict_states(y);
    }
    let u = Mat::<f64>::zeros(y.nrows(), 0);
    crate::filter::checked_predictions(run_missing(model, predictor, y, u.as_ref())?)
}

/// State predictions over outputs `y` (`T x m`, NaN = missing) and the measured inputs `u`
/// (`T x m_u`, complete) that drove them (module docs); on complete data,
/// [`Predictor::predict_states_with_inputs`].
///
/// Errors with [`Error::NonFinite`] for an infinite entry of `y` or any non-finite entry of
/// `u`; [`Error::Shape`] when `u` does not have a row per row of `y` and `m_u` columns.
pub fn predict_states_missing_with_inputs(
    model: &InnovationsModel,
    predictor: &Predictor,
    y: MatRef<'_, f64>,
    u: MatRef<'_, f64>,
) -> Result<Mat<f64>> {
    crate::linalg::check_shape("y", y, y.nrows(), predictor.outputs(), "T x m")?;
    crate::linalg::check_shape("u", u, y.nrows(), predictor.inputs(), "T x m_u (a row per row of y)")?;
    check_no_infinity("y", y)?;
    crate::linalg::check_finite("u", u)?;
    if !has_missing(y) {
        return predictor.predict_states_with_inputs(y, u);
    }
    crate::filter::checked_predictions(run_missing(model, predictor, y, u)?)
}

/// One-step output predictions `y^_k = C^ x~_k + D^ u_k` with missing outputs (NaN) in `y`.
pub fn predict_outputs_missing_with_inputs(
    model: &InnovationsModel,
    predictor: &Predictor,
    y: MatRef<'_, f64>,
    u: MatRef<'_, f64>,
) -> Result<Mat<f64>> {
    let x = predict_states_missing_with_inputs(model, predictor, y, u)?;
    crate::filter::checked_predictions(x * predictor.c().transpose() + u * predictor.d().transpose())
}

fn run_missing(
    model: &InnovationsModel,
    predictor: &Predictor,
    y: MatRef<'_, f64>,
    u: MatRef<'_, f64>,
) -> Result<Mat<f64>> {
    crate::validate::check_pair(model, predictor)?;
    if model.inputs() != predictor.inputs() {
        return Err(Error::Shape {
            name: "predictor".into(),
            expected: format!("{} measured inputs, as the model", model.inputs()),
            got: format!("{} measured inputs", predictor.inputs()),
        });
    }
    match predictor {
        Predictor::Static(s) => run_static_missing(model, s, y, u),
        Predictor::Fir(f) => {
            let (t, m) = y.shape();
            let n = predictor.order();
            let mu = u.ncols();
            let mut filled = y.to_owned();
            // The input part does not depend on the outputs: start from it.
            let mut x = Mat::<f64>::zeros(t, n);
            if mu > 0 {
                crate::sls::fir_add_input_part(&f.input_taps, u, &mut x);
            }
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
                        filled[(k, j)] = (0..n).map(|i| f.c[(j, i)] * x[(k, i)]).sum::<f64>()
                            + (0..mu).map(|i| f.d[(j, i)] * u[(k, i)]).sum::<f64>();
                    }
                }
            }
            Ok(x)
        }
    }
}

fn run_static_missing(
    model: &InnovationsModel,
    s: &StaticPredictor,
    y: MatRef<'_, f64>,
    u: MatRef<'_, f64>,
) -> Result<Mat<f64>> {
    let (a, c, k, r) = (model.a(), model.c(), model.k(), model.r());
    let (b, d) = (&s.b, &s.d);
    let input_gain = b - &s.gain * d;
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
            let uk = column(u, step);
            x = &closed * &x + &s.gain * yk + &input_gain * uk;
            continue;
        }
        let ap = a * &p;
        let bu = b * column(u, step);
        if observed.is_empty() {
            x = a * &x + &bu;
            p = &ap * a.transpose() + &krk;
        } else {
            let o = observed.len();
            let c_o = Mat::from_fn(o, n, |i, j| c[(observed[i], j)]);
            let r_o = Mat::from_fn(o, o, |i, j| r[(observed[i], observed[j])]);
            let kr_o = Mat::from_fn(n, o, |i, j| (0..m).map(|l| k[(i, l)] * r[(l, observed[j])]).sum::<f64>());
            let innov_cov = symmetrize((&c_o * &p * c_o.transpose() + &r_o).as_ref());
            let cross = &ap * c_o.transpose() + &kr_o;
            let gain = solve_right(cross.as_ref(), innov_cov.as_ref());
            let du = d * column(u, step);
            let resid = Mat::from_fn(o, 1, |i, _| y[(step, observed[i])] - du[(observed[i], 0)]) - &c_o * &x;
            x = a * &x + &bu + &gain * resid;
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

/// Row `k` of `u` as an `m_u x 1` column.
fn column(u: MatRef<'_, f64>, k: usize) -> Mat<f64> {
    Mat::from_fn(u.ncols(), 1, |i, _| u[(k, i)])
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::filter::{design_ce, FirPredictor};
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

    #[test]
    fn inputs_with_a_gap_match_complete_data_before_it_and_a_model_step_in_it() {
        use crate::model::SystemModel;
        use crate::simulate::{simulate_with_inputs, white_input};
        use faer::mat;
        let truth = paper().with_inputs(mat![[1.0], [0.5], [-0.2]], mat![[0.7]]).unwrap();
        let u = white_input(mat![[1.0]].as_ref(), 300, 9).unwrap();
        let y = simulate_with_inputs(&SystemModel::Innovations(truth.clone()), u.as_ref(), 5, false).unwrap().outputs;
        let mut gappy = y.clone();
        for k in 100..120 {
            gappy[(k, 0)] = f64::NAN;
        }
        let ce = Predictor::Static(design_ce(&truth).unwrap().predictor);
        let x = predict_states_missing_with_inputs(&truth, &ce, gappy.as_ref(), u.as_ref()).unwrap();
        let full = ce.predict_states_with_inputs(y.as_ref(), u.as_ref()).unwrap();
        for k in 0..=100 {
            for i in 0..3 {
                assert!((x[(k, i)] - full[(k, i)]).abs() <= 1e-12 * (1.0 + full[(k, i)].abs()));
            }
        }
        // In the gap: x~_{k+1} = A x~_k + B u_k.
        for k in 101..=120 {
            let prev = Mat::from_fn(3, 1, |i, _| x[(k - 1, i)]);
            let want = truth.a() * &prev + truth.b() * column(u.as_ref(), k - 1);
            for i in 0..3 {
                assert!((x[(k, i)] - want[(i, 0)]).abs() <= 1e-12 * (1.0 + want[(i, 0)].abs()));
            }
        }
        let late = (x.row(299) - full.row(299)).norm_l2();
        assert!(late < 1e-6 * (1.0 + full.row(299).norm_l2()), "difference {late}");
        // Without `u` the model with inputs is an error, not a silent output-only run.
        assert!(matches!(predict_states_missing(&truth, &ce, gappy.as_ref()), Err(Error::Shape { .. })));
        let mut bad_u = u.clone();
        bad_u[(7, 0)] = f64::NAN;
        assert!(predict_states_missing_with_inputs(&truth, &ce, gappy.as_ref(), bad_u.as_ref()).is_err());
    }

    #[test]
    fn fir_with_inputs_and_no_gap_is_the_fir_predictor() {
        use faer::mat;
        let truth = paper().with_inputs(mat![[1.0], [0.5], [-0.2]], mat![[0.7]]).unwrap();
        let phi_v = vec![mat![[0.1], [0.2], [0.3]], mat![[-0.05], [0.02], [0.01]]];
        let taps = vec![mat![[0.4], [0.1], [0.0]], mat![[0.0], [0.3], [-0.1]]];
        let fir = Predictor::Fir(FirPredictor { c: truth.c().to_owned(), phi_v, input_taps: taps, d: mat![[0.7]] });
        let y = Mat::from_fn(40, 1, |k, _| ((k * 7) % 11) as f64 - 5.0);
        let u = Mat::from_fn(40, 1, |k, _| ((k * 3) % 5) as f64 - 2.0);
        let full = fir.predict_states_with_inputs(y.as_ref(), u.as_ref()).unwrap();
        // A gap at the last row only: no later step reads it, so every state is unchanged.
        let mut gappy = y.clone();
        gappy[(39, 0)] = f64::NAN;
        let x = predict_states_missing_with_inputs(&truth, &fir, gappy.as_ref(), u.as_ref()).unwrap();
        assert!((&x - &full).norm_l2() <= 1e-12 * (1.0 + full.norm_l2()));
        // A gap at row 10: the filled value is the model's prediction C x~_10 + D u_10.
        let mut gappy = y.clone();
        gappy[(10, 0)] = f64::NAN;
        let x = predict_states_missing_with_inputs(&truth, &fir, gappy.as_ref(), u.as_ref()).unwrap();
        let mut filled = y.clone();
        filled[(10, 0)] = (0..3).map(|i| truth.c()[(0, i)] * full[(10, i)]).sum::<f64>() + 0.7 * u[(10, 0)];
        let want = fir.predict_states_with_inputs(filled.as_ref(), u.as_ref()).unwrap();
        assert!((&x - &want).norm_l2() <= 1e-12 * (1.0 + want.norm_l2()));
    }
}
