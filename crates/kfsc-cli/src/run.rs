//! `kfsc run [SPEC]`: the end-to-end pipeline and the paper's Monte Carlo experiment.
//!
//! Files in `-o/--output` (default `./kfsc-out/<spec name>/`):
//! - `trials.jsonl`: one row per finished trial, appended and flushed as it finishes, so a
//!   killed run loses nothing; `--resume` skips the trials already there;
//! - `report.json`, `summary.csv`: the statistics, deterministic (no timings, paths or
//!   thread counts: the same bytes for any thread count);
//! - `run.json`: what is not deterministic (timings, threads, paths, time stamps);
//! - `spec.json`: the spec the rows come from (read by `kfsc merge` and `kfsc plot`);
//! - `fig2.svg`, `fig3.svg`, `fig_bounds.svg`: the paper's figures; with a `[sweep]`,
//!   `fig_sweep.svg` instead.
//!
//! `--shard i/k` computes only the work units with index `i` modulo `k` (rows, `spec.json`
//! and `run.json`, no report); `kfsc merge` ([`crate::merge`]) combines the shards.
//!
//! - `manifest.json`: the files of the run (see [`crate::outdir`]): a new run into a
//!   folder holding another one is refused unless `--force` (which removes that run's files
//!   and only those) or `--resume`.
//!
//! With `[data]` (or `--data`) instead of `[system]`, the recording is split into a
//! training and a held-out part (see [`crate::data_run`]); the flags of a Monte Carlo run
//! (`--samples`, `--trials`, `--seed`, `--threads`, `--resume`, `--shard`) are errors there.
//!
//! A run in which every trial failed exits with status 1 and the most common reasons.

use std::collections::HashSet;
use std::fs::{File, OpenOptions};
use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;
use std::sync::Mutex;
use std::time::{Instant, SystemTime, UNIX_EPOCH};

use indicatif::{ProgressBar, ProgressStyle};
use kfsc_core::experiment::{
    fnv1a, plan, report_for, run_trials, RunReport, SampleStats, Summary, TrialKey, TrialRow, Unit,
};
use kfsc_core::spec::{DataSpec, SamplesSpec, Spec};
use kfsc_core::{InnovationsModel, SystemModel};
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

/// Reads (or embeds) a spec.
pub fn load(path: Option<&Path>) -> CliResult<Loaded> {
    load_or(path, PAPER_SPEC, "paper")
}

/// Reads the spec at `path`, or without one the text `fallback` named `name`.
fn load_or(path: Option<&Path>, fallback: &str, fallback_name: &str) -> CliResult<Loaded> {
    let (text, name, base, origin): (String, String, PathBuf, String) = match path {
        Some(p) => (
            std::fs::read_to_string(p).map_err(|e| CliError::input(format!("{}: cannot read: {e}", p.display())))?,
            p.file_stem().map_or("spec".into(), |s| s.to_string_lossy().into_owned()),
            p.parent().map(Path::to_path_buf).unwrap_or_default(),
            p.display().to_string(),
        ),
        None => (
            fallback.to_string(),
            fallback_name.into(),
            PathBuf::from("."),
            format!("the embedded {fallback_name} example"),
        ),
    };
    let spec: Spec = toml::from_str(&text).map_err(|e| CliError::input(format!("{origin}: invalid spec: {e}")))?;
    Ok(Loaded { spec, name, base })
}

/// `kfsc check SPEC`: validates without running, with the checks `kfsc run` makes before
/// it starts (the spec, Assumption 1 on the system, the memory budget of the plan; for
/// `[data]`, the recording and the budget of its identification and design).
pub fn check(args: &CheckArgs) -> CliResult<()> {
    let mut loaded = load(Some(&args.spec))?;
    loaded.spec.validate().map_err(|e| CliError::core(args.spec.display(), e))?;
    if loaded.spec.system.is_some() {
        crate::simulate::attach_input_file(&mut loaded.spec, &loaded.base, &args.spec.display().to_string())?;
    }
    if loaded.spec.data.is_some() {
        let data = crate::data_run::prepare(&loaded)?;
        let inputs = data.input.as_ref().map_or(String::new(), |i| format!(" and {} inputs", i.u.ncols()));
        println!(
            "{}: ok, recorded data ([data]): {} samples x {} outputs{inputs}, {} for training",
            args.spec.display(),
            data.y.nrows(),
            data.y.ncols(),
            data.train
        );
        return Ok(());
    }
    if loaded.spec.system.is_some() {
        let p = plan(&loaded.spec).map_err(|e| CliError::core(args.spec.display(), e))?;
        println!(
            "{}: ok, simulation ([system]): {} sweep point(s) x {} sample length(s) x {} trial(s), {} work units of up to {} trials",
            args.spec.display(),
            p.points.len(),
            p.samples.len(),
            p.trials,
            p.units.len(),
            p.block
        );
    } else {
        println!("{}: ok, recorded data ([data])", args.spec.display());
    }
    Ok(())
}

