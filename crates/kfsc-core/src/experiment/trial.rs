//! One Monte Carlo trial: simulate, identify, design both filters, evaluate; its row.
//!
//! With a measured input ([`TrialInput`], [`run_trial_with_inputs`]) the trial takes its
//! input (a white or PRBS draw from the trial seed's input stream, or a file's first `T`
//! rows), simulates with it (the same noise draws as without), identifies with
//! [`identify_with_inputs`] and evaluates `J` exactly for that input ([`TrialInput::evaluate`]);
//! the row has the same fields.
//!
//! A trial is left out of the statistics only when no filter at all could be designed
//! (method.md section 6): a failed robust design keeps the CE filter's `J` (and a failed CE
//! design the robust one's), with the failure recorded in `robust_failure` (`ce_failure`),
//! so that the CE statistics are those of every trial whose CE filter exists.

use std::time::Instant;

use serde::{Deserialize, Serialize};

use super::inputs::TrialInput;
use super::json_f64;
use crate::bounds::{auto_regularization, theorem1, theorem3_on_aligned_model, Constants};
use crate::error::Error;
use crate::evaluate::{alignment_from_observability, evaluate};
use crate::filter::{design_ce, design_robust, Predictor, RobustFilter};
use crate::identify::{identify, identify_with_inputs, IdentifyOptions, InputOptions};
use crate::model::{InnovationsModel, SystemModel};
use crate::simulate::{simulate, simulate_with_inputs};
use crate::sls::{PolicyApplied, RobustOptions, SolveStatus};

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
    /// The options of identification with a measured input (`identification.feedthrough`;
    /// no mean removal, `x_0` estimated); unused without one.
    pub inputs: InputOptions,
    /// Robust design options.
    pub robust: RobustOptions,
    /// Replace `robust.regularization` per model by [`auto_regularization`].
    pub auto_regularization: bool,
    /// The true system's constants of Theorems 1 and 3; when given, every row carries the
    /// parameter errors and both theorems evaluated at them. (A run computes them once,
    /// when its first trial needs them, and passes them to [`run_trial_with`].)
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
    /// When the premises hold: `J_state` of problem (7) designed on the *aligned* model (the
    /// filter bound (9) concerns), evaluated in the true basis.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub theorem3_j_state: Option<f64>,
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
    /// Index of the sweep point ([`Plan::points`](super::Plan::points); 0 without a sweep, and in rows written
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
    /// With a measured input, how `B^, D^` were estimated: `simulation` or `state_sequence`
    /// (an identified `A^` with `rho(A^) >= 1`); absent without an input (and from the rows
    /// of output-only runs, which keep their bytes).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bd_route: Option<String>,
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
    /// Why the trial failed, when no filter could be designed (stage and message); such a
    /// trial is left out of the statistics.
    pub failure: Option<String>,
    /// Why the CE filter could not be designed or evaluated, when the robust one could.
    #[serde(default)]
    pub ce_failure: Option<String>,
    /// Why the robust filter could not be designed or evaluated, when the CE one could.
    #[serde(default)]
    pub robust_failure: Option<String>,
    /// Stage timings in seconds.
    pub timings: Timings,
}

/// Runs one trial: simulate `samples` outputs of `truth` with the trial's seed, identify,
/// design both filters and evaluate them exactly against `truth_innovations`.
///
/// A failure at any stage is recorded in the row (`failure`, `ce_failure`,
/// `robust_failure`), never returned as an error.
pub fn run_trial(
    truth: &SystemModel,
    truth_innovations: &InnovationsModel,
    settings: &TrialSettings,
    samples: usize,
    trial: usize,
    base_seed: u64,
) -> TrialRow {
    run_trial_with(truth, truth_innovations, settings, &|| settings.constants, samples, trial, base_seed)
}

/// [`run_trial`] with the constants of the guarantees given lazily: `constants` is called
/// only when the trial has a model to evaluate them at (and `settings.constants` is ignored).
pub fn run_trial_with(
    truth: &SystemModel,
    truth_innovations: &InnovationsModel,
    settings: &TrialSettings,
    constants: &dyn Fn() -> Option<Constants>,
    samples: usize,
    trial: usize,
    base_seed: u64,
) -> TrialRow {
    run_trial_with_inputs(truth, truth_innovations, settings, None, constants, samples, trial, base_seed)
}

/// [`run_trial_with`] for a true system driven by a measured input: `input` is what every
/// trial draws afresh (`None`: an output-only system, exactly [`run_trial_with`]).
#[allow(clippy::too_many_arguments)]
pub fn run_trial_with_inputs(
    truth: &SystemModel,
    truth_innovations: &InnovationsModel,
    settings: &TrialSettings,
    input: Option<&TrialInput>,
    constants: &dyn Fn() -> Option<Constants>,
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
        bd_route: None,
        rho_ce: None,
        ce_used_riccati: None,
        robust_status: None,
        robust_policy: None,
        robust_bound: None,
        c_min: None,
        regularization_rule: None,
        guarantees: None,
        failure: None,
        ce_failure: None,
        robust_failure: None,
        timings: Timings::default(),
    };
    if let Err((stage, e)) = trial_stages(truth, truth_innovations, settings, input, constants, &mut row) {
        row.ce = None;
        row.robust = None;
        row.failure = Some(format!("{stage}: {e}"));
    }
    row
}

