//! Identification with measured inputs: PO-MOESP for `A, C`, least squares for `B, D`
//! (and the initial states), the covariance route for `K, R`.
//!
//! The model is `x+ = A x + B u + K e`, `y = C x + D u + e`. With `z_k = [u_k; y_k]`
//! (`q = m_u + m` entries), past and future stacks for `k = p .. p+N-1`:
//!
//! ```text
//! W-_k = [z_{k-p}; ...; z_{k-1}]   (q p),   U+_k = [u_k; ...; u_{k+f-1}],   Y+_k = [y_k; ...; y_{k+f-1}]
//! Y+_k = O_f x_k + T_f U+_k + (noise of the future),   x_k ~ linear in W-_k
//! ```
//!
//! 1. **PO-MOESP** (Verhaegen 1994): the future inputs are projected out and the past inputs
//!    and outputs are the instruments. With the normalised joint covariance `Sigma` of
//!    `[W-; U+; Y+]` and the conditional covariances given `U+`,
//!    `Sigma_{ab|u} = Sigma_ab - Sigma_au Sigma_uu^{-1} Sigma_ub`,
//!    the regression coefficient of `Y+` on `W-` with `U+` a joint regressor is
//!    `G = Sigma_{fp|u} Sigma_{pp|u}^+`, and `G W- = O_f x^` (the oblique projection).
//!    The SVD step is that of Algorithm 1 on `G W`: `W = Sigma_{pp|u}^{1/2}` (`moesp`, the
//!    weighting of PO-MOESP, whose SVD is that of the `R_32` factor of its LQ step) or
//!    `W = I` (`identity`); `O^_f = U1 S1^{1/2}`, `C^` its first block row, `A^` from shift
//!    invariance, and the state estimate `x^_k = K_p W-_k` with `K_p = O^_f^+ G`. Without
//!    inputs every formula reduces to Algorithm 1's.
//! 2. **`B, D` and `x_0`** by linear least squares given `A^, C^` (as SLICOT IB01BD): the
//!    output is linear in them,
//!    `y_k = C A^k x_0 + sum_{j<k} C A^{k-1-j} B u_j + D u_k + noise`,
//!    so one pass over the data accumulates the normal equations; each trajectory's `x_0` is
//!    eliminated by its Schur complement. `feedthrough = false` fixes `D = 0`.
//!    When `rho(A^) >= 1` those simulated regressors grow without bound, and `B, D` come
//!    instead from the **state-sequence regression** (N4SID): least squares of
//!    `x^_{k+1} - A^ x^_k` and `y_k - C^ x^_k` on `u_k`, from the window covariance (no
//!    simulation); the initial states are then those of the covariance route's predictor
//!    (`F = A - K C` stable), estimated as in step 4. [`InputReport::bd_route`] records
//!    the route.
//! 3. **`K, R`** by the covariance route ([`super::covariance`]): the residuals of the state
//!    equations `w_k = x^_{k+1} - A x^_k - B u_k`, `v_k = y_k - C x^_k - D u_k` are linear in
//!    the window `[z_{k-p}; ...; z_k]`, `[w; v] = M zeta_k`, so `[[Q, S], [S', R]] =
//!    M Sigma_zeta M'` is positive semidefinite by construction, and the regular Riccati
//!    equation (4) gives `K` and the innovation covariance.
//!
//! Assumptions on `u`: open loop (independent of the noise), and persistently exciting of
//! order `p + f` (the covariance of its windows of `p + f` samples nonsingular); the latter
//! is checked and a failure is [`Error::InsufficientExcitation`] naming the input and the
//! rank found.
//!
//! 4. **Refinement** (`refine = pem`, and the default `auto`, which with inputs always
//!    refines): the prediction-error
//!    refinement of [`super::pem`] over `(A, C, K, B, D)` (`D` held at 0 without feedthrough),
//!    on the same (detrended) data, from `x^_0 = 0` with the first `p` samples of each
//!    trajectory left out of the cost, as without inputs. The recorded initial states are then
//!    re-estimated for the refined model: the `x^_0` that minimises the sum of squared
//!    one-step prediction errors of the whole trajectory, `e_k(x_0) = e_k(0) - C F^k x_0`,
//!    `F = A - K C` (the subspace estimates of step 2 are in the unrefined state basis).

use std::fmt;
use std::str::FromStr;

use faer::linalg::solvers::Solve;
use faer::{Mat, MatRef};

use super::covariance::NoiseCovariances;
use super::{accumulate_gram, check_order, select_order, IdentifiedModel, IdentifyOptions, NoiseRoute, Order};
use super::{OrderSelection, Weighting};
use crate::error::{Error, Result};
use crate::linalg::{
    channel_scales, check_finite, pseudo_inverse, scale_rows_cols, spectral_radius, symmetric_eigenvalues, symmetrize,
};
use crate::model::InnovationsModel;
use crate::riccati::dare;

/// Whether the means of the data are removed before identification.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Detrend {
    /// The data as they are (default of the library).
    #[default]
    None,
    /// Remove the mean of every output and input column (pooled over trajectories) and
    /// record them ([`InputReport::y_mean`], [`InputReport::u_mean`]); the default of the CLI
    /// for data read from files.
    Mean,
}

impl fmt::Display for Detrend {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Detrend::None => "none",
            Detrend::Mean => "mean",
        })
    }
}

impl FromStr for Detrend {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "none" => Ok(Detrend::None),
            "mean" => Ok(Detrend::Mean),
            other => Err(Error::invalid("detrend", format!("{other:?}"), "\"mean\" or \"none\"")),
        }
    }
}

/// Options of [`identify_with_inputs`] beyond [`IdentifyOptions`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct InputOptions {
    /// Estimate the feedthrough `D` (default true); false fixes `D = 0` (strictly proper
    /// plants, or closed-loop data with a delay).
    pub feedthrough: bool,
    /// Mean removal (default [`Detrend::None`]).
    pub detrend: Detrend,
    /// Estimate each trajectory's initial state `x_0` with `B, D` (default true); false
    /// assumes `x_0 = 0`.
    pub initial_state: bool,
}

