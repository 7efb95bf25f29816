//! `J` for a system driven by one fixed, recorded input signal (a designed experiment).
//!
//! The input `u_0, ..., u_{N-1}` is given, not drawn; the noise is random and independent of
//! it. Every state is the sum of a deterministic response to `u` and a zero-mean response to
//! the innovations, so the mean square error at step `k` is `||d_k||^2` plus the noise part,
//! with `d_k` the *noise-free* error of the filter at step `k`. This module defines
//!
//! ```text
//! J_u^2 = (1/N) sum_{k < N} ||d_k||^2,      J^2 = J_e^2 + J_u^2
//! ```
//!
//! with `J_e` the output-only (stationary) `J` of [`super::evaluate`] and `d_k` computed
//! over the signal's whole length from rest: the true system `x_0 = 0`,
//! `x_{k+1} = A x_k + B u_k`, `y_k = C x_k + D u_k` (no noise), the filter run on that `y` and
//! `u` from its zero initial state, `d_k = x_k - S x~_k` for `J_state` and
//! `d_k = C x_k + D u_k - (C^ x~_k + D^ u_k)` for `J_output`. There is no burn-in: with both
//! the system and the filter at rest before the first sample, `d_k` is exactly the error a
//! user sees running the filter on the recorded input from its first row, and it involves no
//! choice of a transient length. It is deterministic (no Monte Carlo noise), and zero for
//! the exact model (the error of either filter of the exact model does not depend on `u`).

use faer::{Mat, MatRef};

use super::{evaluate, Evaluation};
use crate::error::{Error, Result};
use crate::filter::Predictor;
use crate::linalg::{check_finite, check_shape};
use crate::model::InnovationsModel;

/// The noise-free errors `(d_state, d_output)` (`N x n`, `N x m`) of a predictor on the true
/// system driven by `u` from rest (module docs).
pub fn noise_free_error(
    truth: &InnovationsModel,
    predictor: &Predictor,
    s: MatRef<'_, f64>,
    u: MatRef<'_, f64>,
) -> Result<(Mat<f64>, Mat<f64>)> {
    let (n, mu) = (truth.n(), truth.inputs());
    if predictor.inputs() != mu {
        return Err(Error::Shape {
            name: "filter".into(),
            expected: format!("{mu} inputs (the true system's)"),
            got: format!("{} inputs", predictor.inputs()),
        });
    }
    check_shape("u", u, u.nrows(), mu, "N x m_u (the columns of B)")?;
    check_finite("u", u)?;
    check_shape("S", s, n, predictor.order(), "n (true) x n^ (model)")?;
    crate::budget::check_trajectory(u.nrows(), n.max(truth.m()), "input signal")?;
    let (a, b) = (truth.a(), truth.b());
    let samples = u.nrows();
    let mut x = Mat::<f64>::zeros(samples, n);
    let mut state = faer::Col::<f64>::zeros(n);
    for k in 0..samples {
        for i in 0..n {
            x[(k, i)] = state[i];
        }
        state = a * &state + b * u.row(k).transpose();
    }
    let y = &x * truth.c().transpose() + u * truth.d().transpose();
    let x_hat = predictor.predict_states_with_inputs(y.as_ref(), u)?;
    let y_hat = predictor.predict_outputs_with_inputs(y.as_ref(), u)?;
    Ok((x - &x_hat * s.transpose(), y - y_hat))
}

fn mean_square(d: MatRef<'_, f64>) -> f64 {
    let mut acc = 0.0;
    for j in 0..d.ncols() {
        for i in 0..d.nrows() {
            acc += d[(i, j)] * d[(i, j)];
        }
    }
    acc / d.nrows().max(1) as f64
}

