//! The discrete Lyapunov (Stein) equation
//!
//! ```text
//! X = F X F' + W,        W = W'
//! ```
//!
//! whose solution for a stable `F` (`rho(F) < 1`) is the stationary covariance
//! `X = sum_{k >= 0} F^k W F'^k` of `x_{k+1} = F x_k + w_k` with `cov(w_k) = W`
//! (method.md section 5: the joint state covariance `Sigma = F Sigma F' + G R G'` of the
//! error `J`). It is solved by the squared Smith (doubling) iteration
//!
//! ```text
//! X_0 = W,  F_0 = F,   X_{j+1} = X_j + F_j X_j F_j',   F_{j+1} = F_j^2,
//! ```
//!
//! so that `X_j = sum_{k < 2^j} F^k W F'^k`: each step doubles the number of summed
//! terms, and the error `F^{2^j} X F'^{2^j}` falls doubly exponentially. It costs three
//! `n x n` products a step, O(n^3 log(1 / log(1 / rho))) in all, where vectorising the
//! equation through a Kronecker product would cost O(n^6).

use faer::linalg::matmul::matmul;
use faer::{Accum, Mat, MatRef, Par};

use crate::error::{Error, Result};
use crate::linalg::{check_finite, check_shape, check_symmetric, spectral_radius};

/// Spectral radius from which `F` counts as not stable: the doubling iteration needs
/// about `log2(37 / (1 - rho))` steps, which the iteration cap still covers just below
/// this bound, and a covariance this close to divergence is not a meaningful number.
const STABILITY_MARGIN: f64 = 1e-12;

/// Increment, relative to the iterate, below which the doubling iteration has converged:
/// below the unit round-off, so a further step would not change `X` in any digit.
const RELATIVE_INCREMENT_TOLERANCE: f64 = 1e-16;

/// Iteration cap. `2^60` summed terms cover any `rho < 1 - STABILITY_MARGIN`; more steps
/// mean the iteration is not converging (overflow, or `F` not stable after all).
const MAX_DOUBLING_STEPS: usize = 60;

/// Relative residual above which [`discrete_lyapunov`] refines the doubling's solution. A
/// stable but strongly non-normal `F` (`||F||` in the thousands, as the joint system of a
/// filter with a large gain) can cost the doubling's squared powers several digits: one
/// such case (tests/lyapunov.rs) leaves a residual of `6e-8`. Well-conditioned equations end
/// near `1e-16`, far below this, so for them nothing changes.
const REFINE_ABOVE: f64 = 1e-12;

/// Refinement steps at most: each solves the equation for the residual and adds the
/// correction, and is kept only if it lowers the residual.
const MAX_REFINEMENTS: usize = 2;

/// The stationary solution `X` of the discrete Lyapunov equation `X = F X F' + W`.
///
/// `F` is `n x n` and `W` an `n x n` symmetric matrix (positive semidefinite when it is a
/// noise covariance such as `G R G'`, the case of method.md section 5, though the
/// iteration does not need that). Returns `Ok(None)` when `rho(F) >= 1 - 1e-12`: then
/// there is no stationary covariance and callers report an infinite error.
/// Otherwise the solution `X = sum_k F^k W F'^k`, symmetrized, by the squared Smith
/// iteration (see the module documentation). When its relative residual
/// ([`lyapunov_residual`]) exceeds `1e-12`, the solution is refined: `D = F D F' + E` is
/// solved for the residual `E = W + F X F' - X` and `X + D` kept if its residual is lower
/// (at most twice; iterative refinement, as for linear systems).
///
/// # Errors
/// [`Error::Shape`] when `F` is not square or `W` does not match it, [`Error::NonFinite`]
/// for a NaN or infinity, [`Error::NotSymmetric`] when `W` is not symmetric,
/// [`Error::Decomposition`] when the eigenvalues of `F` do not converge, and
/// [`Error::Verification`] when the doubling iteration does not converge within 60 steps.
pub fn discrete_lyapunov(f: MatRef<'_, f64>, w: MatRef<'_, f64>) -> Result<Option<Mat<f64>>> {
    Ok(discrete_lyapunov_with_residual(f, w)?.map(|(x, _)| x))
}

