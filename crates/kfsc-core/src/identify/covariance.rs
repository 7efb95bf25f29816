//! The covariance route for `K, R`: noise covariances from the residuals of an estimated
//! state sequence, then the regular Riccati equation (4), as N4SID does.
//!
//! The realisation of Algorithm 1 estimates the state as `x^_k = K^_p Y-_k` (26). Over the
//! windows `z_k = [y_{k-p}; ...; y_{k-1}; y_k]` (`m (p + 1)` rows) both `x^_k` and
//! `x^_{k+1} = K^_p [y_{k-p+1}; ...; y_k]` are linear in `z_k`:
//!
//! ```text
//! x^_k = L_x z_k,   x^_{k+1} = L_+ z_k,   y_k = L_y z_k,
//! L_x = [K^_p, 0],  L_+ = [0, K^_p],      L_y = [0, ..., 0, I_m]
//! ```
//!
//! `A, C` are the least-squares regression of `[x^_{k+1}; y_k]` on `x^_k`, and the residuals
//! `[w_k; v_k] = M z_k` with `M = [L_+; L_y] - [A; C] L_x` give
//!
//! ```text
//! [A; C] = [L_+; L_y] Sigma L_x' (L_x Sigma L_x')^{-1}
//! [[Q, S], [S', R]] = (1/N) sum [w_k; v_k][w_k; v_k]' = (M L)(M L)',   Sigma = L L'
//! ```
//!
//! with `Sigma = (1/N) sum z_k z_k'`, the leading `m (p + 1)` block of the joint covariance
//! of Algorithm 1. A Gram matrix of `M L`, the joint noise covariance is positive
//! semidefinite by construction, so the Riccati equation (4) with these `Q, S, R` is the
//! regular filtering equation (not the singular one of the certainty-equivalent path,
//! where `Q - S R^{-1} S' = 0`), and its stabilizing solution gives the innovations-form gain
//! `K = (A P C' + S)(C P C' + R)^{-1}` and innovation covariance `C P C' + R`.

use faer::linalg::solvers::Solve;
use faer::{Mat, MatRef};

use crate::error::{Error, Result};
use crate::linalg::{symmetric_eigenvalues, symmetrize};
use crate::riccati::dare;

/// The noise-form covariances `cov([w; v]) = [[Q, S], [S', R]]` of the state and output
/// equations' residuals (the covariance route).
#[derive(Debug, Clone, PartialEq)]
pub struct NoiseCovariances {
    /// `Q = (1/N) sum w_k w_k'` (`n x n`), the state equation's residual covariance.
    pub q: Mat<f64>,
    /// `S = (1/N) sum w_k v_k'` (`n x m`).
    pub s: Mat<f64>,
    /// `R = (1/N) sum v_k v_k'` (`m x m`), the output equation's residual covariance.
    pub r: Mat<f64>,
    /// The smallest eigenvalue of `[[Q, S], [S', R]]` (non-negative up to rounding).
    pub min_eigenvalue: f64,
}

impl NoiseCovariances {
    /// From the joint covariance `[[Q, S], [S', R]]` (symmetric, `n` states first).
    pub(crate) fn from_joint(joint: MatRef<'_, f64>, n: usize) -> Result<Self> {
        let m = joint.nrows() - n;
        Ok(Self {
            q: joint.submatrix(0, 0, n, n).to_owned(),
            s: joint.submatrix(0, n, n, m).to_owned(),
            r: joint.submatrix(n, n, m, m).to_owned(),
            min_eigenvalue: symmetric_eigenvalues(joint)?.first().copied().unwrap_or(0.0),
        })
    }

    /// The joint covariance `[[Q, S], [S', R]]`.
    pub(crate) fn joint(&self) -> Mat<f64> {
        let (n, m) = (self.q.nrows(), self.r.nrows());
        Mat::from_fn(n + m, n + m, |i, j| match (i < n, j < n) {
            (true, true) => self.q[(i, j)],
            (true, false) => self.s[(i, j - n)],
            (false, true) => self.s[(j, i - n)],
            (false, false) => self.r[(i - n, j - n)],
        })
    }
}

/// What the covariance route returns: the regressed `A, C`, the noise covariances, and the
/// innovations-form gain and covariance of the Riccati equation (4) on them.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct CovarianceRoute {
    pub a: Mat<f64>,
    pub c: Mat<f64>,
    pub k: Mat<f64>,
    pub r: Mat<f64>,
    pub noise: NoiseCovariances,
}

