//! Exact evaluation of a filter's mean-square prediction error (the error J of (3), Sec. 6).
//!
//! The filter lives in the identified basis; `S = O_f^+ O^_f` (28) maps it to the true one.
//! With `x_k` the true innovations-form state (the optimal one-step prediction) and `x~_k`
//! the filter's state,
//!
//! ```text
//! J_state  = sqrt( lim (1/T) sum ||x_k - S x~_k||^2 )
//! J_output = sqrt( lim (1/T) sum ||C x_k - C^ x~_k||^2 )
//! ```
//!
//! Static filters: the stationary covariance of the joint (system, filter) state from one
//! discrete Lyapunov equation `Sigma = F Sigma F' + G R G'`, in the error coordinates
//! `[x; x - S x~]` when `S` is square and invertible, so that the small error covariance is
//! computed directly rather than as a difference of large ones. FIR filters: the
//! cancellation-free closed form of method.md section 5, which sums the error's impulse
//! response on the innovations (`M_0 = I`, `M_i = C A^{i-1} K`):
//!
//! ```text
//! E_j = A^{j-1} K + S sum_{t<=j} Phi_v,t M_{j-t}   (j <= T_h)
//! X   = A^{T_h} + S sum_t Phi_v,t C A^{T_h - t}
//! J_state^2 = sum_j ||E_j R^{1/2}||_F^2 + tr(X Gamma X'),   Gamma = A Gamma A' + K R K'
//! ```
//!
//! The convolution sums are carried by a recursion, linear in `T_h` (`evaluate/fir.rs`).
//!
//! An unstable joint system gives `J = +inf` and `stable = false`, never a huge number.
//! Every result says how it was computed ([`Method`]), in particular when a static filter's
//! `J` had to use the direct coordinates `[x; x~]` (orders differ, `S` ill-conditioned, or the
//! error-coordinate solve failed its residual check: `S F^ S^-1` can be too far from normal
//! for the doubling even when `S` is invertible). Each Lyapunov solution is checked by its
//! relative residual before it is used.

pub(crate) mod fir;
pub mod inputs;
pub mod prbs;
pub mod signal;

pub use inputs::{evaluate_empirical_with_inputs, evaluate_with_inputs};
pub use prbs::{evaluate_with_prbs, Prbs};
pub use signal::evaluate_with_input_signal;

use faer::linalg::matmul::matmul;
use faer::{Accum, Mat, MatRef, Par};

use crate::error::{Error, Result};
use crate::filter::{FirPredictor, Predictor, StaticPredictor};
use crate::linalg::{observability_matrix, pseudo_inverse, solve_left, spectral_radius};
use crate::lyapunov::{discrete_lyapunov, discrete_lyapunov_with_residual};
use crate::model::InnovationsModel;
use crate::simulate::simulate_innovations;

/// A filter's prediction error against the true system.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Evaluation {
    /// `J_state`, in the true state basis (`+inf` when unstable).
    pub j_state: f64,
    /// `J_output`, basis-free: the excess one-step output prediction error over the
    /// optimal Kalman filter (`+inf` when unstable).
    pub j_output: f64,
    /// Whether the joint system is stable (both J finite).
    pub stable: bool,
    /// How the numbers were computed; [`Method::DirectCoordinates`] says that the static
    /// filter's `J` came from the form that loses digits when `J` is small.
    pub method: Method,
}

/// How an [`Evaluation`] was computed (method.md section 5).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Method {
    /// Static filter: one Lyapunov solve in the error coordinates `[x; x - S x~]`, so that the
    /// error covariance is computed directly (cancellation-free).
    ErrorCoordinates,
    /// Static filter: the Lyapunov solve in the direct coordinates `[x; x~]`, because `S`
    /// cannot be inverted: the orders differ (`rcond = None`) or its reciprocal condition
    /// number `rcond` is at most `1e-10`, or because the error-coordinate solve failed its
    /// check (`S F^ S^-1` too far from normal for the doubling; `rcond` then above `1e-10`). `J^2 = tr(E Sigma E')` is then a difference of
    /// state covariances and loses digits when `J` is small next to them.
    DirectCoordinates {
        /// `sigma_min(S) / sigma_max(S)` for a square `S`.
        rcond: Option<f64>,
    },
    /// FIR filter: the cancellation-free impulse-response closed form.
    FirClosedForm,
    /// A simulated validation run ([`evaluate_empirical`]).
    Empirical,
    /// Nothing computed: the true system or the joint system is unstable and both `J` are
    /// infinite.
    Unstable,
}

