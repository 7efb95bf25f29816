//! The run specification: serde types of the TOML spec file (and of the dict the Python
//! API takes), with unknown keys rejected and every default written beside its field.
//!
//! ```toml
//! [system]                 # innovations form: A, C, K, R; or noise form: A, C, Q, R, S?
//! A = [[0.8, 1.0, 0.0], [0.0, 0.9, 1.0], [0.0, 0.0, 0.9]]
//! C = [[1.0, 0.0, 0.0]]
//! K = [[1.5320], [0.9401], [0.1923]]
//! R = [[10.6414]]
//!
//! allow_unstable = false   # true: simulate and run a system with rho(A) >= 1
//! # B = [[1.0], [0.5], [0.0]]   # optional: a measured input u (n x m_u) and feedthrough
//! # D = [[0.0]]                 # D (m x m_u, default 0); then [input] says what drives u
//!
//! [input]                  # with B: "white" (covariance), "prbs" (amplitude, period) or "file" (path)
//! kind = "white"
//! covariance = [[1.0]]
//!
//! [identification]         # all optional
//! order = 3                # or "auto"; default: the true order when [system] is given
//! past = 5
//! future = 5
//! weighting = "moesp"      # or "identity"
//! noise = "covariance"     # or "algorithm1" (the paper's K^, R^)
//! refine = "auto"          # PEM from 100 output values per parameter (order <= a + 1); or "pem", "none"
//! # feedthrough = false     # with a measured input: fix D = 0 (default true: D estimated)
//! # detrend = "none"        # [data] with inputs: keep the means (default "mean": removed)
//! # balance_outputs = false # identify on y as given (default true: the outputs balanced
//! #                         # per channel by powers of two, the model mapped back)
//!
//! [robust]
//! regularization = 10.0    # or "auto": Theorem 3's admissible C on each identified model
//! horizon = 30
//! on_infeasible = "relax"  # "error" | "relax" | "ce"
//! relax_factor = 2.0
//! solver = "structured"    # or "clarabel": the explicit SOCP (small models only)
//!
//! # [data]                 # instead of [system] and [input]: a recording
//! # path = "y.csv"         # relative to the spec's folder; train_fraction = 0.7
//! # inputs = "u.csv"       # its measured inputs, or input_columns = [1] / ["u"] (0-based or header names)
//!
//! [sweep]                  # optional: dotted keys to value lists, run as their Cartesian product
//! "robust.regularization" = [2, 5, 10, 20, 50]
//! "identification.past" = [5, 10]
//! ```
//!
//! Parsing (TOML or JSON) happens in the front ends; this module only defines the types
//! and turns them into validated core objects, naming the key of any problem.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::identify::Detrend;
use crate::model::InnovationsModel;

mod data;
mod experiment;
mod identification;
mod robust;
mod sweep;
mod system;
#[cfg(test)]
mod tests;

pub use data::{ColumnSpec, DataSpec};
pub use experiment::{ExperimentSpec, SamplesSpec};
pub use identification::{IdentificationSpec, OrderSpec};
pub use robust::{RegularizationSpec, RobustSpec};
pub use sweep::{SweepPoint, SweepValue, SWEEP_KEYS};
pub use system::{signal_hash, InputSpec, SystemSpec};

/// Row-major nested rows, as matrices appear in spec and JSON files.
pub type Rows = Vec<Vec<f64>>;

/// A whole spec file.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Spec {
    /// The true system (needed for simulation and exact evaluation).
    pub system: Option<SystemSpec>,
    /// Identification settings.
    #[serde(default)]
    pub identification: IdentificationSpec,
    /// Robust filter settings.
    #[serde(default)]
    pub robust: RobustSpec,
    /// Monte Carlo settings.
    #[serde(default)]
    pub experiment: ExperimentSpec,
    /// A recorded trajectory, in place of `[system]`.
    pub data: Option<DataSpec>,
    /// `[input]`: the measured input that drives a `[system]` with `B` (absent: no input).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub input: Option<InputSpec>,
    /// `[sweep]`: dotted keys (see [`SWEEP_KEYS`]) to the values they take; the run covers
    /// their Cartesian product (empty: one point, the spec as written).
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub sweep: BTreeMap<String, Vec<SweepValue>>,
}

impl Spec {
    /// Checks the whole spec: exactly one of `[system]` and `[data]`, every table, and every
    /// point of the sweep.
    pub fn validate(&self) -> Result<()> {
        if self.sweep.is_empty() {
            return self.validate_point();
        }
        if self.data.is_some() {
            return Err(Error::invalid("sweep", "given with [data]", "a sweep over a simulated [system]"));
        }
        for (key, values) in &self.sweep {
            if values.is_empty() {
                return Err(Error::invalid(format!("sweep.{key}"), "[]", "a non-empty list of values"));
            }
        }
        // The points are built (and validated) one by one below: refuse an absurd product
        // before building any.
        let count = self.sweep.values().try_fold(1usize, |acc, v| acc.checked_mul(v.len()));
        if count.is_none_or(|c| c > crate::budget::MAX_SWEEP_POINTS) {
            let sizes: Vec<String> = self.sweep.values().map(|v| v.len().to_string()).collect();
            return Err(Error::invalid(
                "sweep",
                format!("{} points ({})", count.map_or("more than 2^64".into(), |c| c.to_string()), sizes.join(" x ")),
                format!("at most {} sweep points (the product of the lists' lengths)", crate::budget::MAX_SWEEP_POINTS),
            ));
        }
        for point in self.sweep_points() {
            // A value of the right kind may still be out of range: name it as the sweep's.
            self.at_point(&point)?.validate_point().map_err(|e| in_table("sweep", e))?;
        }
        Ok(())
    }

