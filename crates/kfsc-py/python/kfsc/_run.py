"""The Monte Carlo experiment of Sec. 6 from Python: ``kfsc.run``."""

from __future__ import annotations

import copy
import operator
import json
import os
import sys
from concurrent.futures import Executor
from pathlib import Path
from typing import Any, Iterable, Mapping, Optional, Tuple, Union

from kfsc import _kfsc

SpecLike = Union[str, "os.PathLike[str]", Mapping[str, Any]]


def run_unit(spec_json: str, index: int, signal: Any = None) -> str:
    """Work unit ``index`` of the run ``spec_json``: its trial rows as JSON text.

    The function an executor maps: a pure function of its arguments, importable by
    reference in a fresh worker process (``kfsc._run.run_unit``). ``signal`` is the array of
    a ``kind = "file"`` input (read once by ``kfsc.run``, shipped with each unit).
    """
    return _kfsc._run_unit(spec_json, index, signal)


def _base(spec: Any) -> Path:
    """The folder a relative ``[input] path`` is resolved against: the TOML file's (as the
    CLI does, and as for ``[data] path``), or the working directory for a dict."""
    if isinstance(spec, (str, os.PathLike)):
        return Path(spec).parent
    return Path.cwd()


def _read_input_file(path: Path) -> Any:
    """The values of an input file as a float64 array ``(rows, columns)``: ``.npy``, or the
    CLI's CSV format (comma-separated numbers, a row per time step, blank lines skipped, the
    first non-blank line a header when one of its fields is not a number). Errors name
    ``input.path``; finiteness and the shape are checked by the core."""
    import numpy as np

    try:
        if path.suffix == ".npy":
            u = np.load(path, allow_pickle=False)
        else:
            lines = path.read_text().splitlines()
            first = next((i for i, line in enumerate(lines) if line.strip()), None)
            if first is None:
                raise ValueError("no rows")
            skip = first
            try:
                [float(f) for f in lines[first].split(",")]
            except ValueError:
                skip = first + 1  # a header row
            u = np.loadtxt(path, delimiter=",", skiprows=skip, ndmin=2, dtype=float, comments=None)
    except (OSError, ValueError) as e:
        raise _kfsc.SpecError(f"input.path = {str(path)!r}: cannot read: {e}") from None
    u = np.asarray(u, dtype=float)
    return u.reshape(-1, 1) if u.ndim == 1 else u


def _attach(spec_dict: dict, base: Path) -> Any:
    """The array of a ``kind = "file"`` input (``None`` for any other spec), with its
    ``content_hash`` recorded in the spec (so ``spec.json`` carries the file's identity)."""
    table = spec_dict.get("input")
    if not isinstance(table, dict) or table.get("kind") != "file" or not isinstance(table.get("path"), str):
        return None
    signal = _read_input_file(base / table["path"])
    # A hash the spec pins is compared by the core; otherwise record the file's.
    table.setdefault("content_hash", _kfsc._input_hash(signal))
    return signal


def _load(spec: SpecLike) -> dict:
    if isinstance(spec, Mapping):
        return copy.deepcopy(dict(spec))
    if isinstance(spec, (str, os.PathLike)):
        if sys.version_info >= (3, 11):
            import tomllib
        else:  # Python 3.9 and 3.10: tomli is the same parser (a dependency there)
            import tomli as tomllib

        path = Path(spec)
        try:
            with path.open("rb") as f:
                return tomllib.load(f)
        except OSError as e:
            raise _kfsc.SpecError(f"{path}: cannot read: {e}") from None
        except tomllib.TOMLDecodeError as e:
            raise _kfsc.SpecError(f"{path}: invalid spec: {e}") from None
    raise TypeError(f"`spec` must be a path to a TOML spec or a dict of its structure, not {type(spec).__name__}")


def _number(value: Any) -> Any:
    if value in ("inf", "-inf"):
        return float(value)
    # An undefined statistic (an empty event, a ratio of nothing) is None, so that two
    # identical reports compare equal.
    if value == "nan":
        return None
    return value


