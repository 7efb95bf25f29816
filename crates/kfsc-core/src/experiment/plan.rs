//! The work of a run as plain data: trials, work units, and the spec's hash.
//!
//! [`plan`] is every Monte Carlo entry point's first step (`kfsc run`, `kfsc check`,
//! `kfsc merge`, `kfsc.run`), and it asks [`crate::budget::check_run`] before it builds
//! anything, so they all refuse the same specs.

use serde::{Deserialize, Serialize};

use super::trial::TrialRow;
use crate::budget::{check_run, RunSize};
use crate::error::{Error, Result};
use crate::identify::Order;
use crate::spec::{SamplesSpec, Spec, SweepPoint};

/// One trial of a run: sweep point, sample length and trial index.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub struct TrialKey {
    /// Index of the sweep point.
    pub point: usize,
    /// Sample length T.
    pub samples: usize,
    /// Trial index.
    pub trial: usize,
}

impl TrialRow {
    /// The row's trial.
    pub fn key(&self) -> TrialKey {
        TrialKey { point: self.point, samples: self.samples, trial: self.trial }
    }
}

/// A work unit: the trials `trial_start..trial_end` at one sweep point and sample length.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Unit {
    /// Its index in [`Plan::units`].
    pub index: usize,
    /// Index of the sweep point.
    pub point: usize,
    /// Sample length T.
    pub samples: usize,
    /// First trial index.
    pub trial_start: usize,
    /// One past the last trial index.
    pub trial_end: usize,
}

impl Unit {
    /// The unit's trials.
    pub fn trials(&self) -> impl Iterator<Item = TrialKey> + '_ {
        (self.trial_start..self.trial_end).map(|trial| TrialKey { point: self.point, samples: self.samples, trial })
    }
}

/// The work of a run, as plain data: a pure function of the spec (not of threads or machines).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Plan {
    /// [`spec_hash`] of the spec.
    pub spec_hash: String,
    /// The sweep points, in order ([`Spec::sweep_points`]; one empty point without a sweep).
    pub points: Vec<SweepPoint>,
    /// The sample lengths, ascending, without repeats.
    pub samples: Vec<usize>,
    /// Trials per point and sample length.
    pub trials: usize,
    /// Trials per unit.
    pub block: usize,
    /// The units, point-major, then by sample length, then by block.
    pub units: Vec<Unit>,
}

impl Plan {
    /// Whether the trial `key` is one of this plan's.
    pub fn contains(&self, key: &TrialKey) -> bool {
        key.point < self.points.len() && self.samples.binary_search(&key.samples).is_ok() && key.trial < self.trials
    }

    /// Indices of the units with a trial absent from `rows`.
    pub fn missing_units(&self, rows: &[TrialRow]) -> Vec<usize> {
        let have: std::collections::HashSet<TrialKey> = rows.iter().map(TrialRow::key).collect();
        self.units.iter().filter(|u| u.trials().any(|k| !have.contains(&k))).map(|u| u.index).collect()
    }
}

fn sorted_lengths(spec: &Spec) -> Vec<usize> {
    let mut lengths = spec.experiment.samples.lengths();
    lengths.sort_unstable();
    lengths.dedup();
    lengths
}

/// A 64-bit FNV-1a hash (16 hex digits) of the canonical spec: everything that determines
/// the plan and the rows, with `threads` left out and the sample lengths sorted. Shards of
/// one run carry the same hash.
pub fn spec_hash(spec: &Spec) -> String {
    let mut canonical = spec.clone();
    canonical.experiment.threads = 0;
    canonical.experiment.samples = SamplesSpec::Many(sorted_lengths(spec));
    fnv1a(&serde_json::to_string(&canonical).unwrap_or_default())
}

/// A 64-bit FNV-1a hash of `text`, as 16 hex digits.
pub fn fnv1a(text: &str) -> String {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in text.bytes() {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    format!("{h:016x}")
}

/// The work units of a simulation spec (validated first; a `[data]` spec is an error).
pub fn plan(spec: &Spec) -> Result<Plan> {
    spec.validate()?;
    if spec.system.is_none() {
        let recorded = if spec.data.is_some() {
            "; a spec on recorded data ([data]) is run by the CLI, `kfsc run FILE`, and in Python by \
             kfsc.identify on the training rows and kfsc.validate on the rest"
        } else {
            ""
        };
        return Err(Error::invalid(
            "system",
            "missing",
            format!("a [system] to simulate (the Monte Carlo experiment){recorded}"),
        ));
    }
    let points = spec.sweep_points();
    let samples = sorted_lengths(spec);
    let (trials, block) = (spec.experiment.trials, spec.experiment.block);
    check_run(&run_size(spec, &points, &samples)?)?;
    let mut units = Vec::new();
    for point in 0..points.len() {
        for &t in &samples {
            for start in (0..trials).step_by(block) {
                let index = units.len();
                units.push(Unit {
                    index,
                    point,
                    samples: t,
                    trial_start: start,
                    trial_end: (start + block).min(trials),
                });
            }
        }
    }
    Ok(Plan { spec_hash: spec_hash(spec), points, samples, trials, block, units })
}

/// The sizes that set a run's memory: the largest over its sweep points.
fn run_size(spec: &Spec, points: &[SweepPoint], samples: &[usize]) -> Result<RunSize> {
    let truth = spec
        .system
        .as_ref()
        .ok_or_else(|| Error::invalid("system", "missing", "a [system] to simulate"))?
        .to_model()?
        .to_innovations()?;
    // A measured input: its table, an attached file's size, and the identification options
    // identification with inputs supports (super::inputs; docs/inputs.md).
    super::inputs::trial_input(spec, &truth, points, samples.last().copied().unwrap_or(0))?;
    let (n, m) = (truth.n(), truth.m());
    let mut size = RunSize {
        outputs: m,
        order: 0,
        samples: samples.last().copied().unwrap_or(0),
        past: 0,
        future: 0,
        horizon: 0,
        trials: points.len().checked_mul(samples.len()).and_then(|c| c.checked_mul(spec.experiment.trials)),
        threads: crate::budget::check_threads(spec.experiment.threads, "experiment.threads (--threads)")?,
    };
    for point in points {
        let at = spec.at_point(point)?;
        let id = at.identification.to_options(Some(n))?;
        let order = match id.order {
            Order::Fixed(k) => k,
            Order::Auto => m * id.past.min(id.future.saturating_sub(1)).max(1),
        };
        size.order = size.order.max(order);
        size.past = size.past.max(id.past);
        size.future = size.future.max(id.future);
        size.horizon = size.horizon.max(at.robust.horizon);
    }
    if truth.inputs() > 0 {
        // With inputs identification stacks `z = [u; y]` (m + m_u rows per step) and each
        // trial keeps `u` beside `y`: checked at that width (check_run checks `m`).
        let width = m + truth.inputs();
        crate::budget::check_identification(
            width,
            size.past,
            size.future,
            "identification.past / identification.future (m + m_u stacked outputs and inputs)",
        )?;
        crate::budget::check_trajectory(size.samples, width, "experiment.samples (--samples; outputs and inputs)")?;
    }
    Ok(size)
}
