//! Prediction-error refinement with measured inputs against no refinement (issue 14), end to
//! end on fresh simulated data: identification with inputs, the CE filter, exact `J_output`
//! for the white input (`J^2 = J_e^2 + J_u^2`). This is the measurement behind refining by
//! default with inputs (`refine = "auto"` always refines there, as `"pem"`; docs/inputs.md).

use faer::{mat, Mat};
use kfsc_core::evaluate::{alignment_from_observability, evaluate_with_inputs};
use kfsc_core::filter::{design_ce, Predictor};
use kfsc_core::identify::{identify_with_inputs, InputOptions, Refine};
use kfsc_core::simulate::{input_seed, simulate_with_inputs, white_input};
use kfsc_core::{IdentifiedModel, IdentifyOptions, InnovationsModel, Order, SystemModel};

/// The SISO system of docs/inputs.md (3 states, `D = 0.4`).
fn siso() -> InnovationsModel {
    InnovationsModel::new(
        mat![[0.8, 0.2, 0.0], [0.0, -0.5, 0.0], [0.0, 0.0, 0.3]],
        mat![[1.0, 1.0, 1.0]],
        mat![[0.5], [-0.3], [0.1]],
        mat![[1.0]],
    )
    .unwrap()
    .with_inputs(mat![[1.0], [1.0], [1.0]], mat![[0.4]])
    .unwrap()
}

/// Two outputs, two inputs, 3 states, with feedthrough.
fn mimo() -> InnovationsModel {
    InnovationsModel::new(
        mat![[0.7, 0.2, 0.0], [0.0, -0.5, 0.3], [0.0, 0.0, 0.3]],
        mat![[1.0, 0.0, 1.0], [0.0, 1.0, 0.5]],
        mat![[0.4, 0.1], [0.0, 0.3], [0.2, 0.0]],
        mat![[1.0, 0.2], [0.2, 0.5]],
    )
    .unwrap()
    .with_inputs(mat![[1.0, 0.0], [0.5, 1.0], [-1.0, 0.3]], mat![[0.4, 0.0], [0.1, -0.2]])
    .unwrap()
}

fn j_output(truth: &InnovationsModel, id: &IdentifiedModel, sigma_u: &Mat<f64>) -> f64 {
    let ce = design_ce(&id.model).unwrap();
    let s = alignment_from_observability(truth, id.observability.as_ref()).unwrap();
    evaluate_with_inputs(truth, &Predictor::Static(ce.predictor), s.as_ref(), sigma_u.as_ref()).unwrap().j_output
}

fn quantile(sorted: &[f64], q: f64) -> f64 {
    sorted[((sorted.len() - 1) as f64 * q).round() as usize]
}

/// Over 50 seeds at T = 500 and 2000, for a SISO and a 2x2 system with a white unit input,
/// the CE filter of the refined model has a median exact `J_output` no larger than that of
/// the unrefined one (both from the library's defaults otherwise: p = f = 5, covariance
/// route, D estimated). A seed where the subspace step fails fails for both and is left out.
#[test]
fn pem_with_inputs_is_at_least_as_good_as_no_refinement() {
    for (name, truth) in [("siso", siso()), ("2x2", mimo())] {
        let sys = SystemModel::Innovations(truth.clone());
        let sigma_u = Mat::<f64>::identity(truth.inputs(), truth.inputs());
        for t in [500, 2000] {
            let (mut none, mut pem) = (Vec::new(), Vec::new());
            for seed in 0..50u64 {
                let seed = 7000 + seed;
                let u = white_input(sigma_u.as_ref(), t, input_seed(seed)).unwrap();
                let y = simulate_with_inputs(&sys, u.as_ref(), seed, false).unwrap().outputs;
                let opts = |refine| IdentifyOptions { refine, ..IdentifyOptions::with_order(Order::Fixed(3)) };
                let io = InputOptions::default();
                let Ok(a) = identify_with_inputs(&[y.as_ref()], &[u.as_ref()], &opts(Refine::None), &io) else {
                    continue;
                };
                let b = identify_with_inputs(&[y.as_ref()], &[u.as_ref()], &opts(Refine::Pem), &io).unwrap();
                let report = b.refinement.as_ref().unwrap();
                assert!(report.cost_after <= report.cost_before, "{report:?}");
                none.push(j_output(&truth, &a, &sigma_u));
                pem.push(j_output(&truth, &b, &sigma_u));
            }
            assert!(none.len() >= 45, "{name}, T = {t}: the subspace step failed on {} of 50 seeds", 50 - none.len());
            let wins = none.iter().zip(&pem).filter(|(a, b)| b <= a).count();
            none.sort_by(f64::total_cmp);
            pem.sort_by(f64::total_cmp);
            let stats = |v: &[f64]| (quantile(v, 0.5), quantile(v, 0.95), v[v.len() - 1]);
            let (sn, sp) = (stats(&none), stats(&pem));
            eprintln!(
                "{name}, T = {t}, {} seeds: J_output median / p95 / max: none {:.4} / {:.4} / {:.4}, pem {:.4} / {:.4} / \
                 {:.4}; pem <= none in {wins}",
                none.len(),
                sn.0,
                sn.1,
                sn.2,
                sp.0,
                sp.1,
                sp.2
            );
            assert!(sp.0 <= sn.0, "{name}, T = {t}: median J_output {} with PEM against {} without", sp.0, sn.0);
        }
    }
}
