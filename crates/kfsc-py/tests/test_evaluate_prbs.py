"""kfsc.evaluate with a PRBS input (issue 14): exact J of the stationary PRBS."""

from __future__ import annotations

import numpy as np
import pytest

import kfsc

A = [[0.8, 0.2, 0.0], [0.0, -0.5, 0.0], [0.0, 0.0, 0.3]]
C = [[1.0, 1.0, 1.0]]
K = [[0.5], [-0.3], [0.1]]


def models():
    truth = kfsc.InnovationsModel(A, C, K, [[1.0]], B=[[1.0], [1.0], [1.0]], D=[[0.4]])
    wrong = kfsc.InnovationsModel(A, C, K, [[1.0]], B=[[0.7], [1.0], [1.2]], D=[[0.3]])
    return truth, wrong


def test_a_period_of_one_is_the_white_input_and_a_longer_period_differs() -> None:
    truth, wrong = models()
    for design in (kfsc.ce_filter, kfsc.robust_filter):
        f = design(wrong)
        white = kfsc.evaluate(truth, f, basis="true", input_covariance=[[2.25]])
        one = kfsc.evaluate(truth, f, basis="true", input_prbs=(1.5, 1))
        assert one["j_state"] == pytest.approx(white["j_state"], rel=1e-12)
        assert one["j_output"] == pytest.approx(white["j_output"], rel=1e-12)
        three = kfsc.evaluate(truth, f, basis="true", input_prbs=(1.5, 3))
        assert np.isfinite(three["j_state"]) and abs(three["j_output"] - white["j_output"]) > 0.01
        # The exact model's filters have no input error.
        exact = kfsc.evaluate(truth, design(truth), basis="true", input_prbs=(2.0, 4))
        plain = kfsc.evaluate(truth, design(truth), basis="true", input_covariance=[[0.0]])
        assert exact["j_state"] == pytest.approx(plain["j_state"], abs=1e-9)


def test_bad_prbs_arguments_are_named() -> None:
    truth, wrong = models()
    f = kfsc.ce_filter(wrong)
    with pytest.raises(ValueError, match="period"):
        kfsc.evaluate(truth, f, basis="true", input_prbs=(1.0, 0))
    with pytest.raises(ValueError, match="amplitude"):
        kfsc.evaluate(truth, f, basis="true", input_prbs=(-1.0, 2))
    with pytest.raises(TypeError, match="pair"):
        kfsc.evaluate(truth, f, basis="true", input_prbs=3)
    with pytest.raises(ValueError, match="not both"):
        kfsc.evaluate(truth, f, basis="true", input_prbs=(1.0, 2), input_covariance=[[1.0]])
