use faer::Mat;

use super::*;
use crate::identify::{NoiseRoute, Refine};
use crate::model::SystemModel;
use crate::sls::SlsSolver;

fn sys(k: Option<Rows>, q: Option<Rows>) -> SystemSpec {
    SystemSpec {
        a: vec![vec![0.5]],
        c: vec![vec![1.0]],
        k,
        r: vec![vec![1.0]],
        q,
        s: None,
        allow_unstable: false,
        b: None,
        d: None,
    }
}

#[test]
fn forms_are_told_apart_and_mixed_forms_rejected() {
    assert!(matches!(sys(Some(vec![vec![0.1]]), None).to_model(), Ok(SystemModel::Innovations(_))));
    assert!(matches!(sys(None, Some(vec![vec![0.1]])).to_model(), Ok(SystemModel::Noise(_))));
    let e = sys(Some(vec![vec![0.1]]), Some(vec![vec![0.1]])).to_model().unwrap_err();
    assert!(e.to_string().contains("system.K"), "{e}");
    let e = sys(None, None).to_model().unwrap_err();
    assert!(e.to_string().contains("system.K"), "{e}");
}

#[test]
fn errors_name_the_key() {
    let mut s = sys(Some(vec![vec![0.1, 0.2]]), None);
    let e = s.to_model().unwrap_err();
    assert!(e.to_string().contains("system.K"), "{e}");
    s.k = Some(vec![vec![0.1]]);
    s.r = vec![vec![-1.0]];
    let e = s.to_model().unwrap_err();
    assert!(e.to_string().contains("system.R"), "{e}");
    let id = IdentificationSpec { weighting: "pca".into(), ..Default::default() };
    let e = id.to_options(Some(3)).unwrap_err();
    assert!(e.to_string().contains("identification.weighting"), "{e}");
    let rb = RobustSpec { on_infeasible: "ignore".into(), ..Default::default() };
    assert!(rb.to_options().unwrap_err().to_string().contains("robust.on_infeasible"));
    let rb = RobustSpec { solver: "ipm".into(), ..Default::default() };
    let e = rb.to_options().unwrap_err().to_string();
    assert!(e.contains("robust.solver") && e.contains("clarabel"), "{e}");
    let rb = RobustSpec { solver: "clarabel".into(), ..Default::default() };
    assert_eq!(rb.to_options().unwrap().0.solver, SlsSolver::Clarabel);
    assert_eq!(RobustSpec::default().to_options().unwrap().0.solver, SlsSolver::Structured);
}

fn swept(sweep: &[(&str, Vec<SweepValue>)]) -> Spec {
    Spec {
        system: Some(sys(Some(vec![vec![0.1]]), None)),
        sweep: sweep.iter().map(|(k, v)| (k.to_string(), v.clone())).collect(),
        ..Default::default()
    }
}

#[test]
fn a_sweep_is_the_cartesian_product_last_key_fastest() {
    use SweepValue::Number as N;
    let s = swept(&[
        ("robust.regularization", vec![N(2.0), N(5.0), N(10.0)]),
        ("identification.past", vec![N(5.0), N(10.0)]),
    ]);
    s.validate().unwrap();
    let pts = s.sweep_points();
    assert_eq!(pts.len(), 6);
    // Keys sorted: identification.past, then robust.regularization (fastest).
    assert_eq!(pts[0]["identification.past"], N(5.0));
    assert_eq!(pts[1]["robust.regularization"], N(5.0));
    assert_eq!(pts[3]["identification.past"], N(10.0));
    let at = s.at_point(&pts[5]).unwrap();
    assert_eq!((at.identification.past, at.robust.regularization.clone()), (10, RegularizationSpec::Value(10.0)));
    assert!(at.sweep.is_empty());
    assert_eq!(Spec::default().sweep_points(), vec![SweepPoint::new()]);
}

#[test]
fn sweep_errors_name_the_key() {
    use SweepValue::{Number as N, Text as T};
    let e = |s: Spec| s.validate().unwrap_err().to_string();
    let msg = e(swept(&[("robust.regularisation", vec![N(2.0)])]));
    assert!(msg.contains("sweep.robust.regularisation") && msg.contains("robust.regularization"), "{msg}");
    let msg = e(swept(&[("identification.past", vec![])]));
    assert!(msg.contains("sweep.identification.past"), "{msg}");
    let msg = e(swept(&[("robust.horizon", vec![N(30.0), T("long".into())])]));
    assert!(msg.contains("sweep.robust.horizon") && msg.contains("whole number"), "{msg}");
    let msg = e(swept(&[("identification.future", vec![N(2.5)])]));
    assert!(msg.contains("sweep.identification.future"), "{msg}");
    let msg = e(swept(&[("robust.relax_factor", vec![T("big".into())])]));
    assert!(msg.contains("sweep.robust.relax_factor") && msg.contains("a number"), "{msg}");
    // A value of the right kind but out of range fails the point's own validation.
    let msg = e(swept(&[("identification.past", vec![N(0.0)])]));
    assert!(msg.contains("sweep.identification.past"), "{msg}");
    let msg = e(swept(&[("robust.regularization", vec![T("x".into())])]));
    assert!(msg.contains("sweep.robust.regularization"), "{msg}");
    swept(&[("robust.regularization", vec![N(5.0), T("auto".into())])]).validate().unwrap();
}

