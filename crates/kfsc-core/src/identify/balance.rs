//! Output balancing: output-only identification on the outputs rescaled per channel by
//! powers of two, so that the estimate does not depend on their relative units (beyond a
//! factor of two), mapped back to the units given.
//!
//! With `E = diag(e)`, `e_c = 2^{k_c}` chosen so that every output's mean square lies
//! within a factor two of the largest one's (that output keeps `e_c = 1`), the data
//! `y~ = E y` are identified and the model of `y~`, `(A, E C, K E^{-1}, E R E)`, is mapped
//! back:
//!
//! ```text
//! C = E^{-1} C~,   K = K~ E,   R = E^{-1} R~ E^{-1},   O_f = (I_f (x) E^{-1}) O~_f
//! S = S~ E^{-1} (the covariance route's cross covariance),   log det R = log det R~ - 2 sum log e_c
//! with measured inputs also D = E^{-1} D~ and the removed output means E^{-1} y~_mean (B,
//! the initial states and the state basis are the same)
//! ```
//!
//! Why: MOESP weights the past stacks (any invertible change of the past's units leaves the
//! singular values unchanged) but not the future ones, so with outputs in very different
//! units the SVD keeps what the large output needs and loses the small one's dynamics; and
//! the prediction-error refinement, whose optimum is unit-invariant, then starts far from
//! it (docs/method-notes.md, "Output balancing"). Powers of two scale exactly, so
//! balancing and mapping back add no rounding, and data whose outputs are already within a
//! factor of about two of each other (always with one output) are not touched at all.

use faer::{Mat, MatRef};

use super::IdentifiedModel;
use crate::error::{Error, Result};
use crate::linalg::{channel_scales, scale_rows_cols, unit_scale};
use crate::model::InnovationsModel;

/// The per-output factors `e` of a balancing (at least one is 1, every one a power of two).
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct OutputBalance {
    factors: Vec<f64>,
}

impl OutputBalance {
    /// The balancing of the outputs whose joint covariance of stacked windows is
    /// `covariance` (`m` outputs per block), or `None` when every factor is 1 or an output
    /// has no variance (the identification then reports that itself, as without balancing).
    pub(crate) fn of_covariance(covariance: MatRef<'_, f64>, m: usize) -> Option<Self> {
        let d = channel_scales(covariance, m, "joint covariance").ok()?;
        Self::of_channel_scales(&d[..m])
    }

    /// The balancing of outputs with the given mean squares (one per output), with the same
    /// `None` cases.
    pub(crate) fn of_mean_squares(mean_squares: &[f64]) -> Option<Self> {
        let d = mean_squares.iter().map(|&v| unit_scale(v)).collect::<Option<Vec<f64>>>()?;
        Self::of_channel_scales(&d)
    }

    /// From `d_c = 2^{-round(log2 sd_c)}`: the largest output has the smallest `d`.
    fn of_channel_scales(d: &[f64]) -> Option<Self> {
        let smallest = d.iter().copied().fold(f64::INFINITY, f64::min);
        let factors: Vec<f64> = d.iter().map(|&x| x / smallest).collect();
        factors.iter().any(|&e| e != 1.0).then_some(Self { factors })
    }

    /// The balancing by given factors (an identification's `output_scales`): each must be a
    /// power of two, so that balancing and mapping back are exact.
    pub(crate) fn new(factors: Vec<f64>) -> Result<Self> {
        let exact = |e: f64| e.is_normal() && e > 0.0 && e.to_bits() & ((1u64 << 52) - 1) == 0;
        match factors.iter().position(|&e| !exact(e)) {
            Some(c) => Err(Error::invalid(
                format!("output_scales[{c}]"),
                factors[c],
                "a positive power of two (the factors balancing gives)",
            )),
            None if factors.is_empty() => Err(Error::invalid("output_scales", "empty", "one factor per output")),
            None => Ok(Self { factors }),
        }
    }

    /// The balancing that undoes this one (factors `1 / e`).
    pub(crate) fn inverse(&self) -> Self {
        Self { factors: self.factors.iter().map(|e| 1.0 / e).collect() }
    }

    /// The number of outputs.
    pub(crate) fn outputs(&self) -> usize {
        self.factors.len()
    }

    /// The joint covariance of the balanced outputs, `(I (x) E) M (I (x) E)`.
    pub(crate) fn covariance(&self, covariance: MatRef<'_, f64>) -> Mat<f64> {
        let e = stacked(&self.factors, covariance.nrows());
        scale_rows_cols(covariance, &e, &e)
    }

    /// The balanced trajectories `y_i E` (each `T_i x m`, one sample per row).
    pub(crate) fn trajectories(&self, ys: &[MatRef<'_, f64>]) -> Vec<Mat<f64>> {
        ys.iter().map(|y| Mat::from_fn(y.nrows(), y.ncols(), |k, c| y[(k, c)] * self.factors[c])).collect()
    }

    /// The identification of the balanced outputs mapped back to the units given (module
    /// docs). The singular values stay those of the balanced problem.
    pub(crate) fn restore(&self, id: IdentifiedModel) -> Result<IdentifiedModel> {
        let inv: Vec<f64> = self.factors.iter().map(|e| 1.0 / e).collect();
        let n = id.model.n();
        let ones = vec![1.0; n];
        let model = &id.model;
        let mut restored = InnovationsModel::new(
            model.a().to_owned(),
            scale_rows_cols(model.c(), &inv, &ones),
            scale_rows_cols(model.k(), &ones, &self.factors),
            scale_rows_cols(model.r(), &inv, &inv),
        )?;
        if model.inputs() > 0 {
            // D = E^{-1} D~; B is in the state equation, which balancing does not touch.
            let d = scale_rows_cols(model.d(), &inv, &vec![1.0; model.inputs()]);
            restored = restored.with_inputs(model.b().to_owned(), d)?;
        }
        let inputs = id.inputs.map(|report| super::InputReport {
            y_mean: report.y_mean.iter().zip(&inv).map(|(y, i)| y * i).collect(),
            ..report
        });
        let observability = scale_rows_cols(id.observability.as_ref(), &stacked(&inv, id.observability.nrows()), &ones);
        let noise_covariances = match &id.noise_covariances {
            // [[Q, S], [S', R]] with the output rows and columns scaled by E^{-1}.
            Some(noise) => {
                let w: Vec<f64> = ones.iter().chain(&inv).copied().collect();
                let joint = scale_rows_cols(noise.joint().as_ref(), &w, &w);
                Some(super::NoiseCovariances::from_joint(joint.as_ref(), n)?)
            }
            None => None,
        };
        let shift: f64 = 2.0 * self.factors.iter().map(|e| e.ln()).sum::<f64>();
        let refinement = id.refinement.map(|mut report| {
            report.log_det_before -= shift;
            report.log_det_after -= shift;
            report
        });
        Ok(IdentifiedModel {
            model: restored,
            observability,
            noise_covariances,
            refinement,
            inputs,
            output_scales: Some(self.factors.clone()),
            ..id
        })
    }
}

/// `values` repeated over the blocks of a stack of `side` entries.
fn stacked(values: &[f64], side: usize) -> Vec<f64> {
    (0..side).map(|i| values[i % values.len()]).collect()
}
