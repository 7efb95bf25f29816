//! The CSV data reader: comma-separated numbers, one row per time step, one optional header
//! row. One pass over the text into one flat buffer (no allocation per line or per field),
//! then one copy into the column-major matrix.
//!
//! The format, and every error, is that of the line-by-line reader it replaces (kept by the
//! CLI's tests): lines end in `\n` or `\r\n`; blank lines are skipped; each line and each
//! field is trimmed of white space; a field is a number as Rust's `f64` parser reads it
//! (`1`, `-2.5e-3`, `.5`, `inf`, `NaN`); the first non-blank line is a header when one of its
//! fields is not a number, and then sets the width. Every error names the file, the line
//! (counting blank ones) and the column.
//!
//! [`Missing`] says whether an empty cell or a NaN is a missing sample (read as NaN) or an
//! error; every reader in this file forbids them except through [`Missing::Allowed`].

use faer::Mat;

use crate::error::{CliError, CliResult};

/// Whether a CSV may have missing samples.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Missing {
    /// Every cell must be a finite number.
    Forbidden,
    /// An empty cell, or one that reads as NaN, is a missing sample (NaN in the matrix);
    /// infinite values are still errors.
    Allowed,
}

/// What one field is.
enum Cell {
    Value(f64),
    NotANumber,
    NotFinite(f64),
}

fn cell(field: &str, missing: Missing) -> Cell {
    if field.is_empty() {
        return match missing {
            Missing::Allowed => Cell::Value(f64::NAN),
            Missing::Forbidden => Cell::NotANumber,
        };
    }
    // fast-float2 reads the common forms several times faster than std; whatever it
    // refuses goes to std's parser, so the accepted forms are at least std's.
    let parsed = fast_float2::parse::<f64, _>(field).or_else(|_| field.parse::<f64>());
    match parsed {
        Ok(v) if v.is_finite() => Cell::Value(v),
        Ok(v) if v.is_nan() && missing == Missing::Allowed => Cell::Value(v),
        Ok(v) => Cell::NotFinite(v),
        Err(_) => Cell::NotANumber,
    }
}

/// `(before, Some(after))` the first `byte` (an ASCII byte, so both are `str`s), or
/// `(s, None)` without one. A plain loop: lines and fields are short, where `memchr`'s
/// setup dominates.
fn split_once_byte(s: &str, byte: u8) -> (&str, Option<&str>) {
    match s.as_bytes().iter().position(|&b| b == byte) {
        Some(k) => (&s[..k], Some(&s[k + 1..])),
        None => (s, None),
    }
}

/// `str::trim` (Unicode white space), with the ASCII case first.
fn trim(s: &str) -> &str {
    let t = s.trim_ascii();
    match (t.as_bytes().first(), t.as_bytes().last()) {
        (Some(&a), Some(&b)) if a >= 0x80 || b >= 0x80 => t.trim(),
        _ => t,
    }
}

