//! Linear stochastic models in the two forms of the paper.
//!
//! Innovations form (2), the form every algorithm works in:
//!
//! ```text
//! x_{k+1} = A x_k + K e_k,   y_k = C x_k + e_k,   e_k ~ N(0, R) i.i.d.,   x_0 = 0
//! ```
//!
//! Noise form (1), what many users have:
//!
//! ```text
//! z_{k+1} = A z_k + w_k,   y_k = C z_k + v_k,   cov([w; v]) = [[Q, S], [S', R]]
//! ```
//!
//! converted to innovations form through the filtering Riccati equation (4):
//! `K = (A P C' + S)(C P C' + R)^{-1}`, innovation covariance `C P C' + R`.
//!
//! Both forms may carry a measured input `u_k` (`m_u` entries) through `B` (`n x m_u`) and
//! `D` (`m x m_u`): `x+ = A x + B u + K e`, `y = C x + D u + e` (and `z+ = A z + B u + w`,
//! `y = C z + D u + v`). Without an input `m_u = 0`, `B` is `n x 0` and `D` is `m x 0`, and
//! every formula reduces to the output-only one above. The input does not change the noise
//! statistics, so the conversion (4) carries `B, D` over unchanged.

use faer::{Mat, MatRef};

use crate::error::{Error, Result};
use crate::linalg::{
    check_finite, check_positive_definite, check_shape, check_symmetric, is_observable, spectral_radius,
    symmetric_eigenvalues, symmetrize,
};
use crate::riccati::dare;

/// A model in innovations form (2): `x+ = A x + K e`, `y = C x + e`, `cov(e) = R`.
///
/// Validated on construction: `A` is `n x n`, `C` is `m x n`, `K` is `n x m`, `R` is
/// `m x m` symmetric positive definite, every entry finite.
#[derive(Debug, Clone, PartialEq)]
pub struct InnovationsModel {
    a: Mat<f64>,
    c: Mat<f64>,
    k: Mat<f64>,
    r: Mat<f64>,
    b: Mat<f64>,
    d: Mat<f64>,
}

/// Checks `B` (`n x m_u`) and `D` (`m x m_u`) of a model with `n` states and `m` outputs.
fn check_inputs(b: &Mat<f64>, d: &Mat<f64>, n: usize, m: usize) -> Result<()> {
    let mu = b.ncols();
    check_shape("B", b.as_ref(), n, mu, "n x m_u")?;
    check_shape("D", d.as_ref(), m, mu, "m x m_u (as many columns as B)")?;
    check_finite("B", b.as_ref())?;
    check_finite("D", d.as_ref())
}

impl InnovationsModel {
    /// Validates and builds the model; errors name the offending matrix.
    pub fn new(a: Mat<f64>, c: Mat<f64>, k: Mat<f64>, r: Mat<f64>) -> Result<Self> {
        let n = a.nrows();
        let m = c.nrows();
        if n == 0 {
            return Err(Error::Shape { name: "A".into(), expected: "n x n with n >= 1".into(), got: "0 x 0".into() });
        }
        if m == 0 {
            return Err(Error::Shape { name: "C".into(), expected: "m x n with m >= 1".into(), got: "0 rows".into() });
        }
        check_shape("A", a.as_ref(), n, n, "n x n")?;
        check_shape("C", c.as_ref(), m, n, "m x n")?;
        check_shape("K", k.as_ref(), n, m, "n x m")?;
        check_shape("R", r.as_ref(), m, m, "m x m")?;
        for (name, x) in [("A", &a), ("C", &c), ("K", &k), ("R", &r)] {
            check_finite(name, x.as_ref())?;
        }
        check_positive_definite("R", r.as_ref())?;
        let r = symmetrize(r.as_ref());
        Ok(Self { a, c, k, r, b: Mat::zeros(n, 0), d: Mat::zeros(m, 0) })
    }

