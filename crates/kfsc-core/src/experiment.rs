//! The Monte Carlo experiment of Sec. 6 (Figures 2 and 3): for each sample length and
//! trial, simulate the true system, identify, design the CE and robust filters, and
//! evaluate both exactly; then the statistics of method.md section 6.
//!
//! Reproducibility: a trial's random stream is a pure function of
//! `(base seed, samples, trial)` ([`trial_seed`]); trials run in parallel on a rayon pool,
//! but each trial's linear algebra is sequential and the statistics are aggregated in
//! sorted `(samples, trial)` order, so results do not depend on the thread count.
//!
//! Scale-out: a run is a list of independent work units ([`plan`]): (sweep point, sample
//! length, block of `[experiment] block` trials), numbered point-major, then by sample
//! length, then by block. A unit is a pure function of the spec and its index
//! ([`run_unit`]); the report of a set of rows ([`report_for`]) does not depend on who
//! computed them. The seed of a trial does not depend on the sweep point, so every point
//! sees the same simulated trajectories (common random numbers): differences between points
//! are the settings', not the noise's.

use std::collections::BTreeMap;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::bounds::{auto_regularization, parameter_errors, theorem1, theorem3, Constants};
use crate::error::{Error, Result};
use crate::evaluate::{alignment_from_observability, evaluate};
use crate::filter::{design_ce, design_robust, Predictor};
use crate::identify::{identify, IdentifyOptions};
use crate::model::{InnovationsModel, SystemModel};
use crate::simulate::simulate;
use crate::sls::{PolicyApplied, RobustOptions, SolveStatus};
use crate::spec::{SamplesSpec, Spec, SweepPoint, SweepValue};

/// Serialises `f64` with infinities and NaN as the strings `"inf"`, `"-inf"`, `"nan"`
/// (JSON has none of them).
pub mod json_f64 {
    use serde::{Deserialize, Deserializer, Serializer};

    /// Serialises a number, infinities and NaN as strings.
    pub fn serialize<S: Serializer>(x: &f64, s: S) -> Result<S::Ok, S::Error> {
        if x.is_nan() {
            s.serialize_str("nan")
        } else if x.is_infinite() {
            s.serialize_str(if *x > 0.0 { "inf" } else { "-inf" })
        } else {
            s.serialize_f64(*x)
        }
    }

    /// Reads a number or `"inf"` / `"-inf"`.
    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
        #[derive(serde::Deserialize)]
        #[serde(untagged)]
        enum Num {
            F(f64),
            S(String),
        }
        match Num::deserialize(d)? {
            Num::F(x) => Ok(x),
            Num::S(s) if s == "inf" => Ok(f64::INFINITY),
            Num::S(s) if s == "-inf" => Ok(f64::NEG_INFINITY),
            Num::S(s) if s == "nan" => Ok(f64::NAN),
            Num::S(s) => Err(serde::de::Error::custom(format!("expected a number or \"inf\", got {s:?}"))),
        }
    }
}

/// The seed of trial `trial` at sample length `samples`: a SplitMix64 hash of the three,
/// so that any trial can be re-run alone and the order of execution does not matter.
pub fn trial_seed(base: u64, samples: usize, trial: usize) -> u64 {
    fn mix(mut z: u64) -> u64 {
        z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    mix(mix(mix(base) ^ samples as u64) ^ trial as u64)
}

/// What a trial does besides the sample length.
#[derive(Debug, Clone, PartialEq)]
pub struct TrialSettings {
    /// Identification options.
    pub identification: IdentifyOptions,
    /// Robust design options.
    pub robust: RobustOptions,
    /// Replace `robust.regularization` per model by [`auto_regularization`].
    pub auto_regularization: bool,
    /// The true system's constants of Theorems 1 and 3; when given, every row carries the
    /// parameter errors and both theorems evaluated at them.
    pub constants: Option<Constants>,
}

/// The paper's guarantees evaluated at one trial's parameter errors (true basis).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TrialGuarantees {
    /// `||A - S A^ S^{-1}||_2`.
    pub eps_a: f64,
    /// `||C - C^ S^{-1}||_2`.
    pub eps_c: f64,
    /// `||K - S K^||_2`.
    pub eps_k: f64,
    /// `||R - R^||_2`.
    pub eps_r: f64,
    /// Theorem 1's robustness condition holds.
    pub theorem1_holds: bool,
    /// Its margin (positive when it holds).
    #[serde(with = "json_f64")]
    pub theorem1_margin: f64,
    /// Its bound on the CE filter's `J` (meaningful when the condition holds).
    #[serde(with = "json_f64")]
    pub theorem1_bound: f64,
    /// Theorem 3's premises (admissible `C` and condition (8)) hold, at the bound used.
    pub theorem3_holds: bool,
    /// Margin of condition (8).
    #[serde(with = "json_f64")]
    pub theorem3_margin: f64,
    /// Bound (9) on the robust filter's `J` (meaningful when the premises hold).
    #[serde(with = "json_f64")]
    pub theorem3_bound: f64,
}

