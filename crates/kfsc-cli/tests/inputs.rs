//! The `kfsc` verbs with measured inputs: simulate with `[input]`, identify `--inputs`,
//! design, evaluate, filter; the defaults recorded in the model and the errors of bad input.

mod common;
use common::{bad, kfsc, ok, path, scratch};

use serde_json::Value;

const SYSTEM: &str = r#"
[system]
A = [[0.8, 0.2, 0.0], [0.0, -0.5, 0.0], [0.0, 0.0, 0.3]]
C = [[1.0, 1.0, 1.0]]
K = [[0.5], [-0.3], [0.1]]
R = [[1.0]]
B = [[1.0], [1.0], [1.0]]
D = [[0.4]]
"#;

/// [`SYSTEM`] driven by a unit white input, written to `d/sys.toml`.
fn white_input_spec(d: &std::path::Path) -> String {
    let spec = path(d, "sys.toml");
    std::fs::write(&spec, format!("{SYSTEM}\n[input]\nkind = \"white\"\ncovariance = [[1.0]]\n")).unwrap();
    spec
}

fn read_csv(p: &str) -> Vec<f64> {
    std::fs::read_to_string(p).unwrap().lines().map(|l| l.trim().parse::<f64>().unwrap()).collect()
}

fn write_csv(p: &str, v: &[f64]) {
    std::fs::write(p, v.iter().map(|x| format!("{x:e}\n")).collect::<String>()).unwrap();
}

#[test]
fn the_pipeline_runs_with_inputs_and_applies_the_recorded_means() {
    let d = scratch("inputs_pipeline");
    let spec = white_input_spec(&d);
    let (y, u) = (path(&d, "y.csv"), path(&d, "u.csv"));
    ok(&kfsc(&["simulate", &spec, "--samples", "20000", "--seed", "3", "-o", &y, "--inputs-out", &u]));
    let model = path(&d, "model.json");
    ok(&kfsc(&["identify", &y, "--inputs", &u, "--order", "3", "--past", "8", "--future", "8", "-o", &model]));
    let doc: Value = serde_json::from_str(&std::fs::read_to_string(&model).unwrap()).unwrap();
    // The defaults with inputs are recorded, not silently substituted.
    assert_eq!(doc["inputs"]["detrend"], "mean");
    assert_eq!(doc["inputs"]["refine"], "pem");
    let pem = &doc["inputs"]["refinement"];
    assert!(pem["cost_after"].as_f64().unwrap() <= pem["cost_before"].as_f64().unwrap(), "{pem}");
    assert!(pem["iterations"].as_u64().unwrap() > 0, "{pem}");
    assert_eq!(doc["inputs"]["feedthrough"], true);
    let d_hat = doc["D"][0][0].as_f64().unwrap();
    assert!((d_hat - 0.4).abs() < 0.05, "D^ = {d_hat}");
    let filters = path(&d, "filter.json");
    ok(&kfsc(&["design", &model, "--method", "both", "-o", &filters]));
    let eval: Value = serde_json::from_str(&ok(&kfsc(&["evaluate", &spec, &filters]))).unwrap();
    for r in eval["results"].as_array().unwrap() {
        assert_eq!(r["input"], "white (exact)");
        let j = r["j_state"].as_f64().unwrap();
        assert!(j > 0.0 && j < 0.5, "{r}");
    }
    // Predictions on data shifted by constants are the predictions shifted by the output's
    // constant: the filter applies the means the model recorded.
    let yhat = path(&d, "yhat.csv");
    ok(&kfsc(&["filter", &filters, &y, "--inputs", &u, "-o", &yhat]));
    let (ys, us) = (path(&d, "ys.csv"), path(&d, "us.csv"));
    write_csv(&ys, &read_csv(&y).iter().map(|v| v + 5.0).collect::<Vec<_>>());
    write_csv(&us, &read_csv(&u).iter().map(|v| v - 2.0).collect::<Vec<_>>());
    let (model_s, filters_s, yhat_s) = (path(&d, "model_s.json"), path(&d, "filter_s.json"), path(&d, "yhat_s.csv"));
    ok(&kfsc(&["identify", &ys, "--inputs", &us, "--order", "3", "--past", "8", "--future", "8", "-o", &model_s]));
    ok(&kfsc(&["design", &model_s, "--method", "both", "-o", &filters_s]));
    ok(&kfsc(&["filter", &filters_s, &ys, "--inputs", &us, "-o", &yhat_s]));
    let (a, b) = (read_csv(&yhat), read_csv(&yhat_s));
    let worst = a.iter().zip(&b).map(|(p, q)| (q - p - 5.0).abs()).fold(0.0, f64::max);
    assert!(worst < 1e-6, "largest difference from the shift: {worst:e}");
    // Without the inputs the filter is an error, not an output-only run.
    bad(&kfsc(&["filter", &filters, &y]), 2, "pass them with --inputs");
}

