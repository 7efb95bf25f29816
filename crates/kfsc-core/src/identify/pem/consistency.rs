//! The refinement's consistency check: does the in-sample gain justify how far the
//! refinement moved the predictor?
//!
//! Two measures of the refinement's move from the start `theta_0` to the result
//! `theta^`, both in likelihood units (`N` the counted residuals):
//!
//! ```text
//! gain  = N (V(theta_0) - V(theta^))                 (in-sample, the likelihood-ratio statistic)
//! shift = N tr(R_0^{-1} E),  E = lim E[(C_0 x_k - C^ x^_k)(C_0 x_k - C^ x^_k)']
//! ```
//!
//! `E` the excess output error covariance of the refined predictor when the start model
//! `(A_0, C_0, K_0, R_0)` is the truth (method.md section 5's `J_output^2`, weighted by
//! `R_0^{-1}`). Where the quadratic approximation of `V` holds, both are `s' H s / 2` for the
//! same step `s` (the sample and the start model's Gauss-Newton matrix), and they agree: on the
//! accuracy benchmark's systems (fresh seeds, docs/accuracy.md) the median of `shift / gain`
//! is 0.99-1.17 in every cell (`T` = 500, 2000, 10000) and its 90th percentile 1.02-1.5; at
//! `T >= 2000` it is below 1.5 in 96-100 % of the trials (on the 2-output systems its
//! median is about 1.1). Where they disagree by more than
//! [`SHIFT_RATIO`], the move is one
//! the start model holds to be costly and the record barely pays for: typically a nearly
//! cancelled pole-zero pair pushed toward the unit circle, fitting a narrow dip of the
//! sample spectrum, whose predictor is much worse than the start's. The check keeps the start
//! model then. As `N` grows the two statistics converge, so the check stops acting: it costs
//! nothing where the refinement is reliably better.
//!
//! The joint stationary covariance of `z = [x; x^]` (truth state, predictor state):
//!
//! ```text
//! z+ = [A_0, 0; K C_0, A - K C] z + [K_0; K] e,   cov e = R_0,
//! ```
//!
//! one Lyapunov equation of order `2 n`, verified by its residual.

use faer::linalg::solvers::Solve;
use faer::Mat;

use super::PemReport;
use crate::error::{Error, Result};
use crate::lyapunov::discrete_lyapunov_with_residual;
use crate::model::InnovationsModel;

/// The refined model is kept when `shift <= SHIFT_RATIO * gain`. Chosen on fresh seeds
/// (docs/accuracy.md, "The consistency check's ratio"): of the moves with a ratio in
/// `(1.5, 2]` two in three made the filter worse than its start (three in four or more on
/// the scalar systems), while 1.25 also refuses good moves of the 2-output systems, whose
/// ratio centres at about 1.1.
pub const SHIFT_RATIO: f64 = 1.5;

/// Largest relative residual accepted from the joint Lyapunov solve.
const LYAPUNOV_TOLERANCE: f64 = 1e-8;

/// What the consistency check found (module docs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ConsistencyCheck {
    /// `N (V_before - V_after)`: the in-sample gain in likelihood units.
    pub gain: f64,
    /// `N tr(R_0^{-1} E)`: the refined predictor's excess error were the start model the
    /// truth, in the same units.
    pub shift: f64,
    /// Whether the refined model was kept (`shift <= SHIFT_RATIO * gain`); if not, the
    /// identification returns the start model.
    pub accepted: bool,
}

/// The check of `refined` against `start` over `counted` residuals, from the refinement's
/// report; `None` when the start model has no stationary process (`rho(A_0) >= 1`), so the
/// shift is undefined. A refinement without an accepted step returns the start's predictor,
/// which is accepted (its shift is rounding).
pub fn check(
    start: &InnovationsModel,
    refined: &InnovationsModel,
    counted: usize,
    report: &PemReport,
) -> Result<Option<ConsistencyCheck>> {
    let Some(excess) = weighted_excess(start, refined)? else { return Ok(None) };
    let big_n = counted as f64;
    let gain = big_n * (report.cost_before - report.cost_after).max(0.0);
    let shift = big_n * excess;
    let accepted = report.iterations == 0 || shift <= SHIFT_RATIO * gain;
    Ok(Some(ConsistencyCheck { gain, shift, accepted }))
}

