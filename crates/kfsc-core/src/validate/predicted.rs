//! The stationary one-step error covariances of a predictor under the model it was designed
//! on: what the filter itself claims about its innovations.
//!
//! With the model `x+ = A x + K e`, `y = C x + e`, `e ~ N(0, R)` and a predictor `x~_k` of
//! `x_k` from `y_0 .. y_{k-1}`, the state error `x_k - x~_k` depends on `e_{k-1}, e_{k-2}, ...`
//! only, so the output error `y_k - C x~_k = C (x_k - x~_k) + e_k` has covariance
//! `C Sigma C' + R`, `Sigma` the stationary state error covariance:
//!
//! ```text
//! static gain L:  Sigma = (A - L C) Sigma (A - L C)' + (K - L) R (K - L)'
//! FIR Phi_v,t:    Sigma = sum_{j=1}^{T_h} E_j R E_j' + X Gamma X',   Gamma = A Gamma A' + K R K'
//!                 E_j = A^{j-1} K + sum_{t<=j} Phi_v,t M_{j-t},  M_0 = I, M_i = C A^{i-1} K
//!                 X = A^{T_h} + sum_t Phi_v,t C A^{T_h - t}
//! ```
//!
//! (the FIR form is method.md section 5's closed form with `S = I`, kept as a matrix). For the
//! CE filter with `L = K^`, `Sigma = 0` and the covariance is `R^`; with the Riccati gain of
//! (4), `Sigma` is the stabilizing Riccati solution.

use faer::Mat;

use crate::error::{Error, Result};
use crate::filter::Predictor;
use crate::linalg::symmetrize;
use crate::lyapunov::discrete_lyapunov;
use crate::model::InnovationsModel;

/// The predictor's stationary error covariances under its model.
#[derive(Debug, Clone, PartialEq)]
pub struct PredictedError {
    /// `Sigma = E[(x_k - x~_k)(x_k - x~_k)']` (`n x n`).
    pub state: Mat<f64>,
    /// `C Sigma C' + R = E[(y_k - y^_k)(y_k - y^_k)']` (`m x m`).
    pub output: Mat<f64>,
}

/// Checks that `predictor` was designed on a model of `model`'s dimensions.
pub fn check_pair(model: &InnovationsModel, predictor: &Predictor) -> Result<()> {
    if predictor.order() != model.n() || predictor.outputs() != model.m() {
        return Err(Error::Shape {
            name: "predictor".into(),
            expected: format!("order {} and {} outputs, as the model", model.n(), model.m()),
            got: format!("order {} and {} outputs", predictor.order(), predictor.outputs()),
        });
    }
    Ok(())
}

/// The stationary error covariances of `predictor` under `model` (module docs).
///
/// Errors with [`Error::Verification`] when the error has no stationary covariance (an
/// unstable `A - L C`, or an FIR tail `X != 0` on an unstable `A`).
pub fn predicted_error(model: &InnovationsModel, predictor: &Predictor) -> Result<PredictedError> {
    check_pair(model, predictor)?;
    let (a, c, k, r) = (model.a(), model.c(), model.k(), model.r());
    let state = match predictor {
        Predictor::Static(s) => {
            let f = a - &s.gain * c;
            let d = k - &s.gain;
            let w = symmetrize((&d * r * d.transpose()).as_ref());
            discrete_lyapunov(f.as_ref(), w.as_ref())?.ok_or_else(|| Error::Verification {
                what: "predicted error covariance".into(),
                detail: "A - L C is not stable, so the prediction error has no stationary covariance".into(),
            })?
        }
        Predictor::Fir(f) => {
            let th = f.phi_v.len();
            let n = model.n();
            // powers[i] = A^i, i = 0 .. T_h.
            let mut powers = vec![Mat::<f64>::identity(n, n)];
            for i in 0..th {
                let next = a * &powers[i];
                powers.push(next);
            }
            // markov[i] = M_i: M_0 = I, M_i = C A^{i-1} K.
            let mut markov = vec![Mat::<f64>::identity(model.m(), model.m())];
            for i in 1..th {
                markov.push(c * &powers[i - 1] * k);
            }
            let mut sigma = Mat::<f64>::zeros(n, n);
            for j in 1..=th {
                let mut e = &powers[j - 1] * k;
                for t in 1..=j {
                    e += &f.phi_v[t - 1] * &markov[j - t];
                }
                sigma += &e * r * e.transpose();
            }
            let mut x = powers[th].clone();
            for t in 1..=th {
                x += &f.phi_v[t - 1] * c * &powers[th - t];
            }
            let scale = powers[th].norm_l2().max(1.0);
            if x.norm_l2() > 1e-12 * scale {
                let q = symmetrize((k * r * k.transpose()).as_ref());
                let gamma = discrete_lyapunov(a, q.as_ref())?.ok_or_else(|| Error::Verification {
                    what: "predicted error covariance".into(),
                    detail: format!(
                        "A is not stable and the FIR tail X has norm {:e}, so the prediction error has no \
                         stationary covariance",
                        x.norm_l2()
                    ),
                })?;
                sigma += &x * &gamma * x.transpose();
            }
            sigma
        }
    };
    let state = symmetrize(state.as_ref());
    let output = symmetrize((c * &state * c.transpose() + r).as_ref());
    Ok(PredictedError { state, output })
}
