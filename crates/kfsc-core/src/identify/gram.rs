//! The joint Gram matrix of the past and future stacks, without the stacks: block `(a, b)`
//! of `sum_j w_j w_j'` (windows `w_j = [y_j; ...; y_{j+p+f-1}]`) is a lagged sum of outer
//! products, so the first block row is computed in one cache-blocked pass over the data and
//! every other block from the one above-left of it (module docs of [`super`]).

use faer::{Mat, MatRef};

/// Sums over one trajectory's windows: the joint Gram matrix of `[Y-; Y+]`.
///
/// Block `(a, b)` (`m x m`, `0 <= a, b < s = p + f`) is `sum_{j=0}^{N-1} y_{j+a} y_{j+b}'`.
pub(crate) fn accumulate_gram(y: MatRef<'_, f64>, s: usize, gram: &mut Mat<f64>) {
    let (t, m) = (y.nrows(), y.ncols());
    let cols = t + 1 - s;
    // Contiguous columns let the lagged dot products run over slices; strided input is
    // copied once.
    let owned;
    let y = if y.row_stride() == 1 {
        y
    } else {
        owned = y.to_owned();
        owned.as_ref()
    };
    let columns: Vec<&[f64]> = (0..m).map(|i| y.col(i).try_as_col_major().map_or(&[][..], |c| c.as_slice())).collect();
    let blocks = first_block_row(&columns, cols, s);
    for b in 0..s {
        for i in 0..m {
            for l in 0..m {
                gram[(i, b * m + l)] += blocks[(b * m + i) * m + l];
            }
        }
    }
    // Block (a, b) = block (a-1, b-1) + y_{a-1+N} y_{b-1+N}' - y_{a-1} y_{b-1}', for b >= a.
    let mut prev = blocks;
    let mut next = vec![0.0; s * m * m];
    for a in 1..s {
        for d in 0..s - a {
            let b = a + d;
            for i in 0..m {
                for l in 0..m {
                    let v = prev[(d * m + i) * m + l] + y[(a - 1 + cols, i)] * y[(b - 1 + cols, l)]
                        - y[(a - 1, i)] * y[(b - 1, l)];
                    next[(d * m + i) * m + l] = v;
                    gram[(a * m + i, b * m + l)] += v;
                }
            }
        }
        std::mem::swap(&mut prev, &mut next);
    }
}

/// Samples per pass of the lagged products: the chunk of every output column, and the
/// `s - 1` samples past it, stay in the L1 cache while all `s` lags are summed over it, so
/// the trajectory is read from memory once (as opposed to once per lag, `s` times).
const GRAM_CHUNK: usize = 1024;

/// Independent partial sums per lag (vector lanes); each lag's sum is split over them by
/// sample index modulo 4.
const LANES: usize = 4;

/// Lags summed together by [`lagged_products`], sharing the loads of `x`.
const LAG_GROUP: usize = 4;

/// The first block row of the joint Gram matrix: `blocks[(b m + i) m + l] =
/// sum_{j < cols} y_j[i] y_{j+b}[l]` for lags `b < s`, from the output columns.
///
/// One pass over the data, chunk by chunk ([`GRAM_CHUNK`]); within a chunk, groups of
/// [`LAG_GROUP`] lags share each load of `y_j[i]`. The order of summation is fixed (lane
/// `j mod 4` of each lag, lanes combined pairwise at the end, then the tail), so results are
/// reproducible.
fn first_block_row(columns: &[&[f64]], cols: usize, s: usize) -> Vec<f64> {
    let m = columns.len();
    // acc[((i m + l) s + b) LANES + u]: lane u of the sum for outputs (i, l) at lag b, so
    // that a group of consecutive lags is one contiguous slice.
    let mut acc = vec![0.0; m * m * s * LANES];
    let body = cols - cols % LANES;
    let mut start = 0;
    while start < body {
        let end = (start + GRAM_CHUNK).min(body);
        for i in 0..m {
            let x = &columns[i][start..end];
            for l in 0..m {
                let yl = columns[l];
                let pair = &mut acc[(i * m + l) * s * LANES..(i * m + l + 1) * s * LANES];
                let mut b = 0;
                while b + LAG_GROUP <= s {
                    let group: &mut [f64; LAG_GROUP * LANES] =
                        (&mut pair[b * LANES..(b + LAG_GROUP) * LANES]).try_into().expect("a lag group");
                    lagged_products(x, &yl[start + b..end + b + LAG_GROUP - 1], group);
                    b += LAG_GROUP;
                }
                for b in b..s {
                    let lanes: &mut [f64; LANES] =
                        (&mut pair[b * LANES..(b + 1) * LANES]).try_into().expect("a lag's lanes");
                    lane_dot(x, &yl[start + b..end + b], lanes);
                }
            }
        }
        start = end;
    }
    let mut blocks = vec![0.0; s * m * m];
    for i in 0..m {
        for l in 0..m {
            for b in 0..s {
                let lanes = &acc[((i * m + l) * s + b) * LANES..((i * m + l) * s + b + 1) * LANES];
                let mut sum = (lanes[0] + lanes[2]) + (lanes[1] + lanes[3]);
                for j in body..cols {
                    sum += columns[i][j] * columns[l][j + b];
                }
                blocks[(b * m + i) * m + l] = sum;
            }
        }
    }
    blocks
}

