//! The two filters of the paper and running them over data.
//!
//! Certainty-equivalent (Sec. 3, Lemma 5): `x~_{k+1} = A^ x~_k + L (y_k - C^ x~_k)`,
//! `x~_0 = 0`, `y^_k = C^ x~_k`, with `L = K^` when `rho(A^ - K^ C^) < 1` (the Riccati
//! solution is then `P = 0`), otherwise the stabilizing gain of (4) with
//! `Q^ = K^ R^ K^'`, `S^ = K^ R^`.
//!
//! Robust (Sec. 4, problem (7)): the FIR predictor `x~_k = - sum_{t=1}^{T_h} Phi_v,t y_{k-t}`
//! (`y_j = 0` for `j < 0`), designed by [`crate::sls`].

use faer::{Mat, MatRef};

use crate::error::{Error, Result};
use crate::linalg::spectral_radius;
use crate::model::InnovationsModel;
use crate::riccati::dare;
use crate::sls::{design_robust as design_sls, fir_predict_state, PolicyApplied, RobustOptions, SlsSolution};

/// A static-gain predictor `x~+ = A x~ + L (y - C x~)`, `y^ = C x~`.
#[derive(Debug, Clone, PartialEq)]
pub struct StaticPredictor {
    /// `A^` of the model it was designed on.
    pub a: Mat<f64>,
    /// `C^` of the model.
    pub c: Mat<f64>,
    /// The gain `L` (`n x m`).
    pub gain: Mat<f64>,
}

/// An FIR predictor `x~_k = - sum_{t=1}^{T_h} Phi_v,t y_{k-t}`, `y^_k = C x~_k`.
#[derive(Debug, Clone, PartialEq)]
pub struct FirPredictor {
    /// `C^` of the model.
    pub c: Mat<f64>,
    /// `Phi_v,t`, `t = 1 .. T_h` (index 0 is `t = 1`), each `n x m`.
    pub phi_v: Vec<Mat<f64>>,
}

/// Either kind of predictor; what evaluation and running over data need.
#[derive(Debug, Clone, PartialEq)]
pub enum Predictor {
    /// Static gain (the CE filter, or a robust design that fell back to it).
    Static(StaticPredictor),
    /// FIR (the robust filter).
    Fir(FirPredictor),
}

impl Predictor {
    /// State dimension of the model the predictor was designed on.
    pub fn order(&self) -> usize {
        match self {
            Predictor::Static(s) => s.a.nrows(),
            Predictor::Fir(f) => f.c.ncols(),
        }
    }

    /// Output dimension.
    pub fn outputs(&self) -> usize {
        match self {
            Predictor::Static(s) => s.c.nrows(),
            Predictor::Fir(f) => f.c.nrows(),
        }
    }

    /// `C^` of the model the predictor was designed on.
    pub fn c(&self) -> MatRef<'_, f64> {
        match self {
            Predictor::Static(s) => s.c.as_ref(),
            Predictor::Fir(f) => f.c.as_ref(),
        }
    }

    /// State predictions `x~_k` over data `y` (`T x m`): row `k` of the result is `x~_k`,
    /// computed from `y_0 .. y_{k-1}`.
    pub fn predict_states(&self, y: MatRef<'_, f64>) -> Result<Mat<f64>> {
        crate::linalg::check_shape("y", y, y.nrows(), self.outputs(), "T x m")?;
        crate::linalg::check_finite("y", y)?;
        Ok(match self {
            Predictor::Static(s) => run_static(s, y),
            Predictor::Fir(f) => fir_predict_state(&f.phi_v, y),
        })
    }

    /// One-step output predictions `y^_k = C^ x~_k` over data `y` (`T x m`).
    pub fn predict_outputs(&self, y: MatRef<'_, f64>) -> Result<Mat<f64>> {
        let x = self.predict_states(y)?;
        Ok(x * self.c().transpose())
    }
}

/// `x~_{k+1} = (A - L C) x~_k + L y_k`, from `x~_0 = 0`, without allocating per step.
fn run_static(s: &StaticPredictor, y: MatRef<'_, f64>) -> Mat<f64> {
    let closed = &s.a - &s.gain * &s.c;
    let (t, n, m) = (y.nrows(), s.a.nrows(), s.c.nrows());
    let mut out = Mat::zeros(t, n);
    let mut x = vec![0.0; n];
    let mut next = vec![0.0; n];
    for k in 0..t {
        for i in 0..n {
            out[(k, i)] = x[i];
        }
        for i in 0..n {
            let mut acc = 0.0;
            for j in 0..n {
                acc += closed[(i, j)] * x[j];
            }
            for j in 0..m {
                acc += s.gain[(i, j)] * y[(k, j)];
            }
            next[i] = acc;
        }
        std::mem::swap(&mut x, &mut next);
    }
    out
}

/// The certainty-equivalent filter and how it was obtained.
#[derive(Debug, Clone, PartialEq)]
pub struct CeFilter {
    /// The predictor `(A^, C^, L_CE)`.
    pub predictor: StaticPredictor,
    /// Whether `rho(A^ - K^ C^) >= 1`, so that the Riccati equation (4) was solved.
    pub used_riccati: bool,
    /// `rho(A^ - L_CE C^)`, below 1 by construction.
    pub rho_closed_loop: f64,
    /// The stabilizing Riccati solution `P` (zero when `L = K^`).
    pub riccati_solution: Mat<f64>,
}

