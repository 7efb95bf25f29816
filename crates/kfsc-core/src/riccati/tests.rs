use super::*;
use crate::linalg::spectral_radius;
use crate::lyapunov::symmetrize_in_place;

fn mat(rows: &[&[f64]]) -> Mat<f64> {
    Mat::from_fn(rows.len(), rows[0].len(), |i, j| rows[i][j])
}

fn scalar(x: f64) -> Mat<f64> {
    Mat::from_fn(1, 1, |_, _| x)
}

fn paper_a() -> Mat<f64> {
    mat(&[&[0.8, 1.0, 0.0], &[0.0, 0.9, 1.0], &[0.0, 0.0, 0.9]])
}

fn paper_c() -> Mat<f64> {
    mat(&[&[1.0, 0.0, 0.0]])
}

/// The certainty-equivalent data `Q = K R K'`, `S = K R` (so `Q - S R^{-1} S' = 0`).
fn ce_noise(k: &Mat<f64>, r: &Mat<f64>) -> (Mat<f64>, Mat<f64>) {
    (k * r * k.transpose(), k * r)
}

/// Runs the Riccati recursion `P <- A P A' + Q - (A P C' + S)(C P C' + R)^{-1}(...)'`
/// from `P = Q`: the slow fixed point the solver must agree with.
fn riccati_recursion(a: &Mat<f64>, c: &Mat<f64>, q: &Mat<f64>, r: &Mat<f64>, s: &Mat<f64>, steps: usize) -> Mat<f64> {
    let mut p = q.clone();
    for _ in 0..steps {
        let cross = a * &p * c.transpose() + s;
        let sigma = c * &p * c.transpose() + r;
        let gain = crate::linalg::solve_right(cross.as_ref(), sigma.as_ref());
        p = a * &p * a.transpose() + q - &gain * cross.transpose();
        symmetrize_in_place(&mut p);
    }
    p
}

/// Checks the solution against the contract of [`dare`], independently of its own
/// verification.
fn check(sol: &DareSolution, a: &Mat<f64>, c: &Mat<f64>, q: &Mat<f64>, r: &Mat<f64>, s: Option<&Mat<f64>>) {
    let s_ref = s.map(|s| s.as_ref());
    let res = riccati_residual(a.as_ref(), c.as_ref(), q.as_ref(), r.as_ref(), s_ref, sol.p.as_ref());
    assert!(res < 1e-9, "residual {res:e}");
    assert!((res - sol.residual).abs() <= 1e-12, "reported residual {:e} vs {res:e}", sol.residual);
    let closed = a - &sol.gain * c;
    let rho = spectral_radius(closed.as_ref()).unwrap();
    assert!(rho < 1.0, "closed loop spectral radius {rho}");
    assert!((rho - sol.closed_loop_spectral_radius()).abs() < 1e-9);
    let s_full = s.cloned().unwrap_or_else(|| Mat::zeros(a.nrows(), c.nrows()));
    let gain = crate::linalg::solve_right(
        (a * &sol.p * c.transpose() + &s_full).as_ref(),
        (c * &sol.p * c.transpose() + r).as_ref(),
    );
    assert!((&gain - &sol.gain).norm_l2() <= 1e-9 * gain.norm_l2().max(1.0));
    let sigma = c * &sol.p * c.transpose() + r;
    assert!((&sigma - &sol.innovation_covariance).norm_l2() <= 1e-9 * sigma.norm_l2());
    assert_eq!(sol.p, sol.p.transpose().to_owned());
}

/// A deterministic dense `n x n` matrix of spectral radius `radius`.
fn dense_stable(n: usize, radius: f64) -> Mat<f64> {
    let m = Mat::from_fn(n, n, |i, j| ((i * 7 + j * 3 + 1) as f64).sin() + 0.3 * ((i * j + 2) as f64).cos());
    let rho = spectral_radius(m.as_ref()).unwrap();
    Mat::from_fn(n, n, |i, j| m[(i, j)] * radius / rho)
}

/// `(A, C, Q, R, S)`.
type NoiseSystem = (Mat<f64>, Mat<f64>, Mat<f64>, Mat<f64>, Mat<f64>);

