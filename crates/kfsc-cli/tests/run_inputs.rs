//! `kfsc run` and `kfsc check` with a measured input (docs/inputs.md, "The Monte Carlo
//! experiment"): a white input, the same report for 1 and 2 threads; a PRBS run; a file run
//! (a fixed design), deterministic across threads, its content in the run's identity; bad
//! files exit 2 naming `input.path`.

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

fn prbs_example() -> String {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../examples/inputs-prbs-run.toml").display().to_string()
}

fn medians(dir: &Path) -> (serde_json::Value, Vec<f64>) {
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("report.json")).unwrap()).unwrap();
    let m =
        report["per_samples"].as_array().unwrap().iter().map(|s| s["all"]["ce_j_state"]["median"].as_f64().unwrap());
    let m = m.collect();
    (report, m)
}

#[test]
fn a_prbs_run_gives_finite_j_falling_with_the_sample_length() {
    let dir = scratch("run_inputs_prbs");
    let o = kfsc(&["check", &prbs_example()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let out = dir.join("out");
    let args = ["run", &prbs_example(), "--samples", "500,2000,8000", "--trials", "4", "--out"];
    let o = kfsc(&[&args[..], &[out.display().to_string().as_str()]].concat());
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let (_, m) = medians(&out);
    assert!(m.iter().all(|v| v.is_finite()) && m[0] > m[1] && m[1] > m[2], "medians {m:?}");
}

/// The system of examples/inputs-run.toml with `[input] kind = "file"`, `path` relative to the
/// spec's folder; the file a PRBS of `rows` rows written by kfsc simulate.
fn file_spec(dir: &Path, rows: usize) -> String {
    let text = std::fs::read_to_string(example()).unwrap();
    let white = "kind = \"white\"       # or \"prbs\" (examples/inputs-prbs-run.toml), or \"file\" (a fixed design): J exact for each\ncovariance = [[1.0]]";
    assert!(text.contains(white));
    let gen = dir.join("gen.toml");
    std::fs::write(&gen, text.replace(white, "kind = \"prbs\"\namplitude = 1.5")).unwrap();
    let (y, u) = (dir.join("y.csv"), dir.join("u.csv"));
    let o = kfsc(&[
        "simulate",
        &gen.display().to_string(),
        "--samples",
        &rows.to_string(),
        "--seed",
        "4",
        "-o",
        &y.display().to_string(),
        "--inputs-out",
        &u.display().to_string(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let spec = dir.join("file.toml");
    std::fs::write(&spec, text.replace(white, "kind = \"file\"\npath = \"u.csv\"")).unwrap();
    spec.display().to_string()
}

#[test]
fn a_file_run_is_deterministic_across_threads_and_resume_refuses_a_changed_file() {
    let dir = scratch("run_inputs_file");
    let spec = file_spec(&dir, 8000);
    // From another working directory: the path is the spec folder's u.csv.
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_kfsc"))
        .args(["check", &spec])
        .current_dir(std::env::temp_dir())
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let mut reports = vec![];
    for threads in ["1", "2"] {
        let out = dir.join(format!("t{threads}"));
        let o = kfsc(&[
            "run",
            &spec,
            "--samples",
            "1000,4000",
            "--trials",
            "3",
            "--threads",
            threads,
            "--out",
            &out.display().to_string(),
        ]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let (report, m) = medians(&out);
        assert!(m.iter().all(|v| v.is_finite() && *v > 0.0), "{m:?}");
        reports.push(report);
    }
    assert_eq!(reports[0], reports[1]);
    assert_eq!(reports[0]["input"]["kind"], "file", "{}", reports[0]["input"]);
    // The hash of the file's values is in spec.json; a changed file is another run.
    let saved: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("t1/spec.json")).unwrap()).unwrap();
    assert_eq!(saved["input"]["content_hash"].as_str().map(str::len), Some(16), "{}", saved["input"]);
    let u = dir.join("u.csv");
    let text = std::fs::read_to_string(&u).unwrap();
    std::fs::write(&u, text.replacen("1.5", "-1.5", 1)).unwrap();
    let out = dir.join("t1").display().to_string();
    let o = kfsc(&["run", &spec, "--samples", "1000,4000", "--trials", "3", "--resume", "--out", &out]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("different settings"), "{err}");
}

#[test]
fn bad_file_inputs_exit_2_naming_input_path() {
    let dir = scratch("run_inputs_file_bad");
    let spec = file_spec(&dir, 1500);
    let text = std::fs::read_to_string(&spec).unwrap();
    let out = dir.join("out").display().to_string();
    let write = |name: &str, body: &str| {
        let p = dir.join(name);
        std::fs::write(&p, body).unwrap();
        std::fs::write(dir.join(format!("{name}.toml")), text.replace("\"u.csv\"", &format!("{name:?}"))).unwrap();
        dir.join(format!("{name}.toml")).display().to_string()
    };
    let two = write("two.csv", &"1.0,2.0\n".repeat(3000));
    let nan = write("nan.csv", &format!("{}nan\n{}", "1.0\n".repeat(10), "-1.0\n".repeat(3000)));
    let missing = text.replace("\"u.csv\"", "\"absent.csv\"");
    std::fs::write(dir.join("missing.toml"), missing).unwrap();
    let missing = dir.join("missing.toml").display().to_string();
    for (spec, samples, needle) in [
        (spec.as_str(), "500,2000", "1500 rows"),
        (two.as_str(), "500", "2 columns"),
        (nan.as_str(), "500", "line 11"),
        (missing.as_str(), "500", "absent.csv"),
    ] {
        for args in [vec!["check", spec], vec!["run", spec, "--samples", samples, "--out", out.as_str()]] {
            let o = kfsc(&args);
            let err = String::from_utf8_lossy(&o.stderr);
            assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
            assert!(err.contains("input.path") && err.contains(needle), "{args:?}: {err}");
        }
    }
}

#[test]
fn shards_of_a_file_run_merge_into_the_whole_run_without_rereading_the_file() {
    let dir = scratch("run_inputs_file_shards");
    let spec = file_spec(&dir, 8000);
    let run = |extra: &[&str], out: &Path| {
        let base = ["run", spec.as_str(), "--samples", "1000,4000", "--trials", "4", "--out"];
        let o = kfsc(&[&base[..], &[out.to_str().unwrap()], extra].concat());
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    };
    let (whole, a, b, merged) = (dir.join("whole"), dir.join("a"), dir.join("b"), dir.join("merged"));
    run(&[], &whole);
    run(&["--shard", "0/2"], &a);
    run(&["--shard", "1/2"], &b);
    // The file is gone: merge works from the shards' spec.json (the content hash in it).
    std::fs::remove_file(dir.join("u.csv")).unwrap();
    let o = kfsc(&["merge", a.to_str().unwrap(), b.to_str().unwrap(), "--out", merged.to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let read = |d: &Path| std::fs::read_to_string(d.join("report.json")).unwrap();
    assert_eq!(read(&whole), read(&merged));
}
