"""kfsc.run with a measured input (issue 14): a PRBS input drawn per trial, and a file input
(a fixed design) read by the Python side, locally and on a process pool."""

from __future__ import annotations

import json
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
import pytest

import kfsc

EXAMPLES = Path(__file__).resolve().parents[3] / "examples"


def same(a: object, b: object) -> bool:
    return json.dumps(a, sort_keys=True) == json.dumps(b, sort_keys=True)


def medians(report: dict) -> list:
    return [s["all"]["ce_j_state"]["median"] for s in report["per_samples"]]


def test_a_prbs_run_gives_finite_j_falling_with_the_sample_length() -> None:
    report, rows = kfsc.run(EXAMPLES / "inputs-prbs-run.toml", samples=[500, 2000, 8000], trials=4, seed=2)
    m = medians(report)
    assert all(np.isfinite(m)) and m[0] > m[1] > m[2], m
    assert all(r["failure"] is None for r in rows if r["samples"] > 500)


def file_spec(folder: Path, rows: int, header: bool = True) -> Path:
    """examples/inputs-run.toml with a file input `u.csv` beside the spec (a PRBS drawn once)."""
    text = (EXAMPLES / "inputs-run.toml").read_text()
    start, end = text.index("[input]"), text.index("[identification]")
    spec = folder / "file.toml"
    spec.write_text(text[:start] + '[input]\nkind = "file"\npath = "u.csv"\n\n' + text[end:])
    u = np.where(np.random.default_rng(7).random(rows) < 0.5, -1.5, 1.5)
    (folder / "u.csv").write_text(("u\n" if header else "") + "".join(f"{v}\n" for v in u))
    return spec


def test_a_file_run_is_the_same_locally_and_on_a_process_pool(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    spec = file_spec(tmp_path, 4000)
    # The path is the spec folder's, not the working directory's.
    monkeypatch.chdir(tmp_path.parent)
    out = tmp_path / "out"
    local, rows = kfsc.run(spec, samples=[1000, 4000], trials=3, seed=4, out=out)
    assert all(np.isfinite(medians(local))) and all(r["failure"] is None for r in rows)
    with ProcessPoolExecutor(max_workers=2) as pool:
        spread, _ = kfsc.run(spec, samples=[1000, 4000], trials=3, seed=4, executor=pool)
    assert same(spread, local)
    saved = json.loads((out / "spec.json").read_text())
    u = np.loadtxt(tmp_path / "u.csv", skiprows=1).reshape(-1, 1)
    assert saved["input"]["content_hash"] == kfsc._kfsc._input_hash(u)
    # A dict spec resolves the path against the working directory.
    monkeypatch.chdir(tmp_path)
    if sys.version_info >= (3, 11):
        import tomllib
    else:  # Python 3.9 and 3.10: tomli is the same parser
        import tomli as tomllib

    as_dict = tomllib.loads(spec.read_text())
    again, _ = kfsc.run(as_dict, samples=[1000, 4000], trials=3, seed=4)
    assert same(again, local)


def test_bad_file_inputs_raise_spec_error_naming_input_path(tmp_path: Path) -> None:
    spec = file_spec(tmp_path, 1500, header=False)
    with pytest.raises(kfsc.SpecError, match=r"input\.path.*1500 rows"):
        kfsc.run(spec, samples=[500, 2000], trials=1)
    (tmp_path / "u.csv").write_text("1.0,2.0\n" * 3000)
    with pytest.raises(kfsc.SpecError, match=r"input\.path.*2 columns"):
        kfsc.run(spec, samples=[500], trials=1)
    (tmp_path / "u.csv").write_text("1.0\n" * 10 + "nan\n" + "-1.0\n" * 3000)
    with pytest.raises(kfsc.SpecError, match=r"input\.path.*row 11"):
        kfsc.run(spec, samples=[500], trials=1)
    (tmp_path / "u.csv").unlink()
    with pytest.raises(kfsc.SpecError, match=r"input\.path.*u\.csv"):
        kfsc.run(spec, samples=[500], trials=1)
