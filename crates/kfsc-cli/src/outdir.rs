//! Output folders: each run claims its `-o/--output` folder and lists its files in `manifest.json`.
//!
//! A folder holding another run (a `manifest.json`, or, from before manifests, any of the
//! files a run writes) is refused with exit 2 unless `--resume` continues it or `--force`
//! replaces it; `--force` removes the files that run's manifest lists (or, without one, the
//! file names kfsc writes), and nothing else in the folder.

use std::path::{Path, PathBuf};

use serde_json::{json, Value};

use crate::error::{CliError, CliResult};
use crate::files::{json_text, write_output};

/// The files of a Monte Carlo run (or shard, or merge).
pub const RUN_FILES: &[&str] = &[
    "trials.jsonl",
    "report.json",
    "summary.csv",
    "run.json",
    "spec.json",
    "fig2.svg",
    "fig3.svg",
    "fig_bounds.svg",
    "fig_sweep.svg",
    "manifest.json",
];

/// The files of a run on a recording.
pub const DATA_FILES: &[&str] = &["report.json", "predictions.csv", "manifest.json"];

const MANIFEST: &str = "manifest.json";

/// The files of the run in `out`, if it holds one: its manifest's list, or the kfsc files
/// present in a folder written before manifests existed.
fn existing_run(out: &Path) -> CliResult<Option<(String, Vec<String>)>> {
    let path = out.join(MANIFEST);
    if path.exists() {
        let text = std::fs::read_to_string(&path)
            .map_err(|e| CliError::input(format!("{}: cannot read: {e}", path.display())))?;
        let doc: Value = serde_json::from_str(&text)
            .map_err(|e| CliError::input(format!("{}: not a kfsc manifest: {e}", path.display())))?;
        let files = doc["files"]
            .as_array()
            .ok_or_else(|| CliError::input(format!("{}: not a kfsc manifest (no `files` list)", path.display())))?
            .iter()
            .filter_map(|f| f.as_str().map(str::to_string))
            .collect();
        return Ok(Some((doc["kind"].as_str().unwrap_or("run").to_string(), files)));
    }
    let present: Vec<String> =
        RUN_FILES.iter().chain(DATA_FILES).filter(|f| out.join(f).exists()).map(|f| f.to_string()).collect();
    Ok((!present.is_empty()).then(|| ("run".to_string(), present)))
}

/// Makes `out` ready for a new run: created if missing; refused if it holds another run,
/// unless `resume` (continue it) or `force` (remove its files first).
pub fn claim(out: &Path, resume: bool, force: bool) -> CliResult<()> {
    std::fs::create_dir_all(out).map_err(|e| CliError::input(format!("{}: cannot create: {e}", out.display())))?;
    let Some((kind, files)) = existing_run(out)? else {
        return Ok(());
    };
    if resume {
        if kind == "data" {
            return Err(CliError::input(format!(
                "{}: --resume: the folder holds a run on a recording, which has no trials to continue",
                out.display()
            )));
        }
        return Ok(());
    }
    if !force {
        return Err(CliError::input(format!(
            "{}: holds another kfsc run ({} files: {}); pass --force to replace it (removes those files only), \
             --resume to continue it, or choose another -o/--output",
            out.display(),
            files.len(),
            files.join(", ")
        )));
    }
    for f in &files {
        // Only plain names in the folder itself: a manifest cannot point elsewhere.
        let name = Path::new(f);
        if name.components().count() != 1 || name.file_name().is_none() {
            continue;
        }
        let path = out.join(name);
        if path.is_file() {
            std::fs::remove_file(&path)
                .map_err(|e| CliError::input(format!("{}: cannot remove: {e}", path.display())))?;
        }
    }
    Ok(())
}

/// Writes `manifest.json`: the run's kind and the files it writes.
pub fn write_manifest(out: &Path, kind: &str, files: &[&str]) -> CliResult<()> {
    let doc = json!({ "kfsc_manifest": 1, "kind": kind, "files": files });
    write_output(Some(&out.join(MANIFEST)), &json_text(&doc))
}

/// Whether two paths are the same folder (after resolving links; a missing path is only
/// the same as itself).
pub fn same_dir(a: &Path, b: &Path) -> bool {
    let canon = |p: &Path| -> PathBuf { std::fs::canonicalize(p).unwrap_or_else(|_| p.to_path_buf()) };
    canon(a) == canon(b)
}

/// Rewrites `manifest.json` at the end of a run to list only the files it wrote.
pub fn settle(out: &Path) -> CliResult<()> {
    let Some((kind, files)) = existing_run(out)? else {
        return Ok(());
    };
    let present: Vec<&str> =
        files.iter().map(String::as_str).filter(|f| *f == MANIFEST || out.join(f).is_file()).collect();
    write_manifest(out, &kind, &present)
}

/// The kind in the manifest of the run in `out` (`experiment`, `shard`, `merge`, `data`), if
/// it has one.
pub fn kind(out: &Path) -> Option<String> {
    let text = std::fs::read_to_string(out.join(MANIFEST)).ok()?;
    let doc: Value = serde_json::from_str(&text).ok()?;
    doc["kind"].as_str().map(str::to_string)
}
