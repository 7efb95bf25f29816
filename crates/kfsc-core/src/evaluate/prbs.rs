//! Exact `J` for a system driven by a stationary pseudo-random binary sequence (PRBS).
//!
//! A PRBS of amplitude `a` and clock period `P` with independent columns and a uniformly
//! random phase `phi` in `{0, ..., P-1}` (`u_k = a s_{floor((k + phi) / P)}`, the levels
//! `s` independent, `+-1` with probability 1/2) is stationary, with autocovariance
//!
//! ```text
//! E[u_k u_{k+tau}'] = rho(tau) I,   rho(tau) = a^2 (1 - |tau|/P) for |tau| < P, 0 beyond
//! ```
//!
//! (`u_k` and `u_{k+tau}` share a level exactly when no clock edge falls between them, which
//! has probability `(P - |tau|)/P`). The PRBS is not Gaussian, but `J` is a mean square of a
//! linear functional of the input, so it involves the input's second moments only: `J` is
//! that of any stationary input with this autocovariance (for example white noise shaped by
//! the FIR filter `(a/sqrt(P)) sum_{j<P} q^{-j}`). The input is independent of the noise, so
//! `J^2 = J_e^2 + J_u^2` as for a white input ([`super::inputs`]). With `h_j` the error's
//! impulse response on `u` (`h_0` the lag-0 term: `D - D^` for the output, none for the
//! state),
//!
//! ```text
//! J_u^2 = sum_{j, l >= 0, |l - j| < P} rho(l - j) tr(h_j h_l')
//! ```
//!
//! computed in closed form, with no truncation, through the weighted power sums
//! `M_L(F) = sum_{tau < L} (1 - tau/P) F^tau` (by doubling: `O(log P)` products, so any period
//! costs the same):
//!
//! * Static filter (joint state `xi+ = F xi + H u`, [`super::inputs`]): `X = F X F' + H H'`,
//!   `Sigma = E[xi xi'] = a^2 (M X + X M' - X)` with `M = M_P(F)`, since
//!   `sum_i F^i H H' (F^{i+tau})' = X (F^tau)'`; `E[xi_k u_k'] = sum_{i <= P-2} rho(i+1) F^i H`;
//!   `J_u,state^2 = tr(E Sigma E')` and `J_u,output^2 = tr(E_o Sigma E_o') + 2 tr(E_o E[xi u'] Dd')
//!   + a^2 tr(Dd Dd')`, `Dd = D - D^`.
//! * FIR filter: `h_j` explicit for `j <= T_h`, the tail `h_{T_h+1+i} = X A^i B`: the pairs
//!   within the explicit part summed directly, the pairs of an explicit and a tail term through
//!   `X M B`-type sums of `A`, and the pairs within the tail as `a^2 tr(X (M Gamma + Gamma M' -
//!   Gamma) X')`, `Gamma = A Gamma A' + B B'`, `M = M_P(A)`.
//!
//! With `P = 1`, `M = I` and every cross term vanishes: the white formula with
//! `Sigma_u = a^2 I`.

use faer::{Mat, MatRef};

use super::inputs::{
    checked_lyapunov, fir_impulse, static_input_part, trace_of, unstable, with_input_part, InputErrorPart, StaticJoint,
};
use super::Evaluation;
use crate::error::{Error, Result};
use crate::filter::{FirPredictor, Predictor, StaticPredictor};
use crate::linalg::check_shape;
use crate::lyapunov::discrete_lyapunov;
use crate::model::InnovationsModel;

/// A stationary PRBS: amplitude `a > 0`, clock period `P >= 1` samples, independent columns.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Prbs {
    /// The level `a` (each entry is `+a` or `-a`).
    pub amplitude: f64,
    /// The clock period `P` in samples.
    pub period: usize,
}

impl Prbs {
    /// The autocovariance `rho(tau)` of each column.
    pub fn autocovariance(&self, tau: usize) -> f64 {
        if tau >= self.period {
            0.0
        } else {
            self.amplitude * self.amplitude * (1.0 - tau as f64 / self.period as f64)
        }
    }

    fn check(&self) -> Result<()> {
        if !(self.amplitude.is_finite() && self.amplitude > 0.0) {
            return Err(Error::invalid("amplitude", self.amplitude, "a finite number > 0"));
        }
        if self.period == 0 {
            return Err(Error::invalid("period", self.period, "a whole number of samples >= 1"));
        }
        Ok(())
    }
}

/// `sum_{tau < L} F^tau` and `sum_{tau < L} tau F^tau`, by doubling.
struct PowerSums {
    len: f64,
    pow: Mat<f64>,
    sum: Mat<f64>,
    weighted: Mat<f64>,
}

