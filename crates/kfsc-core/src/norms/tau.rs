//! The transient constant of Theorem 1, `tau(M, rho) = sup_{t >= 0} ||M^t||_2 rho^{-t}` for
//! `rho > rho(M)`, and the constant `inf_{rho(M) < rho < 1} tau(M, rho) / (1 - rho)` of
//! Theorem 10.
//!
//! Both come from one sequence, `l_t = log ||M^t||_2` for `t = 0, 1, ...`, computed once,
//! power by power, and kept ([`PowerNorms`]):
//!
//! ```text
//! log tau(M, rho) = max_{0 <= t < t*(rho)} (l_t - t log rho),
//! t*(rho) = min { t >= 1 : l_t <= t log rho }.
//! ```
//!
//! The maximum over `t < t*` is the supremum over all `t`: with `N = M / rho`,
//! `||N^{t*}||_2 <= 1` bounds every later power by submultiplicativity
//! (`N^{k t* + r} = (N^{t*})^k N^r`), and `t*` exists because `N^t -> 0`. A larger `rho`
//! satisfies the stopping condition at the same `t` or earlier, so the powers computed for
//! the smallest `rho` visited settle every other one: the search over `rho` costs the powers
//! once, and each evaluation is a maximum over the kept `l_t`. As a function of
//! `u = log rho`, `log tau` is that upper envelope of the lines `l_t - t u`: convex, and
//! `-log(1 - e^u)` is convex too, so `tau / (1 - rho)` is unimodal in `u` and a
//! golden-section search finds its minimum.
//!
//! Bound on the work. At most [`MAX_POWERS`] powers are computed. A `rho` so close to
//! `rho(M)` that its transient is longer ([`tau`]: an error) is left out of the search
//! ([`min_tau_over_gap`]: its objective counts as infinite, which keeps it unimodal since the
//! unsettled `rho` form an interval at the low end), and [`TauGap::truncated`] says so.
//! The powers are kept at unit norm with their scale in a separate logarithm, so neither
//! overflow nor underflow limits the horizon.

use faer::diag::Diag;
use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::matmul::matmul;
use faer::linalg::svd::{svd, svd_scratch, ComputeSvdVectors};
use faer::{Accum, Mat, MatRef, Par};

use crate::error::{Error, Result};
use crate::linalg::{check_finite, check_shape, spectral_radius};

/// The most powers of `M` computed for one matrix: `rho` this close to `rho(M)` (a transient
/// longer than a million steps) is not a useful bound.
pub const MAX_POWERS: usize = 1_000_000;

/// [`min_tau_over_gap`] searches `rho = rho(M) + s (1 - rho(M))` for `s` in
/// `[SEARCH_LOW, 1 - SEARCH_LOW]`: the open interval `(rho(M), 1)` less its ends, where
/// `tau` can need arbitrarily many powers.
const SEARCH_LOW: f64 = 1e-4;

/// Golden-section steps of the search over `rho`: the bracket in `log rho` shrinks by
/// `0.618^70`, about `1e-15`.
const RHO_STEPS: usize = 70;

/// `tau(M, rho)` and where the supremum is attained.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tau {
    /// `tau(M, rho) = sup_{t >= 0} ||M^t||_2 rho^{-t}` (Theorem 1).
    pub value: f64,
    /// The power `t` that attains it.
    pub peak: usize,
}

/// `tau(M, rho) = sup_{t >= 0} ||M^t||_2 rho^{-t}` for `rho > rho(M)` (Theorem 1), exact up
/// to rounding: the maximum over `t < t*`, with `t*` the first `t >= 1` for which
/// `||M^t||_2 <= rho^t` (module documentation).
///
/// Errors: [`Error::InvalidOption`] naming `rho` unless it is finite and above `rho(M)`, or
/// when the transient is longer than [`MAX_POWERS`] steps (`rho` too close to `rho(M)`);
/// [`Error::Shape`], [`Error::NonFinite`] naming `M`.
pub fn tau(m: MatRef<'_, f64>, rho: f64) -> Result<Tau> {
    let n = m.nrows();
    check_shape("M", m, n, n, "n x n")?;
    check_finite("M", m)?;
    let rho_m = spectral_radius(m)?;
    if !(rho.is_finite() && rho > rho_m) {
        return Err(Error::invalid("rho", rho, format!("a finite number above rho(M) = {rho_m}")));
    }
    let mut powers = PowerNorms::new(m);
    let log_rho = rho.ln();
    match powers.settle(log_rho)? {
        Some(t_star) => Ok(powers.tau(log_rho, t_star)),
        None => Err(Error::invalid(
            "rho",
            rho,
            format!("a value further above rho(M) = {rho_m}: ||(M/rho)^t|| stays above 1 for {MAX_POWERS} steps"),
        )),
    }
}

