"""ce_filter, robust_filter, Filter.predict and evaluate."""

from __future__ import annotations

import math

import numpy as np
import pytest

import kfsc


def static_predictions(a: np.ndarray, c: np.ndarray, gain: np.ndarray, y: np.ndarray) -> np.ndarray:
    x = np.zeros(a.shape[0])
    out = np.empty_like(y)
    for k in range(y.shape[0]):
        out[k] = c @ x
        x = a @ x + gain @ (y[k] - c @ x)
    return out


def fir_predictions(c: np.ndarray, phi_v: np.ndarray, y: np.ndarray) -> np.ndarray:
    out = np.zeros_like(y)
    for k in range(y.shape[0]):
        x = np.zeros(c.shape[1])
        for t in range(1, min(k, phi_v.shape[0]) + 1):
            x -= phi_v[t - 1] @ y[k - t]
        out[k] = c @ x
    return out


def test_ce_filter(paper_id: kfsc.IdentifiedModel, paper_y: np.ndarray) -> None:
    ce = kfsc.ce_filter(paper_id)
    assert ce.kind == "ce" and ce.used_riccati is False
    assert np.array_equal(ce.gain, paper_id.K)
    assert ce.phi_v is None and ce.phi_w is None
    for attr in ["objective", "response_norm", "c_min", "status", "policy_applied", "regularization_used"]:
        assert getattr(ce, attr) is None, attr
    assert np.array_equal(ce.model.A, paper_id.A)
    y = paper_y[:300]
    assert np.allclose(ce.predict(y), static_predictions(paper_id.A, paper_id.C, ce.gain, y), rtol=1e-12, atol=1e-12)
    assert ce.predict(y[:, 0]).shape == (300, 1)
    assert repr(ce).startswith("Filter(kind='ce', n=3, m=1")
    with pytest.raises(AttributeError):
        ce.kind = "robust"  # type: ignore[misc]


def test_ce_filter_through_riccati() -> None:
    m = kfsc.InnovationsModel([[0.8, 1.0, 0.0], [0.0, 0.9, 1.0], [0.0, 0.0, 0.9]], [[1.0, 0.0, 0.0]],
                              [[0.2], [0.0], [0.5]], [[10.6414]])
    assert m.rho_closed_loop > 1.0
    ce = kfsc.ce_filter(m)
    assert ce.used_riccati is True and ce.rho_closed_loop < 1.0
    k, r = m.K, m.R
    assert np.allclose(ce.gain, kfsc.dare(m.A, m.C, k @ r @ k.T, r, k @ r).gain, rtol=1e-12)


def test_ce_filter_on_the_unit_circle_is_a_riccati_error() -> None:
    # A - K C = 1: an eigenvalue on the unit circle (Lemma 5); no silent fallback.
    m = kfsc.InnovationsModel([[1.5]], [[1.0]], [[0.5]], [[1.0]])
    with pytest.raises(kfsc.RiccatiError, match="unit circle"):
        kfsc.ce_filter(m)
    with pytest.raises(TypeError, match="`model` must be an InnovationsModel or an IdentifiedModel"):
        kfsc.ce_filter("model")  # type: ignore[arg-type]


def test_robust_filter(paper_id: kfsc.IdentifiedModel, paper_y: np.ndarray) -> None:
    f = kfsc.robust_filter(paper_id, regularization=10.0, horizon=20)
    assert f.kind == "robust" and f.gain is None and f.used_riccati is None and f.rho_closed_loop is None
    assert f.policy_applied == "none" and f.status in ("solved", "almost_solved")
    assert f.regularization_used == 10.0 and f.response_norm <= 10.0 * (1 + 1e-7)
    assert 0 < f.c_min <= 10.0 and f.objective >= 0
    phi_v, phi_w = f.phi_v, f.phi_w
    assert phi_v.shape == (20, 3, 1) and phi_w.shape == (20, 3, 3)
    a, c = paper_id.A, paper_id.C
    # The responses meet the equalities of problem (7).
    assert np.array_equal(phi_w[0], np.eye(3))
    for t in range(19):
        assert np.allclose(phi_w[t + 1], phi_w[t] @ a + phi_v[t] @ c, atol=1e-10)
    assert np.max(np.abs(phi_w[-1] @ a + phi_v[-1] @ c)) < 1e-7
    y = paper_y[:200]
    assert np.allclose(f.predict(y), fir_predictions(c, phi_v, y), rtol=1e-10, atol=1e-10)
    assert "kind='robust'" in repr(f) and "horizon=20" in repr(f)
    # On an InnovationsModel too.
    g = kfsc.robust_filter(paper_id.model, regularization=10.0, horizon=20)
    assert g.objective == pytest.approx(f.objective, abs=1e-8)


