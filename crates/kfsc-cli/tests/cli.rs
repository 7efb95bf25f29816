//! The `kfsc` binary end to end: the verbs on the paper's example, and every class of bad
//! input (exit 2, a message naming the problem) and algorithmic failure (exit 1).

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use serde_json::Value;

fn kfsc(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_kfsc")).args(args).output().expect("run kfsc")
}

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..").join("..")
}

fn paper_toml() -> String {
    repo().join("examples").join("paper.toml").display().to_string()
}

/// A fresh scratch folder per test.
fn scratch(name: &str) -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR")).join(name);
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn write(dir: &Path, name: &str, text: &str) -> String {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p.display().to_string()
}

#[track_caller]
fn ok(out: &Output) -> String {
    assert!(out.status.success(), "kfsc failed: {}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8(out.stdout.clone()).unwrap()
}

/// Asserts the exit code and that stderr mentions every `needle`.
#[track_caller]
fn fails(out: &Output, code: i32, needles: &[&str]) {
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(code), "stderr: {err}");
    for n in needles {
        assert!(err.contains(n), "stderr should mention {n:?}: {err}");
    }
    assert!(!err.contains("panicked"), "{err}");
}

#[test]
fn identify_design_evaluate_filter_on_the_paper_system() {
    let d = scratch("pipeline");
    let y = d.join("y.csv").display().to_string();
    ok(&kfsc(&["simulate", &paper_toml(), "--samples", "5000", "--seed", "3", "-o", &y]));
    let text = std::fs::read_to_string(&y).unwrap();
    assert_eq!(text.lines().count(), 5000);
    assert!(text.lines().all(|l| l.split(',').count() == 1));

    let model = d.join("model.json").display().to_string();
    ok(&kfsc(&["identify", &y, "--order", "3", "--past", "5", "--future", "5", "-o", &model]));
    let m: Value = serde_json::from_str(&std::fs::read_to_string(&model).unwrap()).unwrap();
    for key in
        ["A", "C", "K", "R", "singular_values", "observability", "past", "future", "weighting", "samples", "columns"]
    {
        assert!(m.get(key).is_some(), "model.json lacks {key}");
    }
    assert_eq!(m["samples"], 5000);
    assert_eq!(m["columns"], 5000 - 10 + 1);

    let filt = d.join("filter.json").display().to_string();
    ok(&kfsc(&["design", &model, "--method", "both", "-o", &filt]));
    let f: Value = serde_json::from_str(&std::fs::read_to_string(&filt).unwrap()).unwrap();
    let kinds: Vec<&str> = f["filters"].as_array().unwrap().iter().map(|x| x["kind"].as_str().unwrap()).collect();
    assert_eq!(kinds, ["ce", "robust"]);
    let robust = &f["filters"][1];
    for key in ["phi_v", "phi_w", "objective", "response_norm", "c_min", "status", "policy_applied", "model"] {
        assert!(robust.get(key).is_some(), "robust filter lacks {key}");
    }

    let eval: Value = serde_json::from_str(&ok(&kfsc(&["evaluate", &paper_toml(), &filt]))).unwrap();
    let results = eval["results"].as_array().unwrap();
    assert_eq!(results.len(), 2);
    for r in results {
        let j = r["j_state"].as_f64().unwrap();
        assert!(r["stable"].as_bool().unwrap() && j > 0.0 && j < 2.0, "{r}");
    }

    let ce_only = d.join("ce.json").display().to_string();
    ok(&kfsc(&["design", &model, "--method", "ce", "-o", &ce_only]));
    let single: Value = serde_json::from_str(&ok(&kfsc(&["evaluate", &paper_toml(), &ce_only]))).unwrap();
    assert_eq!(single["j_state"], results[0]["j_state"]);

    let pred = d.join("pred.csv").display().to_string();
    ok(&kfsc(&["filter", &filt, &y, "--kind", "robust", "-o", &pred]));
    let p = std::fs::read_to_string(&pred).unwrap();
    assert_eq!(p.lines().count(), 5000);
    assert_eq!(p.lines().next().unwrap().parse::<f64>().unwrap(), 0.0, "y^_0 is the prior mean");
}

