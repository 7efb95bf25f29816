//! Small dense helpers shared by the algorithms: validation of user matrices, spectral
//! radius, symmetric square roots, observability matrices and conversions between
//! row-major nested vectors (the file format) and `faer::Mat`.

use faer::{Mat, MatRef, Side};

use crate::error::{Error, Result};

/// A complex number, as faer returns eigenvalues.
pub type C64 = faer::c64;

/// Builds a matrix from row-major nested rows; every row must have the same length.
///
/// `name` is used in the error when the rows are ragged or a value is not finite.
pub fn mat_from_rows(name: &str, rows: &[Vec<f64>]) -> Result<Mat<f64>> {
    let nrows = rows.len();
    let ncols = rows.first().map_or(0, Vec::len);
    if let Some((i, r)) = rows.iter().enumerate().find(|(_, r)| r.len() != ncols) {
        return Err(Error::Shape {
            name: name.to_string(),
            expected: format!("every row of length {ncols} (row 0's length)"),
            got: format!("row {i} of length {}", r.len()),
        });
    }
    let m = Mat::from_fn(nrows, ncols, |i, j| rows[i][j]);
    check_finite(name, m.as_ref())?;
    Ok(m)
}

/// The matrix as row-major nested rows.
pub fn mat_to_rows(m: MatRef<'_, f64>) -> Vec<Vec<f64>> {
    (0..m.nrows()).map(|i| (0..m.ncols()).map(|j| m[(i, j)]).collect()).collect()
}

/// Errors with [`Error::NonFinite`] at the first NaN or infinity.
pub fn check_finite(name: &str, m: MatRef<'_, f64>) -> Result<()> {
    for j in 0..m.ncols() {
        for i in 0..m.nrows() {
            let v = m[(i, j)];
            if !v.is_finite() {
                return Err(Error::NonFinite {
                    name: name.to_string(),
                    value: v.to_string(),
                    location: format!("row {i}, column {j}"),
                });
            }
        }
    }
    Ok(())
}

/// Errors with [`Error::Shape`] unless `m` is `rows x cols`; `what` names the dimensions
/// in words (for example `"n x n"`).
pub fn check_shape(name: &str, m: MatRef<'_, f64>, rows: usize, cols: usize, what: &str) -> Result<()> {
    if m.nrows() != rows || m.ncols() != cols {
        return Err(Error::Shape {
            name: name.to_string(),
            expected: format!("{rows} x {cols} ({what})"),
            got: format!("{} x {}", m.nrows(), m.ncols()),
        });
    }
    Ok(())
}

/// Errors with [`Error::NotSymmetric`] when `|m_ij - m_ji|` exceeds a relative tolerance
/// of `1e-9 * max(1, max |m|)`.
pub fn check_symmetric(name: &str, m: MatRef<'_, f64>) -> Result<()> {
    let scale = m.norm_max().max(1.0);
    let mut worst = (0, 0, 0.0);
    for j in 0..m.ncols() {
        for i in 0..j {
            let d = (m[(i, j)] - m[(j, i)]).abs();
            if d > worst.2 {
                worst = (i, j, d);
            }
        }
    }
    if worst.2 > 1e-9 * scale {
        return Err(Error::NotSymmetric { name: name.to_string(), i: worst.0, j: worst.1, difference: worst.2 });
    }
    Ok(())
}

/// `(M + M') / 2`.
pub fn symmetrize(m: MatRef<'_, f64>) -> Mat<f64> {
    Mat::from_fn(m.nrows(), m.ncols(), |i, j| 0.5 * (m[(i, j)] + m[(j, i)]))
}

/// Eigenvalues of a symmetric matrix, ascending.
pub fn symmetric_eigenvalues(m: MatRef<'_, f64>) -> Result<Vec<f64>> {
    let mut ev = m
        .self_adjoint_eigenvalues(Side::Lower)
        .map_err(|_| Error::Decomposition { what: "symmetric eigendecomposition".into() })?;
    ev.sort_by(f64::total_cmp);
    Ok(ev)
}

