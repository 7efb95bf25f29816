//! `[robust]`: the robust filter's settings.

use serde::{Deserialize, Serialize};

use super::in_table;
use crate::error::{Error, Result};
use crate::sls::{InfeasiblePolicy, RobustOptions, SlsSolver};

/// The `regularization` key: a number or `"auto"`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged, expecting = "a bound C (a number > 0) or \"auto\"")]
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
    /// The solver of problem (7): `"structured"` (default) or `"clarabel"`. Not serialized
    /// when it is the default, so that the canonical spec (and its hash) of existing runs
    /// is unchanged.
    #[serde(skip_serializing_if = "is_default_solver")]
    pub solver: String,
}

fn is_default_solver(solver: &String) -> bool {
    *solver == SlsSolver::default().to_string()
}

impl Default for RobustSpec {
    fn default() -> Self {
        let d = RobustOptions::default();
        Self {
            regularization: RegularizationSpec::Value(d.regularization),
            horizon: d.horizon,
            on_infeasible: d.on_infeasible.to_string(),
            relax_factor: d.relax_factor,
            solver: d.solver.to_string(),
        }
    }
}

impl RobustSpec {
    /// The robust design options, validated, and whether `regularization` is `"auto"`
    /// (then the options carry the default `C`, to be replaced per model).
    pub fn to_options(&self) -> Result<(RobustOptions, bool)> {
        let build = || -> Result<(RobustOptions, bool)> {
            let on_infeasible: InfeasiblePolicy = self.on_infeasible.parse()?;
            let solver: SlsSolver = self.solver.parse()?;
            let (regularization, auto) = match &self.regularization {
                RegularizationSpec::Value(c) => (*c, false),
                RegularizationSpec::Named(s) if s == "auto" => (RobustOptions::default().regularization, true),
                RegularizationSpec::Named(s) => {
                    return Err(Error::invalid("regularization", format!("{s:?}"), "a positive number or \"auto\""))
                }
            };
            let o = RobustOptions {
                regularization,
                horizon: self.horizon,
                on_infeasible,
                relax_factor: self.relax_factor,
                solver,
            };
            o.validate()?;
            crate::budget::check_horizon(self.horizon, "horizon")?;
            Ok((o, auto))
        };
        build().map_err(|e| in_table("robust", e))
    }
}
