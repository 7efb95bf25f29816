//! Systems shared by the unit tests.

use faer::mat;

use crate::model::InnovationsModel;

/// The paper's example (Sec. 6): a Jordan block at 0.9, `rho(A - K C) < 1`.
pub fn paper() -> InnovationsModel {
    InnovationsModel::new(
        mat![[0.8, 1.0, 0.0], [0.0, 0.9, 1.0], [0.0, 0.0, 0.9]],
        mat![[1.0, 0.0, 0.0]],
        mat![[1.5320], [0.9401], [0.1923]],
        mat![[10.6414]],
    )
    .expect("the paper's system is valid")
}
