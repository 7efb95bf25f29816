//! The pipeline against the independent reference implementation in `tests/data/`
//! (copied from the project's shared fixtures; see `tests/data/README.md`).
//!
//! Only basis-free quantities are compared: Markov parameters, `R^`, singular values,
//! eigenvalues, spectral radii, `J`, and for the robust filter the objective, response
//! norm, `C_min` and the FIR output-prediction coefficients `-C^ Phi_v,t`.

use std::path::{Path, PathBuf};

use faer::{Mat, MatRef};
use kfsc_core::evaluate::{alignment_from_observability, evaluate};
use kfsc_core::filter::{design_ce, design_robust};
use kfsc_core::identify::markov_parameters;
use kfsc_core::linalg::{eigenvalues, mat_from_rows};
use kfsc_core::sls::{InfeasiblePolicy, PolicyApplied, RobustOptions};
use kfsc_core::{identify, IdentifyOptions, InnovationsModel, NoiseModel, Order, Predictor};
use serde_json::Value;

const NAMES: [&str; 7] = [
    "paper_T2000",
    "paper_T2000_identity",
    "paper_T20000",
    "paper_T500_riccati",
    "paper_T500_relaxed",
    "noise2x3_T4000",
    "noise2x3_two",
];

/// Identification and CE quantities: both sides run the same double-precision arithmetic.
const REL_ID: f64 = 1e-8;
/// SOCP quantities: the solver's accuracy.
const REL_SOCP: f64 = 1e-5;

fn data_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests").join("data")
}

fn read_csv(path: &Path) -> Mat<f64> {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let rows: Vec<Vec<f64>> = text
        .lines()
        .filter(|l| !l.trim().is_empty())
        .map(|l| l.split(',').map(|v| v.trim().parse().unwrap()).collect())
        .collect();
    mat_from_rows("y", &rows).unwrap()
}

fn matrix(v: &Value) -> Mat<f64> {
    let rows: Vec<Vec<f64>> = v
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r.as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect())
        .collect();
    mat_from_rows("fixture", &rows).unwrap()
}

fn num(v: &Value) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("not a number: {v}"))
}

struct Fixture {
    name: &'static str,
    json: Value,
    truth: InnovationsModel,
    data: Vec<Mat<f64>>,
    options: IdentifyOptions,
}

fn load(name: &'static str) -> Fixture {
    let path = data_dir().join(format!("{name}.expected.json"));
    let json: Value = serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    let sys = &json["system"];
    let truth =
        InnovationsModel::new(matrix(&sys["A"]), matrix(&sys["C"]), matrix(&sys["K"]), matrix(&sys["R"])).unwrap();
    let files: Vec<String> = match &json["data"] {
        Value::String(s) => vec![s.clone()],
        Value::Array(a) => a.iter().map(|v| v.as_str().unwrap().to_string()).collect(),
        other => panic!("data: {other}"),
    };
    let data = files.iter().map(|f| read_csv(&data_dir().join(f))).collect();
    let options = IdentifyOptions {
        order: Order::Fixed(json["order"].as_u64().unwrap() as usize),
        past: json["past"].as_u64().unwrap() as usize,
        future: json["future"].as_u64().unwrap() as usize,
        weighting: json["weighting"].as_str().unwrap().parse().unwrap(),
        noise: kfsc_core::identify::NoiseRoute::Algorithm1,
        refine: kfsc_core::identify::Refine::None,
        // The reference is Algorithm 1 as method.md states it, on the outputs as given.
        balance_outputs: false,
    };
    Fixture { name, json, truth, data, options }
}

#[track_caller]
fn close(what: &str, got: f64, want: f64, rel: f64) {
    let tol = rel * want.abs().max(1e-300);
    assert!((got - want).abs() <= tol, "{what}: got {got:.15e}, reference {want:.15e} (rel {rel:e})");
}

/// Compares a list of m x m matrices entrywise, relative to the largest entry of the list
/// (tiny late Markov parameters carry the absolute rounding of the large early ones).
#[track_caller]
fn close_list(what: &str, got: &[Mat<f64>], want: &Value, rel: f64) {
    let want: Vec<Mat<f64>> = want.as_array().unwrap().iter().map(matrix).collect();
    assert_eq!(got.len(), want.len(), "{what}: length");
    let scale = want.iter().map(|m| m.norm_max()).fold(0.0, f64::max);
    for (k, (g, w)) in got.iter().zip(&want).enumerate() {
        let diff = (g - w).norm_max();
        assert!(diff <= rel * scale, "{what}[{k}]: got {g:?}, reference {w:?}, diff {diff:e} vs scale {scale:e}");
    }
}

