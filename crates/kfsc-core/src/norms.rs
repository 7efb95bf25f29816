//! System norms of stable discrete-time state-space systems, and the transient constant
//! `tau` of the paper's Theorem 1.
//!
//! A system `G(z) = D + C (zI - A)^{-1} B = sum_{t >= 0} G_t z^{-t}` with `G_0 = D`,
//! `G_t = C A^{t-1} B`, and `rho(A) < 1`. In the paper's Notation paragraph:
//!
//! ```text
//! ||G||_H2^2 = sum_{t >= 0} ||G_t||_F^2 = ||D||_F^2 + tr(C P C'),   P = A P A' + B B'
//! ||G||_Hinf = sup_{|z| = 1} ||G(z)||_2
//! ```
//!
//! H2 comes from the controllability Gramian `P`, one discrete Lyapunov solve
//! ([`crate::lyapunov::discrete_lyapunov`]). Hinf is computed by the two-step algorithm of
//! Boyd, Balakrishnan, Bruinsma and Steinbuch in its discrete-time form. For a level
//! `gamma`, `gamma` is a singular value of `G(e^{j w})` exactly when `z = e^{j w}` is a
//! generalized eigenvalue of the pencil `F xi = z E xi` in `xi = [x; p; u; v]`,
//!
//! ```text
//!     [ A   0   B      0     ]        [ I  0   0  0  ]
//! F = [ 0   I   0      0     ],   E = [ 0  A'  0  C' ]
//!     [ C   0   D   -gamma I ]        [ 0  0   0  0  ]
//!     [ 0   B' -gamma I   D' ]        [ 0  0   0  0  ]
//! ```
//!
//! (rows: `z x = A x + B u`, `p = z (A' p + C' v)`, `G(z) u = gamma v`, `G~(z) v = gamma u`
//! with `G~(z) = G(1/z)'`, which is `G(z)^*` on the circle). The iteration keeps a lower
//! bound `lb`, attained at a frequency; at `gamma = (1 + 2 tol) lb` it finds the frequencies
//! where the pencil has eigenvalues on the unit circle, and evaluates `||G||` at the
//! midpoints of consecutive ones, where the gain exceeds `gamma`. When no eigenvalue is on
//! the circle, `||G||_Hinf <= gamma`: the result is certified to the relative tolerance
//! [`HINF_RELATIVE_TOLERANCE`], and a final golden-section search around the peak
//! frequency refines the attained value further. The convergence is quadratic.
//!
//! `tau(M, rho) = sup_{t >= 0} ||M^t||_2 rho^{-t}` for `rho > rho(M)` is computed exactly:
//! with `N = M / rho`, the first `t* >= 1` with `||N^{t*}||_2 <= 1` bounds every later
//! power by submultiplicativity (`N^{k t* + r} = (N^{t*})^k N^r`), so the supremum is the
//! maximum over `t < t*`, and `t*` exists because `N^t -> 0`. The constant of Theorem 10,
//! `inf_{rho > rho(M)} tau(M, rho) / (1 - rho)`, is minimised by a golden-section search in
//! `log rho`: `log tau(M, rho) = max_t (log ||M^t|| - t log rho)` is a maximum of affine
//! functions of `log rho`, and `-log(1 - rho)` is convex in it too, so the objective is
//! unimodal.

use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::gevd::{gevd_real, gevd_scratch, ComputeEigenvectors, GevdParams};
use faer::linalg::solvers::Solve;
use faer::{Mat, MatRef, Par, Spec};

use crate::error::{Error, Result};
use crate::linalg::{check_finite, check_shape, spectral_norm, spectral_radius, C64};
use crate::lyapunov::discrete_lyapunov;

/// Relative tolerance of [`hinf_norm`]: the returned value `v` satisfies
/// `v <= ||G||_Hinf <= (1 + 2e-10) v` (the certificate of the last pencil step; the golden
/// section refinement makes `v` closer still).
pub const HINF_RELATIVE_TOLERANCE: f64 = 1e-10;

/// Distance `| |z| - 1 |` within which a pencil eigenvalue counts as on the unit circle.
/// Loose on purpose: a spurious crossing only costs an evaluation (the iteration stops
/// when the midpoints do not improve on the level), while a missed one would stop it early.
const UNIT_CIRCLE_TOLERANCE: f64 = 1e-6;

/// Pencil steps of the Hinf iteration; it converges quadratically, in a handful.
const MAX_HINF_STEPS: usize = 60;