/// The error of one filter in one trial.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FilterError {
    /// `J_state` (`"inf"` in JSON when unstable).
    #[serde(with = "json_f64")]
    pub j_state: f64,
    /// `J_output`.
    #[serde(with = "json_f64")]
    pub j_output: f64,
}

/// Seconds spent in each stage of a trial (reported in `trials.jsonl`, never in reports).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Timings {
    /// Simulation.
    pub simulate: f64,
    /// Identification.
    pub identify: f64,
    /// CE design.
    pub ce: f64,
    /// Robust design.
    pub robust: f64,
    /// Exact evaluation of both filters.
    pub evaluate: f64,
}

/// One trial's row, as appended to `trials.jsonl`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrialRow {
    /// Index of the sweep point ([`Plan::points`]; 0 without a sweep, and in rows written
    /// before sweeps existed).
    #[serde(default)]
    pub point: usize,
    /// Sample length T.
    pub samples: usize,
    /// Trial index.
    pub trial: usize,
    /// The trial's seed ([`trial_seed`]).
    pub seed: u64,
    /// CE filter's error (absent when the trial failed).
    pub ce: Option<FilterError>,
    /// Robust filter's error (absent when the trial failed).
    pub robust: Option<FilterError>,
    /// `rho(A^ - K^ C^)` of the identified model.
    pub rho_a_minus_kc: Option<f64>,
    /// `rho(A^ - L_CE C^)`, the conditioning variable of Figure 3.
    pub rho_ce: Option<f64>,
    /// Whether the CE filter came from the Riccati equation.
    pub ce_used_riccati: Option<bool>,
    /// `solved`, `almost_solved` or `not_run` (CE fallback).
    pub robust_status: Option<String>,
    /// `none`, `relax` or `ce`.
    pub robust_policy: Option<String>,
    /// The bound the SOCP was solved at.
    pub robust_bound: Option<f64>,
    /// `C_min` of the identified model.
    pub c_min: Option<f64>,
    /// How `C` was chosen: `fixed`, `theorem3` or `relaxed_c_min` (`regularization = "auto"`).
    pub regularization_rule: Option<String>,
    /// Parameter errors and the theorems at them, when the run has the true constants.
    pub guarantees: Option<TrialGuarantees>,
    /// Why the trial failed, when it did (stage and message).
    pub failure: Option<String>,
    /// Stage timings in seconds.
    pub timings: Timings,
}

/// Runs one trial: simulate `samples` outputs of `truth` with the trial's seed, identify,
/// design both filters and evaluate them exactly against `truth_innovations`.
///
/// A failure at any stage is recorded in the row (`failure`), never returned as an error.
pub fn run_trial(
    truth: &SystemModel,
    truth_innovations: &InnovationsModel,
    settings: &TrialSettings,
    samples: usize,
    trial: usize,
    base_seed: u64,
) -> TrialRow {
    let seed = trial_seed(base_seed, samples, trial);
    let mut row = TrialRow {
        point: 0,
        samples,
        trial,
        seed,
        ce: None,
        robust: None,
        rho_a_minus_kc: None,
        rho_ce: None,
        ce_used_riccati: None,
        robust_status: None,
        robust_policy: None,
        robust_bound: None,
        c_min: None,
        regularization_rule: None,
        guarantees: None,
        failure: None,
        timings: Timings::default(),
    };
    if let Err((stage, e)) = trial_stages(truth, truth_innovations, settings, &mut row) {
        row.ce = None;
        row.robust = None;
        row.failure = Some(format!("{stage}: {e}"));
    }
    row
}

