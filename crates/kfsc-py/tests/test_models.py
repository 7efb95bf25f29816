"""InnovationsModel and NoiseModel: construction, properties, simulation, pickling."""

from __future__ import annotations

import copy
import pickle

import numpy as np
import pytest

import kfsc
from conftest import PAPER


def test_innovations_model_properties(paper: kfsc.InnovationsModel) -> None:
    assert (paper.n, paper.m) == (3, 1)
    for name in "ACKR":
        assert np.array_equal(getattr(paper, name), np.asarray(PAPER[name]))
        assert getattr(paper, name).dtype == np.float64
    assert paper.rho_a == pytest.approx(0.9, abs=1e-6)
    a, k, c = paper.A, paper.K, paper.C
    assert paper.rho_closed_loop == pytest.approx(max(abs(np.linalg.eigvals(a - k @ c))), rel=1e-12)
    assert paper.to_innovations() is paper
    assert repr(paper).startswith("InnovationsModel(n=3, m=1, rho_a=0.9")


def test_models_are_immutable(paper: kfsc.InnovationsModel) -> None:
    with pytest.raises(AttributeError):
        paper.A = np.eye(3)  # type: ignore[misc]
    paper.A[0, 0] = 100.0  # a copy
    assert paper.A[0, 0] == 0.8


def test_simulation_is_seeded(paper: kfsc.InnovationsModel) -> None:
    y = paper.simulate(1000, seed=11)
    assert y.shape == (1000, 1) and y.dtype == np.float64
    assert np.array_equal(y, paper.simulate(1000, seed=11))
    assert not np.array_equal(y, paper.simulate(1000, seed=12))
    assert np.array_equal(paper.simulate(1000), paper.simulate(1000, seed=0))
    assert paper.simulate(0).shape == (0, 1)
    assert paper.simulate(10, seed=2**64 - 1).shape == (10, 1)
    with pytest.raises(ValueError, match="`seed`"):
        paper.simulate(10, seed=-1)
    with pytest.raises(ValueError, match="`samples`"):
        paper.simulate(-5)


def test_unstable_models_simulate_on_request() -> None:
    m = kfsc.InnovationsModel([[1.01]], [[1.0]], [[1.0]], [[1.0]])
    assert m.rho_a > 1.0
    # Issue 11: an unstable system is simulated only when asked for.
    with pytest.raises(ValueError, match="allow_unstable"):
        m.simulate(100, seed=1)
    assert np.all(np.isfinite(m.simulate(100, seed=1, allow_unstable=True)))


def test_noise_model(paper: kfsc.InnovationsModel) -> None:
    a, c = np.diag([0.9, 0.5]), np.array([[1.0, 1.0]])
    q, r, s = np.diag([0.5, 0.2]), np.array([[1.0]]), np.array([[0.1], [0.0]])
    nm = kfsc.NoiseModel(a, c, q, r, s)
    assert (nm.n, nm.m) == (2, 1)
    for name, want in [("A", a), ("C", c), ("Q", q), ("R", r), ("S", s)]:
        assert np.array_equal(getattr(nm, name), want)
    assert np.array_equal(kfsc.NoiseModel(a, c, q, r).S, np.zeros((2, 1)))
    inn = nm.to_innovations()
    sol = kfsc.dare(a, c, q, r, s)
    assert np.array_equal(inn.K, sol.gain) and np.array_equal(inn.R, sol.innovation_covariance)
    assert nm.rho_a == pytest.approx(0.9)
    assert nm.rho_closed_loop == pytest.approx(inn.rho_closed_loop, rel=1e-14)
    y = nm.simulate(200_000, seed=4)
    assert y.shape == (200_000, 1)
    assert np.array_equal(y[:10], nm.simulate(10, seed=4))
    # Same output statistics as the innovations form: the stationary output variance.
    gamma = np.linalg.solve(np.eye(4) - np.kron(inn.A, inn.A), (inn.K @ inn.R @ inn.K.T).ravel()).reshape(2, 2)
    var = (inn.C @ gamma @ inn.C.T + inn.R)[0, 0]
    assert np.var(y) == pytest.approx(var, rel=0.03)
    assert repr(nm) == "NoiseModel(n=2, m=1)"


def test_noise_model_validation() -> None:
    with pytest.raises(ValueError, match=r"\[\[Q, S\], \[S', R\]\]"):
        kfsc.NoiseModel([[0.5]], [[1.0]], [[1.0]], [[1.0]], [[2.0]])
    with pytest.raises(ValueError, match="`Q` must be symmetric"):
        kfsc.NoiseModel(np.eye(2), [[1.0, 0.0]], [[1.0, 0.5], [0.0, 1.0]], [[1.0]])
    with pytest.raises(ValueError, match="`R` must be positive definite"):
        kfsc.InnovationsModel([[0.5]], [[1.0]], [[0.1]], [[-1.0]])


def test_noise_model_without_stabilizing_solution() -> None:
    nm = kfsc.NoiseModel(np.diag([1.2, 0.5]), [[0.0, 1.0]], np.eye(2), [[1.0]])
    with pytest.raises(kfsc.RiccatiError):
        nm.to_innovations()
    with pytest.raises(kfsc.RiccatiError):
        _ = nm.rho_closed_loop


@pytest.mark.parametrize("protocol", range(2, pickle.HIGHEST_PROTOCOL + 1))
def test_models_pickle(paper: kfsc.InnovationsModel, paper_id: kfsc.IdentifiedModel, protocol: int) -> None:
    back = pickle.loads(pickle.dumps(paper, protocol=protocol))
    assert isinstance(back, kfsc.InnovationsModel)
    for name in "ACKR":
        assert np.array_equal(getattr(back, name), getattr(paper, name))
    nm = kfsc.NoiseModel([[0.5]], [[1.0]], [[1.0]], [[2.0]], [[0.3]])
    nm2 = pickle.loads(pickle.dumps(nm, protocol=protocol))
    for name in "ACQRS":
        assert np.array_equal(getattr(nm2, name), getattr(nm, name))
    id2 = pickle.loads(pickle.dumps(paper_id, protocol=protocol))
    for name in ["A", "C", "K", "R", "singular_values", "observability"]:
        assert np.array_equal(getattr(id2, name), getattr(paper_id, name))
    for name in ["order", "past", "future", "weighting", "samples", "columns"]:
        assert getattr(id2, name) == getattr(paper_id, name)
    assert id2.order_selection is None
    assert np.array_equal(copy.deepcopy(paper).A, paper.A)
    # A filter designed on the unpickled model is the same filter.
    assert kfsc.evaluate(paper, kfsc.ce_filter(id2)) == kfsc.evaluate(paper, kfsc.ce_filter(paper_id))