#[test]
fn noise_route_and_refinement_keys() {
    let d = IdentificationSpec::default().to_options(Some(3)).unwrap();
    assert_eq!((d.noise, d.refine), (NoiseRoute::Covariance, Refine::Auto));
    let paper = IdentificationSpec { noise: "algorithm1".into(), refine: "none".into(), ..Default::default() };
    let o = paper.to_options(Some(3)).unwrap();
    assert_eq!((o.noise, o.refine), (NoiseRoute::Algorithm1, Refine::None));
    for (spec, key) in [
        (IdentificationSpec { noise: "n4sid".into(), ..Default::default() }, "identification.noise"),
        (IdentificationSpec { refine: "lm".into(), ..Default::default() }, "identification.refine"),
    ] {
        let e = spec.to_options(Some(3)).unwrap_err();
        assert!(e.to_string().contains(key), "{e}");
    }
}

#[test]
fn system_inputs_and_the_input_table() {
    let spec: Spec = toml_like(
        r#"{"system": {"A": [[0.5]], "C": [[1.0]], "K": [[0.3]], "R": [[1.0]], "B": [[2.0]]},
            "input": {"kind": "prbs", "amplitude": 2.0, "period": 4}}"#,
    );
    let model = spec.system.as_ref().unwrap().to_model().unwrap();
    assert_eq!(model.inputs(), 1);
    let u = spec.input.as_ref().unwrap().generate(100, 1, 5).unwrap();
    assert!(u.col(0).iter().all(|v| v.abs() == 2.0));
    let white: Spec = toml_like(r#"{"input": {"kind": "white", "covariance": [[1.0, 0.0], [0.0, 1.0]]}}"#);
    let e = white.input.as_ref().unwrap().generate(10, 1, 0).unwrap_err();
    assert!(e.to_string().contains("input.covariance"), "{e}");
    let file: Spec = toml_like(r#"{"input": {"kind": "file", "path": "u.csv"}}"#);
    assert!(file.input.as_ref().unwrap().generate(10, 1, 0).is_err());
    let bad = serde_json::from_str::<Spec>(r#"{"input": {"kind": "sine"}}"#);
    assert!(bad.is_err());
    // An attached file gives its first rows; a short one names input.path.
    let mut attached = file.input.clone().unwrap();
    attached.attach_signal(Mat::from_fn(20, 1, |i, _| i as f64)).unwrap();
    assert_eq!(attached.generate(10, 1, 0).unwrap(), Mat::from_fn(10, 1, |i, _| i as f64));
    let e = attached.generate(30, 1, 0).unwrap_err();
    assert!(e.to_string().contains("input.path") && e.to_string().contains("20 rows"), "{e}");
    // The Monte Carlo experiment runs a PRBS input (issue 14), but it refuses the default
    // guarantees = true with any input rather than report bounds that do not apply.
    let e = crate::experiment::plan::plan(&spec).unwrap_err();
    assert!(e.to_string().contains("experiment.guarantees"), "{e}");
    let d_only: Spec =
        toml_like(r#"{"system": {"A": [[0.5]], "C": [[1.0]], "K": [[0.3]], "R": [[1.0]], "D": [[2.0]]}}"#);
    let e = d_only.system.as_ref().unwrap().to_model().unwrap_err();
    assert!(e.to_string().contains("system.D"), "{e}");
}

#[test]
fn data_input_keys_and_the_feedthrough_and_detrend_keys() {
    let e = |json: &str| toml_like(json).validate().unwrap_err().to_string();
    let id = r#""identification": {"order": 2, "refine": "none""#;
    let ok = |json: &str| toml_like(json).validate().unwrap();
    ok(&format!(r#"{{"data": {{"path": "y.csv", "inputs": "u.csv"}}, {id}, "feedthrough": false}}}}"#));
    ok(&format!(r#"{{"data": {{"path": "y.csv", "input_columns": [1, "u"]}}, {id}, "detrend": "none"}}}}"#));
    for (json, needle) in [
        (r#"{"data": {"path": "y.csv", "inputs": "u.csv", "input_columns": [1]}}"#.to_string(), "data.input_columns"),
        (r#"{"data": {"path": "y.csv", "input_columns": []}}"#.to_string(), "data.input_columns"),
        (r#"{"data": {"path": "y.csv", "input_columns": [1, 1]}}"#.to_string(), "1 twice"),
        (r#"{"data": {"path": "y.csv", "input_columns": ["u", "u"]}}"#.to_string(), "\"u\" twice"),
        (format!(r#"{{"data": {{"path": "y.csv"}}, {id}, "feedthrough": true}}}}"#), "identification.feedthrough"),
        (format!(r#"{{"data": {{"path": "y.csv"}}, {id}, "detrend": "mean"}}}}"#), "identification.detrend"),
        (
            format!(r#"{{"data": {{"path": "y.csv", "inputs": "u.csv"}}, {id}, "detrend": "linear"}}}}"#),
            "identification.detrend",
        ),
        (
            r#"{"data": {"path": "y.csv", "inputs": "u.csv"}, "input": {"kind": "file", "path": "u.csv"},
                "identification": {"order": 2}}"#
                .into(),
            "`input`",
        ),
        (
            r#"{"system": {"A": [[0.5]], "C": [[1.0]], "K": [[0.3]], "R": [[1.0]]},
                "identification": {"feedthrough": false}}"#
                .into(),
            "identification.feedthrough",
        ),
        (
            r#"{"system": {"A": [[0.5]], "C": [[1.0]], "K": [[0.3]], "R": [[1.0]], "B": [[1.0]]},
                "identification": {"detrend": "mean"}}"#
                .into(),
            "identification.detrend",
        ),
    ] {
        let msg = e(&json);
        assert!(msg.contains(needle), "{json}: {msg}");
    }
    // Absent keys are not serialized: output-only specs (and their hashes) are unchanged.
    let text = serde_json::to_string(&Spec::default()).unwrap();
    assert!(!text.contains("feedthrough") && !text.contains("detrend") && !text.contains("input"), "{text}");
    assert!(!text.contains("balance"), "{text}");
    // balance_outputs is read (default on), with or without an input.
    ok(&format!(r#"{{"data": {{"path": "y.csv"}}, {id}, "balance_outputs": false}}}}"#));
    ok(&format!(r#"{{"data": {{"path": "y.csv", "inputs": "u.csv"}}, {id}, "balance_outputs": false}}}}"#));
    let spec: Spec = toml_like(&format!(r#"{{"data": {{"path": "y.csv"}}, {id}, "balance_outputs": false}}}}"#));
    assert!(!spec.identification.to_options(None).unwrap().balance_outputs);
    assert!(
        IdentificationSpec { order: Some(OrderSpec::Fixed(2)), ..Default::default() }
            .to_options(None)
            .unwrap()
            .balance_outputs
    );
    let data: Spec = toml_like(r#"{"data": {"path": "y.csv"}}"#);
    assert_eq!(serde_json::to_string(&data.data).unwrap(), r#"{"path":"y.csv","train_fraction":0.7}"#);
    // The defaults: D estimated, the given default detrend.
    let o = IdentificationSpec::default().input_options(Detrend::Mean, true, "").unwrap();
    assert_eq!((o.feedthrough, o.detrend, o.initial_state), (true, Detrend::Mean, true));
    let off = IdentificationSpec { feedthrough: Some(false), detrend: Some("none".into()), ..Default::default() };
    let o = off.input_options(Detrend::Mean, true, "").unwrap();
    assert_eq!((o.feedthrough, o.detrend), (false, Detrend::None));
}

fn toml_like(json: &str) -> Spec {
    serde_json::from_str(json).unwrap()
}

#[test]
fn an_undetectable_noise_form_is_an_invalid_system_c() {
    // rho(A) = 1.5 unseen by C: no Kalman filter. A spec's system is its input, so the key is
    // named (a fuzzing find: check and inspect reported an algorithmic failure, exit 1).
    let spec = Spec {
        system: Some(SystemSpec {
            a: vec![vec![1.5, 0.0], vec![0.0, 0.3]],
            c: vec![vec![0.0, 1.0]],
            k: None,
            r: vec![vec![1.0]],
            q: Some(vec![vec![1.0, 0.0], vec![0.0, 1.0]]),
            s: None,
            allow_unstable: true,
            b: None,
            d: None,
        }),
        ..Spec::default()
    };
    match spec.validate() {
        Err(Error::InvalidOption { name, value, .. }) => {
            assert_eq!(name, "system.C");
            assert!(value.contains("not detectable"), "{value}");
        }
        other => panic!("{other:?}"),
    }
}
