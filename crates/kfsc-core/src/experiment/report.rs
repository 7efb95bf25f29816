//! The statistics of method.md section 6 from a run's rows.
//!
//! Each filter's statistics are over the trials where that filter was designed and
//! evaluated: a robust failure leaves the trial's CE error in the CE statistics (counted in
//! `robust_failed`, with its reasons), and a trial is left out of both only when no filter
//! could be designed (`failed`). Ratios of the two filters are over the trials with both.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use super::inputs::InputRecord;
use super::json_f64;
use super::plan::plan;
use super::stats::{guarantee_stats, loglog_slope, GuaranteeStats, PairSummary, Summary};
use super::trial::{FilterError, TrialRow};
use crate::error::Result;
use crate::spec::{Spec, SweepValue};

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
    /// The measured input and how `J` treats it (absent without an input).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub input: Option<InputRecord>,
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
    let rows: Vec<&TrialRow> = rows.iter().filter(|r| plan.contains(&r.key()) && seen.insert(r.key())).collect();
    let condition_rho = spec.experiment.condition_rho;
    let input = InputRecord::of(spec);
    if spec.sweep.is_empty() {
        return Ok(RunReport::Single(Report { input, ..report_of(rows, condition_rho) }));
    }
    let points = plan
        .points
        .iter()
        .enumerate()
        .map(|(i, values)| {
            let at: Vec<&TrialRow> = rows.iter().copied().filter(|r| r.point == i).collect();
            let rep = report_of(at, condition_rho);
            PointReport { point: i, values: values.clone(), per_samples: rep.per_samples, slope: rep.slope }
        })
        .collect();
    Ok(RunReport::Sweep(SweepReport { condition_rho, sweep: spec.sweep.keys().cloned().collect(), points, input }))
}

/// The statistics of one sample length (method.md section 6).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SampleStats {
    /// Sample length T.
    pub samples: usize,
    /// Trials run (finished) at this length.
    pub trials: usize,
    /// Trials in which no filter could be designed, left out of the statistics.
    pub failed: usize,
    /// Their failure reasons with counts.
    pub failures: BTreeMap<String, usize>,
    /// Trials whose robust filter failed (design or evaluation) while the CE filter exists:
    /// in the CE statistics, not in the robust ones.
    #[serde(default)]
    pub robust_failed: usize,
    /// Their reasons with counts.
    #[serde(default)]
    pub robust_failures: BTreeMap<String, usize>,
    /// Trials whose CE filter failed while the robust filter exists.
    #[serde(default)]
    pub ce_failed: usize,
    /// Their reasons with counts.
    #[serde(default)]
    pub ce_failures: BTreeMap<String, usize>,
    /// Each filter over the trials where it exists.
    pub all: PairSummary,
    /// Trials with `rho(A^ - L_CE C^) > condition_rho`.
    pub conditioned_count: usize,
    /// Their share of the trials with a CE filter.
    pub conditioned_frequency: f64,
    /// Both filters on the conditioning event (Figure 3).
    pub conditioned: PairSummary,
    /// Worst CE `J_state` over worst robust `J_state` on the event.
    #[serde(with = "json_f64")]
    pub worst_case_reduction: f64,
    /// Largest `J_state` ratio robust / CE over the trials with both filters.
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
    /// The measured input and how `J` treats it (absent without an input).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub input: Option<InputRecord>,
}

/// The report of a set of rows (any order; they are sorted first).
pub fn report(rows: &[TrialRow], condition_rho: f64) -> Report {
    report_of(rows.iter().collect(), condition_rho)
}

/// Failure reasons grouped by stage and the message's first clause, so counts stay readable.
fn reasons<'a>(messages: impl Iterator<Item = &'a String>) -> BTreeMap<String, usize> {
    let mut out = BTreeMap::new();
    for f in messages {
        let key = f.split(':').take(2).collect::<Vec<_>>().join(":");
        *out.entry(key).or_insert(0) += 1;
    }
    out
}

fn sample_stats(t: usize, at: &[&TrialRow], condition_rho: f64) -> SampleStats {
    let worst = |v: &[f64]| v.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let ce: Vec<FilterError> = at.iter().filter_map(|r| r.ce).collect();
    let robust: Vec<FilterError> = at.iter().filter_map(|r| r.robust).collect();
    // The conditioning event needs the CE design (rho(A^ - L_CE C^)).
    let cond: Vec<&TrialRow> =
        at.iter().copied().filter(|r| r.ce.is_some() && r.rho_ce.is_some_and(|x| x > condition_rho)).collect();
    let cond_ce: Vec<FilterError> = cond.iter().filter_map(|r| r.ce).collect();
    let cond_rob: Vec<FilterError> = cond.iter().filter_map(|r| r.robust).collect();
    let js = |v: &[FilterError]| v.iter().map(|f| f.j_state).collect::<Vec<_>>();
    let worst_case_reduction =
        if cond_ce.is_empty() || cond_rob.is_empty() { f64::NAN } else { worst(&js(&cond_ce)) / worst(&js(&cond_rob)) };
    let max_ratio = at
        .iter()
        .filter_map(|r| Some(r.robust?.j_state / r.ce?.j_state))
        .filter(|x| !x.is_nan())
        .fold(f64::NAN, f64::max);
    let succeeded = |r: &&&TrialRow| r.failure.is_none();
    SampleStats {
        samples: t,
        trials: at.len(),
        failed: at.iter().filter(|r| r.failure.is_some()).count(),
        failures: reasons(at.iter().filter_map(|r| r.failure.as_ref())),
        robust_failed: at.iter().filter(succeeded).filter(|r| r.robust.is_none()).count(),
        robust_failures: reasons(at.iter().filter(succeeded).filter_map(|r| r.robust_failure.as_ref())),
        ce_failed: at.iter().filter(succeeded).filter(|r| r.ce.is_none()).count(),
        ce_failures: reasons(at.iter().filter(succeeded).filter_map(|r| r.ce_failure.as_ref())),
        all: PairSummary::of(&ce, &robust),
        conditioned_count: cond.len(),
        conditioned_frequency: if ce.is_empty() { f64::NAN } else { cond.len() as f64 / ce.len() as f64 },
        conditioned: PairSummary::of(&cond_ce, &cond_rob),
        worst_case_reduction,
        max_robust_over_ce: max_ratio,
        relaxed: at.iter().filter(|r| r.robust_policy.as_deref() == Some("relax")).count(),
        fell_back: at.iter().filter(|r| r.robust_policy.as_deref() == Some("ce")).count(),
        guarantees: guarantee_stats(at),
    }
}

fn report_of(mut rows: Vec<&TrialRow>, condition_rho: f64) -> Report {
    rows.sort_by_key(|r| (r.samples, r.trial));
    let mut lengths: Vec<usize> = rows.iter().map(|r| r.samples).collect();
    lengths.dedup();
    let per_samples: Vec<SampleStats> = lengths
        .iter()
        .map(|&t| {
            let at: Vec<&TrialRow> = rows.iter().copied().filter(|r| r.samples == t).collect();
            sample_stats(t, &at, condition_rho)
        })
        .collect();
    let median = |f: fn(&PairSummary) -> Option<Summary>| {
        let pts: Vec<(f64, f64)> =
            per_samples.iter().filter_map(|s| f(&s.all).map(|m| (s.samples as f64, m.median))).collect();
        loglog_slope(&pts)
    };
    let slope = Slopes { ce_j_state: median(|p| p.ce_j_state), robust_j_state: median(|p| p.robust_j_state) };
    Report { condition_rho, per_samples, slope, input: None }
}