/// Noise-form data of `n` states and `m` outputs with a non-zero cross term:
/// `[[Q, S], [S', R]] = H H' + 0.1 I`, deterministic.
fn noise_system(n: usize, m: usize) -> NoiseSystem {
    let a = dense_stable(n, 0.95);
    let c = Mat::from_fn(m, n, |i, j| ((2 * i + 5 * j + 3) as f64).cos());
    let h = Mat::from_fn(n + m, n + m, |i, j| 0.5 * ((3 * i + j * j + 1) as f64).sin());
    let joint = &h * h.transpose() + Mat::<f64>::identity(n + m, n + m) * 0.1;
    let q = joint.as_ref().submatrix(0, 0, n, n).to_owned();
    let s = joint.as_ref().submatrix(0, n, n, m).to_owned();
    let r = joint.as_ref().submatrix(n, n, m, m).to_owned();
    (a, c, q, r, s)
}

#[test]
fn scalar_closed_form() {
    let a = 0.5;
    let sol = dare(scalar(a).as_ref(), scalar(1.0).as_ref(), scalar(1.0).as_ref(), scalar(1.0).as_ref(), None).unwrap();
    // P = a^2 P - a^2 P^2 / (P + 1) + 1  <=>  P^2 - a^2 P - 1 = 0.
    let exact = (a * a + (a.powi(4) + 4.0).sqrt()) / 2.0;
    assert!((sol.p[(0, 0)] - exact).abs() < 1e-14, "{} vs {exact}", sol.p[(0, 0)]);
    assert!((sol.gain[(0, 0)] - a * exact / (exact + 1.0)).abs() < 1e-14);
    assert!((sol.innovation_covariance[(0, 0)] - (exact + 1.0)).abs() < 1e-14);
    check(&sol, &scalar(a), &scalar(1.0), &scalar(1.0), &scalar(1.0), None);
}

#[test]
fn certainty_equivalent_path_with_unstable_a_minus_kc() {
    let (a, c, r) = (paper_a(), paper_c(), scalar(10.6414));
    let k = mat(&[&[0.2], &[0.0], &[0.5]]);
    let open = &a - &k * &c;
    let eig = eigenvalues(open.as_ref()).unwrap();
    assert!(eig.iter().any(|z| z.norm() > 1.0), "A - K C must be unstable: {eig:?}");
    assert!(eig.iter().all(|z| (z.norm() - 1.0).abs() > 1e-3), "no unit-circle eigenvalue: {eig:?}");
    let (q, s) = ce_noise(&k, &r);
    let sol = dare(a.as_ref(), c.as_ref(), q.as_ref(), r.as_ref(), Some(s.as_ref())).unwrap();
    check(&sol, &a, &c, &q, &r, Some(&s));
    assert!(sol.closed_loop_spectral_radius() < 1.0);
    assert!(sol.p.norm_l2() > 1e-3, "an unstable A - K C needs a non-zero P");
}

#[test]
fn certainty_equivalent_path_with_stable_a_minus_kc_gives_p_zero() {
    let (a, c, r) = (paper_a(), paper_c(), scalar(10.6414));
    let k = mat(&[&[1.5320], &[0.9401], &[0.1923]]);
    assert!(spectral_radius((&a - &k * &c).as_ref()).unwrap() < 1.0);
    let (q, s) = ce_noise(&k, &r);
    let sol = dare(a.as_ref(), c.as_ref(), q.as_ref(), r.as_ref(), Some(s.as_ref())).unwrap();
    assert!(sol.p.norm_l2() < 1e-10 * q.norm_l2(), "||P|| = {:e}", sol.p.norm_l2());
    assert!((&sol.gain - &k).norm_l2() < 1e-9, "L = {:?}", sol.gain);
    check(&sol, &a, &c, &q, &r, Some(&s));
}