fn identified(fx: &Fixture) -> kfsc_core::IdentifiedModel {
    let views: Vec<MatRef<'_, f64>> = fx.data.iter().map(|m| m.as_ref()).collect();
    identify(&views, &fx.options).unwrap()
}

#[test]
fn noise_form_converts_to_the_reference_innovations_form() {
    for name in ["noise2x3_T4000", "noise2x3_two"] {
        let fx = load(name);
        let ns = &fx.json["noise_system"];
        let noise = NoiseModel::new(
            matrix(&ns["A"]),
            matrix(&ns["C"]),
            matrix(&ns["Q"]),
            matrix(&ns["R"]),
            Some(matrix(&ns["S"])),
        )
        .unwrap();
        let inn = noise.to_innovations().unwrap();
        assert!((inn.k() - fx.truth.k()).norm_max() < 1e-9 * fx.truth.k().norm_max(), "{name}: K");
        assert!((inn.r() - fx.truth.r()).norm_max() < 1e-9 * fx.truth.r().norm_max(), "{name}: R");
    }
}

#[test]
fn identification_matches_the_reference() {
    for name in NAMES {
        let fx = load(name);
        let id = identified(&fx);
        let exp = &fx.json["identified"];
        let m = &id.model;
        close_list(&format!("{name} markov"), &markov_parameters(m.a(), m.c(), m.k(), 10), &exp["markov_CAkK"], REL_ID);
        let r_ref = matrix(&exp["R"]);
        assert!((m.r() - &r_ref).norm_max() <= REL_ID * r_ref.norm_max(), "{name}: R^ {:?} vs {r_ref:?}", m.r());
        let sv_ref: Vec<f64> = exp["singular_values"].as_array().unwrap().iter().map(num).collect();
        assert_eq!(id.singular_values.len(), sv_ref.len(), "{name}: singular value count");
        for (g, w) in id.singular_values.iter().zip(&sv_ref) {
            // Relative to the largest: the smallest are at the rounding floor of the SVD.
            assert!((g - w).abs() <= REL_ID * sv_ref[0], "{name}: singular value {g} vs {w}");
        }
        let mut eig: Vec<(f64, f64)> = eigenvalues(m.a()).unwrap().iter().map(|z| (z.re, z.im)).collect();
        eig.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.total_cmp(&b.1)));
        let eig_ref: Vec<(f64, f64)> =
            exp["eig_A"].as_array().unwrap().iter().map(|p| (num(&p[0]), num(&p[1]))).collect();
        let mut eig_ref_sorted = eig_ref.clone();
        eig_ref_sorted.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.total_cmp(&b.1)));
        for (g, w) in eig.iter().zip(&eig_ref_sorted) {
            assert!((g.0 - w.0).abs() < 1e-7 && (g.1 - w.1).abs() < 1e-7, "{name}: eig {g:?} vs {w:?}");
        }
        close(&format!("{name} rho(A^-K^C^)"), m.rho_closed_loop().unwrap(), num(&exp["rho_A_minus_KC"]), REL_ID);
        assert_eq!(id.samples, fx.data.iter().map(|d| d.nrows()).sum::<usize>());
    }
}

#[test]
fn ce_filter_and_its_exact_error_match_the_reference() {
    for name in NAMES {
        let fx = load(name);
        let id = identified(&fx);
        let exp = &fx.json["ce"];
        let ce = design_ce(&id.model).unwrap();
        assert_eq!(ce.used_riccati, exp["used_riccati"].as_bool().unwrap(), "{name}: used_riccati");
        close(&format!("{name} rho(A^-LC^)"), ce.rho_closed_loop, num(&exp["rho_closed_loop"]), REL_ID);
        let p = &ce.predictor;
        let closed = &p.a - &p.gain * &p.c;
        close_list(
            &format!("{name} CE markov"),
            &markov_parameters(closed.as_ref(), p.c.as_ref(), p.gain.as_ref(), 10),
            &exp["markov_C_AmLC_k_L"],
            REL_ID,
        );
        let s = alignment_from_observability(&fx.truth, id.observability.as_ref()).unwrap();
        let j = evaluate(&fx.truth, &Predictor::Static(ce.predictor.clone()), s.as_ref()).unwrap();
        assert!(j.stable);
        close(&format!("{name} CE J_state"), j.j_state, num(&exp["J_state"]), REL_ID);
        close(&format!("{name} CE J_output"), j.j_output, num(&exp["J_output"]), REL_ID);
    }
}