/// Parses CSV data `text` (from `origin`, named in errors) into a `T x m` matrix.
pub fn parse_csv(text: &str, origin: &str, missing: Missing) -> CliResult<Mat<f64>> {
    // A line of a trajectory written by `kfsc simulate` is about 20 bytes per value.
    let mut values: Vec<f64> = Vec::with_capacity(text.len() / 16 + 1);
    let mut width: Option<usize> = None;
    let mut rows = 0usize;
    let mut header_seen = false;
    // Empty lines since the last data row: (first line index, count); see below.
    let mut empty_since_data: Option<(usize, usize)> = None;
    let mut rest = text;
    let mut i = 0usize;
    while !rest.is_empty() {
        // Lines as `str::lines` splits them (a `\r` before the `\n` goes with the trim).
        let (line, next) = split_once_byte(rest, b'\n');
        (rest, i) = (next.unwrap_or(""), i + 1);
        let i = i - 1;
        let line = trim(line);
        if line.is_empty() {
            // With missing values allowed, an empty line between data rows of a one-column
            // file is a missing sample (trailing empty lines are ignored, so it is counted
            // and written when the next data row comes).
            if missing == Missing::Allowed && rows > 0 {
                empty_since_data.get_or_insert((i, 0)).1 += 1;
            }
            continue;
        }
        if let Some((first, count)) = empty_since_data.take() {
            if width != Some(1) {
                return Err(CliError::input(format!(
                    "{origin}: line {} is empty; with several columns a missing row is written as empty cells (\",,\")",
                    first + 1
                )));
            }
            values.extend(std::iter::repeat_n(f64::NAN, count));
            rows += count;
        }
        let start = values.len();
        let mut fields = 0usize;
        // As the line-by-line reader: the first field that is not a number decides (a
        // header, or the error), over any non-finite value; then the first non-finite one.
        let mut not_a_number: Option<(usize, &str)> = None;
        let mut not_finite: Option<(usize, f64)> = None;
        let mut cells = line;
        loop {
            let (field, next) = split_once_byte(cells, b',');
            let j = fields;
            fields += 1;
            let field = trim(field);
            match cell(field, missing) {
                Cell::Value(v) => values.push(v),
                Cell::NotANumber => {
                    not_a_number.get_or_insert((j, field));
                }
                Cell::NotFinite(v) => {
                    not_finite.get_or_insert((j, v));
                }
            }
            match next {
                Some(next) => cells = next,
                None => break,
            }
        }
        if let Some((j, field)) = not_a_number {
            if rows == 0 && !header_seen {
                // A header is allowed as the first non-empty line only.
                values.truncate(start);
                width = Some(fields);
                header_seen = true;
                continue;
            }
            return Err(CliError::input(format!(
                "{origin}: line {}, column {}: {field:?} is not a number (expected comma-separated numbers, one row per time step)",
                i + 1,
                j + 1
            )));
        }
        if let Some((j, v)) = not_finite {
            return Err(CliError::input(format!(
                "{origin}: line {}, column {}: {v} is not finite; data must be finite numbers",
                i + 1,
                j + 1
            )));
        }
        let w = *width.get_or_insert(fields);
        if fields != w {
            return Err(CliError::input(format!(
                "{origin}: line {} has {fields} columns, expected {w} like the first row",
                i + 1
            )));
        }
        rows += 1;
    }
    if rows == 0 {
        return Err(CliError::input(format!("{origin}: no data rows")));
    }
    let w = width.unwrap_or(0);
    Ok(Mat::from_fn(rows, w, |i, j| values[i * w + j]))
}

