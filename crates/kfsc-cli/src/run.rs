//! `kfsc run [SPEC]`: the end-to-end pipeline and the paper's Monte Carlo experiment.
//!
//! Files in `--out` (default `./kfsc-out/<spec name>/`):
//! - `trials.jsonl`: one row per finished trial, appended and flushed as it finishes, so a
//!   killed run loses nothing; `--resume` skips the trials already there;
//! - `report.json`, `summary.csv`: the statistics, deterministic (no timings, paths or
//!   thread counts: the same bytes for any thread count);
//! - `run.json`: what is not deterministic (timings, threads, paths, time stamps);
//! - `fig2.svg`, `fig3.svg`: the paper's figures.
//!
//! With `[data]` (or `--data`) instead of `[system]`, the recording is split into a
//! training and a held-out part (see [`crate::data_run`]).

use std::collections::HashSet;
use std::fs::{File, OpenOptions};
use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;
use std::sync::Mutex;
use std::time::{Instant, SystemTime, UNIX_EPOCH};

use indicatif::{ProgressBar, ProgressStyle};
use kfsc_core::experiment::{report, run_trials, Report, TrialRow, TrialSettings};
use kfsc_core::spec::{DataSpec, SamplesSpec, Spec};
use kfsc_core::SystemModel;
use serde_json::json;

use crate::args::{CheckArgs, RunArgs};
use crate::error::{CliError, CliResult};
use crate::files::{json_text, write_output};
use crate::plot;

/// The paper's example, run when no spec is given (also `examples/paper.toml`).
pub const PAPER_SPEC: &str = include_str!("../../../examples/paper.toml");

/// A spec with the command line's overrides applied, and where it came from.
pub struct Loaded {
    /// The spec.
    pub spec: Spec,
    /// Its name (file stem, or `paper` for the embedded example).
    pub name: String,
    /// The folder relative paths in it are resolved against.
    pub base: PathBuf,
}

/// Reads (or embeds) and validates a spec.
pub fn load(path: Option<&Path>) -> CliResult<Loaded> {
    let (text, name, base, origin): (String, String, PathBuf, String) = match path {
        Some(p) => (
            std::fs::read_to_string(p).map_err(|e| CliError::input(format!("{}: cannot read: {e}", p.display())))?,
            p.file_stem().map_or("spec".into(), |s| s.to_string_lossy().into_owned()),
            p.parent().map(Path::to_path_buf).unwrap_or_default(),
            p.display().to_string(),
        ),
        None => (PAPER_SPEC.to_string(), "paper".into(), PathBuf::from("."), "the embedded paper example".into()),
    };
    let spec: Spec = toml::from_str(&text).map_err(|e| CliError::input(format!("{origin}: invalid spec: {e}")))?;
    Ok(Loaded { spec, name, base })
}

/// `kfsc check SPEC`: validates without running.
pub fn check(args: &CheckArgs) -> CliResult<()> {
    let loaded = load(Some(&args.spec))?;
    loaded.spec.validate().map_err(|e| CliError::core(args.spec.display(), e))?;
    let mode = if loaded.spec.system.is_some() { "simulation ([system])" } else { "recorded data ([data])" };
    println!("{}: ok, {mode}", args.spec.display());
    Ok(())
}

/// Applies the flags to the spec (flags win over the file).
fn apply_flags(spec: &mut Spec, args: &RunArgs) -> CliResult<()> {
    if let Some(s) = &args.samples {
        let lengths = s.split(',').map(|t| t.trim().parse::<usize>()).collect::<Result<Vec<_>, _>>().map_err(|_| {
            CliError::input(format!("--samples {s:?}: expected comma-separated whole numbers, e.g. 1000,2000,5000"))
        })?;
        spec.experiment.samples = SamplesSpec::Many(lengths);
    }
    if let Some(t) = args.trials {
        spec.experiment.trials = t;
    }
    if let Some(s) = args.seed {
        spec.experiment.seed = s;
    }
    if let Some(t) = args.threads {
        spec.experiment.threads = t;
    }
    if let Some(d) = &args.data {
        // Relative to where the command runs, not to the spec's folder.
        let path = std::env::current_dir().map(|c| c.join(d)).unwrap_or_else(|_| d.clone());
        spec.system = None;
        spec.data = Some(DataSpec {
            path: path.display().to_string(),
            train_fraction: spec.data.as_ref().map_or(0.7, |d| d.train_fraction),
        });
    }
    Ok(())
}

