//! `kfsc run`: reports, thread-count invariance, resume after a kill, failing trials,
//! spec validation, and the recorded-data mode.

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

use serde_json::Value;

fn kfsc(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_kfsc")).args(args).output().expect("run kfsc")
}

fn scratch(name: &str) -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR")).join("run").join(name);
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn paper() -> String {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../examples/paper.toml").display().to_string()
}

#[track_caller]
fn ok(out: &Output) -> String {
    assert!(out.status.success(), "kfsc failed: {}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8(out.stdout.clone()).unwrap()
}

fn read(p: &Path) -> String {
    std::fs::read_to_string(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

fn lines(p: &Path) -> usize {
    std::fs::read_to_string(p).map_or(0, |t| t.lines().count())
}

#[test]
fn one_trial_prints_a_summary_and_writes_the_files() {
    let d = scratch("single");
    let out = ok(&kfsc(&["run", &paper(), "--samples", "5000", "--out", d.to_str().unwrap()]));
    for needle in ["CE filter", "robust filter", "optimal Kalman filter", "J_state", "J_output"] {
        assert!(out.contains(needle), "summary lacks {needle:?}:\n{out}");
    }
    for f in ["report.json", "summary.csv", "trials.jsonl", "run.json", "fig2.svg", "fig3.svg"] {
        assert!(d.join(f).exists(), "{f} missing");
    }
    let report = read(&d.join("report.json"));
    assert!(!report.contains("seconds") && !report.contains(d.to_str().unwrap()), "report.json must be deterministic");
}

#[test]
fn the_report_does_not_depend_on_the_thread_count() {
    let a = scratch("threads1");
    let b = scratch("threads2");
    let common = ["run", &paper(), "--samples", "300,800", "--trials", "40", "--seed", "9"];
    ok(&kfsc(&[&common[..], &["--threads", "1", "--out", a.to_str().unwrap()]].concat()));
    ok(&kfsc(&[&common[..], &["--threads", "2", "--out", b.to_str().unwrap()]].concat()));
    assert_eq!(read(&a.join("report.json")), read(&b.join("report.json")));
    assert_eq!(read(&a.join("summary.csv")), read(&b.join("summary.csv")));
    let rep: Value = serde_json::from_str(&read(&a.join("report.json"))).unwrap();
    assert_eq!(rep["per_samples"].as_array().unwrap().len(), 2);
    assert_eq!(rep["per_samples"][0]["trials"], 40);
}

#[test]
fn a_killed_run_resumes_to_the_same_report() {
    let whole = scratch("whole");
    let part = scratch("part");
    let args = ["run", &paper(), "--samples", "2000", "--trials", "3000", "--seed", "4", "--threads", "1"];
    ok(&kfsc(&[&args[..], &["--out", whole.to_str().unwrap()]].concat()));

    let mut child = Command::new(env!("CARGO_BIN_EXE_kfsc"))
        .args([&args[..], &["--out", part.to_str().unwrap()]].concat())
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let rows = part.join("trials.jsonl");
    let start = Instant::now();
    while lines(&rows) < 50 && start.elapsed() < Duration::from_secs(60) {
        std::thread::sleep(Duration::from_millis(5));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    let done = lines(&rows);
    assert!((50..3000).contains(&done), "the kill must land part-way (rows: {done})");
    // A kill can tear the last line; simulate that too.
    std::fs::OpenOptions::new()
        .append(true)
        .open(&rows)
        .and_then(|mut f| {
            use std::io::Write;
            write!(f, "{{\"samples\":2000,\"tri")
        })
        .unwrap();
    ok(&kfsc(&[&args[..], &["--out", part.to_str().unwrap(), "--resume"]].concat()));
    assert_eq!(lines(&rows), 3000);
    assert_eq!(read(&whole.join("report.json")), read(&part.join("report.json")));
    let run: Value = serde_json::from_str(&read(&part.join("run.json"))).unwrap();
    assert!(run["trials_resumed"].as_u64().unwrap() >= 50);
}

#[test]
fn resume_refuses_rows_of_other_settings() {
    let d = scratch("mismatch");
    ok(&kfsc(&["run", &paper(), "--samples", "500", "--trials", "3", "--out", d.to_str().unwrap()]));
    let out = kfsc(&[
        "run",
        &paper(),
        "--samples",
        "500",
        "--trials",
        "3",
        "--seed",
        "77",
        "--resume",
        "--out",
        d.to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("different settings"));
}

#[test]
fn a_failing_robust_design_is_recorded_and_counted_and_keeps_the_ce_row() {
    let d = scratch("failing");
    // Horizon 1 is below the observability index (3): every robust design fails, and the
    // CE filter of every trial stays in the statistics (method.md section 6: a trial is left
    // out only when no filter could be designed).
    let spec = d.join("short.toml");
    std::fs::write(&spec, read(Path::new(&paper())).replace("horizon = 30", "horizon = 1")).unwrap();
    let out = d.join("out");
    ok(&kfsc(&["run", spec.to_str().unwrap(), "--samples", "500", "--trials", "4", "--out", out.to_str().unwrap()]));
    let rows: Vec<Value> = read(&out.join("trials.jsonl")).lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    assert_eq!(rows.len(), 4);
    for r in &rows {
        assert!(r["robust_failure"].as_str().unwrap().contains("horizon 1 too short"), "{r}");
        assert!(r["failure"].is_null() && r["robust"].is_null(), "{r}");
        assert!(r["ce"]["j_state"].as_f64().unwrap() > 0.0, "{r}");
    }
    let rep: Value = serde_json::from_str(&read(&out.join("report.json"))).unwrap();
    let s = &rep["per_samples"][0];
    assert_eq!((s["failed"].as_u64(), s["robust_failed"].as_u64()), (Some(0), Some(4)));
    assert_eq!(s["robust_failures"].as_object().unwrap().values().map(|v| v.as_u64().unwrap()).sum::<u64>(), 4);
    assert_eq!(s["all"]["ce_j_state"]["count"], 4);
    assert!(s["all"]["robust_j_state"].is_null());
    let summary = read(&out.join("summary.csv"));
    assert!(summary.starts_with("samples,trials,failed,robust_failed,"), "{summary}");
    assert!(summary.lines().nth(1).unwrap().starts_with("500,4,0,4,"), "{summary}");
}

#[test]
fn spec_errors_name_the_key_and_line() {
    let d = scratch("spec");
    let bad = d.join("bad.toml");
    std::fs::write(&bad, format!("{}\n[experiment]\ntrails = 5\n", read(Path::new(&paper())))).unwrap();
    for verb in ["check", "run"] {
        let out = kfsc(&[verb, bad.to_str().unwrap()]);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{err}");
        assert!(err.contains("trails") && err.contains("line"), "{err}");
    }
    let bad = d.join("rho.toml");
    std::fs::write(&bad, format!("{}\n[experiment]\ncondition_rho = -1.0\n", read(Path::new(&paper())))).unwrap();
    let out = kfsc(&["check", bad.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("experiment.condition_rho"));
    let out = kfsc(&["run", &paper(), "--samples", "500,x"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--samples"));
    assert!(ok(&kfsc(&["check", &paper()])).contains("ok"));
}

#[test]
fn plot_redraws_the_figures() {
    let d = scratch("plot");
    ok(&kfsc(&["run", &paper(), "--samples", "500,1000", "--trials", "5", "--out", d.to_str().unwrap()]));
    std::fs::remove_file(d.join("fig2.svg")).unwrap();
    ok(&kfsc(&["plot", d.to_str().unwrap()]));
    let svg = read(&d.join("fig2.svg"));
    assert!(svg.contains("<svg") && svg.contains("samples T"));
}

#[test]
fn recorded_data_is_scored_on_the_held_out_part() {
    let d = scratch("data");
    let y = d.join("y.csv");
    ok(&kfsc(&["simulate", &paper(), "--samples", "6000", "--seed", "2", "-o", y.to_str().unwrap()]));
    let out = d.join("out");
    let text = ok(&kfsc(&["run", &paper(), "--data", y.to_str().unwrap(), "--out", out.to_str().unwrap()]));
    assert!(text.contains("held-out"), "{text}");
    let rep: Value = serde_json::from_str(&read(&out.join("report.json"))).unwrap();
    assert_eq!(rep["train"], 4200);
    // examples/paper.toml pins refine = "none": no refinement and no auto decision.
    assert_eq!((rep["refine"].as_str(), rep["auto_refine"].is_null()), (Some("none"), true), "{rep}");
    let total = |k: &str| rep[k]["mse"]["total"].as_f64().unwrap();
    let trace_r = rep["trace_R_hat"].as_f64().unwrap();
    // A good filter leaves about the innovation variance; the mean predictor much more.
    assert!(total("ce") < 1.2 * trace_r && total("ce") > 0.8 * trace_r, "{rep}");
    assert!(total("baseline_mean") > 5.0 * total("ce"));
    let preds = read(&out.join("predictions.csv"));
    assert_eq!(preds.lines().count(), 1 + 1800);
    assert!(preds.starts_with("k,ce_y0,robust_y0"));
}

#[test]
fn rows_carry_the_guarantees_and_the_report_counts_them() {
    let d = scratch("guarantees");
    ok(&kfsc(&["run", &paper(), "--samples", "20000", "--trials", "3", "--out", d.to_str().unwrap()]));
    for line in read(&d.join("trials.jsonl")).lines() {
        let r: Value = serde_json::from_str(line).unwrap();
        let g = &r["guarantees"];
        for key in
            ["eps_a", "eps_c", "eps_k", "eps_r", "theorem1_holds", "theorem1_bound", "theorem3_holds", "theorem3_bound"]
        {
            assert!(!g[key].is_null(), "row lacks guarantees.{key}: {r}");
        }
        assert!(g["eps_k"].as_f64().unwrap() > 0.0);
        // C = 10 is below Theorem 3's admissible C (24.74) on this system: never admissible.
        assert_eq!(g["theorem3_holds"], false);
        assert_eq!(r["regularization_rule"], "fixed");
    }
    let rep: Value = serde_json::from_str(&read(&d.join("report.json"))).unwrap();
    assert_eq!(rep["per_samples"][0]["guarantees"]["evaluated"], 3);
    assert!(d.join("fig_bounds.svg").exists());
}

#[test]
fn auto_regularization_is_theorem_3s_c_on_the_true_model() {
    let d = scratch("auto");
    let m = d.join("truth.json");
    std::fs::write(
        &m,
        "{\"A\": [[0.8, 1.0, 0.0], [0.0, 0.9, 1.0], [0.0, 0.0, 0.9]], \"C\": [[1.0, 0.0, 0.0]], \
         \"K\": [[1.532], [0.9401], [0.1923]], \"R\": [[10.6414]], \"basis\": \"true\"}",
    )
    .unwrap();
    let f: Value = serde_json::from_str(&ok(&kfsc(&[
        "design",
        m.to_str().unwrap(),
        "--method",
        "robust",
        "--regularization",
        "auto",
    ])))
    .unwrap();
    assert_eq!(f["regularization_rule"], "theorem3");
    assert!((f["regularization"].as_f64().unwrap() - 24.74).abs() < 0.005, "{}", f["regularization"]);
    let spec = d.join("auto.toml");
    std::fs::write(&spec, read(Path::new(&paper())).replace("regularization = 10.0", "regularization = \"auto\""))
        .unwrap();
    let out = d.join("out");
    ok(&kfsc(&["run", spec.to_str().unwrap(), "--samples", "5000", "--trials", "2", "--out", out.to_str().unwrap()]));
    for line in read(&out.join("trials.jsonl")).lines() {
        let r: Value = serde_json::from_str(line).unwrap();
        assert!(["theorem3", "relaxed_c_min"].contains(&r["regularization_rule"].as_str().unwrap()), "{r}");
    }
}