impl Method {
    /// The name used in reports: `error_coordinates`, `direct_coordinates`,
    /// `fir_closed_form`, `empirical` or `unstable`.
    pub fn name(&self) -> &'static str {
        match self {
            Method::ErrorCoordinates => "error_coordinates",
            Method::DirectCoordinates { .. } => "direct_coordinates",
            Method::FirClosedForm => "fir_closed_form",
            Method::Empirical => "empirical",
            Method::Unstable => "unstable",
        }
    }
}

impl Evaluation {
    const UNSTABLE: Evaluation =
        Evaluation { j_state: f64::INFINITY, j_output: f64::INFINITY, stable: false, method: Method::Unstable };
}

/// `S = O_f^+ O^_f` (28): maps the identified basis to the true one, from the
/// identification's factor `O^_f` (`mf x n^`, `f` read off its height).
pub fn alignment_from_observability(truth: &InnovationsModel, o_hat: MatRef<'_, f64>) -> Result<Mat<f64>> {
    let m = truth.m();
    if o_hat.nrows() == 0 || o_hat.nrows() % m != 0 {
        return Err(Error::Shape {
            name: "observability".into(),
            expected: format!("a multiple of m = {m} rows (m f x n^)"),
            got: format!("{} x {}", o_hat.nrows(), o_hat.ncols()),
        });
    }
    let o_f = observability_matrix(truth.a(), truth.c(), o_hat.nrows() / m);
    Ok(pseudo_inverse(o_f.as_ref())? * o_hat)
}

/// `S = O_f^+ O_f(A^, C^)` for a model that carries no `O^_f`: the alignment built from
/// the model's own `A^, C^` on `future` block rows.
pub fn alignment_from_model(
    truth: &InnovationsModel,
    a_hat: MatRef<'_, f64>,
    c_hat: MatRef<'_, f64>,
    future: usize,
) -> Result<Mat<f64>> {
    alignment_from_observability(truth, observability_matrix(a_hat, c_hat, future).as_ref())
}

/// Which alignment [`alignment`] used.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Basis {
    /// `S = O_f^+ O^_f` from the identification's factor.
    Observability,
    /// The model is in the true basis: `S = I`.
    True,
    /// `S = O_f^+ O_f(A^, C^)` from the model's own matrices (no `O^_f` available).
    Model,
}

impl Basis {
    /// The name used in reports: `observability`, `true` or `model`.
    pub fn name(&self) -> &'static str {
        match self {
            Basis::Observability => "observability",
            Basis::True => "true",
            Basis::Model => "model",
        }
    }
}

/// The alignment `S` of a model with the true system, by the rule of method.md section 5:
/// `S = I` when the model says it is in the true basis (`true_basis`, which needs equal
/// orders), else `S = O_f^+ O^_f` when the identification's `observability` factor is
/// known, else `S = O_f^+ O_f(A^, C^)` on `future` block rows (default `max(n, n^) + 1`).
pub fn alignment(
    truth: &InnovationsModel,
    model: &InnovationsModel,
    observability: Option<MatRef<'_, f64>>,
    true_basis: bool,
    future: Option<usize>,
) -> Result<(Mat<f64>, Basis)> {
    if true_basis {
        if model.n() != truth.n() {
            return Err(Error::invalid(
                "basis",
                "\"true\"",
                format!("a model of the true order n = {} (it has {})", truth.n(), model.n()),
            ));
        }
        return Ok((Mat::identity(truth.n(), truth.n()), Basis::True));
    }
    match observability {
        Some(o) => Ok((alignment_from_observability(truth, o)?, Basis::Observability)),
        None => {
            let f = future.unwrap_or(truth.n().max(model.n()) + 1);
            Ok((alignment_from_model(truth, model.a(), model.c(), f)?, Basis::Model))
        }
    }
}

