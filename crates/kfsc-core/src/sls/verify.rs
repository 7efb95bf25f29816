//! The checks every returned response passes: the FIR equalities of problem (7), relative
//! to the size of the responses, and the norm bound.

use faer::MatRef;

use crate::error::{Error, Result};

use super::FirResponses;

/// Largest accepted residual of the recursion and of the terminal constraint, relative to
/// the size of the terms that must cancel ([`equality_scale`]).
/// The recursion itself produces residuals at rounding level (about 1e-16); the terminal
/// constraint is met through gains that divide by singular values of at least `1e-11`
/// relative, so a miss above this tolerance is a failure, not rounding.
pub(super) const EQUALITY_TOL: f64 = 1e-9;

/// Accepted relative excess of the response norm over the bound.
pub(super) const NORM_TOL: f64 = 1e-9;

/// The verified residuals of a set of responses.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ResponseChecks {
    /// `max_t ||Phi_w,t+1 - Phi_w,t A^ - Phi_v,t C^||_F` and `||Phi_w,1 - I||_F`, relative to
    /// `||Phi_w||_H2 ||A^||_F + sum_j ||Phi_v e_j||_H2 ||e_j' C^||`, the size of the terms
    /// that cancel, per output channel.
    pub recursion_residual: f64,
    /// `||Phi_w,T A^ + Phi_v,T C^||_F`, relative to the same scale.
    pub terminal_residual: f64,
    /// `||[Phi_w Phi_v]||_H2 / C - 1` (negative when the bound is inactive); NaN when no bound applies.
    pub norm_excess: f64,
}

/// Checks `responses` against the equalities of problem (7) and, when given, the bound;
/// [`Error::Verification`] with the numbers when a check fails.
pub(super) fn verify(
    what: &str,
    responses: &FirResponses,
    a: MatRef<'_, f64>,
    c: MatRef<'_, f64>,
    bound: Option<f64>,
) -> Result<ResponseChecks> {
    let n = a.nrows();
    let fail = |detail: String| Error::Verification { what: what.to_string(), detail };
    let norm = responses.response_norm();
    let finite = responses.phi_w.iter().chain(&responses.phi_v).all(|p| p.is_all_finite());
    if !finite || !norm.is_finite() {
        return Err(fail("the responses are not finite".into()));
    }
    let (phi_w, phi_v) = (&responses.phi_w, &responses.phi_v);
    let horizon = phi_w.len();
    if horizon == 0 || phi_v.len() != horizon || phi_v.iter().any(|v| v.ncols() != c.nrows()) {
        return Err(fail(format!("{} Phi_w and {} Phi_v taps", horizon, phi_v.len())));
    }
    let scale = equality_scale(responses, a, c);
    let mut first = phi_w[0].to_owned();
    for i in 0..n {
        first[(i, i)] -= 1.0;
    }
    let mut recursion = first.norm_l2();
    for t in 1..horizon {
        let miss = &phi_w[t] - (&phi_w[t - 1] * a + &phi_v[t - 1] * c);
        recursion = recursion.max(miss.norm_l2());
    }
    let terminal = (&phi_w[horizon - 1] * a + &phi_v[horizon - 1] * c).norm_l2();
    // An exact zero is zero relative to any scale: with A^ = 0 the least-norm responses have
    // Phi_v = 0 and every term is zero (the scale too), and 0 / 0 must not fail the check.
    let relative = |r: f64| if r == 0.0 { 0.0 } else { r / scale };
    let (recursion, terminal) = (relative(recursion), relative(terminal));
    if recursion.is_nan() || recursion > EQUALITY_TOL {
        return Err(fail(format!(
            "recursion residual {recursion:e} relative to the responses (tolerance {EQUALITY_TOL:e})"
        )));
    }
    if terminal.is_nan() || terminal > EQUALITY_TOL {
        return Err(fail(format!(
            "terminal residual ||Phi_w,T A + Phi_v,T C||_F = {:e}, {terminal:e} relative to the responses \
             (||[Phi_w Phi_v]||_H2 = {norm:e}; tolerance {EQUALITY_TOL:e})",
            terminal * scale
        )));
    }
    let norm_excess = match bound {
        Some(bound) => {
            let excess = norm / bound - 1.0;
            if excess.is_nan() || excess > NORM_TOL {
                return Err(fail(format!(
                    "||[Phi_w Phi_v]||_H2 = {norm} exceeds the bound C = {bound} by {excess:e} relative (tolerance {NORM_TOL:e})"
                )));
            }
            excess
        }
        None => f64::NAN,
    };
    Ok(ResponseChecks { recursion_residual: recursion, terminal_residual: terminal, norm_excess })
}

/// The size of the terms of the FIR equalities, `||Phi_w||_H2 ||A^||_F + sum_j ||Phi_v e_j||_H2
/// ||e_j' C^||` (`e_j' C^` the row of output `j`): a bound on `Phi_w,t A^` and `Phi_v,t C^`
/// summed over the taps, per output channel, so that an output in units far smaller than
/// another's (a row of `C^` 1e10 times the other's, its column of `Phi_v` as much smaller)
/// does not inflate the scale and hide a miss; at most `||[Phi_w Phi_v]||_H2 (||A^||_F +
/// ||C^||_F)`.
fn equality_scale(responses: &FirResponses, a: MatRef<'_, f64>, c: MatRef<'_, f64>) -> f64 {
    let phi_w2: f64 = responses.phi_w.iter().map(|w| w.squared_norm_l2()).sum();
    let per_output: f64 = (0..c.nrows())
        .map(|j| {
            let col2: f64 = responses.phi_v.iter().map(|v| v.col(j).squared_norm_l2()).sum();
            col2.sqrt() * c.row(j).norm_l2()
        })
        .sum();
    phi_w2.sqrt() * a.norm_l2() + per_output
}
