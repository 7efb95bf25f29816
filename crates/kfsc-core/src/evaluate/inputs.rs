//! Exact and empirical `J` for a system driven by a measured input.
//!
//! With `x+ = A x + B u + K e`, `y = C x + D u + e` and a filter with inputs
//! ([`crate::filter`]), every state is a sum of the response to the innovations `e` and the
//! response to `u`. For an input that is white Gaussian with covariance `Sigma_u` and
//! independent of `e`, the two responses are uncorrelated, so
//!
//! ```text
//! J^2 = J_e^2 + J_u^2
//! ```
//!
//! with `J_e` the output-only error of [`super::evaluate`] (the noise response does not involve
//! `B, D`) and `J_u` the input response's error, which depends on `B - S B^`, `D - D^`
//! (zero for the exact model):
//!
//! * Static filter: the joint state `[x; x~]` of the input response has
//!   `F = [[A, 0], [L C, A^ - L C^]]`, input matrix `H = [B; L D + B^ - L D^]`; one Lyapunov
//!   equation `Sigma = F Sigma F' + H Sigma_u H'` (in the error coordinates `[x; x - S x~]`
//!   when `S` is invertible, so that a small error is not a difference of large ones), and
//!   `J_u,state^2 = tr(E Sigma E')`. The output error `C x - C^ x~ + (D - D^) u_k` adds
//!   `tr((D - D^) Sigma_u (D - D^)')`, since `u_k` is independent of the states at `k`.
//! * FIR filter: the error's impulse response on `u`, with `H_0 = D`, `H_i = C A^{i-1} B` and
//!   the input taps `Gamma_t`:
//!   `E_j = A^{j-1} B - S Gamma_j + S sum_{t<=j} Phi_v,t H_{j-t}` for `j <= T_h`, and
//!   `E_{T_h+1+i} = X A^i B` beyond, `X = A^{T_h} + S sum_t Phi_v,t C A^{T_h-t}`:
//!   `J_u,state^2 = sum_j ||E_j Sigma_u^{1/2}||_F^2 + tr(X Gamma_u X')`,
//!   `Gamma_u = A Gamma_u A' + B Sigma_u B'` (C and C^ in place of I and S for the output).

use faer::Mat;
use faer::MatRef;

use super::{evaluate, Evaluation};
use crate::error::{Error, Result};
use crate::filter::{FirPredictor, Predictor, StaticPredictor};
use crate::linalg::{check_finite, check_shape, check_symmetric, solve_left, symmetric_eigenvalues};
use crate::lyapunov::discrete_lyapunov;
use crate::model::{InnovationsModel, SystemModel};
use crate::simulate::simulate_with_inputs;

/// The input response's part of `J` (squared): `(J_u,state^2, J_u,output^2)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct InputErrorPart {
    /// `J_u,state^2`.
    pub state: f64,
    /// `J_u,output^2`.
    pub output: f64,
}

fn check_dimensions(truth: &InnovationsModel, predictor: &Predictor, input_covariance: MatRef<'_, f64>) -> Result<()> {
    let mu = truth.inputs();
    if predictor.inputs() != mu {
        return Err(Error::Shape {
            name: "filter".into(),
            expected: format!("{mu} inputs (the true system's)"),
            got: format!("{} inputs", predictor.inputs()),
        });
    }
    check_shape("input covariance", input_covariance, mu, mu, "m_u x m_u")?;
    check_finite("input covariance", input_covariance)?;
    check_symmetric("input covariance", input_covariance)?;
    let ev = symmetric_eigenvalues(input_covariance)?;
    if let Some(&min) = ev.first() {
        if min < -1e-12 * ev[ev.len() - 1].abs().max(1.0) {
            return Err(Error::NotPositiveSemidefinite { name: "input covariance".into(), min_eigenvalue: min });
        }
    }
    Ok(())
}

