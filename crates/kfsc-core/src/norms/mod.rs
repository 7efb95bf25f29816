//! System norms of stable discrete-time state-space systems, and the transient constant
//! `tau` of the paper's Theorem 1.
//!
//! A system `G(z) = D + C (zI - A)^{-1} B = sum_{t >= 0} G_t z^{-t}` with `G_0 = D`,
//! `G_t = C A^{t-1} B`, and `rho(A) < 1`. In the paper's Notation paragraph:
//!
//! ```text
//! ||G||_H2^2 = sum_{t >= 0} ||G_t||_F^2 = ||D||_F^2 + tr(C P C'),   P = A P A' + B B'
//! ||G||_Hinf = sup_{|z| = 1} ||G(z)||_2
//! tau(M, rho) = sup_{t >= 0} ||M^t||_2 rho^{-t}      (rho > rho(M))
//! ```
//!
//! H2 comes from the controllability Gramian `P`, one discrete Lyapunov solve
//! ([`crate::lyapunov::discrete_lyapunov`]); Hinf from a pencil level iteration (`hinf`);
//! `tau` and the constant `inf_rho tau(M, rho) / (1 - rho)` of Theorem 10 from the norms of
//! the powers of `M`, computed once (`tau`).

mod hinf;
mod tau;

pub use hinf::{hinf_norm, HinfNorm, HINF_RELATIVE_TOLERANCE};
pub use tau::{min_tau_over_gap, tau, Tau, TauGap, MAX_POWERS};

use faer::linalg::solvers::Solve;
use faer::{Mat, MatRef};

use crate::error::{Error, Result};
use crate::linalg::{check_finite, check_shape, spectral_radius, C64};
use crate::lyapunov::discrete_lyapunov;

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