fn trial_stages(
    truth: &SystemModel,
    truth_inn: &InnovationsModel,
    settings: &TrialSettings,
    row: &mut TrialRow,
) -> std::result::Result<(), (&'static str, Error)> {
    let clock = Instant::now();
    let y = simulate(truth, row.samples, row.seed, false).map_err(|e| ("simulate", e))?.outputs;
    row.timings.simulate = clock.elapsed().as_secs_f64();

    let clock = Instant::now();
    let id = identify(&[y.as_ref()], &settings.identification).map_err(|e| ("identify", e))?;
    row.timings.identify = clock.elapsed().as_secs_f64();
    row.rho_a_minus_kc = Some(id.model.rho_closed_loop().map_err(|e| ("identify", e))?);

    let clock = Instant::now();
    let ce = design_ce(&id.model).map_err(|e| ("ce design", e))?;
    row.timings.ce = clock.elapsed().as_secs_f64();
    row.rho_ce = Some(ce.rho_closed_loop);
    row.ce_used_riccati = Some(ce.used_riccati);

    let clock = Instant::now();
    let mut options = settings.robust.clone();
    row.regularization_rule = Some(if settings.auto_regularization {
        let auto = auto_regularization(&id.model, &options).map_err(|e| ("robust design", e))?;
        options.regularization = auto.value;
        auto.rule.name().into()
    } else {
        "fixed".into()
    });
    let robust = design_robust(&id.model, &options).map_err(|e| ("robust design", e))?;
    row.timings.robust = clock.elapsed().as_secs_f64();
    row.c_min = Some(robust.c_min);
    row.robust_status = Some(
        match robust.solution.as_ref().map(|s| s.status) {
            Some(SolveStatus::Solved) => "solved",
            Some(SolveStatus::AlmostSolved) => "almost_solved",
            None => "not_run",
        }
        .into(),
    );
    row.robust_policy = Some(policy_name(&robust.policy_applied).into());
    row.robust_bound = robust.solution.as_ref().map(|s| s.regularization);

    let clock = Instant::now();
    let s = alignment_from_observability(truth_inn, id.observability.as_ref()).map_err(|e| ("evaluate", e))?;
    let j_ce = evaluate(truth_inn, &Predictor::Static(ce.predictor), s.as_ref()).map_err(|e| ("evaluate", e))?;
    let j_rob = evaluate(truth_inn, &robust.predictor, s.as_ref()).map_err(|e| ("evaluate", e))?;
    row.timings.evaluate = clock.elapsed().as_secs_f64();
    row.ce = Some(FilterError { j_state: j_ce.j_state, j_output: j_ce.j_output });
    row.robust = Some(FilterError { j_state: j_rob.j_state, j_output: j_rob.j_output });
    if let Some(k) = &settings.constants {
        // A guarantee that cannot be evaluated (say, a singular alignment) leaves the row
        // without one; it does not fail the trial.
        let bound = row.robust_bound.unwrap_or(options.regularization);
        row.guarantees = parameter_errors(truth_inn, &id.model, s.as_ref()).ok().and_then(|eps| {
            let t1 = theorem1(k, &eps).ok()?;
            let t3 = theorem3(k, &eps, bound).ok()?;
            Some(TrialGuarantees {
                eps_a: eps.a,
                eps_c: eps.c,
                eps_k: eps.k,
                eps_r: eps.r,
                theorem1_holds: t1.holds,
                theorem1_margin: t1.margin,
                theorem1_bound: t1.bound,
                theorem3_holds: t3.holds,
                theorem3_margin: t3.margin,
                theorem3_bound: t3.bound,
            })
        });
    }
    Ok(())
}

/// The name of a policy outcome in rows and reports.
pub fn policy_name(p: &PolicyApplied) -> &'static str {
    match p {
        PolicyApplied::None => "none",
        PolicyApplied::Relaxed { .. } => "relax",
        PolicyApplied::FellBackToCe => "ce",
    }
}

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
        return Err(Error::invalid("system", "missing", "a [system] to simulate (the Monte Carlo experiment)"));
    }
    let points = spec.sweep_points();
    let samples = sorted_lengths(spec);
    let (trials, block) = (spec.experiment.trials, spec.experiment.block);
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

/// What the trials of one sweep point need.
struct Prepared {
    truth: SystemModel,
    truth_inn: InnovationsModel,
    settings: TrialSettings,
}

/// The true system and each point's trial settings.
fn prepare(spec: &Spec, plan: &Plan) -> Result<Vec<Prepared>> {
    let truth = spec
        .system
        .as_ref()
        .ok_or_else(|| Error::invalid("system", "missing", "a [system] to simulate"))?
        .to_model()?;
    let truth_inn = truth.to_innovations()?;
    // The guarantees need a stable, observable truth; without them rows just lack them.
    let constants = crate::bounds::constants(&truth_inn).ok();
    plan.points
        .iter()
        .map(|point| {
            let at = spec.at_point(point)?;
            let (robust, auto_regularization) = at.robust.to_options()?;
            let settings = TrialSettings {
                identification: at.identification.to_options(Some(truth_inn.n()))?,
                robust,
                auto_regularization,
                constants,
            };
            Ok(Prepared { truth: truth.clone(), truth_inn: truth_inn.clone(), settings })
        })
        .collect()
}

