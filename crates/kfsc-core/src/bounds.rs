//! The paper's guarantees as numbers: Theorem 1 (CE filter), Theorem 3 (robust filter),
//! the constants `C_KF` and `C_ID` of Theorem 10, parameter errors in the true basis, and
//! Theorem 3's choice of the regularization `C`.
//!
//! For a true system `(A, C, K, R)` in innovations form (2) with `rho(A) < 1`,
//! `rho(A - KC) < 1`, and estimates with `||A - A^||_2 <= eps_A`, `||C - C^||_2 <= eps_C`,
//! `||K - K^||_2 <= eps_K`, `eps = max(eps_A, eps_C, eps_K)` (Problem 2), with
//! `R_M = (zI - M)^{-1}` and the norms of [`crate::norms`]:
//!
//! ```text
//! Theorem 1 (CE filter (5)). If for some rho in (rho(A-KC), 1)
//!     2 tau(A-KC, rho) (eps_A + eps_C (||K|| + eps_K) + eps_K ||C||) <= 1 - rho,
//! then L_CE = K^ and
//!     J <= sqrt(3) Cbar eps ||[R_A K; I] R^{1/2}||_H2,   Cbar = 2 tau(A-KC, rho) (1 + ||K|| + eps_K) / (1 - rho).
//!
//! Theorem 3 (robust filter, problem (7)). If C >= 2 (1 + ||K||) ||R_{A-KC}||_H2 and
//!     (eps_A + eps_C ||K||) ||R_{A-KC}||_Hinf <= 1/2,                                  (8)
//! then (7) is feasible and
//!     J <= sqrt(3) C eps ||[R_A K; I]||_Hinf ||R^{1/2}|| + 2 eps ||R_{A-KC}||_H2 ||R^{1/2}||.   (9)
//!
//! Theorem 10 (end to end).
//!     C_KF (CE)     = inf_rho tau(A-KC, rho) / (1 - rho) (1 + ||K||) ||[R_A K; I] R^{1/2}||_H2
//!     C_KF (robust) = ||R_{A-KC}||_H2 (1 + ||K||) ||[R_A K; I] R^{1/2}||_Hinf
//!     C_ID = sqrt(||Sigma_E,f|| / sigma_min(Sigma_E,p)) sqrt(f m p n) / (sigma_n(O_{f-1} S) sqrt(sigma_n(G)))   (31)
//! ```
//!
//! `J` is the filter's `J_state` in the true basis (Lemma 2). Theorem 1's condition and bound
//! depend on `rho` only through `tau(A-KC, rho) / (1 - rho)`, so both are best at its
//! minimiser, the `rho` of `C_KF` ([`crate::norms::min_tau_over_gap`]); that is the `rho`
//! used. In (31), `G = O_f K_p` is the exact Hankel matrix (16),
//! `K_p = [(A-KC)^{p-1} K, ..., K]`, `Sigma_E,s = T_s (I_s (x) R) T_s'` with `T_s` the
//! block-Toeplitz matrix (17), and `S = O_f^+ Obar_f` (28) with `Obar_f = U1 S1^{1/2}` from
//! the SVD of `G` (`W = I`, (27)).
//!
//! Basis. Identified models live in their own state basis; `S = O_f^+ O^_f` (28, method.md
//! section 5) maps it to the true one, `x ~ S x^`, so the errors of Problem 2 are those of
//! the aligned model `(S A^ S^{-1}, C^ S^{-1}, S K^, R^)` ([`aligned_model`],
//! [`parameter_errors`]). The CE filter is basis-covariant, so Theorem 1 applies to the
//! filter designed in any basis. Problem (7) is not basis-invariant: Theorem 3 speaks of
//! (7) posed on the aligned model, and [`theorem3_on_aligned_model`] evaluates it there (the
//! robust filter designed in the identified basis is another filter, which (9) does not
//! bound).

use faer::{Mat, MatRef};

use crate::error::{Error, Result};
use crate::evaluate::{evaluate, Evaluation};
use crate::filter::design_robust;
use crate::linalg::{
    check_finite, check_shape, observability_matrix, pseudo_inverse, solve_left, spectral_norm, symmetric_eigenvalues,
    symmetric_function, symmetrize,
};
use crate::model::InnovationsModel;
use crate::norms::{h2_norm, hinf_norm, min_tau_over_gap, StateSpace, TauGap};
use crate::sls::{c_min, RobustOptions};

