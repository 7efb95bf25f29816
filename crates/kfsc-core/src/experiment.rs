//! The Monte Carlo experiment of Sec. 6 (Figures 2 and 3): for each sample length and
//! trial, simulate the true system, identify, design the CE and robust filters, and
//! evaluate both exactly; then the statistics of method.md section 6.
//!
//! Reproducibility: a trial's random stream is a pure function of
//! `(base seed, samples, trial)` ([`trial_seed`]); trials run in parallel on a rayon pool,
//! but each trial's linear algebra is sequential and the statistics are aggregated in
//! sorted `(samples, trial)` order, so results do not depend on the thread count.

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

/// Runs the trials `units` (pairs of sample length and trial index) on `threads` threads
/// (0: all cores), calling `on_row` as each finishes (from worker threads), and returns
/// the rows sorted by `(samples, trial)`. Setting `cancel` stops new trials from starting;
/// the rows finished so far are returned.
pub fn run_trials(
    truth: &SystemModel,
    settings: &TrialSettings,
    units: &[(usize, usize)],
    base_seed: u64,
    threads: usize,
    cancel: &AtomicBool,
    on_row: &(dyn Fn(&TrialRow) + Sync),
) -> Result<Vec<TrialRow>> {
    let truth_inn = truth.to_innovations()?;
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .map_err(|e| Error::invalid("threads", threads, format!("a usable thread count ({e})")))?;
    let mut rows: Vec<TrialRow> = pool.install(|| {
        units
            .par_iter()
            .filter_map(|&(samples, trial)| {
                if cancel.load(Ordering::Relaxed) {
                    return None;
                }
                let row = run_trial(truth, &truth_inn, settings, samples, trial, base_seed);
                on_row(&row);
                Some(row)
            })
            .collect()
    });
    rows.sort_by_key(|r| (r.samples, r.trial));
    Ok(rows)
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
