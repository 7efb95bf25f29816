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
//! [identification]         # all optional
//! order = 3                # or "auto"; default: the true order when [system] is given
//! past = 5
//! future = 5
//! weighting = "moesp"      # or "identity"
//!
//! [robust]
//! regularization = 10.0    # or "auto": Theorem 3's admissible C on each identified model
//! horizon = 30
//! on_infeasible = "relax"  # "error" | "relax" | "ce"
//! relax_factor = 2.0
//! ```
//!
//! Parsing (TOML or JSON) happens in the front ends; this module only defines the types
//! and turns them into validated core objects, naming the key of any problem.

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::identify::{IdentifyOptions, Order, Weighting};
use crate::linalg::mat_from_rows;
use crate::model::{InnovationsModel, NoiseModel, SystemModel};
use crate::sls::{InfeasiblePolicy, RobustOptions};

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
}

/// `samples`: one sample length or a list.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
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
}

impl Default for ExperimentSpec {
    fn default() -> Self {
        Self { samples: SamplesSpec::One(5000), trials: 1, seed: 0, condition_rho: 0.97, threads: 0 }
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
        if !(self.condition_rho.is_finite() && self.condition_rho > 0.0) {
            return Err(Error::invalid("experiment.condition_rho", self.condition_rho, "a positive number (0.97)"));
        }
        Ok(())
    }
}

/// `[data]`: a recorded trajectory instead of a true system.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DataSpec {
    /// CSV file, relative to the spec file's folder.
    pub path: String,
    /// Share of the record used for identification (default 0.7); the rest is held out.
    #[serde(default = "default_train_fraction")]
    pub train_fraction: f64,
}

fn default_train_fraction() -> f64 {
    0.7
}

impl DataSpec {
    /// Checks `train_fraction` is in `(0, 1)`.
    pub fn validate(&self) -> Result<()> {
        if !(self.train_fraction > 0.0 && self.train_fraction < 1.0) {
            return Err(Error::invalid(
                "data.train_fraction",
                self.train_fraction,
                "a number strictly between 0 and 1",
            ));
        }
        Ok(())
    }
}

impl Spec {
    /// Checks the whole spec: exactly one of `[system]` and `[data]`, and every table.
    pub fn validate(&self) -> Result<()> {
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
                let model = sys.to_model()?;
                let n = model.to_innovations().map(|m| m.n()).map_err(|e| in_table("system", e))?;
                self.identification.to_options(Some(n))?;
            }
            (None, Some(d)) => {
                d.validate()?;
                self.identification.to_options(None)?;
            }
        }
        self.robust.to_options()?;
        self.experiment.validate()
    }
}

/// `[system]`: innovations form (`A, C, K, R`) or noise form (`A, C, Q, R`, optional `S`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SystemSpec {
    /// State matrix.
    #[serde(rename = "A")]
    pub a: Rows,
    /// Output matrix.
    #[serde(rename = "C")]
    pub c: Rows,
    /// Kalman gain (innovations form).
    #[serde(rename = "K")]
    pub k: Option<Rows>,
    /// Innovation covariance (innovations form) or measurement noise covariance (noise form).
    #[serde(rename = "R")]
    pub r: Rows,
    /// Process noise covariance (noise form).
    #[serde(rename = "Q")]
    pub q: Option<Rows>,
    /// Cross covariance `E[w v']` (noise form; default 0).
    #[serde(rename = "S")]
    pub s: Option<Rows>,
}

/// The order key: a number or `"auto"`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum OrderSpec {
    /// A fixed order.
    Fixed(usize),
    /// `"auto"`.
    Named(String),
}

/// `[identification]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct IdentificationSpec {
    /// Model order; `None` means the true system's order (an error without `[system]`).
    pub order: Option<OrderSpec>,
    /// Past horizon `p` (default 5, the paper's experiment).
    pub past: usize,
    /// Future horizon `f` (default 5).
    pub future: usize,
    /// `"moesp"` (default) or `"identity"`.
    pub weighting: String,
}

impl Default for IdentificationSpec {
    fn default() -> Self {
        Self { order: None, past: 5, future: 5, weighting: "moesp".into() }
    }
}

/// The `regularization` key: a number or `"auto"`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum RegularizationSpec {
    /// A fixed bound `C`.
    Value(f64),
    /// `"auto"`: Theorem 3's admissible `C` on each identified model
    /// ([`crate::bounds::auto_regularization`]).
    Named(String),
}

/// `[robust]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RobustSpec {
    /// Bound `C` on `||[Phi_w Phi_v]||_H2` (default 10, the paper's), or `"auto"`.
    pub regularization: RegularizationSpec,
    /// FIR horizon `T_h` (default 30).
    pub horizon: usize,
    /// `"error"`, `"relax"` (default) or `"ce"`.
    pub on_infeasible: String,
    /// Factor on `C_min` for the relax policy (default 2).
    pub relax_factor: f64,
}

