//! The two filters of the paper and running them over data.
//!
//! Certainty-equivalent (Sec. 3, Lemma 5): `x~_{k+1} = A^ x~_k + L (y_k - C^ x~_k)`,
//! `x~_0 = 0`, `y^_k = C^ x~_k`, with `L = K^` when `rho(A^ - K^ C^) < 1` (the Riccati
//! solution is then `P = 0`), otherwise the stabilizing gain of (4) with
//! `Q^ = K^ R^ K^'`, `S^ = K^ R^`.
//!
//! Robust (Sec. 4, problem (7)): the FIR predictor `x~_k = - sum_{t=1}^{T_h} Phi_v,t y_{k-t}`
//! (`y_j = 0` for `j < 0`), designed by [`crate::sls`].
//!
//! With a measured input (a model with `m_u > 0`): the CE predictor is
//! `x~_{k+1} = A^ x~_k + B^ u_k + L (y_k - C^ x~_k - D^ u_k)`, `y^_k = C^ x~_k + D^ u_k`, and the
//! FIR predictor adds the input taps `Gamma_t = Phi_w,t B^ + Phi_v,t D^`
//! ([`crate::sls::fir_input_taps`]): `x~_k = - sum_t Phi_v,t y_{k-t} + sum_t Gamma_t u_{k-t}`.
//! Problem (7) is unchanged; the input cancels from the estimation error of the exact model.

use faer::{Mat, MatRef};

use crate::error::{Error, Result};
use crate::linalg::spectral_radius;
use crate::model::InnovationsModel;
use crate::riccati::dare;
use crate::sls::{
    design_robust as design_sls, fir_add_input_part, fir_input_taps, fir_predict_state, PolicyApplied, RobustOptions,
    SlsSolution,
};

/// A static-gain predictor `x~+ = A x~ + B u + L (y - C x~ - D u)`, `y^ = C x~ + D u`
/// (`B`, `D` with no columns without an input).
#[derive(Debug, Clone, PartialEq)]
pub struct StaticPredictor {
    /// `A^` of the model it was designed on.
    pub a: Mat<f64>,
    /// `C^` of the model.
    pub c: Mat<f64>,
    /// The gain `L` (`n x m`).
    pub gain: Mat<f64>,
    /// `B^` of the model (`n x m_u`; `n x 0` without an input).
    pub b: Mat<f64>,
    /// `D^` of the model (`m x m_u`; `m x 0` without an input).
    pub d: Mat<f64>,
}

impl StaticPredictor {
    /// The output-only predictor `(A, C, L)` (`m_u = 0`).
    pub fn output_only(a: Mat<f64>, c: Mat<f64>, gain: Mat<f64>) -> Self {
        let (n, m) = (a.nrows(), c.nrows());
        Self { a, c, gain, b: Mat::zeros(n, 0), d: Mat::zeros(m, 0) }
    }
}

/// An FIR predictor `x~_k = - sum_{t=1}^{T_h} Phi_v,t y_{k-t} + sum_t Gamma_t u_{k-t}`,
/// `y^_k = C x~_k + D u_k`.
#[derive(Debug, Clone, PartialEq)]
pub struct FirPredictor {
    /// `C^` of the model.
    pub c: Mat<f64>,
    /// `Phi_v,t`, `t = 1 .. T_h` (index 0 is `t = 1`), each `n x m`.
    pub phi_v: Vec<Mat<f64>>,
    /// The input taps `Gamma_t = Phi_w,t B^ + Phi_v,t D^`, each `n x m_u` (empty without an
    /// input).
    pub input_taps: Vec<Mat<f64>>,
    /// `D^` of the model (`m x m_u`; `m x 0` without an input).
    pub d: Mat<f64>,
}

impl FirPredictor {
    /// The output-only FIR predictor (`m_u = 0`).
    pub fn output_only(c: Mat<f64>, phi_v: Vec<Mat<f64>>) -> Self {
        let m = c.nrows();
        Self { c, phi_v, input_taps: Vec::new(), d: Mat::zeros(m, 0) }
    }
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

