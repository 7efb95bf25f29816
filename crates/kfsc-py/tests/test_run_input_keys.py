"""kfsc.run with the input keys of a spec (issue 14): ``identification.feedthrough`` reaches
every Monte Carlo trial, and the recorded-data keys are validated (a ``[data]`` spec is for
``kfsc run`` on the command line; kfsc.run refuses it, naming what it needs)."""

from __future__ import annotations

import copy
import math

import pytest

import kfsc

SYSTEM = {
    "A": [[0.8, 0.2, 0.0], [0.0, -0.5, 0.0], [0.0, 0.0, 0.3]],
    "C": [[1.0, 1.0, 1.0]],
    "K": [[0.5], [-0.3], [0.1]],
    "R": [[1.0]],
    "B": [[1.0], [1.0], [1.0]],
    "D": [[0.4]],
}

SPEC = {
    "system": SYSTEM,
    "input": {"kind": "white", "covariance": [[2.0]]},
    "identification": {"order": 3, "past": 8, "future": 8, "refine": "none"},
    "experiment": {"samples": 4000, "trials": 3, "seed": 11, "guarantees": False},
}


def test_feedthrough_false_costs_the_missing_d_in_every_trial() -> None:
    # D = 0.4 and Sigma_u = 2: a model with D^ = 0 has J_output^2 >= tr(D Sigma_u D') = 0.32,
    # one of the nonnegative summands of the exact J; with D estimated the error is small.
    _, estimated = kfsc.run(SPEC, threads=1)
    fixed_spec = copy.deepcopy(SPEC)
    fixed_spec["identification"]["feedthrough"] = False
    _, fixed = kfsc.run(fixed_spec, threads=1)
    assert len(estimated) == len(fixed) == 3
    for e, f in zip(estimated, fixed):
        assert f["ce_j_output"] ** 2 >= 0.32 * (1 - 1e-9), f
        assert e["ce_j_output"] < 0.3, e
        assert math.isfinite(f["robust_j_output"])


@pytest.mark.parametrize(
    "change, key",
    [
        (
            {"identification": {"feedthrough": False}, "system": {k: v for k, v in SYSTEM.items() if k not in "BD"}},
            "identification.feedthrough",
        ),
        ({"identification": {"detrend": "mean"}}, "identification.detrend"),
        ({"data": {"path": "y.csv", "inputs": "u.csv", "input_columns": [1]}}, "data.input_columns"),
        ({"data": {"path": "y.csv", "input_columns": [1, 1]}}, "data.input_columns"),
        ({"data": {"path": "y.csv", "input_columns": []}}, "data.input_columns"),
        ({"data": {"path": "y.csv", "inputs": "u.csv"}}, "`input`"),
        ({"data": {"path": "y.csv", "inputs": "u.csv"}, "input": None}, "[system] to simulate"),
    ],
)
def test_input_keys_are_errors_naming_the_key(change: dict, key: str) -> None:
    spec = copy.deepcopy(SPEC)
    for table, value in change.items():
        if value is None:
            spec.pop(table)
        elif table == "identification":
            spec[table].update(value)
        else:
            spec[table] = value
    if "data" in spec:
        spec.pop("system")
    with pytest.raises(kfsc.SpecError, match=key.replace("[", r"\[").replace(".", r"\.")):
        kfsc.run(spec, threads=1)