/// Exact `J_state`, `J_output` of a predictor with inputs against the true system driven by a
/// white Gaussian input of covariance `input_covariance` (`m_u x m_u`); `s` the alignment.
pub fn evaluate_with_inputs(
    truth: &InnovationsModel,
    predictor: &Predictor,
    s: MatRef<'_, f64>,
    input_covariance: MatRef<'_, f64>,
) -> Result<Evaluation> {
    check_dimensions(truth, predictor, input_covariance)?;
    with_input_part(truth, predictor, s, || input_error(truth, predictor, s, input_covariance))
}

/// `J^2 = J_e^2 + J_u^2` (the input independent of the noise): the output-only evaluation,
/// plus the input part `part` when the joint system is stable and the truth has inputs.
pub(super) fn with_input_part(
    truth: &InnovationsModel,
    predictor: &Predictor,
    s: MatRef<'_, f64>,
    part: impl FnOnce() -> Result<InputErrorPart>,
) -> Result<Evaluation> {
    let noise = evaluate(truth, predictor, s)?;
    if !noise.stable || truth.inputs() == 0 {
        return Ok(noise);
    }
    let part = part()?;
    Ok(Evaluation {
        j_state: (noise.j_state.powi(2) + part.state).sqrt(),
        j_output: (noise.j_output.powi(2) + part.output).sqrt(),
        ..noise
    })
}

/// The input response's part of `J^2` ([`InputErrorPart`]) for a stable predictor and system.
pub fn input_error(
    truth: &InnovationsModel,
    predictor: &Predictor,
    s: MatRef<'_, f64>,
    input_covariance: MatRef<'_, f64>,
) -> Result<InputErrorPart> {
    check_dimensions(truth, predictor, input_covariance)?;
    check_shape("S", s, truth.n(), predictor.order(), "n (true) x n^ (model)")?;
    let d_err = truth.d() - predictor.d();
    let lag0 = (&d_err * input_covariance * d_err.transpose()).diagonal().column_vector().iter().sum::<f64>();
    let (state, output) = match predictor {
        Predictor::Static(p) => static_part(truth, p, s, input_covariance)?,
        Predictor::Fir(p) => fir_part(truth, p, s, input_covariance)?,
    };
    Ok(InputErrorPart { state: state.max(0.0), output: (output + lag0).max(0.0) })
}

pub(super) fn trace_of(e: MatRef<'_, f64>, sigma: MatRef<'_, f64>) -> f64 {
    (e * sigma * e.transpose()).diagonal().column_vector().iter().sum()
}

pub(super) fn unstable() -> Error {
    Error::Verification {
        what: "input part of J".into(),
        detail: "the joint system of the input response is not stable".into(),
    }
}

/// The static filter's joint system of the input response, `xi+ = F xi + H u`, with the
/// state and output error maps `e_state xi_k`, `e_out xi_k` (the output error also has the
/// feedthrough term `(D - D^) u_k`, not included): in the error coordinates `[x; x - S x~]`
/// when `S` is square and invertible, else in `[x; x~]`.
pub(super) struct StaticJoint {
    /// Whether these are the error coordinates (else the direct ones).
    pub error_coordinates: bool,
    pub f: Mat<f64>,
    pub h: Mat<f64>,
    pub e_state: Mat<f64>,
    pub e_out: Mat<f64>,
}