impl Default for InputOptions {
    fn default() -> Self {
        Self { feedthrough: true, detrend: Detrend::None, initial_state: true }
    }
}

/// What identification with inputs records beside the model.
#[derive(Debug, Clone, PartialEq)]
pub struct InputReport {
    /// The mean removal applied.
    pub detrend: Detrend,
    /// The output means removed (`m` entries; zeros with [`Detrend::None`]).
    pub y_mean: Vec<f64>,
    /// The input means removed (`m_u` entries; zeros with [`Detrend::None`]).
    pub u_mean: Vec<f64>,
    /// Whether `D` was estimated (false: fixed at 0).
    pub feedthrough: bool,
    /// The estimated initial state of each trajectory (`None` when `x_0 = 0` was assumed, and
    /// from [`identify_deterministic`] on the state-sequence route, which has no `K` for the
    /// predictor that estimates them; [`identify_with_inputs`] fills them in).
    pub initial_states: Option<Vec<Vec<f64>>>,
    /// The rank of the covariance of the input's windows of `p + f` samples (`m_u (p + f)`).
    pub excitation_rank: usize,
    /// How `B, D` were estimated (step 2 of the module).
    pub bd_route: BdRoute,
}

/// The route of step 2 of the module (`B, D` given `A^, C^`), recorded in [`InputReport`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum BdRoute {
    /// Least squares on the simulated responses of `(A^, C^)` to each input entry, with the
    /// initial states (SLICOT IB01BD); the route whenever `rho(A^) < 1`.
    #[default]
    Simulation,
    /// Least squares of the state-equation residuals `x^_{k+1} - A^ x^_k`, `y_k - C^ x^_k` on
    /// `u_k` (N4SID's state-sequence regression), taken when `rho(A^) >= 1`: the simulated
    /// regressors would grow without bound.
    StateSequence,
}

impl fmt::Display for BdRoute {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            BdRoute::Simulation => "simulation",
            BdRoute::StateSequence => "state_sequence",
        })
    }
}

impl FromStr for BdRoute {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "simulation" => Ok(BdRoute::Simulation),
            "state_sequence" => Ok(BdRoute::StateSequence),
            other => Err(Error::invalid("bd_route", format!("{other:?}"), "\"simulation\" or \"state_sequence\"")),
        }
    }
}

/// The deterministic part `(A, B, C, D)` identified from input-output data, with the
/// quantities the rest of the pipeline needs.
#[derive(Debug, Clone, PartialEq)]
pub struct InputRealization {
    /// `A^` (`n x n`).
    pub a: Mat<f64>,
    /// `B^` (`n x m_u`).
    pub b: Mat<f64>,
    /// `C^` (`m x n`).
    pub c: Mat<f64>,
    /// `D^` (`m x m_u`; zero without feedthrough).
    pub d: Mat<f64>,
    /// The state estimator `K_p = O^_f^+ G` (`n x q p`): `x^_k = K_p W-_k`.
    pub state_estimator: Mat<f64>,
    /// `O^_f` (`m f x n`).
    pub observability: Mat<f64>,
    /// All singular values of `G W`, descending.
    pub singular_values: Vec<f64>,
    /// The order selection, for [`Order::Auto`].
    pub order_selection: Option<OrderSelection>,
    /// The normalised joint covariance of the windows `[z_j; ...; z_{j+p+f-1}]`.
    pub covariance: Mat<f64>,
    /// What is recorded beside the model.
    pub report: InputReport,
    /// Outputs used, summed over trajectories.
    pub samples: usize,
    /// Regression columns `N`, summed over trajectories.
    pub columns: usize,
}

/// Relative eigenvalue threshold below which a covariance direction counts as absent:
/// noise-free data make the conditional past covariance singular (its rank is
/// `p m_u + n`), and rounding leaves those eigenvalues near `1e-16` of the largest.
const RANK_TOL: f64 = 1e-10;