#[test]
fn noise_form_with_cross_term_matches_the_recursion() {
    let (a, c, q, r, s) = noise_system(3, 2);
    assert!(s.norm_l2() > 0.1);
    let sol = dare(a.as_ref(), c.as_ref(), q.as_ref(), r.as_ref(), Some(s.as_ref())).unwrap();
    check(&sol, &a, &c, &q, &r, Some(&s));
    let slow = riccati_recursion(&a, &c, &q, &r, &s, 5000);
    let diff = (&slow - &sol.p).norm_l2() / sol.p.norm_l2();
    assert!(diff < 1e-8, "recursion and solver differ by {diff:e}");
}

#[test]
fn eigenvalue_on_the_unit_circle_has_no_stabilizing_solution() {
    // a - k c = 1 with Q - S R^{-1} S' = 0.
    let (a, c, r, k) = (scalar(2.0), scalar(1.0), scalar(1.0), scalar(1.0));
    let (q, s) = ce_noise(&k, &r);
    let e = dare(a.as_ref(), c.as_ref(), q.as_ref(), r.as_ref(), Some(s.as_ref())).unwrap_err();
    match e {
        Error::NoStabilizingSolution { modulus, .. } => assert!((modulus - 1.0).abs() < 1e-8, "{modulus}"),
        other => panic!("expected NoStabilizingSolution, got {other}"),
    }
    // A complex pair on the circle: a rotation with no noise.
    let rot = mat(&[&[0.0, -1.0], &[1.0, 0.0]]);
    let e = dare(rot.as_ref(), mat(&[&[1.0, 0.0]]).as_ref(), Mat::zeros(2, 2).as_ref(), scalar(1.0).as_ref(), None)
        .unwrap_err();
    assert!(matches!(e, Error::NoStabilizingSolution { im, .. } if im.abs() > 0.5), "{e}");
}

#[test]
fn undetectable_system_is_reported() {
    let a = mat(&[&[1.2, 0.0], &[0.0, 0.5]]);
    let c = mat(&[&[0.0, 1.0]]);
    let e = dare(a.as_ref(), c.as_ref(), Mat::<f64>::identity(2, 2).as_ref(), scalar(1.0).as_ref(), None).unwrap_err();
    match e {
        Error::NotDetectable { re, modulus, .. } => {
            assert!((re - 1.2).abs() < 1e-12 && (modulus - 1.2).abs() < 1e-12, "{e}")
        }
        other => panic!("expected NotDetectable, got {other}"),
    }
    // With no noise on the hidden mode as well.
    let q = mat(&[&[0.0, 0.0], &[0.0, 1.0]]);
    let e = dare(a.as_ref(), c.as_ref(), q.as_ref(), scalar(1.0).as_ref(), None).unwrap_err();
    assert!(matches!(e, Error::NotDetectable { .. }), "{e}");
}

#[test]
fn invalid_input_is_named() {
    let (a, c, q, r) = (paper_a(), paper_c(), Mat::<f64>::identity(3, 3), scalar(1.0));
    let name = |e: Error| match e {
        Error::Shape { name, .. } | Error::NonFinite { name, .. } | Error::NotPositiveDefinite { name, .. } => name,
        Error::NotSymmetric { name, .. } => name,
        other => panic!("unexpected {other}"),
    };
    let run = |a: &Mat<f64>, c: &Mat<f64>, q: &Mat<f64>, r: &Mat<f64>, s: Option<&Mat<f64>>| {
        dare(a.as_ref(), c.as_ref(), q.as_ref(), r.as_ref(), s.map(|s| s.as_ref())).unwrap_err()
    };
    assert_eq!(name(run(&Mat::zeros(3, 2), &c, &q, &r, None)), "A");
    assert_eq!(name(run(&Mat::zeros(0, 0), &Mat::zeros(1, 0), &Mat::zeros(0, 0), &r, None)), "A");
    assert_eq!(name(run(&a, &Mat::zeros(1, 2), &q, &r, None)), "C");
    assert_eq!(name(run(&a, &Mat::zeros(0, 3), &q, &Mat::zeros(0, 0), None)), "C");
    assert_eq!(name(run(&a, &c, &Mat::<f64>::identity(2, 2), &r, None)), "Q");
    assert_eq!(name(run(&a, &c, &q, &Mat::<f64>::identity(2, 2), None)), "R");
    assert_eq!(name(run(&a, &c, &q, &r, Some(&Mat::zeros(1, 3)))), "S");
    let mut nan = a.clone();
    nan[(2, 1)] = f64::INFINITY;
    assert_eq!(name(run(&nan, &c, &q, &r, None)), "A");
    let mut asym = q.clone();
    asym[(0, 2)] = 0.5;
    assert_eq!(name(run(&a, &c, &asym, &r, None)), "Q");
    assert_eq!(name(run(&a, &c, &q, &scalar(0.0), None)), "R");
    assert_eq!(name(run(&a, &c, &q, &scalar(-1.0), None)), "R");
    let s_nan = Mat::from_fn(3, 1, |i, _| if i == 1 { f64::NAN } else { 0.0 });
    assert_eq!(name(run(&a, &c, &q, &r, Some(&s_nan))), "S");
    assert!(riccati_residual(a.as_ref(), c.as_ref(), q.as_ref(), r.as_ref(), None, r.as_ref()).is_infinite());
}

