//! `kfsc run` and `kfsc check` with a measured input (docs/inputs.md, "The Monte Carlo
//! experiment"): a white input runs through the core with no CLI change, the same report for
//! 1 and 2 threads; PRBS and file inputs are refused by both verbs with exit 2.

use std::path::Path;

mod common;
use common::{kfsc, scratch};

fn example() -> String {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../examples/inputs-run.toml").display().to_string()
}

#[test]
fn a_white_input_run_gives_the_same_report_for_one_and_two_threads() {
    let dir = scratch("run_inputs_threads");
    let mut reports = vec![];
    for threads in ["1", "2"] {
        let out = dir.join(format!("t{threads}"));
        let o = kfsc(&[
            "run",
            &example(),
            "--samples",
            "400,1600",
            "--trials",
            "3",
            "--threads",
            threads,
            "--out",
            &out.display().to_string(),
        ]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let report: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
        let stats = report["per_samples"].as_array().unwrap();
        assert_eq!(stats.len(), 2);
        for s in stats {
            let median = s["all"]["ce_j_state"]["median"].as_f64().unwrap();
            assert!(median.is_finite() && median > 0.0, "{s}");
        }
        reports.push(report);
    }
    assert_eq!(reports[0], reports[1]);
}

#[test]
fn prbs_and_file_inputs_are_refused_by_run_and_check() {
    let dir = scratch("run_inputs_refused");
    let text = std::fs::read_to_string(example()).unwrap();
    let white = "kind = \"white\"       # the only kind `kfsc run` accepts: J is exact for it (PRBS and file are refused)\ncovariance = [[1.0]]";
    assert!(text.contains(white));
    for (name, table, needle) in [
        ("prbs.toml", "kind = \"prbs\"\nperiod = 2", "\"prbs\""),
        ("file.toml", "kind = \"file\"\npath = \"u.csv\"", "cannot be redrawn per trial"),
    ] {
        let spec = dir.join(name);
        std::fs::write(&spec, text.replace(white, table)).unwrap();
        let spec = spec.display().to_string();
        let out = dir.join("out").display().to_string();
        for args in [vec!["check", spec.as_str()], vec!["run", spec.as_str(), "--out", out.as_str()]] {
            let o = kfsc(&args);
            let err = String::from_utf8_lossy(&o.stderr);
            assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
            assert!(err.contains("input.kind") && err.contains(needle), "{args:?}: {err}");
        }
    }
}