#[test]
fn the_exact_model_has_zero_error_and_a_prbs_input_is_evaluated_exactly_or_on_request_empirically() {
    let d = scratch("inputs_exact");
    let spec = path(&d, "sys.toml");
    std::fs::write(&spec, format!("{SYSTEM}\n[input]\nkind = \"prbs\"\namplitude = 2.0\nperiod = 3\n")).unwrap();
    let model = path(&d, "truth.json");
    std::fs::write(
        &model,
        r#"{"A": [[0.8, 0.2, 0.0], [0.0, -0.5, 0.0], [0.0, 0.0, 0.3]], "C": [[1.0, 1.0, 1.0]],
            "K": [[0.5], [-0.3], [0.1]], "R": [[1.0]], "B": [[1.0], [1.0], [1.0]], "D": [[0.4]], "basis": "true"}"#,
    )
    .unwrap();
    let filters = path(&d, "filter.json");
    ok(&kfsc(&["design", &model, "--method", "ce", "-o", &filters]));
    let eval: Value = serde_json::from_str(&ok(&kfsc(&["evaluate", &spec, &filters]))).unwrap();
    assert_eq!(eval["input"], "prbs (exact, stationary)");
    assert_eq!(eval["evaluation"], "exact");
    assert!(eval["j_state"].as_f64().unwrap() < 1e-9, "{eval}");
    let args = ["evaluate", &spec, &filters, "--samples", "20000", "--empirical"];
    let eval: Value = serde_json::from_str(&ok(&kfsc(&args))).unwrap();
    assert_eq!(eval["input"], "empirical (one simulated run)");
    assert_eq!(eval["evaluation"], "empirical");
    assert!(eval["j_state"].as_f64().unwrap() < 1e-9, "{eval}");
    // A file input is a fixed signal: its J is exact for that signal (zero input part for
    // the exact model), not a simulation, unless --empirical asks.
    let rows: String = (0..300).map(|k| format!("{}\n", ((k * 7919) % 13) as f64 / 6.0 - 1.0)).collect();
    std::fs::write(d.join("u-file.csv"), rows).unwrap();
    let file_spec = path(&d, "sys-file.toml");
    std::fs::write(&file_spec, format!("{SYSTEM}\n[input]\nkind = \"file\"\npath = \"u-file.csv\"\n")).unwrap();
    let eval: Value = serde_json::from_str(&ok(&kfsc(&["evaluate", &file_spec, &filters]))).unwrap();
    assert_eq!(
        (eval["input"].as_str(), eval["evaluation"].as_str()),
        (Some("file (exact, fixed signal)"), Some("exact"))
    );
    assert_eq!(eval["method"], "error_coordinates");
    assert!(eval["j_state"].as_f64().unwrap() < 1e-9, "{eval}");
    // The PRBS the simulation used takes the two levels only.
    let (y, u) = (path(&d, "y.csv"), path(&d, "u.csv"));
    ok(&kfsc(&["simulate", &spec, "--samples", "300", "-o", &y, "--inputs-out", &u]));
    assert!(read_csv(&u).iter().all(|v| v.abs() == 2.0));
}