    /// The model with a measured input: `B` (`n x m_u`) and `D` (`m x m_u`), validated.
    /// `m_u = 0` (an `n x 0` `B`) is the output-only model.
    pub fn with_inputs(self, b: Mat<f64>, d: Mat<f64>) -> Result<Self> {
        check_inputs(&b, &d, self.n(), self.m())?;
        Ok(Self { b, d, ..self })
    }

    /// Input matrix `B` (`n x m_u`; `n x 0` without inputs).
    pub fn b(&self) -> MatRef<'_, f64> {
        self.b.as_ref()
    }
    /// Feedthrough `D` (`m x m_u`; `m x 0` without inputs).
    pub fn d(&self) -> MatRef<'_, f64> {
        self.d.as_ref()
    }
    /// Input dimension `m_u` (0 without inputs).
    pub fn inputs(&self) -> usize {
        self.b.ncols()
    }

    /// State matrix `A` (`n x n`).
    pub fn a(&self) -> MatRef<'_, f64> {
        self.a.as_ref()
    }
    /// Output matrix `C` (`m x n`).
    pub fn c(&self) -> MatRef<'_, f64> {
        self.c.as_ref()
    }
    /// Kalman gain `K` (`n x m`).
    pub fn k(&self) -> MatRef<'_, f64> {
        self.k.as_ref()
    }
    /// Innovation covariance `R` (`m x m`).
    pub fn r(&self) -> MatRef<'_, f64> {
        self.r.as_ref()
    }
    /// State dimension `n`.
    pub fn n(&self) -> usize {
        self.a.nrows()
    }
    /// Output dimension `m`.
    pub fn m(&self) -> usize {
        self.c.nrows()
    }
    /// `rho(A)`; Assumption 1 asks for `< 1`.
    pub fn rho_a(&self) -> Result<f64> {
        spectral_radius(self.a.as_ref())
    }
    /// `A - K C`, the closed loop of the model's own (optimal) predictor.
    pub fn closed_loop(&self) -> Mat<f64> {
        &self.a - &self.k * &self.c
    }
    /// `rho(A - K C)`; Assumption 1 asks for `< 1`.
    pub fn rho_closed_loop(&self) -> Result<f64> {
        spectral_radius(self.closed_loop().as_ref())
    }
    /// Whether `(A, C)` is observable.
    pub fn is_observable(&self) -> Result<bool> {
        is_observable(self.a.as_ref(), self.c.as_ref())
    }
}

/// A model in noise form (1): `z+ = A z + w`, `y = C z + v`, `cov([w; v]) = [[Q, S], [S', R]]`.
///
/// Validated on construction: shapes, finiteness, `Q` symmetric, `R` symmetric positive
/// definite and the joint covariance positive semidefinite.
#[derive(Debug, Clone, PartialEq)]
pub struct NoiseModel {
    a: Mat<f64>,
    c: Mat<f64>,
    q: Mat<f64>,
    r: Mat<f64>,
    s: Mat<f64>,
    b: Mat<f64>,
    d: Mat<f64>,
}

impl NoiseModel {
    /// Validates and builds the model; `s = None` means `S = 0`.
    pub fn new(a: Mat<f64>, c: Mat<f64>, q: Mat<f64>, r: Mat<f64>, s: Option<Mat<f64>>) -> Result<Self> {
        let n = a.nrows();
        let m = c.nrows();
        if n == 0 || m == 0 {
            return Err(Error::Shape {
                name: if n == 0 { "A" } else { "C" }.into(),
                expected: "at least one state and one output".into(),
                got: format!("n = {n}, m = {m}"),
            });
        }
        let s = s.unwrap_or_else(|| Mat::zeros(n, m));
        check_shape("A", a.as_ref(), n, n, "n x n")?;
        check_shape("C", c.as_ref(), m, n, "m x n")?;
        check_shape("Q", q.as_ref(), n, n, "n x n")?;
        check_shape("R", r.as_ref(), m, m, "m x m")?;
        check_shape("S", s.as_ref(), n, m, "n x m")?;
        for (name, x) in [("A", &a), ("C", &c), ("Q", &q), ("R", &r), ("S", &s)] {
            check_finite(name, x.as_ref())?;
        }
        check_symmetric("Q", q.as_ref())?;
        check_positive_definite("R", r.as_ref())?;
        let joint = Mat::from_fn(n + m, n + m, |i, j| match (i < n, j < n) {
            (true, true) => q[(i, j)],
            (true, false) => s[(i, j - n)],
            (false, true) => s[(j, i - n)],
            (false, false) => r[(i - n, j - n)],
        });
        let ev = symmetric_eigenvalues(symmetrize(joint.as_ref()).as_ref())?;
        let (min, max) = (ev[0], ev[ev.len() - 1]);
        if min < -1e-10 * max.max(1.0) {
            return Err(Error::NotPositiveSemidefinite { name: "[[Q, S], [S', R]]".into(), min_eigenvalue: min });
        }
        Ok(Self {
            a,
            c,
            q: symmetrize(q.as_ref()),
            r: symmetrize(r.as_ref()),
            s,
            b: Mat::zeros(n, 0),
            d: Mat::zeros(m, 0),
        })
    }