#[test]
fn nearly_repeated_closed_loop_eigenvalues() {
    // The paper's A has a Jordan block at 0.9; with little process noise the closed loop
    // stays close to it, so the pencil's stable eigenvalues nearly coincide. (Newton
    // refinement itself is exercised by `larger_systems` at n = 50 and by the defective
    // cases below.)
    let (a, c, r) = (paper_a(), paper_c(), scalar(1.0));
    let q = Mat::<f64>::identity(3, 3) * 1e-6;
    let sol = dare(a.as_ref(), c.as_ref(), q.as_ref(), r.as_ref(), None).unwrap();
    check(&sol, &a, &c, &q, &r, None);
    let slow = riccati_recursion(&a, &c, &q, &r, &Mat::zeros(3, 1), 20000);
    assert!((&slow - &sol.p).norm_l2() < 1e-8 * sol.p.norm_l2(), "{:?} vs {:?}", slow, sol.p);
}

#[test]
fn defective_stable_closed_loop_without_noise() {
    // Q = 0 and A stable: P = 0, L = 0 and the closed loop is A itself, with a Jordan
    // block, so the eigenvector basis of the stable subspace is (nearly) singular.
    let (a, c) = (paper_a(), paper_c());
    let sol = dare(a.as_ref(), c.as_ref(), Mat::zeros(3, 3).as_ref(), scalar(1.0).as_ref(), None).unwrap();
    assert!(sol.p.norm_l2() < 1e-10, "||P|| = {:e}", sol.p.norm_l2());
    assert!(sol.gain.norm_l2() < 1e-9, "L = {:?}", sol.gain);
    check(&sol, &a, &c, &Mat::zeros(3, 3), &scalar(1.0), None);
}

/// The observer gain placing the eigenvalues of `A - K C` at `roots` (one output), by
/// Ackermann's formula `K = p(A) O^{-1} e_n`.
fn place(a: &Mat<f64>, c: &Mat<f64>, roots: &[f64]) -> Mat<f64> {
    let n = a.nrows();
    let mut poly = Mat::<f64>::identity(n, n);
    for &root in roots {
        poly = &poly * (a - Mat::<f64>::identity(n, n) * root);
    }
    let o = crate::linalg::observability_matrix(a.as_ref(), c.as_ref(), n);
    let e_n = Mat::from_fn(n, 1, |i, _| if i + 1 == n { 1.0 } else { 0.0 });
    poly * crate::linalg::solve_left(o.as_ref(), e_n.as_ref())
}