impl PowerSums {
    /// The block `[a][b]`: `tau` of `b` shifted by `a.len` (powers of one matrix commute).
    fn then(&self, b: &PowerSums) -> PowerSums {
        PowerSums {
            len: self.len + b.len,
            pow: &self.pow * &b.pow,
            sum: &self.sum + &self.pow * &b.sum,
            weighted: &self.weighted + &self.pow * (&b.weighted + &b.sum * self.len),
        }
    }

    fn of(f: MatRef<'_, f64>, len: usize) -> PowerSums {
        let d = f.nrows();
        let mut result =
            PowerSums { len: 0.0, pow: Mat::identity(d, d), sum: Mat::zeros(d, d), weighted: Mat::zeros(d, d) };
        let mut base = PowerSums { len: 1.0, pow: f.to_owned(), sum: Mat::identity(d, d), weighted: Mat::zeros(d, d) };
        let mut rest = len;
        while rest > 0 {
            if rest & 1 == 1 {
                result = result.then(&base);
            }
            rest >>= 1;
            if rest > 0 {
                base = base.then(&base);
            }
        }
        result
    }

    /// `sum_{q < len} (1 - (q + offset)/P) F^q`.
    fn triangle(&self, offset: f64, period: f64) -> Mat<f64> {
        &self.sum * (1.0 - offset / period) - &self.weighted * (1.0 / period)
    }
}

fn inner(a: MatRef<'_, f64>, b: MatRef<'_, f64>) -> f64 {
    let mut acc = 0.0;
    for j in 0..a.ncols() {
        for i in 0..a.nrows() {
            acc += a[(i, j)] * b[(i, j)];
        }
    }
    acc
}

fn check_inputs(truth: &InnovationsModel, predictor: &Predictor, prbs: &Prbs) -> Result<()> {
    prbs.check()?;
    let mu = truth.inputs();
    if predictor.inputs() != mu {
        return Err(Error::Shape {
            name: "filter".into(),
            expected: format!("{mu} inputs (the true system's)"),
            got: format!("{} inputs", predictor.inputs()),
        });
    }
    Ok(())
}

/// Exact `J_state`, `J_output` of a predictor with inputs against the true system driven by
/// the stationary PRBS `prbs` (module docs); `s` the alignment.
pub fn evaluate_with_prbs(
    truth: &InnovationsModel,
    predictor: &Predictor,
    s: MatRef<'_, f64>,
    prbs: &Prbs,
) -> Result<Evaluation> {
    check_inputs(truth, predictor, prbs)?;
    with_input_part(truth, predictor, s, || prbs_input_error(truth, predictor, s, prbs))
}

/// The PRBS input response's part of `J^2` for a stable predictor and system.
pub fn prbs_input_error(
    truth: &InnovationsModel,
    predictor: &Predictor,
    s: MatRef<'_, f64>,
    prbs: &Prbs,
) -> Result<InputErrorPart> {
    check_inputs(truth, predictor, prbs)?;
    check_shape("S", s, truth.n(), predictor.order(), "n (true) x n^ (model)")?;
    let (state, output) = match predictor {
        Predictor::Static(p) => static_part(truth, p, s, prbs)?,
        Predictor::Fir(p) => fir_part(truth, p, s, prbs)?,
    };
    Ok(InputErrorPart { state: state.max(0.0), output: output.max(0.0) })
}

fn static_part(truth: &InnovationsModel, p: &StaticPredictor, s: MatRef<'_, f64>, prbs: &Prbs) -> Result<(f64, f64)> {
    static_input_part(truth, p, s, |StaticJoint { f, h, e_state, e_out, .. }| {
        let (a2, period) = (prbs.amplitude * prbs.amplitude, prbs.period as f64);
        let hh = h * h.transpose();
        let x = checked_lyapunov(f.as_ref(), hh.as_ref())?;
        // Sigma = a^2 (M X + X M' - X), M = sum_{tau < P} (1 - tau/P) F^tau.
        let m = PowerSums::of(f.as_ref(), prbs.period).triangle(0.0, period);
        let mx = &m * &x;
        let sigma = (&mx + mx.transpose() - &x) * a2;
        // E[xi_k u_k'] = sum_{i <= P-2} rho(i+1) F^i H = a^2 sum_{i < P-1} (1 - (i+1)/P) F^i H.
        let cross = PowerSums::of(f.as_ref(), prbs.period - 1).triangle(1.0, period) * h * a2;
        let d_err = truth.d() - p.d.as_ref();
        let state = trace_of(e_state.as_ref(), sigma.as_ref());
        let output = trace_of(e_out.as_ref(), sigma.as_ref())
            + 2.0 * inner((e_out * &cross).as_ref(), d_err.as_ref())
            + a2 * inner(d_err.as_ref(), d_err.as_ref());
        Ok((state, output))
    })
}

