//! `[experiment]`: the Monte Carlo settings.

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

/// `samples`: one sample length or a list.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged, expecting = "a sample length (a whole number >= 1) or a list of them")]
pub enum SamplesSpec {
    /// One length.
    One(usize),
    /// Several.
    Many(Vec<usize>),
}

impl SamplesSpec {
    /// The lengths, as given.
    pub fn lengths(&self) -> Vec<usize> {
        match self {
            SamplesSpec::One(t) => vec![*t],
            SamplesSpec::Many(v) => v.clone(),
        }
    }
}

/// `[experiment]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ExperimentSpec {
    /// Sample length(s) T (default 5000).
    pub samples: SamplesSpec,
    /// Monte Carlo trials per sample length (default 1).
    pub trials: usize,
    /// Base seed (default 0); trial seeds derive from it, T and the trial index.
    pub seed: u64,
    /// Threshold of the conditioning event `rho(A^ - L_CE C^) > condition_rho` (default 0.97).
    pub condition_rho: f64,
    /// Worker threads; 0 (default) uses every core. Results do not depend on it.
    pub threads: usize,
    /// Trials per work unit (default 25): a unit is (sweep point, sample length, block of
    /// `block` trials), so unit indices depend on the spec only, never on threads or machines.
    pub block: usize,
    /// Evaluate Theorems 1 and 3 at every trial's parameter errors (default true); their
    /// constants (`tau`, the system norms) are computed once per run, when first needed.
    #[serde(skip_serializing_if = "is_true")]
    pub guarantees: bool,
}

fn is_true(b: &bool) -> bool {
    *b
}

impl Default for ExperimentSpec {
    fn default() -> Self {
        Self {
            samples: SamplesSpec::One(5000),
            trials: 1,
            seed: 0,
            condition_rho: 0.97,
            threads: 0,
            block: 25,
            guarantees: true,
        }
    }
}

impl ExperimentSpec {
    /// Checks the values, naming the key.
    pub fn validate(&self) -> Result<()> {
        let lengths = self.samples.lengths();
        if lengths.is_empty() {
            return Err(Error::invalid("experiment.samples", "[]", "a sample length or a non-empty list of them"));
        }
        if let Some(t) = lengths.iter().find(|&&t| t == 0) {
            return Err(Error::invalid("experiment.samples", t, "sample lengths >= 1"));
        }
        if self.trials == 0 {
            return Err(Error::invalid("experiment.trials", 0, "a whole number >= 1"));
        }
        if self.block == 0 {
            return Err(Error::invalid("experiment.block", 0, "a whole number >= 1"));
        }
        if !(self.condition_rho.is_finite() && self.condition_rho > 0.0) {
            return Err(Error::invalid("experiment.condition_rho", self.condition_rho, "a positive number (0.97)"));
        }
        crate::budget::check_threads(self.threads, "experiment.threads (--threads)")?;
        Ok(())
    }
}
