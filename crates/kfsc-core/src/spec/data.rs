//! `[data]`: a recorded trajectory in place of a true system.

use std::fmt;

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

/// `[data]`: a recorded trajectory instead of a true system.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DataSpec {
    /// CSV file, relative to the spec file's folder.
    pub path: String,
    /// Share of the record used for identification (default 0.7); the rest is held out.
    #[serde(default = "default_train_fraction")]
    pub train_fraction: f64,
    /// A CSV of the measured inputs `u` (one row per row of `path`, `m_u` columns), relative
    /// to the spec file's folder like `path`; absent: no input (or `input_columns`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub inputs: Option<String>,
    /// Which columns of `path`'s CSV are inputs (0-based indices, or names of its header
    /// line); the other columns are the outputs. Absent: no input (or `inputs`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub input_columns: Option<Vec<ColumnSpec>>,
}

/// One entry of `data.input_columns`: a 0-based column index or a header name.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(
    untagged,
    expecting = "a 0-based column index (a whole number >= 0) or a column name of the CSV's header (a string)"
)]
pub enum ColumnSpec {
    /// A 0-based column index.
    Index(usize),
    /// A name in the CSV's header line.
    Name(String),
}

impl fmt::Display for ColumnSpec {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ColumnSpec::Index(i) => write!(f, "{i}"),
            ColumnSpec::Name(s) => write!(f, "{s:?}"),
        }
    }
}

fn default_train_fraction() -> f64 {
    0.7
}

impl DataSpec {
    /// Checks `train_fraction` is in `(0, 1)`, and the input keys: at most one of `inputs`
    /// and `input_columns`, the latter non-empty without repeats. (Whether the columns exist
    /// is for the front end that reads the file.)
    pub fn validate(&self) -> Result<()> {
        if !(self.train_fraction > 0.0 && self.train_fraction < 1.0) {
            return Err(Error::invalid(
                "data.train_fraction",
                self.train_fraction,
                "a number strictly between 0 and 1",
            ));
        }
        if let (Some(file), Some(_)) = (&self.inputs, &self.input_columns) {
            return Err(Error::invalid(
                "data.input_columns",
                format!("given with data.inputs = {file:?}"),
                "either data.inputs (a CSV of the inputs) or data.input_columns (columns of data.path), not both",
            ));
        }
        if let Some(columns) = &self.input_columns {
            if columns.is_empty() {
                return Err(Error::invalid(
                    "data.input_columns",
                    "[]",
                    "a non-empty list of column indices (0-based) or header names; leave the key out for no input",
                ));
            }
            for (i, c) in columns.iter().enumerate() {
                if columns[..i].contains(c) {
                    return Err(Error::invalid("data.input_columns", format!("{c} twice"), "each column at most once"));
                }
            }
        }
        Ok(())
    }

    /// Whether the recording has a measured input (`inputs` or `input_columns`).
    pub fn has_inputs(&self) -> bool {
        self.inputs.is_some() || self.input_columns.is_some()
    }
}
