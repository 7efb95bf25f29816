//! The measured input of a Monte Carlo run (issue 14; docs/inputs.md): which `[input]`
//! tables `kfsc run` accepts, each trial's input, and the exact `J` for it.
//!
//! A trial of a system `x+ = A x + B u + K e`, `y = C x + D u + e` takes its input from the
//! `[input]` table; a drawn input comes from the trial seed's input stream ([`input_seed`] of
//! [`super::trial_seed`]), so the draw is a pure function of `(base seed, samples, trial)`
//! like the noise, and independent of the thread count. The input is independent of the
//! noise, so `J^2 = J_e^2 + J_u^2` with `J_e` the output-only error, and `J_u` depends on the
//! kind:
//!
//! - `kind = "white"`: `u_k ~ N(0, Sigma_u)` drawn afresh; `J_u` exact from the input
//!   covariance ([`crate::evaluate::evaluate_with_inputs`]).
//! - `kind = "prbs"`: a PRBS with a uniformly random phase drawn afresh
//!   ([`crate::simulate::stationary_prbs_input`]), so the identification data are a
//!   stationary PRBS, and `J_u` exact for it: `J` is a second-order quantity, and a stationary
//!   PRBS of clock period `P` has the autocovariance `a^2 (1 - |tau|/P) I`, `|tau| < P`
//!   ([`crate::evaluate::prbs`]).
//! - `kind = "file"`: a fixed design. Every trial uses the file's first `T` rows as its input
//!   (the noise is the trial's), and `J_u^2 = (1/N) sum_k ||d_k||^2` over the file's whole
//!   length `N`, `d` the noise-free error of the filter on the true system driven by the file
//!   from rest ([`crate::evaluate::signal`]): deterministic, no Monte Carlo noise of its own.
//!   The front ends read the file and attach its values to the spec
//!   ([`InputSpec::attach_signal`]), which also puts the hash of its values in the spec (and
//!   so in the run's hash). The plan checks an attached file (at least the largest `T` rows,
//!   `m_u` columns, finite values); the trials need it attached.
//!
//! Identification with inputs has no Algorithm-1 noise route (its refinement, the default
//! `refine = "pem"`, runs over `A, C, K, B, D`), and Theorems 1 and 3 bound the output-only
//! error (they say nothing of `B - B^`, `D - D^`): a spec asking for either with an input is
//! refused, naming the key,
//! before any trial runs (by [`super::plan()`], so `kfsc check` agrees with `kfsc run`).

use std::sync::Arc;

use faer::{Mat, MatRef};

use crate::error::{Error, Result};
use crate::evaluate::{evaluate_with_input_signal, evaluate_with_inputs, evaluate_with_prbs, Evaluation, Prbs};
use crate::filter::Predictor;
use crate::identify::{IdentifyOptions, NoiseRoute};
use crate::model::InnovationsModel;
use crate::simulate::{input_seed, stationary_prbs_input, white_input};
use crate::spec::{InputSpec, Spec, SweepPoint};

/// The input of every trial of a run.
#[derive(Debug, Clone, PartialEq)]
pub enum TrialInput {
    /// White Gaussian, drawn afresh per trial.
    White {
        /// `Sigma_u` (`m_u x m_u`, symmetric positive semidefinite).
        covariance: Mat<f64>,
    },
    /// A stationary (random-phase) PRBS, drawn afresh per trial.
    Prbs {
        /// Amplitude and clock period.
        prbs: Prbs,
        /// `m_u`.
        columns: usize,
    },
    /// One recorded signal, the same for every trial (its first `T` rows).
    File {
        /// `[input] path`, for messages.
        path: String,
        /// The file's values (`N x m_u`); `None` when the front end has not attached them
        /// (the plan is still defined, the trials are not).
        signal: Option<Arc<Mat<f64>>>,
    },
}

impl TrialInput {
    /// The input of the trial seeded `seed` (the trial's seed, [`super::trial_seed`]): `samples`
    /// rows; drawn from the input stream [`input_seed`]`(seed)`, distinct from the noise's.
    pub fn draw(&self, samples: usize, seed: u64) -> Result<Mat<f64>> {
        match self {
            TrialInput::White { covariance } => white_input(covariance.as_ref(), samples, input_seed(seed)),
            TrialInput::Prbs { prbs, columns } => {
                stationary_prbs_input(prbs.amplitude, prbs.period, *columns, samples, input_seed(seed))
            }
            TrialInput::File { .. } => {
                let u = self.signal()?;
                if u.nrows() < samples {
                    return Err(Error::invalid(
                        "experiment.samples",
                        samples,
                        format!("at most the {} rows of the input file", u.nrows()),
                    ));
                }
                Ok(u.subrows(0, samples).to_owned())
            }
        }
    }

    /// The attached signal of a file input (an error naming `input.path` when not attached).
    pub fn signal(&self) -> Result<MatRef<'_, f64>> {
        match self {
            TrialInput::File { signal: Some(u), .. } => Ok((**u).as_ref()),
            TrialInput::File { path, signal: None } => Err(Error::invalid(
                "input.path",
                format!("{path:?} (not read)"),
                "a file the front end has read and attached (InputSpec::attach_signal; kfsc run and kfsc.run do)",
            )),
            _ => Err(Error::invalid("input.kind", "not \"file\"", "\"file\"")),
        }
    }

    /// Exact `J` of a predictor for this input (module docs); `s` the alignment.
    pub fn evaluate(&self, truth: &InnovationsModel, p: &Predictor, s: MatRef<'_, f64>) -> Result<Evaluation> {
        match self {
            TrialInput::White { covariance } => evaluate_with_inputs(truth, p, s, covariance.as_ref()),
            TrialInput::Prbs { prbs, .. } => evaluate_with_prbs(truth, p, s, prbs),
            TrialInput::File { .. } => evaluate_with_input_signal(truth, p, s, self.signal()?),
        }
    }
}

