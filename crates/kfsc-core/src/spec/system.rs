//! `[system]` and `[input]`: the true system of a simulation and what drives its input.

use faer::Mat;
use serde::{Deserialize, Serialize};

use super::{in_table, Rows};
use crate::error::{Error, Result};
use crate::linalg::mat_from_rows;
use crate::model::{InnovationsModel, NoiseModel, SystemModel};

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
    /// Simulate (and run the experiment on) a system with `rho(A) >= 1` (default false: an
    /// error, Assumption 1). Its trials' `J` is infinite, and a simulation that leaves the
    /// finite numbers still stops with an error.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub allow_unstable: bool,
    /// Input matrix (`n x m_u`): the system has a measured input, described by `[input]`.
    #[serde(rename = "B", default, skip_serializing_if = "Option::is_none")]
    pub b: Option<Rows>,
    /// Feedthrough (`m x m_u`; default 0; only with `B`).
    #[serde(rename = "D", default, skip_serializing_if = "Option::is_none")]
    pub d: Option<Rows>,
}

/// `[input]`: what drives the measured input `u` of a system with `B`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, tag = "kind", rename_all = "lowercase")]
pub enum InputSpec {
    /// White Gaussian `u_k ~ N(0, covariance)`, i.i.d.
    White {
        /// `m_u x m_u`, symmetric positive semidefinite.
        covariance: Rows,
    },
    /// A pseudo-random binary sequence: each input column independently `+amplitude` or
    /// `-amplitude` with probability 1/2, redrawn every `period` samples (the clock period).
    Prbs {
        /// The level (default 1).
        #[serde(default = "one")]
        amplitude: f64,
        /// Clock period in samples (default 1).
        #[serde(default = "one_sample")]
        period: usize,
        /// Number of input columns `m_u` (default: the columns of `B`).
        #[serde(default)]
        columns: Option<usize>,
    },
    /// A recorded input (CSV, one row per time step, `m_u` columns); front ends read it and
    /// attach its values ([`InputSpec::attach_signal`]).
    File {
        /// The CSV path (relative to the spec file's folder; for a spec given as a Python dict,
        /// to the working directory).
        path: String,
        /// The FNV-1a hash of the signal's values ([`signal_hash`]), set when the front end
        /// attaches the file: it enters the spec's hash, so a run's identity covers the file's
        /// content. Given in a spec, it pins the file: a different content is an error.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        content_hash: Option<String>,
        /// The file's values (`rows x m_u`), attached by the front end; never serialised.
        #[serde(skip)]
        signal: Option<std::sync::Arc<Mat<f64>>>,
    },
}

/// The FNV-1a hash (16 hex digits) of a signal's values: its shape, then the bits of every
/// entry row by row. Two files with the same numbers in different formatting hash alike.
pub fn signal_hash(u: faer::MatRef<'_, f64>) -> String {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    let mut eat = |bytes: [u8; 8]| {
        for b in bytes {
            h ^= u64::from(b);
            h = h.wrapping_mul(0x0100_0000_01b3);
        }
    };
    eat((u.nrows() as u64).to_le_bytes());
    eat((u.ncols() as u64).to_le_bytes());
    for i in 0..u.nrows() {
        for j in 0..u.ncols() {
            eat(u[(i, j)].to_bits().to_le_bytes());
        }
    }
    format!("{h:016x}")
}

fn one() -> f64 {
    1.0
}

fn one_sample() -> usize {
    1
}

impl SystemSpec {
    /// The validated model in innovations form (a noise form converted through (4)); errors
    /// name the key. A noise form with an unstable mode its output does not see has no
    /// Kalman filter: for a spec that is its input, so an invalid `system.C`, where the
    /// conversion itself reports it as a failure of the Riccati equation.
    pub fn to_innovations(&self) -> Result<InnovationsModel> {
        Self::innovations(&self.to_model()?)
    }

    /// [`SystemSpec::to_innovations`] of the model [`SystemSpec::to_model`] gave.
    pub fn innovations(model: &SystemModel) -> Result<InnovationsModel> {
        model.to_innovations().map_err(|e| match e {
            Error::NotDetectable { .. } => Error::invalid(
                "system.C",
                format!("an output matrix with which {e}"),
                "(A, C) detectable: every mode of A with modulus >= 1 seen in the output",
            ),
            other => in_table("system", other),
        })
    }

