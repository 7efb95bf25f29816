//! Coordinates of the refinement: `theta = (A, C, K)` packed (with measured inputs
//! `theta = (A, C, K, B, D)`, `D` left out when it is fixed at 0), the similarity orbit's
//! tangent space and the data-driven local coordinates (DDLC) orthogonal to it (module docs
//! of [`super`]).

use faer::{Mat, MatRef};

use crate::error::{Error, Result};

/// `theta = [vec_r A; vec_r C; vec_r K]` (row-major entries).
pub(super) fn pack(a: MatRef<'_, f64>, c: MatRef<'_, f64>, k: MatRef<'_, f64>) -> Vec<f64> {
    let mut theta = Vec::with_capacity(a.nrows() * a.ncols() + c.nrows() * c.ncols() + k.nrows() * k.ncols());
    for x in [a, c, k] {
        for i in 0..x.nrows() {
            for j in 0..x.ncols() {
                theta.push(x[(i, j)]);
            }
        }
    }
    theta
}

pub(super) fn unpack(theta: &[f64], n: usize, m: usize) -> (Mat<f64>, Mat<f64>, Mat<f64>) {
    let a = Mat::from_fn(n, n, |i, j| theta[i * n + j]);
    let c = Mat::from_fn(m, n, |i, j| theta[n * n + i * n + j]);
    let k = Mat::from_fn(n, m, |i, j| theta[n * n + m * n + i * m + j]);
    (a, c, k)
}

/// The tangent space of the similarity orbit `(T^{-1} A T, C T, T^{-1} K)` at `theta`: the
/// `P x n^2` matrix whose column `(i, j)` is `(A E_ij - E_ij A, C E_ij, -E_ij K)` packed.
pub(super) fn similarity_tangent(theta: &[f64], n: usize, m: usize) -> Mat<f64> {
    let (oc, ok) = (n * n, n * n + m * n);
    let (a, c, k) = (
        |r: usize, s: usize| theta[r * n + s],
        |r: usize, s: usize| theta[oc + r * n + s],
        |r: usize, s: usize| theta[ok + r * m + s],
    );
    let mut tangent = Mat::<f64>::zeros(theta.len(), n * n);
    for i in 0..n {
        for j in 0..n {
            // A E_ij puts A[:, i] in column j; E_ij A puts A[j, :] in row i (entries written
            // in place, the same expressions as a packed (dA, dC, dK)).
            let mut col = tangent.col_mut(i * n + j);
            for r in 0..n {
                for s in 0..n {
                    col[r * n + s] = (if s == j { a(r, i) } else { 0.0 }) - if r == i { a(j, s) } else { 0.0 };
                }
            }
            for r in 0..m {
                col[oc + r * n + j] = c(r, i);
            }
            for s in 0..m {
                col[ok + i * m + s] = -k(j, s);
            }
        }
    }
    tangent
}

/// Data-driven local coordinates: an orthonormal basis `Q` (`P x d`) of the orthogonal
/// complement of [`similarity_tangent`] at `theta`, so that steps `theta + Q s` change the
/// model's input-output behaviour only (`d = 2 n m` for a minimal model, the dimension of the
/// set of `n`-state innovations models).
pub(super) fn ddlc_basis(theta: &[f64], n: usize, m: usize) -> Result<Mat<f64>> {
    complement(similarity_tangent(theta, n, m))
}

/// An orthonormal basis of the orthogonal complement of the column space of `tangent`
/// (`np x n^2`): the trailing columns of the full `Q` of its column-pivoted QR
/// decomposition, after the numerical rank (the pivoted `|R_ii|`, which decrease, above
/// `1e-10 |R_00|`; the test the SVD's singular values had, at a fraction of its cost).
///
/// Any orthonormal basis of the complement spans the same steps; which one is used only
/// orients the coordinates in which the Marquardt damping is diagonal.
fn complement(tangent: Mat<f64>) -> Result<Mat<f64>> {
    let np = tangent.nrows();
    let qr = tangent.col_piv_qr();
    let r = qr.R();
    let diag = r.nrows().min(r.ncols());
    let top = if diag > 0 { r[(0, 0)].abs() } else { 0.0 };
    if !top.is_finite() {
        return Err(Error::Decomposition { what: "QR of the similarity tangent space (PEM)".into() });
    }
    let rank = (0..diag).take_while(|&p| r[(p, p)].abs() > 1e-10 * top).count();
    Ok(qr.compute_Q().subcols(rank, np - rank).to_owned())
}

