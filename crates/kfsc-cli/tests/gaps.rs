//! Missing outputs in `kfsc filter` (with and without measured inputs) and `kfsc validate
//! --inputs` with the innovations' cross-correlation with the inputs.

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

[input]
kind = "white"
covariance = [[1.0]]
"#;

/// The true model of `SYSTEM` with input matrix `b`, as a model file.
fn model_json(b: &str) -> String {
    format!(
        r#"{{"A": [[0.8, 0.2, 0.0], [0.0, -0.5, 0.0], [0.0, 0.0, 0.3]], "C": [[1.0, 1.0, 1.0]],
            "K": [[0.5], [-0.3], [0.1]], "R": [[1.0]], "B": {b}, "D": [[0.4]], "basis": "true"}}"#
    )
}

const OUTPUT_ONLY: &str = r#"{"A": [[0.8, 0.2, 0.0], [0.0, -0.5, 0.0], [0.0, 0.0, 0.3]], "C": [[1.0, 1.0, 1.0]],
    "K": [[0.5], [-0.3], [0.1]], "R": [[1.0]], "basis": "true"}"#;

fn read_column(p: &str) -> Vec<f64> {
    std::fs::read_to_string(p).unwrap().lines().map(|l| l.trim().parse::<f64>().unwrap()).collect()
}

/// Rewrites a one-column CSV with rows `gaps` as empty cells (a blank line) and row `nan` as `NaN`.
fn with_gaps(src: &str, dst: &str, gaps: std::ops::Range<usize>, nan: usize) {
    let text: String = std::fs::read_to_string(src)
        .unwrap()
        .lines()
        .enumerate()
        .map(|(k, l)| {
            if gaps.contains(&k) {
                "\n".to_string()
            } else if k == nan {
                "NaN\n".to_string()
            } else {
                format!("{l}\n")
            }
        })
        .collect();
    std::fs::write(dst, text).unwrap();
}

#[track_caller]
fn check_gappy(full: &[f64], gappy: &[f64], first_gap: usize) {
    assert_eq!(full.len(), gappy.len());
    assert!(gappy.iter().all(|v| v.is_finite()), "a prediction is not finite");
    // y^_k uses y_0 .. y_{k-1}: identical up to and including the first missing row.
    for k in 0..=first_gap {
        assert!((full[k] - gappy[k]).abs() <= 1e-12 * (1.0 + full[k].abs()), "row {k}: {} vs {}", full[k], gappy[k]);
    }
    // The gap changes what follows (the filter did skip the update).
    assert!((first_gap + 1..full.len()).any(|k| (full[k] - gappy[k]).abs() > 1e-6));
}

#[test]
fn filter_runs_over_gaps_and_refuses_infinity() {
    let d = scratch("gaps_filter");
    let spec = path(&d, "sys.toml");
    std::fs::write(
        &spec,
        SYSTEM
            .replace("B = [[1.0], [1.0], [1.0]]\nD = [[0.4]]\n", "")
            .replace("[input]\nkind = \"white\"\ncovariance = [[1.0]]\n", ""),
    )
    .unwrap();
    let (model, filters) = (path(&d, "model.json"), path(&d, "filter.json"));
    std::fs::write(&model, OUTPUT_ONLY).unwrap();
    ok(&kfsc(&["design", &model, "--method", "both", "-o", &filters]));
    let y = path(&d, "y.csv");
    ok(&kfsc(&["simulate", &spec, "--samples", "600", "--seed", "4", "-o", &y]));
    for kind in ["ce", "robust"] {
        let (full, gappy, yg) = (path(&d, "full.csv"), path(&d, "gappy.csv"), path(&d, "yg.csv"));
        ok(&kfsc(&["filter", &filters, &y, "--kind", kind, "-o", &full]));
        with_gaps(&y, &yg, 200..215, 300);
        ok(&kfsc(&["filter", &filters, &yg, "--kind", kind, "-o", &gappy]));
        check_gappy(&read_column(&full), &read_column(&gappy), 200);
    }
    let yi = path(&d, "yi.csv");
    let mut text: Vec<String> = std::fs::read_to_string(&y).unwrap().lines().map(String::from).collect();
    text[17] = "inf".into();
    std::fs::write(&yi, text.join("\n")).unwrap();
    let out = kfsc(&["filter", &filters, &yi]);
    assert_eq!(out.status.code(), Some(2), "stderr: {}", String::from_utf8_lossy(&out.stderr));
}

