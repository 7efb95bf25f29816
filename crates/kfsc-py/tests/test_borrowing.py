"""The cheap conversions of issue 16: borrowed trajectories, copied small matrices, pandas
objects, fresh result arrays, and the Rust timing entry point of benches/peers."""

from __future__ import annotations

import numpy as np
import pytest

import kfsc
from conftest import PAPER


def paper_dare_inputs() -> tuple[np.ndarray, ...]:
    a, c, k, r = (np.array(PAPER[x]) for x in "ACKR")
    return a, c, k @ r @ k.T + 0.1 * np.eye(3), r, k @ r


def test_dare_reads_every_memory_order_alike() -> None:
    a, c, q, r, s = paper_dare_inputs()
    ref = kfsc.dare(a, c, q, r, s)
    big = np.zeros((6, 6))
    big[::2, ::2] = a
    for a2 in [np.asfortranarray(a), big[::2, ::2], a.T.copy().T, a.tolist()]:
        got = kfsc.dare(a2, c, q, r, s)
        assert np.array_equal(got.P, ref.P) and np.array_equal(got.gain, ref.gain)
    # S as a (3, 1) array in either order; None is zero.
    assert np.array_equal(kfsc.dare(a, c, q, r, np.asfortranarray(s)).P, ref.P)
    assert np.array_equal(kfsc.dare(a, c, q, r, None).P, kfsc.dare(a, c, q, r, np.zeros((3, 1))).P)


def test_borrowed_trajectories_are_left_as_they_were(paper: kfsc.InnovationsModel) -> None:
    y = paper.simulate(3000, seed=4)
    keep = y.copy()
    model = kfsc.identify(y, order=3)
    pred = kfsc.ce_filter(model).predict(y)
    assert np.array_equal(y, keep) and y.flags.writeable
    # The prediction is a new array of its own.
    assert pred.flags.c_contiguous and pred.flags.owndata or pred.base is not y
    pred[:] = 0.0
    assert np.array_equal(y, keep)


def test_two_output_trajectories_in_either_order_give_identical_models() -> None:
    noise = kfsc.NoiseModel(
        A=[[0.9, 0.3, 0.0], [-0.3, 0.9, 0.0], [0.0, 0.0, 0.6]],
        C=[[1.0, 0.0, 1.0], [0.0, 1.0, 0.5]],
        Q=[[0.2, 0.0, 0.0], [0.0, 0.2, 0.0], [0.0, 0.0, 0.5]],
        R=[[0.5, 0.1], [0.1, 0.8]],
    )
    y = noise.simulate(4000, seed=2)
    ref = kfsc.identify(y, order=3)
    for v in [np.asfortranarray(y), np.hstack([y, y])[:, :2], y[::-1][::-1]]:
        got = kfsc.identify(v, order=3)
        assert np.array_equal(got.A, ref.A) and np.array_equal(got.singular_values, ref.singular_values)


def test_result_arrays_are_fresh_c_order_copies(paper_id: kfsc.IdentifiedModel) -> None:
    a1 = paper_id.A
    assert a1.flags.c_contiguous and a1.flags.writeable and a1.dtype == np.float64
    a1[0, 0] = 123.0
    assert paper_id.A[0, 0] != 123.0
    obs = paper_id.observability
    assert obs.shape == (paper_id.future, 3) and obs.flags.c_contiguous
    y = paper_id.model.simulate(10, seed=1)
    assert y.shape == (10, 1) and y.flags.c_contiguous


def test_a_list_of_numpy_scalars_is_one_trajectory(paper: kfsc.InnovationsModel) -> None:
    y = paper.simulate(600, seed=5)[:, 0]
    as_scalars = [np.float64(v) for v in y]
    assert np.array_equal(kfsc.identify(as_scalars, order=3).A, kfsc.identify(y, order=3).A)