/// Spectral radius of `A^ - K^ C^` from which [`auto_regularization`] no longer uses
/// Theorem 3's formula: `||R_{A^-K^C^}||_H2` grows without bound as the spectral radius
/// approaches 1 (and the Lyapunov solve behind it stops at `1 - 1e-12`).
const STABLE_CLOSED_LOOP: f64 = 1.0 - 1e-8;

/// Reciprocal condition number below which an alignment `S` counts as singular.
const SINGULAR_ALIGNMENT: f64 = 1e-12;

/// Parameter errors of Problem 2, in spectral norm:
/// `eps_A = ||A - A^||`, `eps_C = ||C - C^||`, `eps_K = ||K - K^||`, `eps_R = ||R - R^||`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ParameterErrors {
    /// `eps_A`.
    pub a: f64,
    /// `eps_C`.
    pub c: f64,
    /// `eps_K`.
    pub k: f64,
    /// `eps_R` (no theorem uses it; reported beside the others).
    pub r: f64,
}

impl ParameterErrors {
    /// All four errors equal to `eps`, the rows of `kfsc bounds`.
    pub fn uniform(eps: f64) -> Self {
        Self { a: eps, c: eps, k: eps, r: eps }
    }

    /// `eps = max(eps_A, eps_C, eps_K)`, the `eps` of Theorems 1 and 3.
    pub fn max(&self) -> f64 {
        self.a.max(self.c).max(self.k)
    }

    /// Errors with [`Error::InvalidOption`] naming `eps_A`, `eps_C`, `eps_K` or `eps_R`
    /// unless it is finite and non-negative.
    pub fn validate(&self) -> Result<()> {
        for (name, v) in [("eps_A", self.a), ("eps_C", self.c), ("eps_K", self.k), ("eps_R", self.r)] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(Error::invalid(name, v, "a finite number >= 0"));
            }
        }
        Ok(())
    }
}

/// The model in the true basis, `(S A^ S^{-1}, C^ S^{-1}, S K^, R^)`, for an alignment `S`
/// with `x ~ S x^` (`S = O_f^+ O^_f`, (28), from
/// [`crate::evaluate::alignment_from_observability`]; `S = I` for a model already in the
/// true basis).
///
/// Errors: [`Error::Shape`] naming `S` unless it is `n^ x n^`; [`Error::InvalidOption`]
/// naming `S` when it is singular (reciprocal condition number below `1e-12`).
pub fn aligned_model(model: &InnovationsModel, s: MatRef<'_, f64>) -> Result<InnovationsModel> {
    let n = model.n();
    check_shape("S", s, n, n, "n x n, the model's order (a true order different from it cannot be aligned)")?;
    check_finite("S", s)?;
    let sv = s.singular_values().map_err(|_| Error::Decomposition { what: "singular values of S".into() })?;
    let (max, min) = (sv.first().copied().unwrap_or(0.0), sv.last().copied().unwrap_or(0.0));
    if min <= SINGULAR_ALIGNMENT * max {
        let rcond = if max > 0.0 { min / max } else { 0.0 };
        return Err(Error::invalid("S", format!("a matrix with rcond {rcond:e}"), "an invertible alignment"));
    }
    let s_inv = solve_left(s, Mat::<f64>::identity(n, n).as_ref());
    InnovationsModel::new(s * model.a() * &s_inv, model.c() * &s_inv, s * model.k(), model.r().to_owned())
}

/// Parameter errors of a model against the truth in the true basis (Problem 2, method.md
/// section 5): `||A - S A^ S^{-1}||`, `||C - C^ S^{-1}||`, `||K - S K^||`, `||R - R^||`.
///
/// Errors: as [`aligned_model`], and [`Error::Shape`] naming `S` when the true system's
/// dimensions differ from the model's.
pub fn parameter_errors(
    truth: &InnovationsModel,
    model: &InnovationsModel,
    s: MatRef<'_, f64>,
) -> Result<ParameterErrors> {
    parameter_errors_checks(truth, model, s)?;
    errors_of_aligned(truth, &aligned_model(model, s)?)
}

