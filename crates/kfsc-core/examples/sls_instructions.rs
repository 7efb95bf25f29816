//! Robust designs to count instructions of (docs/performance.md, "Problem (7) after issue
//! 12"): `MODEL COUNT` runs `design_robust` (C = 10, `T_h` = 30, relax) `COUNT` times.
//!
//! ```text
//! cargo build --release -p kfsc-core --example sls_instructions
//! valgrind --tool=callgrind target/release/examples/sls_instructions MODEL 21
//! valgrind --tool=callgrind target/release/examples/sls_instructions MODEL 1
//! ```
//!
//! The difference of the two "Collected" counts over 20 is one design. MODEL: `paper` (the
//! paper's system), `big` (a random stable 10-state, 2-output model, seed 3), `unst` (a
//! 3-state model with `rho(A) = 1.2`, whose CE filter takes the Riccati path).

use faer::Mat;
use kfsc_core::filter::design_robust;
use kfsc_core::linalg::spectral_radius;
use kfsc_core::sls::RobustOptions;
use kfsc_core::InnovationsModel;
use rand::rngs::StdRng;
use rand::SeedableRng;
use rand_distr::{Distribution, StandardNormal};

fn model(name: &str) -> Result<InnovationsModel, Box<dyn std::error::Error>> {
    let rows = |r: &[&[f64]]| Mat::from_fn(r.len(), r[0].len(), |i, j| r[i][j]);
    Ok(match name {
        "paper" => InnovationsModel::new(
            rows(&[&[0.8, 1.0, 0.0], &[0.0, 0.9, 1.0], &[0.0, 0.0, 0.9]]),
            rows(&[&[1.0, 0.0, 0.0]]),
            rows(&[&[1.5320], &[0.9401], &[0.1923]]),
            rows(&[&[10.6414]]),
        )?,
        "big" => {
            let mut rng = StdRng::seed_from_u64(3);
            let mut normal = |r: usize, c: usize, s: f64| {
                Mat::from_fn(r, c, |_, _| s * Distribution::<f64>::sample(&StandardNormal, &mut rng))
            };
            let a = normal(10, 10, 1.0);
            let a = &a * faer::Scale(0.95 / spectral_radius(a.as_ref())?);
            InnovationsModel::new(a, normal(2, 10, 1.0), normal(10, 2, 0.1), Mat::identity(2, 2))?
        }
        "unst" => InnovationsModel::new(
            rows(&[&[1.2, 1.0, 0.0], &[0.0, 0.9, 1.0], &[0.0, 0.0, 0.9]]),
            rows(&[&[1.0, 0.0, 0.0]]),
            rows(&[&[0.3], &[0.1], &[0.05]]),
            rows(&[&[1.0]]),
        )?,
        other => return Err(format!("MODEL: expected paper, big or unst, got {other:?}").into()),
    })
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [name, count] = args.as_slice() else {
        return Err("usage: sls_instructions MODEL COUNT".into());
    };
    let (m, count): (InnovationsModel, usize) = (model(name)?, count.parse()?);
    let options = RobustOptions::default();
    for _ in 0..count {
        design_robust(&m, &options)?;
    }
    Ok(())
}