/// Exact `J_state` and `J_output` of a predictor against the true system; `s` is the
/// alignment `S` (`n x n^`, identity for a model in the true basis).
pub fn evaluate(truth: &InnovationsModel, predictor: &Predictor, s: MatRef<'_, f64>) -> Result<Evaluation> {
    crate::linalg::check_shape("S", s, truth.n(), predictor.order(), "n (true) x n^ (model)")?;
    if predictor.outputs() != truth.m() {
        return Err(Error::Shape {
            name: "filter".into(),
            expected: format!("{} outputs (the true system's)", truth.m()),
            got: format!("{} outputs", predictor.outputs()),
        });
    }
    if truth.rho_a()? >= 1.0 {
        return Ok(Evaluation::UNSTABLE);
    }
    match predictor {
        Predictor::Static(p) => evaluate_static(truth, p, s),
        Predictor::Fir(p) => evaluate_fir(truth, p, s),
    }
}

/// Largest relative residual `||Sigma - F Sigma F' - W|| / max(1, ||Sigma||)` accepted from
/// the joint Lyapunov solve (rounding leaves about `1e-15 ||F||^2`).
const LYAPUNOV_TOLERANCE: f64 = 1e-8;

fn evaluate_static(truth: &InnovationsModel, p: &StaticPredictor, s: MatRef<'_, f64>) -> Result<Evaluation> {
    let (n, nh) = (truth.n(), p.a.nrows());
    let f_hat = &p.a - &p.gain * &p.c;
    if spectral_radius(f_hat.as_ref())? >= 1.0 {
        return Ok(Evaluation::UNSTABLE);
    }
    let (s_inv, method) = if n == nh {
        match invert_if_well_conditioned(s) {
            (Some(s_inv), _) => (Some(s_inv), Method::ErrorCoordinates),
            (None, rcond) => (None, Method::DirectCoordinates { rcond: Some(rcond) }),
        }
    } else {
        (None, Method::DirectCoordinates { rcond: None })
    };
    match static_joint_error(truth, p, s, &f_hat, s_inv, method) {
        // The error coordinates need `S F^ S^-1`, which for an `S` of moderate rcond can be
        // so non-normal that the doubling's rounding grows instead of decaying (n = 100, one
        // output: `S` from a 101-block observability matrix). The direct coordinates do not
        // involve `S^-1` at all: solve there, and say so.
        Err(Error::Verification { .. }) if method == Method::ErrorCoordinates => {
            let rcond = invert_if_well_conditioned(s).1;
            static_joint_error(truth, p, s, &f_hat, None, Method::DirectCoordinates { rcond: Some(rcond) })
        }
        other => other,
    }
}