/// The names of the header line of CSV `text`, if it has one: the first non-blank line,
/// when one of its fields is not a number (the rule of [`parse_csv`]), its fields trimmed.
pub fn header_names(text: &str) -> Option<Vec<String>> {
    let line = text.lines().map(trim).find(|l| !l.is_empty())?;
    let fields: Vec<&str> = line.split(',').map(trim).collect();
    let is_header = fields.iter().any(|f| matches!(cell(f, Missing::Forbidden), Cell::NotANumber));
    is_header.then(|| fields.iter().map(|f| f.to_string()).collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> CliResult<Mat<f64>> {
        parse_csv(text, "y.csv", Missing::Forbidden)
    }

    fn message(text: &str) -> String {
        parse(text).err().map(|e| e.to_string()).unwrap_or_default()
    }

    #[test]
    fn reads_rows_headers_blank_lines_and_crlf() {
        let m = parse("a, b\r\n\r\n1, 2\r\n 3.5 ,-4e-1\n\n").unwrap();
        assert_eq!((m.nrows(), m.ncols()), (2, 2));
        assert_eq!([m[(0, 0)], m[(0, 1)], m[(1, 0)], m[(1, 1)]], [1.0, 2.0, 3.5, -0.4]);
        let one = parse("7\n8\n9").unwrap();
        assert_eq!((one.nrows(), one.ncols(), one[(2, 0)]), (3, 1, 9.0));
    }

    #[test]
    fn the_header_names_are_those_of_a_first_line_with_text() {
        assert_eq!(header_names("\n y , u\r\n1,2\n"), Some(vec!["y".to_string(), "u".to_string()]));
        assert_eq!(header_names("1,2\n3,4\n"), None);
        assert_eq!(header_names("inf,2\n"), None);
        assert_eq!(header_names(""), None);
    }

    #[test]
    fn round_trips_the_shortest_form_of_every_value() {
        let values: [f64; 7] = [0.1, -1.0 / 3.0, 1e-300, 5e-324, 1.7976931348623157e308, 123456789.0, -0.0];
        let text: String = values.iter().map(|v| format!("{v}\n")).collect();
        let m = parse(&text).unwrap();
        for (i, v) in values.iter().enumerate() {
            assert_eq!(m[(i, 0)].to_bits(), v.to_bits());
        }
    }

    #[test]
    fn errors_name_the_line_and_column() {
        assert_eq!(
            message("1.0\nabc\n"),
            "y.csv: line 2, column 1: \"abc\" is not a number (expected comma-separated numbers, one row per time step)"
        );
        assert_eq!(message("y\n1.0\nnan\n"), "y.csv: line 3, column 1: NaN is not finite; data must be finite numbers");
        assert_eq!(message("1,2\n3\n"), "y.csv: line 2 has 1 columns, expected 2 like the first row");
        assert_eq!(message("t,y\n1,2,3\n"), "y.csv: line 2 has 3 columns, expected 2 like the first row");
        assert_eq!(message("h\nh2\n"), format!("y.csv: line 2, column 1: {:?} is not a number (expected comma-separated numbers, one row per time step)", "h2"));
        assert_eq!(message("\n  \n"), "y.csv: no data rows");
        assert_eq!(message("only,a,header\n"), "y.csv: no data rows");
        // An empty cell is not a number; a non-finite value before it does not hide that.
        assert!(message("1,2\n3,\n").contains("line 2, column 2: \"\" is not a number"));
        assert!(message("1,2\ninf,x\n").contains("line 2, column 2: \"x\" is not a number"));
        assert!(message("1\n-inf\n").contains("line 2, column 1: -inf is not finite"));
        // A first line with a non-finite number but no text is data, not a header.
        assert!(message("inf\n1\n").contains("line 1, column 1: inf is not finite"));
    }

    #[test]
    fn missing_samples_are_nan_when_allowed() {
        let m = parse_csv("y1,y2\n1,\nNaN,2\n3,4\n", "y.csv", Missing::Allowed).unwrap();
        assert!(m[(0, 1)].is_nan() && m[(1, 0)].is_nan() && m[(2, 1)] == 4.0);
        let e = parse_csv("1\ninf\n", "y.csv", Missing::Allowed).err().unwrap().to_string();
        assert!(e.contains("line 2, column 1: inf is not finite"), "{e}");
    }

    #[test]
    fn an_empty_line_is_a_missing_sample_only_between_rows_of_one_column() {
        let m = parse_csv("y\n1\n\n\n4\n\n", "y.csv", Missing::Allowed).unwrap();
        assert_eq!(m.nrows(), 4);
        assert!(m[(0, 0)] == 1.0 && m[(1, 0)].is_nan() && m[(2, 0)].is_nan() && m[(3, 0)] == 4.0);
        // Forbidden: empty lines are skipped, as before.
        assert_eq!(parse_csv("1\n\n4\n", "y.csv", Missing::Forbidden).unwrap().nrows(), 2);
        let e = parse_csv("1,2\n\n3,4\n", "y.csv", Missing::Allowed).err().unwrap().to_string();
        assert!(e.contains("line 2 is empty"), "{e}");
    }
}
