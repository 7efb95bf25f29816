//! `kfsc run` on a recorded input-output record (docs/run.md, "Recorded data"): `[data]
//! inputs = "u.csv"`, `input_columns = [...]` and `--data y.csv --inputs u.csv` give the same
//! run; the held-out CE error is that of the true Kalman predictor on the same samples (the
//! optimum) and far below an output-only run's; offsets are removed (`detrend`);
//! `feedthrough = false` gives `D = 0`; every bad
//! input exits 2 naming the key.

use std::path::Path;

use serde_json::Value;

mod common;
use common::{bad, kfsc, ok, path, scratch};

fn example() -> String {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../examples/inputs.toml").display().to_string()
}

/// The identification keys of every spec here: identification with inputs has no PEM yet.
const ID: &str = "[identification]\norder = 3\npast = 8\nfuture = 8\nrefine = \"none\"\n";

fn column(p: &Path) -> Vec<f64> {
    std::fs::read_to_string(p).unwrap().lines().map(|l| l.trim().parse().unwrap()).collect()
}

fn report(dir: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("report.json")).unwrap()).unwrap()
}

fn total(rep: &Value, who: &str) -> f64 {
    rep[who]["mse"]["total"].as_f64().unwrap()
}

/// Writes `spec` into `dir/name` and runs it into `dir/out-name`; the report.
fn run_spec(dir: &Path, name: &str, spec: &str) -> Value {
    std::fs::write(dir.join(name), spec).unwrap();
    let out = path(dir, &format!("out-{name}"));
    ok(&kfsc(&["run", &path(dir, name), "--out", &out]));
    report(Path::new(&out))
}

/// The held-out mean square one-step error of the true Kalman predictor of
/// examples/inputs.toml, `x+ = A x + B u + K (y - C x - D u)` from `x = 0`.
fn truth_mse(y: &[f64], u: &[f64], from: usize) -> f64 {
    let a = [[0.8, 0.2, 0.0], [0.0, -0.5, 0.0], [0.0, 0.0, 0.3]];
    let (b, k, d) = ([1.0, 1.0, 1.0], [0.5, -0.3, 0.1], 0.4);
    let mut x = [0.0; 3];
    let mut sum = 0.0;
    for t in 0..y.len() {
        let e = y[t] - x.iter().sum::<f64>() - d * u[t];
        if t >= from {
            sum += e * e;
        }
        x = std::array::from_fn(|i| (0..3).map(|j| a[i][j] * x[j]).sum::<f64>() + b[i] * u[t] + k[i] * e);
    }
    sum / (y.len() - from) as f64
}

/// `y.csv`, `u.csv` (5000 samples of examples/inputs.toml, PRBS input) and `yu.csv` (both,
/// header `y,u`) in `dir`; the values.
fn record(dir: &Path) -> (Vec<f64>, Vec<f64>) {
    ok(&kfsc(&[
        "simulate",
        &example(),
        "--samples",
        "5000",
        "--seed",
        "1",
        "-o",
        &path(dir, "y.csv"),
        "--inputs-out",
        &path(dir, "u.csv"),
    ]));
    let (y, u) = (column(&dir.join("y.csv")), column(&dir.join("u.csv")));
    let text: String = y.iter().zip(&u).map(|(y, u)| format!("{y},{u}\n")).collect();
    std::fs::write(dir.join("yu.csv"), format!("y,u\n{text}")).unwrap();
    std::fs::write(dir.join("yu-plain.csv"), text).unwrap();
    (y, u)
}