/// `J_state`, `J_output` of a predictor with inputs against the true system driven by the
/// fixed signal `u` (`N x m_u`, `N >= 1`): `J^2 = J_e^2 + J_u^2` (module docs).
pub fn evaluate_with_input_signal(
    truth: &InnovationsModel,
    predictor: &Predictor,
    s: MatRef<'_, f64>,
    u: MatRef<'_, f64>,
) -> Result<Evaluation> {
    if u.nrows() == 0 {
        return Err(Error::invalid("u", "0 rows", "an input signal of at least 1 row"));
    }
    let noise = evaluate(truth, predictor, s)?;
    if !noise.stable {
        return Ok(noise);
    }
    let (ds, dy) = noise_free_error(truth, predictor, s, u)?;
    let (js, jo) = (mean_square(ds.as_ref()), mean_square(dy.as_ref()));
    let j_state = (noise.j_state.powi(2) + js).sqrt();
    let j_output = (noise.j_output.powi(2) + jo).sqrt();
    // A filter that diverges on the signal (finite rounding aside) gives +inf, never NaN.
    let fix = |v: f64| if v.is_finite() { v } else { f64::INFINITY };
    let (j_state, j_output) = (fix(j_state), fix(j_output));
    Ok(Evaluation { j_state, j_output, stable: j_state.is_finite() && j_output.is_finite(), ..noise })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::evaluate::inputs::{fir_impulse, static_joint};
    use crate::filter::{design_ce, design_robust};
    use crate::sls::RobustOptions;
    use crate::test_systems::{paper_with_inputs as truth, paper_with_wrong_inputs as wrong};

    fn signal(rows: usize) -> Mat<f64> {
        Mat::from_fn(rows, 2, |k, j| ((k * (j + 2)) as f64 * 0.7).sin() + if j == 0 { 0.5 } else { -0.2 })
    }

    /// The error by the other formulation: the static filter's joint state `xi+ = F xi + H u`
    /// stepped from rest, the FIR filter's impulse response `d_k = sum_j E_j u_{k-j}`.
    fn direct(truth: &InnovationsModel, p: &Predictor, u: MatRef<'_, f64>) -> (f64, f64) {
        let id = Mat::<f64>::identity(3, 3);
        let d_err = truth.d() - p.d();
        let (mut s2, mut o2) = (0.0, 0.0);
        match p {
            Predictor::Static(sp) => {
                let j = static_joint(truth, sp, id.as_ref(), true).unwrap();
                let mut xi = faer::Col::<f64>::zeros(j.f.nrows());
                for k in 0..u.nrows() {
                    let uk = u.row(k).transpose().to_owned();
                    let es = &j.e_state * &xi;
                    let eo = &j.e_out * &xi + &d_err * &uk;
                    s2 += es.squared_norm_l2();
                    o2 += eo.squared_norm_l2();
                    xi = &j.f * &xi + &j.h * &uk;
                }
            }
            Predictor::Fir(fp) => {
                let imp = fir_impulse(truth, fp, id.as_ref());
                let th = imp.state.len();
                for k in 0..u.nrows() {
                    let mut es = faer::Col::<f64>::zeros(3);
                    let mut eo = &d_err * u.row(k).transpose();
                    for lag in 1..=k {
                        let ul = u.row(k - lag).transpose().to_owned();
                        if lag <= th {
                            es += &imp.state[lag - 1] * &ul;
                            eo += &imp.output[lag - 1] * &ul;
                        } else {
                            let mut pow = Mat::<f64>::identity(3, 3);
                            for _ in 0..lag - th - 1 {
                                pow = truth.a() * &pow;
                            }
                            let tail = pow * truth.b() * &ul;
                            es += &imp.x * &tail;
                            eo += &imp.xo * &tail;
                        }
                    }
                    s2 += es.squared_norm_l2();
                    o2 += eo.squared_norm_l2();
                }
            }
        }
        (s2 / u.nrows() as f64, o2 / u.nrows() as f64)
    }

    #[test]
    fn the_signal_error_is_that_of_the_joint_recursion_and_the_impulse_response() {
        let (truth, u) = (truth(), signal(60));
        let id = Mat::<f64>::identity(3, 3);
        let wrong = wrong();
        for p in [
            Predictor::Static(design_ce(&wrong).unwrap().predictor),
            design_robust(&wrong, &RobustOptions::default()).unwrap().predictor,
        ] {
            let e = evaluate_with_input_signal(&truth, &p, id.as_ref(), u.as_ref()).unwrap();
            let noise = evaluate(&truth, &p, id.as_ref()).unwrap();
            let (s2, o2) = direct(&truth, &p, u.as_ref());
            let (gs, go) = (e.j_state.powi(2) - noise.j_state.powi(2), e.j_output.powi(2) - noise.j_output.powi(2));
            assert!(s2 > 0.01 && (gs - s2).abs() < 1e-9 * s2, "state {gs} vs direct {s2}");
            assert!(o2 > 0.01 && (go - o2).abs() < 1e-9 * o2, "output {go} vs direct {o2}");
        }
    }

    #[test]
    fn the_exact_model_has_no_signal_error_and_bad_signals_are_named() {
        let (truth, u) = (truth(), signal(300));
        let id = Mat::<f64>::identity(3, 3);
        for p in [
            Predictor::Static(design_ce(&truth).unwrap().predictor),
            design_robust(&truth, &RobustOptions::default()).unwrap().predictor,
        ] {
            let (ds, dy) = noise_free_error(&truth, &p, id.as_ref(), u.as_ref()).unwrap();
            // Against the response's own size (states of order 10 here).
            assert!(ds.norm_max() < 1e-9 && dy.norm_max() < 1e-9, "{} {}", ds.norm_max(), dy.norm_max());
        }
        let ce = Predictor::Static(design_ce(&truth).unwrap().predictor);
        let mut nan = signal(10);
        nan[(3, 1)] = f64::NAN;
        assert!(evaluate_with_input_signal(&truth, &ce, id.as_ref(), nan.as_ref()).is_err());
        let e = evaluate_with_input_signal(&truth, &ce, id.as_ref(), Mat::<f64>::zeros(10, 1).as_ref()).unwrap_err();
        assert!(matches!(&e, Error::Shape { name, .. } if name == "u"), "{e}");
    }
}
