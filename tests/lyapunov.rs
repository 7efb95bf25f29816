//! The discrete Lyapunov solver on a hard case: a stable but strongly non-normal `F`, the
//! joint system of a filter with a large gain (tests/data/README.md).

mod common;
use common::fixture_data;

use kfsc_core::linalg::{spectral_radius, symmetric_eigenvalues};
use kfsc_core::lyapunov::{discrete_lyapunov, lyapunov_residual};

#[test]
fn a_strongly_non_normal_stable_equation_is_solved_to_a_small_residual() {
    let f = fixture_data("lyapunov_nonnormal_F.csv");
    let w = fixture_data("lyapunov_nonnormal_W.csv");
    let rho = spectral_radius(f.as_ref()).unwrap();
    assert!((rho - 0.8).abs() < 1e-9 && f.norm_l2() > 1e4, "rho {rho}, ||F|| {}", f.norm_l2());
    let x = discrete_lyapunov(f.as_ref(), w.as_ref()).unwrap().expect("F is stable");
    // The doubling alone ends at a relative residual of 6.2e-8 here, above the 1e-8 that
    // evaluation accepts; the refinement brings it to 1.2e-11.
    let residual = lyapunov_residual(f.as_ref(), w.as_ref(), x.as_ref());
    println!("relative residual {residual:.2e}");
    assert!(residual < 1e-10, "relative residual {residual:e}");
    // A covariance: symmetric, positive semidefinite to rounding.
    assert_eq!(x, x.transpose().to_owned());
    let smallest = symmetric_eigenvalues(x.as_ref()).unwrap().into_iter().fold(f64::INFINITY, f64::min);
    assert!(smallest >= -1e-12 * x.norm_l2(), "smallest eigenvalue {smallest:e}");
}