    /// The validated model; errors name the key (`system.K`, ...).
    pub fn to_model(&self) -> Result<SystemModel> {
        let m = |name: &str, rows: &Rows| mat_from_rows(name, rows);
        let build = || -> Result<SystemModel> {
            let (a, c, r) = (m("A", &self.a)?, m("C", &self.c)?, m("R", &self.r)?);
            let outs = c.nrows();
            let inputs = match (&self.b, &self.d) {
                (None, None) => None,
                (None, Some(_)) => return Err(Error::invalid("D", "given without B", "B (n x m_u) with D")),
                (Some(b), d) => {
                    let b = m("B", b)?;
                    let d = match d {
                        Some(d) => m("D", d)?,
                        None => Mat::zeros(outs, b.ncols()),
                    };
                    Some((b, d))
                }
            };
            match (&self.k, &self.q) {
                (Some(k), None) => {
                    if self.s.is_some() {
                        return Err(Error::invalid("S", "given with K", "S only in noise form (A, C, Q, R, S)"));
                    }
                    let model = InnovationsModel::new(a, c, m("K", k)?, r)?;
                    Ok(SystemModel::Innovations(match inputs {
                        Some((b, d)) => model.with_inputs(b, d)?,
                        None => model,
                    }))
                }
                (None, Some(q)) => {
                    let s = self.s.as_ref().map(|s| m("S", s)).transpose()?;
                    let model = NoiseModel::new(a, c, m("Q", q)?, r, s)?;
                    Ok(SystemModel::Noise(match inputs {
                        Some((b, d)) => model.with_inputs(b, d)?,
                        None => model,
                    }))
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

impl InputSpec {
    /// Attaches the values of a `kind = "file"` input (read by a front end from `path`):
    /// every entry finite, at least one row; sets `content_hash` ([`signal_hash`]), or checks
    /// it against the one the spec pins. Errors name `input.path` / `input.content_hash`.
    pub fn attach_signal(&mut self, u: Mat<f64>) -> Result<()> {
        let InputSpec::File { path, content_hash, signal } = self else {
            return Err(Error::invalid("input.kind", "not \"file\"", "\"file\" to attach a signal to"));
        };
        if u.nrows() == 0 || u.ncols() == 0 {
            return Err(Error::invalid(
                "input.path",
                format!("{path:?} ({} x {})", u.nrows(), u.ncols()),
                "a CSV with at least one row and one column",
            ));
        }
        for j in 0..u.ncols() {
            for i in 0..u.nrows() {
                if !u[(i, j)].is_finite() {
                    return Err(Error::invalid(
                        "input.path",
                        format!("{path:?} (row {}, column {}: {})", i + 1, j + 1, u[(i, j)]),
                        "finite numbers only",
                    ));
                }
            }
        }
        let hash = signal_hash(u.as_ref());
        if let Some(pinned) = content_hash.as_ref().filter(|p| **p != hash) {
            return Err(Error::invalid(
                "input.content_hash",
                pinned.clone(),
                format!("the hash of {path:?} as it is now ({hash}): the file changed"),
            ));
        }
        *content_hash = Some(hash);
        *signal = Some(std::sync::Arc::new(u));
        Ok(())
    }

    /// The input for `samples` steps of a system with `inputs` input columns, from `seed`
    /// ([`crate::simulate::input_seed`] gives a stream distinct from the noise's). `File`
    /// inputs are read by the front ends: here they are an error.
    pub fn generate(&self, samples: usize, inputs: usize, seed: u64) -> Result<Mat<f64>> {
        use crate::simulate::{prbs_input, white_input};
        let build = || match self {
            InputSpec::White { covariance } => {
                white_input(mat_from_rows("covariance", covariance)?.as_ref(), samples, seed)
            }
            InputSpec::Prbs { amplitude, period, columns } => {
                let cols = columns.unwrap_or(inputs);
                if cols != inputs {
                    return Err(Error::invalid("columns", cols, format!("the {inputs} columns of system.B")));
                }
                prbs_input(*amplitude, *period, cols, samples, seed)
            }
            InputSpec::File { signal: Some(u), path, .. } => {
                if u.nrows() < samples {
                    return Err(Error::invalid(
                        "path",
                        format!("{path:?} ({} rows)", u.nrows()),
                        format!("a file of at least {samples} rows (one per sample)"),
                    ));
                }
                Ok(u.as_ref().subrows(0, samples).to_owned())
            }
            InputSpec::File { path, signal: None, .. } => Err(Error::invalid(
                "path",
                format!("{path:?} (not read)"),
                "a file the command line or Python front end has read (InputSpec::attach_signal)",
            )),
        };
        let u = build().map_err(|e| in_table("input", e))?;
        if u.ncols() != inputs {
            return Err(Error::Shape {
                name: "input.covariance".into(),
                expected: format!("{inputs} x {inputs} (m_u x m_u, the columns of system.B)"),
                got: format!("{} columns", u.ncols()),
            });
        }
        Ok(u)
    }
}
