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

use faer::linalg::matmul::matmul;
use faer::{Accum, Mat, Par};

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
            // E_j = A^{j-1} K + Phi_v,j + V_j K and the tail X = A^{T_h} + V_{T_h+1}, by the
            // recursion of evaluate/fir.rs (linear in T_h).
            let n = model.n();
            let mut sigma = Mat::<f64>::zeros(n, n);
            let mut e = Mat::<f64>::zeros(n, model.m());
            let mut er = Mat::<f64>::zeros(n, model.m());
            let tail = crate::evaluate::fir::fir_response(a, c, k, None, &f.phi_v, |_, a_pow_k, inner| {
                e.copy_from(a_pow_k);
                e += inner;
                matmul(er.as_mut(), Accum::Replace, e.as_ref(), r, 1.0, Par::Seq);
                matmul(sigma.as_mut(), Accum::Add, er.as_ref(), e.transpose(), 1.0, Par::Seq);
            });
            let x = &tail.a_pow + &tail.v;
            let scale = tail.a_pow.norm_l2().max(1.0);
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