fn run_key(prepared: &[Prepared], key: TrialKey, base_seed: u64) -> TrialRow {
    let p = &prepared[key.point];
    let mut row = run_trial(&p.truth, &p.truth_inn, &p.settings, key.samples, key.trial, base_seed);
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

/// The statistics of one sweep point.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PointReport {
    /// Index of the point.
    pub point: usize,
    /// The swept keys' values there.
    pub values: BTreeMap<String, SweepValue>,
    /// One entry per sample length, ascending (as in [`Report`]).
    pub per_samples: Vec<SampleStats>,
    /// Fitted slopes of the median against T.
    pub slope: Slopes,
}

/// The report of a sweep: one [`PointReport`] per point, in order.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SweepReport {
    /// The conditioning threshold used.
    pub condition_rho: f64,
    /// The swept keys, sorted.
    pub sweep: Vec<String>,
    /// The points.
    pub points: Vec<PointReport>,
}

/// A run's report: without a sweep, the experiment report as before; with one, per point.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum RunReport {
    /// No `[sweep]`.
    Single(Report),
    /// A `[sweep]`.
    Sweep(SweepReport),
}

/// The report of a run's rows: those of the plan's trials (others are ignored; a repeated
/// trial counts once), in any order, whoever computed them.
pub fn report_for(spec: &Spec, rows: &[TrialRow]) -> Result<RunReport> {
    let plan = plan(spec)?;
    let mut seen = std::collections::HashSet::new();
    let rows: Vec<TrialRow> =
        rows.iter().filter(|r| plan.contains(&r.key()) && seen.insert(r.key())).cloned().collect();
    let condition_rho = spec.experiment.condition_rho;
    if spec.sweep.is_empty() {
        return Ok(RunReport::Single(report(&rows, condition_rho)));
    }
    let points = plan
        .points
        .iter()
        .enumerate()
        .map(|(i, values)| {
            let at: Vec<TrialRow> = rows.iter().filter(|r| r.point == i).cloned().collect();
            let rep = report(&at, condition_rho);
            PointReport { point: i, values: values.clone(), per_samples: rep.per_samples, slope: rep.slope }
        })
        .collect();
    Ok(RunReport::Sweep(SweepReport { condition_rho, sweep: spec.sweep.keys().cloned().collect(), points }))
}

/// Order statistics of a sample of J values (`+inf` allowed).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    /// Number of values.
    pub count: usize,
    /// Mean (`inf` if any value is infinite).
    #[serde(with = "json_f64")]
    pub mean: f64,
    /// Median.
    #[serde(with = "json_f64")]
    pub median: f64,
    /// 95th percentile.
    #[serde(with = "json_f64")]
    pub p95: f64,
    /// 97.5th percentile.
    #[serde(with = "json_f64")]
    pub p97_5: f64,
    /// Maximum.
    #[serde(with = "json_f64")]
    pub max: f64,
}

/// Linear-interpolation percentile (`q` in `[0, 100]`) of sorted values; infinite when
/// the interpolation touches an infinite value.
pub fn percentile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let pos = q / 100.0 * (sorted.len() - 1) as f64;
    let lo = pos.floor() as usize;
    let hi = pos.ceil() as usize;
    let frac = pos - lo as f64;
    if sorted[hi].is_infinite() && frac > 0.0 || sorted[lo].is_infinite() {
        return f64::INFINITY;
    }
    sorted[lo] + frac * (sorted[hi] - sorted[lo])
}

impl Summary {
    /// Statistics of `values` (order does not matter); `None` for an empty sample.
    pub fn of(values: &[f64]) -> Option<Summary> {
        if values.is_empty() {
            return None;
        }
        let mut v = values.to_vec();
        v.sort_by(f64::total_cmp);
        let mean =
            if v.iter().any(|x| x.is_infinite()) { f64::INFINITY } else { v.iter().sum::<f64>() / v.len() as f64 };
        Some(Summary {
            count: v.len(),
            mean,
            median: percentile(&v, 50.0),
            p95: percentile(&v, 95.0),
            p97_5: percentile(&v, 97.5),
            max: v[v.len() - 1],
        })
    }
}

/// Both filters' statistics on one set of trials.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PairSummary {
    /// CE `J_state`.
    pub ce_j_state: Option<Summary>,
    /// Robust `J_state`.
    pub robust_j_state: Option<Summary>,
    /// CE `J_output`.
    pub ce_j_output: Option<Summary>,
    /// Robust `J_output`.
    pub robust_j_output: Option<Summary>,
}

impl PairSummary {
    fn of<'a>(rows: impl Iterator<Item = (&'a FilterError, &'a FilterError)> + Clone) -> Self {
        let col =
            |f: fn(&(&FilterError, &FilterError)) -> f64| Summary::of(&rows.clone().map(|r| f(&r)).collect::<Vec<_>>());
        PairSummary {
            ce_j_state: col(|r| r.0.j_state),
            robust_j_state: col(|r| r.1.j_state),
            ce_j_output: col(|r| r.0.j_output),
            robust_j_output: col(|r| r.1.j_output),
        }
    }
}