impl Default for RobustSpec {
    fn default() -> Self {
        let d = RobustOptions::default();
        Self {
            regularization: RegularizationSpec::Value(d.regularization),
            horizon: d.horizon,
            on_infeasible: d.on_infeasible.to_string(),
            relax_factor: d.relax_factor,
        }
    }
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

impl SystemSpec {
    /// The validated model; errors name the key (`system.K`, ...).
    pub fn to_model(&self) -> Result<SystemModel> {
        let m = |name: &str, rows: &Rows| mat_from_rows(name, rows);
        let build = || -> Result<SystemModel> {
            let (a, c, r) = (m("A", &self.a)?, m("C", &self.c)?, m("R", &self.r)?);
            match (&self.k, &self.q) {
                (Some(k), None) => {
                    if self.s.is_some() {
                        return Err(Error::invalid("S", "given with K", "S only in noise form (A, C, Q, R, S)"));
                    }
                    Ok(SystemModel::Innovations(InnovationsModel::new(a, c, m("K", k)?, r)?))
                }
                (None, Some(q)) => {
                    let s = self.s.as_ref().map(|s| m("S", s)).transpose()?;
                    Ok(SystemModel::Noise(NoiseModel::new(a, c, m("Q", q)?, r, s)?))
                }
                (Some(_), Some(_)) => Err(Error::invalid(
                    "K",
                    "given with Q",
                    "either K (innovations form: A, C, K, R) or Q (noise form: A, C, Q, R, S), not both",
                )),
                (None, None) => Err(Error::invalid(
                    "K",
                    "missing",
                    "K (innovations form: A, C, K, R) or Q (noise form: A, C, Q, R, optional S)",
                )),
            }
        };
        build().map_err(|e| in_table("system", e))
    }
}

impl IdentificationSpec {
    /// The identification options; `default_order` fills a missing `order`.
    pub fn to_options(&self, default_order: Option<usize>) -> Result<IdentifyOptions> {
        let order = match &self.order {
            Some(OrderSpec::Fixed(n)) => format!("{n}").parse::<Order>(),
            Some(OrderSpec::Named(s)) => s.parse::<Order>(),
            None => default_order.map(Order::Fixed).ok_or_else(|| {
                Error::invalid("order", "missing", "a number or \"auto\" (there is no [system] to take it from)")
            }),
        };
        let build = || -> Result<IdentifyOptions> {
            let weighting: Weighting = self.weighting.parse()?;
            for (name, v) in [("past", self.past), ("future", self.future)] {
                if v == 0 {
                    return Err(Error::invalid(name, v, "a whole number >= 1"));
                }
            }
            Ok(IdentifyOptions { order: order.clone()?, past: self.past, future: self.future, weighting })
        };
        build().map_err(|e| in_table("identification", e))
    }
}

impl RobustSpec {
    /// The robust design options, validated, and whether `regularization` is `"auto"`
    /// (then the options carry the default `C`, to be replaced per model).
    pub fn to_options(&self) -> Result<(RobustOptions, bool)> {
        let build = || -> Result<(RobustOptions, bool)> {
            let on_infeasible: InfeasiblePolicy = self.on_infeasible.parse()?;
            let (regularization, auto) = match &self.regularization {
                RegularizationSpec::Value(c) => (*c, false),
                RegularizationSpec::Named(s) if s == "auto" => (RobustOptions::default().regularization, true),
                RegularizationSpec::Named(s) => {
                    return Err(Error::invalid("regularization", format!("{s:?}"), "a positive number or \"auto\""))
                }
            };
            let o =
                RobustOptions { regularization, horizon: self.horizon, on_infeasible, relax_factor: self.relax_factor };
            o.validate()?;
            Ok((o, auto))
        };
        build().map_err(|e| in_table("robust", e))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sys(k: Option<Rows>, q: Option<Rows>) -> SystemSpec {
        SystemSpec { a: vec![vec![0.5]], c: vec![vec![1.0]], k, r: vec![vec![1.0]], q, s: None }
    }

    #[test]
    fn forms_are_told_apart_and_mixed_forms_rejected() {
        assert!(matches!(sys(Some(vec![vec![0.1]]), None).to_model(), Ok(SystemModel::Innovations(_))));
        assert!(matches!(sys(None, Some(vec![vec![0.1]])).to_model(), Ok(SystemModel::Noise(_))));
        let e = sys(Some(vec![vec![0.1]]), Some(vec![vec![0.1]])).to_model().unwrap_err();
        assert!(e.to_string().contains("system.K"), "{e}");
        let e = sys(None, None).to_model().unwrap_err();
        assert!(e.to_string().contains("system.K"), "{e}");
    }

    #[test]
    fn errors_name_the_key() {
        let mut s = sys(Some(vec![vec![0.1, 0.2]]), None);
        let e = s.to_model().unwrap_err();
        assert!(e.to_string().contains("system.K"), "{e}");
        s.k = Some(vec![vec![0.1]]);
        s.r = vec![vec![-1.0]];
        let e = s.to_model().unwrap_err();
        assert!(e.to_string().contains("system.R"), "{e}");
        let id = IdentificationSpec { weighting: "pca".into(), ..Default::default() };
        let e = id.to_options(Some(3)).unwrap_err();
        assert!(e.to_string().contains("identification.weighting"), "{e}");
        let rb = RobustSpec { on_infeasible: "ignore".into(), ..Default::default() };
        assert!(rb.to_options().unwrap_err().to_string().contains("robust.on_infeasible"));
    }
}
