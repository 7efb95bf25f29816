//! `[sweep]`: the keys a sweep may vary, their values, and the points of the product.

use std::collections::BTreeMap;
use std::fmt;

use serde::{Deserialize, Serialize};

use super::{OrderSpec, RegularizationSpec, Spec};
use crate::error::{Error, Result};

/// The keys a `[sweep]` may vary: the settings of a trial, never the system or the seeds.
pub const SWEEP_KEYS: [&str; 11] = [
    "identification.order",
    "identification.past",
    "identification.future",
    "identification.weighting",
    "identification.noise",
    "identification.refine",
    "robust.regularization",
    "robust.horizon",
    "robust.on_infeasible",
    "robust.relax_factor",
    "robust.solver",
];

/// One value of a swept key: a number or a name (`"auto"`, `"identity"`, ...).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged, expecting = "a number or a name (a string)")]
pub enum SweepValue {
    /// A number (whole numbers where the key needs one).
    Number(f64),
    /// A name.
    Text(String),
}

impl fmt::Display for SweepValue {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            SweepValue::Number(x) => write!(f, "{x}"),
            SweepValue::Text(s) => write!(f, "{s:?}"),
        }
    }
}

impl SweepValue {
    /// The number, if it is one.
    pub fn as_f64(&self) -> Option<f64> {
        match self {
            SweepValue::Number(x) => Some(*x),
            SweepValue::Text(_) => None,
        }
    }
}

/// A point of a sweep: each swept key with its value there.
pub type SweepPoint = BTreeMap<String, SweepValue>;

impl Spec {
    /// The points of the sweep, in order: the Cartesian product of the value lists, keys in
    /// sorted order, the last key varying fastest; one empty point without a sweep.
    pub fn sweep_points(&self) -> Vec<SweepPoint> {
        let mut points = vec![SweepPoint::new()];
        for (key, values) in &self.sweep {
            points = points
                .into_iter()
                .flat_map(|p| {
                    values.iter().map(move |v| {
                        let mut q = p.clone();
                        q.insert(key.clone(), v.clone());
                        q
                    })
                })
                .collect();
        }
        points
    }

    /// The spec at one point of the sweep: each swept key set to its value, no `[sweep]`.
    /// Errors name the key (`sweep.robust.horizon`): unknown keys and values of the wrong kind.
    pub fn at_point(&self, point: &SweepPoint) -> Result<Spec> {
        let mut spec = Spec { sweep: BTreeMap::new(), ..self.clone() };
        for (key, value) in point {
            set_key(&mut spec, key, value)?;
        }
        Ok(spec)
    }
}

/// Sets the dotted `key` of `spec` to `value` (a sweep point's entry).
fn set_key(spec: &mut Spec, key: &str, value: &SweepValue) -> Result<()> {
    let name = format!("sweep.{key}");
    let number = || value.as_f64().ok_or_else(|| Error::invalid(&name, value, "a number"));
    let whole = || -> Result<usize> {
        match value.as_f64() {
            Some(x) if x >= 0.0 && x.fract() == 0.0 && x < 1e15 => Ok(x as usize),
            _ => Err(Error::invalid(&name, value, "a whole number")),
        }
    };
    let text = || match value {
        SweepValue::Text(s) => Ok(s.clone()),
        SweepValue::Number(_) => Err(Error::invalid(&name, value, "a name (a string)")),
    };
    match key {
        "identification.order" => {
            spec.identification.order = Some(match value {
                SweepValue::Number(_) => OrderSpec::Fixed(whole()?),
                SweepValue::Text(s) => OrderSpec::Named(s.clone()),
            })
        }
        "identification.past" => spec.identification.past = whole()?,
        "identification.future" => spec.identification.future = whole()?,
        "identification.weighting" => spec.identification.weighting = text()?,
        "identification.noise" => spec.identification.noise = text()?,
        "identification.refine" => spec.identification.refine = text()?,
        "robust.regularization" => {
            spec.robust.regularization = match value {
                SweepValue::Number(c) => RegularizationSpec::Value(*c),
                SweepValue::Text(s) => RegularizationSpec::Named(s.clone()),
            }
        }
        "robust.horizon" => spec.robust.horizon = whole()?,
        "robust.on_infeasible" => spec.robust.on_infeasible = text()?,
        "robust.relax_factor" => spec.robust.relax_factor = number()?,
        "robust.solver" => spec.robust.solver = text()?,
        _ => return Err(Error::invalid(&name, "an unknown key", format!("one of {}", SWEEP_KEYS.join(", ")))),
    }
    Ok(())
}