/// `a' b` with eight partial sums, so that the compiler can keep them in vector registers (a
/// single running sum fixes the order of the additions and cannot be vectorised).
pub(crate) fn dot(a: &[f64], b: &[f64]) -> f64 {
    let mut acc = [0.0; 8];
    let (ca, cb) = (a.chunks_exact(8), b.chunks_exact(8));
    let tail: f64 = ca.remainder().iter().zip(cb.remainder()).map(|(u, v)| u * v).sum();
    for (u, v) in ca.zip(cb) {
        for l in 0..8 {
            acc[l] += u[l] * v[l];
        }
    }
    acc.iter().sum::<f64>() + tail
}

/// `log det M` of a symmetric positive definite `M`, from its Cholesky factor
/// (`2 sum_i log L_ii`): accurate however its variables are scaled (Cholesky's error is
/// relative to `sqrt(M_ii M_jj)` entry by entry), where a sum of logarithms of eigenvalues is
/// not (a covariance of outputs in units 1e10 apart has eigenvalues 1e20 apart, and the small
/// one is lost to `1e20 eps`). `None` when Cholesky fails (a singular or indefinite `M`).
pub fn log_det_cholesky(m: MatRef<'_, f64>) -> Option<f64> {
    let llt = symmetrize(m).llt(Side::Lower).ok()?;
    let l = llt.L();
    Some((0..l.nrows()).map(|i| 2.0 * l[(i, i)].ln()).sum())
}

/// [`log_det_cholesky`], falling back to the sum of the logarithms of the eigenvalues when
/// Cholesky fails, so that it is `-inf` or NaN there as before, not an error.
pub fn log_det_spd(m: MatRef<'_, f64>) -> Result<f64> {
    match log_det_cholesky(m) {
        Some(v) => Ok(v),
        None => Ok(symmetric_eigenvalues(m)?.iter().map(|v| v.ln()).sum()),
    }
}

/// Errors unless the symmetric matrix `m` is positive definite: a positive diagonal, and the
/// smallest eigenvalue of the equilibrated `D^{-1/2} m D^{-1/2}` (`D` its diagonal, a
/// correlation matrix) above `1e-14` of its largest, so that a covariance of quantities in
/// very different units is not mistaken for a singular one. The error reports the smallest
/// eigenvalue of `m` itself.
pub fn check_positive_definite(name: &str, m: MatRef<'_, f64>) -> Result<()> {
    check_symmetric(name, m)?;
    // NaN fails the comparison too, so it is reported rather than accepted.
    let definite = correlation_rcond(m)? > 1e-14;
    if !definite {
        let min_eigenvalue = symmetric_eigenvalues(m)?.first().copied().unwrap_or(0.0);
        return Err(Error::NotPositiveDefinite { name: name.to_string(), min_eigenvalue });
    }
    Ok(())
}

/// The reciprocal condition number `lambda_min / lambda_max` of the correlation matrix
/// `diag(M)^{-1/2} M diag(M)^{-1/2}` of the symmetric `M`: a conditioning free of the
/// scales of `M`'s variables. 0 when a diagonal entry is not positive and finite, for an
/// eigenvalue rounded below zero, and for an empty `M`.
pub fn correlation_rcond(m: MatRef<'_, f64>) -> Result<f64> {
    let n = m.nrows();
    if (0..n).any(|i| !(m[(i, i)].is_finite() && m[(i, i)] > 0.0)) {
        return Ok(0.0);
    }
    let d: Vec<f64> = (0..n).map(|i| 1.0 / m[(i, i)].sqrt()).collect();
    let ev = symmetric_eigenvalues(scale_rows_cols(m, &d, &d).as_ref())?;
    let (min, max) = (ev.first().copied().unwrap_or(0.0), ev.last().copied().unwrap_or(0.0));
    Ok(if max > 0.0 { (min / max).max(0.0) } else { 0.0 })
}

/// `2^{-e}`, `e` the rounded `log2` of `sqrt(mean_square)`: the power of two that brings a
/// variable of that mean square nearest to unit root mean square (`None` unless the mean
/// square is positive and finite). Exact to apply in floating point.
pub(crate) fn unit_scale(mean_square: f64) -> Option<f64> {
    // |e| <= 1023 / 2 + 1 for any positive finite mean square, so 2^{-e} is a normal number.
    (mean_square.is_finite() && mean_square > 0.0).then(|| power_of_two(-(0.5 * mean_square.log2()).round() as i32))
}

