//! The paper's guarantees as tools (`kfsc_core::norms`, `kfsc_core::bounds`):
//!
//! - system norms against closed forms and against independent computations (impulse
//!   response sums, a frequency-domain quadrature, a dense frequency grid);
//! - `tau` on a Jordan block against its closed form, and the search over `rho` against a
//!   scan;
//! - "a theorem's condition holding implies its conclusion": on synthetic perturbations of
//!   the paper's system in the true basis (Problem 2 with chosen errors), whenever Theorem 1's
//!   (or Theorem 3's) conditions hold, the CE (robust) filter's exact `J_state` is at most
//!   the bound; identified models are checked the same way and their figures printed;
//! - `auto_regularization` on the true model is Theorem 3's admissible `C` (24.74).

mod common;
use common::paper;

use faer::{mat, Mat};
use kfsc_core::bounds::{
    aligned_model, auto_regularization, c_id, constants, parameter_errors, theorem1, theorem3, ParameterErrors,
    RegularizationRule,
};
use kfsc_core::evaluate::{alignment_from_observability, evaluate};
use kfsc_core::filter::{design_ce, design_robust};
use kfsc_core::linalg::{solve_left, spectral_norm, spectral_radius, C64};
use kfsc_core::norms::{h2_norm, hinf_norm, min_tau_over_gap, tau, StateSpace, HINF_RELATIVE_TOLERANCE};
use kfsc_core::sls::{c_min, InfeasiblePolicy, PolicyApplied, RobustOptions};
use kfsc_core::{identify, simulate, Error, IdentifyOptions, InnovationsModel, Order, Predictor};

fn ss(a: Mat<f64>, b: Mat<f64>, c: Mat<f64>, d: Mat<f64>) -> StateSpace {
    StateSpace::new(a.as_ref(), b.as_ref(), c.as_ref(), d.as_ref()).unwrap()
}

#[track_caller]
fn close(what: &str, got: f64, want: f64, rel: f64) {
    assert!((got - want).abs() <= rel * want.abs(), "{what}: got {got:.16e}, want {want:.16e} (rel {rel:e})");
}

/// A deterministic pseudo-random stream in [-1, 1] (xorshift64*).
struct Stream(u64);

impl Stream {
    fn next(&mut self) -> f64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        let x = self.0.wrapping_mul(0x2545_F491_4F6C_DD1D);
        (x >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
    }

    /// A `rows x cols` direction of spectral norm `size`.
    fn direction(&mut self, rows: usize, cols: usize, size: f64) -> Mat<f64> {
        let m = Mat::from_fn(rows, cols, |_, _| self.next());
        let scale = size / spectral_norm(m.as_ref()).unwrap();
        Mat::from_fn(rows, cols, |i, j| m[(i, j)] * scale)
    }
}

// ---------------------------------------------------------------- norms

#[test]
fn first_order_systems_match_their_closed_forms() {
    // G(z) = d + b / (z - a): H2^2 = d^2 + b^2 / (1 - a^2); on the circle the image is a circle
    // symmetric about the real axis, so the peak gain is at z = 1 or z = -1.
    for (a, b, d) in [(0.5, 2.0, 0.0), (-0.7, 1.5, 0.0), (0.95, -0.3, 0.0), (0.0, 1.0, 0.0), (0.6, 1.0, -0.8)] {
        let sys = ss(mat![[a]], mat![[1.0]], mat![[b]], mat![[d]]);
        let h2 = h2_norm(&sys).unwrap();
        close(&format!("H2 of {d} + {b}/(z - {a})"), h2, (d * d + b * b / (1.0 - a * a)).sqrt(), 1e-13);
        let hinf = hinf_norm(&sys).unwrap();
        let exact = (d + b / (1.0 - a)).abs().max((d - b / (1.0 + a)).abs());
        close(&format!("Hinf of {d} + {b}/(z - {a})"), hinf.value, exact, 1e-13);
        if d == 0.0 && a != 0.0 {
            close("Hinf of b/(z - a)", hinf.value, b.abs() / (1.0 - a.abs()), 1e-13);
            let w = if a > 0.0 { 0.0 } else { std::f64::consts::PI };
            assert!((hinf.frequency - w).abs() < 1e-12, "peak of b/(z - {a}) at {}", hinf.frequency);
        }
    }
}

/// A 3-state, 2-input, 2-output system with a lightly damped pair at radius 0.97 (its peak
/// is narrow, between grid points of a coarse sweep) and a real pole at -0.6.
fn three_state_matrices() -> [Mat<f64>; 4] {
    let (r, w) = (0.97, 1.1f64);
    [
        mat![[r * w.cos(), r * w.sin(), 0.3], [-r * w.sin(), r * w.cos(), 0.0], [0.0, 0.0, -0.6]],
        mat![[1.0, 0.0], [0.5, -0.2], [0.0, 1.0]],
        mat![[1.0, -0.4, 0.7], [0.0, 0.3, 1.0]],
        mat![[0.1, 0.0], [0.05, -0.2]],
    ]
}

