//! Seeded simulation of the innovations form (2) and the noise form (1) from `x_0 = 0`.
//!
//! Noise is drawn as `e_k = L_R n_k` with `L_R` the Cholesky factor of `R` (or of the joint
//! covariance `[[Q, S], [S', R]]` in noise form) and `n_k` standard normal from a
//! `ChaCha`-based `StdRng` seeded with the caller's seed. The inner loop does not allocate.
//! The simulator runs for any `A`, also when `rho(A) >= 1` (finite horizons), but a
//! trajectory that leaves the finite numbers stops with [`Error::Diverged`], naming the
//! step and `rho(A)`; whether an unstable system may be simulated at all is the front ends'
//! policy (`[system] allow_unstable`). The output's size is checked against the memory
//! budget ([`crate::budget`]) before it is allocated.
//!
//! With a measured input `u` (`T x m_u`, row k is `u_k`) the model's `B u_k` and `D u_k` are
//! added to the state and output equations ([`simulate_with_inputs`]). The noise is drawn
//! from the same stream in the same order as without an input, so for a seed the trajectory
//! is the output-only one plus the input's deterministic response.

use faer::{Mat, MatRef};
use rand::rngs::StdRng;
use rand::SeedableRng;
use rand_distr::{Distribution, StandardNormal};

use crate::budget::check_trajectory;
use crate::error::{Error, Result};
use crate::linalg::{spectral_radius, symmetric_eigenvalues, symmetrize};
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
/// One step is one product of the row-major `(m + n) x (n + q)` matrix `[[C, D], [A, B]]`
/// with `[x_k; w_k]`, each row summed in index order (the `C x` or `A x` terms, then the
/// `D w` or `B w` terms), exactly as separate products `C x_k + D w_k` and `A x_k + B w_k`
/// summed term by term: the trajectory of a seed does not depend on how it is computed.
/// Rows of up to [`MAX_FIXED_WIDTH`] entries run through a copy of the loop compiled for
/// their length, which unrolls it.
fn run(
    a: MatRef<'_, f64>,
    c: MatRef<'_, f64>,
    b: MatRef<'_, f64>,
    d: MatRef<'_, f64>,
    samples: usize,
    seed: u64,
    keep_states: bool,
) -> Result<Trajectory> {
    let (n, m, q) = (a.nrows(), c.nrows(), b.ncols());
    let width = n + q;
    let mut step = Vec::with_capacity((m + n) * width);
    for (left, right) in [(c, d), (a, b)] {
        for i in 0..left.nrows() {
            step.extend((0..n).map(|j| left[(i, j)]));
            step.extend((0..q).map(|j| right[(i, j)]));
        }
    }
    let mut sim = Stepper { n, m, step, rng: StdRng::seed_from_u64(seed) };
    let mut outputs = Mat::zeros(samples, m);
    let mut states = keep_states.then(|| Mat::zeros(samples, n));
    let finished = match width {
        1 => sim.run::<1>(&mut outputs, states.as_mut()),
        2 => sim.run::<2>(&mut outputs, states.as_mut()),
        3 => sim.run::<3>(&mut outputs, states.as_mut()),
        4 => sim.run::<4>(&mut outputs, states.as_mut()),
        5 => sim.run::<5>(&mut outputs, states.as_mut()),
        6 => sim.run::<6>(&mut outputs, states.as_mut()),
        7 => sim.run::<7>(&mut outputs, states.as_mut()),
        8 => sim.run::<8>(&mut outputs, states.as_mut()),
        _ => sim.run_any_width(&mut outputs, states.as_mut()),
    };
    match finished {
        Ok(()) => Ok(Trajectory { outputs, states }),
        Err(step) => Err(Error::Diverged { name: "A".into(), step, rho: spectral_radius(a)? }),
    }
}

/// Longest row `n + q` of `[[C, D], [A, B]]` with a loop compiled for its length.
const MAX_FIXED_WIDTH: usize = 8;

/// The state of [`run`]: the step matrix `[[C, D], [A, B]]` (row-major) and the generator.
struct Stepper {
    n: usize,
    m: usize,
    step: Vec<f64>,
    rng: StdRng,
}