/// Identifies `x+ = A x + B u + K e`, `y = C x + D u + e` from output trajectories `y_i`
/// (`T_i x m`) and the inputs `u_i` (`T_i x m_u`) that drove them (one input matrix per
/// output matrix, the same number of rows).
///
/// `opts` as for [`super::identify`], except that only the covariance route gives `K, R`
/// with inputs (Algorithm 1's `K^` has no counterpart here). With [`super::Refine::Pem`]
/// (and [`super::Refine::Auto`], which always refines here) the covariance route's model is
/// refined (step 4 of the module) and the result's `refinement` is the report.
///
/// With [`IdentifyOptions::balance_outputs`] the outputs are balanced per channel by powers
/// of two, from their mean squares (about their means with [`Detrend::Mean`]), and the
/// model mapped back, as without inputs ([`IdentifiedModel::output_scales`]).
pub fn identify_with_inputs(
    trajectories: &[MatRef<'_, f64>],
    inputs: &[MatRef<'_, f64>],
    opts: &IdentifyOptions,
    input_opts: &InputOptions,
) -> Result<IdentifiedModel> {
    let balance = if opts.balance_outputs { output_balance(trajectories, input_opts.detrend) } else { None };
    let Some(balance) = balance else {
        return identify_as_given(trajectories, inputs, opts, input_opts);
    };
    let balanced = balance.trajectories(trajectories);
    let views: Vec<MatRef<'_, f64>> = balanced.iter().map(|y| y.as_ref()).collect();
    balance.restore(identify_as_given(&views, inputs, opts, input_opts)?)
}

/// The balancing of the outputs `trajectories` (all of one width, finite, at least one
/// sample; else `None`, and [`identify_as_given`] reports what is wrong).
fn output_balance(trajectories: &[MatRef<'_, f64>], detrend: Detrend) -> Option<super::OutputBalance> {
    let m = trajectories.first()?.ncols();
    let samples: usize = trajectories.iter().map(|y| y.nrows()).sum();
    if samples == 0 || trajectories.iter().any(|y| y.ncols() != m) {
        return None;
    }
    let mean = match detrend {
        Detrend::Mean => column_means(trajectories, samples),
        Detrend::None => vec![0.0; m],
    };
    let mean_squares: Vec<f64> = (0..m)
        .map(|c| {
            let sum: f64 =
                trajectories.iter().map(|y| y.col(c).iter().map(|v| (v - mean[c]).powi(2)).sum::<f64>()).sum();
            sum / samples as f64
        })
        .collect();
    super::OutputBalance::of_mean_squares(&mean_squares)
}

/// [`identify_with_inputs`] on the outputs as given.
fn identify_as_given(
    trajectories: &[MatRef<'_, f64>],
    inputs: &[MatRef<'_, f64>],
    opts: &IdentifyOptions,
    input_opts: &InputOptions,
) -> Result<IdentifiedModel> {
    if opts.noise == NoiseRoute::Algorithm1 {
        return Err(Error::invalid(
            "noise",
            "\"algorithm1\"",
            "\"covariance\": Algorithm 1's K^, R^ are defined for output-only data; with measured inputs K, R \
             come from the state-equation residuals",
        ));
    }
    let real = identify_deterministic(trajectories, inputs, opts, input_opts)?;
    let noise = residual_covariances(&real)?;
    let sol = dare(real.a.as_ref(), real.c.as_ref(), noise.q.as_ref(), noise.r.as_ref(), Some(noise.s.as_ref()))?;
    let model = InnovationsModel::new(real.a.clone(), real.c.clone(), sol.gain, sol.innovation_covariance)?
        .with_inputs(real.b.clone(), real.d.clone())?;
    let mut report = real.report;
    if report.bd_route == BdRoute::StateSequence && input_opts.initial_state {
        // The state-sequence route has no simulated x_0 (A^ is unstable): the initial states
        // are those of the covariance route's predictor, whose F = A - K C is stable.
        let y = detrended(trajectories, &report.y_mean);
        let u = detrended(inputs, &report.u_mean);
        let y_refs: Vec<MatRef<'_, f64>> = y.iter().map(|x| x.as_ref()).collect();
        let u_refs: Vec<MatRef<'_, f64>> = u.iter().map(|x| x.as_ref()).collect();
        report.initial_states = Some(predictor_initial_states(&model, &y_refs, &u_refs)?);
    }
    let id = IdentifiedModel {
        model,
        singular_values: real.singular_values,
        observability: real.observability,
        past: opts.past,
        future: opts.future,
        weighting: opts.weighting,
        samples: real.samples,
        columns: real.columns,
        order_selection: real.order_selection,
        noise: NoiseRoute::Covariance,
        noise_covariances: Some(noise),
        refinement: None,
        auto_refine: None,
        inputs: Some(report),
        output_scales: None,
    };
    let counted = super::counted_residuals(trajectories, opts.past);
    let (n, m, mu) = (id.model.n(), id.model.m(), id.model.inputs());
    let d = 2 * n * m + n * mu + if input_opts.feedthrough { m * mu } else { 0 };
    let (refine, auto_refine) = opts.refine.resolve(counted, m, d, super::AUTO_SAMPLES_PER_PARAMETER_WITH_INPUTS);
    let id = IdentifiedModel { auto_refine, ..id };
    if !refine {
        return Ok(id);
    }
    refine_identified_with_inputs(trajectories, inputs, id, input_opts.feedthrough, opts.past)
}

/// `data` with the column means `mean` removed.
fn detrended(data: &[MatRef<'_, f64>], mean: &[f64]) -> Vec<Mat<f64>> {
    data.iter().map(|x| Mat::from_fn(x.nrows(), x.ncols(), |k, j| x[(k, j)] - mean[j])).collect()
}

/// Step 4 of the module: the prediction-error refinement of `id` on the data with the
/// recorded means removed, and the initial states re-estimated for the refined model.
fn refine_identified_with_inputs(
    trajectories: &[MatRef<'_, f64>],
    inputs: &[MatRef<'_, f64>],
    id: IdentifiedModel,
    feedthrough: bool,
    burn_in: usize,
) -> Result<IdentifiedModel> {
    let Some(report) = id.inputs.clone() else {
        return Err(Error::Verification { what: "refinement with inputs".into(), detail: "no input record".into() });
    };
    let detrended = |data: &[MatRef<'_, f64>], mean: &[f64]| -> Vec<Mat<f64>> {
        data.iter().map(|x| Mat::from_fn(x.nrows(), x.ncols(), |k, j| x[(k, j)] - mean[j])).collect()
    };
    let (ys, us) = match report.detrend {
        Detrend::None => (Vec::new(), Vec::new()),
        Detrend::Mean => (detrended(trajectories, &report.y_mean), detrended(inputs, &report.u_mean)),
    };
    let (y_refs, u_refs): (Vec<MatRef<'_, f64>>, Vec<MatRef<'_, f64>>) = match report.detrend {
        Detrend::None => (trajectories.to_vec(), inputs.to_vec()),
        Detrend::Mean => (ys.iter().map(|y| y.as_ref()).collect(), us.iter().map(|u| u.as_ref()).collect()),
    };
    let options = super::PemOptions { burn_in, ..super::PemOptions::default() };
    let (model, pem) = super::pem::refine_with_inputs(&y_refs, &u_refs, &id.model, feedthrough, &options)?;
    let initial_states = match report.initial_states {
        Some(_) => Some(predictor_initial_states(&model, &y_refs, &u_refs)?),
        None => None,
    };
    let observability = crate::linalg::observability_matrix(model.a(), model.c(), id.future);
    Ok(IdentifiedModel {
        model,
        observability,
        refinement: Some(pem),
        inputs: Some(InputReport { initial_states, ..report }),
        ..id
    })
}

/// For each trajectory, the `x^_0` minimising `sum_k ||e_k(x_0)||^2` over the whole record,
/// `e_k(x_0) = e_k(0) - C F^k x_0` (`F = A - K C`, stable): one pass of the predictor from
/// `x^_0 = 0` accumulating the normal equations with the regressors `C F^k`, cut off once
/// they fall below `1e-100` of `C` (as in [`input_matrices`]). The solve is verified.
fn predictor_initial_states(
    model: &InnovationsModel,
    trajectories: &[MatRef<'_, f64>],
    inputs: &[MatRef<'_, f64>],
) -> Result<Vec<Vec<f64>>> {
    let (n, m, mu) = (model.n(), model.m(), model.inputs());
    let (a, b, c, d, k) = (model.a(), model.b(), model.c(), model.d(), model.k());
    let f = model.closed_loop();
    let floor = 1e-100 * c.norm_max();
    let mut states = Vec::with_capacity(trajectories.len());
    let mut x = vec![0.0; n];
    let mut x_next = vec![0.0; n];
    let mut e = vec![0.0; m];
    let mut obs = vec![0.0; m * n];
    let mut obs_next = vec![0.0; m * n];
    for (y, u) in trajectories.iter().zip(inputs) {
        let mut h = Mat::<f64>::zeros(n, n);
        let mut g = Mat::<f64>::zeros(n, 1);
        x.iter_mut().for_each(|v| *v = 0.0);
        for i in 0..m {
            for j in 0..n {
                obs[i * n + j] = c[(i, j)];
            }
        }
        let mut live = true;
        for t in 0..y.nrows() {
            for i in 0..m {
                let mut acc = y[(t, i)];
                for j in 0..n {
                    acc -= c[(i, j)] * x[j];
                }
                for l in 0..mu {
                    acc -= d[(i, l)] * u[(t, l)];
                }
                e[i] = acc;
            }
            if live {
                // e_k(x_0) = e_k(0) - O_k x_0: H += O_k' O_k, g += O_k' e_k(0).
                for r in 0..n {
                    for i in 0..m {
                        let o = obs[i * n + r];
                        g[(r, 0)] += o * e[i];
                        for s in 0..n {
                            h[(r, s)] += o * obs[i * n + s];
                        }
                    }
                }
                for i in 0..m {
                    for j in 0..n {
                        obs_next[i * n + j] = (0..n).map(|l| obs[i * n + l] * f[(l, j)]).sum();
                    }
                }
                std::mem::swap(&mut obs, &mut obs_next);
                live = obs.iter().any(|v| v.abs() >= floor);
            }
            for i in 0..n {
                let mut acc = 0.0;
                for j in 0..n {
                    acc += a[(i, j)] * x[j];
                }
                for l in 0..mu {
                    acc += b[(i, l)] * u[(t, l)];
                }
                for j in 0..m {
                    acc += k[(i, j)] * e[j];
                }
                x_next[i] = acc;
            }
            std::mem::swap(&mut x, &mut x_next);
        }
        let h = symmetrize(h.as_ref());
        let llt = h.llt(faer::Side::Lower).map_err(|_| Error::SingularCovariance {
            what: "Gram matrix of the initial-state regressors C F^k of the refined predictor".into(),
            rcond: 0.0,
        })?;
        let x0 = llt.solve(&g);
        let res = (&h * &x0 - &g).norm_l2();
        let scale = h.norm_l2() * x0.norm_l2() + g.norm_l2();
        if res.is_nan() || res > 1e-9 * scale.max(f64::MIN_POSITIVE) {
            return Err(Error::Verification {
                what: "least squares for the initial state of the refined predictor".into(),
                detail: format!("normal-equation residual {res:e} relative to {scale:e}"),
            });
        }
        states.push((0..n).map(|i| x0[(i, 0)]).collect());
    }
    Ok(states)
}

/// Steps 1 and 2 of the module: `A, C` by PO-MOESP, `B, D` (and `x_0`) by least squares.
/// This is also the whole identification for noise-free data, where `K, R` do not exist.
pub fn identify_deterministic(
    trajectories: &[MatRef<'_, f64>],
    inputs: &[MatRef<'_, f64>],
    opts: &IdentifyOptions,
    input_opts: &InputOptions,
) -> Result<InputRealization> {
    let (m, mu, samples, columns) = validate(trajectories, inputs, opts)?;
    let (p, f) = (opts.past, opts.future);
    let q = m + mu;
    let s = p + f;
    let (y_mean, u_mean) = match input_opts.detrend {
        Detrend::None => (vec![0.0; m], vec![0.0; mu]),
        Detrend::Mean => (column_means(trajectories, samples), column_means(inputs, samples)),
    };
    // z_k = [u_k - u_mean; y_k - y_mean], one row per time step.
    let joint: Vec<Mat<f64>> = trajectories
        .iter()
        .zip(inputs)
        .map(|(y, u)| {
            Mat::from_fn(
                y.nrows(),
                q,
                |k, j| if j < mu { u[(k, j)] - u_mean[j] } else { y[(k, j - mu)] - y_mean[j - mu] },
            )
        })
        .collect();
    let mut gram = Mat::zeros(q * s, q * s);
    for z in &joint {
        accumulate_gram(z.as_ref(), s, &mut gram);
    }
    let big_n = columns as f64;
    let covariance = Mat::from_fn(q * s, q * s, |i, j| if i <= j { gram[(i, j)] } else { gram[(j, i)] } / big_n);
    let excitation_rank = check_excitation(covariance.as_ref(), m, mu, s)?;

    let past: Vec<usize> = (0..p * q).collect();
    let fut_u: Vec<usize> = (p..s).flat_map(|a| (0..mu).map(move |i| a * q + i)).collect();
    let fut_y: Vec<usize> = (p..s).flat_map(|a| (0..m).map(move |i| a * q + mu + i)).collect();
    let sub = |r: &[usize], c: &[usize]| Mat::from_fn(r.len(), c.len(), |i, j| covariance[(r[i], c[j])]);
    // Conditional covariances given the future inputs U+.
    let suu = sub(&fut_u, &fut_u);
    let llt = suu
        .llt(faer::Side::Lower)
        .map_err(|_| Error::SingularCovariance { what: "covariance of the future inputs U+".into(), rcond: 0.0 })?;
    let condition = |r: &[usize], c: &[usize]| -> Mat<f64> {
        let sru = sub(r, &fut_u);
        let suc = sub(&fut_u, c);
        sub(r, c) - &sru * llt.solve(&suc)
    };
    let spp = symmetrize(condition(&past, &past).as_ref());
    let sfp = condition(&fut_y, &past);
    let mf = m * f;
    let n_max = (q * p).min(mf).min(m * (f - 1));
    let (n, order_selection) = match opts.order {
        Order::Fixed(n) => (n, None),
        Order::Auto => {
            let sff = symmetrize(condition(&fut_y, &fut_y).as_ref());
            let sel = select_order(spp.as_ref(), sfp.as_ref(), sff.as_ref(), (m, q), columns, n_max)?;
            (sel.order, Some(sel))
        }
    };
    // Sigma_{pp|u}^+ and its square root, from one eigendecomposition of the
    // channel-equilibrated D^{-1} Sigma_{pp|u} D^{-1} (powers of two per input and output,
    // as in `realize`; noise-free data make it singular: directions below RANK_TOL of the
    // largest are dropped, which the equilibration makes independent of the channels'
    // units). MOESP's square root is then W = D Sigma~^{1/2}, W^{-1} = Sigma~^{+1/2} D^{-1}.
    let scales = channel_scales(spp.as_ref(), q, "past covariance given the future inputs")?;
    let (pinv, root) = pseudo_functions(scale_rows_cols(spp.as_ref(), &scales, &scales).as_ref())?;
    let pinv = scale_rows_cols(pinv.as_ref(), &scales, &scales);
    let g = &sfp * &pinv;
    let (gw, w_inv) = match opts.weighting {
        Weighting::Moesp => {
            let w_inv = scale_rows_cols(root.as_ref(), &vec![1.0; p * q], &scales);
            (&sfp * w_inv.transpose(), w_inv)
        }
        Weighting::Identity => (g.clone(), Mat::identity(p * q, p * q)),
    };
    let svd =
        gw.thin_svd().map_err(|_| Error::Decomposition { what: "singular value decomposition of G^ W".into() })?;
    let sv: Vec<f64> = svd.S().column_vector().iter().copied().collect();
    if sv.len() < n || sv[n - 1].is_nan() || sv[n - 1] <= RANK_TOL * sv[0] {
        return Err(Error::SingularCovariance {
            what: format!("n = {n} leading singular values of G^ W (the data do not carry an order-{n} system)"),
            rcond: if sv[0] > 0.0 { sv.get(n - 1).copied().unwrap_or(0.0) / sv[0] } else { 0.0 },
        });
    }
    let sqrt_s: Vec<f64> = sv[..n].iter().map(|v| v.sqrt()).collect();
    let o_f = Mat::from_fn(mf, n, |i, j| svd.U()[(i, j)] * sqrt_s[j]);
    // K_p = O^_f^+ G = S1^{1/2} V1' W^{-1}.
    let v1t_winv = svd.V().subcols(0, n).transpose() * &w_inv;
    let k_p = Mat::from_fn(n, p * q, |i, j| sqrt_s[i] * v1t_winv[(i, j)]);
    let c = o_f.as_ref().subrows(0, m).to_owned();
    let a = pseudo_inverse(o_f.as_ref().subrows(0, mf - m))? * o_f.as_ref().subrows(m, mf - m);
    let rho = spectral_radius(a.as_ref())?;
    let (b, d, x0, bd_route) = if rho >= 1.0 {
        // The simulated regressors of step 2 grow like rho^k: the state-sequence route.
        let (b, d) =
            state_sequence_matrices(a.as_ref(), c.as_ref(), k_p.as_ref(), covariance.as_ref(), mu, input_opts)?;
        (b, d, None, BdRoute::StateSequence)
    } else {
        let (b, d, x0) = input_matrices(a.as_ref(), c.as_ref(), &joint, mu, input_opts)?;
        (b, d, x0, BdRoute::Simulation)
    };
    Ok(InputRealization {
        a,
        b,
        c,
        d,
        state_estimator: k_p,
        observability: o_f,
        singular_values: sv,
        order_selection,
        covariance,
        report: InputReport {
            detrend: input_opts.detrend,
            y_mean,
            u_mean,
            feedthrough: input_opts.feedthrough,
            initial_states: x0,
            excitation_rank,
            bd_route,
        },
        samples,
        columns,
    })
}

/// Shapes, finiteness and sizes; returns `(m, m_u, samples, columns)`.
fn validate(
    trajectories: &[MatRef<'_, f64>],
    inputs: &[MatRef<'_, f64>],
    opts: &IdentifyOptions,
) -> Result<(usize, usize, usize, usize)> {
    let (p, f) = (opts.past, opts.future);
    if p == 0 {
        return Err(Error::invalid("past", p, "a whole number >= 1"));
    }
    if f == 0 {
        return Err(Error::invalid("future", f, "a whole number >= 1"));
    }
    if trajectories.is_empty() {
        return Err(Error::invalid("trajectories", "an empty list", "at least one trajectory"));
    }
    if inputs.len() != trajectories.len() {
        return Err(Error::invalid(
            "inputs",
            format!("{} input matrices for {} output trajectories", inputs.len(), trajectories.len()),
            "one input matrix per output trajectory",
        ));
    }
    let m = trajectories[0].ncols();
    let mu = inputs[0].ncols();
    if m == 0 {
        return Err(Error::Shape { name: "y".into(), expected: "T x m with m >= 1".into(), got: "no columns".into() });
    }
    if mu == 0 {
        return Err(Error::Shape {
            name: "u".into(),
            expected: "T x m_u with m_u >= 1 (without inputs use identify)".into(),
            got: "no columns".into(),
        });
    }
    let several = trajectories.len() > 1;
    let (mut samples, mut columns) = (0, 0);
    for (i, (y, u)) in trajectories.iter().zip(inputs).enumerate() {
        let (yn, un) = if several { (format!("y[{i}]"), format!("u[{i}]")) } else { ("y".into(), "u".into()) };
        if y.ncols() != m {
            return Err(Error::Shape {
                name: yn,
                expected: format!("T x {m} (the first trajectory's output count)"),
                got: format!("{} x {}", y.nrows(), y.ncols()),
            });
        }
        if u.ncols() != mu || u.nrows() != y.nrows() {
            return Err(Error::Shape {
                name: un,
                expected: format!("{} x {mu} (a row per row of {yn}, the first input's column count)", y.nrows()),
                got: format!("{} x {}", u.nrows(), u.ncols()),
            });
        }
        check_finite(&yn, *y)?;
        check_finite(&un, *u)?;
        if y.nrows() < p + f {
            return Err(Error::invalid(
                yn,
                format!("{} samples", y.nrows()),
                format!("at least past + future = {} samples per trajectory", p + f),
            ));
        }
        samples += y.nrows();
        columns += y.nrows() + 1 - p - f;
    }
    let needed = super::regression_columns(m, mu, p, f);
    if columns < needed {
        return Err(Error::invalid(
            "samples",
            format!("{samples} (N = {columns} regression columns)"),
            format!(
                "at least (m + m_u) past + m_u future = {needed} regression columns for past = {p}, future = {f}; \
                 use more samples or shorter horizons"
            ),
        ));
    }
    check_order(opts.order, m, p, f)?;
    Ok((m, mu, samples, columns))
}

fn column_means(data: &[MatRef<'_, f64>], samples: usize) -> Vec<f64> {
    let cols = data[0].ncols();
    (0..cols).map(|j| data.iter().map(|x| x.col(j).iter().sum::<f64>()).sum::<f64>() / samples as f64).collect()
}

/// Numerical rank of a symmetric PSD matrix: eigenvalues above [`RANK_TOL`] of the largest.
fn psd_rank(m: MatRef<'_, f64>) -> Result<usize> {
    let ev = symmetric_eigenvalues(symmetrize(m).as_ref())?;
    let max = ev.last().copied().unwrap_or(0.0);
    Ok(if max > 0.0 { ev.iter().filter(|&&e| e > RANK_TOL * max).count() } else { 0 })
}

/// Persistence of excitation of order `s = p + f`: the covariance of the input's windows of
/// `s` samples must be nonsingular. A failure names the first input column that is not
/// exciting on its own, or all of `u` when only their combination is deficient.
fn check_excitation(covariance: MatRef<'_, f64>, m: usize, mu: usize, s: usize) -> Result<usize> {
    let q = m + mu;
    let idx: Vec<usize> = (0..s).flat_map(|a| (0..mu).map(move |i| a * q + i)).collect();
    let cov = Mat::from_fn(idx.len(), idx.len(), |i, j| covariance[(idx[i], idx[j])]);
    // Equilibrated per input (powers of two), so that inputs in very different units are not
    // mistaken for collinear ones; an input without variance fails the per-input check below.
    let rank = match channel_scales(cov.as_ref(), mu, "covariance of the input windows") {
        Ok(d) => psd_rank(scale_rows_cols(cov.as_ref(), &d, &d).as_ref())?,
        Err(_) => 0,
    };
    if rank == mu * s {
        return Ok(rank);
    }
    for col in 0..mu {
        let one = Mat::from_fn(s, s, |i, j| covariance[(i * q + col, j * q + col)]);
        let r = psd_rank(one.as_ref())?;
        if r < s {
            let name = if mu == 1 { "u".to_string() } else { format!("u column {col}") };
            return Err(Error::InsufficientExcitation { name, order: s, rank: r, needed: s });
        }
    }
    Err(Error::InsufficientExcitation { name: "u".into(), order: s, rank, needed: mu * s })
}

/// `(M^+, (M^+)^{1/2})` of a symmetric PSD `M`, dropping eigenvalues below [`RANK_TOL`] of
/// the largest.
fn pseudo_functions(m: MatRef<'_, f64>) -> Result<(Mat<f64>, Mat<f64>)> {
    let evd = m
        .self_adjoint_eigen(faer::Side::Lower)
        .map_err(|_| Error::Decomposition { what: "symmetric eigendecomposition".into() })?;
    let s = evd.S().column_vector();
    let u = evd.U();
    let dim = m.nrows();
    let max = (0..dim).map(|i| s[i]).fold(0.0, f64::max);
    if max.is_nan() || max <= 0.0 {
        return Err(Error::SingularCovariance { what: "past covariance given the future inputs".into(), rcond: 0.0 });
    }
    let keep = |x: f64| x > RANK_TOL * max;
    let scaled = |g: &dyn Fn(f64) -> f64| {
        let mut v = u.to_owned();
        for j in 0..dim {
            let gj = if keep(s[j]) { g(s[j]) } else { 0.0 };
            for i in 0..dim {
                v[(i, j)] *= gj;
            }
        }
        &v * u.transpose()
    };
    Ok((scaled(&|x| 1.0 / x), scaled(&|x| 1.0 / x.sqrt())))
}

/// `B, D` and the initial states by least squares given `A, C` (step 2 of the module), from
/// the (detrended) joint data `z = [u, y]`. Returns `(B, D, x_0 per trajectory)`.
#[allow(clippy::type_complexity)]
fn input_matrices(
    a: MatRef<'_, f64>,
    c: MatRef<'_, f64>,
    joint: &[Mat<f64>],
    mu: usize,
    opts: &InputOptions,
) -> Result<(Mat<f64>, Mat<f64>, Option<Vec<Vec<f64>>>)> {
    let (n, m) = (a.nrows(), c.nrows());
    let rho = spectral_radius(a)?;
    if rho.is_nan() || rho >= 1.0 {
        return Err(Error::Verification {
            what: "least squares for B, D".into(),
            detail: format!(
                "the identified A^ has spectral radius {rho:.6} >= 1, so its simulated input response (the \
                 regressors of B, D) grows without bound"
            ),
        });
    }
    let nb = n * mu;
    let nd = if opts.feedthrough { m * mu } else { 0 };
    let ns = nb + nd;
    let nx = if opts.initial_state { n } else { 0 };
    let nl = ns + nx;
    let mut h_shared = Mat::<f64>::zeros(ns, ns);
    let mut g_shared = Mat::<f64>::zeros(ns, 1);
    let mut locals = Vec::with_capacity(joint.len());
    let mut phi = vec![0.0; m * nl];
    let mut x = vec![0.0; n * nb];
    let mut x_next = vec![0.0; n * nb];
    let mut obs = vec![0.0; m * n];
    let mut obs_next = vec![0.0; m * n];
    for z in joint {
        let mut h = Mat::<f64>::zeros(nl, nl);
        let mut g = Mat::<f64>::zeros(nl, 1);
        x.iter_mut().for_each(|v| *v = 0.0);
        for i in 0..m {
            for j in 0..n {
                obs[i * n + j] = c[(i, j)];
            }
        }
        let obs_floor = 1e-100 * c.norm_max();
        let mut obs_live = true;
        for k in 0..z.nrows() {
            // Regressor rows: [C X_k, D columns, C A^k].
            phi.iter_mut().for_each(|v| *v = 0.0);
            for i in 0..m {
                let row = &mut phi[i * nl..(i + 1) * nl];
                for col in 0..nb {
                    let mut acc = 0.0;
                    for l in 0..n {
                        acc += c[(i, l)] * x[l * nb + col];
                    }
                    row[col] = acc;
                }
                if opts.feedthrough {
                    for l in 0..mu {
                        row[nb + l * m + i] = z[(k, l)];
                    }
                }
                if opts.initial_state {
                    row[ns..ns + n].copy_from_slice(&obs[i * n..(i + 1) * n]);
                }
            }
            for i in 0..m {
                let row = &phi[i * nl..(i + 1) * nl];
                let yk = z[(k, mu + i)];
                for r in 0..nl {
                    let pr = row[r];
                    if pr == 0.0 {
                        continue;
                    }
                    g[(r, 0)] += pr * yk;
                    for s in r..nl {
                        h[(r, s)] += pr * row[s];
                    }
                }
            }
            // X_{k+1} = A X_k + [u_k[l] e_r] (column l n + r), O_{k+1} = O_k A.
            for r in 0..n {
                for col in 0..nb {
                    let mut acc = 0.0;
                    for l in 0..n {
                        acc += a[(r, l)] * x[l * nb + col];
                    }
                    x_next[r * nb + col] = acc;
                }
            }
            for l in 0..mu {
                for r in 0..n {
                    x_next[r * nb + l * n + r] += z[(k, l)];
                }
            }
            std::mem::swap(&mut x, &mut x_next);
            // C A^k decays to the subnormal numbers, where arithmetic is about 100 times
            // slower; below 1e-100 of C its terms (squared: 1e-200) cannot move the normal
            // equations, so it is set to zero and no longer propagated.
            if opts.initial_state && obs_live && obs.iter().all(|v| v.abs() < obs_floor) {
                obs.iter_mut().for_each(|v| *v = 0.0);
                obs_live = false;
            }
            if opts.initial_state && obs_live {
                for i in 0..m {
                    for j in 0..n {
                        let mut acc = 0.0;
                        for l in 0..n {
                            acc += obs[i * n + l] * a[(l, j)];
                        }
                        obs_next[i * n + j] = acc;
                    }
                }
                std::mem::swap(&mut obs, &mut obs_next);
            }
        }
        let h = Mat::from_fn(nl, nl, |i, j| if i <= j { h[(i, j)] } else { h[(j, i)] });
        // Eliminate this trajectory's x_0: H_ss - H_sx H_xx^{-1} H_xs.
        if nx > 0 {
            let hxx = h.as_ref().submatrix(ns, ns, nx, nx).to_owned();
            let llt = hxx.llt(faer::Side::Lower).map_err(|_| Error::SingularCovariance {
                what: "Gram matrix of the initial-state regressors C A^k (trajectory too short to estimate x_0)".into(),
                rcond: 0.0,
            })?;
            let hxs = h.as_ref().submatrix(ns, 0, nx, ns).to_owned();
            let gx = g.as_ref().subrows(ns, nx).to_owned();
            let t = llt.solve(&hxs);
            let tg = llt.solve(&gx);
            h_shared += h.as_ref().submatrix(0, 0, ns, ns) - hxs.transpose() * &t;
            g_shared += g.as_ref().subrows(0, ns) - hxs.transpose() * &tg;
            locals.push((t, tg));
        } else {
            h_shared += h.as_ref();
            g_shared += g.as_ref();
        }
    }
    let h_shared = symmetrize(h_shared.as_ref());
    let llt = h_shared.llt(faer::Side::Lower).map_err(|_| Error::SingularCovariance {
        what: "normal equations of B, D (the input does not excite them)".into(),
        rcond: 0.0,
    })?;
    let theta = llt.solve(&g_shared);
    // Verify the solve: the normal equations' residual relative to their size.
    let res = (&h_shared * &theta - &g_shared).norm_l2();
    let scale = h_shared.norm_l2() * theta.norm_l2() + g_shared.norm_l2();
    if res.is_nan() || res > 1e-9 * scale.max(f64::MIN_POSITIVE) {
        return Err(Error::Verification {
            what: "least squares for B, D".into(),
            detail: format!("normal-equation residual {res:e} relative to {scale:e}"),
        });
    }
    let b = Mat::from_fn(n, mu, |r, l| theta[(l * n + r, 0)]);
    let d = Mat::from_fn(m, mu, |i, l| if opts.feedthrough { theta[(nb + l * m + i, 0)] } else { 0.0 });
    let x0 = opts.initial_state.then(|| {
        locals
            .iter()
            .map(|(t, tg)| {
                let x = tg - t * &theta;
                (0..n).map(|i| x[(i, 0)]).collect()
            })
            .collect()
    });
    Ok((b, d, x0))
}

/// `B, D` by the state-sequence regression (step 2 when `rho(A^) >= 1`; N4SID): with the
/// state estimates `x^_k = K_p W-_k`, least squares of
/// `t_k = [x^_{k+1} - A^ x^_k; y_k - C^ x^_k]` on `u_k`. Both targets have the same single
/// regressor `u_k`, so the joint solve is the two separate ones. `t_k = M_0 zeta_k` and
/// `u_k = E_u zeta_k` are linear in the window `zeta_k = [z_{k-p}; ...; z_k]`, so the normal
/// equations are the window covariance's: `[B; D] = (M_0 Sigma E_u') (E_u Sigma E_u')^{-1}`,
/// no simulation of `A^` and the same sums as the residual covariances of step 3, whose
/// `trace Q + trace R` this choice minimises. Without feedthrough `D = 0` and only `B` is
/// solved (the same regressor: its rows are unchanged).
fn state_sequence_matrices(
    a: MatRef<'_, f64>,
    c: MatRef<'_, f64>,
    kp: MatRef<'_, f64>,
    covariance: MatRef<'_, f64>,
    mu: usize,
    opts: &InputOptions,
) -> Result<(Mat<f64>, Mat<f64>)> {
    let (n, m) = (a.nrows(), c.nrows());
    let q = m + mu;
    let pq = kp.ncols();
    let width = pq + q;
    let sigma = covariance.submatrix(0, 0, width, width);
    // M_0 = [L_+ - A L_x; E_y - C L_x] (the M of step 3 without the B, D columns).
    let mut m0 = Mat::<f64>::zeros(n + m, width);
    let akp = a * kp;
    let ckp = c * kp;
    for j in 0..pq {
        for i in 0..n {
            m0[(i, q + j)] += kp[(i, j)];
            m0[(i, j)] -= akp[(i, j)];
        }
        for i in 0..m {
            m0[(n + i, j)] -= ckp[(i, j)];
        }
    }
    for i in 0..m {
        m0[(n + i, pq + mu + i)] += 1.0;
    }
    let suu = symmetrize(sigma.submatrix(pq, pq, mu, mu));
    // (E_u Sigma M_0')': the cross covariance of u_k with the targets, m_u x (n + m).
    let sut = sigma.submatrix(pq, 0, mu, width) * m0.transpose();
    let llt = suu.llt(faer::Side::Lower).map_err(|_| Error::SingularCovariance {
        what: "covariance of u_k in the state-sequence regression of B, D".into(),
        rcond: 0.0,
    })?;
    let theta_t = llt.solve(&sut);
    // Verify the solve: the normal equations' residual relative to their size.
    let res = (&suu * &theta_t - &sut).norm_l2();
    let scale = suu.norm_l2() * theta_t.norm_l2() + sut.norm_l2();
    if res.is_nan() || res > 1e-9 * scale.max(f64::MIN_POSITIVE) {
        return Err(Error::Verification {
            what: "state-sequence least squares for B, D".into(),
            detail: format!("normal-equation residual {res:e} relative to {scale:e}"),
        });
    }
    let b = Mat::from_fn(n, mu, |r, l| theta_t[(l, r)]);
    let d = Mat::from_fn(m, mu, |i, l| if opts.feedthrough { theta_t[(l, n + i)] } else { 0.0 });
    Ok((b, d))
}

/// Step 3 of the module: `[[Q, S], [S', R]] = M Sigma_zeta M'` over the windows
/// `zeta_k = [z_{k-p}; ...; z_k]`.
fn residual_covariances(real: &InputRealization) -> Result<NoiseCovariances> {
    let (n, m, mu) = (real.a.nrows(), real.c.nrows(), real.b.ncols());
    let q = m + mu;
    let pq = real.state_estimator.ncols();
    let width = pq + q;
    let sigma = real.covariance.as_ref().submatrix(0, 0, width, width);
    let kp = real.state_estimator.as_ref();
    // M = [L_+ - A L_x - B L_u; L_y - C L_x - D L_u].
    let mut lx = Mat::<f64>::zeros(n, width);
    let mut lplus = Mat::<f64>::zeros(n, width);
    lx.as_mut().subcols_mut(0, pq).copy_from(kp);
    lplus.as_mut().subcols_mut(q, pq).copy_from(kp);
    let mut mm = Mat::<f64>::zeros(n + m, width);
    let alx = &real.a * &lx;
    let clx = &real.c * &lx;
    for j in 0..width {
        for i in 0..n {
            mm[(i, j)] = lplus[(i, j)] - alx[(i, j)];
        }
        for i in 0..m {
            mm[(n + i, j)] = -clx[(i, j)];
        }
    }
    for l in 0..mu {
        for i in 0..n {
            mm[(i, pq + l)] -= real.b[(i, l)];
        }
        for i in 0..m {
            mm[(n + i, pq + l)] -= real.d[(i, l)];
        }
    }
    for i in 0..m {
        mm[(n + i, pq + mu + i)] += 1.0;
    }
    let joint = symmetrize((&mm * sigma * mm.transpose()).as_ref());
    NoiseCovariances::from_joint(joint.as_ref(), n)
}

#[cfg(test)]
#[path = "inputs_tests.rs"]
mod tests;