/// The layout of `theta` with measured inputs: `[vec_r A; vec_r C; vec_r K; vec_r B; vec_r D]`,
/// the last block only with `feedthrough` (else `D = 0` is not a parameter). The output-only
/// `theta` is its first `n^2 + 2 n m` entries.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) struct Layout {
    pub(super) n: usize,
    pub(super) m: usize,
    pub(super) mu: usize,
    pub(super) feedthrough: bool,
}

impl Layout {
    /// Entries of `theta`.
    pub(super) fn len(&self) -> usize {
        let (n, m, mu) = (self.n, self.m, self.mu);
        n * n + 2 * n * m + n * mu + if self.feedthrough { m * mu } else { 0 }
    }

    /// Dimension of the DDLC coordinates of a minimal model: `len - n^2`.
    pub(super) fn ddlc_dimension(&self) -> usize {
        self.len() - self.n * self.n
    }

    /// `theta` of `(A, C, K, B, D)` (`D` left out without feedthrough).
    pub(super) fn pack(
        &self,
        a: MatRef<'_, f64>,
        c: MatRef<'_, f64>,
        k: MatRef<'_, f64>,
        b: MatRef<'_, f64>,
        d: MatRef<'_, f64>,
    ) -> Vec<f64> {
        let mut theta = pack(a, c, k);
        let blocks: &[MatRef<'_, f64>] = if self.feedthrough { &[b, d] } else { &[b] };
        for x in blocks {
            for i in 0..x.nrows() {
                for j in 0..x.ncols() {
                    theta.push(x[(i, j)]);
                }
            }
        }
        theta
    }

    /// `(B, D)` of `theta` (`D = 0` without feedthrough); [`unpack`] gives `A, C, K`.
    pub(super) fn unpack_inputs(&self, theta: &[f64]) -> (Mat<f64>, Mat<f64>) {
        let (n, m, mu) = (self.n, self.m, self.mu);
        let ob = n * n + 2 * n * m;
        let od = ob + n * mu;
        let b = Mat::from_fn(n, mu, |i, j| theta[ob + i * mu + j]);
        let d = Mat::from_fn(m, mu, |i, j| if self.feedthrough { theta[od + i * mu + j] } else { 0.0 });
        (b, d)
    }

    /// The similarity orbit's tangent space with inputs: column `(i, j)` is
    /// `(A E_ij - E_ij A, C E_ij, -E_ij K, -E_ij B, 0)` packed (`D` does not change with the
    /// state basis).
    pub(super) fn similarity_tangent(&self, theta: &[f64]) -> Mat<f64> {
        let (n, m, mu) = (self.n, self.m, self.mu);
        let head = n * n + 2 * n * m;
        let base = similarity_tangent(&theta[..head], n, m);
        let (b, _) = self.unpack_inputs(theta);
        let mut tangent = Mat::<f64>::zeros(theta.len(), n * n);
        tangent.as_mut().subrows_mut(0, head).copy_from(base.as_ref());
        for i in 0..n {
            for j in 0..n {
                // -E_ij B puts -B[j, :] in row i.
                for l in 0..mu {
                    tangent[(head + i * mu + l, i * n + j)] = -b[(j, l)];
                }
            }
        }
        tangent
    }

    /// [`ddlc_basis`] with inputs: `d = 2 n m + n m_u (+ m m_u)` columns for a minimal model.
    pub(super) fn ddlc_basis(&self, theta: &[f64]) -> Result<Mat<f64>> {
        complement(self.similarity_tangent(theta))
    }
}
