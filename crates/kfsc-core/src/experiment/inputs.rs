//! The measured input of a Monte Carlo run (issue 14; docs/inputs.md): which `[input]`
//! tables `kfsc run` accepts, and each trial's fresh draw.
//!
//! A trial of a system `x+ = A x + B u + K e`, `y = C x + D u + e` draws a new white input
//! `u_k ~ N(0, Sigma_u)` from the trial seed's input stream ([`input_seed`] of
//! [`super::trial_seed`]), so the draw is a pure function of `(base seed, samples, trial)`
//! like the noise, and independent of the thread count. With a white input the noise and
//! input responses are uncorrelated and `J^2 = J_e^2 + J_u^2` exactly
//! ([`crate::evaluate::evaluate_with_inputs`]); that is why only `kind = "white"` runs:
//!
//! - a PRBS has the same lag-0 covariance as a white input of covariance `amplitude^2 I`
//!   only when its clock period is 1, and is not Gaussian; with a longer period it is
//!   correlated over `period` samples, and no white-equivalent gives its `J` exactly. An
//!   empirical `J` per trial would add Monte Carlo noise of its own to every row (and a
//!   long simulation to every trial), so the run refuses it rather than report an
//!   approximation as `J`;
//! - a file input is one recorded signal: it cannot be redrawn per trial, so trials would
//!   not be independent draws of the experiment.
//!
//! Identification with inputs has no Algorithm-1 noise route (its refinement, the default
//! `refine = "pem"`, runs over `A, C, K, B, D`), and Theorems 1 and 3 bound the output-only
//! error (they say nothing of `B - B^`, `D - D^`): a spec asking for either with an input is
//! refused, naming the key,
//! before any trial runs (by [`super::plan()`], so `kfsc check` agrees with `kfsc run`).

use faer::Mat;

use crate::error::{Error, Result};
use crate::identify::{Detrend, IdentifyOptions, NoiseRoute};
use crate::model::InnovationsModel;
use crate::simulate::{input_seed, white_input};
use crate::spec::{InputSpec, Spec, SweepPoint};

/// The input every trial of a run draws afresh: white Gaussian with this covariance.
#[derive(Debug, Clone, PartialEq)]
pub struct TrialInput {
    /// `Sigma_u` (`m_u x m_u`, symmetric positive semidefinite).
    pub covariance: Mat<f64>,
    /// Estimate `D` (`identification.feedthrough`, default true); false fixes `D = 0`.
    pub feedthrough: bool,
}

impl TrialInput {
    /// The input of the trial seeded `seed` (the trial's seed, [`super::trial_seed`]): `samples`
    /// rows drawn from the input stream [`input_seed`]`(seed)`, distinct from the noise's.
    pub fn draw(&self, samples: usize, seed: u64) -> Result<Mat<f64>> {
        white_input(self.covariance.as_ref(), samples, input_seed(seed))
    }
}

/// The run's input: `None` for an output-only system; an error naming the key for any
/// combination the experiment cannot run honestly (module docs).
pub fn trial_input(spec: &Spec, truth: &InnovationsModel, points: &[SweepPoint]) -> Result<Option<TrialInput>> {
    let mu = truth.inputs();
    let covariance =
        match (mu, &spec.input) {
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
                    "an [input] table for the {mu} input(s) of system.B: kind = \"white\" with covariance ({mu} x {mu})"
                ),
                ))
            }
            (_, Some(InputSpec::White { covariance })) => covariance,
            (_, Some(InputSpec::Prbs { .. })) => return Err(Error::invalid(
                "input.kind",
                "\"prbs\"",
                "\"white\": the Monte Carlo experiment does not yet support measured inputs of kind \"prbs\" (J is \
                 exact only for a white input, and an empirical J would add its own noise to every trial; evaluate \
                 a PRBS-driven filter with kfsc evaluate; docs/inputs.md)",
            )),
            (_, Some(InputSpec::File { .. })) => {
                return Err(Error::invalid(
                    "input.kind",
                    "\"file\"",
                    "\"white\": a file input is one recorded signal and cannot be redrawn per trial (identify and \
                 evaluate it with the single commands; docs/inputs.md)",
                ))
            }
        };
    // One draw checks the table as a simulation would (shape m_u x m_u, finite, symmetric,
    // positive semidefinite), with the errors naming `input.covariance`.
    if let Some(table) = &spec.input {
        table.generate(1, mu, 0)?;
    }
    let covariance = Mat::from_fn(mu, mu, |i, j| covariance[i][j]);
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
    let feedthrough = spec.identification.input_options(Detrend::None, true, "")?.feedthrough;
    Ok(Some(TrialInput { covariance, feedthrough }))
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