/// Power-of-two scales that equilibrate the channels of a covariance of stacked vectors
/// `[z_1; ...; z_b]` (`b` blocks of `channels` entries each, `M` square of side
/// `b * channels`): `d_i = 2^{-e_c}` for entry `i` of channel `c`, `e_c` the rounded
/// `log2` of the channel's standard deviation (its diagonal entries averaged over the
/// blocks), so that `diag(d) M diag(d)` has diagonal entries in `[1/2, 2]` whatever the
/// channels' units.
///
/// Powers of two scale exactly in floating point: where every channel has the same
/// exponent (always with one channel) the scaled matrix is `2^{-2e} M` to the last bit, and
/// whatever is computed from it is the unscaled computation's result, scaled. Errors with
/// [`Error::SingularCovariance`] naming `what` when a channel has no variance (zero or
/// constant data) or a non-finite one.
pub fn channel_scales(m: MatRef<'_, f64>, channels: usize, what: &str) -> Result<Vec<f64>> {
    let side = m.nrows();
    if channels == 0 || side % channels != 0 {
        return Err(Error::invalid("channels", channels, format!("a divisor of the covariance's side {side}")));
    }
    let blocks = side / channels;
    let scales = (0..channels)
        .map(|c| {
            let variance = (0..blocks).map(|b| m[(b * channels + c, b * channels + c)]).sum::<f64>() / blocks as f64;
            unit_scale(variance).ok_or_else(|| Error::SingularCovariance {
                what: format!("{what} (entry {c} of each time step has no variance)"),
                rcond: 0.0,
            })
        })
        .collect::<Result<Vec<f64>>>()?;
    Ok((0..side).map(|i| scales[i % channels]).collect())
}

/// `2^e` exactly, for `|e| <= 1022`.
fn power_of_two(e: i32) -> f64 {
    let e = e.clamp(-1022, 1023);
    f64::from_bits(((e + 1023) as u64) << 52)
}

/// `diag(r) M diag(c)`.
pub fn scale_rows_cols(m: MatRef<'_, f64>, r: &[f64], c: &[f64]) -> Mat<f64> {
    Mat::from_fn(m.nrows(), m.ncols(), |i, j| r[i] * m[(i, j)] * c[j])
}

/// `f(M) = V f(D) V'` for a symmetric positive definite `M`; used for `M^{1/2}` and `M^{-1/2}`.
/// Errors with [`Error::SingularCovariance`] when `M` is numerically singular.
pub fn symmetric_function(m: MatRef<'_, f64>, what: &str, f: impl Fn(f64) -> f64) -> Result<Mat<f64>> {
    let evd = m
        .self_adjoint_eigen(Side::Lower)
        .map_err(|_| Error::Decomposition { what: "symmetric eigendecomposition".into() })?;
    let n = m.nrows();
    let s = evd.S().column_vector();
    let u = evd.U();
    let max = (0..n).map(|i| s[i]).fold(0.0, f64::max);
    let min = (0..n).map(|i| s[i]).fold(f64::INFINITY, f64::min);
    let well_conditioned = min > 1e-13 * max;
    if n > 0 && !well_conditioned {
        return Err(Error::SingularCovariance {
            what: what.to_string(),
            // An eigenvalue rounded below zero is a singular matrix, not a negative ratio.
            rcond: if max > 0.0 { (min / max).max(0.0) } else { 0.0 },
        });
    }
    let mut scaled = u.to_owned();
    for j in 0..n {
        let fj = f(s[j]);
        for i in 0..n {
            scaled[(i, j)] *= fj;
        }
    }
    Ok(&scaled * u.transpose())
}

/// Eigenvalues of a general square matrix.
pub fn eigenvalues(m: MatRef<'_, f64>) -> Result<Vec<C64>> {
    if m.nrows() == 0 {
        return Ok(Vec::new());
    }
    m.eigenvalues().map_err(|_| Error::Decomposition { what: "eigenvalue decomposition".into() })
}

/// Spectral radius `rho(M)`, the largest eigenvalue modulus (0 for an empty matrix).
pub fn spectral_radius(m: MatRef<'_, f64>) -> Result<f64> {
    Ok(eigenvalues(m)?.iter().map(|z| z.norm()).fold(0.0, f64::max))
}

