//! The robust filter's defining properties (issue 3): on the true model it is the Kalman
//! filter, and when the CE responses are feasible it predicts like the CE filter up to the
//! FIR truncation.

mod common;
use common::{fixture_data, paper};

use faer::Mat;
use kfsc_core::evaluate::{alignment_from_observability, evaluate};
use kfsc_core::filter::{design_ce, design_robust, Predictor};
use kfsc_core::sls::{PolicyApplied, RobustOptions};
use kfsc_core::{identify, IdentifyOptions, Order};

#[test]
fn on_the_true_model_the_robust_filter_is_the_kalman_filter() {
    let truth = paper();
    let options = RobustOptions { horizon: 60, ..RobustOptions::default() };
    let robust = design_robust(&truth, &options).unwrap();
    assert_eq!(robust.policy_applied, PolicyApplied::None);
    let sol = robust.solution.as_ref().unwrap();
    assert!(sol.objective < 1e-4, "objective {}", sol.objective);
    let j = evaluate(&truth, &robust.predictor, Mat::<f64>::identity(3, 3).as_ref()).unwrap();
    // The optimal filter has J = 0; what is left is the solver's accuracy on the objective.
    assert!(j.j_state < 1e-3 && j.j_output < 1e-3, "{j:?}");
    let ce = evaluate(&truth, &Predictor::Static(design_ce(&truth).unwrap().predictor), Mat::identity(3, 3).as_ref())
        .unwrap();
    assert!(ce.j_state < 1e-12);
}

#[test]
fn feasible_ce_responses_make_both_filters_predict_alike() {
    let y = fixture_data("paper_T2000.csv");
    let id = identify(&[y.as_ref()], &IdentifyOptions::with_order(Order::Fixed(3))).unwrap();
    let ce = design_ce(&id.model).unwrap();
    assert!(!ce.used_riccati && ce.rho_closed_loop < 0.9);
    let robust = design_robust(&id.model, &RobustOptions::default()).unwrap();
    let sol = robust.solution.as_ref().unwrap();
    // Feasible: the bound is not active, and the objective is the FIR truncation only.
    assert!(sol.response_norm < 10.0 - 1e-3 && sol.objective < 1e-3, "{} {}", sol.response_norm, sol.objective);
    let p_ce = Predictor::Static(ce.predictor.clone()).predict_outputs(y.as_ref()).unwrap();
    let p_rob = robust.predictor.predict_outputs(y.as_ref()).unwrap();
    // After the FIR window has filled, the two predictors agree to the truncation level.
    let scale = (30..y.nrows()).map(|k| p_ce[(k, 0)].abs()).fold(0.0, f64::max);
    let diff = (30..y.nrows()).map(|k| (p_ce[(k, 0)] - p_rob[(k, 0)]).abs()).fold(0.0, f64::max);
    assert!(diff < 1e-3 * scale, "max difference {diff:e} against scale {scale}");
    let truth = paper();
    let s = alignment_from_observability(&truth, id.observability.as_ref()).unwrap();
    let j_ce = evaluate(&truth, &Predictor::Static(ce.predictor), s.as_ref()).unwrap();
    let j_rob = evaluate(&truth, &robust.predictor, s.as_ref()).unwrap();
    assert!((j_ce.j_state - j_rob.j_state).abs() < 1e-3 * j_ce.j_state, "{j_ce:?} {j_rob:?}");
}