fn three_state() -> StateSpace {
    let [a, b, c, d] = three_state_matrices();
    ss(a, b, c, d)
}

#[test]
fn hinf_of_a_three_state_system_dominates_a_dense_grid_and_matches_its_refinement() {
    let sys = three_state();
    let hinf = hinf_norm(&sys).unwrap();
    let grid = 20_000;
    let (mut best_w, mut best) = (0.0, 0.0);
    for i in 0..=grid {
        let w = std::f64::consts::PI * i as f64 / grid as f64;
        let g = sys.gain(w).unwrap();
        if g > best {
            (best_w, best) = (w, g);
        }
    }
    // The grid gives lower bounds; the pencil's certificate is an upper bound.
    assert!(hinf.value * (1.0 + 2.0 * HINF_RELATIVE_TOLERANCE) >= best, "pencil {} below grid {best}", hinf.value);
    assert!(hinf.value >= best * (1.0 - 1e-14), "the refined value {} is below the grid's {best}", hinf.value);
    // Refine the grid around its peak: 2000 points over two grid spacings, twice.
    let (mut centre, mut half) = (best_w, std::f64::consts::PI / grid as f64);
    for _ in 0..2 {
        let mut local = (centre, 0.0);
        for i in 0..=2000 {
            let w = centre - half + 2.0 * half * i as f64 / 2000.0;
            let g = sys.gain(w).unwrap();
            if g > local.1 {
                local = (w, g);
            }
        }
        (centre, best) = local;
        half /= 1000.0;
    }
    close("Hinf against the refined grid", hinf.value, best, 1e-8);
    assert!((hinf.frequency - centre).abs() < 1e-5, "peak at {} vs grid {centre}", hinf.frequency);
    println!(
        "three-state system: Hinf = {:.15} at w = {:.12} ({} pencil steps)",
        hinf.value, hinf.frequency, hinf.iterations
    );
}

#[test]
fn h2_matches_the_impulse_response_and_the_frequency_domain_integral() {
    let sys = three_state();
    let h2 = h2_norm(&sys).unwrap();
    // sum_t ||G_t||_F^2 with G_0 = D, G_t = C A^{t-1} B; 0.97^4000 is far below the rounding.
    let [a, b, c, d] = three_state_matrices();
    let mut sum: f64 = d.squared_norm_l2();
    let mut ab = b.clone();
    for _ in 0..4000 {
        sum += (&c * &ab).squared_norm_l2();
        ab = &a * &ab;
    }
    close("H2 against the impulse response", h2, sum.sqrt(), 1e-12);
    // Parseval: ||G||_H2^2 = (1/2pi) int ||G(e^{jw})||_F^2 dw; the trapezoid rule is
    // spectrally accurate for this smooth periodic integrand.
    let points = 8192;
    let mut integral = 0.0;
    for i in 0..points {
        let w = 2.0 * std::f64::consts::PI * i as f64 / points as f64;
        let g = sys.frequency_response(C64::new(w.cos(), w.sin()));
        integral += g.squared_norm_l2();
    }
    close("H2 against the frequency-domain integral", h2, (integral / points as f64).sqrt(), 1e-10);
    // Hinf >= the RMS gain over frequency, ||G||_H2 / sqrt(min(inputs, outputs)) at least.
    assert!(hinf_norm(&sys).unwrap().value >= h2 / 2f64.sqrt());
}

#[test]
fn resolvent_norms_are_power_sums() {
    // ||R_M||_H2^2 = sum_t ||M^t||_F^2, and ||R_M||_Hinf <= sum_t ||M^t||_2 (the proof of
    // Theorem 1), with equality for a non-negative M, whose peak is at z = 1.
    let m = mat![[0.5, 0.3], [0.1, 0.4]];
    let r = StateSpace::resolvent(m.as_ref()).unwrap();
    let (mut f2, mut power) = (0.0, Mat::<f64>::identity(2, 2));
    for _ in 0..2000 {
        f2 += power.squared_norm_l2();
        power = &m * &power;
    }
    close("||R_M||_H2", h2_norm(&r).unwrap(), f2.sqrt(), 1e-12);
    let i_minus_m = Mat::from_fn(2, 2, |i, j| f64::from(u8::from(i == j)) - m[(i, j)]);
    let inv = solve_left(i_minus_m.as_ref(), Mat::<f64>::identity(2, 2).as_ref());
    close("||R_M||_Hinf = ||(I - M)^{-1}||", hinf_norm(&r).unwrap().value, spectral_norm(inv.as_ref()).unwrap(), 1e-12);
}