#[test]
fn bad_inputs_are_clear_errors() {
    let d = scratch("inputs_bad");
    let spec = white_input_spec(&d);
    let (y, u) = (path(&d, "y.csv"), path(&d, "u.csv"));
    ok(&kfsc(&["simulate", &spec, "--samples", "3000", "-o", &y, "--inputs-out", &u]));
    bad(&kfsc(&["identify", &y, "--inputs", &u, &u, "--order", "3"]), 2, "2 input files for 1 output files");
    // --refine none is recorded as such, without a refinement report.
    let none = path(&d, "none.json");
    ok(&kfsc(&["identify", &y, "--inputs", &u, "--order", "3", "--refine", "none", "-o", &none]));
    let doc: Value = serde_json::from_str(&std::fs::read_to_string(&none).unwrap()).unwrap();
    assert_eq!(doc["inputs"]["refine"], "none");
    assert!(doc["inputs"].get("refinement").is_none(), "{doc}");
    bad(&kfsc(&["identify", &y, "--order", "3", "--no-feedthrough"]), 2, "apply to identification with --inputs");
    // --no-balance applies with inputs too (one output here: nothing to balance either way).
    let given: Value =
        serde_json::from_str(&ok(&kfsc(&["identify", &y, "--inputs", &u, "--order", "3", "--no-balance"]))).unwrap();
    assert!(given.get("output_scales").is_none(), "{given}");
    let constant = path(&d, "constant.csv");
    write_csv(&constant, &vec![1.0; 3000]);
    bad(&kfsc(&["identify", &y, "--inputs", &constant, "--order", "3"]), 2, "not persistently exciting of order 10");
    let short = path(&d, "short.csv");
    write_csv(&short, &read_csv(&u)[..2999]);
    bad(&kfsc(&["identify", &y, "--inputs", &short, "--order", "3"]), 2, "`u` has shape 2999 x 1");
    let nan = path(&d, "nan.csv");
    std::fs::write(&nan, "1.0\nnan\n".repeat(1500)).unwrap();
    let out = kfsc(&["identify", &y, "--inputs", &nan, "--order", "3"]);
    assert_eq!(out.status.code(), Some(2), "{}", String::from_utf8_lossy(&out.stderr));
    // No [input] table for a system with B.
    let no_table = path(&d, "no_table.toml");
    std::fs::write(&no_table, SYSTEM).unwrap();
    bad(&kfsc(&["simulate", &no_table, "--samples", "10"]), 2, "no [input] table");
}

#[test]
fn an_unstable_identified_model_records_the_state_sequence_route() {
    // Data of x+ = A x + B u + K e, y = C x + D u + e with a pole at 1.02 (300 samples, a
    // deterministic pseudo-random input and small noise): rho(A^) >= 1, so B, D come from
    // the state-sequence regression and model.json says so; a stable model says "simulation".
    let d = scratch("inputs_unstable");
    let mut state = 12345u64;
    let mut draw = || {
        state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (state >> 11) as f64 / (1u64 << 53) as f64 - 0.5
    };
    let (mut x1, mut x2) = (0.0, 0.0);
    let (mut ys, mut us) = (Vec::new(), Vec::new());
    for _ in 0..300 {
        let (u, e) = (2.0 * draw(), 0.02 * draw());
        ys.push(x1 + x2 + 0.3 * u + e);
        us.push(u);
        (x1, x2) = (1.02 * x1 + 0.1 * x2 + u + 0.6 * e, 0.5 * x2 + u + 0.1 * e);
    }
    let (y, u) = (path(&d, "y.csv"), path(&d, "u.csv"));
    write_csv(&y, &ys);
    write_csv(&u, &us);
    let model = path(&d, "model.json");
    let args = ["identify", &y, "--inputs", &u, "--order", "2", "--past", "4", "--future", "4", "--detrend", "none"];
    ok(&kfsc(&[&args[..], &["-o", &model]].concat()));
    let doc: Value = serde_json::from_str(&std::fs::read_to_string(&model).unwrap()).unwrap();
    assert_eq!(doc["inputs"]["bd_route"], "state_sequence", "{}", doc["inputs"]);
    let d_hat = doc["D"][0][0].as_f64().unwrap();
    assert!((d_hat - 0.3).abs() < 0.02, "D^ = {d_hat}");
    ok(&kfsc(&["design", &model, "--method", "ce", "-o", &path(&d, "filter.json")]));

    let spec = white_input_spec(&d);
    ok(&kfsc(&["simulate", &spec, "--samples", "2000", "--seed", "3", "-o", &y, "--inputs-out", &u]));
    ok(&kfsc(&["identify", &y, "--inputs", &u, "--order", "3", "-o", &model]));
    let doc: Value = serde_json::from_str(&std::fs::read_to_string(&model).unwrap()).unwrap();
    assert_eq!(doc["inputs"]["bd_route"], "simulation", "{}", doc["inputs"]);
}

