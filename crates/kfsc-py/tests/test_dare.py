"""kfsc.dare against scipy.linalg.solve_discrete_are, and its defining identity.

scipy solves the control-form equation
    X = a' X a - (a' X b + s)(r + b' X b)^{-1}(b' X a + s') + q,
which is the filtering equation (4) with a = A', b = C', s = S."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg

import kfsc


def random_case(rng: np.random.Generator) -> tuple[np.ndarray, ...]:
    n = int(rng.integers(1, 6))
    m = int(rng.integers(1, 4))
    a = rng.standard_normal((n, n))
    a *= rng.uniform(0.3, 1.3) / max(abs(np.linalg.eigvals(a)))
    c = rng.standard_normal((m, n))
    # A joint covariance [[Q, S], [S', R]] = M M' with R definite: cross terms S != 0.
    mm = rng.standard_normal((n + m, n + m))
    joint = mm @ mm.T + 0.1 * np.eye(n + m)
    q, s, r = joint[:n, :n], joint[:n, n:], joint[n:, n:]
    return a, c, q, r, s


def residual(a, c, q, r, s, p):
    g = a @ p @ c.T + s
    return a @ p @ a.T + q - g @ np.linalg.solve(c @ p @ c.T + r, g.T) - p


@pytest.mark.parametrize("case", range(20))
def test_dare_matches_scipy_with_cross_terms(case: int) -> None:
    rng = np.random.default_rng(1000 + case)
    a, c, q, r, s = random_case(rng)
    sol = kfsc.dare(a, c, q, r, s)
    x = scipy.linalg.solve_discrete_are(a.T, c.T, q, r, s=s)
    assert np.linalg.norm(sol.P - x) <= 1e-8 * np.linalg.norm(x)
    gain = (a @ x @ c.T + s) @ np.linalg.inv(c @ x @ c.T + r)
    assert np.linalg.norm(sol.gain - gain) <= 1e-8 * np.linalg.norm(gain)
    assert np.allclose(sol.innovation_covariance, c @ x @ c.T + r, rtol=1e-8, atol=0)
    # The defining identity and the stabilizing property.
    assert np.linalg.norm(residual(a, c, q, r, s, sol.P)) <= 1e-9 * max(1.0, np.linalg.norm(sol.P))
    assert sol.residual <= 1e-9
    eig = sol.closed_loop_eigenvalues
    assert eig.dtype == np.complex128 and eig.shape == (a.shape[0],)
    assert np.allclose(np.sort_complex(eig), np.sort_complex(np.linalg.eigvals(a - sol.gain @ c)), atol=1e-9)
    assert max(abs(eig)) < 1.0


def test_s_defaults_to_zero() -> None:
    rng = np.random.default_rng(5)
    a, c, q, r, _ = random_case(rng)
    assert np.array_equal(kfsc.dare(a, c, q, r).P, kfsc.dare(a, c, q, r, np.zeros((a.shape[0], c.shape[0]))).P)


def test_singular_ce_case_is_solved(paper: kfsc.InnovationsModel) -> None:
    # Q = K R K', S = K R: Q - S R^-1 S' = 0; with A - K C stable, P = 0 and L = K.
    k, r = paper.K, paper.R
    sol = kfsc.dare(paper.A, paper.C, k @ r @ k.T, r, k @ r)
    assert np.linalg.norm(sol.P) < 1e-9
    assert np.allclose(sol.gain, k, rtol=1e-9, atol=1e-12)


def test_no_stabilizing_solution_is_a_riccati_error() -> None:
    # A - S R^-1 C = 1 (on the unit circle) with Q - S R^-1 S' = 0: Lemma 5.
    with pytest.raises(kfsc.RiccatiError, match="unit circle"):
        kfsc.dare([[1.5]], [[1.0]], [[0.25]], [[1.0]], [[0.5]])


def test_undetectable_pair_is_a_riccati_error() -> None:
    a = np.diag([1.2, 0.5])
    with pytest.raises(kfsc.RiccatiError, match="detectable"):
        kfsc.dare(a, [[0.0, 1.0]], np.eye(2), [[1.0]])