#[test]
fn inspect_converts_noise_form() {
    let out = ok(&kfsc(&["inspect", &repo().join("examples").join("noise2x3.toml").display().to_string()]));
    let v: Value = serde_json::from_str(&out).unwrap();
    assert_eq!(v["n"], 3);
    assert_eq!(v["m"], 2);
    assert!(v["rho_A_minus_KC"].as_f64().unwrap() < 1.0);
    assert_eq!(v["observable"], true);
}

#[test]
fn identify_auto_order_reports_its_choice() {
    let d = scratch("auto");
    let y = d.join("y.csv").display().to_string();
    ok(&kfsc(&["simulate", &paper_toml(), "--samples", "20000", "--seed", "1", "-o", &y]));
    let out = kfsc(&["identify", &y, "--order", "auto", "--past", "10", "--future", "10"]);
    let m: Value = serde_json::from_str(&ok(&out)).unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("singular values"), "{err}");
    assert_eq!(m["order_selection"]["order"], m["A"].as_array().unwrap().len());
}

/// Two outputs 1e-3 apart: identified balanced (the factors recorded in the model file and
/// named on stderr), the outputs as given with `--no-balance`; and the balanced model is
/// the one from the data rescaled by the recorded factors, balancing off, mapped back.
#[test]
fn outputs_in_units_far_apart_are_balanced() {
    let d = scratch("balance");
    let y = d.join("y.csv").display().to_string();
    let noise2x3 = repo().join("examples").join("noise2x3.toml").display().to_string();
    ok(&kfsc(&["simulate", &noise2x3, "--samples", "2000", "--seed", "7", "-o", &y]));
    let rows: Vec<Vec<f64>> = std::fs::read_to_string(&y)
        .unwrap()
        .lines()
        .map(|l| l.split(',').map(|v| v.parse().unwrap()).collect())
        .collect();
    let scaled = |units: [f64; 2]| -> String {
        rows.iter().map(|r| format!("{:e},{:e}\n", r[0] * units[0], r[1] * units[1])).collect()
    };
    let far = write(&d, "far.csv", &scaled([1.0, 1e-3]));
    let out = kfsc(&["identify", &far, "--order", "3", "--refine", "none"]);
    let m: Value = serde_json::from_str(&ok(&out)).unwrap();
    assert_eq!(m["output_scales"], serde_json::json!([1.0, 1024.0]));
    assert!(String::from_utf8_lossy(&out.stderr).contains("balanced by"), "{}", String::from_utf8_lossy(&out.stderr));
    let given: Value =
        serde_json::from_str(&ok(&kfsc(&["identify", &far, "--order", "3", "--refine", "none", "--no-balance"])))
            .unwrap();
    assert!(given.get("output_scales").is_none(), "{given}");
    let rescaled = write(&d, "rescaled.csv", &scaled([1.0, 1e-3 * 1024.0]));
    let plain: Value =
        serde_json::from_str(&ok(&kfsc(&["identify", &rescaled, "--order", "3", "--refine", "none", "--no-balance"])))
            .unwrap();
    let c = |v: &Value, i: usize, j: usize| v["C"][i][j].as_f64().unwrap();
    for j in 0..3 {
        assert_eq!(c(&m, 0, j), c(&plain, 0, j));
        assert_eq!(c(&m, 1, j), c(&plain, 1, j) / 1024.0);
    }
    assert_eq!(m["A"], plain["A"]);
    // A recorded-data run reports the factors too.
    let out = d.join("run").display().to_string();
    ok(&kfsc(&["run", "--data", &far, "--order", "3", "--out", &out]));
    let report: Value =
        serde_json::from_str(&std::fs::read_to_string(d.join("run").join("report.json")).unwrap()).unwrap();
    assert_eq!(report["output_scales"], serde_json::json!([1.0, 1024.0]), "{report}");
}

