//! Seeded simulation of the innovations form (2) and the noise form (1) from `x_0 = 0`.
//!
//! Noise is drawn as `e_k = L_R n_k` with `L_R` the Cholesky factor of `R` (or of the joint
//! covariance `[[Q, S], [S', R]]` in noise form) and `n_k` standard normal from a
//! `ChaCha`-based `StdRng` seeded with the caller's seed. The inner loop does not allocate.
//! The simulator runs for any `A`, also when `rho(A) >= 1` (finite horizons).

use faer::{Mat, MatRef};
use rand::rngs::StdRng;
use rand::SeedableRng;
use rand_distr::{Distribution, StandardNormal};

use crate::error::{Error, Result};
use crate::linalg::{symmetric_eigenvalues, symmetrize};
use crate::model::{InnovationsModel, NoiseModel, SystemModel};

/// A simulated trajectory: outputs `y` (`T x m`, row k is `y_k`) and, on request, the
/// states (`T x n`, row k is `x_k`, the state *before* the update at step k).
#[derive(Debug, Clone)]
pub struct Trajectory {
    /// Outputs, one row per time step.
    pub outputs: Mat<f64>,
    /// States, one row per time step, when asked for.
    pub states: Option<Mat<f64>>,
}

/// Lower-triangular square root `L` with `L L' = M` of a symmetric PSD matrix, through
/// the symmetric eigendecomposition (so singular `Q` is fine), returned as `L` with
/// `L L' = M` (not necessarily triangular).
fn psd_factor(name: &str, m: MatRef<'_, f64>) -> Result<Mat<f64>> {
    let m = symmetrize(m);
    let ev = symmetric_eigenvalues(m.as_ref())?;
    let max = ev.last().copied().unwrap_or(0.0);
    if ev.first().copied().unwrap_or(0.0) < -1e-10 * max.max(1.0) {
        return Err(Error::NotPositiveSemidefinite { name: name.into(), min_eigenvalue: ev[0] });
    }
    let evd = m
        .self_adjoint_eigen(faer::Side::Lower)
        .map_err(|_| Error::Decomposition { what: "symmetric eigendecomposition".into() })?;
    let s = evd.S().column_vector();
    let mut l = evd.U().to_owned();
    for j in 0..l.ncols() {
        let f = s[j].max(0.0).sqrt();
        for i in 0..l.nrows() {
            l[(i, j)] *= f;
        }
    }
    Ok(l)
}

/// Core loop: `x_{k+1} = A x_k + B w_k`, `y_k = C x_k + D w_k`, `w_k = L n_k`.
///
/// The matrices are copied into row-major slices first, so that the inner products run over
/// contiguous memory without index arithmetic; each is still summed in index order (the
/// `C x` terms, then the `D w` terms), so the trajectory is the same for a seed whatever the
/// layout of the inputs.
fn run(
    a: MatRef<'_, f64>,
    c: MatRef<'_, f64>,
    b: MatRef<'_, f64>,
    d: MatRef<'_, f64>,
    samples: usize,
    seed: u64,
    keep_states: bool,
) -> Trajectory {
    let (n, m, q) = (a.nrows(), c.nrows(), b.ncols());
    let rows = |x: MatRef<'_, f64>| -> Vec<f64> {
        (0..x.nrows()).flat_map(|i| (0..x.ncols()).map(move |j| x[(i, j)])).collect()
    };
    let (a, c, b, d) = (rows(a), rows(c), rows(b), rows(d));
    let mut rng = StdRng::seed_from_u64(seed);
    let mut outputs = Mat::zeros(samples, m);
    let mut states = keep_states.then(|| Mat::zeros(samples, n));
    let mut x = vec![0.0; n];
    let mut x_next = vec![0.0; n];
    let mut w = vec![0.0; q];
    let mut y = vec![0.0; m];
    for k in 0..samples {
        for wi in w.iter_mut() {
            *wi = StandardNormal.sample(&mut rng);
        }
        if let Some(s) = states.as_mut() {
            for i in 0..n {
                s[(k, i)] = x[i];
            }
        }
        for (i, yi) in y.iter_mut().enumerate() {
            let mut acc = 0.0;
            for (cij, xj) in c[i * n..(i + 1) * n].iter().zip(&x) {
                acc += cij * xj;
            }
            for (dij, wj) in d[i * q..(i + 1) * q].iter().zip(&w) {
                acc += dij * wj;
            }
            *yi = acc;
        }
        for (i, xi) in x_next.iter_mut().enumerate() {
            let mut acc = 0.0;
            for (aij, xj) in a[i * n..(i + 1) * n].iter().zip(&x) {
                acc += aij * xj;
            }
            for (bij, wj) in b[i * q..(i + 1) * q].iter().zip(&w) {
                acc += bij * wj;
            }
            *xi = acc;
        }
        if m == 1 {
            outputs[(k, 0)] = y[0];
        } else {
            for i in 0..m {
                outputs[(k, i)] = y[i];
            }
        }
        std::mem::swap(&mut x, &mut x_next);
    }
    Trajectory { outputs, states }
}