#[test]
fn filter_with_inputs_runs_over_output_gaps_but_not_input_gaps() {
    let d = scratch("gaps_filter_inputs");
    let spec = path(&d, "sys.toml");
    std::fs::write(&spec, SYSTEM).unwrap();
    let (model, filters) = (path(&d, "model.json"), path(&d, "filter.json"));
    std::fs::write(&model, model_json("[[1.0], [1.0], [1.0]]")).unwrap();
    ok(&kfsc(&["design", &model, "--method", "both", "-o", &filters]));
    let (y, u) = (path(&d, "y.csv"), path(&d, "u.csv"));
    ok(&kfsc(&["simulate", &spec, "--samples", "600", "--seed", "5", "-o", &y, "--inputs-out", &u]));
    for kind in ["ce", "robust"] {
        let (full, gappy, yg) = (path(&d, "full.csv"), path(&d, "gappy.csv"), path(&d, "yg.csv"));
        ok(&kfsc(&["filter", &filters, &y, "--inputs", &u, "--kind", kind, "-o", &full]));
        with_gaps(&y, &yg, 150..160, 400);
        ok(&kfsc(&["filter", &filters, &yg, "--inputs", &u, "--kind", kind, "-o", &gappy]));
        check_gappy(&read_column(&full), &read_column(&gappy), 150);
    }
    let ug = path(&d, "ug.csv");
    with_gaps(&u, &ug, 10..11, 99);
    bad(&kfsc(&["filter", &filters, &y, "--inputs", &ug]), 2, "ug.csv");
}

fn validate_json(filters: &str, y: &str, u: &str) -> Value {
    let text = ok(&kfsc(&["validate", filters, y, "--inputs", u, "--lags", "20", "--skip", "20", "--json"]));
    serde_json::from_str(&text).unwrap()
}

#[test]
fn validate_with_inputs_reports_the_cross_correlation_and_flags_a_wrong_b() {
    let d = scratch("gaps_validate_inputs");
    let spec = path(&d, "sys.toml");
    std::fs::write(&spec, SYSTEM).unwrap();
    let (y, u) = (path(&d, "y.csv"), path(&d, "u.csv"));
    ok(&kfsc(&["simulate", &spec, "--samples", "4000", "--seed", "6", "-o", &y, "--inputs-out", &u]));
    let mut fractions = Vec::new();
    for (name, b) in [("exact", "[[1.0], [1.0], [1.0]]"), ("wrong", "[[0.0], [1.0], [1.0]]")] {
        let (model, filters) = (path(&d, &format!("{name}.json")), path(&d, &format!("{name}-filter.json")));
        std::fs::write(&model, model_json(b)).unwrap();
        ok(&kfsc(&["design", &model, "--method", "ce", "-o", &filters]));
        let v = validate_json(&filters, &y, &u);
        let x = &v["input_cross_correlation"];
        assert_eq!(x["lags"], 20);
        let band = x["band_99"].as_f64().unwrap();
        assert!((band - 2.575_829_303_548_900_4 / 3980f64.sqrt()).abs() < 1e-12, "{band}");
        let values: Vec<f64> = x["values"][0][0].as_array().unwrap().iter().map(|r| r.as_f64().unwrap()).collect();
        assert_eq!(values.len(), 21);
        let outside = values.iter().filter(|r| r.abs() > band).count();
        assert!((x["fraction_outside_band"].as_f64().unwrap() - outside as f64 / 21.0).abs() < 1e-15);
        fractions.push((outside, values.iter().fold(0.0f64, |a, r| a.max(r.abs())) / band));
    }
    // Exact model: each of the 21 outside with probability 0.01; 4 or more has probability
    // below 1e-4. Wrong B_1 (0 instead of 1): the input's effect at lag 1 is left in the
    // innovations.
    assert!(fractions[0].0 <= 3, "exact model: {fractions:?}");
    assert!(fractions[1].1 > 5.0 && fractions[1].0 >= 3, "wrong B: {fractions:?}");
    eprintln!("(outside, max |r| / band): exact {:?}, wrong {:?}", fractions[0], fractions[1]);
    // The human summary mentions it; a model with inputs needs them.
    let text = ok(&kfsc(&["validate", &path(&d, "exact-filter.json"), &y, "--inputs", &u]));
    assert!(text.contains("input cross-correlation"), "{text}");
    bad(&kfsc(&["validate", &path(&d, "exact-filter.json"), &y]), 2, "--inputs");
}