fn check_robust(fx: &Fixture, exp: &Value, regularization: f64, options: &RobustOptions) {
    let name = fx.name;
    let id = identified(fx);
    let robust = design_robust(&id.model, options).unwrap();
    close(&format!("{name} C_min"), robust.c_min, num(&fx.json["robust"]["C_min"]), REL_SOCP);
    let sol = robust.solution.as_ref().expect("a solution");
    close(&format!("{name} bound used"), sol.regularization, regularization, 1e-8);
    let objective = num(&exp["objective"]);
    if objective < 1e-6 {
        assert!((sol.objective - objective).abs() < 1e-6, "{name}: objective {} vs {objective}", sol.objective);
    } else {
        close(&format!("{name} objective"), sol.objective, objective, REL_SOCP);
    }
    close(&format!("{name} response norm"), sol.response_norm, num(&exp["response_norm"]), REL_SOCP);
    let s = alignment_from_observability(&fx.truth, id.observability.as_ref()).unwrap();
    let j = evaluate(&fx.truth, &robust.predictor, s.as_ref()).unwrap();
    close(&format!("{name} robust J_state"), j.j_state, num(&exp["J_state"]), REL_SOCP);
    close(&format!("{name} robust J_output"), j.j_output, num(&exp["J_output"]), REL_SOCP);
    // The FIR output-prediction coefficients -C^ Phi_v,t (basis-free).
    // (The reference records them for the solve at C, not for a relaxed one.)
    if let Some(reference) = exp.get("fir_markov_Phi_v").filter(|v| !v.is_null()) {
        let coeffs: Vec<Mat<f64>> = sol.responses.phi_v.iter().map(|ph| -1.0 * (id.model.c() * ph)).collect();
        close_list(&format!("{name} -C^ Phi_v"), &coeffs, reference, REL_SOCP);
    }
}

#[test]
fn robust_filter_matches_the_reference() {
    for name in NAMES {
        let fx = load(name);
        let rob = &fx.json["robust"];
        let c = num(&rob["regularization"]);
        let options = RobustOptions {
            regularization: c,
            horizon: rob["horizon"].as_u64().unwrap() as usize,
            ..RobustOptions::default()
        };
        match &rob["relaxed"] {
            Value::Null => {
                assert_eq!(rob["status"].as_str().unwrap(), "Solved", "{name}");
                check_robust(&fx, rob, c, &options);
            }
            relaxed => {
                // Infeasible at C: the relax policy solves at 2 C_min.
                assert!(num(&rob["C_min"]) > c, "{name}: fixture says relaxed but C >= C_min");
                let bound = num(&relaxed["regularization"]);
                check_robust(&fx, relaxed, bound, &options);
                let id = identified(&fx);
                let r = design_robust(&id.model, &options).unwrap();
                assert!(
                    matches!(r.policy_applied, PolicyApplied::Relaxed { bound: b } if (b - bound).abs() < 1e-5 * bound)
                );
                let strict = RobustOptions { on_infeasible: InfeasiblePolicy::Error, ..options.clone() };
                assert!(design_robust(&id.model, &strict).is_err());
            }
        }
    }
}

#[test]
fn riccati_case_robust_beats_ce() {
    // The case to study (issue 3): the identified A^ - K^ C^ is unstable, CE comes from the
    // Riccati path near the unit circle, and the FIR optimum is better.
    let fx = load("paper_T500_riccati");
    let id = identified(&fx);
    let s = alignment_from_observability(&fx.truth, id.observability.as_ref()).unwrap();
    let ce = design_ce(&id.model).unwrap();
    let robust = design_robust(&id.model, &RobustOptions::default()).unwrap();
    let j_ce = evaluate(&fx.truth, &Predictor::Static(ce.predictor), s.as_ref()).unwrap();
    let j_rob = evaluate(&fx.truth, &robust.predictor, s.as_ref()).unwrap();
    assert!(ce.used_riccati && ce.rho_closed_loop > 0.97);
    assert!(j_rob.j_state < j_ce.j_state, "robust {j_rob:?} vs CE {j_ce:?}");
}