/// [`discrete_lyapunov`] with the relative residual ([`lyapunov_residual`]) of the solution
/// it returns, which it computes anyway: for callers that verify the solution.
///
/// # Errors
/// As [`discrete_lyapunov`].
pub fn discrete_lyapunov_with_residual(f: MatRef<'_, f64>, w: MatRef<'_, f64>) -> Result<Option<(Mat<f64>, f64)>> {
    let n = f.nrows();
    check_shape("F", f, n, n, "n x n")?;
    check_shape("W", w, n, n, "n x n, as F")?;
    check_finite("F", f)?;
    check_finite("W", w)?;
    check_symmetric("W", w)?;
    if spectral_radius(f)? >= 1.0 - STABILITY_MARGIN {
        return Ok(None);
    }
    let mut doubling = Doubling::new(n);
    doubling.solve(f, w)?;
    let mut x = std::mem::replace(&mut doubling.x, Mat::zeros(n, n));
    let mut residual = lyapunov_residual(f, w, x.as_ref());
    for _ in 0..MAX_REFINEMENTS {
        // (A NaN residual is not refined: the caller's check reports it.)
        if residual.is_nan() || residual <= REFINE_ABOVE {
            break;
        }
        // E = W + F X F' - X, exactly symmetric.
        let mut e = w - &x;
        let mut fx = Mat::zeros(n, n);
        matmul(&mut fx, Accum::Replace, f, &x, 1.0, Par::Seq);
        matmul(&mut e, Accum::Add, &fx, f.transpose(), 1.0, Par::Seq);
        symmetrize_in_place(&mut e);
        doubling.solve(f, e.as_ref())?;
        let mut refined = &x + &doubling.x;
        symmetrize_in_place(&mut refined);
        let r = lyapunov_residual(f, w, refined.as_ref());
        if r.is_nan() || r >= residual {
            break;
        }
        (x, residual) = (refined, r);
    }
    Ok(Some((x, residual)))
}

/// The relative residual `||X - F X F' - W||_F / max(1, ||X||_F)` of the discrete
/// Lyapunov equation `X = F X F' + W`.
///
/// Shapes that do not fit (`F`, `W`, `X` not all `n x n`) give `f64::INFINITY`, so that
/// any tolerance test on the result fails rather than passes.
pub fn lyapunov_residual(f: MatRef<'_, f64>, w: MatRef<'_, f64>, x: MatRef<'_, f64>) -> f64 {
    let n = f.nrows();
    let fits = |m: MatRef<'_, f64>| m.nrows() == n && m.ncols() == n;
    if !(fits(f) && fits(w) && fits(x)) {
        return f64::INFINITY;
    }
    let mut fx = Mat::zeros(n, n);
    matmul(&mut fx, Accum::Replace, f, x, 1.0, Par::Seq);
    let mut res = x - w;
    matmul(&mut res, Accum::Add, &fx, f.transpose(), -1.0, Par::Seq);
    res.norm_l2() / x.norm_l2().max(1.0)
}

/// Buffers of the squared Smith iteration, allocated once and reused by every step (and,
/// in the Riccati solver's Newton steps, by every solve).
pub(crate) struct Doubling {
    /// The iterate `X_j`; the solution after [`Doubling::solve`].
    pub(crate) x: Mat<f64>,
    /// `F_j = F^{2^j}`.
    power: Mat<f64>,
    /// `F_{j+1}`, swapped with `power` after each step.
    next_power: Mat<f64>,
    /// `F_j X_j`.
    product: Mat<f64>,
    /// The increment `F_j X_j F_j'`.
    increment: Mat<f64>,
}