#[test]
fn unstable_systems_and_bad_shapes_are_errors() {
    let e = StateSpace::new(mat![[1.2]].as_ref(), mat![[1.0]].as_ref(), mat![[1.0]].as_ref(), mat![[0.0]].as_ref())
        .unwrap_err();
    assert!(matches!(&e, Error::InvalidOption { name, .. } if name == "A"), "{e}");
    let (a, b, c, d) = (mat![[0.5]], mat![[1.0, 2.0]], mat![[1.0]], mat![[0.0]]);
    let e = StateSpace::new(a.as_ref(), b.as_ref(), c.as_ref(), d.as_ref()).unwrap_err();
    assert!(matches!(&e, Error::Shape { name, .. } if name == "D"), "{e}");
}

// ---------------------------------------------------------------- tau

/// `||J^t||_2` for `J = [[l, 1], [0, l]]`: `J^t = [[a, b], [0, a]]` with `a = l^t`,
/// `b = t l^{t-1}`, whose singular values are `(sqrt(4 a^2 + b^2) +- |b|) / 2`.
fn jordan_power_norm(l: f64, t: usize) -> f64 {
    let a = l.powi(t as i32);
    let b = if t == 0 { 0.0 } else { t as f64 * l.powi(t as i32 - 1) };
    0.5 * ((4.0 * a * a + b * b).sqrt() + b.abs())
}

#[test]
fn tau_of_a_jordan_block_matches_its_closed_form() {
    // f(t) = ||J^t|| rho^{-t} = q^t g(t), q = |l| / rho, g(t) = (sqrt(4 + t^2/l^2) + t/|l|) / 2.
    // g(t)/t decreases, so f(t+1)/f(t) <= q (t+1)/t < 1 once t > q/(1-q): the supremum is the
    // maximum over t <= floor(q/(1-q)) + 1.
    for (l, rho) in [(0.9, 0.92), (0.9, 0.95), (0.9, 0.99), (0.5, 0.6), (-0.7, 0.8), (0.3, 1.2)] {
        let j = mat![[l, 1.0], [0.0, l]];
        let got = tau(j.as_ref(), rho).unwrap();
        let q = f64::abs(l) / rho;
        let last = (q / (1.0 - q)).floor() as usize + 1;
        let (peak, want) = (0..=last)
            .map(|t| (t, jordan_power_norm(l, t) / rho.powi(t as i32)))
            .fold((0, 0.0), |best, x| if x.1 > best.1 { x } else { best });
        close(&format!("tau(J({l}), {rho})"), got.value, want, 1e-12);
        assert_eq!(got.peak, peak, "tau(J({l}), {rho}): peak");
    }
    // A normal matrix never exceeds its spectral radius: tau = 1, attained at t = 0.
    let normal = mat![[0.6, -0.3], [0.3, 0.6]];
    let t = tau(normal.as_ref(), 0.7).unwrap();
    assert_eq!((t.value, t.peak), (1.0, 0));
    let e = tau(normal.as_ref(), 0.5).unwrap_err();
    assert!(matches!(&e, Error::InvalidOption { name, .. } if name == "rho"), "{e}");
}

#[test]
fn min_tau_over_gap_is_below_a_scan_of_rho() {
    let cl = paper().closed_loop();
    for (name, m) in [("J(0.9)", mat![[0.9, 1.0], [0.0, 0.9]]), ("A - KC of the paper", cl)] {
        let best = min_tau_over_gap(m.as_ref()).unwrap();
        let rho_m = spectral_radius(m.as_ref()).unwrap();
        let mut scan = f64::INFINITY;
        for i in 1..2000 {
            let rho = rho_m + (1.0 - rho_m) * i as f64 / 2000.0;
            scan = scan.min(tau(m.as_ref(), rho).unwrap().value / (1.0 - rho));
        }
        assert!(best.value <= scan * (1.0 + 1e-9), "{name}: search {} above scan {scan}", best.value);
        close(&format!("{name}: tau / (1 - rho) at the minimiser"), best.value, best.tau / (1.0 - best.rho), 1e-15);
        // The definition (powers of M / rho, one decomposition each) at the minimiser.
        let (want, peak) = reference_tau(&m, best.rho, usize::MAX);
        close(&format!("{name}: tau at the minimiser against the definition"), best.tau, want, 1e-12);
        assert_eq!(best.peak, peak, "{name}");
        let (v, r, t, p) = (best.value, best.rho, best.tau, best.peak);
        println!("{name}: inf tau/(1-rho) = {v:.6} at rho = {r:.6} (tau = {t:.6}, peak t = {p})");
    }
}