/// Applies the flags to the spec (flags win over the file). With a recording, the flags of
/// a Monte Carlo run are errors, not silently ignored.
fn apply_flags(spec: &mut Spec, args: &RunArgs) -> CliResult<()> {
    if args.data.is_some() || spec.data.is_some() {
        let ignored = [
            ("--samples", args.samples.is_some()),
            ("--trials", args.trials.is_some()),
            ("--seed", args.seed.is_some()),
            ("--threads", args.threads.is_some()),
            ("--resume", args.resume),
            ("--shard", args.shard.is_some()),
        ];
        if let Some((flag, _)) = ignored.iter().find(|(_, given)| *given) {
            return Err(CliError::input(format!(
                "{flag}: a Monte Carlo option, but this run scores a recording ([data] or --data), \
                 which has no trials, lengths, seeds or shards; drop {flag}"
            )));
        }
    }
    if let Some(o) = &args.order {
        spec.identification.order = Some(match o.parse::<usize>() {
            Ok(n) => kfsc_core::spec::OrderSpec::Fixed(n),
            Err(_) => kfsc_core::spec::OrderSpec::Named(o.clone()),
        });
    }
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
        // Relative to where the command runs, not to the spec's folder; `-` is standard input.
        let here = |p: &PathBuf| {
            if p.as_os_str() == "-" {
                p.clone()
            } else {
                std::env::current_dir().map(|c| c.join(p)).unwrap_or_else(|_| p.clone())
            }
        };
        let path = here(d);
        let inputs = args.inputs.as_ref().map(here);
        // The recording replaces the simulated system and the input that drives it; the
        // spec's [data] input keys belong to its own recording.
        spec.system = None;
        spec.input = None;
        spec.data = Some(DataSpec {
            path: path.display().to_string(),
            train_fraction: spec.data.as_ref().map_or(0.7, |d| d.train_fraction),
            inputs: inputs.map(|u| u.display().to_string()),
            input_columns: None,
        });
    }
    Ok(())
}

/// A hash of the settings that determine the rows (not trials, lengths or threads), so that
/// `--resume` refuses to mix rows of different experiments.
pub fn settings_hash(spec: &Spec) -> String {
    let mut key = json!({
        "system": spec.system,
        "identification": spec.identification,
        "robust": spec.robust,
        "seed": spec.experiment.seed,
    });
    // Without a sweep the key is what it was before sweeps existed, so older runs resume.
    if !spec.sweep.is_empty() {
        key["sweep"] = json!(spec.sweep);
    }
    // Likewise without an input; with one, the table (for a file, its path and the hash of
    // its values) is part of the key, so --resume refuses a changed input file.
    if let Some(input) = &spec.input {
        key["input"] = json!(input);
    }
    fnv1a(&key.to_string())
}

/// `--shard i/k`: the units with index `i` modulo `k`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Shard {
    /// `i`.
    pub index: usize,
    /// `k`.
    pub count: usize,
}

impl Shard {
    fn parse(text: &str) -> CliResult<Shard> {
        let bad = || CliError::input(format!("--shard {text:?}: expected i/k with 0 <= i < k, e.g. 0/4"));
        let (i, k) = text.split_once('/').ok_or_else(bad)?;
        let (index, count) =
            (i.trim().parse::<usize>().map_err(|_| bad())?, k.trim().parse::<usize>().map_err(|_| bad())?);
        if index >= count {
            return Err(bad());
        }
        Ok(Shard { index, count })
    }

    fn holds(&self, unit: &Unit) -> bool {
        unit.index % self.count == self.index
    }
}