impl Doubling {
    /// Buffers for `n x n` equations.
    pub(crate) fn new(n: usize) -> Self {
        Doubling {
            x: Mat::zeros(n, n),
            power: Mat::zeros(n, n),
            next_power: Mat::zeros(n, n),
            product: Mat::zeros(n, n),
            increment: Mat::zeros(n, n),
        }
    }

    /// Solves `X = F X F' + W` into `self.x` without checking `rho(F)` first (the Riccati
    /// solver's Newton steps know their closed loop is meant to be stable, and treat a
    /// failure here as the end of the refinement). Shapes must match the buffers.
    ///
    /// Errors with [`Error::Verification`] when the iteration overflows or has not
    /// converged after [`MAX_DOUBLING_STEPS`] steps, which is what an unstable `F` does.
    pub(crate) fn solve(&mut self, f: MatRef<'_, f64>, w: MatRef<'_, f64>) -> Result<()> {
        self.x.copy_from(w);
        self.power.copy_from(f);
        let mut last_ratio = f64::NAN;
        for _ in 0..MAX_DOUBLING_STEPS {
            matmul(&mut self.product, Accum::Replace, &self.power, &self.x, 1.0, Par::Seq);
            matmul(&mut self.increment, Accum::Replace, &self.product, self.power.transpose(), 1.0, Par::Seq);
            self.x += &self.increment;
            let (step, size) = (self.increment.norm_l2(), self.x.norm_l2());
            if !(step.is_finite() && size.is_finite()) {
                return Err(Error::Verification {
                    what: "discrete Lyapunov solver (squared Smith iteration)".into(),
                    detail: "the iterate overflowed; F is not stable".into(),
                });
            }
            if step <= RELATIVE_INCREMENT_TOLERANCE * size {
                symmetrize_in_place(&mut self.x);
                return Ok(());
            }
            last_ratio = step / size;
            matmul(&mut self.next_power, Accum::Replace, &self.power, &self.power, 1.0, Par::Seq);
            std::mem::swap(&mut self.power, &mut self.next_power);
        }
        Err(Error::Verification {
            what: "discrete Lyapunov solver (squared Smith iteration)".into(),
            detail: format!(
                "no convergence after {MAX_DOUBLING_STEPS} doubling steps (last relative increment {last_ratio:e})"
            ),
        })
    }
}