def test_pandas_objects_are_accepted_wherever_arrays_are(paper: kfsc.InnovationsModel) -> None:
    pd = pytest.importorskip("pandas")
    y = paper.simulate(2000, seed=6)
    ref = kfsc.identify(y, order=3)
    frame, series = pd.DataFrame(y, columns=["y"]), pd.Series(y[:, 0], name="y")
    for data in [frame, series]:
        assert np.array_equal(kfsc.identify(data, order=3).A, ref.A)
    y2 = paper.simulate(1500, seed=7)
    both = kfsc.identify([y, y2], order=3)
    assert np.array_equal(kfsc.identify([series, pd.DataFrame(y2)], order=3).A, both.A)
    ce = kfsc.ce_filter(ref)
    assert np.array_equal(ce.predict(frame), ce.predict(y))
    model = kfsc.InnovationsModel(*(pd.DataFrame(PAPER[x]) for x in "ACKR"))
    assert np.array_equal(model.A, np.array(PAPER["A"]))
    with pytest.raises(ValueError, match="`y` must be an array of real numbers"):
        kfsc.identify(pd.DataFrame({"y": y[:, 0], "label": ["a"] * len(y)}), order=3)


def test_core_time_times_each_routine_on_the_call_arguments(paper: kfsc.InnovationsModel) -> None:
    y = paper.simulate(2000, seed=8)
    ident = kfsc.identify(y, 3, past=5, future=5, noise="algorithm1", refine="none")
    ce = kfsc.ce_filter(ident)
    cases = {
        "dare": paper_dare_inputs(),
        "evaluate": (paper, ce),
        "identify": (y, 3, 5, 5),
        "ce_filter": (ident,),
        "robust_filter": (ident,),
        "predict": (ce, y),
        "simulate": (paper, 100, 1),
    }
    for routine, args in cases.items():
        t = kfsc._kfsc._core_time(routine, args, 3)
        assert 0.0 < t < 10.0, routine
    with pytest.raises(ValueError, match="unknown routine"):
        kfsc._kfsc._core_time("nothing", (), 1)
    # The arguments are checked as the public function checks them.
    with pytest.raises(ValueError, match="`A` must be a 2-D array"):
        kfsc._kfsc._core_time("dare", (0.5, [[1.0]], [[1.0]], [[1.0]]), 1)


def test_to_control_gives_the_state_space_of_each_model(paper: kfsc.InnovationsModel, paper_id: kfsc.IdentifiedModel) -> None:
    control = pytest.importorskip("control")
    sys = paper.to_control()
    assert isinstance(sys, control.StateSpace) and sys.isdtime(strict=True)
    assert np.array_equal(sys.A, paper.A) and np.array_equal(sys.B, paper.K)
    assert np.array_equal(sys.C, paper.C) and np.array_equal(sys.D, np.eye(1))
    # The impulse response of e -> y is the Markov parameters C A^i K after D = I.
    _, h = control.impulse_response(sys, T=np.arange(4))
    expected = [1.0] + [(paper.C @ np.linalg.matrix_power(paper.A, i) @ paper.K).item() for i in range(3)]
    assert np.allclose(np.ravel(h), expected, rtol=1e-12)
    ident = paper_id.to_control()
    assert np.array_equal(ident.A, paper_id.A) and np.array_equal(ident.B, paper_id.K)
    noise = kfsc.NoiseModel([[0.5, 0.1], [0.0, 0.3]], [[1.0, 0.0]], np.eye(2), [[2.0]])
    ns = noise.to_control()
    assert ns.B.shape == (2, 3) and np.array_equal(ns.B, np.hstack([np.eye(2), np.zeros((2, 1))]))
    assert np.array_equal(ns.D, [[0.0, 0.0, 1.0]])


def test_to_control_without_python_control_names_the_package(paper: kfsc.InnovationsModel, monkeypatch: pytest.MonkeyPatch) -> None:
    import sys

    monkeypatch.setitem(sys.modules, "control", None)  # makes `import control` fail
    with pytest.raises(ImportError, match="pip install control"):
        paper.to_control()
