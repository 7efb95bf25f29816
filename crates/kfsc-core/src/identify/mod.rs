//! Stochastic subspace identification: Algorithm 1 of the paper (App. D), MOESP weighting.
//!
//! From outputs `y_0 .. y_{T-1}`, past and future stacks for `k = p .. p+N-1`
//! (`N = T - p - f + 1`):
//!
//! ```text
//! Y-_k = [y_{k-p}; ...; y_{k-1}],   Y+_k = [y_k; ...; y_{k+f-1}]
//! G^   = (sum Y+_k Y-_k') (sum Y-_k Y-_k')^{-1}                       (19)
//! G^ W = U diag(s) V'                                                   (25)
//! O^_f = U1 S1^{1/2},   K^_p = S1^{1/2} V1' W^{-1}                      (26)
//! C^ = O^_f(1:m, :),   K^ = last m columns of K^_p,   A^ = O^_up^+ O^_down
//! R^ = (1/N) sum eps_k eps_k',   eps_k = y_k - G^(1:m, :) Y-_k
//! ```
//!
//! `W = I` (`identity`) or `W = Sigma^{1/2}` (`moesp`, default) with the *normalised* past
//! covariance `Sigma = (1/N) sum Y-_k Y-_k'`.
//!
//! The stacks are never formed. Every block of the joint Gram matrix
//! `sum_j w_j w_j'` of the windows `w_j = [y_j; ...; y_{j+p+f-1}]` is a lagged sum of
//! outer products `sum_j y_{j+a} y_{j+b}'`: the first block row is computed in one pass
//! over the data, and block `(a, b)` follows from block `(a-1, b-1)` by adding the term
//! that enters the window and removing the one that leaves, so the cost is
//! `O(T m^2 (p+f))` instead of `O(T m^2 (p+f)^2)`, and memory does not grow with `T`.
//!
//! Two choices follow the realisation ([`IdentifyOptions`]): how `K, R` are obtained
//! ([`NoiseRoute`]: Algorithm 1's `K^, R^` above, or the covariance route of [`covariance`],
//! noise covariances of an estimated state sequence and the regular Riccati equation), and
//! whether the model is then refined by prediction-error minimisation ([`Refine`], [`pem`]).
//! Before either, data whose outputs are in different binades are balanced per
//! channel by powers of two and the result mapped back
//! ([`IdentifyOptions::balance_outputs`], [`IdentifiedModel::output_scales`]), so that the
//! estimate does not depend on the outputs' relative units.

use std::fmt;
use std::str::FromStr;

use faer::{Mat, MatRef};

use crate::error::{Error, Result};
use crate::linalg::{channel_scales, check_finite, pseudo_inverse, scale_rows_cols, symmetric_function, symmetrize};
use crate::model::InnovationsModel;
pub(crate) use auto_refine::counted_residuals;
pub use auto_refine::{
    AutoRefine, AUTO_EXCESS_ORDER, AUTO_SAMPLES_PER_PARAMETER, AUTO_SAMPLES_PER_PARAMETER_WITH_INPUTS,
};
use balance::OutputBalance;
pub(crate) use gram::accumulate_gram;

mod auto_refine;
mod balance;
pub mod covariance;
pub mod gaps;
mod gram;
pub mod inputs;
pub mod pem;

pub use covariance::NoiseCovariances;
pub use gaps::{identify_with_gaps, GapReport};
pub use inputs::{identify_with_inputs, BdRoute, Detrend, InputOptions, InputReport};
pub use pem::consistency::SHIFT_RATIO;
pub use pem::{ConsistencyCheck, PemOptions, PemReport};

/// The weighting `W` of the SVD step (D.2).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Weighting {
    /// `W = Sigma^{1/2}`, the symmetric root of the normalised past covariance (default).
    #[default]
    Moesp,
    /// `W = I`, the variant the paper analyses.
    Identity,
}

impl fmt::Display for Weighting {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Weighting::Moesp => "moesp",
            Weighting::Identity => "identity",
        })
    }
}

impl FromStr for Weighting {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "moesp" => Ok(Weighting::Moesp),
            "identity" => Ok(Weighting::Identity),
            other => Err(Error::invalid("weighting", format!("{other:?}"), "\"moesp\" or \"identity\"")),
        }
    }
}

/// How the realisation's `K, R` are obtained.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum NoiseRoute {
    /// Algorithm 1 as the paper states it: `K^` the last block column of `K^_p`, `R^` the
    /// regression's residual covariance, `A^` from shift invariance (26). The CE filter then
    /// goes through the singular Riccati path when `rho(A^ - K^ C^) >= 1` (Lemma 5).
    Algorithm1,
    /// The covariance route ([`covariance`]): `A, C` regressed on the estimated states
    /// `K^_p Y-_k`, `Q, S, R` the residual covariances (positive semidefinite by
    /// construction), and `K, R` from the regular Riccati equation (4) (default).
    #[default]
    Covariance,
}

impl fmt::Display for NoiseRoute {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            NoiseRoute::Algorithm1 => "algorithm1",
            NoiseRoute::Covariance => "covariance",
        })
    }
}

impl FromStr for NoiseRoute {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "algorithm1" => Ok(NoiseRoute::Algorithm1),
            "covariance" => Ok(NoiseRoute::Covariance),
            other => Err(Error::invalid("noise", format!("{other:?}"), "\"algorithm1\" or \"covariance\"")),
        }
    }
}