/// Designs the CE filter of Sec. 3 from an innovations model `(A^, C^, K^, R^)`: `L = K^`
/// whenever `rho(A^ - K^ C^) < 1` (then `P = 0` is the stabilizing solution, however close
/// the spectral radius is to 1), otherwise the Riccati equation (4).
///
/// Errors with [`Error::NoStabilizingSolution`] when `A^ - K^ C^` has an eigenvalue on the
/// unit circle or within `1e-8` outside it (`1 <= |lambda| <= 1 + 1e-8`: Lemma 5, and
/// method.md section 3), and [`Error::NotDetectable`] when `(A^, C^)` is not detectable;
/// there is no silent fallback.
pub fn design_ce(model: &InnovationsModel) -> Result<CeFilter> {
    let (a, c, k, r) = (model.a(), model.c(), model.k(), model.r());
    let rho_model = model.rho_closed_loop()?;
    if rho_model < 1.0 {
        return Ok(CeFilter {
            predictor: StaticPredictor { a: a.to_owned(), c: c.to_owned(), gain: k.to_owned() },
            used_riccati: false,
            rho_closed_loop: rho_model,
            riccati_solution: Mat::zeros(model.n(), model.n()),
        });
    }
    let kr = k * r;
    let q = &kr * k.transpose();
    let sol = dare(a, c, q.as_ref(), r, Some(kr.as_ref()))?;
    let closed = a - &sol.gain * c;
    let rho = spectral_radius(closed.as_ref())?;
    Ok(CeFilter {
        predictor: StaticPredictor { a: a.to_owned(), c: c.to_owned(), gain: sol.gain },
        used_riccati: true,
        rho_closed_loop: rho,
        riccati_solution: sol.p,
    })
}

/// The robust filter of problem (7) and its design report.
#[derive(Debug, Clone, PartialEq)]
pub struct RobustFilter {
    /// The predictor: FIR, or static when the `ce` policy fell back to the CE filter.
    pub predictor: Predictor,
    /// The options it was designed with.
    pub options: RobustOptions,
    /// `C_min`, the least achievable `||[Phi_w Phi_v]||_H2` on the horizon.
    pub c_min: f64,
    /// Which infeasibility policy acted, and with what bound.
    pub policy_applied: PolicyApplied,
    /// The SOCP solution (responses, objective, status); `None` after a CE fallback.
    pub solution: Option<SlsSolution>,
    /// The fallback CE filter, when the `ce` policy acted.
    pub fallback: Option<CeFilter>,
}

/// Designs the robust filter (problem (7)) on an innovations model, applying the
/// infeasibility policy of `options`.
pub fn design_robust(model: &InnovationsModel, options: &RobustOptions) -> Result<RobustFilter> {
    let design = design_sls(model.a(), model.c(), model.k(), options)?;
    let (predictor, fallback) = match (&design.solution, &design.policy_applied) {
        (Some(sol), _) => {
            (Predictor::Fir(FirPredictor { c: model.c().to_owned(), phi_v: sol.responses.phi_v.clone() }), None)
        }
        (None, PolicyApplied::FellBackToCe) => {
            let ce = design_ce(model)?;
            (Predictor::Static(ce.predictor.clone()), Some(ce))
        }
        (None, _) => {
            return Err(Error::Verification {
                what: "robust design".into(),
                detail: "the SLS design returned no solution without falling back".into(),
            })
        }
    };
    Ok(RobustFilter {
        predictor,
        options: options.clone(),
        c_min: design.c_min,
        policy_applied: design.policy_applied,
        solution: design.solution,
        fallback,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_systems::paper;
    use faer::mat;

    #[test]
    fn stable_model_gives_p_zero_and_l_equal_k() {
        let f = design_ce(&paper()).unwrap();
        assert!(!f.used_riccati);
        assert_eq!(f.predictor.gain, paper().k().to_owned());
        assert_eq!(f.riccati_solution.norm_l2(), 0.0);
    }

    #[test]
    fn unstable_model_predictor_goes_through_riccati_and_is_stable() {
        let m = InnovationsModel::new(
            mat![[0.8, 1.0, 0.0], [0.0, 0.9, 1.0], [0.0, 0.0, 0.9]],
            mat![[1.0, 0.0, 0.0]],
            mat![[0.2], [0.0], [0.5]],
            mat![[10.6414]],
        )
        .unwrap();
        assert!(m.rho_closed_loop().unwrap() > 1.0);
        let f = design_ce(&m).unwrap();
        assert!(f.used_riccati);
        assert!(f.rho_closed_loop < 1.0);
    }

    #[test]
    fn static_run_matches_the_recursion() {
        let f = design_ce(&paper()).unwrap();
        let y = Mat::from_fn(20, 1, |k, _| (k as f64 * 0.7).sin());
        let x = Predictor::Static(f.predictor.clone()).predict_states(y.as_ref()).unwrap();
        let p = &f.predictor;
        let mut xt = Mat::<f64>::zeros(3, 1);
        for k in 0..20 {
            for i in 0..3 {
                assert!((x[(k, i)] - xt[(i, 0)]).abs() < 1e-12);
            }
            let innov = y[(k, 0)] - (&p.c * &xt)[(0, 0)];
            xt = &p.a * &xt + &p.gain * innov;
        }
    }
}
