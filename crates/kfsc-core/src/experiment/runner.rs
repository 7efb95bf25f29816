//! Running trials: in parallel on a rayon pool, or one work unit on the calling thread.
//!
//! The constants of the guarantees (`tau`, the system norms: [`crate::bounds::constants`])
//! depend only on the true system and can be costly; they are computed once per process
//! and true system, by the first trial that needs them, and only when
//! `[experiment] guarantees` is on. Work units of one run called one by one (an executor's
//! worker) share them too.

use std::collections::HashMap;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, OnceLock};

use rayon::prelude::*;

use super::inputs::{trial_input, TrialInput};
use super::plan::{fnv1a, plan, Plan, TrialKey};
use super::trial::{run_trial_with_inputs, TrialRow, TrialSettings};
use crate::bounds::Constants;
use crate::error::{Error, Result};
use crate::identify::{Detrend, InputOptions};
use crate::model::{InnovationsModel, SystemModel};
use crate::spec::Spec;

/// The constants of one true system, computed on first use.
type LazyConstants = Arc<OnceLock<Option<Constants>>>;

/// The lazy constants of the true system `key` (a hash of its spec), shared by every run of
/// the process on that system.
fn constants_cell(key: String) -> LazyConstants {
    static CELLS: OnceLock<Mutex<HashMap<String, LazyConstants>>> = OnceLock::new();
    let cells = CELLS.get_or_init(Default::default);
    match cells.lock() {
        Ok(mut map) => Arc::clone(map.entry(key).or_default()),
        // A poisoned map (a panic elsewhere) only costs the sharing.
        Err(_) => Arc::new(OnceLock::new()),
    }
}

/// What the trials of a run need: the truth, each point's settings, the lazy constants.
struct Prepared {
    truth: SystemModel,
    truth_inn: InnovationsModel,
    settings: Vec<TrialSettings>,
    input: Option<TrialInput>,
    constants: Option<LazyConstants>,
}

/// The true system and each point's trial settings.
fn prepare(spec: &Spec, plan: &Plan) -> Result<Prepared> {
    let system = spec.system.as_ref().ok_or_else(|| Error::invalid("system", "missing", "a [system] to simulate"))?;
    let truth = system.to_model()?;
    let truth_inn = truth.to_innovations()?;
    let settings = plan
        .points
        .iter()
        .map(|point| {
            let at = spec.at_point(point)?;
            let (robust, auto_regularization) = at.robust.to_options()?;
            // Simulated data are zero-mean: no detrending (a `detrend` key is a spec error).
            let inputs = match truth_inn.inputs() {
                0 => InputOptions::default(),
                _ => at.identification.input_options(Detrend::None, true, "")?,
            };
            Ok(TrialSettings {
                identification: at.identification.to_options(Some(truth_inn.n()))?,
                inputs,
                robust,
                auto_regularization,
                constants: None,
            })
        })
        .collect::<Result<Vec<_>>>()?;
    let input = trial_input(spec, &truth_inn, &plan.points, plan.samples.last().copied().unwrap_or(0))?;
    if let Some(file @ TrialInput::File { .. }) = &input {
        // The plan of a file input is defined without its values (kfsc merge); trials are not.
        file.signal()?;
    }
    let constants =
        spec.experiment.guarantees.then(|| constants_cell(fnv1a(&serde_json::to_string(system).unwrap_or_default())));
    Ok(Prepared { truth, truth_inn, settings, input, constants })
}

fn run_key(prepared: &Prepared, key: TrialKey, base_seed: u64) -> TrialRow {
    let p = prepared;
    // The guarantees need a stable, observable truth; without them rows just lack them.
    let constants =
        || p.constants.as_ref().and_then(|cell| *cell.get_or_init(|| crate::bounds::constants(&p.truth_inn).ok()));
    let settings = &p.settings[key.point];
    let mut row = run_trial_with_inputs(
        &p.truth,
        &p.truth_inn,
        settings,
        p.input.as_ref(),
        &constants,
        key.samples,
        key.trial,
        base_seed,
    );
    row.point = key.point;
    row
}

/// Runs the trials `keys` of `plan` (all of the plan's, see [`Plan::contains`]) on `threads`
/// threads (0: all cores), calling `on_row` as each finishes (from worker threads), and
/// returns the rows sorted by `(point, samples, trial)`. Setting `cancel` stops new trials
/// from starting; the rows finished so far are returned.
pub fn run_trials(
    spec: &Spec,
    plan: &Plan,
    keys: &[TrialKey],
    threads: usize,
    cancel: &AtomicBool,
    on_row: &(dyn Fn(&TrialRow) + Sync),
) -> Result<Vec<TrialRow>> {
    if let Some(k) = keys.iter().find(|k| !plan.contains(k)) {
        return Err(Error::invalid("trial", format!("{k:?}"), "a trial of the plan"));
    }
    let prepared = prepare(spec, plan)?;
    let threads = crate::budget::check_threads(threads, "threads")?;
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .map_err(|e| Error::invalid("threads", threads, format!("a usable thread count ({e})")))?;
    let seed = spec.experiment.seed;
    let mut rows: Vec<TrialRow> = pool.install(|| {
        keys.par_iter()
            .filter_map(|&key| {
                if cancel.load(Ordering::Relaxed) {
                    return None;
                }
                let row = run_key(&prepared, key, seed);
                on_row(&row);
                Some(row)
            })
            .collect()
    });
    rows.sort_by_key(TrialRow::key);
    Ok(rows)
}

/// Runs work unit `index` of `plan(spec)` on the calling thread: its rows, sorted by trial.
/// This is what an executor maps over (`kfsc.run(..., executor=)`): a pure function of the
/// spec and the index.
pub fn run_unit(spec: &Spec, index: usize) -> Result<Vec<TrialRow>> {
    let plan = plan(spec)?;
    let unit = plan
        .units
        .get(index)
        .ok_or_else(|| Error::invalid("unit", index, format!("a unit index below {}", plan.units.len())))?;
    let prepared = prepare(spec, &plan)?;
    Ok(unit.trials().map(|key| run_key(&prepared, key, spec.experiment.seed)).collect())
}