#[test]
fn a_recorded_input_gives_the_optimal_held_out_error_by_file_column_or_flag() {
    let dir = scratch("data_inputs_runs");
    let (y, u) = record(&dir);
    let by_file = run_spec(&dir, "file.toml", &format!("[data]\npath = \"y.csv\"\ninputs = \"u.csv\"\n{ID}"));
    let (train, held) = (by_file["train"].as_u64().unwrap() as usize, by_file["held_out"].as_u64().unwrap());
    assert_eq!((train, held), (3500, 1500));
    // The reference: the true system's Kalman predictor on the same held-out samples.
    let optimum = truth_mse(&y, &u, train);
    assert!((0.9..1.2).contains(&optimum), "the truth's held-out error {optimum} (R = 1)");
    for who in ["ce", "robust"] {
        let mse = total(&by_file, who);
        // Measured: 1.1042 against the truth's 1.1035 (an excess of about n (m + m_u) / T).
        assert!(mse >= optimum * 0.995 && mse < optimum * 1.02, "{who}: {mse} against the truth's {optimum}");
    }
    let trace_r = by_file["trace_R_hat"].as_f64().unwrap();
    assert!((trace_r - 1.0).abs() < 0.1, "trace(R^) = {trace_r}, R = 1");
    let inputs = &by_file["inputs"];
    assert_eq!((inputs["m_u"].as_u64(), inputs["detrend"].as_str()), (Some(1), Some("mean")));
    assert_eq!((inputs["feedthrough"].as_bool(), inputs["refine"].as_str()), (Some(true), Some("none")));
    assert_eq!(inputs["source"]["file"], "u.csv");
    let d_hat = inputs["D"][0][0].as_f64().unwrap();
    assert!((d_hat - 0.4).abs() < 0.05, "D^ = {d_hat}, D = 0.4");

    // The default refinement (the spec says nothing of `refine`): PEM over A, C, K, B, D,
    // recorded in the report, and the held-out error as close to the truth's.
    let no_pem = ID.replace("refine = \"none\"\n", "");
    let pem = run_spec(&dir, "pem.toml", &format!("[data]\npath = \"y.csv\"\ninputs = \"u.csv\"\n{no_pem}"));
    assert_eq!(pem["inputs"]["refine"].as_str(), Some("pem"));
    for who in ["ce", "robust"] {
        let mse = total(&pem, who);
        assert!(mse >= optimum * 0.995 && mse < optimum * 1.02, "pem, {who}: {mse} against the truth's {optimum}");
    }

    // The same record without its input: the input's response becomes unexplained error.
    let output_only = run_spec(&dir, "none.toml", &format!("[data]\npath = \"y.csv\"\n{ID}"));
    assert!(output_only.get("inputs").is_none());
    assert!(total(&output_only, "ce") > 3.0 * total(&by_file, "ce"), "{output_only}");

    // The input as a column of one CSV (by header name or by index), or by flag: the same
    // numbers, bit for bit, and the same predictions.
    let predictions = |name: &str| std::fs::read_to_string(dir.join(format!("out-{name}/predictions.csv"))).unwrap();
    for (name, data) in [
        ("named.toml", "path = \"yu.csv\"\ninput_columns = [\"u\"]"),
        ("indexed.toml", "path = \"yu-plain.csv\"\ninput_columns = [1]"),
    ] {
        let rep = run_spec(&dir, name, &format!("[data]\n{data}\n{ID}"));
        for who in ["ce", "robust", "baseline_mean"] {
            assert_eq!(rep[who]["mse"], by_file[who]["mse"], "{name}: {who}");
        }
        assert_eq!(rep["inputs"]["source"]["columns"], serde_json::json!([1]));
        assert_eq!(predictions(name), predictions("file.toml"));
    }
    // examples/data-inputs.toml on the data its comment makes (the command of record()).
    let example_spec = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../examples/data-inputs.toml");
    // It leaves `refine` at its default, so it is the PEM run's record.
    let rep = run_spec(&dir, "example.toml", &std::fs::read_to_string(example_spec).unwrap());
    assert_eq!(rep["ce"]["mse"], pem["ce"]["mse"]);
    std::fs::write(dir.join("id.toml"), ID).unwrap();
    let flag = path(&dir, "out-flag");
    let text = ok(&kfsc(&[
        "run",
        &path(&dir, "id.toml"),
        "--data",
        &path(&dir, "y.csv"),
        "--inputs",
        &path(&dir, "u.csv"),
        "--out",
        &flag,
    ]));
    assert!(text.contains("1 measured input(s)"), "{text}");
    assert_eq!(report(Path::new(&flag))["ce"]["mse"], by_file["ce"]["mse"]);
}

#[test]
fn offsets_are_removed_and_feedthrough_false_fixes_d_at_zero() {
    let dir = scratch("data_inputs_options");
    let (y, u) = record(&dir);
    let base = run_spec(&dir, "file.toml", &format!("[data]\npath = \"y.csv\"\ninputs = \"u.csv\"\n{ID}"));
    // Offsets on both signals: the training means are removed (and added back), so the
    // error stays at the optimum; without mean removal the offsets are unexplained.
    let shifted: String = y.iter().zip(&u).map(|(y, u)| format!("{},{}\n", y + 5.0, u + 1.0)).collect();
    std::fs::write(dir.join("shifted.csv"), shifted).unwrap();
    let optimum = truth_mse(&y, &u, 3500);
    let mean = run_spec(&dir, "mean.toml", &format!("[data]\npath = \"shifted.csv\"\ninput_columns = [1]\n{ID}"));
    assert!((total(&mean, "ce") - optimum).abs() < 0.02 * optimum, "{} against {optimum}", total(&mean, "ce"));
    let u_mean = mean["inputs"]["u_mean"][0].as_f64().unwrap();
    assert!((u_mean - 1.0).abs() < 0.05, "u_mean {u_mean}");
    // detrend = "none" takes the record as it is: no means removed (here the record is
    // zero-mean up to noise, so the error is still near the optimum).
    let none = run_spec(
        &dir,
        "nodetrend.toml",
        &format!("[data]\npath = \"y.csv\"\ninputs = \"u.csv\"\n{ID}detrend = \"none\"\n"),
    );
    assert_eq!(none["inputs"]["detrend"], "none");
    assert_eq!((&none["inputs"]["u_mean"], &none["mean"]), (&serde_json::json!([0.0]), &serde_json::json!([0.0])));
    assert!((total(&none, "ce") - optimum).abs() < 0.02 * optimum, "{none}");
    assert_ne!(total(&none, "ce"), total(&base, "ce"));

    let fixed = run_spec(
        &dir,
        "fixed.toml",
        &format!("[data]\npath = \"y.csv\"\ninputs = \"u.csv\"\n{ID}feedthrough = false\n"),
    );
    assert_eq!(fixed["inputs"]["D"], serde_json::json!([[0.0]]));
    assert_eq!(fixed["inputs"]["feedthrough"], false);
    // The truth has D = 0.4: leaving it out costs held-out error.
    assert!(total(&fixed, "ce") > total(&base, "ce"), "{fixed}");
}