#[test]
fn several_trajectories_are_one_identification() {
    let d = scratch("multi");
    let a = d.join("a.csv").display().to_string();
    let b = d.join("b.csv").display().to_string();
    ok(&kfsc(&["simulate", &paper_toml(), "--samples", "1500", "--seed", "1", "-o", &a]));
    ok(&kfsc(&["simulate", &paper_toml(), "--samples", "2500", "--seed", "2", "-o", &b]));
    let m: Value = serde_json::from_str(&ok(&kfsc(&["identify", &a, &b, "--order", "3"]))).unwrap();
    assert_eq!(m["samples"], 4000);
    assert_eq!(m["columns"], 4000 - 2 * 9);
}

#[test]
fn bad_input_exits_2_naming_the_problem() {
    let d = scratch("bad");
    // Malformed TOML.
    let p = write(&d, "broken.toml", "[system\nA = 1");
    fails(&kfsc(&["inspect", &p]), 2, &["broken.toml"]);
    // Unknown key, with its name.
    let p = write(&d, "unknown.toml", "[system]\nA = [[0.5]]\nC = [[1.0]]\nK = [[0.1]]\nR = [[1.0]]\nfoo = 1\n");
    fails(&kfsc(&["inspect", &p]), 2, &["unknown.toml", "foo"]);
    // Wrong matrix shape.
    let p = write(&d, "shape.toml", "[system]\nA = [[0.5]]\nC = [[1.0]]\nK = [[0.1, 0.2]]\nR = [[1.0]]\n");
    fails(&kfsc(&["inspect", &p]), 2, &["shape.toml", "system.K", "1 x 1"]);
    // Non-PD R.
    let p = write(&d, "r.toml", "[system]\nA = [[0.5]]\nC = [[1.0]]\nK = [[0.1]]\nR = [[-1.0]]\n");
    fails(&kfsc(&["inspect", &p]), 2, &["system.R", "positive definite"]);
    // Infinite data (NaN is a missing value since issue 15; too few complete windows then).
    let y = write(&d, "inf.csv", "y\n1.0\ninf\n2.0\n");
    fails(&kfsc(&["identify", &y, "--order", "1"]), 2, &["inf.csv", "line 3"]);
    let y = write(&d, "nan.csv", "y\n1.0\nnan\n2.0\n");
    fails(&kfsc(&["identify", &y, "--order", "1"]), 2, &["nan.csv", "too few complete windows"]);
    let y = write(&d, "text.csv", "1.0\nabc\n");
    fails(&kfsc(&["identify", &y, "--order", "1"]), 2, &["text.csv", "line 2", "abc"]);
    // Too few samples for the horizons.
    let rows: String = (0..12).map(|k| format!("{}\n", (k as f64).sin())).collect();
    let y = write(&d, "short.csv", &rows);
    fails(&kfsc(&["identify", &y, "--order", "2"]), 2, &["short.csv", "too few samples"]);
    // Order too large for the horizons.
    let rows: String = (0..500).map(|k| format!("{}\n", (k as f64 * 0.3).sin() + (k as f64 * 0.05).cos())).collect();
    let y = write(&d, "ok.csv", &rows);
    fails(&kfsc(&["identify", &y, "--order", "9", "--past", "5", "--future", "5"]), 2, &["order n = 9"]);
    fails(&kfsc(&["identify", &y, "--order", "three"]), 2, &["order"]);
    // Zero data: singular covariance.
    let zeros: String = (0..100).map(|_| "0\n").collect();
    let y = write(&d, "zero.csv", &zeros);
    fails(&kfsc(&["identify", &y, "--order", "1"]), 2, &["singular"]);
    // Missing file, ragged rows, a bad model file, a bad option.
    fails(&kfsc(&["inspect", "/nonexistent/spec.toml"]), 2, &["/nonexistent/spec.toml"]);
    let y = write(&d, "ragged.csv", "1,2\n3\n");
    fails(&kfsc(&["identify", &y, "--order", "1"]), 2, &["ragged.csv", "line 2"]);
    let m = write(&d, "model.json", "{\"A\": [[0.5]], \"C\": [[1.0]], \"K\": [[0.1]]}");
    fails(&kfsc(&["design", &m]), 2, &["model.json", "R"]);
    let m = write(&d, "good.json", "{\"A\": [[0.5]], \"C\": [[1.0]], \"K\": [[0.1]], \"R\": [[1.0]]}");
    fails(&kfsc(&["design", &m, "--method", "robust", "--relax-factor", "0.5"]), 2, &["relax_factor"]);
    fails(&kfsc(&["simulate", &paper_toml(), "--samples", "-5"]), 2, &["samples"]);
}