/// The statistics of one sample length (method.md section 6).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SampleStats {
    /// Sample length T.
    pub samples: usize,
    /// Trials run (finished) at this length.
    pub trials: usize,
    /// Trials that failed, left out of the statistics.
    pub failed: usize,
    /// Failure reasons with their counts.
    pub failures: BTreeMap<String, usize>,
    /// All successful trials.
    pub all: PairSummary,
    /// Trials with `rho(A^ - L_CE C^) > condition_rho`.
    pub conditioned_count: usize,
    /// Their share of the successful trials.
    pub conditioned_frequency: f64,
    /// Both filters on the conditioning event (Figure 3).
    pub conditioned: PairSummary,
    /// Worst CE `J_state` over worst robust `J_state` on the event.
    #[serde(with = "json_f64")]
    pub worst_case_reduction: f64,
    /// Largest `J_state` ratio robust / CE over all successful trials.
    #[serde(with = "json_f64")]
    pub max_robust_over_ce: f64,
    /// Robust designs solved at a relaxed bound.
    pub relaxed: usize,
    /// Robust designs that fell back to the CE filter.
    pub fell_back: usize,
    /// How often the theorems' conditions held, and their bounds against what was achieved
    /// (present when the run had the true system's constants).
    pub guarantees: Option<GuaranteeStats>,
}

/// The theorems against the trials of one sample length.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct GuaranteeStats {
    /// Trials with guarantees evaluated.
    pub evaluated: usize,
    /// Trials where Theorem 1's condition held.
    pub theorem1_held: usize,
    /// Median of Theorem 1's bound over the CE filter's achieved `J_state`, where it held.
    pub theorem1_median_ratio: Option<f64>,
    /// Median of Theorem 1's bound where it held.
    pub theorem1_median_bound: Option<f64>,
    /// Trials where Theorem 3's premises held.
    pub theorem3_held: usize,
    /// Median of bound (9) over the robust filter's achieved `J_state`, where they held.
    pub theorem3_median_ratio: Option<f64>,
    /// Median of bound (9) where they held.
    pub theorem3_median_bound: Option<f64>,
    /// Median of `max(eps_A, eps_C, eps_K)` over the evaluated trials.
    pub median_eps: Option<f64>,
}

fn median(mut v: Vec<f64>) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    Some(percentile(&v, 50.0))
}

fn guarantee_stats(rows: &[&TrialRow]) -> Option<GuaranteeStats> {
    let with: Vec<(&TrialRow, &TrialGuarantees)> =
        rows.iter().filter_map(|r| Some((*r, r.guarantees.as_ref()?))).filter(|(r, _)| r.ce.is_some()).collect();
    if with.is_empty() {
        return None;
    }
    let held1: Vec<_> = with.iter().filter(|(_, g)| g.theorem1_holds).collect();
    let held3: Vec<_> = with.iter().filter(|(_, g)| g.theorem3_holds).collect();
    let j = |r: &TrialRow, ce: bool| if ce { r.ce } else { r.robust }.map_or(f64::NAN, |f| f.j_state);
    Some(GuaranteeStats {
        evaluated: with.len(),
        theorem1_held: held1.len(),
        theorem1_median_ratio: median(held1.iter().map(|(r, g)| g.theorem1_bound / j(r, true)).collect()),
        theorem1_median_bound: median(held1.iter().map(|(_, g)| g.theorem1_bound).collect()),
        theorem3_held: held3.len(),
        theorem3_median_ratio: median(held3.iter().map(|(r, g)| g.theorem3_bound / j(r, false)).collect()),
        theorem3_median_bound: median(held3.iter().map(|(_, g)| g.theorem3_bound).collect()),
        median_eps: median(with.iter().map(|(_, g)| g.eps_a.max(g.eps_c).max(g.eps_k)).collect()),
    })
}

/// Least-squares slope of `log(median J)` against `log T` (the theory predicts `-1/2`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Slopes {
    /// CE `J_state`.
    pub ce_j_state: Option<f64>,
    /// Robust `J_state`.
    pub robust_j_state: Option<f64>,
}

/// The experiment report: deterministic, with no timings, paths or thread counts.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Report {
    /// The conditioning threshold used.
    pub condition_rho: f64,
    /// One entry per sample length, ascending.
    pub per_samples: Vec<SampleStats>,
    /// Fitted slopes of the median against T.
    pub slope: Slopes,
}

