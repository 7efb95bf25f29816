//! Hardening (issue 11): what a user can type never makes kfsc panic, hang, fill memory or
//! write garbage. One test per case the issue lists, `kfsc check` against `kfsc run`, and a
//! seeded mutation test over specs, CSVs and option values.
//!
//! Every process runs under a watchdog ([`WATCHDOG`]): a hang is a failure, not a stuck
//! suite. The limit is generous (the cases take well under a second each); it is not a
//! speed assertion.

use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

use serde_json::Value;

const WATCHDOG: Duration = Duration::from_secs(60);

fn kfsc_with(args: &[&str], env: &[(&str, &str)]) -> Output {
    let mut child = Command::new(env!("CARGO_BIN_EXE_kfsc"))
        .args(args)
        .envs(env.iter().copied())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("run kfsc");
    // Read both pipes on threads so a chatty child cannot block on a full pipe.
    let mut out = child.stdout.take().unwrap();
    let mut err = child.stderr.take().unwrap();
    let t_out = std::thread::spawn(move || {
        let mut v = Vec::new();
        let _ = out.read_to_end(&mut v);
        v
    });
    let t_err = std::thread::spawn(move || {
        let mut v = Vec::new();
        let _ = err.read_to_end(&mut v);
        v
    });
    let start = Instant::now();
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        if start.elapsed() > WATCHDOG {
            let _ = child.kill();
            panic!("kfsc {args:?} ran longer than {WATCHDOG:?}");
        }
        std::thread::sleep(Duration::from_millis(5));
    };
    Output { status, stdout: t_out.join().unwrap(), stderr: t_err.join().unwrap() }
}

fn kfsc(args: &[&str]) -> Output {
    kfsc_with(args, &[])
}

fn scratch(name: &str) -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR")).join("hardening").join(name);
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn paper() -> String {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../examples/paper.toml").display().to_string()
}

fn paper_text() -> String {
    std::fs::read_to_string(paper()).unwrap()
}

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// Exit `code` with every needle in stderr, and no panic.
#[track_caller]
fn fails(out: &Output, code: i32, needles: &[&str]) {
    let err = stderr(out);
    assert_eq!(out.status.code(), Some(code), "stderr: {err}");
    assert!(!err.contains("panicked"), "{err}");
    for n in needles {
        assert!(err.contains(n), "stderr lacks {n:?}: {err}");
    }
}