#[test]
fn algorithmic_failures_exit_1() {
    let d = scratch("fail");
    // A^ - K^ C^ = 1: an eigenvalue on the unit circle, no stabilizing Riccati solution.
    let m = write(&d, "circle.json", "{\"A\": [[2.0]], \"C\": [[1.0]], \"K\": [[1.0]], \"R\": [[1.0]]}");
    fails(&kfsc(&["design", &m]), 1, &["no stabilizing Riccati solution", "modulus"]);
    // C below C_min with the error policy: the message gives C_min.
    let m = write(
        &d,
        "model.json",
        "{\"A\": [[0.8, 1.0, 0.0], [0.0, 0.9, 1.0], [0.0, 0.0, 0.9]], \"C\": [[1.0, 0.0, 0.0]], \
         \"K\": [[1.532], [0.9401], [0.1923]], \"R\": [[10.6414]]}",
    );
    fails(
        &kfsc(&["design", &m, "--method", "robust", "--regularization", "0.5", "--on-infeasible", "error"]),
        1,
        &["C_min"],
    );
    // A horizon below the observability index: an error under every policy.
    for policy in ["error", "relax", "ce"] {
        fails(
            &kfsc(&["design", &m, "--method", "robust", "--horizon", "2", "--on-infeasible", policy]),
            1,
            &["horizon 2 too short"],
        );
    }
}

#[test]
fn unstable_truth_evaluates_to_inf() {
    let d = scratch("inf");
    let spec = write(&d, "unstable.toml", "[system]\nA = [[1.0]]\nC = [[1.0]]\nK = [[0.5]]\nR = [[1.0]]\n");
    let m =
        write(&d, "m.json", "{\"A\": [[0.9]], \"C\": [[1.0]], \"K\": [[0.5]], \"R\": [[1.0]], \"basis\": \"true\"}");
    let f = d.join("f.json").display().to_string();
    ok(&kfsc(&["design", &m, "-o", &f]));
    let v: Value = serde_json::from_str(&ok(&kfsc(&["evaluate", &spec, &f]))).unwrap();
    assert_eq!(v["j_state"], "inf");
    assert_eq!(v["j_output"], "inf");
    assert_eq!(v["stable"], false);
}

#[test]
fn design_solvers_agree_and_clarabel_is_refused_when_too_large() {
    let d = scratch("solvers");
    // The paper's true system (Sec. 6) in innovations form, as a model file.
    let m = write(
        &d,
        "paper.json",
        r#"{"A": [[0.8, 1.0, 0.0], [0.0, 0.9, 1.0], [0.0, 0.0, 0.9]], "C": [[1.0, 0.0, 0.0]],
            "K": [[1.532], [0.9401], [0.1923]], "R": [[1.0]]}"#,
    );
    // C = 4.8 is just above C_min (about 4.79 at T = 30): the bound is active.
    let design = |solver: &str| -> Value {
        let args = ["design", &m, "--method", "robust", "--regularization", "4.8", "--solver", solver];
        serde_json::from_str(&ok(&kfsc(&args))).unwrap()
    };
    let (s, c) = (design("structured"), design("clarabel"));
    let (os, oc) = (s["objective"].as_f64().unwrap(), c["objective"].as_f64().unwrap());
    assert!((os - oc).abs() <= 1e-6 * os, "structured {os} vs clarabel {oc}");
    assert!(c["response_norm"].as_f64().unwrap() <= 4.8 * (1.0 + 1e-9));
    assert_eq!(s["c_min"], c["c_min"]);
    assert_eq!((s["solver"].as_str(), c["solver"].as_str()), (Some("structured"), Some("clarabel")));
    assert!(["solved", "almost_solved"].contains(&c["status"].as_str().unwrap()), "{}", c["status"]);
    // The default is the structured solver.
    let default: Value =
        serde_json::from_str(&ok(&kfsc(&["design", &m, "--method", "robust", "--regularization", "4.8"]))).unwrap();
    assert_eq!(default["objective"], s["objective"]);
    // Bad input exits 2 naming the problem.
    fails(&kfsc(&["design", &m, "--method", "robust", "--solver", "ipm"]), 2, &["--solver", "clarabel"]);
    fails(&kfsc(&["design", &m, "--solver", "clarabel"]), 2, &["--solver", "--method ce"]);
    // 3 (3 + 1) 20000 = 240000 response entries: above Clarabel's limit, refused before building.
    let big = ["design", &m, "--method", "robust", "--horizon", "20000", "--solver", "clarabel"];
    fails(&kfsc(&big), 2, &["solver", "structured", "200000"]);
}