/// `acc[g LANES + u] += sum_k x[4k + u] y[4k + u + g]` for the lags `g < LAG_GROUP`:
/// `x.len()` a multiple of [`LANES`], `y` holding `x.len() + LAG_GROUP - 1` values.
#[inline]
fn lagged_products(x: &[f64], y: &[f64], acc: &mut [f64; LAG_GROUP * LANES]) {
    debug_assert!(x.len() % LANES == 0 && y.len() == x.len() + LAG_GROUP - 1);
    let mut a = *acc;
    for (k, xs) in x.chunks_exact(LANES).enumerate() {
        let ys: &[f64; LANES + LAG_GROUP - 1] =
            y[k * LANES..k * LANES + LANES + LAG_GROUP - 1].try_into().expect("a window");
        for g in 0..LAG_GROUP {
            for u in 0..LANES {
                a[g * LANES + u] += xs[u] * ys[g + u];
            }
        }
    }
    *acc = a;
}

/// `acc[u] += sum_k x[4k + u] y[4k + u]` (`x.len()` a multiple of [`LANES`], `y` as long).
#[inline]
fn lane_dot(x: &[f64], y: &[f64], acc: &mut [f64; LANES]) {
    let mut a = *acc;
    for (xs, ys) in x.chunks_exact(LANES).zip(y.chunks_exact(LANES)) {
        for u in 0..LANES {
            a[u] += xs[u] * ys[u];
        }
    }
    *acc = a;
}

#[cfg(test)]
mod tests {
    use faer::{Mat, MatRef};

    use super::*;

    /// The explicit stacked products, for checking the lagged-sum Gram matrix.
    fn gram_by_stacks(y: MatRef<'_, f64>, s: usize) -> Mat<f64> {
        let m = y.ncols();
        let cols = y.nrows() + 1 - s;
        let w = Mat::from_fn(m * s, cols, |r, j| y[(j + r / m, r % m)]);
        &w * w.transpose()
    }

    #[test]
    fn lagged_sum_gram_equals_the_stacked_product() {
        let y = Mat::from_fn(50, 2, |k, i| ((k * 7 + i * 3) as f64 * 0.37).sin() + 0.1 * k as f64);
        let mut g = Mat::zeros(2 * 7, 2 * 7);
        accumulate_gram(y.as_ref(), 7, &mut g);
        let reference = gram_by_stacks(y.as_ref(), 7);
        for j in 0..14 {
            for i in 0..=j {
                assert!((g[(i, j)] - reference[(i, j)]).abs() < 1e-11 * reference.norm_max());
            }
        }
    }

    #[test]
    fn chunked_lagged_sums_cover_every_chunk_lag_group_and_tail() {
        // Several chunks of GRAM_CHUNK samples plus a tail that is not a multiple of LANES,
        // and lag counts that leave a partial lag group.
        for (t, m, s) in [(3 * GRAM_CHUNK + 7, 2, 7), (GRAM_CHUNK + 1, 1, 20), (2 * GRAM_CHUNK, 3, 5), (9, 1, 2)] {
            let y = Mat::from_fn(t, m, |k, i| ((k * 13 + i * 5) as f64 * 0.31).sin() + 0.01 * (k % 17) as f64);
            let mut g = Mat::zeros(m * s, m * s);
            accumulate_gram(y.as_ref(), s, &mut g);
            let reference = gram_by_stacks(y.as_ref(), s);
            for j in 0..m * s {
                for i in 0..=j {
                    let err = (g[(i, j)] - reference[(i, j)]).abs();
                    assert!(err < 1e-12 * reference.norm_max(), "T = {t}, m = {m}, s = {s}: ({i}, {j}) off by {err:e}");
                }
            }
        }
    }
}