#[test]
fn defective_unstable_a_minus_kc() {
    // A - K C with a Jordan block at 1.2 (one output: a repeated eigenvalue is one
    // block), so the stabilizing closed loop has a Jordan block at 1 / 1.2 and the
    // eigenvectors of the pencil do not span its stable subspace. Once with a stable A,
    // once with an unstable one, where no stabilizing gain is known beforehand.
    let c = paper_c();
    let r = scalar(2.0);
    for a in [paper_a(), mat(&[&[1.1, 1.0, 0.0], &[0.0, 1.05, 1.0], &[0.0, 0.0, 0.5]])] {
        let k = place(&a, &c, &[1.2, 1.2, 0.5]);
        let (q, s) = ce_noise(&k, &r);
        let sol = dare(a.as_ref(), c.as_ref(), q.as_ref(), r.as_ref(), Some(s.as_ref())).unwrap();
        check(&sol, &a, &c, &q, &r, Some(&s));
        let mut moduli: Vec<f64> = sol.closed_loop_eigenvalues.iter().map(|z| z.norm()).collect();
        moduli.sort_by(f64::total_cmp);
        for (got, want) in moduli.iter().zip([0.5, 1.0 / 1.2, 1.0 / 1.2]) {
            assert!((got - want).abs() < 1e-6, "closed loop moduli {moduli:?}");
        }
    }
}

#[test]
fn defective_closed_loop_with_unstable_open_loop() {
    // No process noise: the closed loop keeps the stable Jordan block of A and mirrors
    // the unstable part. The eigenvector basis of the stable subspace is singular, and
    // as A is unstable no stabilizing gain is known beforehand: the start comes from the
    // regularized equation.
    let cases = [
        (mat(&[&[1.2, 1.0], &[0.0, 1.2]]), mat(&[&[1.0, 0.0]]), vec![1.0 / 1.2, 1.0 / 1.2]),
        (
            mat(&[&[0.5, 1.0, 0.0], &[0.0, 0.5, 0.0], &[0.0, 0.0, 1.5]]),
            mat(&[&[1.0, 0.0, 1.0]]),
            vec![0.5, 0.5, 1.0 / 1.5],
        ),
    ];
    for (a, c, want) in cases {
        let (n, q, r) = (a.nrows(), Mat::zeros(a.nrows(), a.nrows()), scalar(1.0));
        let sol = dare(a.as_ref(), c.as_ref(), q.as_ref(), r.as_ref(), None).unwrap();
        check(&sol, &a, &c, &q, &r, None);
        let mut moduli: Vec<f64> = sol.closed_loop_eigenvalues.iter().map(|z| z.norm()).collect();
        moduli.sort_by(f64::total_cmp);
        let mut want = want;
        want.sort_by(f64::total_cmp);
        for (got, want) in moduli.iter().zip(&want) {
            assert!((got - want).abs() < 1e-6, "n = {n}: closed loop moduli {moduli:?}, expected {want:?}");
        }
    }
}

#[test]
fn singular_reduced_dynamics() {
    // A - K C has eigenvalues 0 and 1.5: the pencil has a zero and an infinite eigenvalue.
    let a = mat(&[&[0.5, 1.0], &[0.0, 1.5]]);
    let c = mat(&[&[1.0, 0.0]]);
    let k = mat(&[&[0.5], &[0.0]]);
    let r = scalar(2.0);
    let (q, s) = ce_noise(&k, &r);
    let sol = dare(a.as_ref(), c.as_ref(), q.as_ref(), r.as_ref(), Some(s.as_ref())).unwrap();
    check(&sol, &a, &c, &q, &r, Some(&s));
}

/// `P` by the pencil method alone (eigenvectors of the symplectic pencil, refined).
fn pencil_solution(a: &Mat<f64>, c: &Mat<f64>, q: &Mat<f64>, r: &Mat<f64>, s: &Mat<f64>) -> Mat<f64> {
    let pr = Problem::validated(a.as_ref(), c.as_ref(), q.as_ref(), r.as_ref(), s.as_ref()).unwrap();
    let reduced = Reduced::new(&pr).unwrap();
    let p0 = reduced.stable_subspace_solution().unwrap().unwrap();
    let mut ws = Workspace::new(a.nrows(), c.nrows());
    polish(&pr, &mut ws, &mut None, p0).0
}