def _whole(name: str, value: Any, minimum: int) -> int:
    """``value`` as an int of at least ``minimum``: an int or a numpy integer, not a bool,
    a float or a string (``TypeError``), in range (``ValueError``), naming ``name``."""
    if isinstance(value, bool) or not hasattr(value, "__index__"):
        raise TypeError(f"`{name}` must be a whole number >= {minimum}, not {type(value).__name__}")
    number = operator.index(value)
    if number < minimum or number >= 2**64:
        raise ValueError(f"`{name}` must be a whole number >= {minimum} (below 2**64), got {number}")
    return number


def _jsonable(value: Any) -> Any:
    """numpy arrays and scalars in a dict spec, as lists and numbers."""
    if hasattr(value, "tolist"):
        return value.tolist()
    raise TypeError(f"a spec value of type {type(value).__name__} is not a number, a string or an array")


def _flatten(row: Mapping[str, Any], prefix: str = "") -> dict:
    """A row with nested tables flattened (``ce.j_state`` -> ``ce_j_state``) and the
    strings ``"inf"``/``"nan"`` turned into floats, so that ``pandas.DataFrame(rows)`` works."""
    out: dict = {}
    for key, value in row.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            out.update(_flatten(value, name + "_"))
        else:
            out[name] = _number(value)
    return out