fn fir_part(truth: &InnovationsModel, p: &FirPredictor, s: MatRef<'_, f64>, prbs: &Prbs) -> Result<(f64, f64)> {
    let (a, b) = (truth.a(), truth.b());
    let (a2, period) = (prbs.amplitude * prbs.amplitude, prbs.period as f64);
    let imp = fir_impulse(truth, p, s);
    let th = imp.state.len();
    // h_0 (lag 0): nothing for the state, D - D^ for the output; h_j, j = 1..=T_h, explicit.
    let n0 = th + 1;
    let lag0_state = Mat::<f64>::zeros(truth.n(), truth.inputs());
    let d_err = truth.d() - p.d.as_ref();
    let gamma = discrete_lyapunov(a, (b * b.transpose()).as_ref())?.ok_or_else(unstable)?;
    let m_tail = PowerSums::of(a, prbs.period).triangle(0.0, period);
    let tail_cov = {
        let mg = &m_tail * &gamma;
        (&mg + mg.transpose() - &gamma) * a2
    };
    let mut parts = [0.0; 2];
    for (which, (lag0, explicit, x)) in
        [(&lag0_state, &imp.state, &imp.x), (&d_err, &imp.output, &imp.xo)].into_iter().enumerate()
    {
        let h = |j: usize| if j == 0 { lag0.as_ref() } else { explicit[j - 1].as_ref() };
        let mut total = 0.0;
        // Pairs within the explicit part.
        for j in 0..n0 {
            for l in 0..n0 {
                let lag = j.abs_diff(l);
                if lag < prbs.period {
                    total += prbs.autocovariance(lag) * inner(h(j), h(l));
                }
            }
        }
        // An explicit h_j with a tail h_l = X A^q B, l = n0 + q, l - j < P (both orders).
        for j in 0..n0 {
            let count = (j + prbs.period).saturating_sub(n0);
            if count == 0 {
                continue;
            }
            let weights = PowerSums::of(a, count).triangle((n0 - j) as f64, period);
            let sum = x * &weights * b * a2;
            total += 2.0 * inner(h(j), sum.as_ref());
        }
        // Pairs within the tail.
        total += trace_of(x.as_ref(), tail_cov.as_ref());
        parts[which] = total;
    }
    Ok((parts[0], parts[1]))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::evaluate::evaluate;
    use crate::evaluate::inputs::{evaluate_empirical_with_inputs, evaluate_with_inputs, input_error, static_joint};
    use crate::filter::{design_ce, design_robust};
    use crate::simulate::stationary_prbs_input;
    use crate::sls::RobustOptions;
    use crate::test_systems::{paper_with_inputs as truth, paper_with_wrong_inputs as wrong};
    use faer::mat;

    fn filters(model: &InnovationsModel) -> Vec<Predictor> {
        vec![
            Predictor::Static(design_ce(model).unwrap().predictor),
            design_robust(model, &RobustOptions::default()).unwrap().predictor,
        ]
    }

    #[test]
    fn power_sums_by_doubling_are_the_direct_sums() {
        let f = mat![[0.5, 0.2], [-0.3, 0.7]];
        for len in [0, 1, 2, 3, 5, 8, 13] {
            let ps = PowerSums::of(f.as_ref(), len);
            let (mut sum, mut weighted, mut pow) =
                (Mat::<f64>::zeros(2, 2), Mat::<f64>::zeros(2, 2), Mat::identity(2, 2));
            for tau in 0..len {
                sum += &pow;
                weighted += &pow * tau as f64;
                pow = &f * &pow;
            }
            assert!((&ps.sum - &sum).norm_max() < 1e-14 && (&ps.weighted - &weighted).norm_max() < 1e-13, "{len}");
            assert!((&ps.pow - &pow).norm_max() < 1e-15);
        }
    }

    #[test]
    fn a_period_of_one_is_the_white_formula() {
        let truth = truth();
        let id = Mat::<f64>::identity(3, 3);
        for p in filters(&wrong()) {
            let prbs = prbs_input_error(&truth, &p, id.as_ref(), &Prbs { amplitude: 1.5, period: 1 }).unwrap();
            let cov = Mat::<f64>::identity(2, 2) * 2.25;
            let white = input_error(&truth, &p, id.as_ref(), cov.as_ref()).unwrap();
            for (x, y) in [(prbs.state, white.state), (prbs.output, white.output)] {
                assert!(x > 0.1 && (x - y).abs() < 1e-12 * y, "prbs {x} white {y}");
            }
        }
    }

    #[test]
    fn the_exact_model_has_no_prbs_input_error() {
        let truth = truth();
        let id = Mat::<f64>::identity(3, 3);
        for p in filters(&truth) {
            let part = prbs_input_error(&truth, &p, id.as_ref(), &Prbs { amplitude: 2.0, period: 4 }).unwrap();
            // Against the input response's own size (tr Gamma_u is about 1e3 here, as in
            // super::inputs' test of the white input).
            assert!(part.state < 1e-10 && part.output < 1e-10, "{part:?}");
            let with = evaluate_with_prbs(&truth, &p, id.as_ref(), &Prbs { amplitude: 2.0, period: 4 }).unwrap();
            let without = evaluate(&truth, &p, id.as_ref()).unwrap();
            assert!((with.j_state - without.j_state).abs() < 1e-9 * without.j_state.max(1.0));
        }
    }

    /// Against a long simulation with a random-phase PRBS. The error's memory is tens of
    /// samples (rho(A) = 0.9, the PRBS correlated over 3), so 400 000 samples hold about
    /// 1e4 independent stretches: the standard error of the sample mean square is about 1-2%
    /// of `J^2`, and 5% is over 3 standard errors (measured: 0.005% and 0.13% for the CE
    /// filter). The white formula with the same lag-0 covariance (what a PRBS of period 3 is
    /// not) is off by far more than that in `J_output`, so the check tells the two apart.
    #[test]
    fn a_prbs_of_period_three_costs_what_the_formula_says_and_a_simulation_confirms() {
        let truth = truth();
        let id = Mat::<f64>::identity(3, 3);
        let prbs = Prbs { amplitude: 2.0, period: 3 };
        for (p, seed) in filters(&wrong()).iter().zip([11_u64, 12]) {
            let exact = evaluate_with_prbs(&truth, p, id.as_ref(), &prbs).unwrap();
            let u = stationary_prbs_input(2.0, 3, 2, 400_000, seed).unwrap();
            let emp = evaluate_empirical_with_inputs(&truth, p, id.as_ref(), u.as_ref(), 2000, seed + 100).unwrap();
            let white =
                evaluate_with_inputs(&truth, p, id.as_ref(), (Mat::<f64>::identity(2, 2) * 4.0).as_ref()).unwrap();
            for (x, y) in [(exact.j_state, emp.j_state), (exact.j_output, emp.j_output)] {
                assert!((x * x - y * y).abs() < 0.05 * x * x, "exact {x}, empirical {y}");
            }
            // Measured: the white J_output^2 is 1.8x the PRBS one for both filters (J_state
            // happens to be within 2% here, so it is not the discriminating check).
            let (w, y) = (white.j_output, emp.j_output);
            assert!((w * w - y * y).abs() > 0.2 * y * y, "white {w} should differ from empirical {y}");
        }
    }

    #[test]
    fn a_long_period_is_cheap_and_tends_to_a_constant_input() {
        // P -> inf: rho -> a^2 at every lag, the input a random constant: J_u^2 -> the
        // squared DC gain of the error, finite; the doubling keeps a huge P cheap.
        let truth = truth();
        let id = Mat::<f64>::identity(3, 3);
        for p in filters(&wrong()) {
            let big = prbs_input_error(&truth, &p, id.as_ref(), &Prbs { amplitude: 1.0, period: 1 << 40 }).unwrap();
            let bigger = prbs_input_error(&truth, &p, id.as_ref(), &Prbs { amplitude: 1.0, period: 1 << 41 }).unwrap();
            assert!(big.state.is_finite() && (big.state - bigger.state).abs() < 1e-6 * big.state, "{big:?} {bigger:?}");
            if let Predictor::Static(sp) = &p {
                // The static filter's DC gain of the state error: E (I - F)^{-1} H.
                let j = static_joint(&truth, sp, id.as_ref(), true).unwrap();
                let dim = j.f.nrows();
                let gain = &j.e_state
                    * crate::linalg::solve_left((Mat::<f64>::identity(dim, dim) - &j.f).as_ref(), j.h.as_ref());
                let dc = inner(gain.as_ref(), gain.as_ref());
                assert!((big.state - dc).abs() < 1e-6 * dc, "P = 2^40: {} against the DC gain's {dc}", big.state);
            }
        }
        let e = prbs_input_error(&truth, &filters(&truth)[0], id.as_ref(), &Prbs { amplitude: 1.0, period: 0 });
        assert!(matches!(e, Err(Error::InvalidOption { .. })), "{e:?}");
    }
}
