//! # kfsc-core: learn a Kalman filter for an unknown linear system from data
//!
//! The pipeline of Tsiamis, Matni and Pappas, "Sample Complexity of Kalman Filtering for
//! Unknown Systems" (L4DC 2020), for the innovations form (2)
//!
//! ```text
//! x_{k+1} = A x_k + K e_k,   y_k = C x_k + e_k,   e_k ~ N(0, R)
//! ```
//!
//! from one (or several) output trajectories `y_0 .. y_{T-1}`:
//!
//! 1. [`identify()`]: stochastic subspace identification (Algorithm 1, MOESP weighting)
//!    gives `A^, C^, K^, R^` with the singular values and `O^_f`;
//! 2. [`filter::design_ce`]: the certainty-equivalent Kalman filter, `L = K^` when
//!    `rho(A^ - K^ C^) < 1`, otherwise from the Riccati equation (4) with cross terms
//!    ([`riccati::dare`]);
//! 3. [`filter::design_robust`]: the robust filter of problem (7) by System Level
//!    Synthesis, a second-order cone program solved with Clarabel ([`sls`]);
//! 4. [`evaluate()`]: the exact mean-square prediction error `J` of each filter against the
//!    true system (Sec. 6).
//!
//! Modules: [`model`] (both model forms), [`simulate`](mod@simulate) (seeded
//! simulation), [`identify`](mod@identify), [`riccati`], [`lyapunov`], [`filter`],
//! [`sls`], [`evaluate`](mod@evaluate), [`linalg`] (small dense helpers), [`budget`] (what a request costs, refused over
//! the memory budget before allocating), [`error`].
//! Matrices are `faer::Mat<f64>`; functions take `MatRef` views. With the `nalgebra`
//! feature, the `interop` module converts to and from `nalgebra::DMatrix`.
//!
//! ## Example
//!
//! ```
//! use faer::mat;
//! use kfsc_core::{evaluate, filter, identify, simulate, InnovationsModel, IdentifyOptions, Order, Predictor};
//!
//! // The paper's system (Sec. 6).
//! let truth = InnovationsModel::new(
//!     mat![[0.8, 1.0, 0.0], [0.0, 0.9, 1.0], [0.0, 0.0, 0.9]],
//!     mat![[1.0, 0.0, 0.0]],
//!     mat![[1.5320], [0.9401], [0.1923]],
//!     mat![[10.6414]],
//! )?;
//! let y = simulate::simulate_innovations(&truth, 5000, 42, false)?.outputs;
//! let id = identify(&[y.as_ref()], &IdentifyOptions::with_order(Order::Fixed(3)))?;
//! let ce = filter::design_ce(&id.model)?;
//! let s = evaluate::alignment_from_observability(&truth, id.observability.as_ref())?;
//! let j = evaluate(&truth, &Predictor::Static(ce.predictor), s.as_ref())?;
//! assert!(j.stable && j.j_state < 2.0);
//! # Ok::<(), kfsc_core::Error>(())
//! ```

pub mod bounds;
pub mod budget;
pub mod error;
pub mod evaluate;
pub mod experiment;
pub mod filter;
pub mod filter_missing;
pub mod forecast;
pub mod identify;
#[cfg(feature = "nalgebra")]
pub mod interop;
pub mod jacobi;
pub mod linalg;
pub mod lyapunov;
pub mod model;
pub mod norms;
pub mod riccati;
pub mod simulate;
pub mod sls;
pub mod spec;
#[cfg(test)]
mod test_systems;
pub mod validate;

pub use error::{Error, Result};
pub use evaluate::{evaluate, Evaluation};
pub use filter::{CeFilter, FirPredictor, Predictor, RobustFilter, StaticPredictor};
pub use forecast::{forecast, forecast_with_inputs, Forecast};
pub use identify::{identify, IdentifiedModel, IdentifyOptions, Order, Weighting};
pub use model::{InnovationsModel, NoiseModel, SystemModel};
pub use validate::{validate, ValidateOptions, Validation};