impl Stepper {
    /// The loop for rows of `W = n + q` entries; `Err(k)` when step `k` is not finite.
    fn run<const W: usize>(
        &mut self,
        outputs: &mut Mat<f64>,
        mut states: Option<&mut Mat<f64>>,
    ) -> std::result::Result<(), usize> {
        debug_assert!(W <= MAX_FIXED_WIDTH && self.step.len() % W == 0);
        let (n, m) = (self.n, self.m);
        let rows: Vec<[f64; W]> = self.step.chunks_exact(W).map(|r| r.try_into().expect("a row of W")).collect();
        let mut v = [0.0; W];
        let mut out = vec![0.0; m + n];
        for k in 0..outputs.nrows() {
            for wi in v[n..].iter_mut() {
                *wi = StandardNormal.sample(&mut self.rng);
            }
            if let Some(s) = states.as_mut() {
                for i in 0..n {
                    s[(k, i)] = v[i];
                }
            }
            for (o, row) in out.iter_mut().zip(&rows) {
                let mut acc = 0.0;
                for j in 0..W {
                    acc += row[j] * v[j];
                }
                *o = acc;
            }
            if !out.iter().all(|x| x.is_finite()) {
                return Err(k);
            }
            for i in 0..m {
                outputs[(k, i)] = out[i];
            }
            v[..n].copy_from_slice(&out[m..]);
        }
        Ok(())
    }

    /// The loop for rows of any length; `Err(k)` when step `k` is not finite.
    fn run_any_width(
        &mut self,
        outputs: &mut Mat<f64>,
        mut states: Option<&mut Mat<f64>>,
    ) -> std::result::Result<(), usize> {
        let (n, m) = (self.n, self.m);
        let width = self.step.len() / (m + n);
        let mut v = vec![0.0; width];
        let mut out = vec![0.0; m + n];
        for k in 0..outputs.nrows() {
            for wi in v[n..].iter_mut() {
                *wi = StandardNormal.sample(&mut self.rng);
            }
            if let Some(s) = states.as_mut() {
                for i in 0..n {
                    s[(k, i)] = v[i];
                }
            }
            for (o, row) in out.iter_mut().zip(self.step.chunks_exact(width)) {
                let mut acc = 0.0;
                for (g, x) in row.iter().zip(&v) {
                    acc += g * x;
                }
                *o = acc;
            }
            if !out.iter().all(|x| x.is_finite()) {
                return Err(k);
            }
            for i in 0..m {
                outputs[(k, i)] = out[i];
            }
            v[..n].copy_from_slice(&out[m..]);
        }
        Ok(())
    }
}

/// Simulates the innovations form (2) for `samples` steps from `x_0 = 0`:
/// `e_k ~ N(0, R)`, `x_{k+1} = A x_k + K e_k`, `y_k = C x_k + e_k`.
pub fn simulate_innovations(
    model: &InnovationsModel,
    samples: usize,
    seed: u64,
    keep_states: bool,
) -> Result<Trajectory> {
    check_trajectory(samples, model.m() + if keep_states { model.n() } else { 0 }, "samples")?;
    let l = psd_factor("R", model.r())?;
    let b = model.k() * &l;
    run(model.a(), model.c(), b.as_ref(), l.as_ref(), samples, seed, keep_states)
}

/// Simulates the noise form (1) for `samples` steps from `z_0 = 0`:
/// `[w; v] ~ N(0, [[Q, S], [S', R]])`. The states returned are the `z_k`.
pub fn simulate_noise(model: &NoiseModel, samples: usize, seed: u64, keep_states: bool) -> Result<Trajectory> {
    check_trajectory(samples, model.m() + if keep_states { model.n() } else { 0 }, "samples")?;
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
    run(model.a(), model.c(), b.as_ref(), d.as_ref(), samples, seed, keep_states)
}

/// Simulates either form (see [`simulate_innovations`], [`simulate_noise`]).
pub fn simulate(model: &SystemModel, samples: usize, seed: u64, keep_states: bool) -> Result<Trajectory> {
    match model {
        SystemModel::Innovations(m) => simulate_innovations(m, samples, seed, keep_states),
        SystemModel::Noise(m) => simulate_noise(m, samples, seed, keep_states),
    }
}

