//! The Monte Carlo experiment of Sec. 6 (Figures 2 and 3): for each sample length and
//! trial, simulate the true system, identify, design the CE and robust filters, and
//! evaluate both exactly; then the statistics of method.md section 6.
//!
//! Reproducibility: a trial's random stream is a pure function of
//! `(base seed, samples, trial)` ([`trial_seed`]); trials run in parallel on a rayon pool,
//! but each trial's linear algebra is sequential and the statistics are aggregated in
//! sorted `(samples, trial)` order, so results do not depend on the thread count.
//!
//! Scale-out: a run is a list of independent work units ([`plan()`]): (sweep point, sample
//! length, block of `[experiment] block` trials), numbered point-major, then by sample
//! length, then by block. A unit is a pure function of the spec and its index
//! ([`run_unit`]); the report of a set of rows ([`report_for`]) does not depend on who
//! computed them. The seed of a trial does not depend on the sweep point, so every point
//! sees the same simulated trajectories (common random numbers): differences between points
//! are the settings', not the noise's.
//!
//! Measured inputs: a system with `B` runs with a white or PRBS `[input]` (a fresh draw per
//! trial) or a file input (a fixed design, the same signal in every trial), `J` exact for
//! each ([`inputs`](mod@inputs) says which specs run and why).
//!
//! Files: [`trial`] (one trial and its row), [`inputs`](mod@inputs) (the measured input), [`plan`](mod@plan) (work units and the
//! spec's hash), [`runner`] (trials in parallel, work units), [`stats`] (order statistics),
//! [`report`](mod@report) (the statistics of method.md section 6 from the rows).

pub mod inputs;
pub mod plan;
pub mod report;
pub mod runner;
pub mod stats;
#[cfg(test)]
mod tests;
#[cfg(test)]
mod tests_inputs;
pub mod trial;

pub use inputs::{trial_input, InputRecord, TrialInput};
pub use plan::{fnv1a, plan, spec_hash, Plan, TrialKey, Unit};
pub use report::{report, report_for, PointReport, Report, RunReport, SampleStats, Slopes, SweepReport};
pub use runner::{run_trials, run_unit};
pub use stats::{loglog_slope, percentile, GuaranteeStats, PairSummary, Summary};
pub use trial::{
    policy_name, run_trial, run_trial_with, run_trial_with_inputs, trial_seed, FilterError, Timings, TrialGuarantees,
    TrialRow, TrialSettings,
};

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
