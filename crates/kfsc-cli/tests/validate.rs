//! `kfsc validate` and `kfsc forecast` end to end on the paper's example, missing values in
//! the data, and bad input.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use serde_json::Value;

fn kfsc(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_kfsc")).args(args).output().expect("run kfsc")
}

fn paper_toml() -> String {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../examples/paper.toml").display().to_string()
}

fn scratch(name: &str) -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR")).join(name);
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

#[track_caller]
fn ok(out: &Output) -> String {
    assert!(out.status.success(), "kfsc failed: {}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8(out.stdout.clone()).unwrap()
}

/// Simulates training and held-out data, identifies order `n` and designs the CE filter.
fn setup(dir: &Path, n: &str) -> (String, String) {
    let p = |f: &str| dir.join(f).display().to_string();
    ok(&kfsc(&["simulate", &paper_toml(), "--samples", "4000", "--seed", "1", "-o", &p("train.csv")]));
    ok(&kfsc(&["simulate", &paper_toml(), "--samples", "3000", "--seed", "2", "-o", &p("test.csv")]));
    ok(&kfsc(&["identify", &p("train.csv"), "--order", n, "-o", &p("model.json")]));
    ok(&kfsc(&["design", &p("model.json"), "-o", &p("filter.json")]));
    (p("filter.json"), p("test.csv"))
}

#[test]
fn validate_writes_the_documented_json_and_figures_and_separates_orders() {
    let dir = scratch("validate_json");
    let (filter, test) = setup(&dir, "3");
    let out = dir.join("out");
    let text = ok(&kfsc(&[
        "validate",
        &filter,
        &test,
        "--lags",
        "15",
        "--horizon",
        "4",
        "--json",
        "-o",
        out.to_str().unwrap(),
    ]));
    let v: Value = serde_json::from_str(&text).unwrap();
    assert_eq!(v["ljung_box"]["lags"], 15);
    assert_eq!(v["ljung_box"]["dof"], 15);
    assert!(v["ljung_box"]["p_value"].as_f64().unwrap() > 0.001, "{}", v["ljung_box"]);
    assert_eq!(v["nis"]["expected"], 1.0);
    assert!(v["nis"]["mean"].as_f64().is_some() && v["nis"]["fraction_outside_99"].as_f64().is_some());
    assert_eq!(v["fit_percent"]["horizon"], 4);
    let one = v["fit_percent"]["one_step"][0].as_f64().unwrap();
    let four = v["fit_percent"]["k_step"][0].as_f64().unwrap();
    assert!(one > four && four > 0.0, "{one} {four}");
    for f in ["validation.json", "innovations_acf.svg", "prediction.svg"] {
        assert!(out.join(f).exists(), "{f}");
    }
    let saved: Value = serde_json::from_str(&std::fs::read_to_string(out.join("validation.json")).unwrap()).unwrap();
    assert_eq!(saved, v);

    let dir1 = scratch("validate_order1");
    let (filter1, test1) = setup(&dir1, "1");
    let v1: Value = serde_json::from_str(&ok(&kfsc(&["validate", &filter1, &test1, "--json"]))).unwrap();
    assert!(v1["ljung_box"]["p_value"].as_f64().unwrap() < 1e-6, "{}", v1["ljung_box"]);
}

#[test]
fn missing_values_are_read_as_gaps_and_infinity_is_an_error() {
    let dir = scratch("validate_missing");
    let (filter, test) = setup(&dir, "3");
    let text = std::fs::read_to_string(&test).unwrap();
    let gappy: String = text
        .lines()
        .enumerate()
        .map(|(i, l)| {
            if i % 10 == 3 {
                "\n".to_string()
            } else if i == 7 {
                "NaN\n".into()
            } else {
                format!("{l}\n")
            }
        })
        .collect();
    let path = dir.join("gappy.csv");
    std::fs::write(&path, gappy).unwrap();
    let v: Value = serde_json::from_str(&ok(&kfsc(&["validate", &filter, path.to_str().unwrap(), "--json"]))).unwrap();
    assert_eq!(v["rows_used"], 3000 - 301);
    assert!(v["fit_percent"]["one_step"][0].as_f64().unwrap() > 50.0);
    let fc = ok(&kfsc(&["forecast", &filter, path.to_str().unwrap(), "--steps", "3"]));
    assert_eq!(fc.lines().count(), 4);

    let inf = dir.join("inf.csv");
    std::fs::write(&inf, "1.0\n2.0\ninf\n3.0\n").unwrap();
    let out = kfsc(&["validate", &filter, inf.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("line 3"), "{}", String::from_utf8_lossy(&out.stderr));
}

#[test]
fn forecast_csv_has_the_bands_and_bad_steps_are_input_errors() {
    let dir = scratch("forecast_csv");
    let (filter, test) = setup(&dir, "3");
    let fig = dir.join("fc.svg");
    let text = ok(&kfsc(&["forecast", &filter, &test, "--steps", "6", "--figure", fig.to_str().unwrap()]));
    assert!(fig.exists());
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines[0], "step,mean_0,std_0,lower1_0,upper1_0,lower2_0,upper2_0");
    let mut prev_sd = 0.0;
    for (i, l) in lines[1..].iter().enumerate() {
        let x: Vec<f64> = l.split(',').map(|f| f.parse().unwrap()).collect();
        assert_eq!(x[0], (i + 1) as f64);
        let (mu, sd) = (x[1], x[2]);
        assert!(sd > prev_sd, "the error grows with the horizon");
        prev_sd = sd;
        assert!((x[3] - (mu - sd)).abs() < 1e-9 && (x[6] - (mu + 2.0 * sd)).abs() < 1e-9);
    }
    for bad in [["--steps", "0"], ["--steps", "-1"]] {
        let out = kfsc(&["forecast", &filter, &test, bad[0], bad[1]]);
        assert_eq!(out.status.code(), Some(2), "{bad:?}");
    }
    // A figure path that cannot be written is bad input naming it (it was exit 1 with a
    // debug dump of the drawing error).
    let missing = dir.join("no-such-folder").join("fc.svg");
    for path in [missing.to_str().unwrap(), dir.to_str().unwrap()] {
        let out = kfsc(&["forecast", &filter, &test, "--steps", "3", "--figure", path]);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{path}: {err}");
        assert!(err.contains(path) && err.contains("cannot write the figure"), "{err}");
    }
    for (args, needle) in
        [(vec!["--steps", "3", "--future-inputs", test.as_str()], "without inputs"), (vec![], "--steps: required")]
    {
        let out = kfsc(&[&["forecast", filter.as_str(), test.as_str()][..], &args[..]].concat());
        assert_eq!(out.status.code(), Some(2), "{args:?}");
        assert!(
            String::from_utf8_lossy(&out.stderr).contains(needle),
            "{args:?}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
    let out = kfsc(&["validate", &filter, &test, "--lags", "0"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("lags"));
}

#[test]
fn order_reports_the_rule_and_the_information_criteria() {
    let dir = scratch("order_report");
    let y = dir.join("y.csv");
    ok(&kfsc(&["simulate", &paper_toml(), "--samples", "20000", "--seed", "3", "-o", y.to_str().unwrap()]));
    let out = dir.join("out");
    let v: Value =
        serde_json::from_str(&ok(&kfsc(&["order", y.to_str().unwrap(), "--json", "-o", out.to_str().unwrap()])))
            .unwrap();
    assert_eq!(v["rule"]["order"], 3);
    assert_eq!(v["bic_order"], 3);
    assert_eq!(v["information_criteria"].as_array().unwrap().len(), 4);
    assert_eq!(v["singular_values"].as_array().unwrap().len(), 5);
    assert!(out.join("order.svg").exists() && out.join("order.json").exists());
    let table = ok(&kfsc(&["order", y.to_str().unwrap()]));
    assert!(table.contains("<- singular value rule"), "{table}");
    let bad = kfsc(&["order", y.to_str().unwrap(), "--max-order", "0"]);
    assert_eq!(bad.status.code(), Some(2));
    // Above what the horizons allow: the flag is named (it was "order n = 5 is invalid").
    let bad = kfsc(&["order", y.to_str().unwrap(), "--max-order", "100"]);
    let err = String::from_utf8_lossy(&bad.stderr);
    assert_eq!(bad.status.code(), Some(2), "{err}");
    assert!(err.contains("--max-order 100") && err.contains("at most 4"), "{err}");
}