pub(super) fn static_joint(
    truth: &InnovationsModel,
    p: &StaticPredictor,
    s: MatRef<'_, f64>,
    error_coordinates: bool,
) -> Result<StaticJoint> {
    let (n, nh) = (truth.n(), p.a.nrows());
    let (a, b, c, d) = (truth.a(), truth.b(), truth.c(), truth.d());
    let closed = &p.a - &p.gain * &p.c;
    let lc = &p.gain * c;
    let h_hat = &p.gain * d + &p.b - &p.gain * &p.d;
    let dim = n + nh;
    let mut f = Mat::<f64>::zeros(dim, dim);
    f.as_mut().submatrix_mut(0, 0, n, n).copy_from(a);
    f.as_mut().submatrix_mut(n, 0, nh, n).copy_from(&lc);
    f.as_mut().submatrix_mut(n, n, nh, nh).copy_from(&closed);
    let mut h = Mat::<f64>::zeros(dim, truth.inputs());
    h.as_mut().subrows_mut(0, n).copy_from(b);
    h.as_mut().subrows_mut(n, nh).copy_from(&h_hat);
    // Error coordinates [x; x - S x~] when S is square and invertible: T = [[I, 0], [I, -S]].
    let s_inv = if error_coordinates && n == nh && crate::linalg::rank(s)? == n {
        Some(solve_left(s, Mat::<f64>::identity(n, n).as_ref()))
    } else {
        None
    };
    Ok(match &s_inv {
        Some(si) => {
            let mut t = Mat::<f64>::identity(dim, dim);
            let mut t_inv = Mat::<f64>::identity(dim, dim);
            t.as_mut().submatrix_mut(n, 0, n, n).copy_from(Mat::<f64>::identity(n, n));
            t.as_mut().submatrix_mut(n, n, n, n).copy_from(-s.to_owned());
            t_inv.as_mut().submatrix_mut(n, 0, n, n).copy_from(si);
            t_inv.as_mut().submatrix_mut(n, n, n, n).copy_from(-si.clone());
            let f2 = &t * &f * &t_inv;
            let h2 = &t * &h;
            let mut e_state = Mat::<f64>::zeros(n, dim);
            e_state.as_mut().submatrix_mut(0, n, n, n).copy_from(Mat::<f64>::identity(n, n));
            // C x - C^ x~ = (C - C^ S^{-1}) x + C^ S^{-1} eps.
            let chs = &p.c * si;
            let mut e_out = Mat::<f64>::zeros(truth.m(), dim);
            e_out.as_mut().subcols_mut(0, n).copy_from(c - &chs);
            e_out.as_mut().subcols_mut(n, n).copy_from(&chs);
            StaticJoint { error_coordinates: true, f: f2, h: h2, e_state, e_out }
        }
        None => {
            let mut e_state = Mat::<f64>::zeros(n, dim);
            e_state.as_mut().subcols_mut(0, n).copy_from(Mat::<f64>::identity(n, n));
            e_state.as_mut().subcols_mut(n, nh).copy_from(-s.to_owned());
            let mut e_out = Mat::<f64>::zeros(truth.m(), dim);
            e_out.as_mut().subcols_mut(0, n).copy_from(c);
            e_out.as_mut().subcols_mut(n, nh).copy_from(-p.c.clone());
            StaticJoint { error_coordinates: false, f, h, e_state, e_out }
        }
    })
}

/// `part` of the static filter's joint system, in the error coordinates when `S` allows,
/// and again in the direct coordinates when that fails a check: `S F S^-1` can be too far
/// from normal for the doubling even for an invertible `S` (overflow, a residual, or a
/// spurious eigenvalue past 1; the same fallback as the output-only evaluation).
pub(super) fn static_input_part(
    truth: &InnovationsModel,
    p: &StaticPredictor,
    s: MatRef<'_, f64>,
    part: impl Fn(&StaticJoint) -> Result<(f64, f64)>,
) -> Result<(f64, f64)> {
    let joint = static_joint(truth, p, s, true)?;
    match part(&joint) {
        Err(Error::Verification { .. }) if joint.error_coordinates => part(&static_joint(truth, p, s, false)?),
        other => other,
    }
}

/// The stationary solution of `X = F X F' + W`, checked by its relative residual; an
/// unstable `F` is [`unstable`].
pub(super) fn checked_lyapunov(f: MatRef<'_, f64>, w: MatRef<'_, f64>) -> Result<Mat<f64>> {
    let (x, residual) = crate::lyapunov::discrete_lyapunov_with_residual(f, w)?.ok_or_else(unstable)?;
    if residual.is_nan() || residual > super::LYAPUNOV_TOLERANCE {
        return Err(Error::Verification {
            what: "input part of J (joint Lyapunov equation)".into(),
            detail: format!(
                "relative residual {residual:.3e} > {:e} (||X||_F = {:.3e})",
                super::LYAPUNOV_TOLERANCE,
                x.norm_l2()
            ),
        });
    }
    Ok(x)
}