/// The covariance route from the Cholesky factor `L` of `Sigma` (the normalised covariance of
/// the windows `[Y-_k; y_k]`, `m (p + 1)` square) and the state estimator `K^_p` (`n x m p`).
pub(crate) fn covariance_route(window_factor: MatRef<'_, f64>, k_p: MatRef<'_, f64>) -> Result<CovarianceRoute> {
    let (n, mp) = (k_p.nrows(), k_p.ncols());
    let m = window_factor.nrows() - mp;
    let width = mp + m;
    // The rows of L_x L, L_+ L and L_y L.
    let lx = k_p * window_factor.subrows(0, mp);
    let lplus = k_p * window_factor.subrows(m, mp);
    let ly = window_factor.subrows(mp, m).to_owned();
    // The normal equations of the regression, through the factor: Sigma_x = (L_x L)(L_x L)'.
    let sigma_x = symmetrize((&lx * lx.transpose()).as_ref());
    let target = Mat::from_fn(n + m, width, |i, j| if i < n { lplus[(i, j)] } else { ly[(i - n, j)] });
    let cross = &target * lx.transpose();
    let llt = sigma_x.llt(faer::Side::Lower).map_err(|_| Error::SingularCovariance {
        what: "covariance of the estimated states K^_p Y-_k".into(),
        rcond: 0.0,
    })?;
    // [A; C] = cross Sigma_x^{-1}, i.e. Sigma_x [A; C]' = cross'.
    let theta_t = llt.solve(cross.transpose());
    let theta = theta_t.transpose().to_owned();
    let residual = &target - &theta * &lx;
    let joint = symmetrize((&residual * residual.transpose()).as_ref());
    let a = theta.as_ref().subrows(0, n).to_owned();
    let c = theta.as_ref().subrows(n, m).to_owned();
    let noise = NoiseCovariances::from_joint(joint.as_ref(), n)?;
    let sol = dare(a.as_ref(), c.as_ref(), noise.q.as_ref(), noise.r.as_ref(), Some(noise.s.as_ref()))?;
    Ok(CovarianceRoute { a, c, k: sol.gain, r: sol.innovation_covariance, noise })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::identify::{identify, IdentifyOptions, NoiseRoute, Order, Refine, Weighting};
    use crate::simulate::simulate_innovations;
    use crate::test_systems::paper;

    fn options(noise: NoiseRoute) -> IdentifyOptions {
        IdentifyOptions {
            order: Order::Fixed(3),
            past: 5,
            future: 5,
            weighting: Weighting::Moesp,
            noise,
            refine: Refine::None,
            balance_outputs: true,
        }
    }

    #[test]
    fn psd_noise_and_a_stabilizing_filter_on_every_trial_at_t500() {
        // The trials where Algorithm 1's A^ - K^ C^ is unstable are the tail of issue 13;
        // the covariance route must give PSD covariances and a stable predictor on all.
        let truth = paper();
        let mut unstable_alg1 = 0;
        for seed in 0..300 {
            let y = simulate_innovations(&truth, 500, 10_000 + seed, false).unwrap().outputs;
            let id = identify(&[y.as_ref()], &options(NoiseRoute::Covariance)).unwrap();
            let noise = id.noise_covariances.as_ref().expect("covariances of the covariance route");
            let scale = noise.r[(0, 0)].max(noise.q.norm_max());
            assert!(noise.min_eigenvalue >= -1e-12 * scale, "seed {seed}: min eigenvalue {:e}", noise.min_eigenvalue);
            assert!(noise.r[(0, 0)] > 0.0);
            let rho = id.model.rho_closed_loop().unwrap();
            assert!(rho < 1.0, "seed {seed}: rho(A - K C) = {rho}");
            let alg1 = identify(&[y.as_ref()], &options(NoiseRoute::Algorithm1)).unwrap();
            if alg1.model.rho_closed_loop().unwrap() >= 1.0 {
                unstable_alg1 += 1;
            }
        }
        // The test covers the hard case: some trials where Algorithm 1's own filter is unstable.
        assert!(unstable_alg1 > 0, "no trial with rho(A^ - K^ C^) >= 1 in 300");
    }

    #[test]
    fn the_gain_solves_the_regular_riccati_equation_of_the_residuals() {
        let truth = paper();
        let y = simulate_innovations(&truth, 2000, 3, false).unwrap().outputs;
        let id = identify(&[y.as_ref()], &options(NoiseRoute::Covariance)).unwrap();
        let noise = id.noise_covariances.as_ref().unwrap();
        let (a, c) = (id.model.a(), id.model.c());
        let sol = dare(a, c, noise.q.as_ref(), noise.r.as_ref(), Some(noise.s.as_ref())).unwrap();
        let p = &sol.p;
        let res = crate::riccati::riccati_residual(
            a,
            c,
            noise.q.as_ref(),
            noise.r.as_ref(),
            Some(noise.s.as_ref()),
            p.as_ref(),
        );
        assert!(res < 1e-9, "relative residual {res:e}");
        // K and R of the model are the equation's gain and innovation covariance.
        let r_e = c * p * c.transpose() + &noise.r;
        assert!((&r_e - id.model.r()).norm_max() < 1e-9 * r_e.norm_max());
        let k = (a * p * c.transpose() + &noise.s)
            * crate::linalg::solve_left(r_e.as_ref(), Mat::<f64>::identity(1, 1).as_ref());
        assert!((&k - id.model.k()).norm_max() < 1e-9 * k.norm_max());
    }

    #[test]
    fn residual_covariances_match_the_explicit_state_sequence() {
        // Independent reference: Algorithm 1 with explicit block-Hankel stacks, the states
        // x^_k = K^_p Y-_k and x^_{k+1} = K^_p Y-_{k+1} formed column by column, A, C by least
        // squares and the residuals' sample covariance. The route's model is basis-free
        // through its Markov parameters and R (an SVD's signs may differ).
        let truth = paper();
        let y = simulate_innovations(&truth, 800, 5, false).unwrap().outputs;
        let opts = options(NoiseRoute::Covariance);
        let id = identify(&[y.as_ref()], &opts).unwrap();
        let (p, f, n) = (opts.past, opts.future, 3);
        let cols = y.nrows() - p - f + 1;
        let past = Mat::from_fn(p, cols, |i, j| y[(j + i, 0)]);
        let future = Mat::from_fn(f, cols, |i, j| y[(j + p + i, 0)]);
        let scale = 1.0 / cols as f64;
        let sigma = &past * past.transpose() * scale;
        let w = crate::linalg::symmetric_function(sigma.as_ref(), "Sigma", f64::sqrt).unwrap();
        let w_inv = crate::linalg::symmetric_function(sigma.as_ref(), "Sigma", |x| 1.0 / x.sqrt()).unwrap();
        let sigma_inv = crate::linalg::symmetric_function(sigma.as_ref(), "Sigma", |x| 1.0 / x).unwrap();
        let g = &future * past.transpose() * scale * &sigma_inv;
        let svd = (&g * &w).thin_svd().unwrap();
        let s = svd.S().column_vector();
        let kp = Mat::from_fn(n, p, |i, j| s[i].sqrt() * svd.V()[(j, i)]) * &w_inv;
        let next = Mat::from_fn(p, cols, |i, j| y[(j + 1 + i, 0)]);
        let x = &kp * &past;
        let x1 = &kp * &next;
        let yk = Mat::from_fn(1, cols, |_, j| y[(j + p, 0)]);
        let target = Mat::from_fn(n + 1, cols, |i, j| if i < n { x1[(i, j)] } else { yk[(0, j)] });
        let xx_inv = crate::linalg::solve_left((&x * x.transpose()).as_ref(), Mat::<f64>::identity(n, n).as_ref());
        let theta = &target * x.transpose() * &xx_inv;
        let res = &target - &theta * &x;
        let joint = &res * res.transpose() * scale;
        let (a, c) = (theta.as_ref().subrows(0, n), theta.as_ref().subrows(n, 1));
        let q = joint.as_ref().submatrix(0, 0, n, n);
        let sc = joint.as_ref().submatrix(0, n, n, 1);
        let r = joint.as_ref().submatrix(n, n, 1, 1);
        let sol = dare(a, c, symmetrize(q).as_ref(), r, Some(sc)).unwrap();
        let want = crate::identify::markov_parameters(a, c, sol.gain.as_ref(), 10);
        let got = crate::identify::markov_parameters(id.model.a(), id.model.c(), id.model.k(), 10);
        for (i, (x, z)) in want.iter().zip(&got).enumerate() {
            assert!((x - z).norm_max() < 1e-8 * want[0].norm_max(), "Markov parameter {i}: {x:?} vs {z:?}");
        }
        let (r0, r1) = (sol.innovation_covariance[(0, 0)], id.model.r()[(0, 0)]);
        assert!((r0 - r1).abs() < 1e-9 * r0, "R {r0} vs {r1}");
    }
}