/// Golden-section steps of the final refinement: `0.618^80` shrinks the bracket below
/// `1e-16` of its width.
const GOLDEN_STEPS: usize = 80;

/// Powers of `M / rho` that [`tau`] computes before giving up; `rho` this close to
/// `rho(M)` (a transient longer than a million steps) is not a useful bound.
const MAX_POWERS: usize = 1_000_000;

/// [`min_tau_over_gap`] searches `rho = rho(M) + s (1 - rho(M))` for `s` in
/// `[SEARCH_LOW, 1 - SEARCH_LOW]`: the open interval `(rho(M), 1)` less its ends, where
/// `tau` can need arbitrarily many powers.
const SEARCH_LOW: f64 = 1e-4;

/// Golden-section steps of the search over `rho`: the bracket in `log rho` shrinks by
/// `0.618^70`, about `1e-15`.
const RHO_STEPS: usize = 70;

/// A stable discrete-time system `G(z) = D + C (zI - A)^{-1} B`, validated.
#[derive(Debug, Clone, PartialEq)]
pub struct StateSpace {
    a: Mat<f64>,
    b: Mat<f64>,
    c: Mat<f64>,
    d: Mat<f64>,
}

impl StateSpace {
    /// Validates and copies `A` (`n x n`), `B` (`n x q`), `C` (`p x n`), `D` (`p x q`).
    ///
    /// Errors: [`Error::Shape`] or [`Error::NonFinite`] naming the matrix, and
    /// [`Error::InvalidOption`] naming `A` when `rho(A) >= 1` (the norms are of stable
    /// systems).
    pub fn new(a: MatRef<'_, f64>, b: MatRef<'_, f64>, c: MatRef<'_, f64>, d: MatRef<'_, f64>) -> Result<Self> {
        let (n, q, p) = (a.nrows(), b.ncols(), c.nrows());
        check_shape("A", a, n, n, "n x n")?;
        check_shape("B", b, n, q, "n x q, as A")?;
        check_shape("C", c, p, n, "p x n, as A")?;
        check_shape("D", d, p, q, "p x q, as C and B")?;
        for (name, x) in [("A", a), ("B", b), ("C", c), ("D", d)] {
            check_finite(name, x)?;
        }
        let rho = spectral_radius(a)?;
        if rho >= 1.0 {
            return Err(Error::invalid("A", format!("a matrix with rho(A) = {rho}"), "a stable A, rho(A) < 1"));
        }
        Ok(Self { a: a.to_owned(), b: b.to_owned(), c: c.to_owned(), d: d.to_owned() })
    }

    /// The resolvent `R_M = (zI - M)^{-1}` of the Notation paragraph: `A = M`, `B = C = I`,
    /// `D = 0`, so that `G_t = M^{t-1}` for `t >= 1`.
    pub fn resolvent(m: MatRef<'_, f64>) -> Result<Self> {
        let n = m.nrows();
        let id = Mat::<f64>::identity(n, n);
        Self::new(m, id.as_ref(), id.as_ref(), Mat::zeros(n, n).as_ref())
    }

    /// `G(z) = D + C (zI - A)^{-1} B` at one complex point (not a pole).
    pub fn frequency_response(&self, z: C64) -> Mat<C64> {
        let n = self.a.nrows();
        let pencil = Mat::from_fn(n, n, |i, j| {
            let diag = if i == j { z } else { C64::new(0.0, 0.0) };
            diag - C64::new(self.a[(i, j)], 0.0)
        });
        let b = Mat::from_fn(n, self.b.ncols(), |i, j| C64::new(self.b[(i, j)], 0.0));
        let x = pencil.partial_piv_lu().solve(&b);
        let c = Mat::from_fn(self.c.nrows(), n, |i, j| C64::new(self.c[(i, j)], 0.0));
        let cx = &c * &x;
        Mat::from_fn(self.d.nrows(), self.d.ncols(), |i, j| cx[(i, j)] + C64::new(self.d[(i, j)], 0.0))
    }

    /// `||G(e^{j w})||_2`, the largest singular value of the frequency response at `w`
    /// (radians per sample).
    pub fn gain(&self, w: f64) -> Result<f64> {
        let g = self.frequency_response(C64::new(w.cos(), w.sin()));
        if g.nrows() == 0 || g.ncols() == 0 {
            return Ok(0.0);
        }
        let s = g
            .singular_values()
            .map_err(|_| Error::Decomposition { what: "singular value decomposition of G(e^{jw})".into() })?;
        Ok(s.first().copied().unwrap_or(0.0))
    }
}

