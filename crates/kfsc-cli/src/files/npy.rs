//! numpy's `.npy` format, versions 1.0, 2.0 and 3.0 (numpy's `lib/format.py`): the magic
//! `\x93NUMPY`, two version bytes, the header length (2 bytes little-endian in 1.0, 4 in
//! 2.0 and 3.0), a header that is a Python dict literal
//! `{'descr': '<f8', 'fortran_order': False, 'shape': (T, m), }` padded with spaces to a
//! multiple of 64 bytes and ended by `\n`, then the raw values.
//!
//! Read: 1-D (`(T,)`, one output) and 2-D (`(T, m)`) arrays of float64, float32, int64,
//! int32 (either byte order) or bool, in C or Fortran order; anything else (object arrays,
//! structured dtypes, 3-D) is an error naming the file and what was found. Written: float64
//! little-endian, C order, version 1.0 (what `numpy.save` writes for such an array).
//!
//! A small reader of the format rather than a crate: the crates that read `.npy`
//! (`npyz`, `ndarray-npy`) parse the header with a general Python-literal parser built on
//! a parser generator, far more than this fixed three-key dict needs.

use std::io::Write;

use faer::{Mat, MatRef};

use crate::error::{CliError, CliResult};

/// The first bytes of every `.npy` file.
pub const MAGIC: &[u8] = b"\x93NUMPY";

/// Largest header accepted (numpy itself refuses headers over 10000 bytes when reading).
const MAX_HEADER: usize = 1 << 16;

fn bad(origin: &str, what: impl std::fmt::Display) -> CliError {
    CliError::input(format!("{origin}: invalid .npy file: {what}"))
}

/// The element types read.
#[derive(Debug, Clone, Copy)]
enum Kind {
    F8,
    F4,
    I8,
    I4,
    Bool,
}

impl Kind {
    fn size(self) -> usize {
        match self {
            Kind::F8 | Kind::I8 => 8,
            Kind::F4 | Kind::I4 => 4,
            Kind::Bool => 1,
        }
    }
}

/// `(kind, big_endian)` of a descr such as `<f8`.
fn parse_descr(descr: &str) -> Option<(Kind, bool)> {
    let bytes = descr.as_bytes();
    let (order, code) = match bytes.first()? {
        b'<' | b'>' | b'|' | b'=' => (bytes[0], &descr[1..]),
        _ => (b'=', descr),
    };
    let kind = match code {
        "f8" => Kind::F8,
        "f4" => Kind::F4,
        "i8" => Kind::I8,
        "i4" => Kind::I4,
        "b1" | "?" => Kind::Bool,
        _ => return None,
    };
    Some((kind, order == b'>'))
}

/// The value of `'key': ...` in the header dict, as text up to the next top-level comma or
/// the closing brace (a shape's tuple is kept whole).
fn header_value<'a>(header: &'a str, key: &str) -> Option<&'a str> {
    let quoted = [format!("'{key}'"), format!("\"{key}\"")];
    let at = quoted.iter().find_map(|q| header.find(q.as_str()).map(|i| i + q.len()))?;
    let rest = header[at..].trim_start().strip_prefix(':')?.trim_start();
    let end = if rest.starts_with('(') { rest.find(')')? + 1 } else { rest.find([',', '}']).unwrap_or(rest.len()) };
    Some(rest[..end].trim())
}

fn parse_shape(text: &str) -> Option<Vec<usize>> {
    let inner = text.strip_prefix('(')?.strip_suffix(')')?;
    inner.split(',').map(str::trim).filter(|s| !s.is_empty()).map(|s| s.parse::<usize>().ok()).collect()
}

/// Reads an `.npy` file's bytes (from `origin`, named in errors) into a `T x m` matrix of
/// finite numbers.
pub fn read_npy(bytes: &[u8], origin: &str) -> CliResult<Mat<f64>> {
    read_npy_checked(bytes, origin, false)
}

/// As [`read_npy`], except that NaN is a missing value (infinities stay an error).
pub fn read_npy_allow_missing(bytes: &[u8], origin: &str) -> CliResult<Mat<f64>> {
    read_npy_checked(bytes, origin, true)
}