#[test]
fn every_bad_recorded_input_exits_2_naming_the_key() {
    let dir = scratch("data_inputs_bad");
    let (_, u) = record(&dir);
    let short: String = u[..4000].iter().map(|v| format!("{v}\n")).collect();
    std::fs::write(dir.join("u-short.csv"), short).unwrap();
    let mut nan: Vec<String> = u.iter().map(|v| v.to_string()).collect();
    nan[9] = "NaN".into();
    std::fs::write(dir.join("u-nan.csv"), nan.join("\n")).unwrap();
    let yu = std::fs::read_to_string(dir.join("yu.csv")).unwrap();
    std::fs::write(dir.join("yu-nan.csv"), yu.replacen("\n", "\n1.0,NaN\n", 1)).unwrap();
    let cases: Vec<(&str, String, &str)> = vec![
        ("both", "path = \"yu.csv\"\ninputs = \"u.csv\"\ninput_columns = [1]".into(), "data.input_columns"),
        ("twice", "path = \"yu.csv\"\ninput_columns = [1, 1]".into(), "data.input_columns"),
        ("index-and-name", "path = \"yu.csv\"\ninput_columns = [1, \"u\"]".into(), "given twice"),
        ("range", "path = \"yu.csv\"\ninput_columns = [2]".into(), "column 2 is out of range"),
        ("all", "path = \"yu.csv\"\ninput_columns = [0, 1]".into(), "all 2 column(s)"),
        ("empty", "path = \"yu.csv\"\ninput_columns = []".into(), "data.input_columns"),
        ("no-header", "path = \"yu-plain.csv\"\ninput_columns = [\"u\"]".into(), "has no header line"),
        ("unknown-name", "path = \"yu.csv\"\ninput_columns = [\"v\"]".into(), "\"v\" is not a column"),
        ("rows", "path = \"y.csv\"\ninputs = \"u-short.csv\"".into(), "has 4000 rows"),
        ("nan", "path = \"y.csv\"\ninputs = \"u-nan.csv\"".into(), "data.inputs"),
        ("nan-column", "path = \"yu-nan.csv\"\ninput_columns = [1]".into(), "data.input_columns"),
        ("missing", "path = \"y.csv\"\ninputs = \"absent.csv\"".into(), "data.inputs"),
    ];
    for (name, data, needle) in &cases {
        let spec = path(&dir, &format!("{name}.toml"));
        std::fs::write(&spec, format!("[data]\n{data}\n{ID}")).unwrap();
        for args in [vec!["check", spec.as_str()], vec!["run", spec.as_str(), "--out", &path(&dir, "out")]] {
            bad(&kfsc(&args), 2, needle);
        }
        assert!(!dir.join("out").exists(), "{name}: the run wrote before it checked");
    }
    // The NaN is located: file, line and column.
    let spec = path(&dir, "nan.toml");
    bad(&kfsc(&["check", &spec]), 2, "u-nan.csv: line 10, column 1: NaN is not finite");
    // Options identification with inputs does not have, and keys without an input.
    for (name, text, needle) in [
        (
            "algorithm1",
            format!("[data]\npath = \"y.csv\"\ninputs = \"u.csv\"\n{ID}noise = \"algorithm1\"\n"),
            "identification.noise",
        ),
        ("ft", format!("[data]\npath = \"y.csv\"\n{ID}feedthrough = true\n"), "identification.feedthrough"),
        ("dt", format!("[data]\npath = \"y.csv\"\n{ID}detrend = \"mean\"\n"), "identification.detrend"),
        (
            "input-table",
            format!("[data]\npath = \"y.csv\"\ninputs = \"u.csv\"\n{ID}\n[input]\nkind = \"file\"\npath = \"u.csv\"\n"),
            "`input`",
        ),
    ] {
        let spec = path(&dir, &format!("{name}.toml"));
        std::fs::write(&spec, text).unwrap();
        for args in [vec!["check", spec.as_str()], vec!["run", spec.as_str(), "--out", &path(&dir, "out")]] {
            bad(&kfsc(&args), 2, needle);
        }
    }
    // --inputs belongs to --data.
    let out = kfsc(&["run", "--inputs", &path(&dir, "u.csv"), "--order", "3"]);
    bad(&out, 2, "--data");
}