/// `||G||_H2 = sqrt(||D||_F^2 + tr(C P C'))` with `P = A P A' + B B'` the controllability
/// Gramian: the square root of `sum_{t >= 0} ||G_t||_F^2` (Notation paragraph).
pub fn h2_norm(sys: &StateSpace) -> Result<f64> {
    let bb = &sys.b * sys.b.transpose();
    let p = discrete_lyapunov(sys.a.as_ref(), bb.as_ref())?.ok_or_else(|| {
        Error::invalid("A", "a matrix within 1e-12 of the unit circle", "a stable A, rho(A) < 1 - 1e-12")
    })?;
    let cp = &sys.c * &p;
    let mut trace = 0.0;
    for i in 0..sys.c.nrows() {
        for j in 0..sys.c.ncols() {
            trace += cp[(i, j)] * sys.c[(i, j)];
        }
    }
    Ok((sys.d.squared_norm_l2() + trace.max(0.0)).sqrt())
}

/// The Hinf norm and where it is attained.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HinfNorm {
    /// `||G||_Hinf = sup_w ||G(e^{j w})||_2`, to the relative tolerance
    /// [`HINF_RELATIVE_TOLERANCE`] (a lower bound: the gain actually attained).
    pub value: f64,
    /// The frequency `w` in `[0, pi]` (radians per sample) where `value` is attained.
    pub frequency: f64,
    /// Pencil steps the iteration took.
    pub iterations: usize,
}

/// `||G||_Hinf = sup_{|z|=1} ||G(z)||_2` by the level iteration on the pencil of the module
/// documentation (Boyd-Balakrishnan / Bruinsma-Steinbuch: each level is set just above the
/// best gain found, rather than bisected), refined by a golden-section search around the peak.
///
/// Errors: [`Error::Decomposition`] when an eigenvalue or singular value decomposition
/// fails, [`Error::Verification`] when the iteration does not settle in 60 steps.
pub fn hinf_norm(sys: &StateSpace) -> Result<HinfNorm> {
    let d_norm = spectral_norm(sys.d.as_ref())?;
    // Starting frequencies: both ends of the circle and the angles of the poles, where a
    // lightly damped mode peaks.
    let mut start = vec![0.0, std::f64::consts::PI];
    start.extend(crate::linalg::eigenvalues(sys.a.as_ref())?.iter().map(|z| z.im.atan2(z.re).abs()));
    let (mut frequency, mut value) = (0.0, f64::NEG_INFINITY);
    for w in start {
        let g = sys.gain(w)?;
        if g > value {
            (frequency, value) = (w, g);
        }
    }
    // The mean of G over the circle is D, so the norm is at least ||D||.
    let mut level = value.max(d_norm);
    if level == 0.0 {
        return Ok(HinfNorm { value: 0.0, frequency, iterations: 0 });
    }
    let mut bracket = None;
    for iterations in 1..=MAX_HINF_STEPS {
        let gamma = (1.0 + 2.0 * HINF_RELATIVE_TOLERANCE) * level;
        let crossings = unit_circle_frequencies(sys, gamma)?;
        let mut improved = false;
        let candidates: Vec<(f64, (f64, f64))> = if crossings.len() >= 2 {
            crossings.windows(2).map(|w| (0.5 * (w[0] + w[1]), (w[0], w[1]))).collect()
        } else {
            crossings.iter().map(|&w| (w, (w, w))).collect()
        };
        for (w, br) in candidates {
            let g = sys.gain(w)?;
            if g > value {
                (frequency, value) = (w, g);
                bracket = Some(br);
            }
            improved |= g > gamma;
        }
        level = value.max(d_norm);
        if !improved {
            if let Some((lo, hi)) = bracket {
                let (w, g) = golden_maximum(sys, lo, hi)?;
                if g > value {
                    (frequency, value) = (w, g);
                }
            }
            return Ok(HinfNorm { value: value.max(d_norm), frequency, iterations });
        }
    }
    Err(Error::Verification {
        what: "Hinf norm (pencil level iteration)".into(),
        detail: format!("no convergence after {MAX_HINF_STEPS} steps (last lower bound {value:e})"),
    })
}