/// Extended observability matrix `O_f = [C; C A; ...; C A^{f-1}]` (`mf x n`).
pub fn observability_matrix(a: MatRef<'_, f64>, c: MatRef<'_, f64>, f: usize) -> Mat<f64> {
    let (m, n) = (c.nrows(), c.ncols());
    let mut o = Mat::zeros(m * f, n);
    let mut block = c.to_owned();
    for i in 0..f {
        o.as_mut().submatrix_mut(i * m, 0, m, n).copy_from(&block);
        block = &block * a;
    }
    o
}

/// Numerical rank from singular values with tolerance `max(r, c) * eps * s_max`.
pub fn rank(m: MatRef<'_, f64>) -> Result<usize> {
    if m.nrows() == 0 || m.ncols() == 0 {
        return Ok(0);
    }
    let s = m.singular_values().map_err(|_| Error::Decomposition { what: "singular value decomposition".into() })?;
    let smax = s.iter().copied().fold(0.0, f64::max);
    let tol = (m.nrows().max(m.ncols()) as f64) * f64::EPSILON * smax;
    Ok(s.iter().filter(|&&v| v > tol).count())
}

/// Whether `(A, C)` is observable (rank of `O_n` equals `n`).
pub fn is_observable(a: MatRef<'_, f64>, c: MatRef<'_, f64>) -> Result<bool> {
    let n = a.nrows();
    Ok(rank(observability_matrix(a, c, n.max(1)).as_ref())? == n)
}

/// Moore-Penrose pseudo-inverse through the SVD.
pub fn pseudo_inverse(m: MatRef<'_, f64>) -> Result<Mat<f64>> {
    let svd = m.thin_svd().map_err(|_| Error::Decomposition { what: "singular value decomposition".into() })?;
    Ok(svd.pseudoinverse())
}

/// Solves `X M = B` for `X` with `M` square, by LU with partial pivoting.
pub fn solve_right(b: MatRef<'_, f64>, m: MatRef<'_, f64>) -> Mat<f64> {
    use faer::linalg::solvers::Solve;
    m.transpose().partial_piv_lu().solve(b.transpose()).transpose().to_owned()
}

/// Solves `M X = B` for `X` with `M` square, by LU with partial pivoting.
pub fn solve_left(m: MatRef<'_, f64>, b: MatRef<'_, f64>) -> Mat<f64> {
    use faer::linalg::solvers::Solve;
    m.partial_piv_lu().solve(b)
}

/// Frobenius norm.
pub fn frobenius(m: MatRef<'_, f64>) -> f64 {
    m.norm_l2()
}

