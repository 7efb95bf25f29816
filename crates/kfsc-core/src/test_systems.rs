//! Systems shared by the unit tests.

use faer::mat;

use faer::Mat;

use crate::linalg::spectral_radius;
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

/// A seeded random `n`-state, one-output model with `rho(A) = 0.9` and `rho(A - K C)`
/// below 0.95 (the system of benches/peers/scaling.py, drawn here by `rand`).
pub fn random_siso(n: usize, seed: u64) -> InnovationsModel {
    use rand::rngs::StdRng;
    use rand::SeedableRng;
    use rand_distr::{Distribution, StandardNormal};
    let mut rng = StdRng::seed_from_u64(seed);
    let mut draw = |r: usize, c: usize| {
        Mat::from_fn(r, c, |_, _| {
            let v: f64 = StandardNormal.sample(&mut rng);
            v
        })
    };
    let mut a = draw(n, n);
    a *= 0.9 / spectral_radius(a.as_ref()).unwrap();
    let (c, mut k) = (draw(1, n), draw(n, 1));
    while spectral_radius((&a - &k * &c).as_ref()).unwrap() > 0.95 {
        k *= 0.7;
    }
    InnovationsModel::new(a, c, k, Mat::identity(1, 1)).unwrap()
}

/// SISO, 3 states, eigenvalues 0.8, -0.5, 0.3 with comparable residues (every mode well
/// visible in the data) and `rho(A - K C) = 0.46`, one input, `D = 0.4` (the system of the
/// identification-with-inputs tests and docs/inputs.md).
pub fn siso_with_input() -> InnovationsModel {
    InnovationsModel::new(
        mat![[0.8, 0.2, 0.0], [0.0, -0.5, 0.0], [0.0, 0.0, 0.3]],
        mat![[1.0, 1.0, 1.0]],
        mat![[0.5], [-0.3], [0.1]],
        mat![[1.0]],
    )
    .expect("valid")
    .with_inputs(mat![[1.0], [1.0], [1.0]], mat![[0.4]])
    .expect("valid")
}

/// Two outputs, two inputs, 3 states; `D = 0` when `feedthrough` is false.
pub fn mimo_with_inputs(feedthrough: bool) -> InnovationsModel {
    let d = if feedthrough { mat![[0.4, 0.0], [0.1, -0.2]] } else { Mat::zeros(2, 2) };
    InnovationsModel::new(
        mat![[0.7, 0.2, 0.0], [0.0, -0.5, 0.3], [0.0, 0.0, 0.3]],
        mat![[1.0, 0.0, 1.0], [0.0, 1.0, 0.5]],
        mat![[0.4, 0.1], [0.0, 0.3], [0.2, 0.0]],
        mat![[1.0, 0.2], [0.2, 0.5]],
    )
    .expect("valid")
    .with_inputs(mat![[1.0, 0.0], [0.5, 1.0], [-1.0, 0.3]], d)
    .expect("valid")
}

/// A white unit-variance input (`t x mu`); its stream is offset from the simulator's noise
/// seeds so that the input is never the noise itself.
pub fn white_input(t: usize, mu: usize, seed: u64) -> Mat<f64> {
    use rand::rngs::StdRng;
    use rand::SeedableRng;
    use rand_distr::{Distribution, StandardNormal};
    let mut rng = StdRng::seed_from_u64(seed ^ 0x5eed_0000_u64);
    Mat::from_fn(t, mu, |_, _| StandardNormal.sample(&mut rng))
}

/// The paper's system with a two-input `B` and a feedthrough (the evaluation-with-inputs
/// tests).
pub fn paper_with_inputs() -> InnovationsModel {
    paper().with_inputs(mat![[1.0, 0.0], [0.5, -1.0], [0.2, 0.3]], mat![[0.3, -0.1]]).expect("valid")
}

/// [`paper_with_inputs`] with a wrong `B` and `D` (a model whose input response is off).
pub fn paper_with_wrong_inputs() -> InnovationsModel {
    paper().with_inputs(mat![[0.8, 0.1], [0.5, -1.0], [0.2, 0.3]], mat![[0.3, 0.0]]).expect("valid")
}

/// `model` (output-only) with output `i` in units `units[i]` times as large: `C` and `R`
/// scaled on the output side, `K` on the innovation side.
pub fn in_output_units(model: &InnovationsModel, units: &[f64]) -> InnovationsModel {
    let (n, m) = (model.n(), model.m());
    InnovationsModel::new(
        model.a().to_owned(),
        Mat::from_fn(m, n, |i, j| model.c()[(i, j)] * units[i]),
        Mat::from_fn(n, m, |i, j| model.k()[(i, j)] / units[j]),
        Mat::from_fn(m, m, |i, j| model.r()[(i, j)] * units[i] * units[j]),
    )
    .expect("valid")
}
