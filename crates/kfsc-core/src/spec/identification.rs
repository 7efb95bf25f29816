//! `[identification]`: the identification settings.

use serde::{Deserialize, Serialize};

use super::in_table;
use crate::error::{Error, Result};
use crate::identify::{Detrend, IdentifyOptions, InputOptions, NoiseRoute, Order, Refine, Weighting};

/// The order key: a number or `"auto"`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged, expecting = "a model order (a whole number >= 1) or \"auto\"")]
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
    /// How `K, R` are obtained: `"covariance"` (default) or `"algorithm1"` (the paper's).
    pub noise: String,
    /// `"auto"` (default: prediction-error refinement from 100 counted output values per free
    /// parameter, at an order at most one above the one the canonical correlations support),
    /// `"pem"` (always) or `"none"` (the paper's).
    pub refine: String,
    /// With a measured input: estimate the feedthrough `D` (`None`: the default, true);
    /// false fixes `D = 0`. Given without an input it is an error. Not serialized when
    /// absent, so the canonical spec (and its hash) of output-only runs is unchanged.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub feedthrough: Option<bool>,
    /// With recorded data and a measured input: `"mean"` (`None`: the default) removes the
    /// training part's means of `y` and `u`, `"none"` leaves the data alone. An error with
    /// `[system]` or without an input. Not serialized when absent.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub detrend: Option<String>,
    /// Identification on the outputs balanced per channel by powers of two
    /// ([`IdentifyOptions::balance_outputs`]; `None`: the default, true). Not serialized
    /// when absent.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub balance_outputs: Option<bool>,
}

impl Default for IdentificationSpec {
    fn default() -> Self {
        let d = IdentifyOptions::with_order(Order::Auto);
        Self {
            order: None,
            past: d.past,
            future: d.future,
            weighting: d.weighting.to_string(),
            noise: d.noise.to_string(),
            refine: d.refine.to_string(),
            feedthrough: None,
            detrend: None,
            balance_outputs: None,
        }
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
            let noise: NoiseRoute = self.noise.parse()?;
            let refine: Refine = self.refine.parse()?;
            for (name, v) in [("past", self.past), ("future", self.future)] {
                if v == 0 {
                    return Err(Error::invalid(name, v, "a whole number >= 1"));
                }
            }
            Ok(IdentifyOptions {
                order: order.clone()?,
                past: self.past,
                future: self.future,
                weighting,
                noise,
                refine,
                balance_outputs: self.balance_outputs.unwrap_or(true),
            })
        };
        build().map_err(|e| in_table("identification", e))
    }
}

impl IdentificationSpec {
    /// The options of identification with measured inputs: `feedthrough` (default true) and
    /// `detrend` (default `default_detrend`), the initial state estimated. `has_inputs` says
    /// whether there is an input; without one, either key given is an error naming it and
    /// `without` (what the spec lacks), rather than ignored.
    pub fn input_options(&self, default_detrend: Detrend, has_inputs: bool, without: &str) -> Result<InputOptions> {
        if !has_inputs {
            let given = [("feedthrough", self.feedthrough.is_some()), ("detrend", self.detrend.is_some())];
            if let Some((key, _)) = given.iter().find(|(_, g)| *g) {
                return Err(Error::invalid(
                    format!("identification.{key}"),
                    format!("given for {without}"),
                    "the key left out: it applies only to identification with a measured input",
                ));
            }
        }
        let detrend = match &self.detrend {
            Some(d) => d.parse::<Detrend>().map_err(|e| in_table("identification", e))?,
            None => default_detrend,
        };
        Ok(InputOptions { feedthrough: self.feedthrough.unwrap_or(true), detrend, initial_state: true })
    }
}