/// Spectral norm `||M||_2` (largest singular value).
pub fn spectral_norm(m: MatRef<'_, f64>) -> Result<f64> {
    if m.nrows() == 0 || m.ncols() == 0 {
        return Ok(0.0);
    }
    let s = m.singular_values().map_err(|_| Error::Decomposition { what: "singular value decomposition".into() })?;
    Ok(s.iter().copied().fold(0.0, f64::max))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A covariance of quantities 1e8 apart in their units is positive definite (its
    /// eigenvalues span 1e16, which the unequilibrated test refused); a singular one in the
    /// same units is not, nor one with a zero variance.
    #[test]
    fn positive_definiteness_does_not_depend_on_units() {
        let correlation = Mat::from_fn(3, 3, |i, j| if i == j { 1.0 } else { 0.3 });
        let units = [1e4, 1.0, 1e-4];
        let covariance = scale_rows_cols(correlation.as_ref(), &units, &units);
        check_positive_definite("R", covariance.as_ref()).unwrap();
        let ev = symmetric_eigenvalues(covariance.as_ref()).unwrap();
        assert!(ev[0] < 1e-14 * ev[2], "eigenvalues {ev:?}");
        let singular = Mat::from_fn(3, 3, |i, j| if i == j || i + j == 1 { 1.0 } else { 0.0 });
        let singular = scale_rows_cols(singular.as_ref(), &units, &units);
        assert!(matches!(check_positive_definite("R", singular.as_ref()), Err(Error::NotPositiveDefinite { .. })));
        let mut zero = covariance.clone();
        for i in 0..3 {
            zero[(1, i)] = 0.0;
            zero[(i, 1)] = 0.0;
        }
        assert!(matches!(check_positive_definite("R", zero.as_ref()), Err(Error::NotPositiveDefinite { .. })));
    }

    /// log det by Cholesky is unit-invariant where the eigenvalue sum is not.
    #[test]
    fn log_det_holds_at_outputs_in_units_far_apart() {
        let r = Mat::from_fn(2, 2, |i, j| [[1.7607, 0.68462], [0.68462, 2.03896]][i][j]);
        let base = log_det_spd(r.as_ref()).unwrap();
        let direct = r[(0, 0)] * r[(1, 1)] - r[(0, 1)] * r[(1, 0)];
        assert!((base - direct.ln()).abs() < 1e-14);
        for s in [1e4, 1e10, 1e-10] {
            let d = [1.0, s];
            let scaled = Mat::from_fn(2, 2, |i, j| d[i] * r[(i, j)] * d[j]);
            let want = base + 2.0 * f64::ln(s);
            let got = log_det_spd(scaled.as_ref()).unwrap();
            assert!((got - want).abs() < 1e-12 * want.abs().max(1.0), "units {s:e}: {got} vs {want}");
        }
    }

    /// The channel scales are powers of two, one per channel over the blocks.
    #[test]
    fn channel_scales_are_powers_of_two_per_channel() {
        // Two channels, two blocks: variances 1e6 and 1e-6 (each block alike).
        let m = Mat::from_fn(4, 4, |i, j| if i == j { [1e6, 1e-6][i % 2] } else { 0.0 });
        let d = channel_scales(m.as_ref(), 2, "test").unwrap();
        assert_eq!(d, vec![2f64.powi(-10), 2f64.powi(10), 2f64.powi(-10), 2f64.powi(10)]);
        let scaled = scale_rows_cols(m.as_ref(), &d, &d);
        assert!((0..4).all(|i| (0.5..=2.0).contains(&scaled[(i, i)])), "{scaled:?}");
        assert!(channel_scales(Mat::<f64>::zeros(4, 4).as_ref(), 2, "test").is_err());
    }

    #[test]
    fn symmetric_square_root_squares_back() {
        let m = Mat::from_fn(3, 3, |i, j| if i == j { 4.0 + i as f64 } else { 0.5 });
        let r = symmetric_function(m.as_ref(), "test", f64::sqrt).unwrap();
        let back = &r * &r;
        assert!((&back - &m).norm_l2() < 1e-13 * m.norm_l2());
        let ri = symmetric_function(m.as_ref(), "test", |x| 1.0 / x.sqrt()).unwrap();
        let id = &r * &ri;
        assert!((&id - Mat::<f64>::identity(3, 3)).norm_l2() < 1e-13);
    }

    #[test]
    fn singular_matrix_is_reported_not_inverted() {
        let m = Mat::from_fn(2, 2, |_, _| 1.0);
        assert!(matches!(
            symmetric_function(m.as_ref(), "past covariance", |x| 1.0 / x.sqrt()),
            Err(Error::SingularCovariance { .. })
        ));
    }

    #[test]
    fn spectral_radius_of_rotation_scaled() {
        let m = Mat::from_fn(2, 2, |i, j| match (i, j) {
            (0, 0) | (1, 1) => 0.0,
            (0, 1) => -0.5,
            _ => 0.5,
        });
        assert!((spectral_radius(m.as_ref()).unwrap() - 0.5).abs() < 1e-14);
    }

    #[test]
    fn observability_detects_hidden_state() {
        let a = Mat::from_fn(2, 2, |i, j| if i == j { 0.5 } else { 0.0 });
        let c_obs = Mat::from_fn(1, 2, |_, _| 1.0);
        let c_hidden = Mat::from_fn(1, 2, |_, j| if j == 0 { 1.0 } else { 0.0 });
        assert!(!is_observable(a.as_ref(), c_obs.as_ref()).unwrap()); // equal eigenvalues
        assert!(!is_observable(a.as_ref(), c_hidden.as_ref()).unwrap());
        let a2 = Mat::from_fn(2, 2, |i, j| if i == j { 0.5 + 0.1 * i as f64 } else { 0.0 });
        assert!(is_observable(a2.as_ref(), c_obs.as_ref()).unwrap());
    }

    #[test]
    fn ragged_rows_are_a_shape_error() {
        let e = mat_from_rows("A", &[vec![1.0, 2.0], vec![3.0]]).unwrap_err();
        assert!(matches!(e, Error::Shape { .. }), "{e}");
    }
}