def _fix_numbers(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _fix_numbers(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_fix_numbers(v) for v in value]
    return _number(value)


def run(
    spec: SpecLike,
    samples: Optional[Union[int, Iterable[int]]] = None,
    trials: Optional[int] = None,
    seed: Optional[int] = None,
    threads: Optional[int] = None,
    out: Optional[Union[str, "os.PathLike[str]"]] = None,
    executor: Optional[Executor] = None,
    force: bool = False,
) -> Tuple[dict, list]:
    """The Monte Carlo experiment of Sec. 6 (Figures 2 and 3) on a spec.

    For each sweep point, sample length ``T`` and trial: simulate the spec's true system
    (innovations form (2) or noise form (1)), identify ``(A^, C^, K^, R^)`` (Algorithm 1),
    design the CE filter (Sec. 3, Riccati equation (4) when needed) and the robust filter
    (problem (7)), and evaluate both exactly (``J`` of Sec. 6, true basis through (28)).
    Trial ``i`` at length ``T`` uses the seed ``trial_seed(seed, T, i)``, so results do not
    depend on threads, machines or the executor.

    Parameters
    ----------
    spec : path or dict
        A TOML spec file (as for ``kfsc run``) or a dict of the same structure
        (``{"system": {"A": ..., ...}, "experiment": {...}, ...}``). An ``[input]`` of
        ``kind = "file"`` is read here (its ``path`` relative to the TOML file's folder, or
        to the working directory for a dict) and shipped to the workers with each unit.
    samples, trials, seed, threads : optional
        Override ``[experiment]`` ``samples`` (an int or a list), ``trials``, ``seed`` and
        ``threads`` (0: all cores; used only without an executor).
    out : path, optional
        A folder to write ``trials.jsonl``, ``report.json``, ``spec.json`` and
        ``manifest.json`` into. A folder that holds another kfsc run (its ``manifest.json``,
        or any file a run writes) is refused before anything runs, as ``kfsc run --out`` does.
    executor : concurrent.futures.Executor, optional
        Spread the run's work units over it: ``ProcessPoolExecutor``,
        ``dask.distributed.Client.get_executor()``, Ray's or ``mpi4py.futures``' executor.
        The report is the same as without one.
    force : bool, default False
        Replace the run in ``out``: remove the files its manifest lists (only those) first.

    Returns
    -------
    (report, rows)
        ``report``: the statistics of method.md section 6 as a dict (the content of
        ``report.json``); ``rows``: one flat dict per trial (``ce_j_state``,
        ``robust_j_state``, ``rho_ce``, ...), ready for ``pandas.DataFrame(rows)``.
        Infinite errors are ``math.inf``; an undefined statistic (an empty event) is
        ``None``.

    Raises
    ------
    SpecError
        The spec is invalid (the message names the key), or over the memory budget; or it
        is a spec on recorded data (``[data]``), which the CLI runs (``kfsc run FILE``).
    TypeError
        ``samples``, ``trials``, ``seed`` or ``threads`` of the wrong type (``"1000"``).
    ValueError
        One of them out of range (``threads=-1``).
    FileExistsError
        ``out`` holds another run and ``force`` is false.
    KeyboardInterrupt
        ``Ctrl-C`` during a local run stops it after the trials in flight.
    """
    spec_dict = _load(spec)
    signal = _attach(spec_dict, _base(spec))
    if out is not None:
        _claim(Path(out), force)
    experiment = spec_dict.setdefault("experiment", {})
    if not isinstance(experiment, dict):
        raise _kfsc.SpecError("`experiment` must be a table")
    if samples is not None:
        if isinstance(samples, (str, bytes)) or not (hasattr(samples, "__index__") or hasattr(samples, "__iter__")):
            raise TypeError(f"`samples` must be a whole number or a list of them, not {type(samples).__name__}")
        if hasattr(samples, "__index__"):
            experiment["samples"] = _whole("samples", samples, 1)
        else:
            experiment["samples"] = [_whole(f"samples[{i}]", t, 1) for i, t in enumerate(samples)]
    for key, value, minimum in (("trials", trials, 1), ("seed", seed, 0), ("threads", threads, 0)):
        if value is not None:
            experiment[key] = _whole(key, value, minimum)
    try:
        text = json.dumps(spec_dict, default=_jsonable, allow_nan=False)
    except (TypeError, ValueError) as e:
        raise _kfsc.SpecError(f"invalid spec: {e}") from None
    if executor is None:
        report_json, rows_json = _kfsc._run_local(text, _whole("threads", experiment.get("threads", 0), 0), signal)
        rows = json.loads(rows_json)
    else:
        plan = json.loads(_kfsc._plan(text, signal))
        futures = [executor.submit(run_unit, text, unit["index"], signal) for unit in plan["units"]]
        rows = [row for future in futures for row in json.loads(future.result())]
        report_json = _kfsc._report(text, json.dumps(rows))
    report = json.loads(report_json)
    if out is not None:
        folder = Path(out)
        folder.mkdir(parents=True, exist_ok=True)
        (folder / "trials.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
        (folder / "report.json").write_text(json.dumps(report, indent=2) + "\n")
        (folder / "spec.json").write_text(json.dumps(spec_dict, indent=2, default=_jsonable) + "\n")
        manifest = {"kfsc_manifest": 1, "kind": "experiment", "files": list(_WRITTEN)}
        (folder / _MANIFEST).write_text(json.dumps(manifest, indent=2) + "\n")
    return _fix_numbers(report), [_flatten(r) for r in rows]


# The files `kfsc.run` writes, and those any kfsc run may have left (the CLI's outdir.rs).
_MANIFEST = "manifest.json"
_WRITTEN = ("trials.jsonl", "report.json", "spec.json", _MANIFEST)
_RUN_FILES = _WRITTEN + ("summary.csv", "run.json", "fig2.svg", "fig3.svg", "fig_bounds.svg",
                         "fig_sweep.svg", "predictions.csv")


def _claim(folder: Path, force: bool) -> None:
    """Refuses a folder that holds another run unless ``force``, which removes that run's files."""
    manifest = folder / _MANIFEST
    if manifest.is_file():
        try:
            files = [str(f) for f in json.loads(manifest.read_text())["files"]]
        except (ValueError, KeyError, TypeError) as e:
            raise ValueError(f"{manifest}: not a kfsc manifest ({e})") from None
    else:
        files = [f for f in _RUN_FILES if (folder / f).exists()]
    if not files:
        return
    if not force:
        raise FileExistsError(
            f"{folder}: holds another kfsc run ({len(files)} files: {', '.join(files)}); "
            "pass force=True to replace it (removes those files only) or choose another `out`"
        )
    for name in files:
        path = folder / name
        # Plain names in the folder only: a manifest cannot point elsewhere.
        if len(Path(name).parts) == 1 and path.is_file():
            path.unlink()


__all__ = ["run", "run_unit"]