fn read_npy_checked(bytes: &[u8], origin: &str, allow_nan: bool) -> CliResult<Mat<f64>> {
    if !bytes.starts_with(MAGIC) || bytes.len() < MAGIC.len() + 4 {
        return Err(bad(origin, "no .npy magic or a truncated preamble"));
    }
    let major = bytes[6];
    let (len, start) = match major {
        1 => (u16::from_le_bytes([bytes[8], bytes[9]]) as usize, 10),
        2 | 3 if bytes.len() >= 12 => (u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]) as usize, 12),
        _ => return Err(bad(origin, format!("format version {major}.{} is not 1, 2 or 3", bytes[7]))),
    };
    if len > MAX_HEADER || bytes.len() < start + len {
        return Err(bad(origin, format!("header of {len} bytes in a file of {}", bytes.len())));
    }
    let header = std::str::from_utf8(&bytes[start..start + len]).map_err(|_| bad(origin, "header is not text"))?;
    let field =
        |key: &str| header_value(header, key).ok_or_else(|| bad(origin, format!("header has no `{key}`: {header:?}")));
    let descr = field("descr")?;
    let descr_text = descr.trim_matches(|c| c == '\'' || c == '"');
    let (kind, big_endian) = parse_descr(descr_text).ok_or_else(|| {
        bad(origin, format!("dtype {descr} is not float64, float32, int64, int32 or bool (save the data as float64)"))
    })?;
    let fortran = match field("fortran_order")? {
        "True" => true,
        "False" => false,
        other => return Err(bad(origin, format!("fortran_order = {other}"))),
    };
    let shape_text = field("shape")?;
    let shape = parse_shape(shape_text).ok_or_else(|| bad(origin, format!("shape {shape_text}")))?;
    let (rows, cols) = match shape[..] {
        [t] => (t, 1),
        [t, m] => (t, m),
        _ => {
            return Err(CliError::input(format!(
                "{origin}: a {}-D array of shape {shape_text}; expected a (T, m) array, one row per time step, or a 1-D array of T samples",
                shape.len()
            )))
        }
    };
    let data = &bytes[start + len..];
    let count = rows.checked_mul(cols).filter(|c| c.checked_mul(kind.size()).is_some());
    let count = count.ok_or_else(|| bad(origin, format!("shape {shape_text} is too large")))?;
    if data.len() != count * kind.size() {
        return Err(bad(
            origin,
            format!(
                "shape {shape_text} of {} needs {} data bytes, the file has {}",
                descr,
                count * kind.size(),
                data.len()
            ),
        ));
    }
    if count == 0 {
        return Err(CliError::input(format!("{origin}: no data rows")));
    }
    let value = |k: usize| -> f64 {
        let b = &data[k * kind.size()..(k + 1) * kind.size()];
        macro_rules! num {
            ($t:ty, $n:expr) => {{
                let a: [u8; $n] = b.try_into().unwrap_or([0; $n]);
                (if big_endian { <$t>::from_be_bytes(a) } else { <$t>::from_le_bytes(a) }) as f64
            }};
        }
        match kind {
            Kind::F8 => num!(f64, 8),
            Kind::F4 => num!(f32, 4),
            Kind::I8 => num!(i64, 8),
            Kind::I4 => num!(i32, 4),
            Kind::Bool => f64::from(u8::from(b[0] != 0)),
        }
    };
    let m = if fortran {
        Mat::from_fn(rows, cols, |i, j| value(j * rows + i))
    } else {
        Mat::from_fn(rows, cols, |i, j| value(i * cols + j))
    };
    // The first non-finite value in reading order (row by row), as the CSV reader names it.
    for i in 0..rows {
        for j in 0..cols {
            let v = m[(i, j)];
            if v.is_infinite() || (v.is_nan() && !allow_nan) {
                return Err(CliError::input(format!(
                    "{origin}: row {}, column {}: {v} is not finite; data must be finite numbers",
                    i + 1,
                    j + 1
                )));
            }
        }
    }
    Ok(m)
}