#[track_caller]
fn ok(out: &Output) -> String {
    assert!(out.status.success(), "kfsc failed: {}", stderr(out));
    String::from_utf8(out.stdout.clone()).unwrap()
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// A simulated recording and the model identified on it.
fn model(d: &Path) -> (PathBuf, PathBuf) {
    let y = d.join("y.csv");
    let m = d.join("model.json");
    ok(&kfsc(&["simulate", &paper(), "--samples", "3000", "--seed", "4", "-o", s(&y)]));
    ok(&kfsc(&["identify", s(&y), "--order", "3", "-o", s(&m)]));
    (y, m)
}

#[test]
fn terabyte_requests_are_refused_naming_the_argument() {
    let p = paper();
    fails(&kfsc(&["simulate", &p, "--samples", "100000000000"]), 2, &["--samples", "memory budget"]);
    fails(&kfsc(&["run", &p, "--samples", "100000000000", "--out", "/nonexistent/x"]), 2, &["--samples"]);
    fails(&kfsc(&["bounds", &p, "--past", "100000"]), 2, &["--past"]);
    fails(&kfsc(&["run", &p, "--trials", "1000000000000", "--out", "/nonexistent/x"]), 2, &["--trials"]);
    fails(&kfsc(&["run", &p, "--threads", "100000", "--out", "/nonexistent/x"]), 2, &["--threads"]);
}

#[test]
fn absurd_horizons_are_refused_up_front() {
    let d = scratch("horizon");
    let (_, m) = model(&d);
    for h in ["100000000", "200000"] {
        fails(&kfsc(&["design", s(&m), "--method", "robust", "--horizon", h]), 2, &["--horizon", "100000"]);
    }
    let spec = d.join("long.toml");
    std::fs::write(&spec, paper_text().replace("horizon = 30", "horizon = 1000000")).unwrap();
    fails(&kfsc(&["check", s(&spec)]), 2, &["robust.horizon"]);
    fails(&kfsc(&["run", s(&spec), "--out", s(&d.join("out"))]), 2, &["robust.horizon"]);
    assert!(!d.join("out").exists(), "a refused run must not create its folder");
}

#[test]
fn an_address_space_limit_is_the_budget() {
    // Under `ulimit -v` (4 GB), kfsc reads the limit and refuses a terabyte trajectory
    // itself (exit 2), instead of failing an allocation (exit 101 or a signal).
    let bin = env!("CARGO_BIN_EXE_kfsc");
    let script = format!("ulimit -v 4000000 && exec '{bin}' simulate '{}' --samples 1000000000000", paper());
    let out = Command::new("sh").args(["-c", &script]).output().unwrap();
    fails(&out, 2, &["--samples", "ulimit -v"]);
    let script =
        format!("ulimit -v 4000000 && exec '{bin}' run '{}' --trials 1000000000000 --out /nonexistent/x", paper());
    let out = Command::new("sh").args(["-c", &script]).output().unwrap();
    fails(&out, 2, &["--trials", "ulimit -v"]);
    // An explicit budget overrides what the machine has, and a malformed one is named.
    let out = kfsc_with(&["simulate", &paper(), "--samples", "200000"], &[("KFSC_MEMORY_LIMIT", "1M")]);
    fails(&out, 2, &["KFSC_MEMORY_LIMIT", "1.5 MiB"]);
    let out = kfsc_with(&["simulate", &paper(), "--samples", "20"], &[("KFSC_MEMORY_LIMIT", "lots")]);
    fails(&out, 2, &["KFSC_MEMORY_LIMIT"]);
    // A forecast's covariances count too: a million steps is refused up front under 10 MB.
    let d = scratch("forecast_budget");
    let (y, m) = model(&d);
    let f = d.join("filter.json");
    ok(&kfsc(&["design", s(&m), "--method", "ce", "-o", s(&f)]));
    let out = kfsc_with(&["forecast", s(&f), s(&y), "--steps", "1000000"], &[("KFSC_MEMORY_LIMIT", "10M")]);
    fails(&out, 2, &["steps", "forecast of 1000000 steps", "KFSC_MEMORY_LIMIT"]);
    ok(&kfsc_with(&["forecast", s(&f), s(&y), "--steps", "1000"], &[("KFSC_MEMORY_LIMIT", "10M")]));
}

/// Reads one line of a verb's stdout and closes the pipe.
fn head_one(args: &[&str]) -> (String, Output) {
    let mut child = Command::new(env!("CARGO_BIN_EXE_kfsc"))
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut stdout = child.stdout.take().unwrap();
    let mut first = Vec::new();
    let mut byte = [0u8; 1];
    while stdout.read(&mut byte).unwrap() == 1 && byte[0] != b'\n' {
        first.push(byte[0]);
    }
    drop(stdout);
    let out = child.wait_with_output().unwrap();
    (String::from_utf8(first).unwrap(), out)
}

#[test]
fn a_closed_pipe_ends_quietly() {
    let d = scratch("pipe");
    let (y, m) = model(&d);
    let f = d.join("filter.json");
    ok(&kfsc(&["design", s(&m), "-o", s(&f)]));
    for args in [vec!["simulate", &paper(), "--samples", "1000000"], vec!["filter", s(&f), s(&y)]] {
        let (line, out) = head_one(&args);
        assert!(line.parse::<f64>().is_ok(), "{line}");
        assert_eq!(out.status.code(), Some(0), "{args:?}: {}", stderr(&out));
        assert!(stderr(&out).is_empty(), "{args:?}: {}", stderr(&out));
    }
    // The summary of a run is printed with println!, line by line.
    let run_out = d.join("run");
    let args = ["run", &paper(), "--samples", "500,1000", "--trials", "2", "--out", s(&run_out)];
    let (line, out) = head_one(&args);
    assert!(line.starts_with("kfsc run"), "{line}");
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    assert!(!stderr(&out).contains("panicked"), "{}", stderr(&out));
    // A JSON verb.
    let (_, out) = head_one(&["inspect", &paper()]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    assert!(stderr(&out).is_empty(), "{}", stderr(&out));
}

#[test]
fn an_unstable_system_is_simulated_only_on_request_and_divergence_is_an_error() {
    let d = scratch("unstable");
    let spec = d.join("unstable.toml");
    std::fs::write(&spec, paper_text().replace("[[0.8, 1.0, 0.0]", "[[1.8, 1.0, 0.0]")).unwrap();
    fails(&kfsc(&["simulate", s(&spec), "--samples", "100"]), 2, &["rho(A) = 1.8", "--allow-unstable"]);
    let short = ok(&kfsc(&["simulate", s(&spec), "--samples", "100", "--allow-unstable"]));
    assert!(short.lines().all(|l| l.parse::<f64>().is_ok_and(f64::is_finite)), "{short}");
    fails(
        &kfsc(&["simulate", s(&spec), "--samples", "5000", "--allow-unstable"]),
        2,
        &["non-finite value at step", "rho(A) = 1.8"],
    );
    // `check` refuses what `run` refuses: Assumption 1.
    fails(&kfsc(&["check", s(&spec)]), 2, &["system.A", "allow_unstable"]);
    fails(&kfsc(&["run", s(&spec), "--out", s(&d.join("out"))]), 2, &["system.A", "allow_unstable"]);
}

#[test]
fn no_silent_substitutions() {
    let d = scratch("silent");
    let (y, m) = model(&d);
    let out = d.join("out");
    fails(&kfsc(&["run", "--data", s(&y), "--out", s(&out)]), 2, &["[identification] order"]);
    for flag in [["--trials", "5"], ["--samples", "100"], ["--seed", "1"], ["--threads", "1"]] {
        fails(&kfsc(&["run", "--data", s(&y), "--order", "3", flag[0], flag[1], "--out", s(&out)]), 2, &[flag[0]]);
    }
    let text = ok(&kfsc(&["run", "--data", s(&y), "--order", "3", "--out", s(&out)]));
    assert!(text.contains("model order 3"), "{text}");
    fails(&kfsc(&["design", s(&m), "--method", "ce", "--horizon", "50"]), 2, &["--horizon", "--method"]);
    // The CE fallback is written as what it is.
    let f: Value = serde_json::from_str(&ok(&kfsc(&[
        "design",
        s(&m),
        "--method",
        "robust",
        "--regularization",
        "0.001",
        "--on-infeasible",
        "ce",
    ])))
    .unwrap();
    assert_eq!(f["kind"], "ce");
    assert!(f["robust_fallback"]["c_min"].as_f64().unwrap() > 0.001, "{f}");
    // ... and runs as the CE filter.
    let file = d.join("fallback.json");
    std::fs::write(&file, f.to_string()).unwrap();
    ok(&kfsc(&["filter", s(&file), s(&y), "-o", s(&d.join("p.csv"))]));
}

#[test]
fn a_run_where_every_trial_fails_exits_1_with_the_reasons() {
    let d = scratch("allfail");
    // An unstable system run on request: every simulation leaves the finite numbers (1.5^T
    // overflows near T = 1750), so every trial fails, at run time.
    let spec = d.join("unstable.toml");
    std::fs::write(&spec, "[system]\nA = [[1.5]]\nC = [[1.0]]\nK = [[1.4]]\nR = [[1.0]]\nallow_unstable = true\n")
        .unwrap();
    let out = kfsc(&["run", s(&spec), "--samples", "2000", "--trials", "3", "--out", s(&d.join("out"))]);
    fails(
        &out,
        1,
        &["every one of the 3 trials failed", "simulate: the simulation of `A` produced a non-finite value"],
    );
    // The rows and the report are still written.
    let rep: Value = serde_json::from_str(&std::fs::read_to_string(d.join("out/report.json")).unwrap()).unwrap();
    assert_eq!(rep["per_samples"][0]["failed"], 3);
}

#[test]
fn what_every_trial_would_refuse_is_refused_up_front() {
    // Too few samples for the horizons, or an order they do not allow, would fail every
    // identification: bad input, exit 2 naming the key, from run and from check alike (it
    // was exit 1 after simulating every trial, and check accepted it).
    let d = scratch("upfront");
    let out = kfsc(&["run", &paper(), "--samples", "8", "--trials", "3", "--out", s(&d.join("out"))]);
    fails(&out, 2, &["experiment.samples (--samples)", "at least 14"]);
    assert!(!d.join("out").exists(), "nothing is simulated or written");
    let text = std::fs::read_to_string(paper()).unwrap();
    for (from, to, key) in [
        ("order = 3", "order = 100", "identification.order"),
        ("future = 5", "future = 1", "identification.order"),
        ("past = 5", "past = 4000", "experiment.samples"),
    ] {
        assert!(text.contains(from), "{from}");
        let spec = d.join("spec.toml");
        std::fs::write(&spec, text.replacen(from, to, 1)).unwrap();
        fails(&kfsc(&["check", s(&spec)]), 2, &[key]);
    }
}

#[test]
fn output_folders_are_not_mixed() {
    let d = scratch("folders");
    let (y, _) = model(&d);
    let out = d.join("out");
    let run = ["run", &paper(), "--samples", "500", "--trials", "2", "--out", s(&out)];
    ok(&kfsc(&run));
    let manifest: Value = serde_json::from_str(&std::fs::read_to_string(out.join("manifest.json")).unwrap()).unwrap();
    let files: Vec<&str> = manifest["files"].as_array().unwrap().iter().map(|v| v.as_str().unwrap()).collect();
    for f in ["trials.jsonl", "report.json", "summary.csv", "run.json", "spec.json", "fig2.svg", "manifest.json"] {
        assert!(files.contains(&f), "{files:?}");
        assert!(out.join(f).exists(), "{f}");
    }
    assert!(!files.contains(&"fig_sweep.svg"), "only the files written: {files:?}");
    // Another run into the folder: refused, even the same one without --resume.
    fails(&kfsc(&run), 2, &["holds another kfsc run", "--force", "--resume"]);
    let data = ["run", "--data", s(&y), "--order", "3", "--out", s(&out)];
    fails(&kfsc(&data), 2, &["holds another kfsc run"]);
    // --force replaces that run's files, and only those.
    std::fs::write(out.join("notes.txt"), "mine").unwrap();
    ok(&kfsc(&[&data[..], &["--force"]].concat()));
    for gone in ["trials.jsonl", "summary.csv", "fig2.svg", "spec.json"] {
        assert!(!out.join(gone).exists(), "{gone} of the old run is left");
    }
    assert!(out.join("predictions.csv").exists() && out.join("notes.txt").exists());
    // --resume continues; merging into one of the inputs is refused.
    let shard = d.join("shard");
    ok(&kfsc(&["run", &paper(), "--samples", "500", "--trials", "2", "--shard", "0/1", "--out", s(&shard)]));
    fails(&kfsc(&["merge", s(&shard), "--out", s(&shard)]), 2, &["is the input"]);
    ok(&kfsc(&["merge", s(&shard), "--out", s(&d.join("merged"))]));
    // Merging again replaces an earlier merge of the same spec; another run needs --force.
    ok(&kfsc(&["merge", s(&shard), "--out", s(&d.join("merged"))]));
    fails(&kfsc(&["merge", s(&shard), "--out", s(&out)]), 2, &["holds another kfsc run"]);
    ok(&kfsc(&["merge", s(&shard), "--out", s(&out), "--force"]));
}

/// Specs that `kfsc run` must refuse (exit 2) exactly when `kfsc check` does.
fn spec_variants() -> Vec<(&'static str, String)> {
    let p = paper_text();
    let exp = |extra: &str| format!("{p}\n[experiment]\n{extra}\n");
    vec![
        ("paper", exp("samples = 500\ntrials = 2")),
        ("long horizon", p.replace("horizon = 30", "horizon = 1000000")),
        ("zero horizon", p.replace("horizon = 30", "horizon = 0")),
        ("unstable", p.replace("[[0.8, 1.0, 0.0]", "[[1.01, 1.0, 0.0]")),
        (
            "unstable allowed",
            p.replace("R = [[10.6414]]", "R = [[10.6414]]\nallow_unstable = true")
                + "\n[experiment]\nsamples = 300\ntrials = 1\n",
        ),
        ("huge trials", exp("trials = 1000000000000")),
        ("huge samples", exp("samples = 100000000000")),
        ("many threads", exp("samples = 500\nthreads = 100000")),
        ("huge past", p.replace("past = 5", "past = 5000")),
        ("unobservable", p.replace("C = [[1.0, 0.0, 0.0]]", "C = [[0.0, 0.0, 0.0]]")),
        ("bad sweep", format!("{p}\n[sweep]\n\"robust.horizon\" = [30, 2000000]\n")),
        ("unknown key", p.replace("horizon = 30", "horizon = 30\nhorizn = 3")),
        ("huge sweep", {
            let list: Vec<String> = (1..=40).map(|i| i.to_string()).collect();
            let keys = ["identification.past", "identification.future", "robust.horizon", "robust.relax_factor"];
            let lines: Vec<String> = keys.iter().map(|k| format!("\"{k}\" = [{}]", list.join(", "))).collect();
            format!("{p}\n[sweep]\n{}\n", lines.join("\n"))
        }),
    ]
}

#[test]
fn check_and_run_agree_on_recordings() {
    let d = scratch("agree-data");
    let (y, _) = model(&d);
    let data = |extra: &str| format!("[identification]\norder = 3\n{extra}\n[data]\npath = \"{}\"\n", s(&y));
    let variants = [
        ("ok", data("")),
        ("long horizon", data("[robust]\nhorizon = 1000000")),
        ("huge past", data("past = 100000")),
        ("missing file", data("").replace("y.csv", "missing.csv")),
        ("no order", data("").replace("order = 3", "")),
    ];
    for (i, (name, text)) in variants.iter().enumerate() {
        let spec = d.join(format!("d{i}.toml"));
        std::fs::write(&spec, text).unwrap();
        let check = kfsc(&["check", s(&spec)]);
        let run = kfsc(&["run", s(&spec), "--out", s(&d.join(format!("out{i}")))]);
        let (c, r) = (check.status.code(), run.status.code());
        assert_eq!(c, r, "{name}: check {c:?} ({}), run {r:?} ({})", stderr(&check), stderr(&run));
        assert_eq!(c, Some(if *name == "ok" { 0 } else { 2 }), "{name}: {}", stderr(&check));
    }
}

#[test]
fn check_and_run_agree() {
    let d = scratch("agree");
    for (i, (name, text)) in spec_variants().into_iter().enumerate() {
        let spec = d.join(format!("v{i}.toml"));
        std::fs::write(&spec, &text).unwrap();
        let check = kfsc(&["check", s(&spec)]);
        let run = kfsc(&["run", s(&spec), "--out", s(&d.join(format!("out{i}")))]);
        for o in [&check, &run] {
            assert!(!stderr(o).contains("panicked"), "{name}: {}", stderr(o));
        }
        let (c, r) = (check.status.code(), run.status.code());
        assert_eq!(
            c == Some(2),
            r == Some(2),
            "{name}: check {c:?} ({}), run {r:?} ({})",
            stderr(&check),
            stderr(&run)
        );
        if name != "paper" && name != "unstable allowed" {
            assert_eq!(c, Some(2), "{name} should be refused");
        }
    }
}

/// A tiny seeded generator (SplitMix64) for the mutation test.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    fn pick<'a, T>(&mut self, v: &'a [T]) -> &'a T {
        &v[(self.next() % v.len() as u64) as usize]
    }
}