/// The Lyapunov solve of [`evaluate_static`], in error coordinates when `s_inv` is given
/// and in direct coordinates otherwise; `method` says which, for the result.
fn static_joint_error(
    truth: &InnovationsModel,
    p: &StaticPredictor,
    s: MatRef<'_, f64>,
    f_hat: &Mat<f64>,
    s_inv: Option<Mat<f64>>,
    method: Method,
) -> Result<Evaluation> {
    let (a, c, k, r) = (truth.a(), truth.c(), truth.k(), truth.r());
    let (n, nh) = (truth.n(), p.a.nrows());
    let (f, g, e_state, e_output) = match s_inv {
        // Error coordinates [x; xi], xi = x - S x~:
        // xi+ = (A - S L C - S F^ S^-1) x + S F^ S^-1 xi + (K - S L) e.
        Some(s_inv) => {
            let sfs = s * f_hat * &s_inv;
            let sl = s * &p.gain;
            let coupling = a - &sl * c - &sfs;
            let f = block2x2(a, Mat::zeros(n, n).as_ref(), coupling.as_ref(), sfs.as_ref());
            let g = stack(k, (k - &sl).as_ref());
            let c_s_inv = &p.c * &s_inv;
            let e_state = hcat(Mat::zeros(n, n).as_ref(), Mat::identity(n, n).as_ref());
            let e_output = hcat((c - &c_s_inv).as_ref(), c_s_inv.as_ref());
            (f, g, e_state, e_output)
        }
        // Direct coordinates [x; x~]: x~+ = L C x + F^ x~ + L e.
        None => {
            let lc = &p.gain * c;
            let f = block2x2(a, Mat::zeros(n, nh).as_ref(), lc.as_ref(), f_hat.as_ref());
            let g = stack(k, p.gain.as_ref());
            let e_state = hcat(Mat::identity(n, n).as_ref(), (-1.0 * s.to_owned()).as_ref());
            let e_output = hcat(c, (-1.0 * p.c.clone()).as_ref());
            (f, g, e_state, e_output)
        }
    };
    let w = &g * r * g.transpose();
    let Some((sigma, residual)) = discrete_lyapunov_with_residual(f.as_ref(), w.as_ref())? else {
        if method == Method::ErrorCoordinates {
            // F is block-triangular with the spectra of A and F^, both checked stable: an
            // eigenvalue past 1 here is the similarity's rounding, not instability.
            return Err(Error::Verification {
                what: "joint Lyapunov equation of the static filter (error_coordinates)".into(),
                detail: "S F^ S^-1 has a computed eigenvalue >= 1 though A and A^ - L C^ are stable".into(),
            });
        }
        return Ok(Evaluation::UNSTABLE);
    };
    if residual.is_nan() || residual > LYAPUNOV_TOLERANCE {
        return Err(Error::Verification {
            what: format!("joint Lyapunov equation of the static filter ({})", method.name()),
            detail: format!(
                "relative residual {residual:.3e} > {LYAPUNOV_TOLERANCE:e} (||Sigma||_F = {:.3e})",
                sigma.norm_l2()
            ),
        });
    }
    let j = |e: &Mat<f64>| trace_quadratic(e.as_ref(), sigma.as_ref()).max(0.0).sqrt();
    Ok(Evaluation { j_state: j(&e_state), j_output: j(&e_output), stable: true, method })
}

fn evaluate_fir(truth: &InnovationsModel, p: &FirPredictor, s: MatRef<'_, f64>) -> Result<Evaluation> {
    let (a, c, k, r) = (truth.a(), truth.c(), truth.k(), truth.r());
    let (n, m) = (truth.n(), truth.m());
    let kr = k * r;
    let Some(gamma) = discrete_lyapunov(a, (&kr * k.transpose()).as_ref())? else {
        return Ok(Evaluation::UNSTABLE);
    };
    // E_j = A^{j-1} K + S (Phi_v,j + V_j K) and its output counterpart, by the recursion of
    // evaluate/fir.rs, into preallocated blocks.
    let mut j_state2 = 0.0;
    let mut j_output2 = 0.0;
    let mut e_state = Mat::<f64>::zeros(n, m);
    let mut e_output = Mat::<f64>::zeros(m, m);
    let tail = fir::fir_response(a, c, k, None, &p.phi_v, |_, a_pow_k, inner| {
        e_state.copy_from(a_pow_k);
        matmul(e_state.as_mut(), Accum::Add, s, inner, 1.0, Par::Seq);
        matmul(e_output.as_mut(), Accum::Replace, c, a_pow_k, 1.0, Par::Seq);
        matmul(e_output.as_mut(), Accum::Add, p.c.as_ref(), inner, 1.0, Par::Seq);
        j_state2 += trace_quadratic(e_state.as_ref(), r);
        j_output2 += trace_quadratic(e_output.as_ref(), r);
    });
    // The tail: X = A^{T_h} + S V_{T_h+1} and C A^{T_h} + C~ V_{T_h+1}.
    let x_state = &tail.a_pow + s * &tail.v;
    let x_output = c * &tail.a_pow + &p.c * &tail.v;
    j_state2 += trace_quadratic(x_state.as_ref(), gamma.as_ref());
    j_output2 += trace_quadratic(x_output.as_ref(), gamma.as_ref());
    Ok(Evaluation {
        j_state: j_state2.max(0.0).sqrt(),
        j_output: j_output2.max(0.0).sqrt(),
        stable: true,
        method: Method::FirClosedForm,
    })
}

