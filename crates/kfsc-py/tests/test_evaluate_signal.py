"""kfsc.evaluate with a recorded input (``input_signal``, issue 14): J of a fixed design."""

from __future__ import annotations

import numpy as np
import pytest

import kfsc

A = np.array([[0.8, 0.2, 0.0], [0.0, -0.5, 0.0], [0.0, 0.0, 0.3]])
C = np.array([[1.0, 1.0, 1.0]])
K = np.array([[0.5], [-0.3], [0.1]])
B, D = np.array([[1.0], [1.0], [1.0]]), np.array([[0.4]])
B_WRONG, D_WRONG = np.array([[0.7], [1.0], [1.2]]), np.array([[0.3]])


def noise_free_output_error(u: np.ndarray, gain: np.ndarray) -> np.ndarray:
    """The defining recursion, written out: truth and CE predictor from rest on u, no noise."""
    x, xh = np.zeros(3), np.zeros(3)
    err = np.empty(len(u))
    for k, uk in enumerate(u):
        y = C @ x + D @ uk
        yh = C @ xh + D_WRONG @ uk
        err[k] = (y - yh)[0]
        xh = A @ xh + B_WRONG @ uk + gain @ (y - yh)
        x = A @ x + B @ uk
    return err


def test_the_input_part_is_the_mean_square_noise_free_error_over_the_signal() -> None:
    truth = kfsc.InnovationsModel(A, C, K, [[1.0]], B=B, D=D)
    wrong = kfsc.InnovationsModel(A, C, K, [[1.0]], B=B_WRONG, D=D_WRONG)
    f = kfsc.ce_filter(wrong)
    u = np.random.default_rng(5).standard_normal((300, 1)) + 0.5
    got = kfsc.evaluate(truth, f, basis="true", input_signal=u)
    noise = kfsc.evaluate(truth, f, basis="true", input_covariance=[[0.0]])
    expected = np.mean(noise_free_output_error(u, np.asarray(f.gain)) ** 2)
    assert got["j_output"] ** 2 - noise["j_output"] ** 2 == pytest.approx(expected, rel=1e-9)
    assert got["stable"] and got["method"] == "error_coordinates"
    # The exact model's filters have no input error on any signal.
    for design in (kfsc.ce_filter, kfsc.robust_filter):
        exact = kfsc.evaluate(truth, design(truth), basis="true", input_signal=u)
        plain = kfsc.evaluate(truth, design(truth), basis="true", input_covariance=[[0.0]])
        assert exact["j_output"] == pytest.approx(plain["j_output"], abs=1e-9)


def test_bad_signals_are_named() -> None:
    truth = kfsc.InnovationsModel(A, C, K, [[1.0]], B=B, D=D)
    f = kfsc.ce_filter(truth)
    with pytest.raises(ValueError, match="input_signal"):
        kfsc.evaluate(truth, f, input_signal=np.ones((10, 2)))
    with pytest.raises(ValueError, match="input_signal"):
        kfsc.evaluate(truth, f, input_signal=np.array([[1.0], [np.nan]]))
    with pytest.raises(ValueError, match="input_signal"):
        kfsc.evaluate(truth, f, input_signal=np.zeros((0, 1)))
    with pytest.raises(ValueError, match="not both"):
        kfsc.evaluate(truth, f, input_signal=np.ones((10, 1)), input_covariance=[[1.0]])
    with pytest.raises(ValueError, match="input_signal"):
        kfsc.evaluate(truth, f)
