//! Order choice by information criteria on the innovations' Gaussian likelihood.
//!
//! For each order `n = 1 .. n_max` the data are identified at order `n` and run through the
//! model's CE predictor; with the one-step errors `e_k` over the steps `k >= skip` (`T'` of
//! them) and their sample covariance `Sigma_e = (1/T') sum e_k e_k'`, the concentrated
//! log-likelihood is
//!
//! ```text
//! log L = - T'/2 (log det Sigma_e + m (1 + log 2 pi))
//! d     = 2 n m + m (m + 1) / 2            ((A, C, K) up to the state basis, and R)
//! AIC   = -2 log L + 2 d,    BIC = -2 log L + d log T'
//! ```
//!
//! (in-sample: the likelihood of the data the model was fitted to, as AIC and BIC are
//! defined). The chosen orders minimise them. The criteria are defined at the
//! maximum-likelihood estimate, so [`Refine::Auto`] refines at every order here (as
//! [`Refine::Pem`]): the orders are compared by one estimator, whatever their parameter count.

use faer::MatRef;

use crate::error::{Error, Result};
use crate::filter::{design_ce, Predictor};
use crate::identify::{identify, IdentifyOptions, Order, Refine};

/// The criteria at one order.
#[derive(Debug, Clone, PartialEq)]
pub struct OrderCriteria {
    /// `n`.
    pub order: usize,
    /// `log L`.
    pub log_likelihood: f64,
    /// `d`.
    pub parameters: usize,
    /// AIC.
    pub aic: f64,
    /// BIC.
    pub bic: f64,
}

/// AIC and BIC for `n = 1 ..= max_order` on one trajectory `y` (module docs); `opts.order` is
/// ignored. The first `skip` one-step errors (the predictor's start) are left out; `skip`
/// defaults to `opts.past` in the CLI.
///
/// Errors as [`identify`] does for an order the horizons do not allow, and with
/// [`Error::InvalidOption`] for `max_order = 0`.
pub fn information_criteria(
    y: MatRef<'_, f64>,
    opts: &IdentifyOptions,
    max_order: usize,
    skip: usize,
) -> Result<Vec<OrderCriteria>> {
    if max_order == 0 {
        return Err(Error::invalid("max_order", 0, "a positive integer"));
    }
    let (t, m) = y.shape();
    if skip + 2 > t {
        return Err(Error::invalid("skip", skip, format!("fewer than the {t} samples minus 2")));
    }
    let refine = if opts.refine == Refine::Auto { Refine::Pem } else { opts.refine };
    (1..=max_order)
        .map(|n| {
            let id = identify(&[y], &IdentifyOptions { order: Order::Fixed(n), refine, ..*opts })?;
            let ce = design_ce(&id.model)?;
            let y_hat = Predictor::Static(ce.predictor).predict_outputs(y)?;
            let used = t - skip;
            let mut cov = faer::Mat::<f64>::zeros(m, m);
            for k in skip..t {
                for i in 0..m {
                    for j in 0..m {
                        cov[(i, j)] += (y[(k, i)] - y_hat[(k, i)]) * (y[(k, j)] - y_hat[(k, j)]);
                    }
                }
            }
            let cov = cov * (1.0 / used as f64);
            let log_det = crate::linalg::log_det_spd(cov.as_ref())?;
            let tp = used as f64;
            let log_likelihood = -0.5 * tp * (log_det + m as f64 * (1.0 + (2.0 * std::f64::consts::PI).ln()));
            let parameters = 2 * n * m + m * (m + 1) / 2;
            Ok(OrderCriteria {
                order: n,
                log_likelihood,
                parameters,
                aic: -2.0 * log_likelihood + 2.0 * parameters as f64,
                bic: -2.0 * log_likelihood + parameters as f64 * tp.ln(),
            })
        })
        .collect()
}

/// The order minimising `key` over `criteria`.
pub fn best_order(criteria: &[OrderCriteria], key: impl Fn(&OrderCriteria) -> f64) -> Option<usize> {
    criteria.iter().min_by(|a, b| key(a).total_cmp(&key(b))).map(|c| c.order)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::simulate::simulate_innovations;
    use crate::test_systems::paper;

    #[test]
    fn bic_picks_the_true_order_of_the_paper_system_and_likelihood_grows_with_n() {
        let y = simulate_innovations(&paper(), 20_000, 31, false).unwrap().outputs;
        let c = information_criteria(y.as_ref(), &IdentifyOptions::with_order(Order::Auto), 4, 5).unwrap();
        assert_eq!(c.len(), 4);
        assert_eq!(best_order(&c, |c| c.bic), Some(3), "{c:?}");
        // Order 2 -> 3: a likelihood-ratio statistic far above chi2(2)'s 1% point (9.2).
        assert!(c[2].log_likelihood > c[1].log_likelihood + 20.0 && c[1].log_likelihood > c[0].log_likelihood + 1000.0);
        // log L of the true model's innovations: -T'/2 (log R + 1 + log 2 pi), to sampling error.
        let ideal = -0.5 * (20_000.0 - 5.0) * (10.6414f64.ln() + 1.0 + (2.0 * std::f64::consts::PI).ln());
        assert!((c[2].log_likelihood - ideal).abs() < 0.01 * ideal.abs(), "{} vs {ideal}", c[2].log_likelihood);
        for x in &c {
            assert_eq!(x.parameters, 2 * x.order + 1);
            assert!((x.aic - (-2.0 * x.log_likelihood + 2.0 * x.parameters as f64)).abs() < 1e-9);
        }
    }

    #[test]
    fn auto_refines_at_every_order_as_the_criteria_need() {
        // 400 samples: 49 counted values per parameter at n = 4, below `auto`'s threshold for
        // identification, but the criteria compare the orders' refined likelihoods.
        let y = simulate_innovations(&paper(), 400, 32, false).unwrap().outputs;
        let with = |refine| {
            information_criteria(
                y.as_ref(),
                &IdentifyOptions { refine, ..IdentifyOptions::with_order(Order::Auto) },
                4,
                5,
            )
            .unwrap()
        };
        assert_eq!(with(Refine::Auto), with(Refine::Pem));
        assert_ne!(with(Refine::Auto), with(Refine::None));
    }
}