/// The run's input: `None` for an output-only system; an error naming the key for any
/// combination the experiment cannot run honestly (module docs). `max_samples` is the
/// largest sample length of the run (a file input must have as many rows).
pub fn trial_input(
    spec: &Spec,
    truth: &InnovationsModel,
    points: &[SweepPoint],
    max_samples: usize,
) -> Result<Option<TrialInput>> {
    let mu = truth.inputs();
    let table = match (mu, &spec.input) {
        (0, None) => return Ok(None),
        (0, Some(_)) => {
            return Err(Error::invalid(
                "input",
                "given for a [system] without B",
                "system.B (n x m_u) for the input to drive, or no [input] table",
            ))
        }
        (_, None) => {
            return Err(Error::invalid(
                "input",
                "missing",
                format!(
                "an [input] table for the {mu} input(s) of system.B: kind = \"white\" with covariance ({mu} x {mu}), \
                     \"prbs\" or \"file\""
            ),
            ))
        }
        (_, Some(table)) => table,
    };
    let input = match table {
        InputSpec::White { covariance } => {
            // One draw checks the table as a simulation would (shape m_u x m_u, finite,
            // symmetric, positive semidefinite), with the errors naming `input.covariance`.
            table.generate(1, mu, 0)?;
            TrialInput::White { covariance: Mat::from_fn(mu, mu, |i, j| covariance[i][j]) }
        }
        InputSpec::Prbs { amplitude, period, .. } => {
            // The same checks (amplitude, period, columns = m_u), errors naming input.*.
            table.generate(1, mu, 0)?;
            TrialInput::Prbs { prbs: Prbs { amplitude: *amplitude, period: *period }, columns: mu }
        }
        InputSpec::File { path, signal, .. } => {
            if let Some(u) = signal {
                if u.ncols() != mu {
                    return Err(Error::invalid(
                        "input.path",
                        format!("{path:?} ({} columns)", u.ncols()),
                        format!("a file of {mu} column(s), the inputs of system.B"),
                    ));
                }
                if u.nrows() < max_samples {
                    return Err(Error::invalid(
                        "input.path",
                        format!("{path:?} ({} rows)", u.nrows()),
                        format!(
                            "a file of at least {max_samples} rows: every trial uses its first T rows, and the \
                             largest experiment.samples is {max_samples}"
                        ),
                    ));
                }
            }
            TrialInput::File { path: path.clone(), signal: signal.clone() }
        }
    };
    if spec.experiment.guarantees {
        return Err(Error::invalid(
            "experiment.guarantees",
            "true (the default)",
            "false with a measured input: Theorems 1 and 3 bound the output-only error and say nothing of B - B^, \
             D - D^",
        ));
    }
    for point in points {
        check_identification(&spec.at_point(point)?.identification.to_options(Some(truth.n()))?)?;
    }
    Ok(Some(input))
}

/// The identification options identification with a measured input supports, checked in
/// this one place for the Monte Carlo run and for recorded data (`kfsc run` with `[data]`):
/// an error naming the key for any other, never a silent substitution.
pub fn check_identification(id: &IdentifyOptions) -> Result<()> {
    if id.noise == NoiseRoute::Algorithm1 {
        return Err(Error::invalid(
            "identification.noise",
            "\"algorithm1\"",
            "\"covariance\" with a measured input: Algorithm 1's K^, R^ are defined for output-only data",
        ));
    }
    Ok(())
}

/// What drove a run's input and how its `J` is defined, as the report records it.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct InputRecord {
    /// `"white"`, `"prbs"` or `"file"`.
    pub kind: String,
    /// A file input's `path`, as the spec writes it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub path: Option<String>,
    /// A file input's `content_hash` (the hash of its values).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub content_hash: Option<String>,
    /// The definition of `J` with this input.
    pub j: String,
}

impl InputRecord {
    /// The record of the spec's `[input]` (`None` without one).
    pub fn of(spec: &Spec) -> Option<InputRecord> {
        let exact = "J^2 = J_e^2 + J_u^2 (input independent of the noise)";
        Some(match spec.input.as_ref()? {
            InputSpec::White { .. } => InputRecord {
                kind: "white".into(),
                path: None,
                content_hash: None,
                j: format!("{exact}; a white Gaussian input drawn afresh per trial, J_u exact for its covariance"),
            },
            InputSpec::Prbs { .. } => InputRecord {
                kind: "prbs".into(),
                path: None,
                content_hash: None,
                j: format!(
                    "{exact}; a random-phase (stationary) PRBS drawn afresh per trial, J_u exact for its \
                     autocovariance a^2 (1 - |tau|/P)"
                ),
            },
            InputSpec::File { path, content_hash, .. } => InputRecord {
                kind: "file".into(),
                path: Some(path.clone()),
                content_hash: content_hash.clone(),
                j: format!(
                    "{exact}; a fixed design: every trial's input is the file's first T rows, and J_u^2 = (1/N) \
                     sum_k ||d_k||^2 over the file's N rows, d the noise-free error of the filter on the true \
                     system driven by the file from rest"
                ),
            },
        })
    }
}