fn static_part(
    truth: &InnovationsModel,
    p: &StaticPredictor,
    s: MatRef<'_, f64>,
    sigma_u: MatRef<'_, f64>,
) -> Result<(f64, f64)> {
    static_input_part(truth, p, s, |StaticJoint { f, h, e_state, e_out, .. }| {
        let w = h * sigma_u * h.transpose();
        let sigma = checked_lyapunov(f.as_ref(), w.as_ref())?;
        Ok((trace_of(e_state.as_ref(), sigma.as_ref()), trace_of(e_out.as_ref(), sigma.as_ref())))
    })
}

/// The FIR filter's error impulse response on `u`: `state[j-1] = E_j`, `output[j-1]` its
/// output counterpart (`j = 1..=T_h`; lag 0 is `(D - D^)` for the output and nothing for
/// the state), and the tail maps `x`, `xo` (`E_{T_h+1+i} = X A^i B`).
pub(super) struct FirImpulse {
    pub state: Vec<Mat<f64>>,
    pub output: Vec<Mat<f64>>,
    pub x: Mat<f64>,
    pub xo: Mat<f64>,
}

pub(super) fn fir_impulse(truth: &InnovationsModel, p: &FirPredictor, s: MatRef<'_, f64>) -> FirImpulse {
    let (a, b, c, d) = (truth.a(), truth.b(), truth.c(), truth.d());
    let th = p.phi_v.len();
    // sum_{t <= j} Phi_v,t H_{j-t} (H_0 = D, H_i = C A^{i-1} B) by the recursion of
    // evaluate/fir.rs, less the filter's own input tap.
    let (mut state, mut output) = (Vec::with_capacity(th), Vec::with_capacity(th));
    let tail = super::fir::fir_response(a, c, b, Some(d), &p.phi_v, |j, a_pow_b, inner| {
        let inner = inner - &p.input_taps[j - 1];
        state.push(a_pow_b + s * &inner);
        output.push(c * a_pow_b + &p.c * &inner);
    });
    // The tail: X A^i B, X = A^{T_h} + S sum_t Phi_v,t C A^{T_h-t}.
    let x = &tail.a_pow + s * &tail.v;
    let xo = c * &tail.a_pow + &p.c * &tail.v;
    FirImpulse { state, output, x, xo }
}

fn fir_part(
    truth: &InnovationsModel,
    p: &FirPredictor,
    s: MatRef<'_, f64>,
    sigma_u: MatRef<'_, f64>,
) -> Result<(f64, f64)> {
    let (a, b) = (truth.a(), truth.b());
    let imp = fir_impulse(truth, p, s);
    let state: f64 = imp.state.iter().map(|e| trace_of(e.as_ref(), sigma_u)).sum();
    let output: f64 = imp.output.iter().map(|o| trace_of(o.as_ref(), sigma_u)).sum();
    let bsb = b * sigma_u * b.transpose();
    let gamma_u = discrete_lyapunov(a, bsb.as_ref())?.ok_or_else(unstable)?;
    Ok((state + trace_of(imp.x.as_ref(), gamma_u.as_ref()), output + trace_of(imp.xo.as_ref(), gamma_u.as_ref())))
}