/// A 64-bit FNV-1a hash of the settings that determine the rows (not trials or threads),
/// so that `--resume` refuses to mix rows of different experiments.
fn settings_hash(spec: &Spec) -> String {
    let key = json!({
        "system": spec.system,
        "identification": spec.identification,
        "robust": spec.robust,
        "seed": spec.experiment.seed,
    })
    .to_string();
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in key.bytes() {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    format!("{h:016x}")
}

/// Reads the rows of a `trials.jsonl`; a torn last line (a kill mid-write) is ignored.
pub fn read_rows(path: &Path) -> CliResult<Vec<TrialRow>> {
    let file = File::open(path).map_err(|e| CliError::input(format!("{}: cannot read: {e}", path.display())))?;
    let lines: Vec<String> = BufReader::new(file)
        .lines()
        .collect::<Result<_, _>>()
        .map_err(|e| CliError::input(format!("{}: cannot read: {e}", path.display())))?;
    let mut rows = Vec::with_capacity(lines.len());
    for (i, line) in lines.iter().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        match serde_json::from_str::<TrialRow>(line) {
            Ok(r) => rows.push(r),
            Err(_) if i + 1 == lines.len() => {}
            Err(e) => return Err(CliError::input(format!("{}: line {}: not a trial row: {e}", path.display(), i + 1))),
        }
    }
    Ok(rows)
}

/// `kfsc run`.
pub fn run(args: &RunArgs) -> CliResult<()> {
    let mut loaded = load(args.spec.as_deref())?;
    apply_flags(&mut loaded.spec, args)?;
    let origin = args.spec.as_ref().map_or("the embedded paper example".to_string(), |p| p.display().to_string());
    loaded.spec.validate().map_err(|e| CliError::core(&origin, e))?;
    let out = args.out.clone().unwrap_or_else(|| PathBuf::from("kfsc-out").join(&loaded.name));
    std::fs::create_dir_all(&out).map_err(|e| CliError::input(format!("{}: cannot create: {e}", out.display())))?;
    if loaded.spec.data.is_some() {
        return crate::data_run::run(&loaded, &out);
    }
    monte_carlo(&loaded, &out, args.resume, &origin)
}