#[test]
fn identify_says_when_the_order_is_above_what_the_record_supports() {
    // 2000 samples of the paper's system at order 6 with p = f = 10: 166 counted output values
    // per parameter, but more than one state above the order the canonical correlations
    // support, so --refine auto keeps the subspace estimate and says why.
    let d = scratch("auto_refine_order");
    let y = d.join("y.csv").display().to_string();
    ok(&kfsc(&["simulate", &paper_toml(), "--samples", "2000", "--seed", "3", "-o", &y]));
    let horizons = ["--past", "10", "--future", "10"];
    let chosen: Value = serde_json::from_str(&ok(&kfsc(
        &[&["identify", &y, "--order", "auto", "--refine", "none"][..], &horizons].concat(),
    )))
    .unwrap();
    let a = chosen["order_selection"]["order"].as_u64().unwrap();
    assert!(a + 1 < 6, "order auto chose {a}");
    let out = kfsc(&[&["identify", &y, "--order", "6"][..], &horizons].concat());
    let doc: Value = serde_json::from_str(&ok(&out)).unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    let why = format!("not refined (order 6 is more than 1 above the order {a} the canonical correlations support");
    assert!(err.contains(&why), "{err}");
    assert_eq!((doc["refine"].as_str(), doc["auto_refine"]["supported_order"].as_u64()), (Some("none"), Some(a)));
    assert_eq!(doc["auto_refine"]["refined"].as_bool(), Some(false));
}

#[test]
fn identify_says_when_the_default_auto_refinement_does_not_refine() {
    // 500 samples of the paper's system: 82.5 counted output values per free parameter, below
    // the 100 that --refine auto (the default) needs; the model is --refine none's.
    let d = scratch("auto_refine");
    let y = d.join("y.csv").display().to_string();
    ok(&kfsc(&["simulate", &paper_toml(), "--samples", "500", "--seed", "3", "-o", &y]));
    let out = kfsc(&["identify", &y, "--order", "3"]);
    let auto = ok(&out);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("--refine auto: not refined (82 counted output values per free parameter, below 100"),
        "{err}"
    );
    let doc: Value = serde_json::from_str(&auto).unwrap();
    assert_eq!((doc["refine"].as_str(), doc["auto_refine"]["refined"].as_bool()), (Some("none"), Some(false)));
    assert_eq!(doc["auto_refine"]["samples_per_parameter"].as_f64(), Some(495.0 / 6.0));
    assert!(doc["auto_refine"].get("supported_order").is_none(), "no order test below the threshold");
    let none: Value = serde_json::from_str(&ok(&kfsc(&["identify", &y, "--order", "3", "--refine", "none"]))).unwrap();
    assert_eq!((&doc["A"], &doc["K"], &doc["R"]), (&none["A"], &none["K"], &none["R"]));
    assert!(none.get("auto_refine").is_none() && none["refine"] == "none");
    let pem = kfsc(&["identify", &y, "--order", "3", "--refine", "pem"]);
    assert!(String::from_utf8_lossy(&pem.stderr).contains("--refine pem:"));
    let pem: Value = serde_json::from_str(&ok(&pem)).unwrap();
    assert!(pem["A"] != doc["A"] && pem["refine"] == "pem");
    // The file reads back (design accepts the new keys).
    let model = d.join("model.json").display().to_string();
    std::fs::write(&model, &auto).unwrap();
    ok(&kfsc(&["design", &model, "--method", "ce"]));
    fails(&kfsc(&["identify", &y, "--order", "3", "--refine", "lm"]), 2, &["auto"]);
}
