//! Inputs shared by the benches, all from fixed seeds, and the criterion settings.
//!
//! The models are identified from simulated data, as a user's would be. `benches/peers/compare.py`
//! builds the same ones through the `kfsc` binary (`simulate` then `identify` with the same
//! system, length, seed and horizons), so both sides time the same inputs.
//!
//! | case | system | T | seed | p = f | note |
//! |---|---|---|---|---|---|
//! | `n3` | paper (innovations form) | 5000 | 1 | 5 | typical: `A^ - K^ C^` stable |
//! | `n3_riccati` | paper | 500 | 0 | 5 | `rho(A^ - K^ C^)` = 1.13: the CE filter needs the DARE |
//! | `n10` | `benches/data/sys10.json` (noise form, m = 2) | 5000 | 1 | 10 | `rho(A^ - K^ C^)` = 1.03 |
//! | `n50` | `benches/data/sys50.json` (noise form, m = 5) | 20000 | 1 | 15 | `rho(A^ - K^ C^)` = 1.06 |

#![allow(dead_code)]

use std::time::Duration;

use criterion::Criterion;
use faer::{mat, Mat};
use kfsc_core::spec::Spec;
use kfsc_core::{identify, simulate, IdentifiedModel, IdentifyOptions, InnovationsModel, NoiseModel, Order};
use kfsc_core::{SystemModel, Weighting};

// The paper's system (Sec. 6), shared with the end-to-end tests of the same package.
#[path = "../../tests/common/mod.rs"]
mod shared;
pub use shared::paper;

/// Criterion settings for a 2-core machine: few samples, short windows.
pub fn config() -> Criterion {
    Criterion::default()
        .sample_size(10)
        .warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(2))
        .configure_from_args()
}

/// The 2-output system of `examples/noise2x3.toml`, in noise form with a cross term.
pub fn noise2x3() -> NoiseModel {
    NoiseModel::new(
        mat![[0.9, 0.3, 0.0], [-0.3, 0.9, 0.0], [0.0, 0.0, 0.6]],
        mat![[1.0, 0.0, 1.0], [0.0, 1.0, 0.5]],
        mat![[0.2, 0.0, 0.0], [0.0, 0.2, 0.0], [0.0, 0.0, 0.5]],
        mat![[0.5, 0.1], [0.1, 0.8]],
        Some(mat![[0.05, 0.0], [0.0, 0.0], [0.0, 0.05]]),
    )
    .expect("noise2x3 is valid")
}

/// A noise-form system of `benches/data/` (`sys10`, `sys50`).
pub fn data_system(name: &str) -> NoiseModel {
    let path = format!("{}/benches/data/{name}.json", env!("CARGO_MANIFEST_DIR"));
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{path}: {e}"));
    let spec: Spec = serde_json::from_str(&text).unwrap_or_else(|e| panic!("{path}: {e}"));
    match spec.system.expect("a [system] table").to_model().expect("a valid system") {
        SystemModel::Noise(m) => m,
        SystemModel::Innovations(_) => panic!("{path}: expected the noise form"),
    }
}

/// Simulated outputs (`T x m`).
pub fn outputs(system: &SystemModel, samples: usize, seed: u64) -> Mat<f64> {
    simulate::simulate(system, samples, seed, false).expect("simulation").outputs
}

/// Identification options with order `n`, `p = f = horizon`, MOESP.
pub fn options(n: usize, horizon: usize) -> IdentifyOptions {
    IdentifyOptions {
        past: horizon,
        future: horizon,
        weighting: Weighting::Moesp,
        ..IdentifyOptions::paper(Order::Fixed(n))
    }
}

/// A model identified from simulated data, with its true system.
pub struct Case {
    /// Name in bench ids.
    pub name: &'static str,
    /// The true system, innovations form.
    pub truth: InnovationsModel,
    /// The true system as simulated.
    pub system: SystemModel,
    /// The identification result.
    pub id: IdentifiedModel,
}

/// The cases of the module table: `n3`, `n3_riccati`, `n10`, `n50`.
pub fn case(name: &'static str) -> Case {
    let (system, samples, seed, order, horizon) = match name {
        "n3" => (SystemModel::Innovations(paper()), 5000, 1, 3, 5),
        "n3_riccati" => (SystemModel::Innovations(paper()), 500, 0, 3, 5),
        "n10" => (SystemModel::Noise(data_system("sys10")), 5000, 1, 10, 10),
        "n50" => (SystemModel::Noise(data_system("sys50")), 20000, 1, 50, 15),
        other => panic!("unknown case {other}"),
    };
    let y = outputs(&system, samples, seed);
    let id = identify(&[y.as_ref()], &options(order, horizon)).expect("identification");
    let truth = system.to_innovations().expect("innovations form");
    Case { name, truth, system, id }
}

/// The certainty-equivalent Riccati data of a model: `Q = K R K'`, `S = K R`.
pub fn ce_riccati_data(model: &InnovationsModel) -> (Mat<f64>, Mat<f64>) {
    let kr = model.k() * model.r();
    (&kr * model.k().transpose(), kr)
}
