"""Issue 11 from Python: arguments are converted with their names (TypeError for types,
ValueError for values, never OverflowError or a panic), requests over the memory budget are
refused, dict specs take numpy values, and reports compare equal (no NaN)."""

from __future__ import annotations

import sys
import json
from pathlib import Path

import numpy as np
import pytest

import kfsc

PAPER = Path(__file__).resolve().parents[3] / "examples" / "paper.toml"


@pytest.fixture(scope="module")
def model() -> kfsc.IdentifiedModel:
    truth = kfsc.InnovationsModel(
        [[0.8, 1.0, 0.0], [0.0, 0.9, 1.0], [0.0, 0.0, 0.9]], [[1.0, 0.0, 0.0]], [[1.532], [0.9401], [0.1923]], [[10.6414]]
    )
    return kfsc.identify(truth.simulate(3000, seed=3), order=3)


def test_integers_are_named_never_overflow(model: kfsc.IdentifiedModel) -> None:
    y = np.zeros((100, 1))
    with pytest.raises(ValueError, match="`past`"):
        kfsc.identify(y, order=1, past=2**64)
    with pytest.raises(ValueError, match="`past`"):
        kfsc.identify(y, order=1, past=2**200)
    with pytest.raises(TypeError, match="`horizon`.*float"):
        kfsc.robust_filter(model, horizon=30.0)
    with pytest.raises(TypeError, match="`horizon`.*str"):
        kfsc.robust_filter(model, horizon="30")
    with pytest.raises(TypeError, match="`past`.*bool"):
        kfsc.identify(y, order=1, past=True)
    with pytest.raises(TypeError, match="`regularization`"):
        kfsc.robust_filter(model, regularization=[1.0])
    with pytest.raises(ValueError, match="`seed`"):
        model.model.simulate(10, seed=2**70)
    # numpy integers are integers.
    assert kfsc.robust_filter(model, horizon=np.int64(20)).phi_v.shape[0] == 20


def test_run_arguments_are_named() -> None:
    with pytest.raises(TypeError, match="`samples`"):
        kfsc.run(PAPER, samples="1000")
    with pytest.raises(TypeError, match=r"`samples\[1\]`"):
        kfsc.run(PAPER, samples=[500, 1000.0])
    with pytest.raises(ValueError, match="`threads`"):
        kfsc.run(PAPER, samples=500, threads=-1)
    with pytest.raises(ValueError, match="`trials`"):
        kfsc.run(PAPER, samples=500, trials=2**64)
    with pytest.raises(kfsc.SpecError, match="threads"):
        kfsc.run(PAPER, samples=500, threads=100000)


def test_budget_refusals(model: kfsc.IdentifiedModel) -> None:
    with pytest.raises(ValueError, match="horizon"):
        kfsc.robust_filter(model, horizon=10**8)
    with pytest.raises(ValueError, match="past / future"):
        kfsc.identify(np.zeros((100, 1)), order=1, past=100000)
    with pytest.raises(ValueError, match="memory budget"):
        model.model.simulate(10**13)
    with pytest.raises(kfsc.SpecError, match="--trials"):
        kfsc.run(PAPER, samples=500, trials=10**12)
    with pytest.raises(kfsc.SpecError, match="robust.horizon"):
        kfsc.run({**_paper_dict(), "robust": {"horizon": 10**6}}, samples=500)


def test_regularization_auto_as_in_the_cli(model: kfsc.IdentifiedModel) -> None:
    f = kfsc.robust_filter(model, regularization="auto")
    assert f.kind == "robust" and f.regularization_used is not None and f.regularization_used > 0
    with pytest.raises(ValueError, match="auto"):
        kfsc.robust_filter(model, regularization="big")


def _paper_dict() -> dict:
    if sys.version_info >= (3, 11):
        import tomllib
    else:  # Python 3.9 and 3.10
        import tomli as tomllib

    with PAPER.open("rb") as fh:
        return tomllib.load(fh)


def test_dict_specs_take_numpy_and_reports_compare_equal() -> None:
    spec = _paper_dict()
    system = spec["system"]
    spec["system"] = {k: np.array(v) for k, v in system.items()}
    spec["robust"]["regularization"] = np.float64(10.0)
    spec["robust"]["horizon"] = np.int64(30)
    a, rows = kfsc.run(spec, samples=[500], trials=3, seed=np.uint64(2))
    b, _ = kfsc.run(_paper_dict(), samples=[500], trials=3, seed=2)
    assert a == b  # no NaN: undefined statistics are None
    assert len(rows) == 3
    text = json.dumps(a)
    assert "NaN" not in text


def test_undefined_statistics_are_none() -> None:
    # C = 1e-3 under the `error` policy: every robust design fails, the CE rows stay
    # (issue 12.2), and the statistics of the robust filter are undefined.
    spec = _paper_dict()
    spec["robust"].update({"regularization": 1e-3, "on_infeasible": "error"})
    report, rows = kfsc.run(spec, samples=500, trials=3)
    s = report["per_samples"][0]
    assert s["failed"] == 0 and s["robust_failed"] == 3
    assert s["all"]["ce_j_state"]["count"] == 3 and s["all"]["robust_j_state"] is None
    assert s["max_robust_over_ce"] is None
    assert all(r["ce_j_state"] > 0 and r["robust_failure"].startswith("robust design") for r in rows)