type StageError = (&'static str, Error);

/// Simulation, identification and both designs; the evaluation and the guarantees. An
/// `Err` means no filter exists (the trial fails); one filter's failure is recorded in the
/// row and the other goes on.
fn trial_stages(
    truth: &SystemModel,
    truth_inn: &InnovationsModel,
    settings: &TrialSettings,
    input: Option<&TrialInput>,
    constants: &dyn Fn() -> Option<Constants>,
    row: &mut TrialRow,
) -> std::result::Result<(), StageError> {
    let clock = Instant::now();
    let u = input.map(|i| i.draw(row.samples, row.seed)).transpose().map_err(|e| ("simulate", e))?;
    let y = match &u {
        None => simulate(truth, row.samples, row.seed, false),
        Some(u) => simulate_with_inputs(truth, u.as_ref(), row.seed, false),
    }
    .map_err(|e| ("simulate", e))?
    .outputs;
    row.timings.simulate = clock.elapsed().as_secs_f64();

    let clock = Instant::now();
    let id = match &u {
        None => identify(&[y.as_ref()], &settings.identification),
        // Simulated from x_0 = 0 with a zero-mean input: no mean to remove; D is estimated
        // unless identification.feedthrough = false, as kfsc identify --inputs does.
        Some(u) => identify_with_inputs(&[y.as_ref()], &[u.as_ref()], &settings.identification, &settings.inputs),
    }
    .map_err(|e| ("identify", e))?;
    drop((y, u));
    row.timings.identify = clock.elapsed().as_secs_f64();
    row.rho_a_minus_kc = Some(id.model.rho_closed_loop().map_err(|e| ("identify", e))?);
    row.bd_route = id.inputs.as_ref().map(|r| r.bd_route.to_string());

    let clock = Instant::now();
    let ce = design_ce(&id.model).map_err(|e| ("ce design", e));
    row.timings.ce = clock.elapsed().as_secs_f64();
    if let Ok(ce) = &ce {
        row.rho_ce = Some(ce.rho_closed_loop);
        row.ce_used_riccati = Some(ce.used_riccati);
    }

    let clock = Instant::now();
    let mut options = settings.robust.clone();
    let robust = robust_stage(&id.model, settings, &mut options, row);
    row.timings.robust = clock.elapsed().as_secs_f64();

    let (ce, robust) = match (ce, robust) {
        (Err(e), Err(r)) => {
            row.robust_failure = Some(format!("{}: {}", r.0, r.1));
            return Err(e);
        }
        (ce, robust) => (keep(ce, &mut row.ce_failure), keep(robust, &mut row.robust_failure)),
    };

    let clock = Instant::now();
    let s = alignment_from_observability(truth_inn, id.observability.as_ref()).map_err(|e| ("evaluate", e))?;
    let score = |p: &Predictor| {
        match input {
            None => evaluate(truth_inn, p, s.as_ref()),
            Some(i) => i.evaluate(truth_inn, p, s.as_ref()),
        }
        .map(|j| FilterError { j_state: j.j_state, j_output: j.j_output })
        .map_err(|e| ("evaluate", e))
    };
    row.ce = ce.and_then(|f| keep(score(&Predictor::Static(f.predictor)), &mut row.ce_failure));
    row.robust = robust.and_then(|f| keep(score(&f.predictor), &mut row.robust_failure));
    row.timings.evaluate = clock.elapsed().as_secs_f64();
    if row.ce.is_none() && row.robust.is_none() {
        // Neither filter could be evaluated: the trial fails, with the CE filter's reason.
        row.failure = row.ce_failure.take();
        return Ok(());
    }
    // A guarantee that cannot be evaluated (say, a singular alignment) leaves the row
    // without one; it does not fail the trial.
    if let Some(k) = constants() {
        // Theorem 3 concerns problem (7) posed on the aligned model, not the filter designed
        // in the identified basis: it is evaluated there, at the bound the design used.
        let aligned_options =
            RobustOptions { regularization: row.robust_bound.unwrap_or(options.regularization), ..options.clone() };
        row.guarantees = theorem3_on_aligned_model(&k, truth_inn, &id.model, s.as_ref(), &aligned_options)
            .ok()
            .and_then(|aligned| {
                let (eps, t3) = (&aligned.errors, &aligned.theorem);
                let t1 = theorem1(&k, eps).ok()?;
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
                    theorem3_j_state: aligned.evaluation.map(|e| e.j_state),
                })
            });
    }
    Ok(())
}

/// The value, or `None` with the failure written to `slot` (`"stage: message"`).
fn keep<T>(r: std::result::Result<T, StageError>, slot: &mut Option<String>) -> Option<T> {
    match r {
        Ok(v) => Some(v),
        Err((stage, e)) => {
            *slot = Some(format!("{stage}: {e}"));
            None
        }
    }
}

/// The robust design (with `regularization = "auto"` resolved into `options`), recorded in
/// the row.
fn robust_stage(
    model: &InnovationsModel,
    settings: &TrialSettings,
    options: &mut RobustOptions,
    row: &mut TrialRow,
) -> std::result::Result<RobustFilter, StageError> {
    row.regularization_rule = Some(if settings.auto_regularization {
        let auto = auto_regularization(model, options).map_err(|e| ("robust design", e))?;
        options.regularization = auto.value;
        auto.rule.name().into()
    } else {
        "fixed".into()
    });
    let robust = design_robust(model, options).map_err(|e| ("robust design", e))?;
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
    Ok(robust)
}

/// The name of a policy outcome in rows and reports.
pub fn policy_name(p: &PolicyApplied) -> &'static str {
    match p {
        PolicyApplied::None => "none",
        PolicyApplied::Relaxed { .. } => "relax",
        PolicyApplied::FellBackToCe => "ce",
    }
}