/// The minimiser of `tau(M, rho) / (1 - rho)` over `rho` in `(rho(M), 1)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TauGap {
    /// The minimising `rho`.
    pub rho: f64,
    /// `tau(M, rho)` there.
    pub tau: f64,
    /// The power attaining `tau`.
    pub peak: usize,
    /// `tau(M, rho) / (1 - rho)`, the constant of Theorem 10 (`C_KF` of the CE filter, less
    /// its system factors) and the quantity Theorem 1's condition and bound depend on.
    pub value: f64,
    /// How many powers of `M` the search computed (at most [`MAX_POWERS`]).
    pub powers: usize,
    /// Whether part of the search range was left out because its transient is longer than
    /// [`MAX_POWERS`] steps: the result is then the minimum over the rest, still exact at
    /// the returned `rho`, but the infimum could be lower at a smaller `rho`.
    pub truncated: bool,
}

/// `inf_{rho(M) < rho < 1} tau(M, rho) / (1 - rho)` (Theorem 10), by golden-section search
/// in `log rho` (the objective is unimodal there; module documentation) over
/// `rho = rho(M) + s (1 - rho(M))`, `s` in `[1e-4, 1 - 1e-4]`, with the powers of `M`
/// computed once for the whole search. Every returned number is exact at the returned
/// `rho`, so the bounds built on it hold; the infimum over the open interval can be lower
/// only when it is approached at an end, or below a truncated range
/// ([`TauGap::truncated`]).
///
/// Errors: [`Error::InvalidOption`] naming `M` when `rho(M) >= 1`, or when no `rho` of the
/// range settles within [`MAX_POWERS`] powers; [`Error::Shape`], [`Error::NonFinite`].
pub fn min_tau_over_gap(m: MatRef<'_, f64>) -> Result<TauGap> {
    check_shape("M", m, m.nrows(), m.nrows(), "n x n")?;
    check_finite("M", m)?;
    let rho_m = spectral_radius(m)?;
    if rho_m >= 1.0 {
        return Err(Error::invalid("M", format!("a matrix with rho(M) = {rho_m}"), "a stable M, rho(M) < 1"));
    }
    let gap = 1.0 - rho_m;
    let mut powers = PowerNorms::new(m);
    let mut truncated = false;
    let mut eval = |u: f64| -> Result<TauGap> {
        let rho = u.exp();
        Ok(match powers.settle(u)? {
            Some(t_star) => {
                let t = powers.tau(u, t_star);
                TauGap { rho, tau: t.value, peak: t.peak, value: t.value / (1.0 - rho), powers: 0, truncated: false }
            }
            None => {
                truncated = true;
                let inf = f64::INFINITY;
                TauGap { rho, tau: inf, peak: MAX_POWERS, value: inf, powers: 0, truncated: true }
            }
        })
    };
    // `x1 < x2`: keep the lower half when the lower point is no worse. An unsettled lower
    // point (infinite) means the minimum lies above it, whatever the upper point says.
    let lower_is_better = |f1: &TauGap, f2: &TauGap| f1.value.is_finite() && f1.value <= f2.value;
    let ratio = 0.5 * (5f64.sqrt() - 1.0);
    let (mut a, mut b) = ((rho_m + SEARCH_LOW * gap).ln(), (rho_m + (1.0 - SEARCH_LOW) * gap).ln());
    let mut x1 = b - ratio * (b - a);
    let mut x2 = a + ratio * (b - a);
    let (mut f1, mut f2) = (eval(x1)?, eval(x2)?);
    for _ in 0..RHO_STEPS {
        if lower_is_better(&f1, &f2) {
            b = x2;
            (x2, f2) = (x1, f1);
            x1 = b - ratio * (b - a);
            f1 = eval(x1)?;
        } else {
            a = x1;
            (x1, f1) = (x2, f2);
            x2 = a + ratio * (b - a);
            f2 = eval(x2)?;
        }
    }
    // The ends of the search range, in case the minimum sits on one of them.
    let mut best = if lower_is_better(&f1, &f2) { f1 } else { f2 };
    for end in [a, b] {
        let e = eval(end)?;
        if e.value < best.value {
            best = e;
        }
    }
    let computed = powers.computed();
    if !best.value.is_finite() {
        return Err(Error::invalid(
            "M",
            format!("a matrix with rho(M) = {rho_m} whose transient ||M^t|| rho^(-t) outlasts {MAX_POWERS} powers"),
            "a matrix whose powers settle within the power limit at some rho < 1",
        ));
    }
    Ok(TauGap { powers: computed, truncated, ..best })
}

/// `l_t = log ||M^t||_2` for `t = 0, 1, ...`, extended on demand (module documentation).
///
/// A singular value decomposition per power is what most of the cost would be, and it is
/// mostly not needed: once the powers are dominated by one direction, the Frobenius norm
/// (an upper bound) and `||M^t v||` for a power-iteration vector `v` (a lower bound) agree
/// to the rounding level. A power's decomposition is computed only when they differ by more
/// than [`BOUNDS_AGREE`] in the logarithm; otherwise `l_t` is the upper bound, within that
/// of the exact value, so every `tau` built on it is an upper bound exact to about `1e-13`.
struct PowerNorms<'a> {
    m: MatRef<'a, f64>,
    /// `M^t / exp(scale)`, of unit Frobenius norm (zero once a power vanishes).
    power: Mat<f64>,
    /// The next product, swapped with `power`.
    next: Mat<f64>,
    /// `log` of the factor taken out of `power`.
    scale: f64,
    /// `l_t`, `t = 0 .. logs.len() - 1` (`-inf` for a zero power).
    logs: Vec<f64>,
    /// The power-iteration vector (unit length) and its image under `power`.
    v: Mat<f64>,
    w: Mat<f64>,
    /// Singular values of the current power.
    singular: Diag<f64>,
    /// Scratch of the singular value decomposition, allocated once.
    buffer: MemBuffer,
}