/// `tau(M, rho)` by the definition, independently of `kfsc_core::norms`: powers of `M / rho`
/// until the first `t >= 1` with `||(M / rho)^t||_2 <= 1`, or `horizon`, the maximum before.
fn reference_tau(m: &Mat<f64>, rho: f64, horizon: usize) -> (f64, usize) {
    let n = m.nrows();
    let scaled = Mat::from_fn(n, n, |i, j| m[(i, j)] / rho);
    let mut power = scaled.clone();
    let (mut best, mut peak) = (1.0, 0);
    for t in 1..=horizon {
        let norm = spectral_norm(power.as_ref()).unwrap();
        if norm <= 1.0 {
            break;
        }
        if norm > best {
            (best, peak) = (norm, t);
        }
        power = &power * &scaled;
    }
    (best, peak)
}

/// A deterministic 20-state, 10-output innovations model with `rho(A - KC) = 0.99` and
/// `rho(A) < 1`: `A - KC = M` dense and non-normal (a Jordan-like chain on top of a dense
/// part), `K` small so that `A = M + K C` stays stable.
fn twenty_state_system() -> InnovationsModel {
    let (n, m) = (20, 10);
    let dense = Mat::from_fn(n, n, |i, j| {
        let chain = if j == i + 1 { 0.5 } else { 0.0 };
        chain + 0.05 * ((i * 7 + j * 3 + 1) as f64).sin()
    });
    let rho = spectral_radius(dense.as_ref()).unwrap();
    let closed = Mat::from_fn(n, n, |i, j| dense[(i, j)] * 0.99 / rho);
    let c = Mat::from_fn(m, n, |i, j| ((2 * i + 5 * j + 3) as f64).cos());
    let k = Mat::from_fn(n, m, |i, j| 0.002 * ((i + 3 * j + 1) as f64).sin());
    let a = &closed + &k * &c;
    InnovationsModel::new(a, c, k, Mat::<f64>::identity(m, m)).unwrap()
}

/// Issue 12 item 3: on an n = 20, m = 10 system with `rho(A - KC) = 0.99`, the constants
/// (with the search over `rho`) run on powers computed once (this took minutes when every
/// evaluation recomputed its powers, with a decomposition each). The minimiser is checked
/// against the definition, and against a scan of `rho`.
#[test]
fn min_tau_over_gap_on_a_twenty_state_system_with_a_slow_closed_loop() {
    let truth = twenty_state_system();
    let cl = truth.closed_loop();
    close("rho(A - KC)", truth.rho_closed_loop().unwrap(), 0.99, 1e-12);
    assert!(truth.rho_a().unwrap() < 1.0, "rho(A) = {}", truth.rho_a().unwrap());
    let k = constants(&truth).unwrap();
    let best = k.tau_gap;
    assert!(!best.truncated, "{best:?}");
    // The settling point is some 1e5 powers away; the peak is early, and the definition over
    // the first 2000 powers must give it exactly (the settling argument is checked on the
    // Jordan blocks above, where the closed form is known).
    assert!(best.peak < 1000, "{best:?}");
    let (want, peak) = reference_tau(&cl, best.rho, 2000);
    close("tau at the minimiser against the definition", best.tau, want, 1e-10);
    assert_eq!(best.peak, peak);
    assert!(best.tau > 1.5, "the closed loop should have a transient: tau = {}", best.tau);
    let rho_m = 0.99;
    for i in 1..40 {
        let rho = rho_m + (1.0 - rho_m) * i as f64 / 40.0;
        let v = tau(cl.as_ref(), rho).unwrap().value / (1.0 - rho);
        assert!(best.value <= v * (1.0 + 1e-9), "search {} above tau/(1-rho) = {v} at rho = {rho}", best.value);
    }
    println!("n = 20, rho(A - KC) = 0.99: {best:?}");
}

/// The power limit: a transient longer than `MAX_POWERS` steps is an error for `tau` and a
/// truncated search for `min_tau_over_gap`, never a hang.
#[test]
fn tau_reports_a_transient_beyond_the_power_limit() {
    // J(l) with a huge off-diagonal: ||J^t|| ~ t b l^(t-1); at rho = l (1 + 1e-9) the transient
    // outlasts a million powers.
    let l = 0.5;
    let j = mat![[l, 1e6], [0.0, l]];
    let e = tau(j.as_ref(), l * (1.0 + 1e-9)).unwrap_err();
    assert!(matches!(&e, Error::InvalidOption { name, .. } if name == "rho"), "{e}");
    let best = min_tau_over_gap(j.as_ref()).unwrap();
    let (want, peak) = reference_tau(&j, best.rho, usize::MAX);
    close("tau at the minimiser", best.tau, want, 1e-10);
    assert_eq!(best.peak, peak);
}