impl std::fmt::Display for Shard {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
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
    // `--data` without a spec starts from the defaults, not from the paper's example: its
    // order and horizons belong to the paper's system, not to the recording.
    let mut loaded = match (&args.spec, &args.data) {
        (None, Some(d)) => {
            let name = if d.as_os_str() == "-" {
                "stdin".into()
            } else {
                d.file_stem().map_or("data".into(), |s| s.to_string_lossy().into_owned())
            };
            load_or(None, "", &name)?
        }
        _ => load(args.spec.as_deref())?,
    };
    apply_flags(&mut loaded.spec, args)?;
    if loaded.spec.data.is_some() && loaded.spec.identification.order.is_none() {
        return Err(CliError::input(
            "[identification] order: missing; a recording has no true order to take it from: \
             pass --order n (or --order auto) or set [identification] order in the spec",
        ));
    }
    let shard = args.shard.as_deref().map(Shard::parse).transpose()?;
    let origin = match (&args.spec, &args.data) {
        (Some(p), _) => p.display().to_string(),
        (None, Some(d)) => format!("--data {}", d.display()),
        (None, None) => "the embedded paper example".to_string(),
    };
    loaded.spec.validate().map_err(|e| CliError::core(&origin, e))?;
    let default_out = match shard {
        Some(s) => format!("{}-shard-{}-of-{}", loaded.name, s.index, s.count),
        None => loaded.name.clone(),
    };
    let out = args.out.clone().unwrap_or_else(|| PathBuf::from("kfsc-out").join(default_out));
    if loaded.spec.data.is_some() {
        // Read and check the recording before the folder is touched.
        let data = crate::data_run::prepare(&loaded)?;
        crate::outdir::claim(&out, false, args.force)?;
        crate::outdir::write_manifest(&out, "data", crate::outdir::DATA_FILES)?;
        return crate::data_run::run(&data, &out);
    }
    // A file input is read (relative to the spec's folder) and attached before the plan,
    // which checks its size; the hash of its values enters spec.json and the run's hashes.
    crate::simulate::attach_input_file(&mut loaded.spec, &loaded.base, &origin)?;
    let plan = plan(&loaded.spec).map_err(|e| CliError::core(&origin, e))?;
    crate::outdir::claim(&out, args.resume, args.force)?;
    crate::outdir::write_manifest(
        &out,
        if shard.is_some() { "shard" } else { "experiment" },
        crate::outdir::RUN_FILES,
    )?;
    monte_carlo(&loaded, &plan, &out, args.resume, shard, &origin)
}

/// The true system of a simulation spec, in innovations form.
pub fn truth(spec: &Spec, origin: &str) -> CliResult<InnovationsModel> {
    let core = |e| CliError::core(origin, e);
    let system: SystemModel = spec
        .system
        .as_ref()
        .map(|s| s.to_model())
        .transpose()
        .map_err(core)?
        .ok_or_else(|| CliError::input(format!("{origin}: missing [system]")))?;
    system.to_innovations().map_err(core)
}

