"""kfsc.identify: settings, automatic order, and its errors."""

from __future__ import annotations

import pickle

import numpy as np
import pytest

import kfsc
from conftest import markov


def test_identified_model(paper: kfsc.InnovationsModel, paper_y: np.ndarray, paper_id: kfsc.IdentifiedModel) -> None:
    m = paper_id
    assert (m.order, m.past, m.future, m.weighting) == (3, 5, 5, "moesp")
    assert (m.samples, m.columns) == (3000, 3000 - 5 - 5 + 1)
    assert m.A.shape == (3, 3) and m.C.shape == (1, 3) and m.K.shape == (3, 1) and m.R.shape == (1, 1)
    assert m.singular_values.shape == (5,) and np.all(np.diff(m.singular_values) <= 0)
    assert m.observability.shape == (5, 3)
    assert np.array_equal(m.observability[:1], m.C)
    assert isinstance(m.model, kfsc.InnovationsModel) and np.array_equal(m.model.A, m.A)
    assert m.order_selection is None
    # Close to the truth in basis-free terms (3000 samples).
    t = markov(paper.A, paper.C, paper.K)
    assert np.max(np.abs(markov(m.A, m.C, m.K) - t)) < 0.3 * np.max(np.abs(t))
    assert repr(m) == "IdentifiedModel(order=3, m=1, past=5, future=5, weighting='moesp', samples=3000, columns=2991)"
    assert np.array_equal(kfsc.identify(paper_y, 3, 5, 5, "moesp").A, m.A)


def test_settings(paper_y: np.ndarray) -> None:
    m = kfsc.identify(paper_y, order=2, past=8, future=6, weighting="identity")
    assert (m.order, m.past, m.future, m.weighting) == (2, 8, 6, "identity")
    assert m.observability.shape == (6, 2) and m.singular_values.shape == (6,)
    assert kfsc.identify(paper_y, order=np.int64(2), past=8, future=6, weighting="identity").order == 2
    assert kfsc.identify(paper_y, order="2").order == 2


def test_auto_order(paper: kfsc.InnovationsModel) -> None:
    y = paper.simulate(20_000, seed=5)
    m = kfsc.identify(y, order="auto", past=10, future=10)
    sel = m.order_selection
    assert sel is not None and sel.order == 3 == m.order
    assert sel.criterion.shape == (9,) and int(np.argmin(sel.criterion)) + 1 == 3
    assert np.all(np.diff(sel.canonical_correlations) <= 0)
    assert repr(sel) == "OrderSelection(order=3)"
    back = pickle.loads(pickle.dumps(m)).order_selection
    assert back is not None and np.array_equal(back.criterion, sel.criterion) and back.order == 3


@pytest.mark.parametrize(
    "kwargs, error, match",
    [
        ({"order": 0}, ValueError, "`order` must be a whole number >= 1"),
        ({"order": -2}, ValueError, "`order`"),
        ({"order": True}, ValueError, "not a bool"),
        ({"order": "three"}, ValueError, "invalid `order`"),
        ({"order": 2.5}, TypeError, "`order`"),
        ({"order": 6}, ValueError, "order n = 6 is invalid"),
        ({"order": 5}, ValueError, r"\(future - 1\) \* m"),
        ({"order": 3, "past": 0}, ValueError, "`past` must be a whole number >= 1"),
        ({"order": 3, "future": -1}, ValueError, "`future`"),
        ({"order": 3, "weighting": "pca"}, ValueError, "invalid `weighting`"),
    ],
)
def test_invalid_options(paper_y: np.ndarray, kwargs: dict, error: type, match: str) -> None:
    with pytest.raises(error, match=match):
        kfsc.identify(paper_y, **kwargs)


