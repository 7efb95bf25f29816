//! [`Refine::Auto`]: when the prediction-error refinement pays (docs/accuracy.md, "Where
//! PEM starts to pay" and "Outside the benchmark: random systems").
//!
//! Output-only data are refined when both hold:
//! - the record holds at least [`AUTO_SAMPLES_PER_PARAMETER`] counted output values per
//!   free parameter of the refinement;
//! - the order `n` is at most [`AUTO_EXCESS_ORDER`] above the order `a` the canonical
//!   correlations support (the one [`Order::Auto`](super::Order::Auto) chooses on the same
//!   data and horizons). Computed only when the first holds and the order was fixed (with
//!   [`Order::Auto`](super::Order::Auto), `a = n`).
//!
//! With measured inputs the threshold is [`AUTO_SAMPLES_PER_PARAMETER_WITH_INPUTS`] and the
//! order test does not apply: on random systems driven by a white input PEM was the better
//! in 91 of 100, and the test would have kept the covariance route in 63 of them
//! (docs/accuracy.md, "With measured inputs the test is not made").

use faer::MatRef;

use super::Refine;

/// [`Refine::Auto`] refines output-only data when `N m >= AUTO_SAMPLES_PER_PARAMETER d`: `N`
/// the residuals PEM would count (each trajectory's samples past the burn-in `p`), `m` the
/// outputs, `d = 2 n m` PEM's free parameters. Below it, on the accuracy benchmark's systems,
/// PEM's own small-sample variance outweighs the subspace estimate's bias (docs/accuracy.md,
/// "Where PEM starts to pay").
pub const AUTO_SAMPLES_PER_PARAMETER: f64 = 100.0;

/// The same threshold with measured inputs: 0, so `auto` always refines there (PEM measured
/// better than the subspace estimate at 45-50 samples per parameter already, docs/inputs.md;
/// `d` then also counts `B` and, with feedthrough, `D`).
pub const AUTO_SAMPLES_PER_PARAMETER_WITH_INPUTS: f64 = 0.0;

/// [`Refine::Auto`] does not refine output-only data whose order `n` exceeds the order `a`
/// the canonical correlations support by more than this (`n > a + 1`). Such a model carries
/// parameters for modes the record barely excites; there the maximum-likelihood estimate
/// pays for them in variance more than the subspace estimate's truncation costs in bias
/// (random systems at their true order, docs/accuracy.md, "Outside the benchmark"). One
/// state of slack keeps the refinement on the benchmark's systems, where `a = n - 1` is
/// common at a few hundred values per parameter and PEM at the true order pays.
pub const AUTO_EXCESS_ORDER: usize = 1;

/// What [`Refine::Auto`] decided.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AutoRefine {
    /// Counted output values per free parameter of the refinement, `N m / d`.
    pub samples_per_parameter: f64,
    /// The order `a` the canonical correlations support (Bauer's criterion, the choice of
    /// [`Order::Auto`](super::Order::Auto)), when the order test was made: output-only data
    /// with `samples_per_parameter` at least the threshold; else `None`.
    pub supported_order: Option<usize>,
    /// Whether the refinement ran: `samples_per_parameter` at least the threshold
    /// ([`AUTO_SAMPLES_PER_PARAMETER`] or, with inputs,
    /// [`AUTO_SAMPLES_PER_PARAMETER_WITH_INPUTS`]) and, when `supported_order` is `Some(a)`,
    /// `n <= a + AUTO_EXCESS_ORDER`.
    pub refined: bool,
}

impl Refine {
    /// Whether to refine a model of `d` free parameters on `counted` residuals of `m`
    /// outputs, [`Refine::Auto`] by the samples per parameter `threshold` alone, and the
    /// record of its decision (`None` for the other two). The order test is
    /// [`AutoRefine::with_supported_order`].
    pub fn resolve(self, counted: usize, m: usize, d: usize, threshold: f64) -> (bool, Option<AutoRefine>) {
        match self {
            Refine::None => (false, None),
            Refine::Pem => (true, None),
            Refine::Auto => {
                let samples_per_parameter = (counted * m) as f64 / d.max(1) as f64;
                let refined = samples_per_parameter >= threshold;
                (refined, Some(AutoRefine { samples_per_parameter, supported_order: None, refined }))
            }
        }
    }
}

impl AutoRefine {
    /// The decision with the order test for a model of order `n` and the supported order `a`.
    pub fn with_supported_order(self, n: usize, a: usize) -> Self {
        Self { supported_order: Some(a), refined: self.refined && n <= a + AUTO_EXCESS_ORDER, ..self }
    }
}

/// Residuals PEM counts over `trajectories` with a burn-in of `burn_in` samples each (the
/// `N` of [`Refine::resolve`] and of the consistency check).
pub(crate) fn counted_residuals(trajectories: &[MatRef<'_, f64>], burn_in: usize) -> usize {
    trajectories.iter().map(|y| y.nrows().saturating_sub(burn_in)).sum()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_order_test_only_narrows_a_decision_to_refine() {
        let (_, yes) = Refine::Auto.resolve(1000, 1, 4, AUTO_SAMPLES_PER_PARAMETER);
        let yes = yes.unwrap();
        assert!(yes.refined && yes.supported_order.is_none());
        assert!(yes.with_supported_order(3, 2).refined);
        assert!(yes.with_supported_order(2, 2).refined);
        let no = yes.with_supported_order(4, 2);
        assert!(!no.refined && no.supported_order == Some(2));
        let (_, short) = Refine::Auto.resolve(100, 1, 4, AUTO_SAMPLES_PER_PARAMETER);
        assert!(!short.unwrap().with_supported_order(1, 5).refined);
    }
}
