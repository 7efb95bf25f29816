//! The equation without its cross term, the form every solution route works on:
//! `P = Abar P (I + G P)^{-1} Abar' + Qbar` with `Abar = A - S R^{-1} C`,
//! `Qbar = Q - S R^{-1} S'`, `G = C' R^{-1} C` (module documentation of [`super`]).

use faer::linalg::matmul::matmul;
use faer::linalg::solvers::Solve;
use faer::{Accum, Mat, Par, Side};

use super::Problem;
use crate::error::{Error, Result};
use crate::lyapunov::symmetrize_in_place;

/// The equation without its cross term: `P = Abar P (I + G P)^{-1} Abar' + Qbar`.
pub(super) struct Reduced {
    /// `Abar = A - S R^{-1} C`.
    pub abar: Mat<f64>,
    /// `Qbar = Q - S R^{-1} S'`.
    pub qbar: Mat<f64>,
    /// `G = C' R^{-1} C`.
    pub g: Mat<f64>,
}

impl Reduced {
    pub fn new(pr: &Problem<'_>) -> Result<Self> {
        let llt =
            pr.r.llt(Side::Lower)
                .map_err(|_| Error::NotPositiveDefinite { name: "R".into(), min_eigenvalue: f64::NAN })?;
        let rinv_c = llt.solve(pr.c);
        let rinv_st = llt.solve(pr.s.transpose());
        let mut abar = pr.a.to_owned();
        matmul(&mut abar, Accum::Add, pr.s, &rinv_c, -1.0, Par::Seq);
        let mut qbar = pr.q.to_owned();
        matmul(&mut qbar, Accum::Add, pr.s, &rinv_st, -1.0, Par::Seq);
        symmetrize_in_place(&mut qbar);
        let mut g = Mat::zeros(pr.a.nrows(), pr.a.nrows());
        matmul(&mut g, Accum::Replace, pr.c.transpose(), &rinv_c, 1.0, Par::Seq);
        symmetrize_in_place(&mut g);
        Ok(Reduced { abar, qbar, g })
    }
}