#[test]
fn forecast_with_inputs_starts_where_the_filter_ends_and_needs_the_future_inputs() {
    let d = scratch("inputs_forecast");
    let spec = white_input_spec(&d);
    let (y, u) = (path(&d, "y.csv"), path(&d, "u.csv"));
    ok(&kfsc(&["simulate", &spec, "--samples", "3006", "--seed", "5", "-o", &y, "--inputs-out", &u]));
    // Shifted by constants, so that the recorded means matter.
    let (ys, us) = (
        read_csv(&y).iter().map(|v| v + 5.0).collect::<Vec<_>>(),
        read_csv(&u).iter().map(|v| v - 2.0).collect::<Vec<_>>(),
    );
    let t = 3000;
    let file = |name: &str, v: &[f64]| {
        let p = path(&d, name);
        write_csv(&p, v);
        p
    };
    let (y_all, u_all) = (file("y_all.csv", &ys), file("u_all.csv", &us));
    let (y_head, u_head, u_next) =
        (file("y_head.csv", &ys[..t]), file("u_head.csv", &us[..t]), file("u_next.csv", &us[t..]));
    let (y_one, u_one) = (file("y_one.csv", &ys[..=t]), file("u_one.csv", &us[..=t]));
    let (model, filters) = (path(&d, "model.json"), path(&d, "filter.json"));
    ok(&kfsc(&["identify", &y_all, "--inputs", &u_all, "--order", "3", "--past", "8", "--future", "8", "-o", &model]));
    ok(&kfsc(&["design", &model, "--method", "ce", "-o", &filters]));
    let text = ok(&kfsc(&["forecast", &filters, &y_head, "--inputs", &u_head, "--future-inputs", &u_next]));
    let rows: Vec<Vec<f64>> =
        text.lines().skip(1).map(|l| l.split(',').map(|f| f.parse().unwrap()).collect()).collect();
    assert_eq!(rows.len(), 6, "h = the future inputs' rows");
    // Step 1 is the filter's one-step prediction of y_T from y_0 .. y_{T-1} and u_0 .. u_T.
    let yhat = path(&d, "yhat.csv");
    ok(&kfsc(&["filter", &filters, &y_one, "--inputs", &u_one, "-o", &yhat]));
    let want = read_csv(&yhat)[t];
    assert!((rows[0][1] - want).abs() < 1e-9 * (1.0 + want.abs()), "forecast {} vs filter {want}", rows[0][1]);
    // The future inputs move the mean: other inputs, another forecast (same bands).
    let u_other = file("u_other.csv", &us[t..].iter().map(|v| v + 3.0).collect::<Vec<_>>());
    let other = ok(&kfsc(&["forecast", &filters, &y_head, "--inputs", &u_head, "--future-inputs", &u_other]));
    let o: Vec<Vec<f64>> = other.lines().skip(1).map(|l| l.split(',').map(|f| f.parse().unwrap()).collect()).collect();
    assert!((o[0][1] - rows[0][1]).abs() > 0.1 && (o[0][2] - rows[0][2]).abs() < 1e-12, "{:?} vs {:?}", o[0], rows[0]);
    // Bad input.
    bad(&kfsc(&["forecast", &filters, &y_head, "--inputs", &u_head, "--steps", "6"]), 2, "--future-inputs");
    bad(&kfsc(&["forecast", &filters, &y_head, "--future-inputs", &u_next]), 2, "pass them with --inputs");
    bad(
        &kfsc(&["forecast", &filters, &y_head, "--inputs", &u_head, "--future-inputs", &u_next, "--steps", "4"]),
        2,
        "expected 4 x 1",
    );
    bad(
        &kfsc(&["forecast", &filters, &y_head, "--inputs", &u_one, "--future-inputs", &u_next]),
        2,
        "expected 3000 x 1",
    );
}
