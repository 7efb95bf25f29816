//! The error impulse response of an FIR filter, by recursion: linear in the horizon.
//!
//! An FIR filter `x~_k = sum_{t=1}^{T_h} Phi_v,t y_{k-t}` (plus input taps) driven by a
//! system whose response to its input `w` has the Markov parameters `H_0 = D_0`,
//! `H_i = C A^{i-1} G` responds to `w_{k-j}` with
//!
//! ```text
//! sum_{t=1}^{j} Phi_v,t H_{j-t} = Phi_v,j D_0 + V_j G,   V_1 = 0,   V_{j+1} = V_j A + Phi_v,j C,
//! ```
//!
//! so that `V_j = sum_{t<j} Phi_v,t C A^{j-1-t}`, and the tail after the last tap is
//! `X = A^{T_h} + S V_{T_h+1}`. The convolution sums of method.md section 5 cost
//! `O(T_h^2)` products; the recursion `O(T_h)`, which made horizons of 10^4-10^5 taps
//! (allowed by the design) take seconds instead of minutes to hours.

use faer::linalg::matmul::matmul;
use faer::{Accum, Mat, MatRef, Par};

/// `A^{T_h}` and `V_{T_h+1}` (module docs), the ingredients of the tail.
pub(crate) struct FirTail {
    pub a_pow: Mat<f64>,
    pub v: Mat<f64>,
}

/// Calls `visit(j, A^{j-1} G, Phi_v,j D_0 + V_j G)` for `j = 1..=T_h` (`D_0 = I` when
/// `d0` is `None`) and returns the tail's ingredients (module docs). Entries of `A^{j-1} G`
/// below the smallest normal number are set to zero: they add nothing to any sum of
/// squares, and arithmetic on subnormal numbers is many times slower.
pub(crate) fn fir_response(
    a: MatRef<'_, f64>,
    c: MatRef<'_, f64>,
    g: MatRef<'_, f64>,
    d0: Option<MatRef<'_, f64>>,
    phi_v: &[Mat<f64>],
    mut visit: impl FnMut(usize, MatRef<'_, f64>, MatRef<'_, f64>),
) -> FirTail {
    let (n, q) = g.shape();
    let nf = phi_v.first().map_or(0, |p| p.nrows());
    let mut a_pow_g = g.to_owned();
    let mut next_g = Mat::<f64>::zeros(n, q);
    let mut v = Mat::<f64>::zeros(nf, n);
    let mut next_v = Mat::<f64>::zeros(nf, n);
    let mut inner = Mat::<f64>::zeros(nf, q);
    for (j, phi) in phi_v.iter().enumerate() {
        match d0 {
            Some(d) => matmul(inner.as_mut(), Accum::Replace, phi.as_ref(), d, 1.0, Par::Seq),
            None => inner.copy_from(phi),
        }
        matmul(inner.as_mut(), Accum::Add, v.as_ref(), g, 1.0, Par::Seq);
        visit(j + 1, a_pow_g.as_ref(), inner.as_ref());
        matmul(next_v.as_mut(), Accum::Replace, v.as_ref(), a, 1.0, Par::Seq);
        matmul(next_v.as_mut(), Accum::Add, phi.as_ref(), c, 1.0, Par::Seq);
        std::mem::swap(&mut v, &mut next_v);
        matmul(next_g.as_mut(), Accum::Replace, a, a_pow_g.as_ref(), 1.0, Par::Seq);
        for jj in 0..q {
            for i in 0..n {
                if next_g[(i, jj)].abs() < f64::MIN_POSITIVE {
                    next_g[(i, jj)] = 0.0;
                }
            }
        }
        std::mem::swap(&mut a_pow_g, &mut next_g);
    }
    FirTail { a_pow: matrix_power(a, phi_v.len()), v }
}

/// `A^k` by repeated squaring.
fn matrix_power(a: MatRef<'_, f64>, mut k: usize) -> Mat<f64> {
    let n = a.nrows();
    let mut result = Mat::<f64>::identity(n, n);
    let mut base = a.to_owned();
    while k > 0 {
        if k & 1 == 1 {
            result = &result * &base;
        }
        k >>= 1;
        if k > 0 {
            base = &base * &base;
        }
    }
    result
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    fn random(rng: &mut rand::rngs::StdRng, r: usize, c: usize, scale: f64) -> Mat<f64> {
        Mat::from_fn(r, c, |_, _| scale * (rng.random::<f64>() - 0.5))
    }

    #[test]
    fn the_recursion_is_the_convolution_sum() {
        // Against the sums of method.md section 5 written out (H_0 = D_0, H_i = C A^{i-1} G):
        // inner_j = sum_{t <= j} Phi_v,t H_{j-t}, tail V = sum_t Phi_v,t C A^{T_h - t}.
        let mut rng = rand::rngs::StdRng::seed_from_u64(3);
        for (n, nf, m, q, th, with_d0) in [(1, 1, 1, 1, 1, false), (3, 3, 1, 1, 7, false), (4, 2, 2, 3, 40, true)] {
            let a = random(&mut rng, n, n, 1.2);
            let c = random(&mut rng, m, n, 2.0);
            let g = random(&mut rng, n, q, 2.0);
            let d0 = with_d0.then(|| random(&mut rng, m, q, 2.0));
            let phi_v: Vec<Mat<f64>> = (0..th).map(|_| random(&mut rng, nf, m, 1.0)).collect();
            let pow = |k: usize| (0..k).fold(Mat::<f64>::identity(n, n), |p, _| &a * &p);
            let h = |i: usize| match (i, &d0) {
                (0, Some(d)) => d.clone(),
                (0, None) => Mat::<f64>::identity(m, m),
                _ => &c * pow(i - 1) * &g,
            };
            let mut worst: f64 = 0.0;
            let tail = fir_response(
                a.as_ref(),
                c.as_ref(),
                g.as_ref(),
                d0.as_ref().map(|d| d.as_ref()),
                &phi_v,
                |j, ag, inner| {
                    let mut sum = Mat::<f64>::zeros(nf, q);
                    for t in 1..=j {
                        sum += &phi_v[t - 1] * h(j - t);
                    }
                    let scale = sum.norm_l2().max(1.0);
                    worst = worst.max((&sum - inner).norm_l2() / scale);
                    worst = worst.max((pow(j - 1) * &g - ag).norm_l2() / (pow(j - 1) * &g).norm_l2().max(1.0));
                },
            );
            let mut v = Mat::<f64>::zeros(nf, n);
            for t in 1..=th {
                v += &phi_v[t - 1] * &c * pow(th - t);
            }
            worst = worst.max((&v - &tail.v).norm_l2() / v.norm_l2().max(1.0));
            worst = worst.max((pow(th) - &tail.a_pow).norm_l2() / pow(th).norm_l2().max(1.0));
            assert!(worst < 1e-12, "n = {n}, T_h = {th}: relative difference {worst:e}");
        }
    }
}