def test_robust_policies(paper_id: kfsc.IdentifiedModel) -> None:
    c_min = kfsc.robust_filter(paper_id).c_min
    low = 0.5 * c_min
    relaxed = kfsc.robust_filter(paper_id, regularization=low, relax_factor=3.0)
    assert relaxed.policy_applied == "relax"
    assert relaxed.regularization_used == pytest.approx(3.0 * c_min, rel=1e-12)
    with pytest.raises(kfsc.SolverError, match="infeasible") as info:
        kfsc.robust_filter(paper_id, regularization=low, on_infeasible="error")
    assert isinstance(info.value, RuntimeError)
    ce = kfsc.robust_filter(paper_id, regularization=low, on_infeasible="ce")
    # kind says what was designed (issue 11): the fallback is the CE filter.
    assert ce.kind == "ce" and ce.policy_applied == "ce" and ce.phi_v is None and ce.status is None and ce.solver is None
    assert np.array_equal(ce.gain, kfsc.ce_filter(paper_id).gain) and ce.used_riccati is False
    assert "policy_applied='ce'" in repr(ce)


def test_robust_errors(paper_id: kfsc.IdentifiedModel) -> None:
    with pytest.raises(kfsc.SolverError, match="horizon 2 too short"):
        kfsc.robust_filter(paper_id, horizon=2)
    for kwargs, match in [
        ({"regularization": -1.0}, "regularization"),
        ({"regularization": math.nan}, "regularization"),
        ({"horizon": 0}, "`horizon` must be a whole number >= 1"),
        ({"relax_factor": 0.5}, "relax_factor"),
        ({"on_infeasible": "ignore"}, "on_infeasible"),
    ]:
        with pytest.raises(ValueError, match=match):
            kfsc.robust_filter(paper_id, **kwargs)


def test_evaluate(paper: kfsc.InnovationsModel, paper_id: kfsc.IdentifiedModel) -> None:
    # The true model's own filter has J = 0 in the true basis.
    j = kfsc.evaluate(paper, kfsc.ce_filter(paper), basis="true")
    assert set(j) == {"j_state", "j_output", "stable", "basis", "method"}
    assert j["stable"] is True and j["basis"] == "true" and j["method"] == "error_coordinates"
    assert j["j_state"] < 1e-12 and j["j_output"] < 1e-12
    # Without O^_f, the alignment comes from the model's own (A, C): exact here too.
    j = kfsc.evaluate(paper, kfsc.ce_filter(paper))
    assert j["basis"] == "model" and j["j_state"] < 1e-9
    # An identified filter: through O^_f, agreeing with the exact error of a plain model's
    # filter only in the basis-free J_output.
    a = kfsc.evaluate(paper, kfsc.ce_filter(paper_id))
    b = kfsc.evaluate(paper, kfsc.ce_filter(paper_id.model))
    assert a["basis"] == "observability" and b["basis"] == "model"
    assert a["j_output"] == pytest.approx(b["j_output"], rel=1e-12)
    assert 0 < a["j_state"] < 2.0
    with pytest.raises(ValueError, match="basis"):
        kfsc.evaluate(paper, kfsc.ce_filter(paper), basis="identified")  # type: ignore[arg-type]
    with pytest.raises(TypeError, match="`true_model`"):
        kfsc.evaluate(paper_id, kfsc.ce_filter(paper))  # type: ignore[arg-type]


def test_evaluate_unstable_truth_is_infinite() -> None:
    truth = kfsc.InnovationsModel([[1.0]], [[1.0]], [[0.5]], [[1.0]])
    j = kfsc.evaluate(truth, kfsc.ce_filter(truth), basis="true")
    assert j["stable"] is False and j["j_state"] == math.inf and j["j_output"] == math.inf