fn monte_carlo(
    loaded: &Loaded,
    plan: &kfsc_core::experiment::Plan,
    out: &Path,
    resume: bool,
    shard: Option<Shard>,
    origin: &str,
) -> CliResult<()> {
    let spec = &loaded.spec;
    let core = |e| CliError::core(origin, e);
    let truth = truth(spec, origin)?;
    let exp = &spec.experiment;
    let hash = settings_hash(spec);
    let shard_text = shard.map(|s| s.to_string());
    let trials_path = out.join("trials.jsonl");
    let run_path = out.join("run.json");

    let mut previous = Vec::new();
    if resume && trials_path.exists() {
        let old: serde_json::Value =
            std::fs::read_to_string(&run_path).ok().and_then(|t| serde_json::from_str(&t).ok()).unwrap_or_default();
        if old["settings_hash"].as_str().is_some_and(|h| h != hash) {
            return Err(CliError::input(format!(
                "{}: --resume: the rows there come from different settings (system, input, identification, robust, sweep or seed); use another -o/--output",
                out.display()
            )));
        }
        let old_shard = old["shard"].as_str().map(str::to_string);
        if old.get("settings_hash").is_some() && old_shard != shard_text {
            return Err(CliError::input(format!(
                "{}: --resume: the rows there are of {}; pass the same --shard",
                out.display(),
                old_shard.map_or("the whole run".to_string(), |s| format!("shard {s}"))
            )));
        }
        previous = read_rows(&trials_path)?;
        // Rewrite without a torn last line before appending.
        let text: String =
            previous.iter().map(|r| format!("{}\n", serde_json::to_string(r).unwrap_or_default())).collect();
        std::fs::write(&trials_path, text).map_err(|e| CliError::input(format!("{}: {e}", trials_path.display())))?;
    } else if trials_path.exists() {
        // Only a folder `outdir::claim` emptied of an earlier run gets here (--force).
        std::fs::write(&trials_path, "").map_err(|e| CliError::input(format!("{}: {e}", trials_path.display())))?;
    }
    let units: Vec<&Unit> = plan.units.iter().filter(|u| shard.is_none_or(|s| s.holds(u))).collect();
    let wanted: HashSet<TrialKey> = units.iter().flat_map(|u| u.trials()).collect();
    let done: HashSet<TrialKey> = previous.iter().map(TrialRow::key).filter(|k| wanted.contains(k)).collect();
    let keys: Vec<TrialKey> = units.iter().flat_map(|u| u.trials()).filter(|k| !done.contains(k)).collect();

    let started = SystemTime::now();
    let clock = Instant::now();
    let file = OpenOptions::new()
        .create(true)
        .append(true)
        .open(&trials_path)
        .map_err(|e| CliError::input(format!("{}: cannot write: {e}", trials_path.display())))?;
    let sink = Mutex::new(file);
    let write_error = Mutex::new(None::<String>);
    let bar = ProgressBar::new(keys.len() as u64);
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
    let new_rows = run_trials(spec, plan, &keys, exp.threads, &cancel, &on_row).map_err(core)?;
    bar.finish_and_clear();
    if let Some(e) = write_error.into_inner().ok().flatten() {
        return Err(CliError::input(format!("{}: cannot write: {e}", trials_path.display())));
    }
    let wall = clock.elapsed().as_secs_f64();

    let mut rows = previous;
    rows.extend(new_rows);
    rows.retain(|r| wanted.contains(&r.key()));
    rows.sort_by_key(TrialRow::key);
    rows.dedup_by_key(|r| r.key());
    write_spec(out, spec)?;
    let run_doc = json!({
        "kfsc_version": env!("CARGO_PKG_VERSION"),
        "name": loaded.name,
        "spec": origin,
        "settings_hash": hash,
        "spec_hash": plan.spec_hash,
        "shard": shard_text,
        "units": units.len(),
        "units_total": plan.units.len(),
        "out": out.display().to_string(),
        "threads": if exp.threads == 0 { rayon_threads() } else { exp.threads },
        "trials_run_now": keys.len(),
        "trials_resumed": done.len(),
        "wall_seconds": wall,
        "started_unix": started.duration_since(UNIX_EPOCH).map(|d| d.as_secs()).unwrap_or(0),
        "mean_trial_seconds": if rows.is_empty() { 0.0 } else { rows.iter().map(|r| {
            let t = r.timings; t.simulate + t.identify + t.ce + t.robust + t.evaluate
        }).sum::<f64>() / rows.len() as f64 },
    });
    write_output(Some(&run_path), &json_text(&run_doc))?;
    match shard {
        Some(s) if s.count > 1 => {
            println!(
                "kfsc run: shard {s}: {} of {} units, {} trials ({} run now) in {wall:.1} s into {}",
                units.len(),
                plan.units.len(),
                rows.len(),
                keys.len(),
                out.display()
            );
            println!("  combine the shards with: kfsc merge DIR... -o DIR");
            crate::outdir::settle(out)
        }
        _ => finish(out, spec, &rows, &truth, wall, origin),
    }
}

/// Writes the report, summary and figures of a whole run's rows and prints the summary.
pub fn finish(
    out: &Path,
    spec: &Spec,
    rows: &[TrialRow],
    truth: &InnovationsModel,
    wall: f64,
    origin: &str,
) -> CliResult<()> {
    let rep = report_for(spec, rows).map_err(|e| CliError::core(origin, e))?;
    write_reports(out, &rep)?;
    plot::figures(out, rows, &rep)?;
    crate::outdir::settle(out)?;
    match &rep {
        RunReport::Single(r) => crate::summary::print(rows, r, truth, out, wall),
        RunReport::Sweep(r) => crate::summary::print_sweep(rows.len(), r, out, wall),
    }
    all_failed(rows)
}