fn monte_carlo(loaded: &Loaded, out: &Path, resume: bool, origin: &str) -> CliResult<()> {
    let spec = &loaded.spec;
    let core = |e| CliError::core(origin, e);
    let system: SystemModel = spec
        .system
        .as_ref()
        .map(|s| s.to_model())
        .transpose()
        .map_err(core)?
        .ok_or_else(|| CliError::input("missing [system]"))?;
    let truth = system.to_innovations().map_err(core)?;
    let (robust, auto_regularization) = spec.robust.to_options().map_err(core)?;
    let settings = TrialSettings {
        identification: spec.identification.to_options(Some(truth.n())).map_err(core)?,
        robust,
        auto_regularization,
        // The guarantees need a stable, observable truth; without them rows just lack them.
        constants: kfsc_core::bounds::constants(&truth).ok(),
    };
    let exp = &spec.experiment;
    let mut lengths = exp.samples.lengths();
    lengths.sort_unstable();
    lengths.dedup();
    let hash = settings_hash(spec);
    let trials_path = out.join("trials.jsonl");
    let run_path = out.join("run.json");

    let mut previous = Vec::new();
    if resume && trials_path.exists() {
        let old: serde_json::Value =
            std::fs::read_to_string(&run_path).ok().and_then(|t| serde_json::from_str(&t).ok()).unwrap_or_default();
        if old["settings_hash"].as_str().is_some_and(|h| h != hash) {
            return Err(CliError::input(format!(
                "{}: --resume: the rows there come from different settings (system, identification, robust or seed); use another --out",
                out.display()
            )));
        }
        previous = read_rows(&trials_path)?;
        // Rewrite without a torn last line before appending.
        let text: String =
            previous.iter().map(|r| format!("{}\n", serde_json::to_string(r).unwrap_or_default())).collect();
        std::fs::write(&trials_path, text).map_err(|e| CliError::input(format!("{}: {e}", trials_path.display())))?;
    } else if trials_path.exists() {
        eprintln!("kfsc: starting afresh in {} (pass --resume to continue the rows already there)", out.display());
        std::fs::write(&trials_path, "").map_err(|e| CliError::input(format!("{}: {e}", trials_path.display())))?;
    }
    let done: HashSet<(usize, usize)> = previous.iter().map(|r| (r.samples, r.trial)).collect();
    let units: Vec<(usize, usize)> =
        lengths.iter().flat_map(|&t| (0..exp.trials).map(move |i| (t, i))).filter(|u| !done.contains(u)).collect();

    let started = SystemTime::now();
    let clock = Instant::now();
    let file = OpenOptions::new()
        .create(true)
        .append(true)
        .open(&trials_path)
        .map_err(|e| CliError::input(format!("{}: cannot write: {e}", trials_path.display())))?;
    let sink = Mutex::new(file);
    let write_error = Mutex::new(None::<String>);
    let bar = ProgressBar::new(units.len() as u64);
    bar.set_style(
        ProgressStyle::with_template("{bar:40} {pos}/{len} trials  {per_sec}  ETA {eta}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let cancel = AtomicBool::new(false);
    let on_row = |row: &TrialRow| {
        let line = serde_json::to_string(row).unwrap_or_default();
        if let Ok(mut f) = sink.lock() {
            if let Err(e) = writeln!(f, "{line}").and_then(|_| f.flush()) {
                if let Ok(mut w) = write_error.lock() {
                    w.get_or_insert(e.to_string());
                }
            }
        }
        bar.inc(1);
    };
    let new_rows = run_trials(&system, &settings, &units, exp.seed, exp.threads, &cancel, &on_row).map_err(core)?;
    bar.finish_and_clear();
    if let Some(e) = write_error.into_inner().ok().flatten() {
        return Err(CliError::input(format!("{}: cannot write: {e}", trials_path.display())));
    }
    let wall = clock.elapsed().as_secs_f64();

    let mut rows = previous;
    rows.extend(new_rows);
    rows.retain(|r| lengths.contains(&r.samples) && r.trial < exp.trials);
    rows.sort_by_key(|r| (r.samples, r.trial));
    let rep = report(&rows, exp.condition_rho);
    write_reports(out, &rep)?;
    plot::figures(out, &rows, &rep)?;

    let run_doc = json!({
        "kfsc_version": env!("CARGO_PKG_VERSION"),
        "spec": origin,
        "settings_hash": hash,
        "out": out.display().to_string(),
        "threads": if exp.threads == 0 { rayon_threads() } else { exp.threads },
        "trials_run_now": units.len(),
        "trials_resumed": done.len(),
        "wall_seconds": wall,
        "started_unix": started.duration_since(UNIX_EPOCH).map(|d| d.as_secs()).unwrap_or(0),
        "mean_trial_seconds": if rows.is_empty() { 0.0 } else { rows.iter().map(|r| {
            let t = r.timings; t.simulate + t.identify + t.ce + t.robust + t.evaluate
        }).sum::<f64>() / rows.len() as f64 },
    });
    write_output(Some(&run_path), &json_text(&run_doc))?;
    crate::summary::print(&rows, &rep, &truth, out, wall);
    Ok(())
}

fn rayon_threads() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}

/// Writes `report.json` and `summary.csv`.
pub fn write_reports(out: &Path, rep: &Report) -> CliResult<()> {
    write_output(Some(&out.join("report.json")), &json_text(rep))?;
    let mut csv = String::from(
        "samples,trials,failed,ce_mean,ce_median,ce_p95,ce_p97_5,ce_max,robust_mean,robust_median,robust_p95,robust_p97_5,robust_max,\
         conditioned_frequency,cond_ce_max,cond_robust_max,worst_case_reduction,max_robust_over_ce,relaxed,fell_back\n",
    );
    let f = |x: f64| if x.is_nan() { String::new() } else { format!("{x}") };
    for s in &rep.per_samples {
        let stats = |o: Option<kfsc_core::experiment::Summary>| match o {
            Some(v) => [v.mean, v.median, v.p95, v.p97_5, v.max].map(f).join(","),
            None => ",,,,".into(),
        };
        let cmax = |o: Option<kfsc_core::experiment::Summary>| o.map_or(String::new(), |v| f(v.max));
        csv.push_str(&format!(
            "{},{},{},{},{},{},{},{},{},{},{},{}\n",
            s.samples,
            s.trials,
            s.failed,
            stats(s.all.ce_j_state),
            stats(s.all.robust_j_state),
            f(s.conditioned_frequency),
            cmax(s.conditioned.ce_j_state),
            cmax(s.conditioned.robust_j_state),
            f(s.worst_case_reduction),
            f(s.max_robust_over_ce),
            s.relaxed,
            s.fell_back
        ));
    }
    write_output(Some(&out.join("summary.csv")), &csv)
}