/// Empirical `J` on a simulated run of the true system driven by the given input `u`
/// (`T x m_u`, any signal): the mean of `||x_k - S x~_k||^2` and of
/// `||C x_k + D u_k - C^ x~_k - D^ u_k||^2` over `k >= burn_in`.
pub fn evaluate_empirical_with_inputs(
    truth: &InnovationsModel,
    predictor: &Predictor,
    s: MatRef<'_, f64>,
    u: MatRef<'_, f64>,
    burn_in: usize,
    seed: u64,
) -> Result<Evaluation> {
    check_shape("S", s, truth.n(), predictor.order(), "n (true) x n^ (model)")?;
    let samples = u.nrows();
    if burn_in >= samples {
        return Err(Error::invalid("burn_in", burn_in, format!("fewer than the input's {samples} rows")));
    }
    let traj = simulate_with_inputs(&SystemModel::Innovations(truth.clone()), u, seed, true)?;
    let x = traj.states.unwrap_or_else(|| Mat::zeros(samples, truth.n()));
    let x_hat = predictor.predict_states_with_inputs(traj.outputs.as_ref(), u)?;
    let aligned = &x_hat * s.transpose();
    let y_true = &x * truth.c().transpose() + u * truth.d().transpose();
    // y^_k = C^ x~_k + D^ u_k from the states above (predict_outputs_with_inputs would run
    // the predictor a second time).
    let y_hat = &x_hat * predictor.c().transpose() + u * predictor.d().transpose();
    Ok(super::empirical_scores(x.as_ref(), aligned.as_ref(), y_true.as_ref(), y_hat.as_ref(), burn_in))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::filter::{design_ce, design_robust};
    use crate::sls::RobustOptions;
    use crate::test_systems::paper_with_inputs as truth;
    use faer::mat;
    use rand::rngs::StdRng;
    use rand::SeedableRng;
    use rand_distr::{Distribution, StandardNormal};

    fn white(t: usize, scale: f64, seed: u64) -> Mat<f64> {
        let mut rng = StdRng::seed_from_u64(seed);
        Mat::from_fn(t, 2, |_, _| {
            let v: f64 = StandardNormal.sample(&mut rng);
            scale * v
        })
    }

    #[test]
    fn a_large_model_aligned_through_its_observability_matrix_falls_back_to_direct_coordinates() {
        // n = 50, one output (seed 0 of test_systems::random_siso): S = O_f^+ O_f(A, C) has
        // rcond 1e-8 in rounding, and in the error coordinates the doubling overflowed. The
        // exact model's input error is zero in the direct coordinates, white and PRBS alike.
        let base = crate::test_systems::random_siso(50, 0);
        let b = Mat::from_fn(50, 1, |i, _| ((i % 7) as f64 - 3.0) / 3.0);
        let truth = base.with_inputs(b, mat![[0.5]]).unwrap();
        let s = super::super::alignment_from_model(&truth, truth.a(), truth.c(), 51).unwrap();
        let ce = Predictor::Static(design_ce(&truth).unwrap().predictor);
        let Predictor::Static(sp) = &ce else { unreachable!() };
        let white = |error_coordinates| {
            let j = static_joint(&truth, sp, s.as_ref(), error_coordinates)?;
            let w = &j.h * j.h.transpose();
            checked_lyapunov(j.f.as_ref(), w.as_ref()).map(|_| j.error_coordinates)
        };
        assert!(matches!(white(true), Err(Error::Verification { .. })), "the error coordinates did not fail");
        assert!(!white(false).unwrap());
        let part = input_error(&truth, &ce, s.as_ref(), mat![[2.0]].as_ref()).unwrap();
        // J_output's input part does not involve S; in the direct coordinates its square is a
        // difference of covariances of order 1 .. 100, rounding about 1e-14.
        assert!(part.output < 1e-10, "{part:?}");
        let prbs = crate::evaluate::prbs::prbs_input_error(
            &truth,
            &ce,
            s.as_ref(),
            &crate::evaluate::Prbs { amplitude: 1.0, period: 3 },
        )
        .unwrap();
        assert!(prbs.output < 1e-10, "{prbs:?}");
    }

    #[test]
    fn the_exact_model_has_no_input_error_for_ce_and_robust() {
        let truth = truth();
        let id = Mat::<f64>::identity(3, 3);
        let cov = mat![[4.0, 1.0], [1.0, 2.0]];
        let ce = Predictor::Static(design_ce(&truth).unwrap().predictor);
        let e = evaluate_with_inputs(&truth, &ce, id.as_ref(), cov.as_ref()).unwrap();
        assert!(e.j_state < 1e-9 && e.j_output < 1e-9, "{e:?}");
        let robust = design_robust(&truth, &RobustOptions::default()).unwrap().predictor;
        let part = input_error(&truth, &robust, id.as_ref(), cov.as_ref()).unwrap();
        // Relative to the input response's own size (tr Gamma_u is about 1e3 here).
        assert!(part.state < 1e-16 * 1e6 && part.output < 1e-10, "{part:?}");
        // The FIR filter's own error (from the noise) is what the output-only evaluation gives.
        let with = evaluate_with_inputs(&truth, &robust, id.as_ref(), cov.as_ref()).unwrap();
        let without = evaluate(&truth, &robust, id.as_ref()).unwrap();
        assert!((with.j_state - without.j_state).abs() < 1e-9 * without.j_state.max(1.0));
    }

    #[test]
    fn a_wrong_b_costs_what_the_formula_says_and_a_simulation_confirms() {
        let truth = truth();
        let wrong = InnovationsModel::new(
            truth.a().to_owned(),
            truth.c().to_owned(),
            truth.k().to_owned(),
            truth.r().to_owned(),
        )
        .unwrap()
        .with_inputs(mat![[0.8, 0.1], [0.5, -1.0], [0.2, 0.3]], mat![[0.3, 0.0]])
        .unwrap();
        let id = Mat::<f64>::identity(3, 3);
        let ce = Predictor::Static(design_ce(&wrong).unwrap().predictor);
        let robust = design_robust(&wrong, &RobustOptions::default()).unwrap().predictor;
        for p in [&ce, &robust] {
            let one = input_error(&truth, p, id.as_ref(), Mat::<f64>::identity(2, 2).as_ref()).unwrap();
            // J_u^2 is linear in Sigma_u: scaling the input by 3 scales it by 9.
            let nine = input_error(&truth, p, id.as_ref(), (Mat::<f64>::identity(2, 2) * 9.0).as_ref()).unwrap();
            assert!((nine.state - 9.0 * one.state).abs() < 1e-9 * nine.state, "{one:?} {nine:?}");
            for (scale, seed) in [(1.0, 5), (3.0, 6)] {
                let cov = Mat::<f64>::identity(2, 2) * (scale * scale);
                let exact = evaluate_with_inputs(&truth, p, id.as_ref(), cov.as_ref()).unwrap();
                let u = white(400_000, scale, seed);
                let emp = evaluate_empirical_with_inputs(&truth, p, id.as_ref(), u.as_ref(), 2000, seed + 100).unwrap();
                // 400k samples of a short-memory process: about 1% standard error on J^2.
                for (x, y) in [(exact.j_state, emp.j_state), (exact.j_output, emp.j_output)] {
                    assert!((x * x - y * y).abs() < 0.04 * x * x, "scale {scale}: exact {x}, empirical {y}");
                }
            }
        }
    }

    #[test]
    fn mismatched_inputs_are_named() {
        let truth = truth();
        let ce = Predictor::Static(design_ce(&crate::test_systems::paper()).unwrap().predictor);
        let id = Mat::<f64>::identity(3, 3);
        let e = evaluate_with_inputs(&truth, &ce, id.as_ref(), Mat::<f64>::identity(2, 2).as_ref()).unwrap_err();
        assert!(matches!(&e, Error::Shape { name, .. } if name == "filter"), "{e}");
        let ce = Predictor::Static(design_ce(&truth).unwrap().predictor);
        let e = evaluate_with_inputs(&truth, &ce, id.as_ref(), mat![[1.0, 2.0], [2.0, 1.0]].as_ref()).unwrap_err();
        assert!(matches!(&e, Error::NotPositiveSemidefinite { .. }), "{e}");
    }
}
