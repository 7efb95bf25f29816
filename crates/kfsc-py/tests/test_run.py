"""kfsc.run: the Monte Carlo experiment locally, on a process pool and on a Dask cluster."""

from __future__ import annotations

import sys
import json
import math
import os
import signal
import threading
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import pytest

import kfsc

PAPER = Path(__file__).resolve().parents[3] / "examples" / "paper.toml"


def same(a: object, b: object) -> bool:
    """Equality that counts NaN (an empty statistic) equal to NaN."""
    return json.dumps(a, sort_keys=True) == json.dumps(b, sort_keys=True)


def test_run_from_a_path_returns_the_report_and_flat_rows(tmp_path: Path) -> None:
    report, rows = kfsc.run(PAPER, samples=[500, 1000], trials=6, seed=3, out=tmp_path)
    assert [s["samples"] for s in report["per_samples"]] == [500, 1000]
    assert report["per_samples"][0]["trials"] == 6
    assert len(rows) == 12
    row = rows[0]
    for key in ["samples", "trial", "seed", "ce_j_state", "robust_j_state", "rho_ce", "robust_policy"]:
        assert key in row, key
    assert all(isinstance(r["ce_j_state"], float) for r in rows if r["failure"] is None)
    assert (tmp_path / "trials.jsonl").read_text().count("\n") == 12
    assert (tmp_path / "report.json").exists()


def test_an_output_folder_holding_a_run_is_refused_unless_forced(tmp_path: Path) -> None:
    kfsc.run(PAPER, samples=[500], trials=2, seed=3, out=tmp_path)
    manifest = json.loads((tmp_path / "manifest.json").read_text())
    assert sorted(manifest["files"]) == sorted(["trials.jsonl", "report.json", "spec.json", "manifest.json"])
    (tmp_path / "notes.txt").write_text("mine")
    with pytest.raises(FileExistsError, match="force=True"):
        kfsc.run(PAPER, samples=[500], trials=3, seed=3, out=tmp_path)
    assert (tmp_path / "trials.jsonl").read_text().count("\n") == 2  # nothing was touched
    kfsc.run(PAPER, samples=[500], trials=3, seed=3, out=tmp_path, force=True)
    assert (tmp_path / "trials.jsonl").read_text().count("\n") == 3
    assert (tmp_path / "notes.txt").read_text() == "mine"  # only the run's files are replaced
    # A folder a CLI run wrote before manifests existed counts as a run too.
    old = tmp_path / "old"
    old.mkdir()
    (old / "summary.csv").write_text("samples\n")
    with pytest.raises(FileExistsError, match="summary.csv"):
        kfsc.run(PAPER, samples=[500], trials=1, out=old)


def test_a_dict_spec_and_thread_counts_give_the_same_report() -> None:
    if sys.version_info >= (3, 11):
        import tomllib
    else:  # Python 3.9 and 3.10
        import tomli as tomllib

    spec = tomllib.loads(PAPER.read_text())
    one, _ = kfsc.run(spec, samples=800, trials=8, threads=1)
    two, _ = kfsc.run(spec, samples=800, trials=8, threads=2)
    assert same(one, two)
    assert "experiment" not in spec or spec["experiment"].get("samples") != 800  # not mutated


def test_spec_errors_raise_spec_error(tmp_path: Path) -> None:
    with pytest.raises(kfsc.SpecError, match="trails"):
        kfsc.run({"system": {"A": [[0.5]], "C": [[1.0]], "K": [[0.1]], "R": [[1.0]]}, "experiment": {"trails": 3}})
    with pytest.raises(kfsc.SpecError, match="system.R"):
        kfsc.run({"system": {"A": [[0.5]], "C": [[1.0]], "K": [[0.1]], "R": [[-1.0]]}})
    bad = tmp_path / "bad.toml"
    bad.write_text("[system\n")
    with pytest.raises(kfsc.SpecError, match="bad.toml"):
        kfsc.run(bad)
    with pytest.raises(ValueError):
        kfsc.run({"system": {"A": [[0.5]], "C": [[1.0]], "K": [[0.1]], "R": [[1.0]]}}, samples=[])
    with pytest.raises(TypeError):
        kfsc.run(42)  # type: ignore[arg-type]


def test_a_recorded_data_spec_is_refused_with_what_to_use_instead(tmp_path: Path) -> None:
    data = Path(__file__).resolve().parents[3] / "examples" / "data-inputs.toml"
    out = tmp_path / "out"
    with pytest.raises(kfsc.SpecError, match=r"\[data\].*kfsc run FILE.*kfsc.identify.*kfsc.validate"):
        kfsc.run(data, out=out)
    assert not out.exists()
    with pytest.raises(kfsc.SpecError, match=r"\[data\]"):
        kfsc.run({"data": {"path": "y.csv"}, "identification": {"order": 2}})


def test_unstable_errors_become_math_inf() -> None:
    system = {"A": [[1.0]], "C": [[1.0]], "K": [[0.5]], "R": [[1.0]]}
    spec = {"system": system, "identification": {"order": 1}}
    # An unstable truth is refused unless asked for (issue 11)...
    with pytest.raises(kfsc.SpecError, match="allow_unstable"):
        kfsc.run(spec, samples=400, trials=2)
    # ... and then runs, with infinite errors.
    spec["system"] = {**system, "allow_unstable": True}
    report, rows = kfsc.run(spec, samples=400, trials=2)
    ok = [r for r in rows if r["failure"] is None]
    assert ok and all(r["ce_j_state"] == math.inf for r in ok)
    assert report["per_samples"][0]["all"]["ce_j_state"]["mean"] == math.inf


def test_a_process_pool_gives_the_local_report() -> None:
    local, rows_local = kfsc.run(PAPER, samples=[500, 2000], trials=30, seed=5)
    with ProcessPoolExecutor(max_workers=2) as pool:
        spread, rows_spread = kfsc.run(PAPER, samples=[500, 2000], trials=30, seed=5, executor=pool)
    assert same(spread, local)

    def strip(rows: list) -> list:
        return [{k: v for k, v in r.items() if not k.startswith("timings")} for r in rows]

    assert same(strip(rows_spread), strip(rows_local))


def test_a_dask_cluster_gives_the_local_report() -> None:
    distributed = pytest.importorskip("distributed")
    local, _ = kfsc.run(PAPER, samples=[500, 1000], trials=30, seed=11)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        with distributed.Client(cluster) as client:
            spread, rows = kfsc.run(PAPER, samples=[500, 1000], trials=30, seed=11, executor=client.get_executor())
    assert same(spread, local)
    assert len(rows) == 60


def test_ctrl_c_interrupts_a_long_local_run() -> None:
    timer = threading.Timer(0.5, lambda: os.kill(os.getpid(), signal.SIGINT))
    timer.start()
    try:
        with pytest.raises(KeyboardInterrupt):
            kfsc.run(PAPER, samples=20000, trials=100000, threads=1)
    finally:
        timer.cancel()