/// `tr(R_0^{-1} E)` of the module docs; `None` when `rho(A_0) >= 1`.
fn weighted_excess(start: &InnovationsModel, refined: &InnovationsModel) -> Result<Option<f64>> {
    let (n, m) = (start.n(), start.m());
    let nh = refined.n();
    let (a0, c0, k0, r0) = (start.a(), start.c(), start.k(), start.r());
    let (a, c, k) = (refined.a(), refined.c(), refined.k());
    let f_hat = a - k * c;
    let kc0 = k * c0;
    let f = Mat::from_fn(n + nh, n + nh, |i, j| match (i < n, j < n) {
        (true, true) => a0[(i, j)],
        (true, false) => 0.0,
        (false, true) => kc0[(i - n, j)],
        (false, false) => f_hat[(i - n, j - n)],
    });
    let g = Mat::from_fn(n + nh, m, |i, j| if i < n { k0[(i, j)] } else { k[(i - n, j)] });
    let w = crate::linalg::symmetrize((&g * r0 * g.transpose()).as_ref());
    let Some((sigma, residual)) = discrete_lyapunov_with_residual(f.as_ref(), w.as_ref())? else { return Ok(None) };
    if residual.is_nan() || residual > LYAPUNOV_TOLERANCE {
        return Err(Error::Verification {
            what: "joint Lyapunov equation of the refinement's consistency check".into(),
            detail: format!("relative residual {residual:e} > {LYAPUNOV_TOLERANCE:e}"),
        });
    }
    // E = H Sigma H', H = [C_0, -C^].
    let h = Mat::from_fn(m, n + nh, |i, j| if j < n { c0[(i, j)] } else { -c[(i, j - n)] });
    let e = &h * &sigma * h.transpose();
    let llt = r0.llt(faer::Side::Lower).map_err(|_| Error::SingularCovariance {
        what: "innovation covariance R of the start model".into(),
        rcond: 0.0,
    })?;
    let r_inv_e = llt.solve(e.as_ref());
    Ok(Some((0..m).map(|i| r_inv_e[(i, i)]).sum::<f64>().max(0.0)))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::filter::{design_ce, Predictor};
    use crate::identify::{identify, IdentifyOptions, Order, Refine};
    use crate::simulate::simulate_innovations;
    use crate::test_systems::paper;
    use faer::mat;

    /// `J_output^2` of `model`'s CE predictor with `truth` as the truth, by [`crate::evaluate`].
    fn j_output_squared(truth: &InnovationsModel, model: &InnovationsModel) -> f64 {
        let p = Predictor::Static(design_ce(model).unwrap().predictor);
        let s = crate::evaluate::alignment(truth, model, None, false, None).unwrap().0;
        crate::evaluate::evaluate(truth, &p, s.as_ref()).unwrap().j_output.powi(2)
    }

    fn perturbed(start: &InnovationsModel, by: f64) -> InnovationsModel {
        let (n, m) = (start.n(), start.m());
        let a = Mat::from_fn(n, n, |i, j| start.a()[(i, j)] + by * ((i + 2 * j) as f64).sin());
        let k = Mat::from_fn(n, m, |i, j| start.k()[(i, j)] - by * ((3 * i + j) as f64).cos());
        InnovationsModel::new(a, start.c().to_owned(), k, start.r().to_owned()).unwrap()
    }

    #[test]
    fn the_start_itself_has_no_shift() {
        assert!(weighted_excess(&paper(), &paper()).unwrap().unwrap() <= 1e-12);
    }

    /// The shift is `J_output^2 / R` of the evaluation (m = 1), and `J_output^2` for a
    /// two-output start with `R = I`: an independent route (the evaluation's error
    /// coordinates and its own Lyapunov solve).
    #[test]
    fn the_shift_is_the_evaluated_excess_error() {
        let two = InnovationsModel::new(
            mat![[0.9, 0.3, 0.0], [-0.3, 0.9, 0.0], [0.0, 0.0, 0.6]],
            mat![[1.0, 0.0, 1.0], [0.0, 1.0, 0.5]],
            mat![[0.5, 0.1], [0.0, 0.4], [0.3, 0.0]],
            Mat::identity(2, 2),
        )
        .unwrap();
        for (start, scale) in [(paper(), paper().r()[(0, 0)]), (two, 1.0)] {
            for by in [1e-3, 3e-2] {
                let refined = perturbed(&start, by);
                let ours = weighted_excess(&start, &refined).unwrap().unwrap();
                let evaluated = j_output_squared(&start, &refined) / scale;
                assert!((ours - evaluated).abs() <= 1e-9 * evaluated, "{ours} against {evaluated} ({by})");
                assert!(ours > 0.0);
            }
        }
    }

    #[test]
    fn an_unstable_start_has_no_check() {
        let start = InnovationsModel::new(mat![[1.2]], mat![[1.0]], mat![[0.9]], mat![[1.0]]).unwrap();
        let report = PemReport {
            iterations: 1,
            iteration_cap: 30,
            evaluations: 3,
            cost_before: 1.0,
            cost_after: 0.9,
            log_det_before: 0.0,
            log_det_after: -0.1,
            converged: true,
            check: None,
        };
        assert_eq!(check(&start, &perturbed(&start, 0.01), 100, &report).unwrap(), None);
    }

    /// A fresh trial of the tail study (docs/accuracy.md, paper T = 500, `tails-study` seed of
    /// trial 275): the refinement moves a nearly cancelled pair to `rho(A - K C) = 0.98` for
    /// an in-sample gain of about 8 that the start model prices at about 27, and a `J_output`
    /// of 1.05 against the start's 0.71. The identification keeps the start.
    #[test]
    fn a_refinement_the_start_model_prices_far_above_its_gain_is_not_kept() {
        let truth = paper();
        let y = simulate_innovations(&truth, 500, 736_870_936, false).unwrap().outputs;
        // Explicitly: at T = 500 (83 samples per parameter) the default `auto` does not refine.
        let opts = IdentifyOptions { refine: Refine::Pem, ..IdentifyOptions::with_order(Order::Fixed(3)) };
        let start = identify(&[y.as_ref()], &IdentifyOptions { refine: Refine::None, ..opts }).unwrap();
        let id = identify(&[y.as_ref()], &opts).unwrap();
        let c = id.refinement.as_ref().unwrap().check.unwrap();
        assert!(!c.accepted && c.shift > SHIFT_RATIO * c.gain, "{c:?}");
        assert_eq!(id.model, start.model);
        assert_eq!(id.observability, start.observability);
        // What the refinement alone would have given.
        let pem = crate::identify::pem::refine(
            &[y.as_ref()],
            &start.model,
            &crate::identify::PemOptions { burn_in: 5, ..Default::default() },
        )
        .unwrap()
        .0;
        let (kept, refined) = (j_output_squared(&truth, &id.model), j_output_squared(&truth, &pem));
        assert!(kept.sqrt() < 0.8 && refined.sqrt() > 0.9, "J_output {} kept, {} refined", kept.sqrt(), refined.sqrt());
    }

    /// Where the record is long the two statistics agree and every refinement is kept.
    #[test]
    fn long_records_keep_the_refinement() {
        let truth = paper();
        for seed in 0..5 {
            let y = simulate_innovations(&truth, 10_000, 500 + seed, false).unwrap().outputs;
            let id = identify(&[y.as_ref()], &IdentifyOptions::with_order(Order::Fixed(3))).unwrap();
            let c = id.refinement.as_ref().unwrap().check.unwrap();
            assert!(c.accepted && c.shift < 1.5 * c.gain, "seed {seed}: {c:?}");
        }
    }
}