    /// The model with a measured input: `B` (`n x m_u`) and `D` (`m x m_u`), validated.
    pub fn with_inputs(self, b: Mat<f64>, d: Mat<f64>) -> Result<Self> {
        check_inputs(&b, &d, self.n(), self.m())?;
        Ok(Self { b, d, ..self })
    }

    /// Input matrix `B` (`n x m_u`; `n x 0` without inputs).
    pub fn b(&self) -> MatRef<'_, f64> {
        self.b.as_ref()
    }
    /// Feedthrough `D` (`m x m_u`; `m x 0` without inputs).
    pub fn d(&self) -> MatRef<'_, f64> {
        self.d.as_ref()
    }
    /// Input dimension `m_u` (0 without inputs).
    pub fn inputs(&self) -> usize {
        self.b.ncols()
    }

    /// State matrix `A`.
    pub fn a(&self) -> MatRef<'_, f64> {
        self.a.as_ref()
    }
    /// Output matrix `C`.
    pub fn c(&self) -> MatRef<'_, f64> {
        self.c.as_ref()
    }
    /// Process noise covariance `Q`.
    pub fn q(&self) -> MatRef<'_, f64> {
        self.q.as_ref()
    }
    /// Measurement noise covariance `R`.
    pub fn r(&self) -> MatRef<'_, f64> {
        self.r.as_ref()
    }
    /// Cross covariance `S = E[w v']`.
    pub fn s(&self) -> MatRef<'_, f64> {
        self.s.as_ref()
    }
    /// State dimension `n`.
    pub fn n(&self) -> usize {
        self.a.nrows()
    }
    /// Output dimension `m`.
    pub fn m(&self) -> usize {
        self.c.nrows()
    }
    /// `rho(A)`.
    pub fn rho_a(&self) -> Result<f64> {
        spectral_radius(self.a.as_ref())
    }

    /// The equivalent innovations form: `P` stabilizing solution of (4),
    /// `K = (A P C' + S)(C P C' + R)^{-1}`, innovation covariance `C P C' + R`.
    pub fn to_innovations(&self) -> Result<InnovationsModel> {
        let sol = dare(self.a(), self.c(), self.q(), self.r(), Some(self.s()))?;
        InnovationsModel::new(self.a.clone(), self.c.clone(), sol.gain, sol.innovation_covariance)?
            .with_inputs(self.b.clone(), self.d.clone())
    }
}

/// Either form, as a spec file may hold.
#[derive(Debug, Clone, PartialEq)]
pub enum SystemModel {
    /// Innovations form (2).
    Innovations(InnovationsModel),
    /// Noise form (1).
    Noise(NoiseModel),
}

impl SystemModel {
    /// Input dimension `m_u` (0 without inputs).
    pub fn inputs(&self) -> usize {
        match self {
            SystemModel::Innovations(m) => m.inputs(),
            SystemModel::Noise(m) => m.inputs(),
        }
    }