/// Frequencies in `[0, pi]`, ascending, where `gamma` is a singular value of `G(e^{j w})`:
/// the arguments of the unit-circle eigenvalues of the pencil `F - z E` of the module
/// documentation, built for `G / gamma` at level 1 so that its entries stay of the size of
/// the system's.
fn unit_circle_frequencies(sys: &StateSpace, gamma: f64) -> Result<Vec<f64>> {
    let (n, q, p) = (sys.a.nrows(), sys.b.ncols(), sys.c.nrows());
    let dim = 2 * n + q + p;
    let mut f = Mat::<f64>::zeros(dim, dim);
    let mut e = Mat::<f64>::zeros(dim, dim);
    // Columns: x (n), p (n), u (q), v (p). Rows: z x = A x + B u (n); p = z (A' p + C' v)
    // (n); C x + D u - v = 0 (p); B' p + D' v - u = 0 (q); with B, D divided by gamma.
    let (cp, cu, cv) = (n, 2 * n, 2 * n + q);
    let (rp, ro, ri) = (n, 2 * n, 2 * n + p);
    for i in 0..n {
        e[(i, i)] = 1.0;
        f[(rp + i, cp + i)] = 1.0;
        for j in 0..n {
            f[(i, j)] = sys.a[(i, j)];
            e[(rp + i, cp + j)] = sys.a[(j, i)];
        }
        for j in 0..q {
            f[(i, cu + j)] = sys.b[(i, j)] / gamma;
            f[(ri + j, cp + i)] = sys.b[(i, j)] / gamma;
        }
        for j in 0..p {
            e[(rp + i, cv + j)] = sys.c[(j, i)];
            f[(ro + j, i)] = sys.c[(j, i)];
        }
    }
    for i in 0..p {
        for j in 0..q {
            f[(ro + i, cu + j)] = sys.d[(i, j)] / gamma;
            f[(ri + j, cv + i)] = sys.d[(i, j)] / gamma;
        }
        f[(ro + i, cv + i)] = -1.0;
    }
    for j in 0..q {
        f[(ri + j, cu + j)] = -1.0;
    }
    let mut alpha_re = faer::diag::Diag::<f64>::zeros(dim);
    let mut alpha_im = faer::diag::Diag::<f64>::zeros(dim);
    let mut beta = faer::diag::Diag::<f64>::zeros(dim);
    // The unblocked QZ, as in the Riccati solver: faer 0.24's blocked variant is not robust.
    let mut params: Spec<GevdParams, f64> = Default::default();
    params.schur.blocking_threshold = usize::MAX;
    let mut buffer =
        MemBuffer::new(gevd_scratch::<f64>(dim, ComputeEigenvectors::No, ComputeEigenvectors::No, Par::Seq, params));
    gevd_real(
        f.as_mut(),
        e.as_mut(),
        alpha_re.as_mut(),
        alpha_im.as_mut(),
        beta.as_mut(),
        None,
        None,
        Par::Seq,
        MemStack::new(&mut buffer),
        params,
    )
    .map_err(|_| Error::Decomposition { what: "generalized eigendecomposition of the Hinf pencil".into() })?;
    let (alpha_re, alpha_im, beta) = (alpha_re.column_vector(), alpha_im.column_vector(), beta.column_vector());
    let mut out: Vec<f64> = Vec::new();
    for i in 0..dim {
        let alpha = C64::new(alpha_re[i], alpha_im[i]).norm();
        let b = beta[i].abs();
        // An infinite eigenvalue (beta = 0) is not on the circle.
        if b > 0.0 && (alpha - b).abs() <= UNIT_CIRCLE_TOLERANCE * b {
            out.push(alpha_im[i].atan2(alpha_re[i]).abs());
        }
    }
    out.sort_by(f64::total_cmp);
    out.dedup_by(|a, b| (*a - *b).abs() <= 1e-12);
    Ok(out)
}

