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