/// Whether the subspace estimate is refined.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Refine {
    /// The subspace estimate as it is.
    None,
    /// Prediction-error minimisation over the innovations predictor `(A, C, K)` started from
    /// the subspace estimate ([`pem`]), with [`PemOptions::default`].
    Pem,
    /// [`Refine::Pem`] when the record holds at least [`AUTO_SAMPLES_PER_PARAMETER`] counted
    /// output values per free parameter of the refinement and the order is at most
    /// [`AUTO_EXCESS_ORDER`] above the one the canonical correlations support (the order
    /// [`Order::Auto`] chooses), else [`Refine::None`]; with measured inputs always
    /// [`Refine::Pem`] ([`AUTO_SAMPLES_PER_PARAMETER_WITH_INPUTS`]). The default; the
    /// result's [`IdentifiedModel::auto_refine`] says which and why.
    #[default]
    Auto,
}

impl fmt::Display for Refine {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Refine::None => "none",
            Refine::Pem => "pem",
            Refine::Auto => "auto",
        })
    }
}

impl FromStr for Refine {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "none" => Ok(Refine::None),
            "pem" => Ok(Refine::Pem),
            "auto" => Ok(Refine::Auto),
            other => Err(Error::invalid("refine", format!("{other:?}"), "\"auto\", \"pem\" or \"none\"")),
        }
    }
}

/// The model order: fixed, or chosen from the data.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Order {
    /// A fixed order `n >= 1`.
    Fixed(usize),
    /// Bauer's singular value criterion (Automatica 2001) on the canonical correlations
    /// `c_i` between future and past (the singular values of
    /// `Sigma_ff^{-1/2} Sigma_fp Sigma_pp^{-1/2}`):
    /// `n = argmin_{1 <= n <= n_max} c_{n+1}^2 + 2 n m log(N) / N`, with `c_{n+1} = 0` past the
    /// last correlation and `n_max = min(m p, m f, m (f - 1))`.
    Auto,
}

impl fmt::Display for Order {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Order::Fixed(n) => write!(f, "{n}"),
            Order::Auto => f.write_str("auto"),
        }
    }
}

impl FromStr for Order {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        if s == "auto" {
            return Ok(Order::Auto);
        }
        match s.parse::<usize>() {
            Ok(n) if n >= 1 => Ok(Order::Fixed(n)),
            _ => Err(Error::invalid("order", format!("{s:?}"), "a whole number >= 1 or \"auto\"")),
        }
    }
}

/// Options of [`identify`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IdentifyOptions {
    /// Model order `n`; no default, since it is the user's first decision.
    pub order: Order,
    /// Past horizon `p` (default 5, the paper's experiment setting).
    pub past: usize,
    /// Future horizon `f` (default 5).
    pub future: usize,
    /// Weighting of the SVD step (default MOESP).
    pub weighting: Weighting,
    /// How `K, R` are obtained (default [`NoiseRoute::Covariance`]; the paper's is
    /// [`NoiseRoute::Algorithm1`]).
    pub noise: NoiseRoute,
    /// Refinement of the subspace estimate (default [`Refine::Auto`]; the paper's is
    /// [`Refine::None`]).
    pub refine: Refine,
    /// Identify on the outputs rescaled per channel by powers of two, so that every output's
    /// root mean square is within a factor two of the largest one's, and map the model back
    /// (default `true`; the paper's is `false`). The estimate then does not depend on the
    /// outputs' relative units; outputs whose root mean squares round to the same power of
    /// two, and every single-output record, are not touched. The factors applied are
    /// [`IdentifiedModel::output_scales`]. With measured inputs ([`inputs`]) too.
    pub balance_outputs: bool,
}

impl IdentifyOptions {
    /// Options with the given order and the defaults `p = f = 5`, MOESP, the covariance
    /// route and PEM refinement where the record is long enough for it ([`Refine::Auto`]; the
    /// combination docs/accuracy.md measured best).
    pub fn with_order(order: Order) -> Self {
        Self {
            order,
            past: 5,
            future: 5,
            weighting: Weighting::Moesp,
            noise: NoiseRoute::default(),
            refine: Refine::default(),
            balance_outputs: true,
        }
    }

    /// The paper's pipeline: Algorithm 1 exactly as stated (its `K^, R^`, no refinement, the
    /// outputs as given), `p = f = 5`, MOESP.
    pub fn paper(order: Order) -> Self {
        Self { noise: NoiseRoute::Algorithm1, refine: Refine::None, balance_outputs: false, ..Self::with_order(order) }
    }
}

/// How the order was chosen when it was [`Order::Auto`].
#[derive(Debug, Clone, PartialEq)]
pub struct OrderSelection {
    /// Canonical correlations between future and past, descending.
    pub canonical_correlations: Vec<f64>,
    /// The criterion `c_{n+1}^2 + 2 n m log(N)/N` for `n = 1 ..= n_max` (index 0 is `n = 1`).
    pub criterion: Vec<f64>,
    /// The order chosen.
    pub order: usize,
}

/// The result of Algorithm 1: the model with everything needed to judge and evaluate it.
#[derive(Debug, Clone, PartialEq)]
pub struct IdentifiedModel {
    /// `A^, C^, K^, R^` in the identified state basis.
    pub model: InnovationsModel,
    /// All singular values of `G^ W`, descending (of the balanced outputs when
    /// `output_scales` is set).
    pub singular_values: Vec<f64>,
    /// `O^_f = U1 S1^{1/2}` (`mf x n`), which maps the identified basis to the true one in
    /// evaluation (28).
    pub observability: Mat<f64>,
    /// Past horizon `p`.
    pub past: usize,
    /// Future horizon `f`.
    pub future: usize,
    /// Weighting used.
    pub weighting: Weighting,
    /// Number of outputs used, summed over trajectories.
    pub samples: usize,
    /// Regression columns `N`, summed over trajectories.
    pub columns: usize,
    /// The order selection, when the order was automatic.
    pub order_selection: Option<OrderSelection>,
    /// How `K, R` were obtained.
    pub noise: NoiseRoute,
    /// The residual covariances of the covariance route (`None` for Algorithm 1's).
    pub noise_covariances: Option<NoiseCovariances>,
    /// The prediction-error refinement's report (`None` without one). After a refinement,
    /// `observability` is `O_f(A, C)` of the refined model on `f` block rows, since the
    /// refined state basis is no longer exactly that of the SVD.
    pub refinement: Option<PemReport>,
    /// [`Refine::Auto`]'s decision (`None` when `refine` was explicit, and from [`realize`]).
    pub auto_refine: Option<AutoRefine>,
    /// What identification with measured inputs ([`inputs`]) recorded: the means removed,
    /// whether `D` was estimated, the initial states (`None` for output-only data).
    pub inputs: Option<InputReport>,
    /// The power-of-two factors `e` by which output `c` was multiplied for identification
    /// ([`IdentifyOptions::balance_outputs`]; the model is mapped back to the units given).
    /// `None` when the outputs were used as given: balancing off, or every factor 1.
    pub output_scales: Option<Vec<f64>>,
}