    /// The innovations form (converting from noise form through (4)).
    pub fn to_innovations(&self) -> Result<InnovationsModel> {
        match self {
            SystemModel::Innovations(m) => Ok(m.clone()),
            SystemModel::Noise(m) => m.to_innovations(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_systems::paper;
    use faer::mat;

    #[test]
    fn paper_system_meets_assumption_1() {
        let m = paper();
        assert!((m.rho_a().unwrap() - 0.9).abs() < 1e-6);
        assert!(m.rho_closed_loop().unwrap() < 1.0);
        assert!(m.is_observable().unwrap());
    }

    #[test]
    fn shape_and_value_errors_name_the_matrix() {
        let e = InnovationsModel::new(Mat::identity(2, 2), mat![[1.0, 0.0]], mat![[1.0], [0.0], [0.0]], mat![[1.0]])
            .unwrap_err();
        assert!(matches!(&e, Error::Shape { name, .. } if name == "K"), "{e}");
        let e = InnovationsModel::new(Mat::identity(1, 1), mat![[1.0]], mat![[1.0]], mat![[-1.0]]).unwrap_err();
        assert!(matches!(&e, Error::NotPositiveDefinite { name, .. } if name == "R"), "{e}");
        let e = InnovationsModel::new(mat![[f64::NAN]], mat![[1.0]], mat![[1.0]], mat![[1.0]]).unwrap_err();
        assert!(matches!(&e, Error::NonFinite { name, .. } if name == "A"), "{e}");
    }

    #[test]
    fn noise_form_converts_through_the_riccati_equation() {
        // Scalar: P solves P = a^2 P + q - a^2 P^2 / (P + r) with s = 0.
        let (a, q, r) = (0.9, 0.5, 2.0);
        let nm = NoiseModel::new(mat![[a]], mat![[1.0]], mat![[q]], mat![[r]], None).unwrap();
        let inn = nm.to_innovations().unwrap();
        // Closed form: P^2 + (r - a^2 r - q) P - q r = 0.
        let b = r - a * a * r - q;
        let p = 0.5 * (-b + (b * b + 4.0 * q * r).sqrt());
        assert!((inn.k()[(0, 0)] - a * p / (p + r)).abs() < 1e-12);
        assert!((inn.r()[(0, 0)] - (p + r)).abs() < 1e-12);
    }

    #[test]
    fn inputs_are_validated_and_carried_through_the_conversion() {
        let m = InnovationsModel::new(mat![[0.5]], mat![[1.0]], mat![[0.3]], mat![[2.0]]).unwrap();
        assert_eq!(m.inputs(), 0);
        let e = m.clone().with_inputs(mat![[1.0, 2.0]], mat![[0.0]]).unwrap_err();
        assert!(matches!(&e, Error::Shape { name, .. } if name == "D"), "{e}");
        let e = m.clone().with_inputs(mat![[1.0], [2.0]], mat![[0.0]]).unwrap_err();
        assert!(matches!(&e, Error::Shape { name, .. } if name == "B"), "{e}");
        let e = m.clone().with_inputs(mat![[f64::NAN]], mat![[0.0]]).unwrap_err();
        assert!(matches!(&e, Error::NonFinite { name, .. } if name == "B"), "{e}");
        let with = m.with_inputs(mat![[1.0, 2.0]], mat![[0.5, 0.0]]).unwrap();
        assert_eq!(with.inputs(), 2);
        let nm = NoiseModel::new(mat![[0.9]], mat![[1.0]], mat![[0.5]], mat![[2.0]], None)
            .unwrap()
            .with_inputs(mat![[1.0]], mat![[0.25]])
            .unwrap();
        let inn = nm.to_innovations().unwrap();
        assert_eq!((inn.b()[(0, 0)], inn.d()[(0, 0)]), (1.0, 0.25));
    }

    #[test]
    fn noise_form_rejects_indefinite_joint_covariance() {
        let e = NoiseModel::new(mat![[0.5]], mat![[1.0]], mat![[1.0]], mat![[1.0]], Some(mat![[2.0]])).unwrap_err();
        assert!(matches!(e, Error::NotPositiveSemidefinite { .. }), "{e}");
    }
}