def test_evaluate_shape_mismatches(paper: kfsc.InnovationsModel, paper_y: np.ndarray) -> None:
    two = kfsc.InnovationsModel(np.eye(2) * 0.5, np.eye(2), np.eye(2) * 0.1, np.eye(2))
    with pytest.raises(ValueError, match="outputs"):
        kfsc.evaluate(two, kfsc.ce_filter(paper))
    low = kfsc.ce_filter(kfsc.identify(paper_y, order=2))
    with pytest.raises(ValueError, match=r"basis.*true order n = 3"):
        kfsc.evaluate(paper, low, basis="true")
    assert kfsc.evaluate(paper, low)["stable"] is True


def test_exact_error_matches_a_long_run(paper: kfsc.InnovationsModel) -> None:
    # J_output^2 is the excess one-step output error over the optimal predictor, whose error
    # variance is R: check it on a long simulated run, for filters of a mistuned model.
    mistuned = kfsc.InnovationsModel(paper.A, paper.C, 0.4 * paper.K, paper.R)
    y = paper.simulate(400_000, seed=99)
    for f in [kfsc.ce_filter(mistuned), kfsc.robust_filter(mistuned)]:
        j = kfsc.evaluate(paper, f, basis="true")["j_output"]
        err = y - f.predict(y)
        excess = np.mean(err[1000:, 0] ** 2) - paper.R[0, 0]
        assert j > 4.0
        # Relative standard error of the mean square over ~4e5 correlated samples: < 1%.
        assert excess == pytest.approx(j**2, rel=0.03)


def test_robust_solvers_agree(paper: kfsc.InnovationsModel) -> None:
    # On the paper model, with the bound active (C just above C_min) and inactive (C = 10):
    # the structured solver (default) and Clarabel give the same objective, and both results
    # meet the bound.
    c_min = kfsc.robust_filter(paper).c_min
    for bound in (1.001 * c_min, 10.0):
        s = kfsc.robust_filter(paper, regularization=bound)
        c = kfsc.robust_filter(paper, regularization=bound, solver="clarabel")
        assert kfsc.robust_filter(paper, regularization=bound, solver="structured").objective == s.objective
        assert c.objective == pytest.approx(s.objective, rel=1e-6, abs=1e-9)
        assert c.response_norm <= bound * (1 + 1e-9) and c.c_min == s.c_min
        assert c.status in ("solved", "almost_solved")
        assert (s.solver, c.solver) == ("structured", "clarabel")
    with pytest.raises(ValueError, match="solver"):
        kfsc.robust_filter(paper, solver="ipm")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="structured"):
        kfsc.robust_filter(paper, horizon=20000, solver="clarabel")


def test_robust_filter_with_outputs_in_units_far_apart() -> None:
    # A 2-output record whose second output is in units 1e10 times smaller: the robust
    # design used to fail its Riccati recursion ("stage Hessian not positive definite");
    # now it designs, and its FIR predictions are those of its responses. (Problem (7) is
    # posed in the user's units, so this is not the filter of the record in equal units.)
    a = np.array([[0.9, 0.3, 0.0, 0.0], [-0.3, 0.9, 0.0, 0.0], [0.0, 0.0, 0.6, 0.0], [0.0, 0.0, 0.0, -0.7]])
    c = np.array([[1.0, 0.0, 1.0, 0.5], [0.0, 1.0, 0.5, 1.0]])
    truth = kfsc.NoiseModel(a, c, np.diag([0.2, 0.2, 0.5, 0.3]), np.array([[0.5, 0.1], [0.1, 0.8]]))
    y = truth.simulate(1000, 501) * np.array([1.0, 1e10])
    robust = kfsc.robust_filter(kfsc.identify(y, 4))
    assert robust.kind == "robust" and robust.status is not None
    assert robust.response_norm <= robust.regularization_used * (1 + 1e-9)
    phi_v = np.asarray(robust.phi_v)
    expected = fir_predictions(np.asarray(robust.model.C), phi_v, y[:200])
    # Per output, relative to that output's size (the second is 1e10 times the first).
    miss = np.abs(robust.predict(y[:200]) - expected).max(axis=0) / np.abs(expected).max(axis=0)
    assert np.all(miss <= 1e-12), miss