    fn validate_point(&self) -> Result<()> {
        match (&self.system, &self.data) {
            (Some(_), Some(_)) => {
                return Err(Error::invalid(
                    "data",
                    "given with [system]",
                    "either [system] (simulate) or [data] (a recording)",
                ))
            }
            (None, None) => {
                return Err(Error::invalid("system", "missing", "a [system] table, or a [data] table with a recording"))
            }
            (Some(sys), None) => {
                let truth = sys.to_innovations()?;
                assumption_1(&truth, sys.allow_unstable)?;
                let opts = self.identification.to_options(Some(truth.n()))?;
                self.identifiable(&opts, truth.m(), truth.inputs())?;
                if let Some(detrend) = &self.identification.detrend {
                    return Err(Error::invalid(
                        "identification.detrend",
                        format!("{detrend:?} with [system]"),
                        "no detrend key: it applies to recorded data ([data]) with inputs; a simulated trial \
                         starts from x_0 = 0 with a zero-mean input and has no mean to remove",
                    ));
                }
                self.identification.input_options(Detrend::None, truth.inputs() > 0, "[system] without B")?;
            }
            (None, Some(d)) => {
                d.validate()?;
                self.identification.to_options(None)?;
                if self.input.is_some() {
                    return Err(Error::invalid(
                        "input",
                        "given with [data]",
                        "no [input] table: a recording's input is data.inputs (a CSV) or data.input_columns",
                    ));
                }
                self.identification.input_options(
                    Detrend::Mean,
                    d.has_inputs(),
                    "[data] without data.inputs or data.input_columns",
                )?;
            }
        }
        self.robust.to_options()?;
        self.experiment.validate()
    }
}

impl Spec {
    /// What identification would refuse on every trial of a simulated run, refused up front
    /// (naming the key): an order the horizons do not allow for `m` outputs, and a sample
    /// length too short for the regression columns the horizons need (`m p` without inputs,
    /// `(m + m_u) p + m_u f` with `m_u` of them; `T - p - f + 1` columns from `T` samples).
    fn identifiable(&self, opts: &crate::identify::IdentifyOptions, m: usize, mu: usize) -> Result<()> {
        let (p, f) = (opts.past, opts.future);
        if let Err(Error::OrderTooLarge { order, reason, .. }) = crate::identify::check_order(opts.order, m, p, f) {
            return Err(Error::invalid(
                "identification.order",
                order,
                format!("an order that past = {p} and future = {f} allow with {m} output(s): {reason}"),
            ));
        }
        let columns = crate::identify::regression_columns(m, mu, p, f);
        let min_samples = crate::identify::min_samples(m, mu, p, f);
        if let Some(t) = self.experiment.samples.lengths().into_iter().find(|&t| t < min_samples) {
            return Err(Error::invalid(
                "experiment.samples (--samples)",
                t,
                format!(
                    "sample lengths of at least {min_samples}: identification with past = {p}, future = {f} and \
                     {m} output(s){} needs {columns} regression columns, T - past - future + 1",
                    if mu > 0 { format!(", {mu} input(s)") } else { String::new() }
                ),
            ));
        }
        Ok(())
    }
}

/// Assumption 1 on the true system of a Monte Carlo run: `rho(A) < 1` (unless
/// `allow_unstable`: then the trials' `J` is infinite and the simulation may diverge),
/// `rho(A - K C) < 1` and `(A, C)` observable (the identified model is evaluated in the true
/// basis, aligned through the observability matrix).
fn assumption_1(truth: &InnovationsModel, allow_unstable: bool) -> Result<()> {
    let rho = truth.rho_a()?;
    if rho >= 1.0 && !allow_unstable {
        return Err(Error::invalid(
            "system.A",
            format!("a matrix with rho(A) = {rho:.6}"),
            "rho(A) < 1 (Assumption 1: the outputs of an unstable system grow without bound and no filter has a \
             finite error J); set `[system] allow_unstable = true` to run it anyway",
        ));
    }
    let rho = truth.rho_closed_loop()?;
    if rho >= 1.0 {
        return Err(Error::invalid(
            "system.K",
            format!("a gain with rho(A - K C) = {rho:.6}"),
            "rho(A - K C) < 1 (Assumption 1: K is the Kalman gain of a stable innovations form)",
        ));
    }
    if !truth.is_observable()? {
        return Err(Error::invalid(
            "system.C",
            "an output matrix with (A, C) unobservable",
            "(A, C) observable (Assumption 1: the identified model is aligned to the truth through O_f)",
        ));
    }
    Ok(())
}

/// Prefixes the key named in an error (`A` becomes `system.A`).
fn in_table(table: &str, e: Error) -> Error {
    let key = |name: String| format!("{table}.{name}");
    match e {
        Error::Shape { name, expected, got } => Error::Shape { name: key(name), expected, got },
        Error::NonFinite { name, value, location } => Error::NonFinite { name: key(name), value, location },
        Error::NotSymmetric { name, i, j, difference } => Error::NotSymmetric { name: key(name), i, j, difference },
        Error::NotPositiveDefinite { name, min_eigenvalue } => {
            Error::NotPositiveDefinite { name: key(name), min_eigenvalue }
        }
        Error::NotPositiveSemidefinite { name, min_eigenvalue } => {
            Error::NotPositiveSemidefinite { name: key(name), min_eigenvalue }
        }
        Error::InvalidOption { name, value, expected } => Error::InvalidOption { name: key(name), value, expected },
        other => other,
    }
}