/// The dimensions [`parameter_errors`] needs: `S` is `n x n^`, and the outputs agree.
fn parameter_errors_checks(truth: &InnovationsModel, model: &InnovationsModel, s: MatRef<'_, f64>) -> Result<()> {
    check_shape("S", s, truth.n(), model.n(), "n (true) x n^ (model), square")?;
    if truth.m() != model.m() {
        return Err(Error::Shape {
            name: "C^".into(),
            expected: format!("{} outputs, as the true system", truth.m()),
            got: format!("{} outputs", model.m()),
        });
    }
    Ok(())
}

/// The parameter errors of a model already in the true basis.
fn errors_of_aligned(truth: &InnovationsModel, al: &InnovationsModel) -> Result<ParameterErrors> {
    Ok(ParameterErrors {
        a: spectral_norm((truth.a() - al.a()).as_ref())?,
        c: spectral_norm((truth.c() - al.c()).as_ref())?,
        k: spectral_norm((truth.k() - al.k()).as_ref())?,
        r: spectral_norm((truth.r() - al.r()).as_ref())?,
    })
}

/// The system constants the theorems are built from, computed once per true system.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Constants {
    /// `rho(A)`.
    pub rho_a: f64,
    /// `rho(A - KC)`.
    pub rho_closed_loop: f64,
    /// `||C||_2`.
    pub norm_c: f64,
    /// `||K||_2`.
    pub norm_k: f64,
    /// `||R^{1/2}||_2 = sqrt(||R||_2)`.
    pub norm_r_sqrt: f64,
    /// `inf_rho tau(A-KC, rho) / (1 - rho)`, its minimiser and `tau` there (Theorems 1, 10).
    pub tau_gap: TauGap,
    /// `||R_{A-KC}||_H2 = sqrt(sum_t ||(A-KC)^t||_F^2)`.
    pub closed_loop_h2: f64,
    /// `||R_{A-KC}||_Hinf`.
    pub closed_loop_hinf: f64,
    /// `||[R_A K; I] R^{1/2}||_H2 = sqrt(tr Gamma + tr R)`, `Gamma = A Gamma A' + K R K'`.
    pub innovations_h2: f64,
    /// `||[R_A K; I]||_Hinf` (bound (9)).
    pub innovations_hinf: f64,
    /// `||[R_A K; I] R^{1/2}||_Hinf` (`C_KF` of the robust filter).
    pub weighted_innovations_hinf: f64,
    /// Theorem 3's smallest admissible regularization `2 (1 + ||K||) ||R_{A-KC}||_H2`.
    pub c_admissible: f64,
    /// `C_KF` of the CE filter (Theorem 10).
    pub c_kf_ce: f64,
    /// `C_KF` of the robust filter (Theorem 10).
    pub c_kf_robust: f64,
}

/// The constants of [`Constants`] for a true system.
///
/// Errors: [`Error::InvalidOption`] naming `A` or `A - KC` when the true system violates
/// Assumption 1 (`rho(A) < 1`, `rho(A - KC) < 1`); decomposition failures.
pub fn constants(truth: &InnovationsModel) -> Result<Constants> {
    let (n, m) = (truth.n(), truth.m());
    let closed = truth.closed_loop();
    let rho_a = truth.rho_a()?;
    let rho_closed_loop = truth.rho_closed_loop()?;
    if rho_a >= 1.0 {
        return Err(Error::invalid("A", format!("a true A with rho(A) = {rho_a}"), "rho(A) < 1 (Assumption 1)"));
    }
    if rho_closed_loop >= 1.0 {
        return Err(Error::invalid(
            "A - KC",
            format!("a true closed loop with rho(A - KC) = {rho_closed_loop}"),
            "rho(A - KC) < 1 (Assumption 1)",
        ));
    }
    let norm_c = spectral_norm(truth.c())?;
    let norm_k = spectral_norm(truth.k())?;
    let norm_r_sqrt = spectral_norm(truth.r())?.sqrt();
    let tau_gap = min_tau_over_gap(closed.as_ref())?;
    let resolvent = StateSpace::resolvent(closed.as_ref())?;
    let closed_loop_h2 = h2_norm(&resolvent)?;
    let closed_loop_hinf = hinf_norm(&resolvent)?.value;

    // [R_A K; I] W: state matrix A, input matrix K W, output [I; 0], feedthrough [0; W].
    let innovations = |w: MatRef<'_, f64>| {
        let stacked_c = Mat::from_fn(n + m, n, |i, j| if i == j { 1.0 } else { 0.0 });
        let stacked_d = Mat::from_fn(n + m, m, |i, j| if i >= n { w[(i - n, j)] } else { 0.0 });
        StateSpace::new(truth.a(), (truth.k() * w).as_ref(), stacked_c.as_ref(), stacked_d.as_ref())
    };
    let r_sqrt = symmetric_function(truth.r(), "R", f64::sqrt)?;
    let weighted = innovations(r_sqrt.as_ref())?;
    let innovations_h2 = h2_norm(&weighted)?;
    let weighted_innovations_hinf = hinf_norm(&weighted)?.value;
    let innovations_hinf = hinf_norm(&innovations(Mat::<f64>::identity(m, m).as_ref())?)?.value;

    Ok(Constants {
        rho_a,
        rho_closed_loop,
        norm_c,
        norm_k,
        norm_r_sqrt,
        tau_gap,
        closed_loop_h2,
        closed_loop_hinf,
        innovations_h2,
        innovations_hinf,
        weighted_innovations_hinf,
        c_admissible: 2.0 * (1.0 + norm_k) * closed_loop_h2,
        c_kf_ce: tau_gap.value * (1.0 + norm_k) * innovations_h2,
        c_kf_robust: closed_loop_h2 * (1.0 + norm_k) * weighted_innovations_hinf,
    })
}