/// The noise factors `(G, H)` with `x+ = A x + G n`, `y = C x + H n`, `n ~ N(0, I)`, of either
/// form, as [`simulate_innovations`] and [`simulate_noise`] draw them.
fn noise_factors(model: &SystemModel) -> Result<(Mat<f64>, Mat<f64>)> {
    match model {
        SystemModel::Innovations(m) => {
            let l = psd_factor("R", m.r())?;
            Ok((m.k() * &l, l))
        }
        SystemModel::Noise(model) => {
            let (n, m) = (model.n(), model.m());
            let joint = Mat::from_fn(n + m, n + m, |i, j| match (i < n, j < n) {
                (true, true) => model.q()[(i, j)],
                (true, false) => model.s()[(i, j - n)],
                (false, true) => model.s()[(j, i - n)],
                (false, false) => model.r()[(i - n, j - n)],
            });
            let l = psd_factor("[[Q, S], [S', R]]", joint.as_ref())?;
            Ok((l.as_ref().subrows(0, n).to_owned(), l.as_ref().subrows(n, m).to_owned()))
        }
    }
}

/// Simulates either form driven by a measured input `u` (`T x m_u`, `T = u.nrows()` steps):
/// `x_{k+1} = A x_k + B u_k + G n_k`, `y_k = C x_k + D u_k + H n_k` from `x_0 = 0`, with the
/// noise of [`simulate`] (same seed, same draws).
///
/// Errors: `u` must have the model's `m_u` columns and finite entries.
pub fn simulate_with_inputs(
    model: &SystemModel,
    u: MatRef<'_, f64>,
    seed: u64,
    keep_states: bool,
) -> Result<Trajectory> {
    let (a, b, c, d) = match model {
        SystemModel::Innovations(m) => (m.a(), m.b(), m.c(), m.d()),
        SystemModel::Noise(m) => (m.a(), m.b(), m.c(), m.d()),
    };
    let (n, m, mu) = (a.nrows(), c.nrows(), b.ncols());
    if u.ncols() != mu {
        return Err(Error::Shape {
            name: "u".into(),
            expected: format!("T x {mu} (one column per input of the model)"),
            got: format!("{} x {}", u.nrows(), u.ncols()),
        });
    }
    crate::linalg::check_finite("u", u)?;
    let samples = u.nrows();
    check_trajectory(samples, m + if keep_states { n } else { 0 }, "samples")?;
    let (g, h) = noise_factors(model)?;
    let q = g.ncols();
    let mut rng = StdRng::seed_from_u64(seed);
    let mut outputs = Mat::zeros(samples, m);
    let mut states = keep_states.then(|| Mat::zeros(samples, n));
    let (mut x, mut next, mut w) = (vec![0.0; n], vec![0.0; n], vec![0.0; q]);
    for k in 0..samples {
        for wi in w.iter_mut() {
            *wi = StandardNormal.sample(&mut rng);
        }
        if let Some(s) = states.as_mut() {
            for i in 0..n {
                s[(k, i)] = x[i];
            }
        }
        for i in 0..m {
            let mut acc = 0.0;
            for j in 0..n {
                acc += c[(i, j)] * x[j];
            }
            for j in 0..q {
                acc += h[(i, j)] * w[j];
            }
            for j in 0..mu {
                acc += d[(i, j)] * u[(k, j)];
            }
            outputs[(k, i)] = acc;
        }
        for i in 0..n {
            let mut acc = 0.0;
            for j in 0..n {
                acc += a[(i, j)] * x[j];
            }
            for j in 0..q {
                acc += g[(i, j)] * w[j];
            }
            for j in 0..mu {
                acc += b[(i, j)] * u[(k, j)];
            }
            next[i] = acc;
        }
        if !next.iter().chain(outputs.row(k).iter()).all(|v| v.is_finite()) {
            return Err(Error::Diverged { name: "A".into(), step: k, rho: spectral_radius(a)? });
        }
        std::mem::swap(&mut x, &mut next);
    }
    Ok(Trajectory { outputs, states })
}