def test_data_errors() -> None:
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match="too few samples"):
        kfsc.identify(rng.standard_normal((12, 1)), order=3)
    with pytest.raises(ValueError, match="singular"):
        kfsc.identify(np.zeros((100, 1)), order=3)
    with pytest.raises(ValueError, match="`y`"):
        kfsc.identify(np.zeros((100, 0)), order=1)
    with pytest.raises(ValueError, match="too few samples"):
        kfsc.identify(np.zeros((0, 1)), order=1)


def test_auto_refines_from_100_output_values_per_parameter(paper: kfsc.InnovationsModel) -> None:
    # The paper's system: d = 2 n m = 6, so the default refine="auto" refines from N = T - past
    # = 600 counted residuals (T = 605) and keeps the subspace estimate below; either way the
    # model is the explicit choice's, and the decision is recorded (and pickled). Past the
    # threshold the order test is made: its order is order="auto"'s on the same data.
    assert kfsc.AUTO_SAMPLES_PER_PARAMETER == 100.0
    for t, refined in [(604, False), (605, True)]:
        y = paper.simulate(t, seed=31)
        auto = kfsc.identify(y, 3)
        supported = np.asarray(kfsc.identify(y, "auto", refine="none").A).shape[0] if refined else None
        assert supported is None or supported >= 2
        assert auto.auto_refine == {"samples_per_parameter": (t - 5) / 6, "supported_order": supported, "refined": refined}
        explicit = kfsc.identify(y, 3, refine="pem" if refined else "none")
        assert explicit.auto_refine is None
        assert np.array_equal(auto.A, explicit.A) and np.array_equal(auto.K, explicit.K)
        assert (auto.refinement is not None) == refined and auto.refinement == explicit.refinement
        assert pickle.loads(pickle.dumps(auto)).auto_refine == auto.auto_refine
    assert kfsc.identify(paper.simulate(700, seed=2), 3, refine="auto").auto_refine["refined"] is True
    with pytest.raises(ValueError, match="auto"):
        kfsc.identify(paper.simulate(700, seed=2), 3, refine="lm")


def test_auto_does_not_refine_an_order_the_record_does_not_support() -> None:
    # A random 8-state, 2-output system with fast, spread poles (docs/accuracy.md, "Outside the
    # benchmark"), 200 counted output values per parameter at n = 8: the canonical
    # correlations support far fewer states, so refine="auto" keeps the subspace estimate at
    # n = 8, and refines at the order they support; with gaps too.
    rng = np.random.default_rng(4)
    a = rng.standard_normal((8, 8))
    a *= 0.9 / max(abs(np.linalg.eigvals(a)))
    c = rng.standard_normal((2, 8))
    g = rng.standard_normal((8, 8))
    truth = kfsc.NoiseModel(a, c, 0.2 * g @ g.T / 8 + 0.05 * np.eye(8), np.eye(2)).to_innovations()
    y = truth.simulate(200 * 2 * 8 + 5, seed=4)
    supported = np.asarray(kfsc.identify(y, "auto", refine="none").A).shape[0]
    assert supported + 1 < 8
    high = kfsc.identify(y, 8)
    expected = {"samples_per_parameter": (y.shape[0] - 5) * 2 / 32, "supported_order": supported, "refined": False}
    assert high.auto_refine == expected
    assert high.refinement is None and np.array_equal(high.A, kfsc.identify(y, 8, refine="none").A)
    assert pickle.loads(pickle.dumps(high)).auto_refine == high.auto_refine
    low = kfsc.identify(y, supported + 1)
    assert low.auto_refine["refined"] is True and low.auto_refine["supported_order"] == supported
    assert np.array_equal(low.A, kfsc.identify(y, supported + 1, refine="pem").A)
    assert kfsc.identify(y, "auto").auto_refine["supported_order"] == supported
    gappy = y.copy()
    gappy[1000, 0] = np.nan
    assert kfsc.identify(gappy, 8).auto_refine["refined"] is False