// ---------------------------------------------------------------- constants

#[test]
fn auto_regularization_on_the_true_model_is_theorem_3s_admissible_c() {
    let truth = paper();
    let k = constants(&truth).unwrap();
    let auto = auto_regularization(&truth, &RobustOptions::default()).unwrap();
    assert_eq!(auto.rule, RegularizationRule::Theorem3);
    assert_eq!(auto.value, k.c_admissible);
    assert_eq!((auto.value * 100.0).round() / 100.0, 24.74, "C = {}", auto.value);
    // Independently: 2 (1 + ||K||_2) sqrt(sum_t ||(A - KC)^t||_F^2), ||K||_2 of a column
    // being its Euclidean length.
    let cl = truth.closed_loop();
    let (mut sum, mut power) = (0.0, Mat::<f64>::identity(3, 3));
    for _ in 0..2000 {
        sum += power.squared_norm_l2();
        power = &cl * &power;
    }
    let norm_k = (1.5320f64.powi(2) + 0.9401f64.powi(2) + 0.1923f64.powi(2)).sqrt();
    close("admissible C", auto.value, 2.0 * (1.0 + norm_k) * sum.sqrt(), 1e-12);
    println!("Theorem 3's admissible C on the paper's system: {:.6}", auto.value);
}

#[test]
fn auto_regularization_falls_back_to_relaxed_c_min_when_the_model_closed_loop_is_unstable() {
    let model = InnovationsModel::new(
        mat![[0.8, 1.0, 0.0], [0.0, 0.9, 1.0], [0.0, 0.0, 0.9]],
        mat![[1.0, 0.0, 0.0]],
        mat![[0.2], [0.0], [0.5]],
        mat![[10.6414]],
    )
    .unwrap();
    assert!(model.rho_closed_loop().unwrap() > 1.0);
    let auto = auto_regularization(&model, &RobustOptions::default()).unwrap();
    let least = c_min(model.a(), model.c(), 30).unwrap().c_min;
    assert_eq!(auto.rule, RegularizationRule::RelaxedCMin { c_min: least, relax_factor: 2.0, horizon: 30 });
    assert_eq!(auto.value, 2.0 * least);
}

#[test]
fn constants_of_the_paper_system() {
    let k = constants(&paper()).unwrap();
    // ||[R_A K; I] R^{1/2}||_H2^2 = tr Gamma + tr R, Gamma the state covariance.
    let truth = paper();
    let (mut gamma_trace, mut ak) = (0.0, truth.k().to_owned());
    for _ in 0..4000 {
        gamma_trace += ak.squared_norm_l2() * 10.6414;
        ak = truth.a() * &ak;
    }
    close("||[R_A K; I] R^1/2||_H2", k.innovations_h2, (gamma_trace + 10.6414).sqrt(), 1e-11);
    // A scalar input: the weighted Hinf norm is the unweighted one times sqrt(R).
    close("weighted Hinf", k.weighted_innovations_hinf, k.innovations_hinf * 10.6414f64.sqrt(), 1e-10);
    close("C_KF (CE)", k.c_kf_ce, k.tau_gap.value * (1.0 + k.norm_k) * k.innovations_h2, 1e-15);
    println!("{k:#?}");
}

/// The model in the basis `x_moved = T x`, with `T^{-1}` (the alignment `S` back).
fn in_another_basis(truth: &InnovationsModel) -> (InnovationsModel, Mat<f64>) {
    let t = mat![[2.0, 0.3, 0.0], [0.1, 1.0, -0.4], [0.0, 0.5, 0.7]];
    let t_inv = solve_left(t.as_ref(), Mat::<f64>::identity(3, 3).as_ref());
    let moved =
        InnovationsModel::new(&t * truth.a() * &t_inv, truth.c() * &t_inv, &t * truth.k(), truth.r().to_owned())
            .unwrap();
    (moved, t_inv)
}