/// Writes `m` as an `.npy` array of shape `(rows, cols)`, float64 little-endian, C order.
pub fn write_npy(w: &mut dyn Write, m: MatRef<'_, f64>) -> std::io::Result<()> {
    let dict = format!("{{'descr': '<f8', 'fortran_order': False, 'shape': ({}, {}), }}", m.nrows(), m.ncols());
    // Magic, version and length are 10 bytes; the header is padded so that the data start
    // at a multiple of 64 bytes, and ends with a newline.
    let total = (10 + dict.len() + 1).div_ceil(64) * 64;
    let mut header = dict;
    header.extend(std::iter::repeat_n(' ', total - 10 - header.len() - 1));
    header.push('\n');
    w.write_all(MAGIC)?;
    w.write_all(&[1, 0])?;
    w.write_all(&u16::try_from(header.len()).unwrap_or(u16::MAX).to_le_bytes())?;
    w.write_all(header.as_bytes())?;
    let mut row = Vec::with_capacity(8 * m.ncols());
    for i in 0..m.nrows() {
        row.clear();
        for j in 0..m.ncols() {
            row.extend_from_slice(&m[(i, j)].to_le_bytes());
        }
        w.write_all(&row)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn npy(descr: &str, fortran: bool, shape: &str, data: &[u8], version: u8) -> Vec<u8> {
        let dict = format!(
            "{{'descr': '{descr}', 'fortran_order': {}, 'shape': {shape}, }}\n",
            if fortran { "True" } else { "False" }
        );
        let mut out = MAGIC.to_vec();
        out.extend_from_slice(&[version, 0]);
        if version == 1 {
            out.extend_from_slice(&(dict.len() as u16).to_le_bytes());
        } else {
            out.extend_from_slice(&(dict.len() as u32).to_le_bytes());
        }
        out.extend_from_slice(dict.as_bytes());
        out.extend_from_slice(data);
        out
    }

    fn f8(values: &[f64]) -> Vec<u8> {
        values.iter().flat_map(|v| v.to_le_bytes()).collect()
    }

    #[test]
    fn writes_what_it_reads_bit_for_bit() {
        let m = Mat::from_fn(5, 2, |i, j| (i as f64 + 0.1) * if j == 0 { 1.0 } else { -1.0 / 3.0 });
        let mut bytes = Vec::new();
        write_npy(&mut bytes, m.as_ref()).unwrap();
        let header_end = bytes.iter().position(|&b| b == b'\n').unwrap() + 1;
        assert_eq!(header_end % 64, 0);
        let back = read_npy(&bytes, "m.npy").unwrap();
        assert_eq!((back.nrows(), back.ncols()), (5, 2));
        for i in 0..5 {
            for j in 0..2 {
                assert_eq!(back[(i, j)].to_bits(), m[(i, j)].to_bits());
            }
        }
    }

    #[test]
    fn reads_orders_versions_and_dtypes() {
        // [[1, 2, 3], [4, 5, 6]] in C order and in Fortran order.
        let c = read_npy(&npy("<f8", false, "(2, 3)", &f8(&[1.0, 2.0, 3.0, 4.0, 5.0, 6.0]), 1), "a").unwrap();
        let f = read_npy(&npy("<f8", true, "(2, 3)", &f8(&[1.0, 4.0, 2.0, 5.0, 3.0, 6.0]), 2), "a").unwrap();
        assert_eq!(c, f);
        assert_eq!((c[(1, 0)], c[(0, 2)]), (4.0, 3.0));
        let one = read_npy(&npy("<f8", false, "(3,)", &f8(&[7.0, 8.0, 9.0]), 3), "a").unwrap();
        assert_eq!((one.nrows(), one.ncols(), one[(2, 0)]), (3, 1, 9.0));
        let be: Vec<u8> = [1.5f64, -2.0].iter().flat_map(|v| v.to_be_bytes()).collect();
        assert_eq!(read_npy(&npy(">f8", false, "(2,)", &be, 1), "a").unwrap()[(1, 0)], -2.0);
        let f4: Vec<u8> = [0.5f32, 0.25].iter().flat_map(|v| v.to_le_bytes()).collect();
        assert_eq!(read_npy(&npy("<f4", false, "(2, 1)", &f4, 1), "a").unwrap()[(1, 0)], 0.25);
        let i8: Vec<u8> = [3i64, -4].iter().flat_map(|v| v.to_le_bytes()).collect();
        assert_eq!(read_npy(&npy("<i8", false, "(2,)", &i8, 1), "a").unwrap()[(1, 0)], -4.0);
        assert_eq!(read_npy(&npy("|b1", false, "(2,)", &[1, 0], 1), "a").unwrap()[(0, 0)], 1.0);
    }

    #[test]
    fn bad_files_are_errors_naming_the_problem() {
        let err = |bytes: &[u8]| read_npy(bytes, "y.npy").err().map(|e| e.to_string()).unwrap_or_default();
        assert!(err(b"\x93NUMP").contains("truncated"));
        assert!(err(&npy("<f8", false, "(3,)", &f8(&[1.0, 2.0]), 1)).contains("needs 24 data bytes, the file has 16"));
        assert!(err(&npy("<c16", false, "(1,)", &[0; 16], 1)).contains("dtype '<c16' is not float64"));
        assert!(err(&npy("|O", false, "(1,)", &[0; 8], 1)).contains("is not float64"));
        assert!(err(&npy("<f8", false, "(1, 1, 1)", &f8(&[1.0]), 1)).contains("a 3-D array of shape (1, 1, 1)"));
        assert!(err(&npy("<f8", false, "(0, 1)", &[], 1)).contains("no data rows"));
        assert!(
            err(&npy("<f8", false, "(2,)", &f8(&[1.0, f64::NAN]), 1)).contains("row 2, column 1: NaN is not finite")
        );
        assert!(err(&npy("<f8", false, "(18446744073709551615, 2)", &[], 1)).contains("too large"));
        let mut v9 = npy("<f8", false, "(1,)", &f8(&[1.0]), 1);
        v9[6] = 9;
        assert!(err(&v9).contains("version 9.0"));
        let mut huge = MAGIC.to_vec();
        huge.extend_from_slice(&[2, 0, 255, 255, 255, 255]);
        assert!(err(&huge).contains("header of"));
    }
}