/// Values a careless or hostile user might type for any key.
const WEIRD: [&str; 26] = [
    "3",
    "10",
    "0.5",
    "\"moesp\"",
    "\"identity\"",
    "\"relax\"",
    "\"error\"",
    "\"ce\"",
    "0",
    "1",
    "-1",
    "2.5",
    "1e300",
    "-1e300",
    "\"auto\"",
    "\"x\"",
    "9223372036854775807",
    "4294967296",
    "100000",
    "[]",
    "[0]",
    "true",
    "[[1e308]]",
    "[[0.5, 0.5], [0.5, 0.5]]",
    "1e-300",
    "\"inf\"",
];

/// `key = value` lines of the paper's spec, with the experiment made small.
fn base_spec() -> Vec<String> {
    let mut lines: Vec<String> = paper_text().lines().map(str::to_string).collect();
    lines.extend(
        ["[experiment]", "samples = 400", "trials = 2", "block = 1", "condition_rho = 0.97", "seed = 1"]
            .map(String::from),
    );
    lines
}

#[test]
fn mutated_specs_never_panic_or_hang_and_check_agrees_with_run() {
    let d = scratch("fuzz-spec");
    let mut rng = Rng(2026);
    // A small budget makes every large-but-plausible request a quick refusal.
    let env = [("KFSC_MEMORY_LIMIT", "8M")];
    let base = base_spec();
    let keyed: Vec<usize> = (0..base.len()).filter(|&i| base[i].contains(" = ") && !base[i].starts_with('#')).collect();
    let mut seen = [0usize; 3];
    for case in 0..60 {
        let mut lines = base.clone();
        for _ in 0..1 + rng.next() % 4 / 3 {
            let i = *rng.pick(&keyed);
            let key = lines[i].split(" = ").next().unwrap().to_string();
            lines[i] = format!("{key} = {}", rng.pick(&WEIRD));
        }
        // Matrices span lines in the paper's spec: replacing a first line leaves the rest
        // dangling, a malformed spec that must be refused like any other.
        let text = lines.join("\n");
        let spec = d.join(format!("m{case}.toml"));
        std::fs::write(&spec, &text).unwrap();
        let check = kfsc_with(&["check", s(&spec)], &env);
        let run = kfsc_with(&["run", s(&spec), "--out", s(&d.join(format!("o{case}")))], &env);
        for o in [&check, &run] {
            let code = o.status.code();
            assert!(matches!(code, Some(0..=2)), "case {case}: exit {code:?}\n{text}\n{}", stderr(o));
            assert!(!stderr(o).contains("panicked"), "case {case}:\n{text}\n{}", stderr(o));
        }
        let (c, r) = (check.status.code(), run.status.code());
        assert_eq!(
            c == Some(2),
            r == Some(2),
            "case {case}: check {c:?} ({}), run {r:?} ({})\n{text}",
            stderr(&check),
            stderr(&run)
        );
        seen[r.unwrap_or(0) as usize] += 1;
    }
    // The mutations reach both valid runs and refusals (a fuzz test that only ever parsed
    // errors would test nothing).
    assert!(seen[0] >= 3 && seen[2] >= 10, "exit codes 0, 1, 2 seen {seen:?} times");
}