/// `M <- (M + M') / 2` without a temporary, to remove the rounding asymmetry of the
/// products.
pub(crate) fn symmetrize_in_place(m: &mut Mat<f64>) {
    for j in 0..m.ncols() {
        for i in 0..j {
            let v = 0.5 * (m[(i, j)] + m[(j, i)]);
            m[(i, j)] = v;
            m[(j, i)] = v;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A deterministic dense matrix with entries in [-1, 1], scaled so that `rho = radius`.
    fn stable_matrix(n: usize, radius: f64) -> Mat<f64> {
        let m = Mat::from_fn(n, n, |i, j| ((i * 7 + j * 3 + 1) as f64).sin() + 0.3 * ((i * j) as f64).cos());
        let rho = spectral_radius(m.as_ref()).unwrap();
        Mat::from_fn(n, n, |i, j| m[(i, j)] * radius / rho)
    }

    #[test]
    fn scalar_closed_form() {
        let f = Mat::from_fn(1, 1, |_, _| 0.9);
        let w = Mat::from_fn(1, 1, |_, _| 2.0);
        let x = discrete_lyapunov(f.as_ref(), w.as_ref()).unwrap().unwrap();
        let exact = 2.0 / (1.0 - 0.81);
        assert!((x[(0, 0)] - exact).abs() < 1e-13 * exact, "{} vs {exact}", x[(0, 0)]);
    }

    #[test]
    fn dense_stable_six_by_six_has_tiny_residual() {
        let f = stable_matrix(6, 0.95);
        let g = Mat::from_fn(6, 2, |i, j| ((i + 2 * j) as f64).cos());
        let w = &g * g.transpose();
        let x = discrete_lyapunov(f.as_ref(), w.as_ref()).unwrap().unwrap();
        let res = lyapunov_residual(f.as_ref(), w.as_ref(), x.as_ref());
        assert!(res < 1e-12, "residual {res:e}");
        // The solution is a covariance: symmetric, positive semidefinite.
        assert_eq!(x, x.transpose().to_owned());
        let min = crate::linalg::symmetric_eigenvalues(x.as_ref()).unwrap()[0];
        assert!(min > -1e-10 * x.norm_l2(), "min eigenvalue {min:e}");
    }

    #[test]
    fn non_normal_jordan_block() {
        // Strongly non-normal: ||F^k|| grows to about 30 before it decays.
        let f = Mat::from_fn(3, 3, |i, j| match j as isize - i as isize {
            0 => 0.9,
            1 => 1.0,
            _ => 0.0,
        });
        let w = Mat::<f64>::identity(3, 3);
        let x = discrete_lyapunov(f.as_ref(), w.as_ref()).unwrap().unwrap();
        let res = lyapunov_residual(f.as_ref(), w.as_ref(), x.as_ref());
        assert!(res < 1e-12, "residual {res:e}");
    }

    #[test]
    fn near_unit_spectral_radius_still_converges() {
        let f = Mat::from_fn(1, 1, |_, _| 1.0 - 1e-6);
        let w = Mat::from_fn(1, 1, |_, _| 1.0);
        let x = discrete_lyapunov(f.as_ref(), w.as_ref()).unwrap().unwrap();
        let exact = 1.0 / (1.0 - (1.0 - 1e-6f64).powi(2));
        assert!((x[(0, 0)] - exact).abs() < 1e-8 * exact, "{} vs {exact}", x[(0, 0)]);
    }

    #[test]
    fn unstable_or_marginal_has_no_stationary_solution() {
        let w = Mat::<f64>::identity(2, 2);
        let unstable = Mat::from_fn(2, 2, |i, j| if i == j { 0.5 + i as f64 * 0.7 } else { 0.1 });
        assert_eq!(discrete_lyapunov(unstable.as_ref(), w.as_ref()).unwrap(), None);
        // A rotation: both eigenvalues on the unit circle.
        let rotation = Mat::from_fn(2, 2, |i, j| match (i, j) {
            (0, 1) => -1.0,
            (1, 0) => 1.0,
            _ => 0.0,
        });
        assert_eq!(discrete_lyapunov(rotation.as_ref(), w.as_ref()).unwrap(), None);
    }

    #[test]
    fn zero_noise_gives_zero_covariance() {
        let f = stable_matrix(4, 0.5);
        let x = discrete_lyapunov(f.as_ref(), Mat::zeros(4, 4).as_ref()).unwrap().unwrap();
        assert_eq!(x.norm_l2(), 0.0);
    }

    #[test]
    fn bad_input_is_an_error() {
        let f = Mat::<f64>::identity(2, 3);
        let w = Mat::<f64>::identity(2, 2);
        assert!(matches!(discrete_lyapunov(f.as_ref(), w.as_ref()), Err(Error::Shape { name, .. }) if name == "F"));
        let f = Mat::from_fn(2, 2, |i, j| if i == j { 0.5 } else { 0.0 });
        let w3 = Mat::<f64>::identity(3, 3);
        assert!(matches!(discrete_lyapunov(f.as_ref(), w3.as_ref()), Err(Error::Shape { name, .. }) if name == "W"));
        let mut bad = f.clone();
        bad[(1, 0)] = f64::NAN;
        assert!(
            matches!(discrete_lyapunov(bad.as_ref(), w.as_ref()), Err(Error::NonFinite { name, .. }) if name == "F")
        );
        let asym = Mat::from_fn(2, 2, |i, j| if i == 0 && j == 1 { 1.0 } else { 0.0 });
        assert!(matches!(discrete_lyapunov(f.as_ref(), asym.as_ref()), Err(Error::NotSymmetric { .. })));
        assert_eq!(lyapunov_residual(f.as_ref(), w3.as_ref(), w.as_ref()), f64::INFINITY);
    }
}