    /// `D^` of the model (`m x m_u`).
    pub fn d(&self) -> MatRef<'_, f64> {
        match self {
            Predictor::Static(s) => s.d.as_ref(),
            Predictor::Fir(f) => f.d.as_ref(),
        }
    }

    /// Input dimension `m_u` (0 for an output-only predictor).
    pub fn inputs(&self) -> usize {
        self.d().ncols()
    }

    /// State predictions `x~_k` over data `y` (`T x m`): row `k` of the result is `x~_k`,
    /// computed from `y_0 .. y_{k-1}`. For a predictor with inputs use
    /// [`Predictor::predict_states_with_inputs`]; here that is an error naming `u`.
    pub fn predict_states(&self, y: MatRef<'_, f64>) -> Result<Mat<f64>> {
        if self.inputs() > 0 {
            return Err(Error::Shape {
                name: "u".into(),
                expected: format!("T x {} (the predictor's model has measured inputs)", self.inputs()),
                got: "no input".into(),
            });
        }
        crate::linalg::check_shape("y", y, y.nrows(), self.outputs(), "T x m")?;
        crate::linalg::check_finite("y", y)?;
        checked_predictions(match self {
            // No inputs: the input loop has no terms, so these are the output-only numbers.
            Predictor::Static(s) => run_static_with_inputs(s, y, Mat::<f64>::zeros(y.nrows(), 0).as_ref()),
            Predictor::Fir(f) => fir_predict_state(&f.phi_v, y),
        })
    }

    /// One-step output predictions `y^_k = C^ x~_k` over data `y` (`T x m`).
    pub fn predict_outputs(&self, y: MatRef<'_, f64>) -> Result<Mat<f64>> {
        let x = self.predict_states(y)?;
        checked_predictions(x * self.c().transpose())
    }

    /// State predictions over outputs `y` (`T x m`) and the measured inputs `u` (`T x m_u`)
    /// that drove them; row `k` is `x~_k`, computed from `y_0 .. y_{k-1}`, `u_0 .. u_{k-1}`.
    pub fn predict_states_with_inputs(&self, y: MatRef<'_, f64>, u: MatRef<'_, f64>) -> Result<Mat<f64>> {
        let mu = self.inputs();
        crate::linalg::check_shape("y", y, y.nrows(), self.outputs(), "T x m")?;
        crate::linalg::check_shape("u", u, y.nrows(), mu, "T x m_u (a row per row of y)")?;
        crate::linalg::check_finite("y", y)?;
        crate::linalg::check_finite("u", u)?;
        checked_predictions(match self {
            Predictor::Static(s) => run_static_with_inputs(s, y, u),
            Predictor::Fir(f) => {
                let mut x = fir_predict_state(&f.phi_v, y);
                fir_add_input_part(&f.input_taps, u, &mut x);
                x
            }
        })
    }

    /// One-step output predictions `y^_k = C^ x~_k + D^ u_k` over `y` and `u`.
    pub fn predict_outputs_with_inputs(&self, y: MatRef<'_, f64>, u: MatRef<'_, f64>) -> Result<Mat<f64>> {
        let x = self.predict_states_with_inputs(y, u)?;
        checked_predictions(x * self.c().transpose() + u * self.d().transpose())
    }
}

/// Predictions from finite data can still leave the floating-point range (data near 1e308,
/// or gains far from 1): an error naming the data, rather than infinities or NaN passed on
/// as predictions.
pub(crate) fn checked_predictions(p: Mat<f64>) -> Result<Mat<f64>> {
    check_predictions(p.as_ref(), 0)?;
    Ok(p)
}

/// [`checked_predictions`] on the rows of `p` from `first_row` on (the rows before are not
/// predictions, as the first `k - 1` of `k`-step predictions).
pub(crate) fn check_predictions(p: MatRef<'_, f64>, first_row: usize) -> Result<()> {
    for i in first_row..p.nrows() {
        if (0..p.ncols()).any(|j| !p[(i, j)].is_finite()) {
            return Err(Error::invalid(
                "y",
                format!("data whose predictions leave the floating-point range (first at row {})", i + 1),
                "data of smaller magnitude: the filter's sums of it must stay below about 1e308 (rescale it)",
            ));
        }
    }
    Ok(())
}