#[test]
fn c_id_is_basis_free_and_matches_the_scalar_case() {
    let truth = paper();
    let (moved, _) = in_another_basis(&truth);
    for (p, f) in [(5, 5), (10, 10), (8, 4)] {
        let a = c_id(&truth, p, f).unwrap();
        let b = c_id(&moved, p, f).unwrap();
        close(&format!("C_ID(p = {p}, f = {f}) in another basis"), b.value, a.value, 1e-8);
        close("sigma_n(O_{f-1} S)", b.observability_sigma_n, a.observability_sigma_n, 1e-8);
        println!("C_ID(p = {p}, f = {f}) = {:.6e}: {a:?}", a.value);
    }
    // Scalar: G = O_f K_p has rank one, sigma_1 = ||O_f|| ||K_p||, Obar_f = U1 sigma^{1/2} and
    // O_{f-1} S = Obar_{f-1}, of norm sigma^{1/2} ||O_{f-1}|| / ||O_f||.
    let (a, k, p, f) = (0.7, 0.4, 6, 4);
    let scalar = InnovationsModel::new(mat![[a]], mat![[1.0]], mat![[k]], mat![[2.0]]).unwrap();
    let got = c_id(&scalar, p, f).unwrap();
    let norm = |x: f64, len: usize| (0..len).map(|i| x.powi(2 * i as i32)).sum::<f64>().sqrt();
    let sigma = norm(a, f) * k * norm(a - k, p);
    close("scalar sigma_1(G)", got.hankel_sigma_n, sigma, 1e-12);
    close("scalar sigma(O_{f-1} S)", got.observability_sigma_n, sigma.sqrt() * norm(a, f - 1) / norm(a, f), 1e-12);
    let e = c_id(&truth, 5, 1).unwrap_err();
    assert!(matches!(e, Error::OrderTooLarge { .. }), "{e}");
}

#[test]
fn parameter_errors_are_zero_for_the_truth_in_another_basis() {
    let truth = paper();
    let (moved, t_inv) = in_another_basis(&truth);
    // x = T^{-1} x_moved: S = T^{-1}.
    let e = parameter_errors(&truth, &moved, t_inv.as_ref()).unwrap();
    assert!(e.a < 1e-13 && e.c < 1e-13 && e.k < 1e-13 && e.r == 0.0, "{e:?}");
    let singular = Mat::<f64>::zeros(3, 3);
    let err = aligned_model(&moved, singular.as_ref()).unwrap_err();
    assert!(matches!(&err, Error::InvalidOption { name, .. } if name == "S"), "{err}");
}

// ---------------------------------------------------------------- the theorems

/// A perturbation of the truth in the true basis with `||dA|| = eps_a`, `||dC|| = eps_c`,
/// `||dK|| = eps_k` along pseudo-random directions.
fn perturbed(truth: &InnovationsModel, stream: &mut Stream, eps: [f64; 3]) -> InnovationsModel {
    let (n, m) = (truth.n(), truth.m());
    InnovationsModel::new(
        truth.a() + stream.direction(n, n, eps[0]),
        truth.c() + stream.direction(m, n, eps[1]),
        truth.k() + stream.direction(n, m, eps[2]),
        truth.r().to_owned(),
    )
    .unwrap()
}

/// One line per perturbation size: how often the condition held, and the median `eps`, bound
/// and achieved `J` over those trials (sorted by `eps`).
fn print_rows(what: &str, size: f64, trials: usize, rows: &mut [(f64, f64, f64)]) {
    rows.sort_by(|a, b| a.0.total_cmp(&b.0));
    match rows.get(rows.len() / 2) {
        Some((e, bound, j)) => println!(
            "{what}, size {size:.0e}: held in {} of {trials}; median case eps = {e:.2e}, bound = {bound:.3e}, \
             J = {j:.3e}, bound / J = {:.0}",
            rows.len(),
            bound / j
        ),
        None => println!("{what}, size {size:.0e}: held in 0 of {trials}"),
    }
}

fn identity(n: usize) -> Mat<f64> {
    Mat::identity(n, n)
}

#[test]
fn theorem_1_condition_implies_its_bound_on_synthetic_perturbations() {
    let truth = paper();
    let k = constants(&truth).unwrap();
    let mut stream = Stream(0x9E37_79B9_7F4A_7C15);
    let (mut held, mut total, mut worst_ratio) = (0, 0, f64::INFINITY);
    for size in [1e-5, 1e-4, 1e-3, 3e-3, 1e-2, 3e-2, 1e-1] {
        let mut rows = Vec::new();
        for _ in 0..8 {
            let shares = [stream.next().abs(), stream.next().abs(), stream.next().abs()];
            let model = perturbed(&truth, &mut stream, shares.map(|s| size * (0.2 + s)));
            let eps = parameter_errors(&truth, &model, identity(3).as_ref()).unwrap();
            let th = theorem1(&k, &eps).unwrap();
            total += 1;
            if !th.holds {
                continue;
            }
            held += 1;
            // The conclusion: L_CE = K^ (rho(A^ - K^ C^) < 1) and J <= bound.
            let ce = design_ce(&model).unwrap();
            assert!(!ce.used_riccati, "Theorem 1 holds (margin {}) but L_CE != K^", th.margin);
            let j = evaluate(&truth, &Predictor::Static(ce.predictor), identity(3).as_ref()).unwrap();
            let bound = th.bound;
            assert!(j.stable && j.j_state <= bound, "J = {} above Theorem 1's bound {bound} ({eps:?})", j.j_state);
            worst_ratio = worst_ratio.min(th.bound / j.j_state);
            rows.push((eps.max(), th.bound, j.j_state));
        }
        print_rows("Theorem 1", size, 8, &mut rows);
    }
    println!(
        "Theorem 1: condition held in {held} of {total} synthetic perturbations; smallest bound / J = {worst_ratio:.1}"
    );
    assert!((24..total).contains(&held), "the sizes should straddle the condition: {held} of {total}");
}