/// Largest difference between the logarithms of the upper and lower bound on `||M^t||_2`
/// for which the upper bound is taken as `l_t` without a singular value decomposition.
const BOUNDS_AGREE: f64 = 1e-13;

impl<'a> PowerNorms<'a> {
    fn new(m: MatRef<'a, f64>) -> Self {
        let n = m.nrows();
        let v = Mat::from_fn(n, 1, |i, _| 1.0 + i as f64 / n as f64);
        let v_norm = v.norm_l2();
        PowerNorms {
            m,
            power: Mat::identity(n, n),
            next: Mat::zeros(n, n),
            scale: 0.0,
            logs: vec![0.0],
            v: Mat::from_fn(n, 1, |i, _| v[(i, 0)] / v_norm),
            w: Mat::zeros(n, 1),
            singular: Diag::zeros(n),
            buffer: MemBuffer::new(svd_scratch::<f64>(
                n,
                n,
                ComputeSvdVectors::No,
                ComputeSvdVectors::No,
                Par::Seq,
                Default::default(),
            )),
        }
    }

    /// Powers computed so far (beyond `M^0`).
    fn computed(&self) -> usize {
        self.logs.len() - 1
    }

    /// Appends `l_{t+1}`.
    fn push(&mut self) -> Result<()> {
        let last = *self.logs.last().unwrap_or(&0.0);
        if last == f64::NEG_INFINITY {
            // M^t = 0 and so is every later power.
            self.logs.push(f64::NEG_INFINITY);
            return Ok(());
        }
        matmul(&mut self.next, Accum::Replace, &self.power, self.m, 1.0, Par::Seq);
        std::mem::swap(&mut self.power, &mut self.next);
        let upper = self.power.norm_l2();
        if !upper.is_finite() {
            return Err(Error::Verification {
                what: "powers of M (tau)".into(),
                detail: format!("||M^{}|| / exp({}) is not finite", self.logs.len(), self.scale),
            });
        }
        if upper == 0.0 {
            self.logs.push(f64::NEG_INFINITY);
            return Ok(());
        }
        // Lower bound ||X v|| (v of unit length), then one power-iteration step v <- X' X v.
        matmul(&mut self.w, Accum::Replace, &self.power, &self.v, 1.0, Par::Seq);
        let lower = self.w.norm_l2();
        matmul(&mut self.v, Accum::Replace, self.power.transpose(), &self.w, 1.0, Par::Seq);
        let v_norm = self.v.norm_l2();
        if v_norm > 0.0 {
            self.v *= faer::Scale(1.0 / v_norm);
        }
        let norm = if lower > 0.0 && upper.ln() - lower.ln() <= BOUNDS_AGREE {
            upper
        } else {
            svd(
                self.power.as_ref(),
                self.singular.as_mut(),
                None,
                None,
                Par::Seq,
                MemStack::new(&mut self.buffer),
                Default::default(),
            )
            .map_err(|_| Error::Decomposition { what: "singular values of a power of M".into() })?;
            self.singular.column_vector().iter().copied().fold(0.0, f64::max)
        };
        self.logs.push(self.scale + norm.ln());
        // Keep the stored power at unit Frobenius norm: no overflow or underflow however long
        // the transient.
        self.power *= faer::Scale(1.0 / upper);
        self.scale += upper.ln();
        Ok(())
    }

    /// `t*` for `log rho`: the first `t >= 1` with `l_t <= t log rho`, computing powers as
    /// needed up to [`MAX_POWERS`]; `None` when it is not reached.
    fn settle(&mut self, log_rho: f64) -> Result<Option<usize>> {
        let settled = |t: usize, l: f64| l <= t as f64 * log_rho;
        if let Some(t) = (1..self.logs.len()).find(|&t| settled(t, self.logs[t])) {
            return Ok(Some(t));
        }
        while self.computed() < MAX_POWERS {
            self.push()?;
            let t = self.computed();
            if settled(t, self.logs[t]) {
                return Ok(Some(t));
            }
        }
        Ok(None)
    }

    /// `tau(M, rho)` from `l_0 .. l_{t*-1}`.
    fn tau(&self, log_rho: f64, t_star: usize) -> Tau {
        let (peak, log_value) = self.logs[..t_star]
            .iter()
            .enumerate()
            .map(|(t, l)| (t, l - t as f64 * log_rho))
            .fold((0, 0.0), |best, x| if x.1 > best.1 { x } else { best });
        Tau { value: log_value.exp(), peak }
    }
}
