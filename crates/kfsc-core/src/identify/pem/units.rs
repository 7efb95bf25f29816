//! The units of the inputs the refinement's loop works in.
//!
//! The loop's DDLC basis is orthonormal in the Euclidean metric of `theta`. The columns of
//! `B` and `D` scale with the inputs' units, so the basis, the path and where the
//! statistical stop ends it would be oriented by those units. The loop therefore runs on the
//! inputs scaled per channel by the power of two nearest the inverse of their root mean
//! square, with `B, D` in the matching units, and maps the result back.
//!
//! Powers of two scale exactly in floating point: the predictor, the costs and the report
//! are those of the unscaled problem at the mapped parameters. Inputs rescaled by powers of
//! two give the refined model bit for bit. Inputs with a root mean square of 0.7-1.4 are not
//! scaled.
//!
//! The outputs are left in their units. Balancing their relative units the same way was
//! tried: it made power-of-two rescalings bit for bit, but the path still moved by about
//! 2e-3 (in the Markov parameters) under any other rescaling, as much as without it
//! (docs/method-notes.md, "known limitation").

use faer::{Mat, MatRef};

use crate::error::Result;
use crate::model::InnovationsModel;

/// Per input channel (every matrix `mu` wide), `2^{-e}` with `e` the rounded `log2` of its
/// root mean square over all trajectories (1 for a channel that is zero throughout).
pub(super) fn input_scales(inputs: &[MatRef<'_, f64>], mu: usize) -> Vec<f64> {
    let rows: usize = inputs.iter().map(|u| u.nrows()).sum();
    (0..mu)
        .map(|j| {
            let square: f64 = inputs.iter().map(|u| (0..u.nrows()).map(|k| u[(k, j)] * u[(k, j)]).sum::<f64>()).sum();
            crate::linalg::unit_scale(square / rows.max(1) as f64).unwrap_or(1.0)
        })
        .collect()
}

/// `data` with column `j` multiplied by `scales[j]`.
pub(super) fn scaled(data: &[MatRef<'_, f64>], scales: &[f64]) -> Vec<Mat<f64>> {
    data.iter().map(|x| Mat::from_fn(x.nrows(), x.ncols(), |k, j| x[(k, j)] * scales[j])).collect()
}

/// `model` for the inputs scaled by `su` (per channel): `B -> B diag(su)^{-1}`,
/// `D -> D diag(su)^{-1}`. Its inverse is the same map with the reciprocal scales.
pub(super) fn in_input_units(model: &InnovationsModel, su: &[f64]) -> Result<InnovationsModel> {
    let (b, d) = (model.b(), model.d());
    InnovationsModel::new(model.a().to_owned(), model.c().to_owned(), model.k().to_owned(), model.r().to_owned())?
        .with_inputs(
            Mat::from_fn(b.nrows(), b.ncols(), |i, j| b[(i, j)] / su[j]),
            Mat::from_fn(d.nrows(), d.ncols(), |i, j| d[(i, j)] / su[j]),
        )
}

/// The reciprocals of `scales`.
pub(super) fn reciprocal(scales: &[f64]) -> Vec<f64> {
    scales.iter().map(|s| 1.0 / s).collect()
}