#[test]
fn mutated_csvs_and_options_never_panic_or_hang() {
    let d = scratch("fuzz-csv");
    let (y, m) = model(&d);
    let rows: Vec<String> = std::fs::read_to_string(&y).unwrap().lines().take(600).map(str::to_string).collect();
    let mut rng = Rng(11);
    let garbage = ["nan", "1e400", "", "x", "1,2", "1e300", "-0", "0x10", ",", "inf", "1.5.2", "   7   "];
    for case in 0..15 {
        let mut lines = rows.clone();
        for _ in 0..1 + rng.next() % 3 {
            let i = (rng.next() % lines.len() as u64) as usize;
            lines[i] = rng.pick(&garbage).to_string();
        }
        if case % 5 == 0 {
            lines.iter_mut().for_each(|l| *l = "0".into());
        }
        let csv = d.join(format!("c{case}.csv"));
        std::fs::write(&csv, lines.join("\n")).unwrap();
        for args in [
            vec!["identify", s(&csv), "--order", "auto"],
            vec!["run", "--data", s(&csv), "--order", "2", "--out", s(&d.join(format!("o{case}")))],
            vec!["filter", s(&d.join("f.json")), s(&csv)],
        ] {
            if args[0] == "filter" && !d.join("f.json").exists() {
                ok(&kfsc(&["design", s(&m), "-o", s(&d.join("f.json"))]));
            }
            let o = kfsc(&args);
            assert!(matches!(o.status.code(), Some(0..=2)), "case {case} {args:?}: {}", stderr(&o));
            assert!(!stderr(&o).contains("panicked"), "case {case} {args:?}: {}", stderr(&o));
        }
    }
    let values = ["nan", "-1", "0", "inf", "1e308", "auto", "2.5", "99999999999999999999", "x", "1e-300"];
    for (i, v) in values.iter().enumerate() {
        for flag in ["--regularization", "--horizon", "--relax-factor"] {
            let o = kfsc_with(&["design", s(&m), "--method", "both", flag, v], &[("KFSC_MEMORY_LIMIT", "8M")]);
            assert!(matches!(o.status.code(), Some(0..=2)), "{flag} {v}: {}", stderr(&o));
            assert!(!stderr(&o).contains("panicked"), "{flag} {v} ({i}): {}", stderr(&o));
        }
    }
}