/// Theorem 1 evaluated at given parameter errors.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Theorem1 {
    /// The `rho` used: the minimiser of `tau(A-KC, rho) / (1 - rho)`.
    pub rho: f64,
    /// `tau(A-KC, rho)`.
    pub tau: f64,
    /// `eps_A + eps_C (||K|| + eps_K) + eps_K ||C||`, the bound on `||(A-KC) - (A^-K^C^)||`
    /// in the proof.
    pub closed_loop_perturbation: f64,
    /// Left side of the robustness condition, `2 tau (eps_A + eps_C (||K|| + eps_K) + eps_K ||C||)`.
    pub lhs: f64,
    /// Right side, `1 - rho`.
    pub rhs: f64,
    /// `rhs / lhs` (`+inf` for zero errors): the condition holds iff it is at least 1.
    pub margin: f64,
    /// Whether the condition holds (then `L_CE = K^` and `J <= bound`).
    pub holds: bool,
    /// `Cbar = 2 tau / (1 - rho) (1 + ||K|| + eps_K)`.
    pub c_bar: f64,
    /// `sqrt(3) Cbar eps ||[R_A K; I] R^{1/2}||_H2`: a bound on `J_state` of the CE filter
    /// when `holds`, a number without guarantee otherwise.
    pub bound: f64,
}

/// Theorem 1 (near-optimal CE filter) for the true system's `constants` and errors `eps`:
/// the robustness condition with its margin and the bound on `J`, at the `rho` minimising
/// `tau(A-KC, rho) / (1 - rho)`, which maximises the margin and minimises the bound.
///
/// Errors: [`Error::InvalidOption`] naming an error that is negative or not finite.
pub fn theorem1(constants: &Constants, eps: &ParameterErrors) -> Result<Theorem1> {
    eps.validate()?;
    let TauGap { rho, tau, .. } = constants.tau_gap;
    let delta = eps.a + eps.c * (constants.norm_k + eps.k) + eps.k * constants.norm_c;
    let lhs = 2.0 * tau * delta;
    let rhs = 1.0 - rho;
    let margin = if lhs > 0.0 { rhs / lhs } else { f64::INFINITY };
    let c_bar = 2.0 * tau / (1.0 - rho) * (1.0 + constants.norm_k + eps.k);
    Ok(Theorem1 {
        rho,
        tau,
        closed_loop_perturbation: delta,
        lhs,
        rhs,
        margin,
        holds: lhs <= rhs,
        c_bar,
        bound: 3f64.sqrt() * c_bar * eps.max() * constants.innovations_h2,
    })
}

