//! The covariance route and the prediction-error refinement on recorded data (issue 13),
//! end to end: identification from the fixture trajectories, the CE filter, exact J.

mod common;
use common::{fixture_data, paper};

use faer::mat;
use kfsc_core::evaluate::{alignment_from_observability, evaluate};
use kfsc_core::filter::{design_ce, Predictor};
use kfsc_core::identify::{NoiseRoute, Refine};
use kfsc_core::{identify, IdentifyOptions, InnovationsModel, NoiseModel, Order};

fn j_output(truth: &InnovationsModel, id: &kfsc_core::IdentifiedModel) -> f64 {
    let ce = design_ce(&id.model).unwrap();
    let s = alignment_from_observability(truth, id.observability.as_ref()).unwrap();
    evaluate(truth, &Predictor::Static(ce.predictor), s.as_ref()).unwrap().j_output
}

#[test]
fn the_default_is_the_covariance_route_with_pem_and_paper_pins_algorithm1() {
    let d = IdentifyOptions::with_order(Order::Fixed(3));
    assert_eq!((d.noise, d.refine), (NoiseRoute::Covariance, Refine::Auto));
    let p = IdentifyOptions::paper(Order::Fixed(3));
    assert_eq!((p.noise, p.refine, p.past, p.future), (NoiseRoute::Algorithm1, Refine::None, 5, 5));
}

#[test]
fn on_the_riccati_fixture_the_covariance_route_avoids_the_singular_path() {
    // paper_T500_riccati: Algorithm 1's A^ - K^ C^ is unstable, the CE filter goes through
    // the singular Riccati equation. The covariance route's model is stable by construction
    // and its filter is no worse on this trajectory; PEM lowers the in-sample cost from it.
    let truth = paper();
    let y = fixture_data("paper_T500_riccati.csv");
    let alg1 = identify(&[y.as_ref()], &IdentifyOptions::paper(Order::Fixed(3))).unwrap();
    assert!(alg1.model.rho_closed_loop().unwrap() >= 1.0);
    assert!(design_ce(&alg1.model).unwrap().used_riccati);
    let cov_opts = IdentifyOptions { refine: Refine::None, ..IdentifyOptions::with_order(Order::Fixed(3)) };
    let cov = identify(&[y.as_ref()], &cov_opts).unwrap();
    assert!(cov.model.rho_closed_loop().unwrap() < 1.0);
    assert!(!design_ce(&cov.model).unwrap().used_riccati);
    let pem_opts = IdentifyOptions { refine: Refine::Pem, ..IdentifyOptions::with_order(Order::Fixed(3)) };
    let pem = identify(&[y.as_ref()], &pem_opts).unwrap();
    let report = pem.refinement.as_ref().unwrap();
    assert!(report.cost_after <= report.cost_before && report.iterations >= 1, "{report:?}");
    let (j1, j2, j3) = (j_output(&truth, &alg1), j_output(&truth, &cov), j_output(&truth, &pem));
    println!("paper_T500_riccati J_output: algorithm1 {j1:.4}, covariance {j2:.4}, covariance + pem {j3:.4}");
    assert!(j2 < j1, "covariance route {j2} vs algorithm 1 {j1}");
}

#[test]
fn several_trajectories_of_a_noise_form_system() {
    // noise2x3_two: two trajectories of a 2-output system; the route sums their windows and
    // PEM runs the predictor over each from x^_0 = 0.
    let noise = NoiseModel::new(
        mat![[0.9, 0.3, 0.0], [-0.3, 0.9, 0.0], [0.0, 0.0, 0.6]],
        mat![[1.0, 0.0, 1.0], [0.0, 1.0, 0.5]],
        mat![[0.2, 0.0, 0.0], [0.0, 0.2, 0.0], [0.0, 0.0, 0.5]],
        mat![[0.5, 0.1], [0.1, 0.8]],
        Some(mat![[0.05, 0.0], [0.0, 0.0], [0.0, 0.05]]),
    )
    .unwrap();
    let truth = noise.to_innovations().unwrap();
    let y1 = fixture_data("noise2x3_two_1.csv");
    let y2 = fixture_data("noise2x3_two_2.csv");
    let opts = IdentifyOptions { refine: Refine::Pem, ..IdentifyOptions::with_order(Order::Fixed(3)) };
    let id = identify(&[y1.as_ref(), y2.as_ref()], &opts).unwrap();
    let cov = id.noise_covariances.as_ref().unwrap();
    assert!(cov.min_eigenvalue >= -1e-12 * cov.r.norm_max(), "{}", cov.min_eigenvalue);
    let report = id.refinement.as_ref().unwrap();
    assert!(report.cost_after <= report.cost_before, "{report:?}");
    assert!((report.cost_before - 2.0).abs() < 1e-12, "V starts at m = 2: {report:?}");
    assert!(id.model.rho_closed_loop().unwrap() < 1.0);
    // The refined model's observability is its own O_f(A, C), so that the alignment is valid.
    let own = kfsc_core::linalg::observability_matrix(id.model.a(), id.model.c(), opts.future);
    assert_eq!(own, id.observability);
    let j = j_output(&truth, &id);
    let j_paper =
        j_output(&truth, &identify(&[y1.as_ref(), y2.as_ref()], &IdentifyOptions::paper(Order::Fixed(3))).unwrap());
    println!("noise2x3_two J_output: paper route {j_paper:.4}, default {j:.4}");
    assert!(j.is_finite() && j < 0.5, "J_output {j}");
}

#[test]
fn auto_refines_from_100_counted_output_values_per_free_parameter() {
    // The paper's system: n = 3, m = 1, d = 2 n m = 6, so `auto` (the default) refines from
    // N = T - p = 600 counted residuals, T = 605; below, it keeps the subspace estimate. Either
    // way the result is the explicit choice's, with the decision recorded. Multiple
    // trajectories count together.
    let truth = paper();
    let opts = |refine| IdentifyOptions { refine, ..IdentifyOptions::with_order(Order::Fixed(3)) };
    for (t, refined) in [(604, false), (605, true)] {
        let y = kfsc_core::simulate::simulate_innovations(&truth, t, 31, false).unwrap().outputs;
        let id = identify(&[y.as_ref()], &IdentifyOptions::with_order(Order::Fixed(3))).unwrap();
        let decision = id.auto_refine.unwrap();
        assert_eq!(decision.refined, refined, "T = {t}");
        assert_eq!(decision.samples_per_parameter, (t - 5) as f64 / 6.0);
        // Past the threshold the order test is made, with the order `Order::Auto` chooses.
        let supported = identify(&[y.as_ref()], &IdentifyOptions::with_order(Order::Auto)).unwrap().model.n();
        assert_eq!(decision.supported_order, refined.then_some(supported), "T = {t}");
        let same = identify(&[y.as_ref()], &opts(if refined { Refine::Pem } else { Refine::None })).unwrap();
        assert_eq!((&id.model, &id.refinement), (&same.model, &same.refinement), "T = {t}");
        assert_eq!(id.refinement.is_some(), refined);
        assert!(same.auto_refine.is_none());
    }
    let halves: Vec<_> = (0..2)
        .map(|i| kfsc_core::simulate::simulate_innovations(&truth, 305, 40 + i, false).unwrap().outputs)
        .collect();
    let views: Vec<_> = halves.iter().map(|y| y.as_ref()).collect();
    let decision = identify(&views, &opts(Refine::Auto)).unwrap().auto_refine.unwrap();
    assert_eq!((decision.samples_per_parameter, decision.refined), (100.0, true));
}
