//! Square-root kernels of the constrained Riccati recursion (`sls/lq.rs`): the cost-to-go
//! is carried as a factor `R` (`P = R' R`), so that every Gram matrix the recursion needs is
//! formed by an orthogonal triangularisation rather than by products and differences, and
//! stays positive (semi)definite in floating point whatever the scaling of `A^`, `C^`.

use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::qr::no_pivoting::factor::{qr_in_place, qr_in_place_scratch, recommended_block_size};
use faer::{Mat, MatMut, Par};

use crate::linalg::dot;

/// Columns from which the blocked QR is the faster (`cargo bench --bench sls`: the plain
/// loop was 2x faster at 10 columns, the blocked QR 2x faster at 50).
pub(super) const BLOCKED_FROM: usize = 24;

/// Triangularisation of stacks of one shape (`rows x cols`, `rows >= cols`) by faer's blocked
/// Householder QR, its work space allocated once: [`Triangularizer::run`] leaves in the top
/// `cols x cols` block of its argument an upper-triangular `R` with `R' R = a' a`. faer's
/// factorisation skips an exactly zero column without advancing its row (a staircase `R`,
/// its Householder vectors where a triangle's zeros would be); a stack of less than full
/// rank is therefore redone by the plain [`triangularize`], which keeps the triangle.
pub(super) struct Triangularizer {
    coefficients: Mat<f64>,
    stack: MemBuffer,
    copy: Mat<f64>,
    v: Vec<f64>,
}

impl Triangularizer {
    pub(super) fn new(rows: usize, cols: usize) -> Self {
        let block = recommended_block_size::<f64>(rows, cols).max(1);
        Self {
            coefficients: Mat::zeros(block, rows.min(cols)),
            stack: MemBuffer::new(qr_in_place_scratch::<f64>(rows, cols, block, Par::Seq, Default::default())),
            copy: Mat::zeros(rows, cols),
            v: vec![0.0; rows],
        }
    }

    pub(super) fn run(&mut self, a: &mut Mat<f64>) {
        let cols = a.ncols();
        debug_assert!(a.nrows() == self.copy.nrows() && cols == self.copy.ncols());
        if cols < BLOCKED_FROM {
            triangularize(a, &mut self.v);
        } else {
            self.blocked(a);
        }
    }

    /// faer's blocked QR, redone by [`triangularize`] for a stack of less than full rank.
    fn blocked(&mut self, a: &mut Mat<f64>) {
        let cols = a.ncols();
        self.copy.copy_from(&*a);
        let info = qr_in_place(
            a.as_mut(),
            self.coefficients.as_mut(),
            Par::Seq,
            MemStack::new(&mut self.stack),
            Default::default(),
        );
        if info.rank < cols {
            a.copy_from(&self.copy);
            triangularize(a, &mut self.v);
            return;
        }
        for j in 0..cols {
            a.col_as_slice_mut(j)[j + 1..cols].fill(0.0);
        }
    }
}

/// Triangularises `a` (`rows >= cols`) in place by Householder reflections from the left:
/// afterwards its top `cols x cols` block is an upper-triangular `R` with `R' R = a' a`
/// (zeros below the diagonal; the rows below the block are left as scratch). A zero column
/// is left as it is (a zero on `R`'s diagonal), so rank-deficient stacks are fine. `v` is
/// work space of at least `rows` entries. Each column is scaled by its largest entry before
/// its norm is formed, so columns of size up to `1e150` and down to `1e-150` are safe.
/// The inner loops run over contiguous columns (`a` is column-major).
pub(super) fn triangularize(a: &mut Mat<f64>, v: &mut [f64]) {
    let (rows, cols) = (a.nrows(), a.ncols());
    debug_assert!(rows >= cols && v.len() >= rows);
    for j in 0..cols {
        let col = &mut a.col_as_slice_mut(j)[j..rows];
        let scale = col.iter().fold(0.0f64, |m, x| m.max(x.abs()));
        if scale == 0.0 {
            continue;
        }
        let h = &mut v[j..rows];
        for (hi, ci) in h.iter_mut().zip(col.iter()) {
            *hi = ci / scale;
        }
        let norm2 = dot(h, h);
        let norm = norm2.sqrt();
        // The reflection maps the column to alpha e_j, alpha of the sign opposite to its
        // leading entry (no cancellation in v_j = x_j - alpha).
        let alpha = if h[0] > 0.0 { -norm } else { norm };
        let lead = h[0];
        h[0] -= alpha;
        // ||x - alpha e_1||^2 = ||x||^2 - 2 alpha x_1 + alpha^2.
        let vnorm2 = 2.0 * norm2 - 2.0 * alpha * lead;
        col[0] = alpha * scale;
        col[1..].fill(0.0);
        if vnorm2 == 0.0 {
            continue;
        }
        let h = &v[j..rows];
        for k in j + 1..cols {
            let ck = &mut a.col_as_slice_mut(k)[j..rows];
            let coef = 2.0 * dot(h, ck) / vnorm2;
            for (c, x) in ck.iter_mut().zip(h) {
                *c -= coef * x;
            }
        }
    }
}

