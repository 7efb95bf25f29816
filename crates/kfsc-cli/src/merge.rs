//! `kfsc merge DIR...`: combines the folders of `kfsc run --shard i/k` into one run.
//!
//! The shards must come from one spec (the same [`spec_hash`] of their `spec.json`); every
//! work unit of the plan must be complete in some shard. The merged folder holds the rows
//! of all shards (sorted), and the report, summary and figures, byte for byte those of the
//! unsharded run. Merging again into the folder of an earlier merge of the same spec
//! replaces it; a folder holding any other run is refused unless `--force`.

use std::collections::HashSet;
use std::path::PathBuf;

use kfsc_core::experiment::{plan, spec_hash, TrialRow};
use serde_json::json;

use crate::args::MergeArgs;
use crate::error::{CliError, CliResult};
use crate::files::{json_text, write_output};
use crate::run::{finish, read_rows, read_spec_json, settings_hash, truth, write_spec};

/// How many missing units an error lists before it summarises.
const LISTED: usize = 20;

/// `kfsc merge`.
pub fn run(args: &MergeArgs) -> CliResult<()> {
    let first = &args.dirs[0];
    let spec = read_spec_json(first)?;
    let hash = spec_hash(&spec);
    let origin = first.join("spec.json").display().to_string();
    for dir in &args.dirs[1..] {
        let other = spec_hash(&read_spec_json(dir)?);
        if other != hash {
            return Err(CliError::input(format!(
                "{} and {} are shards of different specs (spec hashes {hash} and {other}); merge only the shards of one run",
                first.display(),
                dir.display()
            )));
        }
    }
    let plan = plan(&spec).map_err(|e| CliError::core(&origin, e))?;
    let mut seen = HashSet::new();
    let mut rows: Vec<TrialRow> = Vec::new();
    for dir in &args.dirs {
        let path = dir.join("trials.jsonl");
        if !path.exists() {
            continue;
        }
        // A trial computed by two shards is the same row; it counts once.
        rows.extend(read_rows(&path)?.into_iter().filter(|r| plan.contains(&r.key()) && seen.insert(r.key())));
    }
    rows.sort_by_key(TrialRow::key);
    let missing = plan.missing_units(&rows);
    if !missing.is_empty() {
        let listed: Vec<String> = missing
            .iter()
            .take(LISTED)
            .map(|&i| {
                let u = &plan.units[i];
                format!("{i} (point {}, T = {}, trials {}..{})", u.point, u.samples, u.trial_start, u.trial_end)
            })
            .collect();
        let more = if missing.len() > LISTED { format!(" and {} more", missing.len() - LISTED) } else { String::new() };
        return Err(CliError::input(format!(
            "{} of {} work units are missing or incomplete: {}{more}; run their shards (kfsc run SPEC --shard i/k, \
             with --resume to finish a killed one) and merge again",
            missing.len(),
            plan.units.len(),
            listed.join(", ")
        )));
    }
    let run_docs: Vec<serde_json::Value> = args
        .dirs
        .iter()
        .map(|d| {
            std::fs::read_to_string(d.join("run.json"))
                .ok()
                .and_then(|t| serde_json::from_str(&t).ok())
                .unwrap_or_default()
        })
        .collect();
    let name = run_docs[0]["name"].as_str().map_or_else(|| "merged".to_string(), str::to_string);
    // The shards' compute time, summed (they may have run at the same time).
    let wall: f64 = run_docs.iter().filter_map(|v| v["wall_seconds"].as_f64()).sum();
    let out = args.out.clone().unwrap_or_else(|| PathBuf::from("kfsc-out").join(&name));
    if let Some(d) = args.dirs.iter().find(|d| crate::outdir::same_dir(d, &out)) {
        return Err(CliError::input(format!(
            "--output {}: is the input {}; merging into one of the shards would overwrite its rows; choose another -o/--output",
            out.display(),
            d.display()
        )));
    }
    // Merging the same shards again (a re-submitted job) replaces the earlier merge of the
    // same spec; any other run in the folder needs --force.
    let remerge = crate::outdir::kind(&out).as_deref() == Some("merge")
        && read_spec_json(&out).is_ok_and(|old| spec_hash(&old) == hash);
    crate::outdir::claim(&out, false, args.force || remerge)?;
    crate::outdir::write_manifest(&out, "merge", crate::outdir::RUN_FILES)?;
    let text: String = rows.iter().map(|r| format!("{}\n", serde_json::to_string(r).unwrap_or_default())).collect();
    write_output(Some(&out.join("trials.jsonl")), &text)?;
    write_spec(&out, &spec)?;
    let run_doc = json!({
        "kfsc_version": env!("CARGO_PKG_VERSION"),
        "name": name,
        "spec": origin,
        "settings_hash": settings_hash(&spec),
        "spec_hash": hash,
        "shard": serde_json::Value::Null,
        "merged_from": args.dirs.iter().map(|d| d.display().to_string()).collect::<Vec<_>>(),
        "units": plan.units.len(),
        "units_total": plan.units.len(),
        "out": out.display().to_string(),
        "shards_wall_seconds": wall,
    });
    write_output(Some(&out.join("run.json")), &json_text(&run_doc))?;
    let truth = truth(&spec, &origin)?;
    finish(&out, &spec, &rows, &truth, wall, &origin)
}