def test_refinement_reports_its_consistency_check(paper: kfsc.InnovationsModel, paper_id: kfsc.IdentifiedModel) -> None:
    r = paper_id.refinement
    assert r is not None and r["accepted"] is True
    # N counts the samples after the refinement's burn-in (`past` = 5).
    assert r["gain"] == pytest.approx((3000 - 5) * (r["cost_before"] - r["cost_after"]), rel=1e-12)
    assert 0.0 < r["shift"] <= 2.0 * r["gain"]
    assert pickle.loads(pickle.dumps(paper_id)).refinement == r
    # A trial where the refinement moves a near-cancelled pole-zero pair (docs/accuracy.md): the
    # start model prices the move far above its in-sample gain, and the start is kept.
    y = paper.simulate(500, seed=736_870_936)
    kept, start = kfsc.identify(y, 3, refine="pem"), kfsc.identify(y, 3, refine="none")
    assert kept.refinement["accepted"] is False and kept.refinement["shift"] > 2.0 * kept.refinement["gain"]
    assert np.array_equal(kept.A, start.A) and np.array_equal(kept.K, start.K) and np.array_equal(kept.R, start.R)
    # No check with measured inputs: its keys are there, as None.
    u = np.random.default_rng(3).standard_normal((500, 1))
    with_u = kfsc.identify(paper.simulate(500, seed=1), 3, u=u).refinement
    assert with_u is not None and (with_u["gain"], with_u["shift"], with_u["accepted"]) == (None, None, None)


def test_outputs_in_units_far_apart_are_balanced() -> None:
    # Two outputs, 1e-3 apart in their units: identified on the outputs balanced by powers of
    # two (recorded, pickled), the model in the units given, and the same model (to the last
    # bit) as from the data the user rescaled by those factors, balancing off.
    truth = kfsc.InnovationsModel(
        np.array([[0.7, 0.2, 0.0], [0.0, -0.5, 0.3], [0.0, 0.0, 0.3]]),
        np.array([[1.0, 0.0, 1.0], [0.0, 1.0, 0.5]]),
        np.array([[0.4, 0.1], [0.0, 0.3], [0.2, 0.0]]),
        np.array([[1.0, 0.2], [0.2, 0.5]]),
    )
    y = truth.simulate(2000, seed=4) * np.array([1.0, 1e-3])
    m = kfsc.identify(y, 3, refine="pem")
    assert m.output_scales == [1.0, 1024.0]
    plain = kfsc.identify(y * np.array(m.output_scales), 3, refine="pem", balance_outputs=False)
    assert plain.output_scales is None
    e = np.array(m.output_scales)
    assert np.array_equal(m.A, plain.A)
    assert np.array_equal(m.C, plain.C / e[:, None]) and np.array_equal(m.K, plain.K * e[None, :])
    assert np.array_equal(m.R, plain.R / np.outer(e, e))
    assert pickle.loads(pickle.dumps(m)).output_scales == m.output_scales
    # One output, or outputs of comparable size: used as given.
    assert kfsc.identify(truth.simulate(500, seed=1), 3).output_scales is None
    # With measured inputs too: also D and the removed output means.
    u = np.random.default_rng(0).standard_normal((1500, 2))
    with_inputs = kfsc.InnovationsModel(truth.A, truth.C, truth.K, truth.R, B=[[1.0, 0.0], [0.5, 1.0], [-1.0, 0.3]])
    y_u = with_inputs.simulate(1500, seed=2, u=u) * np.array([1e3, 1.0]) + np.array([4.0, 0.0])
    mu = kfsc.identify(y_u, 3, u=u, detrend="mean", refine="none")
    assert mu.output_scales == [1.0, 1024.0]
    e = np.array(mu.output_scales)
    given = kfsc.identify(y_u * e, 3, u=u, detrend="mean", refine="none", balance_outputs=False)
    assert np.array_equal(mu.C, given.C / e[:, None]) and np.array_equal(mu.D, given.D / e[:, None])
    assert np.array_equal(mu.B, given.B) and np.array_equal(mu.y_mean, given.y_mean / e)