/// The maximum of the gain on `[lo, hi]` by golden-section search, and where it is.
fn golden_maximum(sys: &StateSpace, lo: f64, hi: f64) -> Result<(f64, f64)> {
    let ratio = 0.5 * (5f64.sqrt() - 1.0);
    let (mut a, mut b) = (lo, hi);
    let mut x1 = b - ratio * (b - a);
    let mut x2 = a + ratio * (b - a);
    let (mut g1, mut g2) = (sys.gain(x1)?, sys.gain(x2)?);
    for _ in 0..GOLDEN_STEPS {
        if g1 >= g2 {
            b = x2;
            (x2, g2) = (x1, g1);
            x1 = b - ratio * (b - a);
            g1 = sys.gain(x1)?;
        } else {
            a = x1;
            (x1, g1) = (x2, g2);
            x2 = a + ratio * (b - a);
            g2 = sys.gain(x2)?;
        }
    }
    Ok(if g1 >= g2 { (x1, g1) } else { (x2, g2) })
}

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
/// `||(M / rho)^t||_2 <= 1` (module documentation).
///
/// Errors: [`Error::InvalidOption`] naming `rho` unless it is finite and above `rho(M)`, or
/// when the transient is longer than a million steps (`rho` too close to `rho(M)`);
/// [`Error::Shape`], [`Error::NonFinite`] naming `M`.
pub fn tau(m: MatRef<'_, f64>, rho: f64) -> Result<Tau> {
    let n = m.nrows();
    check_shape("M", m, n, n, "n x n")?;
    check_finite("M", m)?;
    let rho_m = spectral_radius(m)?;
    if !(rho.is_finite() && rho > rho_m) {
        return Err(Error::invalid("rho", rho, format!("a finite number above rho(M) = {rho_m}")));
    }
    let scaled = Mat::from_fn(n, n, |i, j| m[(i, j)] / rho);
    let mut power = scaled.clone();
    let mut best = Tau { value: 1.0, peak: 0 };
    for t in 1..=MAX_POWERS {
        let norm = spectral_norm(power.as_ref())?;
        if norm <= 1.0 {
            return Ok(best);
        }
        if norm > best.value {
            best = Tau { value: norm, peak: t };
        }
        power = &power * &scaled;
    }
    Err(Error::invalid(
        "rho",
        rho,
        format!("a value further above rho(M) = {rho_m}: ||(M/rho)^t|| stays above 1 for {MAX_POWERS} steps"),
    ))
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
}

/// `inf_{rho(M) < rho < 1} tau(M, rho) / (1 - rho)` (Theorem 10), by golden-section search
/// in `log rho` (the objective is unimodal there; module documentation) over
/// `rho = rho(M) + s (1 - rho(M))`, `s` in `[1e-4, 1 - 1e-4]`. Every returned number is
/// exact at the returned `rho`, so the bounds built on it hold; the infimum over the open
/// interval can be lower only when it is approached at an end.
///
/// Errors: [`Error::InvalidOption`] naming `M` when `rho(M) >= 1`; as [`tau`] otherwise.
pub fn min_tau_over_gap(m: MatRef<'_, f64>) -> Result<TauGap> {
    check_shape("M", m, m.nrows(), m.nrows(), "n x n")?;
    check_finite("M", m)?;
    let rho_m = spectral_radius(m)?;
    if rho_m >= 1.0 {
        return Err(Error::invalid("M", format!("a matrix with rho(M) = {rho_m}"), "a stable M, rho(M) < 1"));
    }
    let gap = 1.0 - rho_m;
    let eval = |u: f64| -> Result<TauGap> {
        let rho = u.exp();
        let t = tau(m, rho)?;
        Ok(TauGap { rho, tau: t.value, peak: t.peak, value: t.value / (1.0 - rho) })
    };
    let ratio = 0.5 * (5f64.sqrt() - 1.0);
    let (mut a, mut b) = ((rho_m + SEARCH_LOW * gap).ln(), (rho_m + (1.0 - SEARCH_LOW) * gap).ln());
    let mut x1 = b - ratio * (b - a);
    let mut x2 = a + ratio * (b - a);
    let (mut f1, mut f2) = (eval(x1)?, eval(x2)?);
    for _ in 0..RHO_STEPS {
        if f1.value <= f2.value {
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
    let mut best = if f1.value <= f2.value { f1 } else { f2 };
    for end in [a, b] {
        let e = eval(end)?;
        if e.value < best.value {
            best = e;
        }
    }
    Ok(best)
}

#[cfg(test)]
mod tests {
    use super::*;
    use faer::mat;

    #[test]
    fn pencil_crossings_are_where_the_gain_equals_the_level() {
        let sys = StateSpace::new(
            mat![[0.5, 0.4], [-0.3, 0.7]].as_ref(),
            mat![[1.0], [0.5]].as_ref(),
            mat![[1.0, -1.0]].as_ref(),
            mat![[0.2]].as_ref(),
        )
        .unwrap();
        let peak = hinf_norm(&sys).unwrap().value;
        let level = 0.7 * peak;
        let ws = unit_circle_frequencies(&sys, level).unwrap();
        assert!(!ws.is_empty());
        for w in ws {
            let g = sys.gain(w).unwrap();
            assert!((g - level).abs() < 1e-9 * level, "gain {g} at {w} vs level {level}");
        }
    }
}