/// Empirical `J` from one simulated validation run of the true system: the mean of
/// `||x_k - S x~_k||^2` (and of the output error) over `k >= burn_in`. Tests hold it
/// against [`evaluate`]; reports use the exact value.
pub fn evaluate_empirical(
    truth: &InnovationsModel,
    predictor: &Predictor,
    s: MatRef<'_, f64>,
    samples: usize,
    burn_in: usize,
    seed: u64,
) -> Result<Evaluation> {
    crate::linalg::check_shape("S", s, truth.n(), predictor.order(), "n (true) x n^ (model)")?;
    if burn_in >= samples {
        return Err(Error::invalid("burn_in", burn_in, format!("fewer than samples = {samples}")));
    }
    let traj = simulate_innovations(truth, samples, seed, true)?;
    let x = traj.states.unwrap_or_else(|| Mat::zeros(samples, truth.n()));
    let x_hat = predictor.predict_states(traj.outputs.as_ref())?;
    let aligned = &x_hat * s.transpose();
    let y_true = &x * truth.c().transpose();
    let y_hat = &x_hat * predictor.c().transpose();
    Ok(empirical_scores(x.as_ref(), aligned.as_ref(), y_true.as_ref(), y_hat.as_ref(), burn_in))
}

/// The empirical `J_state`, `J_output`: root mean squares of `x - S x~` and `y_true - y^`
/// over the rows past `burn_in`.
fn empirical_scores(
    x: MatRef<'_, f64>,
    aligned: MatRef<'_, f64>,
    y_true: MatRef<'_, f64>,
    y_hat: MatRef<'_, f64>,
    burn_in: usize,
) -> Evaluation {
    let samples = x.nrows();
    let count = (samples - burn_in) as f64;
    let mse = |p: MatRef<'_, f64>, q: MatRef<'_, f64>| {
        let mut acc = 0.0;
        for j in 0..p.ncols() {
            for i in burn_in..samples {
                acc += (p[(i, j)] - q[(i, j)]).powi(2);
            }
        }
        acc / count
    };
    let j_state = mse(x, aligned).sqrt();
    let j_output = mse(y_true, y_hat).sqrt();
    let stable = j_state.is_finite() && j_output.is_finite();
    Evaluation { j_state, j_output, stable, method: Method::Empirical }
}

/// `tr(E M E') = sum_i sum_{a,b} E_ia M_ab E_ib`, without a temporary.
fn trace_quadratic(e: MatRef<'_, f64>, m: MatRef<'_, f64>) -> f64 {
    let mut acc = 0.0;
    for i in 0..e.nrows() {
        for b in 0..e.ncols() {
            let mut row = 0.0;
            for a in 0..e.ncols() {
                row += e[(i, a)] * m[(a, b)];
            }
            acc += row * e[(i, b)];
        }
    }
    acc
}

/// `S^{-1}` for a square `S` when its reciprocal condition number is above `1e-10`, and that
/// number (0 when the singular values cannot be computed).
fn invert_if_well_conditioned(s: MatRef<'_, f64>) -> (Option<Mat<f64>>, f64) {
    let Ok(sv) = s.singular_values() else {
        return (None, 0.0);
    };
    let max = sv.iter().copied().fold(0.0, f64::max);
    let min = sv.iter().copied().fold(f64::INFINITY, f64::min);
    let rcond = if max > 0.0 { min / max } else { 0.0 };
    let inverse = (rcond > 1e-10).then(|| solve_left(s, Mat::<f64>::identity(s.nrows(), s.nrows()).as_ref()));
    (inverse, rcond)
}