/// `x~_{k+1} = (A - L C) x~_k + L y_k + (B - L D) u_k`, from `x~_0 = 0`, without allocating
/// per step (`m_u = 0`: the output-only predictor).
fn run_static_with_inputs(s: &StaticPredictor, y: MatRef<'_, f64>, u: MatRef<'_, f64>) -> Mat<f64> {
    let closed = &s.a - &s.gain * &s.c;
    let input_gain = &s.b - &s.gain * &s.d;
    let (t, n, m, mu) = (y.nrows(), s.a.nrows(), s.c.nrows(), u.ncols());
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
            for j in 0..mu {
                acc += input_gain[(i, j)] * u[(k, j)];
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
            predictor: StaticPredictor {
                a: a.to_owned(),
                c: c.to_owned(),
                gain: k.to_owned(),
                b: model.b().to_owned(),
                d: model.d().to_owned(),
            },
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
        predictor: StaticPredictor {
            a: a.to_owned(),
            c: c.to_owned(),
            gain: sol.gain,
            b: model.b().to_owned(),
            d: model.d().to_owned(),
        },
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
            let input_taps = if model.inputs() > 0 {
                fir_input_taps(&sol.responses.phi_w, &sol.responses.phi_v, model.b(), model.d())
            } else {
                Vec::new()
            };
            let fir = FirPredictor {
                c: model.c().to_owned(),
                phi_v: sol.responses.phi_v.clone(),
                input_taps,
                d: model.d().to_owned(),
            };
            (Predictor::Fir(fir), None)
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
    fn predictions_that_overflow_are_an_error_naming_the_data() {
        // Finite data near the top of the floating-point range: the filter's sums overflow (a
        // fuzzing find: the predictions were inf and NaN, returned as if valid).
        let f = design_ce(&paper()).unwrap();
        let y = Mat::from_fn(6, 1, |k, _| if k % 2 == 0 { 1.7e308 } else { -1.7e308 });
        let predictor = Predictor::Static(f.predictor.clone());
        for result in [predictor.predict_outputs(y.as_ref()), predictor.predict_states(y.as_ref())] {
            match result {
                Err(Error::InvalidOption { name, value, .. }) => {
                    assert_eq!(name, "y");
                    assert!(value.contains("floating-point range"), "{value}");
                }
                other => panic!("{other:?}"),
            }
        }
        // Data of ordinary size pass.
        let small = Mat::from_fn(6, 1, |k, _| if k % 2 == 0 { 1e100 } else { -1e100 });
        assert!(predictor.predict_outputs(small.as_ref()).unwrap().is_all_finite());
    }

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
    fn both_filters_of_the_exact_model_track_a_noise_free_input_response() {
        // x+ = A x + B u, y = C x + D u from x_0 = 0: the CE predictor and the FIR predictor
        // with input taps Gamma_t = Phi_w,t B + Phi_v,t D reproduce x_k (the input cancels).
        let model = paper().with_inputs(mat![[1.0], [0.5], [-0.2]], mat![[0.7]]).unwrap();
        let t = 200;
        let u = Mat::from_fn(t, 1, |k, _| ((k * k) as f64 * 0.13).sin());
        let (mut x, mut states, mut y) = (Mat::<f64>::zeros(3, 1), Mat::zeros(t, 3), Mat::zeros(t, 1));
        for k in 0..t {
            for i in 0..3 {
                states[(k, i)] = x[(i, 0)];
            }
            y[(k, 0)] = (model.c() * &x)[(0, 0)] + 0.7 * u[(k, 0)];
            x = model.a() * &x + model.b() * u[(k, 0)];
        }
        let ce = Predictor::Static(design_ce(&model).unwrap().predictor);
        let robust = design_robust(&model, &RobustOptions::default()).unwrap().predictor;
        assert!(matches!(robust, Predictor::Fir(_)));
        for p in [&ce, &robust] {
            let got = p.predict_states_with_inputs(y.as_ref(), u.as_ref()).unwrap();
            let err = (&got - &states).norm_max() / states.norm_max();
            assert!(err < 1e-10, "relative state error {err:e}");
            let out = p.predict_outputs_with_inputs(y.as_ref(), u.as_ref()).unwrap();
            assert!((&out - &y).norm_max() < 1e-9 * y.norm_max());
            // Without the input it is an error naming u, not a silent output-only run.
            assert!(matches!(p.predict_states(y.as_ref()), Err(Error::Shape { name, .. }) if name == "u"));
        }
        let e = ce.predict_states_with_inputs(y.as_ref(), u.as_ref().subrows(0, 10)).unwrap_err();
        assert!(matches!(&e, Error::Shape { name, .. } if name == "u"), "{e}");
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
