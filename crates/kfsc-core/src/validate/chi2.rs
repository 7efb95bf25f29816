//! The chi-square distribution's survival function and quantiles, through the regularised
//! incomplete gamma function.
//!
//! For `X ~ chi2(k)`, `P(X > x) = Q(k/2, x/2)` with `Q(a, x) = Gamma(a, x) / Gamma(a)` the
//! regularised upper incomplete gamma function. `Q` is computed as `1 - P(a, x)` from the
//! power series of `P` when `x < a + 1`, and from the Legendre continued fraction of `Q`
//! (modified Lentz) otherwise, each where it converges fast and without cancellation
//! (Numerical Recipes, 3rd ed., section 6.2). `ln Gamma` is Lanczos' approximation
//! (g = 7, 9 terms), accurate to about 1e-15 relative for positive arguments.

/// `ln Gamma(x)` for `x > 0` (Lanczos, g = 7, n = 9).
pub fn ln_gamma(x: f64) -> f64 {
    const G: f64 = 7.0;
    const COEF: [f64; 9] = [
        0.999_999_999_999_809_9,
        676.520_368_121_885_1,
        -1_259.139_216_722_402_8,
        771.323_428_777_653_1,
        -176.615_029_162_140_6,
        12.507_343_278_686_905,
        -0.138_571_095_265_720_12,
        9.984_369_578_019_572e-6,
        1.505_632_735_149_311_6e-7,
    ];
    if x < 0.5 {
        // Reflection: Gamma(x) Gamma(1 - x) = pi / sin(pi x).
        let pi = std::f64::consts::PI;
        return (pi / (pi * x).sin()).ln() - ln_gamma(1.0 - x);
    }
    let x = x - 1.0;
    let mut acc = COEF[0];
    for (i, c) in COEF.iter().enumerate().skip(1) {
        acc += c / (x + i as f64);
    }
    let t = x + G + 0.5;
    0.5 * (2.0 * std::f64::consts::PI).ln() + (x + 0.5) * t.ln() - t + acc.ln()
}

/// The regularised upper incomplete gamma function `Q(a, x)` for `a > 0`, `x >= 0`
/// (NaN outside that domain).
pub fn gamma_q(a: f64, x: f64) -> f64 {
    if a.is_nan() || x.is_nan() || a <= 0.0 || x < 0.0 || a.is_infinite() {
        return f64::NAN;
    }
    if x == 0.0 {
        return 1.0;
    }
    if x.is_infinite() {
        return 0.0;
    }
    let log_prefactor = a * x.ln() - x - ln_gamma(a);
    if x < a + 1.0 {
        // P(a, x) = e^{-x} x^a / Gamma(a + 1) * sum_n x^n / ((a + 1) ... (a + n)).
        let mut term = 1.0 / a;
        let mut sum = term;
        let mut ap = a;
        for _ in 0..10_000 {
            ap += 1.0;
            term *= x / ap;
            sum += term;
            if term.abs() < sum.abs() * 1e-17 {
                break;
            }
        }
        1.0 - (sum.ln() + log_prefactor).exp()
    } else {
        // Q(a, x) = e^{-x} x^a / Gamma(a) * 1 / (x + 1 - a - 1 (1 - a) / (x + 3 - a - ...)).
        let tiny = 1e-300;
        let mut b = x + 1.0 - a;
        let mut c = 1.0 / tiny;
        let mut d = 1.0 / b;
        let mut h = d;
        for i in 1..10_000 {
            let an = -(i as f64) * (i as f64 - a);
            b += 2.0;
            d = an * d + b;
            if d.abs() < tiny {
                d = tiny;
            }
            c = b + an / c;
            if c.abs() < tiny {
                c = tiny;
            }
            d = 1.0 / d;
            let delta = d * c;
            h *= delta;
            if (delta - 1.0).abs() < 1e-16 {
                break;
            }
        }
        (log_prefactor + h.ln()).exp()
    }
}

/// `P(X > x)` for `X ~ chi2(dof)`.
pub fn chi2_sf(x: f64, dof: f64) -> f64 {
    if x <= 0.0 {
        return 1.0;
    }
    gamma_q(0.5 * dof, 0.5 * x)
}

/// The `p`-quantile of `chi2(dof)` (`P(X <= q) = p`, `0 < p < 1`), by bisection on the
/// survival function to 1e-12 relative.
pub fn chi2_quantile(p: f64, dof: f64) -> f64 {
    let target = 1.0 - p;
    let (mut lo, mut hi) = (0.0, dof.max(1.0));
    while chi2_sf(hi, dof) > target {
        hi *= 2.0;
    }
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if chi2_sf(mid, dof) > target {
            lo = mid;
        } else {
            hi = mid;
        }
        if hi - lo <= 1e-12 * hi {
            break;
        }
    }
    0.5 * (lo + hi)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Reference values computed with scipy.stats.chi2.sf and .ppf (scipy 1.x).
    #[test]
    fn survival_function_matches_reference_values() {
        let cases = [
            // (x, dof, sf)
            (1.0, 1.0, 0.317_310_507_862_911_15),
            (3.841_458_820_694_124, 1.0, 0.049_999_999_999_999_89),
            (10.0, 3.0, 0.018_566_135_463_043_25),
            (0.5, 4.0, 0.973_500_978_839_256_1),
            (30.0, 20.0, 0.069_853_660_699_409_86),
            (150.0, 100.0, 0.000_903_932_042_354_018_4),
            (2.0, 25.0, 0.999_999_999_767_829),
            (1e-3, 2.0, 0.999_500_124_979_169_3),
            (500.0, 400.0, 0.000_482_212_759_593_432_73),
        ];
        for (x, k, want) in cases {
            let got = chi2_sf(x, k);
            assert!((got - want).abs() <= 1e-12 + 1e-10 * want, "sf({x}, {k}) = {got}, want {want}");
        }
    }

    #[test]
    fn ln_gamma_of_integers_is_log_factorial() {
        let mut fact = 1.0_f64;
        for n in 1..30 {
            assert!((ln_gamma(n as f64) - fact.ln()).abs() < 1e-12 * fact.ln().max(1.0), "n = {n}");
            fact *= n as f64;
        }
        assert!((ln_gamma(0.5) - std::f64::consts::PI.sqrt().ln()).abs() < 1e-14);
    }

    #[test]
    fn quantile_inverts_the_survival_function() {
        for k in [1.0, 2.0, 5.0, 36.0, 400.0] {
            for p in [0.005, 0.5, 0.99, 0.995] {
                let q = chi2_quantile(p, k);
                assert!((chi2_sf(q, k) - (1.0 - p)).abs() < 1e-10, "k = {k}, p = {p}");
            }
        }
        assert!((chi2_quantile(0.99, 1.0) - 6.634_896_601_021_214).abs() < 1e-9);
    }
}