fn block2x2(a: MatRef<'_, f64>, b: MatRef<'_, f64>, c: MatRef<'_, f64>, d: MatRef<'_, f64>) -> Mat<f64> {
    let (r0, c0) = (a.nrows(), a.ncols());
    Mat::from_fn(r0 + c.nrows(), c0 + b.ncols(), |i, j| match (i < r0, j < c0) {
        (true, true) => a[(i, j)],
        (true, false) => b[(i, j - c0)],
        (false, true) => c[(i - r0, j)],
        (false, false) => d[(i - r0, j - c0)],
    })
}

fn stack(top: MatRef<'_, f64>, bottom: MatRef<'_, f64>) -> Mat<f64> {
    let r0 = top.nrows();
    Mat::from_fn(r0 + bottom.nrows(), top.ncols(), |i, j| if i < r0 { top[(i, j)] } else { bottom[(i - r0, j)] })
}

fn hcat(left: MatRef<'_, f64>, right: MatRef<'_, f64>) -> Mat<f64> {
    let c0 = left.ncols();
    Mat::from_fn(left.nrows(), c0 + right.ncols(), |i, j| if j < c0 { left[(i, j)] } else { right[(i, j - c0)] })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::filter::design_ce;
    use crate::test_systems::paper;
    use faer::mat;

    #[test]
    fn true_model_has_zero_error() {
        let truth = paper();
        let ce = design_ce(&truth).unwrap();
        let e = evaluate(&truth, &Predictor::Static(ce.predictor), Mat::identity(3, 3).as_ref()).unwrap();
        assert!(e.stable);
        assert!(e.j_state < 1e-12 && e.j_output < 1e-12, "{e:?}");
    }

    #[test]
    fn true_model_in_another_basis_has_zero_error() {
        let truth = paper();
        let t = mat![[2.0, 0.3, 0.0], [0.1, 1.0, -0.4], [0.0, 0.5, 0.7]];
        let t_inv = solve_left(t.as_ref(), Mat::<f64>::identity(3, 3).as_ref());
        let moved =
            InnovationsModel::new(&t * truth.a() * &t_inv, truth.c() * &t_inv, &t * truth.k(), truth.r().to_owned())
                .unwrap();
        let s = alignment_from_model(&truth, moved.a(), moved.c(), 5).unwrap();
        assert!((&s - &t_inv).norm_l2() < 1e-10);
        let ce = design_ce(&moved).unwrap();
        let e = evaluate(&truth, &Predictor::Static(ce.predictor), s.as_ref()).unwrap();
        assert!(e.j_state < 1e-9 && e.j_output < 1e-9, "{e:?}");
    }

    #[test]
    fn exact_error_matches_a_long_simulation() {
        let truth = paper();
        // A deliberately mistuned static gain.
        let wrong =
            StaticPredictor::output_only(truth.a().to_owned(), truth.c().to_owned(), mat![[1.2], [0.7], [0.25]]);
        let p = Predictor::Static(wrong);
        let id = Mat::<f64>::identity(3, 3);
        let exact = evaluate(&truth, &p, id.as_ref()).unwrap();
        let emp = evaluate_empirical(&truth, &p, id.as_ref(), 400_000, 2_000, 11).unwrap();
        assert!(exact.j_state > 0.1);
        // Relative standard error of a mean square over ~4e5 correlated samples: < 1%.
        for (x, y) in [(exact.j_state, emp.j_state), (exact.j_output, emp.j_output)] {
            assert!((x - y).abs() < 0.02 * x, "exact {x} vs empirical {y}");
        }
        // The direct coordinates [x; x~] agree with the error coordinates.
        let Predictor::Static(sp) = &p else { unreachable!() };
        let f_hat = &sp.a - &sp.gain * &sp.c;
        let direct =
            static_joint_error(&truth, sp, id.as_ref(), &f_hat, None, Method::DirectCoordinates { rcond: None })
                .unwrap();
        assert_eq!(exact.method, Method::ErrorCoordinates);
        assert!((direct.j_state - exact.j_state).abs() < 1e-8 * exact.j_state);
        assert!((direct.j_output - exact.j_output).abs() < 1e-8 * exact.j_output);
    }

    #[test]
    fn an_ill_conditioned_alignment_is_reported_as_direct_coordinates() {
        let truth = paper();
        let ce = design_ce(&truth).unwrap();
        let p = Predictor::Static(ce.predictor);
        // S = diag(1, 1, 1e-12): invertible in exact arithmetic, rcond 1e-12 (issue 12 item 6).
        let s = mat![[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1e-12]];
        let e = evaluate(&truth, &p, s.as_ref()).unwrap();
        match e.method {
            Method::DirectCoordinates { rcond: Some(rcond) } => assert!((rcond - 1e-12).abs() < 1e-24, "{rcond}"),
            other => panic!("expected direct coordinates, got {other:?}"),
        }
        assert!(e.stable && e.j_state > 1.0, "{e:?}");
        // A well-conditioned S uses the error coordinates.
        let e = evaluate(&truth, &p, Mat::<f64>::identity(3, 3).as_ref()).unwrap();
        assert_eq!(e.method, Method::ErrorCoordinates);
        assert_eq!(Method::DirectCoordinates { rcond: None }.name(), "direct_coordinates");
    }

    #[test]
    fn large_models_aligned_through_their_observability_matrix_fall_back_to_direct_coordinates() {
        // One output, n = 50 and 100: S = O_f^+ O_f(A, C) over n + 1 block rows is the
        // identity in exact arithmetic but has rcond 1e-10 .. 1e-7 in rounding (the
        // observability matrix is numerically singular), and S F^ S^-1 is then so far from
        // normal that in the error coordinates the doubling overflowed (n = 50, seed 0), left
        // a residual of 6e-4 (n = 50, seed 6), or saw an eigenvalue past 1 and called the
        // stable joint system unstable, J = inf (n = 100, seed 5). Before the fallback these
        // were a verification error (docs/performance.md, "Scaling") or a wrong J.
        for (n, seed) in [(50, 0), (50, 6), (100, 5)] {
            let truth = crate::test_systems::random_siso(n, seed);
            let s = alignment_from_model(&truth, truth.a(), truth.c(), n + 1).unwrap();
            let ce = Predictor::Static(design_ce(&truth).unwrap().predictor);
            let e = evaluate(&truth, &ce, s.as_ref()).unwrap();
            match e.method {
                Method::DirectCoordinates { rcond: Some(rcond) } => assert!(rcond > 1e-10, "n {n}: {rcond}"),
                other => panic!("n {n} seed {seed}: expected the fallback, got {other:?}"),
            }
            // J_output does not involve S: zero for the exact model, to rounding. In the
            // direct coordinates J^2 is a difference of covariances of order 1 .. 100, so its
            // rounding is about 1e-14 and J's 1e-7 (measured 1.1e-8 at n = 100).
            assert!(e.stable && e.j_output < 1e-6, "n {n} seed {seed}: {e:?}");
            // In the true basis the error coordinates serve, with J = 0.
            let e = evaluate(&truth, &ce, Mat::<f64>::identity(n, n).as_ref()).unwrap();
            assert_eq!(e.method, Method::ErrorCoordinates);
            assert!(e.j_state < 1e-8 && e.j_output < 1e-8, "n {n} seed {seed}: {e:?}");
        }
    }

    #[test]
    fn unstable_truth_is_infinite_not_nan() {
        let truth = InnovationsModel::new(mat![[1.0]], mat![[1.0]], mat![[0.5]], mat![[1.0]]).unwrap();
        let ce = design_ce(&truth).unwrap();
        let e = evaluate(&truth, &Predictor::Static(ce.predictor), Mat::identity(1, 1).as_ref()).unwrap();
        assert!(!e.stable && e.j_state == f64::INFINITY && e.j_output == f64::INFINITY);
        assert_eq!(e.method, Method::Unstable);
    }
}