/// The seed of an input drawn for a simulation seeded with `seed`: a different stream from
/// the noise's (drawing both from one seed would make the input equal to the noise).
pub fn input_seed(seed: u64) -> u64 {
    // SplitMix64's finaliser of seed + a fixed odd constant: a bijection of the seeds.
    let mut z = seed.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// White Gaussian input `u_k ~ N(0, covariance)` for `samples` steps (`T x m_u`).
pub fn white_input(covariance: MatRef<'_, f64>, samples: usize, seed: u64) -> Result<Mat<f64>> {
    let mu = covariance.nrows();
    crate::linalg::check_shape("covariance", covariance, mu, mu, "m_u x m_u")?;
    crate::linalg::check_finite("covariance", covariance)?;
    crate::linalg::check_symmetric("covariance", covariance)?;
    check_trajectory(samples, mu, "samples")?;
    let l = psd_factor("covariance", covariance)?;
    let mut rng = StdRng::seed_from_u64(seed);
    let mut n = vec![0.0; mu];
    let mut u = Mat::zeros(samples, mu);
    for k in 0..samples {
        for v in n.iter_mut() {
            *v = StandardNormal.sample(&mut rng);
        }
        for i in 0..mu {
            u[(k, i)] = (0..mu).map(|j| l[(i, j)] * n[j]).sum();
        }
    }
    Ok(u)
}

/// A pseudo-random binary sequence: each of `columns` inputs `+amplitude` or `-amplitude`
/// with probability 1/2, redrawn every `period` samples.
pub fn prbs_input(amplitude: f64, period: usize, columns: usize, samples: usize, seed: u64) -> Result<Mat<f64>> {
    check_prbs(amplitude, period, columns, samples)?;
    Ok(binary_levels(amplitude, period, columns, samples, 0, &mut StdRng::seed_from_u64(seed)))
}

/// A stationary PRBS: [`prbs_input`]'s sequence with a uniformly random phase, so that the
/// first clock edge falls at a uniform sample in `0..period` (the first level lasts `1..=period`
/// samples). The phase is the first draw of the seed's stream, the levels the next ones.
/// Each column's autocovariance is then `amplitude^2 (1 - |tau|/period)` for `|tau| < period`
/// and 0 beyond, at every `k` ([`crate::evaluate::prbs`]); [`prbs_input`] (what
/// `kfsc simulate` draws) starts every level at a multiple of `period`, so its covariance
/// depends on `k mod period`.
pub fn stationary_prbs_input(
    amplitude: f64,
    period: usize,
    columns: usize,
    samples: usize,
    seed: u64,
) -> Result<Mat<f64>> {
    use rand::Rng;
    check_prbs(amplitude, period, columns, samples)?;
    let mut rng = StdRng::seed_from_u64(seed);
    let phase = rng.random_range(0..period);
    Ok(binary_levels(amplitude, period, columns, samples, phase, &mut rng))
}

fn check_prbs(amplitude: f64, period: usize, columns: usize, samples: usize) -> Result<()> {
    if !(amplitude.is_finite() && amplitude > 0.0) {
        return Err(Error::invalid("amplitude", amplitude, "a finite number > 0"));
    }
    if period == 0 {
        return Err(Error::invalid("period", period, "a whole number of samples >= 1"));
    }
    if columns == 0 {
        return Err(Error::invalid("columns", columns, "at least 1 input column"));
    }
    check_trajectory(samples, columns, "samples")
}

/// The levels: sample `k` lies in the level of index `floor((k + phase) / period)`, each
/// level's `columns` signs drawn from `rng` when it starts (at `k = 0` and at each edge).
fn binary_levels(
    amplitude: f64,
    period: usize,
    columns: usize,
    samples: usize,
    phase: usize,
    rng: &mut StdRng,
) -> Mat<f64> {
    use rand::Rng;
    let mut level = vec![amplitude; columns];
    let mut u = Mat::zeros(samples, columns);
    for k in 0..samples {
        if k == 0 || (k + phase) % period == 0 {
            for l in level.iter_mut() {
                *l = if rng.random::<bool>() { amplitude } else { -amplitude };
            }
        }
        for (j, l) in level.iter().enumerate() {
            u[(k, j)] = *l;
        }
    }
    u
}

#[cfg(test)]
mod tests {
    use super::*;
    use faer::mat;

    #[test]
    fn absurd_lengths_are_errors() {
        let m =
            InnovationsModel::new(faer::mat![[0.5]], faer::mat![[1.0]], faer::mat![[0.3]], faer::mat![[2.0]]).unwrap();
        assert!(matches!(simulate_innovations(&m, 1 << 62, 0, false), Err(Error::OverBudget { .. })));
    }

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

    /// The loop as first written (separate `C x + D w` and `A x + B w`, summed term by term):
    /// the trajectory of a seed must not depend on how [`run`] computes it.
    fn reference_run(
        a: MatRef<'_, f64>,
        c: MatRef<'_, f64>,
        b: MatRef<'_, f64>,
        d: MatRef<'_, f64>,
        samples: usize,
        seed: u64,
    ) -> (Mat<f64>, Mat<f64>) {
        let (n, m, q) = (a.nrows(), c.nrows(), b.ncols());
        let mut rng = StdRng::seed_from_u64(seed);
        let (mut y, mut states) = (Mat::zeros(samples, m), Mat::zeros(samples, n));
        let (mut x, mut w) = (vec![0.0; n], vec![0.0; q]);
        for k in 0..samples {
            for wi in w.iter_mut() {
                *wi = StandardNormal.sample(&mut rng);
            }
            for i in 0..n {
                states[(k, i)] = x[i];
            }
            for i in 0..m {
                let mut acc = 0.0;
                for j in 0..n {
                    acc += c[(i, j)] * x[j];
                }
                for j in 0..q {
                    acc += d[(i, j)] * w[j];
                }
                y[(k, i)] = acc;
            }
            let mut next = vec![0.0; n];
            for i in 0..n {
                let mut acc = 0.0;
                for j in 0..n {
                    acc += a[(i, j)] * x[j];
                }
                for j in 0..q {
                    acc += b[(i, j)] * w[j];
                }
                next[i] = acc;
            }
            x = next;
        }
        (y, states)
    }

    #[test]
    fn trajectories_are_those_of_the_term_by_term_loop() {
        // Widths n + q from 2 to 11: the loops compiled per width and the general one.
        for (n, m, q) in [(1, 1, 1), (3, 1, 1), (3, 2, 5), (4, 2, 4), (6, 3, 5), (2, 2, 2)] {
            let a = Mat::from_fn(n, n, |i, j| 0.3 * ((i * 5 + j * 3 + 1) as f64).sin());
            let c = Mat::from_fn(m, n, |i, j| ((i * 2 + j + 1) as f64).cos());
            let b = Mat::from_fn(n, q, |i, j| 0.7 * ((i + 3 * j + 2) as f64).sin());
            let d = Mat::from_fn(m, q, |i, j| ((2 * i + j) as f64 * 0.9).cos());
            for seed in [0, 3, 99] {
                let got = run(a.as_ref(), c.as_ref(), b.as_ref(), d.as_ref(), 500, seed, true).unwrap();
                let (y, x) = reference_run(a.as_ref(), c.as_ref(), b.as_ref(), d.as_ref(), 500, seed);
                assert!(got.outputs == y && got.states == Some(x), "n = {n}, m = {m}, q = {q}, seed {seed}");
            }
        }
    }

    #[test]
    fn an_input_adds_its_deterministic_response_to_the_same_noise() {
        // x+ = 0.5 x + 2 u + 0.3 e, y = x + 0.7 u + e: y minus the output-only trajectory of the
        // seed is the input's response through (A, B, C, D) from x_0 = 0.
        let base = InnovationsModel::new(mat![[0.5]], mat![[1.0]], mat![[0.3]], mat![[2.0]]).unwrap();
        let with = base.clone().with_inputs(mat![[2.0]], mat![[0.7]]).unwrap();
        let u = Mat::from_fn(300, 1, |k, _| ((k * k) as f64 * 0.1).sin());
        let got = simulate_with_inputs(&SystemModel::Innovations(with), u.as_ref(), 4, true).unwrap();
        let noise = simulate_innovations(&base, 300, 4, true).unwrap();
        let mut x = 0.0;
        for k in 0..300 {
            let y = x + 0.7 * u[(k, 0)];
            assert!((got.outputs[(k, 0)] - noise.outputs[(k, 0)] - y).abs() < 1e-12, "step {k}");
            x = 0.5 * x + 2.0 * u[(k, 0)];
        }
        // Without inputs (m_u = 0) it is the output-only simulator, draw for draw.
        let empty = Mat::<f64>::zeros(300, 0);
        let same = simulate_with_inputs(&SystemModel::Innovations(base), empty.as_ref(), 4, false).unwrap();
        let diff = (&same.outputs - &noise.outputs).norm_max();
        assert!(diff < 1e-12, "{diff:e}");
    }

    #[test]
    fn the_random_phase_prbs_is_stationary() {
        // Over 20 000 seeds, E[u_k u_{k+tau}] at k = 0, 1, 2 is 4 (1 - tau/3) for tau < 3 and
        // 0 beyond, at every k (the fixed-phase PRBS has 4 at k = 0, tau = 2, and 0 at k = 2,
        // tau = 1). Standard error of each average: 4 / sqrt(20 000) = 0.03; bound 0.15.
        let draws = 20_000;
        let mut sums = [[0.0; 4]; 3];
        for seed in 0..draws {
            let u = stationary_prbs_input(2.0, 3, 1, 8, seed).unwrap();
            assert!(u.col(0).iter().all(|v| v.abs() == 2.0));
            for (k, row) in sums.iter_mut().enumerate() {
                for (tau, s) in row.iter_mut().enumerate() {
                    *s += u[(k, 0)] * u[(k + tau, 0)];
                }
            }
        }
        for row in sums {
            for (tau, s) in row.iter().enumerate() {
                let expected = if tau < 3 { 4.0 * (1.0 - tau as f64 / 3.0) } else { 0.0 };
                assert!((s / draws as f64 - expected).abs() < 0.15, "tau {tau}: {} vs {expected}", s / draws as f64);
            }
        }
        assert!(matches!(stationary_prbs_input(1.0, 0, 1, 10, 0), Err(Error::InvalidOption { .. })));
    }

    #[test]
    fn generated_inputs_have_their_statistics() {
        let cov = mat![[4.0, 1.0], [1.0, 2.0]];
        let u = white_input(cov.as_ref(), 200_000, input_seed(1)).unwrap();
        let sample = u.transpose() * &u * (1.0 / 200_000.0);
        // Standard error of a sample covariance entry: about sqrt(2 * 16 / 2e5) = 0.013.
        assert!((&sample - &cov).norm_max() < 0.06, "{sample:?}");
        let p = prbs_input(0.5, 3, 2, 3000, 7).unwrap();
        assert!(p.col(0).iter().chain(p.col(1).iter()).all(|v| v.abs() == 0.5));
        assert!((0..3000).all(|k| k % 3 == 0 || p[(k, 0)] == p[(k - 1, 0)]));
        assert!(p.col(0).iter().sum::<f64>().abs() < 0.5 * 0.1 * 3000.0);
        assert!(matches!(prbs_input(1.0, 0, 1, 10, 0), Err(Error::InvalidOption { .. })));
        assert_ne!(input_seed(3), 3);
    }

    #[test]
    fn inputs_of_the_wrong_width_or_not_finite_are_named() {
        let m = InnovationsModel::new(mat![[0.5]], mat![[1.0]], mat![[0.3]], mat![[2.0]])
            .unwrap()
            .with_inputs(mat![[1.0]], mat![[0.0]])
            .unwrap();
        let sys = SystemModel::Innovations(m);
        let e = simulate_with_inputs(&sys, Mat::<f64>::zeros(10, 2).as_ref(), 0, false).unwrap_err();
        assert!(matches!(&e, Error::Shape { name, .. } if name == "u"), "{e}");
        let mut u = Mat::<f64>::zeros(10, 1);
        u[(3, 0)] = f64::NAN;
        let e = simulate_with_inputs(&sys, u.as_ref(), 0, false).unwrap_err();
        assert!(matches!(&e, Error::NonFinite { name, .. } if name == "u"), "{e}");
    }

    #[test]
    fn unstable_systems_still_simulate() {
        let m = InnovationsModel::new(mat![[1.01]], mat![[1.0]], mat![[1.0]], mat![[1.0]]).unwrap();
        let t = simulate_innovations(&m, 100, 1, false).unwrap();
        assert!(t.outputs.col(0).iter().all(|v| v.is_finite()));
    }

    #[test]
    fn a_diverging_simulation_names_the_step_and_rho() {
        // x_k grows like 10^k: past f64's range (1.8e308) near step 308.
        let m = InnovationsModel::new(mat![[10.0]], mat![[1.0]], mat![[1.0]], mat![[1.0]]).unwrap();
        match simulate_innovations(&m, 2000, 1, false) {
            Err(Error::Diverged { step, rho, .. }) => {
                assert!((300..320).contains(&step), "step {step}");
                assert!((rho - 10.0).abs() < 1e-12);
            }
            other => panic!("expected a divergence, got {other:?}"),
        }
    }
}
