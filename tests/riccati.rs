//! The certainty-equivalent design at the unit circle (issue 12 item 6, method.md section 3),
//! through the public API: a strictly stable `A^ - K^ C^` always gives `L = K^` (the
//! stabilizing solution is `P = 0`, however close to 1 the spectral radius), and an
//! eigenvalue on the circle or within `1e-8` outside it is the typed error.

use faer::{mat, Mat};
use kfsc_core::filter::design_ce;
use kfsc_core::riccati::{dare, riccati_residual};
use kfsc_core::{Error, InnovationsModel};

/// A model with `A^ - K^ C^ = diag(mu, 0.5)`.
fn model(mu: f64) -> InnovationsModel {
    let c = mat![[1.0, 1.0]];
    let k = mat![[0.3], [0.2]];
    let a = mat![[mu, 0.0], [0.0, 0.5]] + &k * &c;
    InnovationsModel::new(a, c, k, mat![[2.0]]).unwrap()
}

#[test]
fn a_strictly_stable_closed_loop_gives_l_equal_to_k() {
    for mu in [0.999, 1.0 - 1e-8, 1.0 - 1e-9, 1.0 - 1e-13] {
        let m = model(mu);
        let rho = m.rho_closed_loop().unwrap();
        assert!(rho < 1.0, "mu = {mu}: rho = {rho}");
        let ce = design_ce(&m).unwrap();
        assert!(!ce.used_riccati, "mu = {mu}");
        assert_eq!(ce.predictor.gain, m.k().to_owned());
        assert_eq!(ce.rho_closed_loop, rho);
        // P = 0 solves (4) with Q = K R K', S = K R: its residual is Q - S R^{-1} S' = 0.
        let kr = m.k() * m.r();
        let q = &kr * m.k().transpose();
        let p = Mat::<f64>::zeros(2, 2);
        let res = riccati_residual(m.a(), m.c(), q.as_ref(), m.r(), Some(kr.as_ref()), p.as_ref());
        assert!(res < 1e-15, "mu = {mu}: residual of P = 0 is {res:e}");
    }
}

#[test]
fn an_eigenvalue_on_or_just_outside_the_circle_is_the_typed_error() {
    for mu in [1.0, 1.0 + 1e-9, 1.0 + 1e-8 * 0.99] {
        let m = model(mu);
        match design_ce(&m) {
            Err(Error::NoStabilizingSolution { modulus, .. }) => {
                assert!((modulus - mu).abs() < 1e-12, "mu = {mu}: reported {modulus}")
            }
            other => panic!("mu = {mu}: expected NoStabilizingSolution, got {other:?}"),
        }
    }
    // Beyond the tolerance the Riccati equation is solved, and the filter is stable.
    let m = model(1.0 + 1e-6);
    let ce = design_ce(&m).unwrap();
    assert!(ce.used_riccati && ce.rho_closed_loop < 1.0, "{ce:?}");
    let kr = m.k() * m.r();
    let q = &kr * m.k().transpose();
    let sol = dare(m.a(), m.c(), q.as_ref(), m.r(), Some(kr.as_ref())).unwrap();
    assert!(sol.residual < 1e-12);
    // The mode at 1 + 1e-6 is mirrored to 1 / (1 + 1e-6); the stable one is kept.
    let mut moduli: Vec<f64> = sol.closed_loop_eigenvalues.iter().map(|z| z.norm()).collect();
    moduli.sort_by(f64::total_cmp);
    assert!((moduli[0] - 0.5).abs() < 1e-12 && (moduli[1] - 1.0 / (1.0 + 1e-6)).abs() < 1e-12, "{moduli:?}");
}