/// Solves `R' R y = rhs` in place (`R` the upper-triangular `k x k` top block of `r`, with a
/// nonzero diagonal; `rhs` `k x n`): a forward then a backward substitution.
pub(super) fn solve_gram(r: faer::MatRef<'_, f64>, mut rhs: MatMut<'_, f64>) {
    let k = rhs.nrows();
    for col in 0..rhs.ncols() {
        // R' z = rhs (R' lower triangular).
        for i in 0..k {
            let mut acc = rhs[(i, col)];
            for p in 0..i {
                acc -= r[(p, i)] * rhs[(p, col)];
            }
            rhs[(i, col)] = acc / r[(i, i)];
        }
        // R y = z.
        for i in (0..k).rev() {
            let mut acc = rhs[(i, col)];
            for p in i + 1..k {
                acc -= r[(i, p)] * rhs[(p, col)];
            }
            rhs[(i, col)] = acc / r[(i, i)];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Both triangularisations, the plain loop and faer's blocked QR (with its fallback),
    /// whatever the width.
    fn both(a: &Mat<f64>) -> [Mat<f64>; 2] {
        let mut plain = a.clone();
        triangularize(&mut plain, &mut vec![0.0; a.nrows()]);
        let mut blocked = a.clone();
        Triangularizer::new(a.nrows(), a.ncols()).blocked(&mut blocked);
        [plain, blocked]
    }

    /// `R` upper triangular with `R' R = A' A`, relative per entry.
    fn check_gram(a: &Mat<f64>, r: &Mat<f64>) {
        let k = a.ncols();
        let top = r.subrows(0, k);
        for i in 0..k {
            for j in 0..i {
                assert_eq!(top[(i, j)], 0.0, "R is upper triangular");
            }
        }
        let want = a.transpose() * a;
        let got = top.transpose() * top;
        for i in 0..k {
            for j in 0..k {
                let scale = (want[(i, i)] * want[(j, j)]).sqrt();
                let miss = (got[(i, j)] - want[(i, j)]).abs();
                assert!(miss <= 1e-13 * scale, "entry {i},{j}: {} vs {}", got[(i, j)], want[(i, j)]);
            }
        }
    }

    #[test]
    fn triangularize_keeps_the_gram_matrix() {
        // Columns of very different sizes.
        let a = Mat::from_fn(7, 3, |i, j| ((i * 3 + j) as f64 * 0.7).sin() * [1.0, 1e10, 1e-8][j]);
        for r in both(&a) {
            check_gram(&a, &r);
        }
        // Wide enough for Triangularizer::run's blocked path.
        let wide =
            Mat::from_fn(80, 30, |i, j| ((i * 31 + j * 7) as f64 * 0.37).sin() * if j % 3 == 0 { 1e8 } else { 1.0 });
        let mut r = wide.clone();
        Triangularizer::new(80, 30).run(&mut r);
        check_gram(&wide, &r);
    }

    #[test]
    fn triangularize_handles_a_zero_column() {
        // The stack at the end of the horizon (P = 0) with the norm weight off can be rank
        // deficient: a zero column must leave R upper triangular with R' R = A' A.
        let a = Mat::from_fn(6, 3, |i, j| if j == 1 { 0.0 } else { ((i + 5 * j) as f64).sin() });
        for r in both(&a) {
            check_gram(&a, &r);
        }
        let wide = Mat::from_fn(60, 30, |i, j| if j == 4 { 0.0 } else { ((i * 13 + j * 3) as f64 * 0.21).cos() });
        let mut r = wide.clone();
        Triangularizer::new(60, 30).run(&mut r);
        check_gram(&wide, &r);
    }

    #[test]
    fn solve_gram_inverts_r_transpose_r() {
        let a = Mat::from_fn(5, 3, |i, j| if i == j { 1.0 } else { ((i + 2 * j) as f64).cos() });
        let mut r = a.clone();
        triangularize(&mut r, &mut [0.0; 5]);
        let rhs = Mat::from_fn(3, 2, |i, j| (i + j) as f64 - 1.5);
        let mut y = rhs.clone();
        solve_gram(r.as_ref(), y.as_mut());
        let back = a.transpose() * &a * &y;
        assert!((&back - &rhs).norm_max() <= 1e-13 * rhs.norm_max());
    }
}