impl IdentifiedModel {
    /// The refinement that was applied: [`Refine::Pem`] when there is a report (even if the
    /// consistency check kept the start), else [`Refine::None`]; never [`Refine::Auto`].
    pub fn applied_refinement(&self) -> Refine {
        if self.refinement.is_some() {
            Refine::Pem
        } else {
            Refine::None
        }
    }
}

/// The checks of [`identify`], in the order their errors take precedence; with `data` false
/// the scan of the data for NaN and infinities is left out (see [`identify`]).
fn validate(trajectories: &[MatRef<'_, f64>], opts: &IdentifyOptions, data: bool) -> Result<(usize, usize, usize)> {
    let (p, f) = (opts.past, opts.future);
    if p == 0 {
        return Err(Error::invalid("past", p, "a whole number >= 1"));
    }
    if f == 0 {
        return Err(Error::invalid("future", f, "a whole number >= 1"));
    }
    let first = trajectories
        .first()
        .ok_or_else(|| Error::invalid("trajectories", "an empty list", "at least one trajectory"))?;
    let m = first.ncols();
    if m == 0 {
        return Err(Error::Shape { name: "y".into(), expected: "T x m with m >= 1".into(), got: "no columns".into() });
    }
    let mut samples = 0;
    let mut columns = 0;
    for (i, y) in trajectories.iter().enumerate() {
        let name = if trajectories.len() == 1 { "y".to_string() } else { format!("y[{i}]") };
        if y.ncols() != m {
            return Err(Error::Shape {
                name,
                expected: format!("T x {m} (the first trajectory's output count)"),
                got: format!("{} x {}", y.nrows(), y.ncols()),
            });
        }
        if data {
            check_finite(&name, *y)?;
        }
        if y.nrows() < p + f {
            return Err(Error::TooFewSamples {
                samples: y.nrows(),
                columns: 0,
                past: p,
                future: f,
                needed: regression_columns(m, 0, p, f),
                min_samples: min_samples(m, 0, p, f),
            });
        }
        samples += y.nrows();
        columns += y.nrows() + 1 - p - f;
    }
    if columns < regression_columns(m, 0, p, f) {
        return Err(Error::TooFewSamples {
            samples,
            columns,
            past: p,
            future: f,
            needed: regression_columns(m, 0, p, f),
            min_samples: min_samples(m, 0, p, f),
        });
    }
    check_order(opts.order, m, p, f)?;
    Ok((m, samples, columns))
}

/// Regression columns identification needs for `m` outputs, `mu` measured inputs and
/// horizons `p`, `f`: `m p` for the past covariance without inputs, `(m + m_u) p + m_u f`
/// with them (the joint past and the future inputs); saturating.
pub(crate) fn regression_columns(m: usize, mu: usize, p: usize, f: usize) -> usize {
    if mu == 0 {
        m.saturating_mul(p)
    } else {
        (m + mu).saturating_mul(p).saturating_add(mu.saturating_mul(f))
    }
}

/// The shortest single trajectory that gives [`regression_columns`] (`T - p - f + 1` columns
/// from `T` samples); saturating.
pub(crate) fn min_samples(m: usize, mu: usize, p: usize, f: usize) -> usize {
    regression_columns(m, mu, p, f).saturating_add(p).saturating_add(f).saturating_sub(1)
}

/// Checks `1 <= n <= min(m p, m f)` and `(f - 1) m >= n` (or that some order fits, for
/// [`Order::Auto`]).
pub(crate) fn check_order(order: Order, m: usize, p: usize, f: usize) -> Result<()> {
    let n = match order {
        Order::Fixed(n) => n,
        Order::Auto => 1,
    };
    let reason = if n == 0 {
        Some("the order must be at least 1".to_string())
    } else if n > m * p {
        Some(format!("n must not exceed m * past = {}", m * p))
    } else if n > m * f {
        Some(format!("n must not exceed m * future = {}", m * f))
    } else if n > m * (f.max(1) - 1) {
        Some(format!("(future - 1) * m = {} must be at least n, so that A^ is determined", m * (f.max(1) - 1)))
    } else {
        None
    };
    match reason {
        Some(reason) => Err(Error::OrderTooLarge { order: n, outputs: m, past: p, future: f, reason }),
        None => Ok(()),
    }
}

/// Bauer's singular value criterion on the canonical correlations (`m` outputs; the past
/// stacks `past_channels` entries per time step: `m`, or inputs and outputs).
pub(crate) fn select_order(
    sigma_pp: MatRef<'_, f64>,
    sigma_fp: MatRef<'_, f64>,
    sigma_ff: MatRef<'_, f64>,
    (m, past_channels): (usize, usize),
    columns: usize,
    n_max: usize,
) -> Result<OrderSelection> {
    // The canonical correlations are the singular values of Sigma_ff^{-1/2} Sigma_fp
    // Sigma_pp^{-1/2} for any square roots; from the channel-equilibrated covariances (see
    // `realize`), so that outputs in very different units do not look collinear.
    let dp = channel_scales(sigma_pp, past_channels, "past covariance")?;
    let df = channel_scales(sigma_ff, m, "future covariance")?;
    let pp = symmetric_function(scale_rows_cols(sigma_pp, &dp, &dp).as_ref(), "past covariance", |x| 1.0 / x.sqrt())?;
    let ff = symmetric_function(scale_rows_cols(sigma_ff, &df, &df).as_ref(), "future covariance", |x| 1.0 / x.sqrt())?;
    let normalised = &ff * scale_rows_cols(sigma_fp, &df, &dp) * &pp;
    let mut corr = normalised
        .singular_values()
        .map_err(|_| Error::Decomposition { what: "singular value decomposition".into() })?;
    corr.sort_by(|a, b| b.total_cmp(a));
    let big_n = columns as f64;
    let penalty = 2.0 * m as f64 * big_n.ln() / big_n;
    let criterion: Vec<f64> = (1..=n_max)
        .map(|n| {
            let next = corr.get(n).copied().unwrap_or(0.0);
            next * next + penalty * n as f64
        })
        .collect();
    let order = criterion.iter().enumerate().min_by(|a, b| a.1.total_cmp(b.1)).map_or(1, |(i, _)| i + 1);
    Ok(OrderSelection { canonical_correlations: corr, criterion, order })
}

/// Algorithm 1: identifies `(A^, C^, K^, R^)` from one or several output trajectories of
/// one system (each `T_i x m`, one row per time step).
///
/// Several trajectories: each one's stacks are built within itself, the Gram matrices of
/// (19) are summed, and `Sigma` and `R^` are normalised by the total column count `N`.
pub fn identify(trajectories: &[MatRef<'_, f64>], opts: &IdentifyOptions) -> Result<IdentifiedModel> {
    let stage = Unrefined::identify(trajectories, opts)?;
    let (refine, auto_refine) = stage.decide(opts, counted_residuals(trajectories, opts.past))?;
    stage.finish(trajectories, refine, auto_refine, opts)
}

/// Algorithm 1 before the refinement: the model (in the balanced units when `balance`) and
/// the joint covariance it was realised from, which [`Refine::Auto`]'s order test reads.
pub(crate) struct Unrefined {
    id: IdentifiedModel,
    balance: Option<OutputBalance>,
    covariance: Mat<f64>,
}

impl Unrefined {
    /// Validation, the Gram matrices, the balancing and [`realize`] (`opts.refine` unused).
    pub(crate) fn identify(trajectories: &[MatRef<'_, f64>], opts: &IdentifyOptions) -> Result<Self> {
        // Every sample enters the first block row of the Gram matrix, so a NaN or an infinity
        // in the data makes it non-finite: the data are scanned for them (to name the first)
        // only then, instead of in a pass of their own before it. The full checks also run
        // whenever another one fails, so the error reported is the one of the full checks in
        // order.
        let (m, samples, columns) = match validate(trajectories, opts, false) {
            Ok(sizes) => sizes,
            Err(e) => return Err(validate(trajectories, opts, true).err().unwrap_or(e)),
        };
        let s = opts.past + opts.future;
        let mut gram = Mat::zeros(m * s, m * s);
        for y in trajectories {
            accumulate_gram(*y, s, &mut gram);
        }
        if !gram.is_all_finite() {
            validate(trajectories, opts, true)?;
        }
        // Only the upper block triangle was accumulated; mirror it and normalise.
        let big_n = columns as f64;
        let covariance = Mat::from_fn(m * s, m * s, |i, j| if i <= j { gram[(i, j)] } else { gram[(j, i)] } / big_n);
        let balance = if opts.balance_outputs { OutputBalance::of_covariance(covariance.as_ref(), m) } else { None };
        // In the balanced units (the covariance of the balanced data, to the last bit) until
        // the end, so that the model is mapped back once.
        let covariance = match &balance {
            Some(b) => b.covariance(covariance.as_ref()),
            None => covariance,
        };
        let id = realize(covariance.as_ref(), m, opts, samples, columns)?;
        Ok(Self { id, balance, covariance })
    }

    /// `opts.refine`'s decision on `counted` residuals (output-only data): the threshold of
    /// [`Refine::resolve`], then, when it would refine, [`AUTO_EXCESS_ORDER`]'s order test.
    pub(crate) fn decide(&self, opts: &IdentifyOptions, counted: usize) -> Result<(bool, Option<AutoRefine>)> {
        let (n, m) = (self.id.model.n(), self.id.model.m());
        let (refine, decision) = opts.refine.resolve(counted, m, 2 * n * m, AUTO_SAMPLES_PER_PARAMETER);
        match decision {
            Some(d) if d.refined => {
                let d = d.with_supported_order(n, self.supported_order(m)?);
                Ok((d.refined, Some(d)))
            }
            other => Ok((refine, other)),
        }
    }

    /// The order [`Order::Auto`] chooses on the same covariance and horizons.
    fn supported_order(&self, m: usize) -> Result<usize> {
        if let Some(sel) = &self.id.order_selection {
            return Ok(sel.order);
        }
        let (mp, mf) = (m * self.id.past, m * self.id.future);
        let c = self.covariance.as_ref();
        let (pp, fp, ff) = (c.submatrix(0, 0, mp, mp), c.submatrix(mp, 0, mf, mp), c.submatrix(mp, mp, mf, mf));
        Ok(select_order(pp, fp, ff, (m, m), self.id.columns, max_order(m, self.id.past, self.id.future))?.order)
    }

    /// The refinement on `trajectories` when `refine`, with `auto_refine` recorded, and the
    /// model in the units given.
    pub(crate) fn finish(
        self,
        trajectories: &[MatRef<'_, f64>],
        refine: bool,
        auto_refine: Option<AutoRefine>,
        opts: &IdentifyOptions,
    ) -> Result<IdentifiedModel> {
        let id = IdentifiedModel { auto_refine, ..self.id };
        let pem = PemOptions { burn_in: opts.past, ..PemOptions::default() };
        match &self.balance {
            Some(b) if refine => refine_balanced(trajectories, id, b, &pem),
            Some(b) => b.restore(id),
            None if refine => refine_as_given(trajectories, id, &pem),
            None => Ok(id),
        }
    }
}

/// The largest order the horizons determine: `min(m p, m (f - 1))` (`m f` is never the
/// smaller).
fn max_order(m: usize, p: usize, f: usize) -> usize {
    (m * p).min(m * (f - 1))
}

/// Prediction-error refinement of an identified model ([`pem::refine`]), from a stable
/// predictor: the model's own when `rho(A^ - K^ C^) < 1`, else the CE filter's gain (the
/// stabilizing solution of (4), Lemma 5), which only Algorithm 1's route can need.
///
/// The result is checked for consistency ([`ConsistencyCheck`]): when the refined predictor,
/// judged with the start model as the truth, is worse by more than
/// [`SHIFT_RATIO`] times the in-sample gain, the start model is returned
/// (the report's `check` says so).
///
/// When `id` was identified on balanced outputs (`output_scales`), the refinement runs on
/// the trajectories balanced the same way, and the result is mapped back.
pub fn refine_identified(
    trajectories: &[MatRef<'_, f64>],
    id: IdentifiedModel,
    options: &PemOptions,
) -> Result<IdentifiedModel> {
    let Some(factors) = id.output_scales.clone() else {
        return refine_as_given(trajectories, id, options);
    };
    let balance = OutputBalance::new(factors)?;
    if trajectories.iter().any(|y| y.ncols() != balance.outputs()) {
        // The refinement names the mismatch itself.
        return refine_as_given(trajectories, id, options);
    }
    // Into the balanced units (the inverse map, exact for powers of two), and back.
    let balanced = IdentifiedModel { output_scales: None, ..balance.inverse().restore(id)? };
    refine_balanced(trajectories, balanced, &balance, options)
}

/// [`refine_as_given`] on the trajectories balanced by `balance`, from `id` in the balanced
/// units, mapped back.
fn refine_balanced(
    trajectories: &[MatRef<'_, f64>],
    id: IdentifiedModel,
    balance: &OutputBalance,
    options: &PemOptions,
) -> Result<IdentifiedModel> {
    let data = balance.trajectories(trajectories);
    let views: Vec<MatRef<'_, f64>> = data.iter().map(|y| y.as_ref()).collect();
    balance.restore(refine_as_given(&views, id, options)?)
}

/// [`refine_identified`] on the trajectories as given.
fn refine_as_given(
    trajectories: &[MatRef<'_, f64>],
    id: IdentifiedModel,
    options: &PemOptions,
) -> Result<IdentifiedModel> {
    let start = if id.model.rho_closed_loop()? < 1.0 {
        id.model.clone()
    } else {
        let ce = crate::filter::design_ce(&id.model)?;
        InnovationsModel::new(
            id.model.a().to_owned(),
            id.model.c().to_owned(),
            ce.predictor.gain,
            id.model.r().to_owned(),
        )?
    };
    let (model, mut report) = pem::refine(trajectories, &start, options)?;
    let counted = counted_residuals(trajectories, options.burn_in);
    report.check = pem::consistency::check(&start, &model, counted, &report)?;
    if report.check.is_some_and(|c| !c.accepted) {
        // The move is not worth what the start model says it costs: keep the start (with the
        // identification's own O^_f when the start is its model).
        let observability = if start == id.model {
            id.observability.clone()
        } else {
            crate::linalg::observability_matrix(start.a(), start.c(), id.future)
        };
        return Ok(IdentifiedModel { model: start, observability, refinement: Some(report), ..id });
    }
    let observability = crate::linalg::observability_matrix(model.a(), model.c(), id.future);
    Ok(IdentifiedModel { model, observability, refinement: Some(report), ..id })
}

/// The realisation steps (19), (25), (26) of Algorithm 1 from the normalised joint
/// covariance `(1/N) sum [Y-_k; Y+_k] [Y-_k; Y+_k]'` (`m(p+f)` square, past blocks first).
///
/// [`identify`] calls it with the sample covariance; called with the *population*
/// covariance `E[y_{k+a} y_{k+b}'] = Lambda(a - b)` it gives the exact-data limit of the
/// algorithm. `samples` and `columns` are recorded in the result (`columns` also sets the
/// penalty of [`Order::Auto`]). The noise route of `opts` applies; its refinement does not
/// (it needs the data: [`identify`] applies it).
pub fn realize(
    covariance: MatRef<'_, f64>,
    m: usize,
    opts: &IdentifyOptions,
    samples: usize,
    columns: usize,
) -> Result<IdentifiedModel> {
    let (p, f) = (opts.past, opts.future);
    if p == 0 || f == 0 {
        return Err(Error::invalid(if p == 0 { "past" } else { "future" }, 0, "a whole number >= 1"));
    }
    check_order(opts.order, m, p, f)?;
    let (mp, mf) = (m * p, m * f);
    crate::linalg::check_shape("covariance", covariance, mp + mf, mp + mf, "m (past + future) square")?;
    let sigma_pp = covariance.submatrix(0, 0, mp, mp).to_owned();
    let sigma_fp = covariance.submatrix(mp, 0, mf, mp);
    // Sigma_pp^{-1} (identity weighting) or W^{-1} (MOESP) from one eigendecomposition of
    // the channel-equilibrated Sigma~ = D^{-1} Sigma_pp D^{-1} (D = diag(1 / d), powers of
    // two per output: `channel_scales`), which also decides the conditioning, so that
    // outputs in very different units are not mistaken for collinear ones. For MOESP the
    // square root is W = D Sigma~^{1/2} (W W' = Sigma_pp): any square root gives the same
    // O^_f, K^_p and singular values, since it changes G^ W only by an orthogonal factor on
    // the right. With outputs of one binade W is the symmetric root to the last bit.
    let what = "past covariance (1/N) sum Y-_k Y-_k'";
    let d = channel_scales(sigma_pp.as_ref(), m, what)?;
    let equilibrated = scale_rows_cols(sigma_pp.as_ref(), &d, &d);
    let (gw, w_inv) = match opts.weighting {
        Weighting::Identity => {
            let inv = symmetric_function(equilibrated.as_ref(), what, |x| 1.0 / x)?;
            (sigma_fp * scale_rows_cols(inv.as_ref(), &d, &d), Mat::identity(mp, mp))
        }
        Weighting::Moesp => {
            // W^{-1} = Sigma~^{-1/2} D^{-1}, and G^ W = Sigma_fp W^{-T}.
            let root = symmetric_function(equilibrated.as_ref(), what, |x| 1.0 / x.sqrt())?;
            let w_inv = scale_rows_cols(root.as_ref(), &vec![1.0; mp], &d);
            (sigma_fp * w_inv.transpose(), w_inv)
        }
    };

    let n_max = max_order(m, p, f);
    let (n, order_selection) = match opts.order {
        Order::Fixed(n) => (n, None),
        Order::Auto => {
            let sigma_ff = covariance.submatrix(mp, mp, mf, mf);
            let sel = select_order(sigma_pp.as_ref(), sigma_fp, sigma_ff, (m, m), columns, n_max)?;
            (sel.order, Some(sel))
        }
    };

    let svd =
        gw.thin_svd().map_err(|_| Error::Decomposition { what: "singular value decomposition of G^ W".into() })?;
    let sv: Vec<f64> = svd.S().column_vector().iter().copied().collect();
    let sqrt_s: Vec<f64> = sv[..n].iter().map(|v| v.sqrt()).collect();
    let u = svd.U();
    let v = svd.V();
    let o_f = Mat::from_fn(mf, n, |i, j| u[(i, j)] * sqrt_s[j]);
    // K^_p = S1^{1/2} V1' W^{-1}; only its last m columns are needed.
    let v1t_winv = v.subcols(0, n).transpose() * w_inv.as_ref().subcols(mp - m, m);
    let k = Mat::from_fn(n, m, |i, j| sqrt_s[i] * v1t_winv[(i, j)]);
    let c = o_f.as_ref().subrows(0, m).to_owned();
    let upper = o_f.as_ref().subrows(0, mf - m);
    let lower = o_f.as_ref().subrows(m, mf - m);
    let a = pseudo_inverse(upper)? * lower;

    // R^ = (1/N) sum eps eps' is the Schur complement of Sigma_pp in the covariance of
    // [Y-_k; y_k], its leading m(p+1) block. Through the trailing block of its Cholesky
    // factor it is computed without the cancellation of Sigma_00 - G1 Sigma_p0.
    let r = {
        let lead = covariance.submatrix(0, 0, mp + m, mp + m);
        let llt = lead
            .llt(faer::Side::Lower)
            .map_err(|_| Error::SingularCovariance { what: "covariance of [Y-_k; y_k]".into(), rcond: 0.0 })?;
        let l22 = llt.L().submatrix(mp, mp, m, m);
        symmetrize((l22 * l22.transpose()).as_ref())
    };
    let (model, noise_covariances) = match opts.noise {
        NoiseRoute::Algorithm1 => (InnovationsModel::new(a, c, k, r)?, None),
        NoiseRoute::Covariance => {
            // The whole K^_p = S1^{1/2} V1' W^{-1}, and the factor of the windows' covariance.
            let v1t_winv = v.subcols(0, n).transpose() * &w_inv;
            let k_p = Mat::from_fn(n, mp, |i, j| sqrt_s[i] * v1t_winv[(i, j)]);
            let lead = covariance.submatrix(0, 0, mp + m, mp + m);
            let llt = lead
                .llt(faer::Side::Lower)
                .map_err(|_| Error::SingularCovariance { what: "covariance of [Y-_k; y_k]".into(), rcond: 0.0 })?;
            let route = covariance::covariance_route(llt.L(), k_p.as_ref())?;
            (InnovationsModel::new(route.a, route.c, route.k, route.r)?, Some(route.noise))
        }
    };
    Ok(IdentifiedModel {
        model,
        singular_values: sv,
        observability: o_f,
        past: p,
        future: f,
        weighting: opts.weighting,
        samples,
        columns,
        order_selection,
        noise: opts.noise,
        noise_covariances,
        refinement: None,
        auto_refine: None,
        inputs: None,
        output_scales: None,
    })
}

/// Markov parameters `C A^k K`, `k = 0 .. count-1`: basis-free, so identified and true
/// models can be compared through them.
pub fn markov_parameters(a: MatRef<'_, f64>, c: MatRef<'_, f64>, k: MatRef<'_, f64>, count: usize) -> Vec<Mat<f64>> {
    let mut out = Vec::with_capacity(count);
    let mut ak = k.to_owned();
    for _ in 0..count {
        out.push(c * &ak);
        ak = a * &ak;
    }
    out
}

#[cfg(test)]
mod balance_tests;
#[cfg(test)]
mod units_tests;

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_systems::paper;

    #[test]
    fn a_nan_is_reported_before_the_other_errors_of_its_call() {
        // The data are scanned only when another check fails or the Gram matrix is not
        // finite; the error is still the one the checks give in order.
        let mut y = Mat::from_fn(100, 1, |k, _| (k as f64).sin());
        y[(99, 0)] = f64::INFINITY;
        let opts = IdentifyOptions::with_order(Order::Fixed(3));
        match identify(&[y.as_ref()], &opts).unwrap_err() {
            Error::NonFinite { location, .. } => assert_eq!(location, "row 99, column 0"),
            other => panic!("expected NonFinite, got {other}"),
        }
        let too_large = IdentifyOptions { order: Order::Fixed(6), ..opts };
        assert!(matches!(identify(&[y.as_ref()], &too_large).unwrap_err(), Error::NonFinite { .. }));
        // Finite data too large to square: the Gram matrix overflows, the data pass the
        // scan, and the outcome is that of the realisation, as without the deferred scan.
        let huge = Mat::from_fn(100, 1, |k, _| 1e200 * (k as f64).sin());
        assert!(!matches!(identify(&[huge.as_ref()], &opts), Err(Error::NonFinite { .. })));
    }

    #[test]
    fn strided_input_gives_the_same_gram() {
        let y = Mat::from_fn(40, 1, |k, _| (k as f64 * 0.9).cos());
        let wide = Mat::from_fn(1, 40, |_, k| y[(k, 0)]);
        let mut g1 = Mat::zeros(4, 4);
        let mut g2 = Mat::zeros(4, 4);
        accumulate_gram(y.as_ref(), 4, &mut g1);
        accumulate_gram(wide.transpose(), 4, &mut g2);
        assert_eq!(g1, g2);
    }

    /// The population covariance of `[Y-; Y+]`: block `(a, b)` is `Lambda(a - b)`, with
    /// `Lambda(0) = C Gamma C' + R` and `Lambda(t) = C A^{t-1} (A Gamma C' + K R)`.
    fn population_covariance(model: &InnovationsModel, p: usize, f: usize) -> Mat<f64> {
        let (a, c, k, r) = (model.a(), model.c(), model.k(), model.r());
        let m = model.m();
        let gamma = crate::lyapunov::discrete_lyapunov(a, (k * r * k.transpose()).as_ref()).unwrap().unwrap();
        let g = a * &gamma * c.transpose() + k * r;
        let mut lambda = vec![c * &gamma * c.transpose() + r];
        let mut ap = Mat::<f64>::identity(model.n(), model.n());
        for _ in 1..p + f {
            lambda.push(c * &ap * &g);
            ap = a * &ap;
        }
        let s = p + f;
        Mat::from_fn(m * s, m * s, |i, j| {
            let (a_blk, b_blk) = (i / m, j / m);
            if a_blk >= b_blk {
                lambda[a_blk - b_blk][(i % m, j % m)]
            } else {
                lambda[b_blk - a_blk][(j % m, i % m)]
            }
        })
    }

    fn markov_error(truth: &InnovationsModel, id: &IdentifiedModel) -> f64 {
        let t = markov_parameters(truth.a(), truth.c(), truth.k(), 10);
        let e = markov_parameters(id.model.a(), id.model.c(), id.model.k(), 10);
        let scale = t.iter().map(|m| m.norm_max()).fold(0.0, f64::max);
        t.iter().zip(&e).map(|(x, y)| (x - y).norm_max()).fold(0.0, f64::max) / scale
    }

    #[test]
    fn exact_covariances_recover_the_truth_up_to_truncation() {
        // With population covariances the only error is the truncation of the past,
        // which decays like rho(A - K C)^p.
        let truth = paper();
        let mut errors = Vec::new();
        for h in [5, 10, 20] {
            for weighting in [Weighting::Moesp, Weighting::Identity] {
                let opts = IdentifyOptions { past: h, future: h, weighting, ..IdentifyOptions::paper(Order::Fixed(3)) };
                let id = realize(population_covariance(&truth, h, h).as_ref(), 1, &opts, 0, 1).unwrap();
                let e = markov_error(&truth, &id);
                if weighting == Weighting::Moesp {
                    errors.push(e);
                }
                // R^ is the one-step prediction error of the truncated regression.
                let r_err = (id.model.r()[(0, 0)] - truth.r()[(0, 0)]).abs() / truth.r()[(0, 0)];
                assert!(r_err < 10.0 * e.max(1e-13), "h = {h}: R^ error {r_err:e}, Markov error {e:e}");
            }
        }
        assert!(errors[0] > 1e-3 && errors[0] < 1e-1, "p = f = 5: {:e}", errors[0]);
        assert!(errors[1] < 1e-5, "p = f = 10: {:e}", errors[1]);
        assert!(errors[2] < 1e-11, "p = f = 20: {:e}", errors[2]);
    }

    #[test]
    fn exact_covariances_recover_distinct_eigenvalues() {
        // Eigenvalues of a defective A move like the square root of a perturbation, so this
        // check uses a system with distinct ones (2 outputs, 3 states).
        let truth = InnovationsModel::new(
            faer::mat![[0.7, 0.2, 0.0], [0.0, -0.5, 0.3], [0.0, 0.0, 0.3]],
            faer::mat![[1.0, 0.0, 1.0], [0.0, 1.0, 0.5]],
            faer::mat![[0.4, 0.1], [0.0, 0.3], [0.2, 0.0]],
            faer::mat![[1.0, 0.2], [0.2, 0.5]],
        )
        .unwrap();
        let opts = IdentifyOptions { past: 20, future: 20, ..IdentifyOptions::paper(Order::Fixed(3)) };
        let id = realize(population_covariance(&truth, 20, 20).as_ref(), 2, &opts, 0, 1).unwrap();
        let mut want: Vec<f64> = [0.7, -0.5, 0.3].into();
        let mut got: Vec<f64> = crate::linalg::eigenvalues(id.model.a()).unwrap().iter().map(|z| z.re).collect();
        want.sort_by(f64::total_cmp);
        got.sort_by(f64::total_cmp);
        for (g, w) in got.iter().zip(&want) {
            assert!((g - w).abs() < 1e-10, "eigenvalue {g} vs {w}");
        }
        // The column space of G^ is range(O_f) exactly, so A^ and C^ are exact; K^ and R^
        // carry the truncation bias rho(A - K C)^p (about 0.6^p here), gone at p = 40.
        let opts = IdentifyOptions { past: 40, future: 40, ..opts };
        let id = realize(population_covariance(&truth, 40, 40).as_ref(), 2, &opts, 0, 1).unwrap();
        let e = markov_error(&truth, &id);
        assert!(e < 1e-8, "Markov error {e:e}");
        assert!((id.model.r() - truth.r()).norm_max() < 1e-8);
    }

    #[test]
    fn auto_order_finds_the_true_order() {
        use crate::simulate::simulate_innovations;
        let paper = paper();
        let two_out = InnovationsModel::new(
            faer::mat![[0.9, 0.3, 0.0, 0.0], [-0.3, 0.9, 0.0, 0.0], [0.0, 0.0, 0.6, 0.0], [0.0, 0.0, 0.0, -0.7]],
            faer::mat![[1.0, 0.0, 1.0, 0.5], [0.0, 1.0, 0.5, 1.0]],
            faer::mat![[0.5, 0.1], [0.0, 0.4], [0.3, 0.0], [0.2, 0.3]],
            faer::mat![[1.0, 0.1], [0.1, 0.8]],
        )
        .unwrap();
        for (truth, n, p) in [(&paper, 3, 10), (&two_out, 4, 6)] {
            let y = simulate_innovations(truth, 20_000, 5, false).unwrap().outputs;
            let opts = IdentifyOptions { past: p, future: p, ..IdentifyOptions::paper(Order::Auto) };
            let id = identify(&[y.as_ref()], &opts).unwrap();
            let sel = id.order_selection.as_ref().unwrap();
            assert_eq!(sel.order, n, "criterion {:?}", sel.criterion);
            assert_eq!(id.model.n(), n);
        }
    }

    #[test]
    fn two_trajectories_sum_their_gram_matrices() {
        use crate::simulate::simulate_innovations;
        let truth = paper();
        let y1 = simulate_innovations(&truth, 700, 1, false).unwrap().outputs;
        let y2 = simulate_innovations(&truth, 900, 2, false).unwrap().outputs;
        let opts = IdentifyOptions::with_order(Order::Fixed(3));
        let both = identify(&[y1.as_ref(), y2.as_ref()], &opts).unwrap();
        assert_eq!(both.samples, 1600);
        assert_eq!(both.columns, 1600 - 2 * 9);
        let mut g = Mat::zeros(10, 10);
        accumulate_gram(y1.as_ref(), 10, &mut g);
        accumulate_gram(y2.as_ref(), 10, &mut g);
        let cov = Mat::from_fn(10, 10, |i, j| if i <= j { g[(i, j)] } else { g[(j, i)] } / both.columns as f64);
        let direct = realize(cov.as_ref(), 1, &opts, 1600, both.columns).unwrap();
        assert_eq!(direct.singular_values, both.singular_values);
        // Not the same as concatenating: the stacks must not straddle the seam.
        let cat = Mat::from_fn(1600, 1, |k, _| if k < 700 { y1[(k, 0)] } else { y2[(k - 700, 0)] });
        let joined = identify(&[cat.as_ref()], &opts).unwrap();
        assert_ne!(joined.singular_values, both.singular_values);
    }

    #[test]
    fn invalid_inputs_are_named() {
        let y = Mat::from_fn(100, 1, |k, _| (k as f64).sin());
        let opts = IdentifyOptions::with_order(Order::Fixed(3));
        let bad = |o: IdentifyOptions| identify(&[y.as_ref()], &o).unwrap_err();
        assert!(matches!(bad(IdentifyOptions { past: 0, ..opts }), Error::InvalidOption { .. }));
        assert!(matches!(bad(IdentifyOptions { order: Order::Fixed(6), ..opts }), Error::OrderTooLarge { .. }));
        assert!(matches!(
            bad(IdentifyOptions { order: Order::Fixed(5), ..opts }),
            Error::OrderTooLarge { .. } // (f - 1) m = 4 < 5
        ));
        let short = Mat::from_fn(12, 1, |k, _| (k as f64).sin());
        assert!(matches!(identify(&[short.as_ref()], &opts).unwrap_err(), Error::TooFewSamples { .. }));
        let zero = Mat::<f64>::zeros(100, 1);
        assert!(matches!(identify(&[zero.as_ref()], &opts).unwrap_err(), Error::SingularCovariance { .. }));
        // A pure sinusoid (rank 2 windows): its smallest eigenvalue comes out of the solver a
        // rounding error below zero, which the message must not report as a negative
        // reciprocal condition number.
        let sine = Mat::from_fn(500, 1, |k, _| (0.3 * k as f64).sin());
        match identify(&[sine.as_ref()], &opts).unwrap_err() {
            Error::SingularCovariance { rcond, .. } => assert!((0.0..1e-12).contains(&rcond), "rcond {rcond:e}"),
            other => panic!("expected SingularCovariance, got {other}"),
        }
        let mut nan = y.clone();
        nan[(10, 0)] = f64::NAN;
        assert!(matches!(identify(&[nan.as_ref()], &opts).unwrap_err(), Error::NonFinite { .. }));
        assert!("3x".parse::<Order>().is_err());
        assert!("pca".parse::<Weighting>().is_err());
    }
}