fn robust_options(regularization: f64) -> RobustOptions {
    RobustOptions { regularization, on_infeasible: InfeasiblePolicy::Error, ..RobustOptions::default() }
}

#[test]
fn theorem_3_conditions_imply_feasibility_and_its_bound_on_synthetic_perturbations() {
    let truth = paper();
    let k = constants(&truth).unwrap();
    assert!(k.c_admissible > 10.0, "the paper's C = 10 is below the admissible {}", k.c_admissible);
    let mut stream = Stream(0xD1B5_4A32_D192_ED03);
    let (mut held, mut total, mut worst_ratio) = (0, 0, f64::INFINITY);
    for regularization in [k.c_admissible, 1.5 * k.c_admissible] {
        // Errors from 1e-3: well above the conic solver's accuracy.
        for size in [1e-3, 1e-2, 3e-2, 6e-2, 1e-1] {
            let mut rows = Vec::new();
            for _ in 0..4 {
                let shares = [stream.next().abs(), stream.next().abs(), stream.next().abs()];
                let model = perturbed(&truth, &mut stream, shares.map(|s| size * (0.2 + s)));
                let eps = parameter_errors(&truth, &model, identity(3).as_ref()).unwrap();
                let th = theorem3(&k, &eps, regularization).unwrap();
                total += 1;
                if !th.holds {
                    continue;
                }
                held += 1;
                // The conclusion: problem (7), posed on the model in the true basis, is feasible
                // at C, and J <= (9).
                let robust = design_robust(&model, &robust_options(regularization)).unwrap();
                assert_eq!(robust.policy_applied, PolicyApplied::None);
                let j = evaluate(&truth, &robust.predictor, identity(3).as_ref()).unwrap();
                assert!(j.stable && j.j_state <= th.bound, "J = {} above (9) = {} ({eps:?})", j.j_state, th.bound);
                worst_ratio = worst_ratio.min(th.bound / j.j_state);
                rows.push((eps.max(), th.bound, j.j_state));
            }
            print_rows(&format!("Theorem 3 at C = {regularization:.2}"), size, 4, &mut rows);
        }
    }
    println!("Theorem 3: conditions held in {held} of {total} perturbations; smallest bound / J = {worst_ratio:.1}");
    assert!((16..total).contains(&held), "the sizes should straddle condition (8): {held} of {total}");
}

/// `theorem3_on_aligned_model` (issue 12 item 6): a perturbation of the truth moved to another
/// basis. The function must see through the basis: its errors are the perturbation's, and the
/// filter it evaluates is (7) on the aligned model, which is the perturbed model in the true
/// basis, so its `J` is the one designed there directly, and below (9). The filter designed
/// in the moved basis need not be that one (the norm in (7) depends on the state
/// coordinates); its `J` is printed beside.
#[test]
fn theorem_3_is_evaluated_on_the_aligned_model() {
    let truth = paper();
    let k = constants(&truth).unwrap();
    let mut stream = Stream(0x5EED_0012_0006_000C);
    let model = perturbed(&truth, &mut stream, [3e-3, 2e-3, 4e-3]);
    let (moved, s) = in_another_basis(&model);
    let options = robust_options(k.c_admissible);
    let got = kfsc_core::bounds::theorem3_on_aligned_model(&k, &truth, &moved, s.as_ref(), &options).unwrap();
    let eps = parameter_errors(&truth, &model, identity(3).as_ref()).unwrap();
    for (what, x, y) in [("eps_A", got.errors.a, eps.a), ("eps_C", got.errors.c, eps.c), ("eps_K", got.errors.k, eps.k)]
    {
        close(what, x, y, 1e-10);
    }
    assert!(got.theorem.holds, "{:?}", got.theorem);
    let j = got.evaluation.expect("the conditions hold, so the filter is evaluated");
    let direct = design_robust(&model, &options).unwrap();
    let j_direct = evaluate(&truth, &direct.predictor, identity(3).as_ref()).unwrap();
    close("J of (7) on the aligned model", j.j_state, j_direct.j_state, 1e-6);
    assert!(j.j_state <= got.theorem.bound, "J = {} above (9) = {}", j.j_state, got.theorem.bound);
    let in_moved_basis = design_robust(&moved, &options).unwrap();
    let j_moved = evaluate(&truth, &in_moved_basis.predictor, s.as_ref()).unwrap();
    println!(
        "Theorem 3: bound {:.4}, J on the aligned model {:.12}, J of (7) in the moved basis {:.12}",
        got.theorem.bound, j.j_state, j_moved.j_state
    );
    // Conditions that do not hold: nothing designed.
    let far = perturbed(&truth, &mut stream, [0.3, 0.3, 0.3]);
    let got = kfsc_core::bounds::theorem3_on_aligned_model(&k, &truth, &far, identity(3).as_ref(), &options).unwrap();
    assert!(!got.theorem.holds && got.evaluation.is_none());
}

