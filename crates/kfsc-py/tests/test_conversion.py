"""Array arguments: memory order, strides and dtypes, and the errors that name them."""

from __future__ import annotations

import numpy as np
import pytest

import kfsc
from conftest import PAPER


def test_fortran_and_sliced_inputs_give_identical_results(paper: kfsc.InnovationsModel) -> None:
    y = paper.simulate(2000, seed=3)
    ref = kfsc.identify(y, order=3)
    wide = np.zeros((2 * y.shape[0], 3))
    wide[::2, 1] = y[:, 0]
    variants = {
        "fortran": np.asfortranarray(y),
        "strided rows": wide[::2, 1:2],
        "transposed view": np.ascontiguousarray(y.T).T,
        "reversed twice": y[::-1][::-1],
        "1-D": y[:, 0],
        "1-D strided": wide[::2, 1],
        "big-endian": y.astype(">f8"),
    }
    for name, v in variants.items():
        got = kfsc.identify(v, order=3)
        for attr in ["A", "C", "K", "R", "singular_values", "observability"]:
            assert np.array_equal(getattr(got, attr), getattr(ref, attr)), (name, attr)
    ce = kfsc.ce_filter(ref)
    pred = ce.predict(y)
    for name, v in variants.items():
        assert np.array_equal(ce.predict(v), pred), name


def test_fortran_and_sliced_matrices_build_the_same_model() -> None:
    a = np.array(PAPER["A"])
    big = np.zeros((6, 6))
    big[::2, ::2] = a
    ref = kfsc.InnovationsModel(a, PAPER["C"], PAPER["K"], PAPER["R"])
    for a2 in [np.asfortranarray(a), big[::2, ::2], a.T.copy().T]:
        m = kfsc.InnovationsModel(a2, PAPER["C"], PAPER["K"], PAPER["R"])
        assert np.array_equal(m.A, ref.A)
        assert np.array_equal(m.simulate(50, seed=1), ref.simulate(50, seed=1))


def test_integer_bool_and_float32_arrays_are_converted() -> None:
    m = kfsc.InnovationsModel(np.array([[0, 1], [0, 0]], dtype=np.int32), np.array([[1, 0]], dtype=np.uint8),
                              np.array([[True], [False]]), np.array([[2]], dtype=np.int64))
    assert m.A.dtype == np.float64 and np.array_equal(m.A, [[0.0, 1.0], [0.0, 0.0]])
    assert np.array_equal(m.K, [[1.0], [0.0]])
    y = np.random.default_rng(0).integers(-5, 5, size=(500, 1))
    assert np.array_equal(kfsc.identify(y, order=1).A, kfsc.identify(y.astype(float), order=1).A)
    y32 = np.random.default_rng(1).standard_normal((500, 1)).astype(np.float32)
    assert np.array_equal(kfsc.identify(y32, order=1).A, kfsc.identify(y32.astype(np.float64), order=1).A)
    # Nested lists are arrays too.
    assert kfsc.InnovationsModel(**PAPER).n == 3


@pytest.mark.parametrize(
    "bad, what",
    [
        (np.array([[1 + 2j]]), "complex"),
        (np.array([[None]], dtype=object), "object"),
        (np.array([["1.0"]]), "<U3"),
        (np.array([["x"]], dtype="S1"), "|S1"),
        (np.array([[1]], dtype="datetime64[s]"), "datetime64"),
    ],
)
def test_non_real_dtypes_are_rejected(bad: np.ndarray, what: str) -> None:
    with pytest.raises(ValueError, match=r"`R` must be an array of real numbers.*" + what.replace("|", r"\|")):
        kfsc.InnovationsModel([[0.5]], [[1.0]], [[0.1]], bad)
    with pytest.raises(ValueError, match="`y`"):
        kfsc.identify(np.repeat(bad, 100, axis=0), order=1)


def test_ragged_lists_are_value_errors_naming_the_argument() -> None:
    with pytest.raises(ValueError, match="`A` cannot be read as an array"):
        kfsc.InnovationsModel([[0.5, 1.0], [1.0]], [[1.0]], [[0.1]], [[1.0]])


def test_wrong_dimensions_name_the_argument_and_the_shape() -> None:
    with pytest.raises(ValueError, match=r"`y` must be a \(T, m\) array.*3-D array of shape \(10, 2, 3\)"):
        kfsc.identify(np.zeros((10, 2, 3)), order=1)
    with pytest.raises(ValueError, match=r"`K` must be a 2-D array of shape \(n, m\); got a 1-D array"):
        kfsc.InnovationsModel(PAPER["A"], PAPER["C"], [1.5320, 0.9401, 0.1923], PAPER["R"])
    with pytest.raises(ValueError, match=r"`A` must be a 2-D array of shape \(n, n\); got a 0-D"):
        kfsc.dare(0.5, [[1.0]], [[1.0]], [[1.0]])
    with pytest.raises(ValueError, match=r"`K` has shape 3 x 2, expected 3 x 1 \(n x m\)"):
        kfsc.InnovationsModel(PAPER["A"], PAPER["C"], np.zeros((3, 2)), PAPER["R"])
    with pytest.raises(ValueError, match="`S` has shape"):
        kfsc.NoiseModel([[0.5]], [[1.0]], [[1.0]], [[1.0]], S=[[0.1, 0.2]])


def test_non_finite_values_are_named(paper_id: kfsc.IdentifiedModel) -> None:
    y = np.ones((100, 1))
    y[10, 0] = np.inf
    with pytest.raises(ValueError, match="`y` contains a non-finite value"):
        kfsc.identify(y, order=1)
    # NaN is a missing value in predict (issue 15); infinity stays an error naming `y`.
    with pytest.raises(ValueError, match="`y` contains a non-finite value"):
        kfsc.ce_filter(paper_id).predict(y)
    with pytest.raises(ValueError, match="`A` contains a non-finite value"):
        kfsc.InnovationsModel([[np.inf]], [[1.0]], [[0.1]], [[1.0]])


def test_several_trajectories(paper: kfsc.InnovationsModel) -> None:
    y1, y2 = paper.simulate(700, seed=1), paper.simulate(900, seed=2)
    both = kfsc.identify([y1, y2], order=3)
    assert both.samples == 1600 and both.columns == 1600 - 2 * 9
    assert np.array_equal(kfsc.identify((y1, y2), order=3).A, both.A)
    assert np.array_equal(kfsc.identify([y1[:, 0], np.asfortranarray(y2)], order=3).A, both.A)
    assert not np.array_equal(kfsc.identify(np.vstack([y1, y2]), order=3).singular_values, both.singular_values)
    with pytest.raises(ValueError, match=r"`y\[1\]` has shape 900 x 2"):
        kfsc.identify([y1, np.hstack([y2, y2])], order=3)
    with pytest.raises(ValueError, match=r"`y\[1\]` must be a \(T, m\) array"):
        kfsc.identify([y1, np.zeros((3, 3, 3))], order=3)
    with pytest.raises(ValueError, match="empty list"):
        kfsc.identify([], order=3)


def test_predict_checks_the_output_count(paper_id: kfsc.IdentifiedModel) -> None:
    ce = kfsc.ce_filter(paper_id)
    with pytest.raises(ValueError, match=r"`y` must have shape \(T, 1\)"):
        ce.predict(np.zeros((10, 2)))
    assert ce.predict(np.zeros((0, 1))).shape == (0, 1)