/// An error (exit 1) when every trial failed, with the most common reasons.
fn all_failed(rows: &[TrialRow]) -> CliResult<()> {
    if rows.is_empty() || rows.iter().any(|r| r.failure.is_none()) {
        return Ok(());
    }
    let mut counts: std::collections::BTreeMap<String, usize> = std::collections::BTreeMap::new();
    for r in rows {
        if let Some(f) = &r.failure {
            *counts.entry(f.split(':').take(2).collect::<Vec<_>>().join(":")).or_insert(0) += 1;
        }
    }
    let mut common: Vec<(String, usize)> = counts.into_iter().collect();
    common.sort_by(|a, b| b.1.cmp(&a.1).then_with(|| a.0.cmp(&b.0)));
    let listed: Vec<String> = common.iter().take(3).map(|(why, n)| format!("{n}x {why}")).collect();
    Err(CliError::Failure(format!(
        "every one of the {} trials failed; most common reasons: {}",
        rows.len(),
        listed.join("; ")
    )))
}

/// Writes `spec.json`: the spec the rows come from (what `kfsc merge` and `kfsc plot` read).
pub fn write_spec(out: &Path, spec: &Spec) -> CliResult<()> {
    let mut canonical = spec.clone();
    canonical.experiment.threads = 0;
    write_output(Some(&out.join("spec.json")), &json_text(&canonical))
}

/// Reads a run folder's `spec.json`.
pub fn read_spec_json(dir: &Path) -> CliResult<Spec> {
    let path = dir.join("spec.json");
    let text = std::fs::read_to_string(&path).map_err(|e| {
        CliError::input(format!("{}: cannot read ({e}); is {} a kfsc run folder?", path.display(), dir.display()))
    })?;
    serde_json::from_str(&text).map_err(|e| CliError::input(format!("{}: not a kfsc spec: {e}", path.display())))
}

fn rayon_threads() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}

/// The statistics columns of `summary.csv`, after the leading ones.
const STATS_HEADER: &str = "trials,failed,robust_failed,ce_mean,ce_median,ce_p95,ce_p97_5,ce_max,robust_mean,robust_median,robust_p95,robust_p97_5,robust_max,\
         conditioned_frequency,cond_ce_max,cond_robust_max,worst_case_reduction,max_robust_over_ce,relaxed,fell_back";

fn stats_columns(s: &SampleStats) -> String {
    let f = |x: f64| if x.is_nan() { String::new() } else { format!("{x}") };
    let stats = |o: Option<Summary>| match o {
        Some(v) => [v.mean, v.median, v.p95, v.p97_5, v.max].map(f).join(","),
        None => ",,,,".into(),
    };
    let cmax = |o: Option<Summary>| o.map_or(String::new(), |v| f(v.max));
    format!(
        "{},{},{},{},{},{},{},{},{},{},{},{}",
        s.trials,
        s.failed,
        s.robust_failed,
        stats(s.all.ce_j_state),
        stats(s.all.robust_j_state),
        f(s.conditioned_frequency),
        cmax(s.conditioned.ce_j_state),
        cmax(s.conditioned.robust_j_state),
        f(s.worst_case_reduction),
        f(s.max_robust_over_ce),
        s.relaxed,
        s.fell_back
    )
}

/// Writes `report.json` and `summary.csv` (one row per sample length; with a sweep, per
/// point and sample length, the swept keys' values first).
pub fn write_reports(out: &Path, rep: &RunReport) -> CliResult<()> {
    write_output(Some(&out.join("report.json")), &json_text(rep))?;
    let csv = match rep {
        RunReport::Single(r) => {
            let mut csv = format!("samples,{STATS_HEADER}\n");
            for s in &r.per_samples {
                csv.push_str(&format!("{},{}\n", s.samples, stats_columns(s)));
            }
            csv
        }
        RunReport::Sweep(r) => {
            let mut csv = format!("point,{},samples,{STATS_HEADER}\n", r.sweep.join(","));
            for p in &r.points {
                let values: Vec<String> = p.values.values().map(|v| v.to_string().replace('"', "")).collect();
                for s in &p.per_samples {
                    csv.push_str(&format!("{},{},{},{}\n", p.point, values.join(","), s.samples, stats_columns(s)));
                }
            }
            csv
        }
    };
    write_output(Some(&out.join("summary.csv")), &csv)
}