/// Simulates the innovations form (2) for `samples` steps from `x_0 = 0`:
/// `e_k ~ N(0, R)`, `x_{k+1} = A x_k + K e_k`, `y_k = C x_k + e_k`.
pub fn simulate_innovations(
    model: &InnovationsModel,
    samples: usize,
    seed: u64,
    keep_states: bool,
) -> Result<Trajectory> {
    let l = psd_factor("R", model.r())?;
    let b = model.k() * &l;
    Ok(run(model.a(), model.c(), b.as_ref(), l.as_ref(), samples, seed, keep_states))
}

/// Simulates the noise form (1) for `samples` steps from `z_0 = 0`:
/// `[w; v] ~ N(0, [[Q, S], [S', R]])`. The states returned are the `z_k`.
pub fn simulate_noise(model: &NoiseModel, samples: usize, seed: u64, keep_states: bool) -> Result<Trajectory> {
    let (n, m) = (model.a().nrows(), model.c().nrows());
    let joint = Mat::from_fn(n + m, n + m, |i, j| match (i < n, j < n) {
        (true, true) => model.q()[(i, j)],
        (true, false) => model.s()[(i, j - n)],
        (false, true) => model.s()[(j, i - n)],
        (false, false) => model.r()[(i - n, j - n)],
    });
    let l = psd_factor("[[Q, S], [S', R]]", joint.as_ref())?;
    let b = l.as_ref().subrows(0, n).to_owned();
    let d = l.as_ref().subrows(n, m).to_owned();
    Ok(run(model.a(), model.c(), b.as_ref(), d.as_ref(), samples, seed, keep_states))
}

/// Simulates either form (see [`simulate_innovations`], [`simulate_noise`]).
pub fn simulate(model: &SystemModel, samples: usize, seed: u64, keep_states: bool) -> Result<Trajectory> {
    match model {
        SystemModel::Innovations(m) => simulate_innovations(m, samples, seed, keep_states),
        SystemModel::Noise(m) => simulate_noise(m, samples, seed, keep_states),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use faer::mat;

    #[test]
    fn same_seed_same_trajectory_and_sample_covariance_matches() {
        let m = InnovationsModel::new(mat![[0.5]], mat![[1.0]], mat![[0.3]], mat![[2.0]]).unwrap();
        let t1 = simulate_innovations(&m, 200_000, 7, true).unwrap();
        let t2 = simulate_innovations(&m, 200_000, 7, false).unwrap();
        assert_eq!(t1.outputs, t2.outputs);
        // Stationary output variance: C^2 Gamma + R with Gamma = K^2 R / (1 - A^2).
        let gamma = 0.09 * 2.0 / (1.0 - 0.25);
        let expected = gamma + 2.0;
        let y = t1.outputs.col(0);
        let var: f64 = (0..y.nrows()).map(|k| y[k] * y[k]).sum::<f64>() / y.nrows() as f64;
        // Standard error of a variance estimate of a short-memory process: about 1%.
        assert!((var - expected).abs() < 0.03 * expected, "var {var} vs {expected}");
        // y_k - C x_k is the innovation; its variance is R.
        let x = t1.states.unwrap();
        let e: f64 = (0..y.nrows()).map(|k| (y[k] - x[(k, 0)]).powi(2)).sum::<f64>() / y.nrows() as f64;
        assert!((e - 2.0).abs() < 0.03 * 2.0, "innovation variance {e}");
    }

    #[test]
    fn unstable_systems_still_simulate() {
        let m = InnovationsModel::new(mat![[1.01]], mat![[1.0]], mat![[1.0]], mat![[1.0]]).unwrap();
        let t = simulate_innovations(&m, 100, 1, false).unwrap();
        assert!(t.outputs.col(0).iter().all(|v| v.is_finite()));
    }
}