/// Identified models, in the true basis through `S = O_f^+ O^_f`: Theorem 1 applies to the CE
/// filter designed in the identified basis (the CE filter is basis-covariant), Theorem 3 to
/// problem (7) posed on the aligned model. The conditions rarely hold at these lengths; the
/// implication is asserted whenever they do, and the counts are printed.
#[test]
fn identified_models_satisfy_the_theorems_whenever_their_conditions_hold() {
    let truth = paper();
    let k = constants(&truth).unwrap();
    let opts = IdentifyOptions { past: 10, future: 10, ..IdentifyOptions::with_order(Order::Fixed(3)) };
    for samples in [20_000, 100_000] {
        let (mut t1, mut t3, trials) = (0, 0, 8);
        let mut eps_max = Vec::new();
        for seed in 0..trials {
            let y = simulate::simulate_innovations(&truth, samples, 1000 + seed, false).unwrap().outputs;
            let id = identify(&[y.as_ref()], &opts).unwrap();
            let s = alignment_from_observability(&truth, id.observability.as_ref()).unwrap();
            let eps = parameter_errors(&truth, &id.model, s.as_ref()).unwrap();
            eps_max.push(eps.max());
            let th1 = theorem1(&k, &eps).unwrap();
            if th1.holds {
                t1 += 1;
                let ce = design_ce(&id.model).unwrap();
                let j = evaluate(&truth, &Predictor::Static(ce.predictor), s.as_ref()).unwrap();
                assert!(j.j_state <= th1.bound, "identified: J = {} above Theorem 1's {}", j.j_state, th1.bound);
                println!("  T = {samples}, seed {seed}: Theorem 1 holds, bound / J = {:.0}", th1.bound / j.j_state);
            }
            let th3 = theorem3(&k, &eps, k.c_admissible).unwrap();
            if th3.holds {
                t3 += 1;
                let aligned = aligned_model(&id.model, s.as_ref()).unwrap();
                let robust = design_robust(&aligned, &robust_options(k.c_admissible)).unwrap();
                let j = evaluate(&truth, &robust.predictor, identity(3).as_ref()).unwrap();
                assert!(j.j_state <= th3.bound, "identified: J = {} above (9) = {}", j.j_state, th3.bound);
                println!("  T = {samples}, seed {seed}: Theorem 3 holds, bound / J = {:.0}", th3.bound / j.j_state);
            }
        }
        eps_max.sort_by(f64::total_cmp);
        println!(
            "identified (p = f = 10, MOESP), T = {samples}: Theorem 1 held in {t1} of {trials}, Theorem 3 in {t3} of \
             {trials}; median eps = {:.4}",
            eps_max[trials as usize / 2]
        );
    }
}

#[test]
fn theorem_inputs_are_validated() {
    let k = constants(&paper()).unwrap();
    let bad = ParameterErrors { a: -1.0, ..ParameterErrors::uniform(0.1) };
    let e = theorem1(&k, &bad).unwrap_err();
    assert!(matches!(&e, Error::InvalidOption { name, .. } if name == "eps_A"), "{e}");
    let e = theorem3(&k, &ParameterErrors::uniform(0.1), 0.0).unwrap_err();
    assert!(matches!(&e, Error::InvalidOption { name, .. } if name == "regularization"), "{e}");
    let unstable = InnovationsModel::new(mat![[1.0]], mat![[1.0]], mat![[0.5]], mat![[1.0]]).unwrap();
    let e = constants(&unstable).unwrap_err();
    assert!(matches!(&e, Error::InvalidOption { name, .. } if name == "A"), "{e}");
    // Zero errors: the conditions hold with infinite margin and the bounds vanish.
    let zero = ParameterErrors::uniform(0.0);
    let (t1, t3) = (theorem1(&k, &zero).unwrap(), theorem3(&k, &zero, k.c_admissible).unwrap());
    assert!(t1.holds && t3.holds && t1.margin.is_infinite() && t1.bound == 0.0 && t3.bound == 0.0);
}