/// Theorem 3 evaluated at given parameter errors and regularization.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Theorem3 {
    /// The regularization `C` of problem (7) the theorem is evaluated at.
    pub regularization: f64,
    /// The smallest admissible `C`, `2 (1 + ||K||) ||R_{A-KC}||_H2`.
    pub c_admissible: f64,
    /// Whether `C >= c_admissible` (the first condition).
    pub regularization_admissible: bool,
    /// Left side of (8), `(eps_A + eps_C ||K||) ||R_{A-KC}||_Hinf`.
    pub lhs: f64,
    /// `0.5 / lhs` (`+inf` for zero errors): (8) holds iff it is at least 1.
    pub margin: f64,
    /// Whether (8) holds.
    pub condition8_holds: bool,
    /// Both conditions: then (7) is feasible and `J <= bound`.
    pub holds: bool,
    /// The right side of (9),
    /// `sqrt(3) C eps ||[R_A K; I]||_Hinf ||R^{1/2}|| + 2 eps ||R_{A-KC}||_H2 ||R^{1/2}||`: a
    /// bound on `J_state` of the robust filter when `holds`.
    pub bound: f64,
}

/// Theorem 3 (robust filter of problem (7)) for the true system's `constants`, errors `eps`
/// and regularization `C`: both conditions and the bound (9).
///
/// Errors: [`Error::InvalidOption`] naming `regularization` unless it is positive and
/// finite, or an error that is negative or not finite.
pub fn theorem3(constants: &Constants, eps: &ParameterErrors, regularization: f64) -> Result<Theorem3> {
    eps.validate()?;
    if !(regularization.is_finite() && regularization > 0.0) {
        return Err(Error::invalid("regularization", regularization, "a positive finite number"));
    }
    let lhs = (eps.a + eps.c * constants.norm_k) * constants.closed_loop_hinf;
    let regularization_admissible = regularization >= constants.c_admissible;
    let condition8_holds = lhs <= 0.5;
    let e = eps.max();
    Ok(Theorem3 {
        regularization,
        c_admissible: constants.c_admissible,
        regularization_admissible,
        lhs,
        margin: if lhs > 0.0 { 0.5 / lhs } else { f64::INFINITY },
        condition8_holds,
        holds: regularization_admissible && condition8_holds,
        bound: 3f64.sqrt() * regularization * e * constants.innovations_hinf * constants.norm_r_sqrt
            + 2.0 * e * constants.closed_loop_h2 * constants.norm_r_sqrt,
    })
}

/// Theorem 3 checked where it applies: on problem (7) posed on the aligned model.
#[derive(Debug, Clone, PartialEq)]
pub struct AlignedTheorem3 {
    /// The parameter errors of the aligned model (Problem 2).
    pub errors: ParameterErrors,
    /// Theorem 3 at those errors and the regularization of the options.
    pub theorem: Theorem3,
    /// When the theorem's conditions hold: the exact error of the robust filter designed on
    /// the aligned model `(S A^ S^{-1}, C^ S^{-1}, S K^, R^)`, evaluated in the true basis
    /// (`S = I`): the `J` that (9) bounds. `None` when the conditions do not hold (nothing is
    /// claimed, and no design is spent on it).
    pub evaluation: Option<Evaluation>,
}

/// Theorem 3 for an identified `model` with alignment `s` (`x ~ S x^`, (28)), evaluated on the
/// right object. The theorem concerns problem (7) *posed on the aligned model*: (7) is not
/// basis-invariant (its objective weighs `Phi_w` in the model's state coordinates), so the
/// robust filter designed in the identified basis is a different filter, and its `J` is not
/// what (9) bounds. This function aligns the model, takes its parameter errors, evaluates
/// the conditions at `options.regularization`, and, when they hold, designs (7) on the
/// aligned model with `options` and evaluates it against `truth` with `S = I`. The bound
/// [`Theorem3::bound`] is then to be compared with [`AlignedTheorem3::evaluation`]'s
/// `j_state`.
///
/// Errors: as [`parameter_errors`], [`theorem3`], [`crate::filter::design_robust`] and
/// [`crate::evaluate::evaluate`].
pub fn theorem3_on_aligned_model(
    constants: &Constants,
    truth: &InnovationsModel,
    model: &InnovationsModel,
    s: MatRef<'_, f64>,
    options: &RobustOptions,
) -> Result<AlignedTheorem3> {
    // parameter_errors' checks (shapes, output count), then the alignment, made once.
    parameter_errors_checks(truth, model, s)?;
    let aligned = aligned_model(model, s)?;
    let errors = errors_of_aligned(truth, &aligned)?;
    let theorem = theorem3(constants, &errors, options.regularization)?;
    let evaluation = if theorem.holds {
        let robust = design_robust(&aligned, options)?;
        let identity = Mat::<f64>::identity(truth.n(), truth.n());
        Some(evaluate(truth, &robust.predictor, identity.as_ref())?)
    } else {
        None
    };
    Ok(AlignedTheorem3 { errors, theorem, evaluation })
}

