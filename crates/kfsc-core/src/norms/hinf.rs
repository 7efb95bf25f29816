//! `||G||_Hinf` by the two-step level iteration of Boyd, Balakrishnan, Bruinsma and
//! Steinbuch in its discrete-time form. For a level `gamma`, `gamma` is a singular value of
//! `G(e^{j w})` exactly when `z = e^{j w}` is a generalized eigenvalue of the pencil
//! `F xi = z E xi` in `xi = [x; p; u; v]`,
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

use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::gevd::{gevd_real, gevd_scratch, ComputeEigenvectors, GevdParams};
use faer::{Mat, Par, Spec};

use super::StateSpace;
use crate::error::{Error, Result};
use crate::linalg::{spectral_norm, C64};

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