#[test]
fn fast_paths_agree_with_the_pencil_method() {
    let mut cases = Vec::new();
    for (n, m) in [(3, 1), (10, 2), (50, 3)] {
        let (a, c, q, r, s) = noise_system(n, m);
        cases.push((a.clone(), c.clone(), q, r.clone(), s, false));
        let k = Mat::from_fn(n, m, |i, j| 0.8 * ((i + 3 * j + 1) as f64).sin());
        let (q, s) = ce_noise(&k, &r);
        cases.push((a, c, q, r, s, true));
    }
    let (a, c, r) = (paper_a(), paper_c(), scalar(10.6414));
    let (q, s) = ce_noise(&mat(&[&[0.2], &[0.0], &[0.5]]), &r);
    cases.push((a, c, q, r, s, true));
    for (a, c, q, r, s, ce) in cases {
        let pr = Problem::validated(a.as_ref(), c.as_ref(), q.as_ref(), r.as_ref(), s.as_ref()).unwrap();
        let reduced = Reduced::new(&pr).unwrap();
        let negligible = reduced.qbar.norm_l2() <= QBAR_NEGLIGIBLE * q.norm_l2();
        assert_eq!(negligible, ce, "n = {}: the CE data take the Qbar = 0 path", a.nrows());
        let fast = if ce { reduced.unstable_subspace_solution() } else { reduced.doubling_solution() };
        assert!(fast.is_some(), "n = {}, ce = {ce}: the fast path gave no solution", a.nrows());
        let sol = dare(a.as_ref(), c.as_ref(), q.as_ref(), r.as_ref(), Some(s.as_ref())).unwrap();
        check(&sol, &a, &c, &q, &r, Some(&s));
        let reference = pencil_solution(&a, &c, &q, &r, &s);
        let diff = (&sol.p - &reference).norm_l2() / reference.norm_l2().max(1.0);
        assert!(diff < 1e-10, "n = {}, ce = {ce}: fast and pencil P differ by {diff:e}", a.nrows());
    }
}

#[test]
fn larger_systems() {
    for (n, m) in [(10, 2), (50, 3)] {
        let (a, c, q, r, s) = noise_system(n, m);
        let sol = dare(a.as_ref(), c.as_ref(), q.as_ref(), r.as_ref(), Some(s.as_ref())).unwrap();
        check(&sol, &a, &c, &q, &r, Some(&s));
        // The certainty-equivalent form of the same size, with A - K C unstable.
        let k = Mat::from_fn(n, m, |i, j| 0.8 * ((i + 3 * j + 1) as f64).sin());
        assert!(spectral_radius((&a - &k * &c).as_ref()).unwrap() > 1.0);
        let (q, s) = ce_noise(&k, &r);
        let sol = dare(a.as_ref(), c.as_ref(), q.as_ref(), r.as_ref(), Some(s.as_ref())).unwrap();
        check(&sol, &a, &c, &q, &r, Some(&s));
    }
}

/// Issue 12 item 5: certainty-equivalent data (`Q = K R K'` singular, `S = K R`) with
/// `A - K C = J`, a 3 x 3 Jordan block at `1 + delta`. `K` and `C` are chosen so that `A - K C`
/// is `J` in floating point too (`K C` only touches the first row, in dyadic numbers).
fn jordan_ce_case(delta: f64) -> (Mat<f64>, Mat<f64>, Mat<f64>, Mat<f64>) {
    let l = 1.0 + delta;
    let j = mat(&[&[l, 1.0, 0.0], &[0.0, l, 1.0], &[0.0, 0.0, l]]);
    let c = mat(&[&[1.0, 0.5, 0.25]]);
    let k = mat(&[&[0.5], &[0.0], &[0.0]]);
    let a = &j + &k * &c;
    (a, c, k, scalar(2.0))
}

/// `Y` with `J' Y J - Y = G` by Kronecker vectorisation, `(J' (x) J' - I) vec(Y) = vec(G)`
/// (column-major `vec`, `vec(J' Y J) = (J' (x) J') vec(Y)`): a dense linear solve that shares
/// nothing with the solver's Schur route.
fn kronecker_stein(j: &Mat<f64>, g: &Mat<f64>) -> Mat<f64> {
    let n = j.nrows();
    let op = Mat::from_fn(n * n, n * n, |row, col| {
        let (i1, i2) = (row % n, row / n);
        let (k1, k2) = (col % n, col / n);
        j[(k2, i2)] * j[(k1, i1)] - if row == col { 1.0 } else { 0.0 }
    });
    let rhs = Mat::from_fn(n * n, 1, |row, _| g[(row % n, row / n)]);
    let y = crate::linalg::solve_left(op.as_ref(), rhs.as_ref());
    Mat::from_fn(n, n, |i, k| y[(i + k * n, 0)])
}