/// `C_ID` of (31) and its factors, for horizons `p` and `f`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IdentificationConstant {
    /// Past horizon `p`.
    pub past: usize,
    /// Future horizon `f`.
    pub future: usize,
    /// `||Sigma_E,f||_2`.
    pub future_noise_norm: f64,
    /// `sigma_min(Sigma_E,p)`.
    pub past_noise_min: f64,
    /// `sigma_n(G)`, the `n`-th singular value of the Hankel matrix (16); at the rounding
    /// level when `(A, C)` or `(A - KC, K)` loses rank on the horizons (Assumption 2 fails).
    pub hankel_sigma_n: f64,
    /// `sigma_n(O_{f-1} S)`.
    pub observability_sigma_n: f64,
    /// `C_ID` (`+inf` when a `sigma_n` is exactly 0).
    pub value: f64,
}

/// `C_ID` of (31) for horizons `past = p`, `future = f`, with `S = O_f^+ Obar_f` from the SVD
/// of the exact Hankel matrix `G = O_f K_p` with `W = I` ((27)-(28)).
///
/// Errors: [`Error::OrderTooLarge`] unless `m p >= n` and `m (f - 1) >= n` (so that
/// `sigma_n(G)` and `sigma_n(O_{f-1} S)` can be nonzero); [`Error::InvalidOption`] naming
/// `past` or `future` when zero.
pub fn c_id(truth: &InnovationsModel, past: usize, future: usize) -> Result<IdentificationConstant> {
    let (n, m) = (truth.n(), truth.m());
    if past == 0 || future == 0 {
        return Err(Error::invalid(if past == 0 { "past" } else { "future" }, 0, "a whole number >= 1"));
    }
    if m * past < n || m * (future - 1) < n {
        return Err(Error::OrderTooLarge {
            order: n,
            outputs: m,
            past,
            future,
            reason: "C_ID (31) needs m p >= n and m (f - 1) >= n".into(),
        });
    }
    let future_noise = noise_eigenvalues(truth, future)?;
    let future_noise_norm = future_noise.last().copied().unwrap_or(0.0);
    let past_noise_min = noise_eigenvalues(truth, past)?.first().copied().unwrap_or(0.0);

    let o_f = observability_matrix(truth.a(), truth.c(), future);
    let closed = truth.closed_loop();
    // K_p = [(A-KC)^{p-1} K, ..., (A-KC) K, K] (15): block j holds (A-KC)^{p-1-j} K.
    let mut k_p = Mat::<f64>::zeros(n, m * past);
    let mut block = truth.k().to_owned();
    for j in (0..past).rev() {
        k_p.as_mut().submatrix_mut(0, j * m, n, m).copy_from(&block);
        block = &closed * &block;
    }
    let g = &o_f * &k_p;
    let svd = g.thin_svd().map_err(|_| Error::Decomposition { what: "singular value decomposition of G".into() })?;
    let sv = svd.S().column_vector();
    let hankel_sigma_n = sv[n - 1].max(0.0);
    let o_bar = Mat::from_fn(m * future, n, |i, j| svd.U()[(i, j)] * sv[j].max(0.0).sqrt());
    let s = pseudo_inverse(o_f.as_ref())? * &o_bar;
    let o_upper_s = o_f.as_ref().subrows(0, m * (future - 1)) * &s;
    let osv = o_upper_s
        .singular_values()
        .map_err(|_| Error::Decomposition { what: "singular values of O_{f-1} S".into() })?;
    let observability_sigma_n = osv[n - 1];
    let value = if hankel_sigma_n > 0.0 && observability_sigma_n > 0.0 && past_noise_min > 0.0 {
        (future_noise_norm / past_noise_min).sqrt() / (observability_sigma_n * hankel_sigma_n.sqrt())
            * ((future * m * past * n) as f64).sqrt()
    } else {
        f64::INFINITY
    };
    Ok(IdentificationConstant {
        past,
        future,
        future_noise_norm,
        past_noise_min,
        hankel_sigma_n,
        observability_sigma_n,
        value,
    })
}