/// Slope of the least-squares line through `(log x, log y)`; `None` with fewer than two
/// finite points.
pub fn loglog_slope(points: &[(f64, f64)]) -> Option<f64> {
    let pts: Vec<(f64, f64)> =
        points.iter().filter(|(x, y)| *x > 0.0 && *y > 0.0 && y.is_finite()).map(|(x, y)| (x.ln(), y.ln())).collect();
    if pts.len() < 2 {
        return None;
    }
    let n = pts.len() as f64;
    let mx = pts.iter().map(|p| p.0).sum::<f64>() / n;
    let my = pts.iter().map(|p| p.1).sum::<f64>() / n;
    let sxx: f64 = pts.iter().map(|p| (p.0 - mx).powi(2)).sum();
    let sxy: f64 = pts.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    (sxx > 0.0).then(|| sxy / sxx)
}

/// The report of a set of rows (any order; they are sorted first).
pub fn report(rows: &[TrialRow], condition_rho: f64) -> Report {
    let mut rows: Vec<&TrialRow> = rows.iter().collect();
    rows.sort_by_key(|r| (r.samples, r.trial));
    let mut lengths: Vec<usize> = rows.iter().map(|r| r.samples).collect();
    lengths.dedup();
    let per_samples: Vec<SampleStats> = lengths
        .iter()
        .map(|&t| {
            let at: Vec<&TrialRow> = rows.iter().copied().filter(|r| r.samples == t).collect();
            let ok: Vec<(&FilterError, &FilterError, f64)> = at
                .iter()
                .filter_map(|r| Some((r.ce.as_ref()?, r.robust.as_ref()?, r.rho_ce.unwrap_or(f64::NAN))))
                .collect();
            let mut failures = BTreeMap::new();
            for r in &at {
                if let Some(f) = &r.failure {
                    // Group by stage and the message's first clause, so counts stay readable.
                    let key = f.split(':').take(2).collect::<Vec<_>>().join(":");
                    *failures.entry(key).or_insert(0) += 1;
                }
            }
            let cond: Vec<_> = ok.iter().filter(|r| r.2 > condition_rho).collect();
            let worst = |v: &[f64]| v.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            let cond_ce: Vec<f64> = cond.iter().map(|r| r.0.j_state).collect();
            let cond_rob: Vec<f64> = cond.iter().map(|r| r.1.j_state).collect();
            let worst_case_reduction = if cond.is_empty() { f64::NAN } else { worst(&cond_ce) / worst(&cond_rob) };
            let max_ratio =
                ok.iter().map(|r| r.1.j_state / r.0.j_state).filter(|x| !x.is_nan()).fold(f64::NAN, f64::max);
            SampleStats {
                samples: t,
                trials: at.len(),
                failed: at.len() - ok.len(),
                failures,
                all: PairSummary::of(ok.iter().map(|r| (r.0, r.1))),
                conditioned_count: cond.len(),
                conditioned_frequency: if ok.is_empty() { f64::NAN } else { cond.len() as f64 / ok.len() as f64 },
                conditioned: PairSummary::of(cond.iter().map(|r| (r.0, r.1))),
                worst_case_reduction,
                max_robust_over_ce: max_ratio,
                relaxed: at.iter().filter(|r| r.robust_policy.as_deref() == Some("relax")).count(),
                fell_back: at.iter().filter(|r| r.robust_policy.as_deref() == Some("ce")).count(),
                guarantees: guarantee_stats(&at),
            }
        })
        .collect();
    let median = |f: fn(&PairSummary) -> Option<Summary>| {
        let pts: Vec<(f64, f64)> =
            per_samples.iter().filter_map(|s| f(&s.all).map(|m| (s.samples as f64, m.median))).collect();
        loglog_slope(&pts)
    };
    let slope = Slopes { ce_j_state: median(|p| p.ce_j_state), robust_j_state: median(|p| p.robust_j_state) };
    Report { condition_rho, per_samples, slope }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seeds_are_pure_and_distinct() {
        assert_eq!(trial_seed(1, 500, 3), trial_seed(1, 500, 3));
        let mut seen = std::collections::HashSet::new();
        for t in [500, 1000] {
            for i in 0..100 {
                assert!(seen.insert(trial_seed(7, t, i)));
            }
        }
        assert_ne!(trial_seed(1, 500, 3), trial_seed(2, 500, 3));
    }

    #[test]
    fn percentiles_interpolate_like_numpy_and_propagate_inf() {
        let v = [1.0, 2.0, 3.0, 4.0];
        assert_eq!(percentile(&v, 50.0), 2.5);
        assert!((percentile(&v, 95.0) - 3.85).abs() < 1e-12);
        assert_eq!(percentile(&v, 100.0), 4.0);
        let w = [1.0, 2.0, f64::INFINITY];
        assert_eq!(percentile(&w, 50.0), 2.0);
        assert_eq!(percentile(&w, 97.5), f64::INFINITY);
        let s = Summary::of(&w).unwrap();
        assert_eq!(s.mean, f64::INFINITY);
        assert_eq!(s.max, f64::INFINITY);
    }

    #[test]
    fn slope_of_a_power_law() {
        let pts: Vec<(f64, f64)> = [500.0, 1000.0, 4000.0].iter().map(|&t: &f64| (t, 3.0 * t.powf(-0.5))).collect();
        assert!((loglog_slope(&pts).unwrap() + 0.5).abs() < 1e-12);
        assert_eq!(loglog_slope(&pts[..1]), None);
    }

    fn row(samples: usize, trial: usize, ce: f64, rob: f64, rho: f64) -> TrialRow {
        TrialRow {
            point: 0,
            samples,
            trial,
            seed: 0,
            ce: Some(FilterError { j_state: ce, j_output: ce / 2.0 }),
            robust: Some(FilterError { j_state: rob, j_output: rob / 2.0 }),
            rho_a_minus_kc: Some(rho),
            rho_ce: Some(rho),
            ce_used_riccati: Some(false),
            robust_status: Some("solved".into()),
            robust_policy: Some(if trial == 0 { "relax" } else { "none" }.into()),
            robust_bound: Some(10.0),
            c_min: Some(5.0),
            regularization_rule: Some("fixed".into()),
            guarantees: None,
            failure: None,
            timings: Timings::default(),
        }
    }

    #[test]
    fn statistics_of_hand_made_rows() {
        let mut rows = vec![
            row(100, 0, 1.0, 2.0, 0.5),
            row(100, 1, 3.0, 1.0, 0.99),
            row(100, 2, 70.0, 5.0, 0.98),
            row(400, 0, 0.5, 0.5, 0.1),
            row(400, 1, 0.5, 0.25, 0.2),
        ];
        let mut failed = row(400, 2, 0.0, 0.0, 0.0);
        failed.ce = None;
        failed.robust = None;
        failed.failure = Some("ce design: no stabilizing Riccati solution: eigenvalue 1".into());
        rows.push(failed);
        rows.reverse(); // order of arrival must not matter
        let rep = report(&rows, 0.97);
        assert_eq!(rep.per_samples.len(), 2);
        let a = &rep.per_samples[0];
        assert_eq!((a.samples, a.trials, a.failed), (100, 3, 0));
        let ce = a.all.ce_j_state.unwrap();
        assert_eq!((ce.median, ce.max, ce.count), (3.0, 70.0, 3));
        assert!((ce.mean - 74.0 / 3.0).abs() < 1e-12);
        assert_eq!(a.conditioned_count, 2);
        assert!((a.conditioned_frequency - 2.0 / 3.0).abs() < 1e-12);
        assert_eq!(a.worst_case_reduction, 70.0 / 5.0);
        assert_eq!(a.max_robust_over_ce, 2.0);
        assert_eq!(a.relaxed, 1);
        let b = &rep.per_samples[1];
        assert_eq!((b.trials, b.failed), (3, 1));
        assert_eq!(b.failures.values().sum::<usize>(), 1);
        assert_eq!(b.conditioned_count, 0);
        assert!(b.worst_case_reduction.is_nan());
        // Medians 3 at T = 100 and 0.5 at T = 400: slope log(1/6)/log(4).
        let want = (0.5f64 / 3.0).ln() / 4f64.ln();
        assert!((rep.slope.ce_j_state.unwrap() - want).abs() < 1e-12);
    }

    fn paper_spec(sweep: bool) -> Spec {
        use crate::spec::SystemSpec;
        let mut spec = Spec {
            system: Some(SystemSpec {
                a: vec![vec![0.8, 1.0, 0.0], vec![0.0, 0.9, 1.0], vec![0.0, 0.0, 0.9]],
                c: vec![vec![1.0, 0.0, 0.0]],
                k: Some(vec![vec![1.532], vec![0.9401], vec![0.1923]]),
                r: vec![vec![10.6414]],
                q: None,
                s: None,
            }),
            ..Default::default()
        };
        spec.experiment.samples = SamplesSpec::Many(vec![600, 300]);
        spec.experiment.trials = 5;
        spec.experiment.block = 2;
        if sweep {
            spec.sweep.insert("robust.regularization".into(), vec![SweepValue::Number(5.0), SweepValue::Number(20.0)]);
            spec.sweep.insert("identification.past".into(), vec![SweepValue::Number(4.0), SweepValue::Number(6.0)]);
        }
        spec
    }

    #[test]
    fn units_are_numbered_point_major_and_cover_every_trial_once() {
        let spec = paper_spec(true);
        let p = plan(&spec).unwrap();
        assert_eq!((p.points.len(), p.samples.clone(), p.units.len()), (4, vec![300, 600], 4 * 2 * 3));
        let u = &p.units[4];
        assert_eq!((u.index, u.point, u.samples, u.trial_start, u.trial_end), (4, 0, 600, 2, 4));
        assert_eq!(p.units[5].trial_end, 5);
        let keys: Vec<TrialKey> = p.units.iter().flat_map(|u| u.trials().collect::<Vec<_>>()).collect();
        assert_eq!(keys.len(), 4 * 2 * 5);
        assert_eq!(keys.iter().collect::<std::collections::HashSet<_>>().len(), keys.len());
        // Threads do not enter the plan or its hash; the trial count does.
        let mut other = spec.clone();
        other.experiment.threads = 3;
        assert_eq!(plan(&other).unwrap(), p);
        other.experiment.trials = 6;
        assert_ne!(spec_hash(&other), p.spec_hash);
    }

    #[test]
    fn a_sweep_over_two_keys_reports_each_point_from_its_own_trials() {
        let spec = paper_spec(true);
        let p = plan(&spec).unwrap();
        let by_unit: Vec<TrialRow> = (0..p.units.len()).rev().flat_map(|i| run_unit(&spec, i).unwrap()).collect();
        let keys: Vec<TrialKey> = p.units.iter().flat_map(|u| u.trials().collect::<Vec<_>>()).collect();
        let parallel = run_trials(&spec, &p, &keys, 2, &AtomicBool::new(false), &|_| {}).unwrap();
        let strip = |mut rows: Vec<TrialRow>| {
            rows.iter_mut().for_each(|r| r.timings = Timings::default());
            rows.sort_by_key(TrialRow::key);
            rows
        };
        assert_eq!(strip(by_unit.clone()), strip(parallel));
        let RunReport::Sweep(rep) = report_for(&spec, &by_unit).unwrap() else { panic!("a sweep report") };
        assert_eq!(rep.sweep, vec!["identification.past".to_string(), "robust.regularization".to_string()]);
        assert_eq!(rep.points.len(), 4);
        for (i, pt) in rep.points.iter().enumerate() {
            assert_eq!(pt.values, p.points[i]);
            // Each point's statistics are those of the plain experiment at its settings.
            let at = spec.at_point(&p.points[i]).unwrap();
            let rows: Vec<TrialRow> = by_unit.iter().filter(|r| r.point == i).cloned().collect();
            let RunReport::Single(alone) = report_for(
                &at,
                &rows
                    .iter()
                    .cloned()
                    .map(|mut r| {
                        r.point = 0;
                        r
                    })
                    .collect::<Vec<_>>(),
            )
            .unwrap() else {
                panic!("a single report")
            };
            // (JSON, since NaN != NaN.)
            let json = |v: &Vec<SampleStats>| serde_json::to_string(v).unwrap();
            assert_eq!(json(&pt.per_samples), json(&alone.per_samples));
            assert_eq!(pt.per_samples.iter().map(|s| s.trials).collect::<Vec<_>>(), vec![5, 5]);
        }
        // Common random numbers: a trial has the same seed at every point.
        let seeds = |i: usize| {
            by_unit
                .iter()
                .filter(|r| r.point == i)
                .map(|r| (r.key().samples, r.trial, r.seed))
                .collect::<std::collections::BTreeSet<_>>()
        };
        assert_eq!(seeds(0), seeds(3));
        // The robust bound follows the point's regularization (5 or 20, unless relaxed).
        let pt1 = by_unit.iter().find(|r| r.point == 1 && r.robust_policy.as_deref() == Some("none")).unwrap();
        assert_eq!(pt1.robust_bound, Some(20.0));
        assert_eq!(p.missing_units(&by_unit), Vec::<usize>::new());
        let partial: Vec<TrialRow> = by_unit.iter().filter(|r| !(r.point == 2 && r.trial == 4)).cloned().collect();
        assert_eq!(p.missing_units(&partial), vec![2 * 6 + 2, 2 * 6 + 5]);
    }

    #[test]
    fn infinite_errors_round_trip_through_json() {
        let mut r = row(100, 0, 1.0, 2.0, 0.5);
        r.ce = Some(FilterError { j_state: f64::INFINITY, j_output: 0.25 });
        let text = serde_json::to_string(&r).unwrap();
        assert!(text.contains("\"j_state\":\"inf\""), "{text}");
        let back: TrialRow = serde_json::from_str(&text).unwrap();
        assert_eq!(back, r);
    }
}
