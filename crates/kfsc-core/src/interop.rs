//! Conversions between `nalgebra::DMatrix<f64>` and `faer::Mat<f64>`, for code written
//! against nalgebra (feature `nalgebra`).

use faer::{Mat, MatRef};
use nalgebra::DMatrix;

/// Copies a nalgebra matrix into a faer matrix.
pub fn from_nalgebra(m: &DMatrix<f64>) -> Mat<f64> {
    Mat::from_fn(m.nrows(), m.ncols(), |i, j| m[(i, j)])
}

/// Copies a faer matrix view into a nalgebra matrix.
pub fn to_nalgebra(m: MatRef<'_, f64>) -> DMatrix<f64> {
    DMatrix::from_fn(m.nrows(), m.ncols(), |i, j| m[(i, j)])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_is_exact() {
        let n = DMatrix::from_fn(3, 2, |i, j| (i * 2 + j) as f64 * 0.5);
        let f = from_nalgebra(&n);
        assert_eq!(f[(2, 1)], 2.5);
        assert_eq!(to_nalgebra(f.as_ref()), n);
    }
}