/// Eigenvalues, ascending, of `Sigma_E,s = T_s (I_s (x) R) T_s'`, the covariance of the
/// stacked noise `T_s E_k` (App. D).
fn noise_eigenvalues(truth: &InnovationsModel, s: usize) -> Result<Vec<f64>> {
    let m = truth.m();
    let t = toeplitz(truth, s);
    let r_blocks = Mat::from_fn(m * s, m * s, |i, j| if i / m == j / m { truth.r()[(i % m, j % m)] } else { 0.0 });
    let sigma = &t * &r_blocks * t.transpose();
    symmetric_eigenvalues(symmetrize(sigma.as_ref()).as_ref())
}

/// The block-Toeplitz matrix `T_s` of (17): identity blocks on the diagonal, `C A^{i-j-1} K`
/// in block `(i, j)` below it.
fn toeplitz(truth: &InnovationsModel, s: usize) -> Mat<f64> {
    let m = truth.m();
    let markov = crate::identify::markov_parameters(truth.a(), truth.c(), truth.k(), s);
    Mat::from_fn(m * s, m * s, |i, j| {
        let (bi, bj) = (i / m, j / m);
        match bi.cmp(&bj) {
            std::cmp::Ordering::Equal => f64::from(u8::from(i % m == j % m)),
            std::cmp::Ordering::Greater => markov[bi - bj - 1][(i % m, j % m)],
            std::cmp::Ordering::Less => 0.0,
        }
    })
}

/// Which rule [`auto_regularization`] applied.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum RegularizationRule {
    /// Theorem 3's choice `C = 2 (1 + ||K^||) ||R_{A^-K^C^}||_H2`, on the model itself
    /// (`rho(A^ - K^ C^) < 1`).
    Theorem3,
    /// `rho(A^ - K^ C^) >= 1`, where that norm is infinite: `C = relax_factor * C_min` on
    /// the FIR horizon (method.md section 4's relax rule).
    RelaxedCMin {
        /// `C_min` of problem (7) on the horizon.
        c_min: f64,
        /// The factor on `C_min`.
        relax_factor: f64,
        /// The FIR horizon.
        horizon: usize,
    },
}

impl RegularizationRule {
    /// The rule's name in rows and reports: `theorem3` or `relaxed_c_min`.
    pub fn name(&self) -> &'static str {
        match self {
            RegularizationRule::Theorem3 => "theorem3",
            RegularizationRule::RelaxedCMin { .. } => "relaxed_c_min",
        }
    }
}

/// The regularization `C` chosen for a model, and how.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AutoRegularization {
    /// The chosen `C`.
    pub value: f64,
    /// The rule that gave it.
    pub rule: RegularizationRule,
    /// `rho(A^ - K^ C^)`, which decided the rule.
    pub rho_closed_loop: f64,
}

/// `regularization = "auto"`: Theorem 3's admissible `C = 2 (1 + ||K^||) ||R_{A^-K^C^}||_H2`
/// evaluated on the model in its own basis when `rho(A^ - K^ C^) < 1 - 1e-8`. Otherwise the
/// norm is infinite (or, just below 1, too large to mean anything) and the rule is method.md
/// section 4's: `C = relax_factor * C_min` with the relax factor and FIR horizon of
/// `options` (its `regularization` is not used).
///
/// On the true model this is exactly [`Constants::c_admissible`]. On an identified model
/// it depends on the identified basis (problem (7) is not basis-invariant).
///
/// Errors: [`Error::HorizonTooShort`] when the fallback applies and the horizon is below
/// the observability index of `(A^, C^)`; decomposition failures.
pub fn auto_regularization(model: &InnovationsModel, options: &RobustOptions) -> Result<AutoRegularization> {
    let closed = model.closed_loop();
    let rho_closed_loop = model.rho_closed_loop()?;
    if rho_closed_loop < STABLE_CLOSED_LOOP {
        let h2 = h2_norm(&StateSpace::resolvent(closed.as_ref())?)?;
        let value = 2.0 * (1.0 + spectral_norm(model.k())?) * h2;
        return Ok(AutoRegularization { value, rule: RegularizationRule::Theorem3, rho_closed_loop });
    }
    let c_min = c_min(model.a(), model.c(), options.horizon)?.c_min;
    Ok(AutoRegularization {
        value: options.relax_factor * c_min,
        rule: RegularizationRule::RelaxedCMin { c_min, relax_factor: options.relax_factor, horizon: options.horizon },
        rho_closed_loop,
    })
}