#[test]
fn jordan_block_near_the_unit_circle() {
    // The eigenvectors of a defective A - K C do not span its unstable subspace: this
    // failed with "the basis U1 of the stable deflating subspace is singular" before the
    // ordered Schur route.
    for delta in [1e-6, 1e-4, 1e-2] {
        let (a, c, k, r) = jordan_ce_case(delta);
        let (q, s) = ce_noise(&k, &r);
        let j = &a - &k * &c;
        assert_eq!(j[(2, 0)], 0.0);
        let sol = dare(a.as_ref(), c.as_ref(), q.as_ref(), r.as_ref(), Some(s.as_ref())).unwrap();
        check(&sol, &a, &c, &q, &r, Some(&s));
        assert!(sol.residual < 1e-14, "delta = {delta}: residual {:e}", sol.residual);
        // The closed loop mirrors the Jordan block inside the circle: eigenvalues 1 / (1 + delta)
        // (a triple eigenvalue, computed to well within a tenth of the margin delta).
        for z in &sol.closed_loop_eigenvalues {
            assert!((z.norm() - 1.0 / (1.0 + delta)).abs() < (0.1 * delta).min(1e-5), "delta = {delta}: {z:?}");
        }
        // The stabilizing solution is unique, and with Qbar = 0 and every mode of J unstable it
        // is invertible with P^{-1} = Y solving J' Y J - Y = C' R^{-1} C (ordered.rs): an
        // independent computation of the same P.
        let g = c.transpose() * &c * (1.0 / r[(0, 0)]);
        let y = kronecker_stein(&j, &g);
        let p_ref = crate::linalg::solve_left(y.as_ref(), Mat::<f64>::identity(3, 3).as_ref());
        let diff = (&p_ref - &sol.p).norm_l2() / sol.p.norm_l2();
        assert!(diff < 1e-8, "delta = {delta}: P differs from the Stein reference by {diff:e}");
        // And the pencil route (ordered QZ of the 2n x 2n pencil) agrees.
        let pencil = pencil_solution(&a, &c, &q, &r, &s);
        let diff = (&pencil - &sol.p).norm_l2() / sol.p.norm_l2();
        assert!(diff < 1e-8, "delta = {delta}: P differs from the pencil route by {diff:e}");
    }
}

#[test]
fn ce_rule_at_the_unit_circle_is_one_sided() {
    // Qbar = 0 and A - K C = diag(mu, 1.5): a mode with mu < 1 is kept by the filter however
    // close to the circle; mu in [1, 1 + 1e-8] is the typed error.
    let c = mat(&[&[1.0, 1.0]]);
    let r = scalar(1.0);
    let k = mat(&[&[0.3], &[0.2]]);
    for (mu, solvable) in [(1.0 - 1e-9, true), (1.0 - 1e-12, true), (1.0, false), (1.0 + 5e-9, false)] {
        let a = mat(&[&[mu, 0.0], &[0.0, 1.5]]) + &k * &c;
        let (q, s) = ce_noise(&k, &r);
        let got = dare(a.as_ref(), c.as_ref(), q.as_ref(), r.as_ref(), Some(s.as_ref()));
        match (got, solvable) {
            (Ok(sol), true) => {
                check(&sol, &a, &c, &q, &r, Some(&s));
                let mut moduli: Vec<f64> = sol.closed_loop_eigenvalues.iter().map(|z| z.norm()).collect();
                moduli.sort_by(f64::total_cmp);
                assert!((moduli[0] - 1.0 / 1.5).abs() < 1e-9 && (moduli[1] - mu).abs() < 1e-9, "{moduli:?}");
            }
            (Err(Error::NoStabilizingSolution { modulus, .. }), false) => {
                assert!((modulus - mu).abs() < 1e-9, "mu = {mu}: reported {modulus}")
            }
            (other, _) => panic!("mu = {mu}: unexpected {other:?}"),
        }
    }
}
