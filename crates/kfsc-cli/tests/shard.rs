//! Sweeps and scale-out: `[sweep]` points and their report, `kfsc run --shard i/k` and
//! `kfsc merge` (the merged report is byte for byte the unsharded one), and merge refusing
//! mismatched or incomplete shards.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use serde_json::Value;

fn kfsc(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_kfsc")).args(args).output().expect("run kfsc")
}

fn scratch(name: &str) -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR")).join("shard").join(name);
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn paper_text() -> String {
    read(&Path::new(env!("CARGO_MANIFEST_DIR")).join("../../examples/paper.toml"))
}

#[track_caller]
fn ok(out: &Output) -> String {
    assert!(out.status.success(), "kfsc failed: {}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8(out.stdout.clone()).unwrap()
}

#[track_caller]
fn input_error(out: &Output) -> String {
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    assert_eq!(out.status.code(), Some(2), "{err}");
    err
}

fn read(p: &Path) -> String {
    std::fs::read_to_string(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

fn spec_with(dir: &Path, name: &str, extra: &str) -> String {
    let p = dir.join(name);
    std::fs::write(&p, format!("{}\n{extra}", paper_text())).unwrap();
    p.display().to_string()
}

const SWEEP: &str = "[sweep]\n\"robust.regularization\" = [5, 20]\n\"identification.past\" = [4, 6]\n";

/// Runs the unsharded spec and its three shards, and merges them.
fn shards_and_whole(d: &Path, spec: &str, common: &[&str]) -> (PathBuf, PathBuf) {
    let whole = d.join("whole");
    ok(&kfsc(&[&["run", spec], common, &["--threads", "2", "--out", whole.to_str().unwrap()]].concat()));
    let mut dirs = Vec::new();
    for i in 0..3 {
        let s = d.join(format!("shard{i}"));
        let shard = format!("{i}/3");
        let threads = format!("{}", 1 + i % 2);
        ok(&kfsc(
            &[&["run", spec], common, &["--shard", &shard, "--threads", &threads, "--out", s.to_str().unwrap()]]
                .concat(),
        ));
        assert!(!s.join("report.json").exists(), "a shard writes rows, not a report");
        dirs.push(s.display().to_string());
    }
    let merged = d.join("merged");
    // Given in another order than the shards' indices: the merge must not care.
    let order = [&dirs[2], &dirs[0], &dirs[1]];
    ok(&kfsc(&[&["merge"], &order.map(String::as_str)[..], &["--out", merged.to_str().unwrap()]].concat()));
    (whole, merged)
}

#[test]
fn merged_shards_equal_the_unsharded_run_byte_for_byte() {
    let d = scratch("plain");
    let spec = spec_with(&d, "paper.toml", "[experiment]\nblock = 4\n");
    // 2 lengths x 10 trials in blocks of 4: 6 units, 2 per shard.
    let (whole, merged) = shards_and_whole(&d, &spec, &["--samples", "300,700", "--trials", "10", "--seed", "5"]);
    assert_eq!(read(&whole.join("report.json")), read(&merged.join("report.json")));
    assert_eq!(read(&whole.join("summary.csv")), read(&merged.join("summary.csv")));
    assert_eq!(read(&merged.join("trials.jsonl")).lines().count(), 20);
    let rep: Value = serde_json::from_str(&read(&merged.join("report.json"))).unwrap();
    // The report without a sweep keeps its shape.
    assert_eq!(rep["per_samples"][1]["trials"], 10);
    assert!(rep.get("points").is_none());
    // The merged folder is a run folder: plot redraws it.
    ok(&kfsc(&["plot", merged.to_str().unwrap()]));
}

#[test]
fn a_swept_run_merges_to_the_same_report_too() {
    let d = scratch("swept");
    let spec = spec_with(&d, "sweep.toml", &format!("[experiment]\nblock = 3\n{SWEEP}"));
    let (whole, merged) = shards_and_whole(&d, &spec, &["--samples", "400", "--trials", "5", "--seed", "2"]);
    assert_eq!(read(&whole.join("report.json")), read(&merged.join("report.json")));
    assert!(merged.join("fig_sweep.svg").exists());
}

#[test]
fn a_sweep_over_two_keys_has_the_right_points_and_statistics() {
    let d = scratch("points");
    let spec = spec_with(&d, "sweep.toml", SWEEP);
    let out = d.join("out");
    let text = ok(&kfsc(&["run", &spec, "--samples", "400,900", "--trials", "6", "--out", out.to_str().unwrap()]));
    assert!(text.contains("robust.regularization"), "{text}");
    let rep: Value = serde_json::from_str(&read(&out.join("report.json"))).unwrap();
    assert_eq!(rep["sweep"], serde_json::json!(["identification.past", "robust.regularization"]));
    let points = rep["points"].as_array().unwrap();
    let values: Vec<(f64, f64)> = points
        .iter()
        .map(|p| {
            (
                p["values"]["identification.past"].as_f64().unwrap(),
                p["values"]["robust.regularization"].as_f64().unwrap(),
            )
        })
        .collect();
    assert_eq!(values, vec![(4.0, 5.0), (4.0, 20.0), (6.0, 5.0), (6.0, 20.0)]);
    let rows: Vec<Value> = read(&out.join("trials.jsonl")).lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    assert_eq!(rows.len(), 4 * 2 * 6);
    // Each point's statistics are those of the plain run at its settings (same seeds:
    // common random numbers across points).
    for (i, (past, c)) in values.iter().enumerate() {
        let text = paper_text()
            .replace("past = 5", &format!("past = {past}"))
            .replace("regularization = 10.0", &format!("regularization = {c:.1}"));
        let single = d.join(format!("point{i}.toml"));
        std::fs::write(&single, text).unwrap();
        let o = d.join(format!("point{i}"));
        ok(&kfsc(&[
            "run",
            single.to_str().unwrap(),
            "--samples",
            "400,900",
            "--trials",
            "6",
            "--out",
            o.to_str().unwrap(),
        ]));
        let alone: Value = serde_json::from_str(&read(&o.join("report.json"))).unwrap();
        assert_eq!(points[i]["per_samples"], alone["per_samples"], "point {i}");
        assert_eq!(points[i]["slope"], alone["slope"], "point {i}");
        assert_eq!(alone["per_samples"][0]["trials"], 6);
    }
    let svg = read(&out.join("fig_sweep.svg"));
    assert!(svg.contains("<svg") && svg.contains("robust.regularization") && svg.contains("T = 900"));
    assert!(read(&out.join("summary.csv")).starts_with("point,identification.past,robust.regularization,samples,"));
}

#[test]
fn merge_refuses_shards_of_different_specs_and_names_missing_units() {
    let d = scratch("refuse");
    let spec = spec_with(&d, "paper.toml", "[experiment]\nblock = 2\n");
    let run = |shard: &str, seed: &str, out: &Path| {
        ok(&kfsc(&[
            "run",
            &spec,
            "--samples",
            "300",
            "--trials",
            "6",
            "--seed",
            seed,
            "--shard",
            shard,
            "--out",
            out.to_str().unwrap(),
        ]))
    };
    let (a, b, c) = (d.join("a"), d.join("b"), d.join("c"));
    run("0/3", "1", &a);
    run("1/3", "2", &b);
    let err = input_error(&kfsc(&["merge", a.to_str().unwrap(), b.to_str().unwrap()]));
    assert!(err.contains("different specs"), "{err}");
    run("1/3", "1", &c);
    // Units 0, 1, 2 (trials 0..2, 2..4, 4..6): shard 2/3 (unit 2) is missing.
    let err = input_error(&kfsc(&[
        "merge",
        a.to_str().unwrap(),
        c.to_str().unwrap(),
        "--out",
        d.join("m").to_str().unwrap(),
    ]));
    assert!(err.contains("1 of 3 work units") && err.contains("2 (point 0, T = 300, trials 4..6)"), "{err}");
    let err = input_error(&kfsc(&["merge", d.join("nothing").to_str().unwrap()]));
    assert!(err.contains("spec.json"), "{err}");
    let err = input_error(&kfsc(&["run", &spec, "--shard", "3/3"]));
    assert!(err.contains("--shard"), "{err}");
}

#[test]
fn sweep_errors_name_the_key() {
    let d = scratch("errors");
    for (extra, needle) in [
        ("[sweep]\n\"robust.regularisation\" = [2, 5]\n", "sweep.robust.regularisation"),
        ("[sweep]\n\"robust.horizon\" = []\n", "sweep.robust.horizon"),
        ("[sweep]\n\"identification.past\" = [5, \"ten\"]\n", "sweep.identification.past"),
        ("[sweep]\n\"robust.regularization\" = [5, \"x\"]\n", "sweep.robust.regularization"),
        ("[experiment]\nblock = 0\n", "experiment.block"),
    ] {
        let spec = spec_with(&d, "bad.toml", extra);
        for verb in ["check", "run"] {
            let err = input_error(&kfsc(
                &[verb, &spec, "--out", d.join("o").to_str().unwrap()][..if verb == "check" { 2 } else { 4 }],
            ));
            assert!(err.contains(needle), "{extra}: {err}");
        }
    }
}
