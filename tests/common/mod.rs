//! Helpers shared by the end-to-end tests: the paper's system and the fixture trajectories.
// Each test crate uses its own subset of these.
#![allow(dead_code)]

use std::path::Path;

use faer::{mat, Mat};
use kfsc_core::linalg::mat_from_rows;
use kfsc_core::InnovationsModel;

/// The paper's true system (Sec. 6) in innovations form.
pub fn paper() -> InnovationsModel {
    InnovationsModel::new(
        mat![[0.8, 1.0, 0.0], [0.0, 0.9, 1.0], [0.0, 0.0, 0.9]],
        mat![[1.0, 0.0, 0.0]],
        mat![[1.5320], [0.9401], [0.1923]],
        mat![[10.6414]],
    )
    .unwrap()
}

/// A trajectory of `tests/data` (one CSV row per time step).
pub fn fixture_data(name: &str) -> Mat<f64> {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data").join(name);
    let rows: Vec<Vec<f64>> = std::fs::read_to_string(path)
        .unwrap()
        .lines()
        .map(|l| l.split(',').map(|v| v.parse().unwrap()).collect())
        .collect();
    mat_from_rows("y", &rows).unwrap()
}
