//! The recording of `kfsc run`'s recorded-data mode: the outputs `y` of `[data] path` and,
//! with a measured input, the inputs `u`, from a file of their own (`data.inputs`, one row
//! per row of `path`) or from columns of `path` (`data.input_columns`: 0-based indices or
//! names of the CSV's header line; the other columns, in file order, are the outputs).
//!
//! Every problem is bad input (exit 2) naming the key and the file: both keys given (the
//! spec's validation), a column out of range, named without a header, given twice (also as
//! an index and a name), all columns inputs, a row count that differs from `path`'s, and a
//! value that is not a finite number (the CSV reader names its line and column).

use std::path::{Path, PathBuf};

use faer::Mat;
use kfsc_core::spec::{ColumnSpec, DataSpec};

use crate::error::{CliError, CliResult};
use crate::files::{read_csv, read_csv_with_header};

/// Where the input of a recording came from, as the report names it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum InputSource {
    /// `data.inputs`: a file of its own (the path as written in the spec).
    File(String),
    /// `data.input_columns`: these 0-based columns of `data.path`.
    Columns(Vec<usize>),
}

/// A recording read and checked.
#[derive(Debug)]
pub struct Recording {
    /// The outputs (`T x m`).
    pub y: Mat<f64>,
    /// The inputs (`T x m_u`) and where they came from; `None` without a measured input.
    pub u: Option<(Mat<f64>, InputSource)>,
    /// The file of `data.path`, resolved.
    pub path: PathBuf,
}

/// `key: message`, of the same kind (exit code) as `e`.
fn keyed(key: &str, e: CliError) -> CliError {
    match e {
        CliError::Input(m) => CliError::Input(format!("{key}: {m}")),
        CliError::Failure(m) => CliError::Failure(format!("{key}: {m}")),
    }
}

/// Reads the recording of `data`, its relative paths resolved against `base` (the spec's
/// folder).
pub fn read(data: &DataSpec, base: &Path) -> CliResult<Recording> {
    // `-` is standard input (once), not a file named `-` in the spec's folder.
    let resolve = |p: &str| if p == "-" { std::path::PathBuf::from("-") } else { base.join(p) };
    if data.path == "-" && data.inputs.as_deref() == Some("-") {
        return Err(CliError::input(
            "data.path and data.inputs are both `-`: standard input can hold one of them; write the other to a file",
        ));
    }
    let path = resolve(&data.path);
    let origin = path.display().to_string();
    if let Some(columns) = &data.input_columns {
        let key = "data.path / data.input_columns";
        let (all, header) = read_csv_with_header(&path).map_err(|e| keyed(key, e))?;
        let picked = resolve_columns(columns, all.ncols(), header.as_deref(), &origin)?;
        let outputs: Vec<usize> = (0..all.ncols()).filter(|j| !picked.contains(j)).collect();
        let y = Mat::from_fn(all.nrows(), outputs.len(), |k, j| all[(k, outputs[j])]);
        let u = Mat::from_fn(all.nrows(), picked.len(), |k, j| all[(k, picked[j])]);
        return Ok(Recording { y, u: Some((u, InputSource::Columns(picked))), path });
    }
    let y = read_csv(&path).map_err(|e| keyed("data.path", e))?;
    let Some(file) = &data.inputs else {
        return Ok(Recording { y, u: None, path });
    };
    let input_path = resolve(file);
    let u = read_csv(&input_path).map_err(|e| keyed("data.inputs", e))?;
    if u.nrows() != y.nrows() {
        return Err(CliError::input(format!(
            "data.inputs: {} has {} rows, but data.path {origin} has {}; give one input row per output row",
            input_path.display(),
            u.nrows(),
            y.nrows()
        )));
    }
    Ok(Recording { y, u: Some((u, InputSource::File(file.clone()))), path })
}

/// The 0-based indices of `columns` in a file of `width` columns with header `header`;
/// errors name `data.input_columns` and the file `origin`.
fn resolve_columns(
    columns: &[ColumnSpec],
    width: usize,
    header: Option<&[String]>,
    origin: &str,
) -> CliResult<Vec<usize>> {
    let bad = |msg: String| CliError::input(format!("data.input_columns: {msg}"));
    let mut picked: Vec<usize> = Vec::with_capacity(columns.len());
    for c in columns {
        let j = match c {
            ColumnSpec::Index(j) if *j < width => *j,
            ColumnSpec::Index(j) => {
                return Err(bad(format!(
                    "column {j} is out of range: {origin} has {width} column(s), 0-based indices 0 to {}",
                    width.saturating_sub(1)
                )))
            }
            ColumnSpec::Name(name) => {
                let header = header.ok_or_else(|| {
                    bad(format!(
                        "{name:?} is a column name, but {origin} has no header line; give 0-based column indices, \
                         or add a header line of names"
                    ))
                })?;
                let hits: Vec<usize> = (0..header.len()).filter(|&j| header[j] == *name).collect();
                match hits[..] {
                    [j] => j,
                    [] => {
                        return Err(bad(format!(
                            "{name:?} is not a column of {origin}; its header has {}",
                            header.join(", ")
                        )))
                    }
                    _ => {
                        return Err(bad(format!(
                            "{name:?} names {} columns of {origin} ({hits:?}); give 0-based indices",
                            hits.len()
                        )))
                    }
                }
            }
        };
        if picked.contains(&j) {
            return Err(bad(format!("column {j} of {origin} is given twice (as {c} and before)")));
        }
        picked.push(j);
    }
    if picked.len() == width {
        return Err(bad(format!(
            "all {width} column(s) of {origin} are inputs; at least one column must remain as an output"
        )));
    }
    Ok(picked)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn names(v: &[&str]) -> Vec<String> {
        v.iter().map(|s| s.to_string()).collect()
    }

    #[test]
    fn indices_and_names_resolve_and_every_bad_case_names_the_key() {
        let header = names(&["y0", "u", "y1", "v"]);
        let cols = [ColumnSpec::Name("v".into()), ColumnSpec::Index(1)];
        assert_eq!(resolve_columns(&cols, 4, Some(&header), "d.csv").unwrap(), vec![3, 1]);
        let err = |cols: &[ColumnSpec], header: Option<&[String]>| {
            resolve_columns(cols, 4, header, "d.csv").unwrap_err().to_string()
        };
        for (msg, needle) in [
            (err(&[ColumnSpec::Index(4)], None), "column 4 is out of range: d.csv has 4 column(s)"),
            (err(&[ColumnSpec::Name("u".into())], None), "d.csv has no header line"),
            (err(&[ColumnSpec::Name("w".into())], Some(&header)), "\"w\" is not a column of d.csv"),
            (
                err(&[ColumnSpec::Index(1), ColumnSpec::Name("u".into())], Some(&header)),
                "column 1 of d.csv is given twice",
            ),
            (err(&(0..4).map(ColumnSpec::Index).collect::<Vec<_>>(), None), "all 4 column(s) of d.csv are inputs"),
        ] {
            assert!(msg.starts_with("data.input_columns: ") && msg.contains(needle), "{msg}");
        }
        let twice = names(&["u", "u", "y"]);
        let msg = resolve_columns(&[ColumnSpec::Name("u".into())], 3, Some(&twice), "d.csv").unwrap_err().to_string();
        assert!(msg.contains("names 2 columns"), "{msg}");
    }
}
