"""The package: exception classes, exported names, docstrings, and the stubs."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

import kfsc


def test_exception_classes() -> None:
    assert issubclass(kfsc.SpecError, ValueError)
    assert issubclass(kfsc.RiccatiError, RuntimeError)
    assert issubclass(kfsc.SolverError, RuntimeError)
    for cls in [kfsc.SpecError, kfsc.RiccatiError, kfsc.SolverError]:
        assert cls.__module__ == "kfsc" and cls.__doc__


def test_public_names_have_docstrings_stating_the_equation() -> None:
    assert set(kfsc.__all__) <= set(dir(kfsc))
    assert kfsc.__version__
    assert "Sec. 6" in kfsc.run.__doc__ and "executor" in kfsc.run.__doc__
    for name in kfsc.__all__:
        if name != "__version__":
            assert getattr(kfsc, name).__doc__, name
    assert "(2)" in kfsc.InnovationsModel.__doc__
    assert "(1)" in kfsc.NoiseModel.__doc__
    assert "(4)" in kfsc.dare.__doc__ and "P = A P A'" in kfsc.dare.__doc__
    assert "Algorithm 1" in kfsc.identify.__doc__
    assert "problem (7)" in kfsc.robust_filter.__doc__
    assert "Sec. 6" in kfsc.evaluate.__doc__
    assert "Lemma 5" in kfsc.ce_filter.__doc__
    for cls in [kfsc.InnovationsModel, kfsc.NoiseModel, kfsc.IdentifiedModel, kfsc.Filter, kfsc.DareSolution]:
        for attr, value in vars(cls).items():
            if not attr.startswith("_"):
                assert value.__doc__, f"{cls.__name__}.{attr}"
    for params in ["Parameters\n----------", "Returns\n-------"]:
        assert params in kfsc.identify.__doc__


def test_signatures_carry_the_core_defaults() -> None:
    import inspect

    sig = inspect.signature(kfsc.robust_filter)
    assert {k: v.default for k, v in sig.parameters.items() if k != "model"} == {
        "regularization": 10.0,
        "horizon": 30,
        "on_infeasible": "relax",
        "relax_factor": 2.0,
        "solver": "structured",
    }
    sig = inspect.signature(kfsc.identify)
    assert sig.parameters["past"].default == 5 and sig.parameters["weighting"].default == "moesp"


def test_typed_package() -> None:
    package = Path(kfsc.__file__).parent
    assert (package / "py.typed").exists()
    assert (package / "__init__.pyi").exists() and (package / "_kfsc.pyi").exists()


def test_stubs_match_the_built_module(tmp_path: Path) -> None:
    pytest.importorskip("mypy")
    env = dict(os.environ, MYPY_CACHE_DIR=str(tmp_path / "mypy-cache"))
    proc = subprocess.run(
        [sys.executable, "-m", "mypy.stubtest", "kfsc"], capture_output=True, text=True, env=env, cwd=tmp_path
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr


@pytest.mark.parametrize(
    "call",
    [
        lambda m: kfsc.robust_filter(m, horizon=2**62),
        lambda m: m.simulate(2**62),
    ],
    ids=["horizon", "samples"],
)
def test_absurd_sizes_raise_an_exception_not_a_panic(paper: kfsc.InnovationsModel, call) -> None:
    # A panic would surface as pyo3's PanicException, a BaseException that `except
    # Exception` does not catch.
    with pytest.raises(Exception) as info:
        call(paper)
    assert isinstance(info.value, (ValueError, RuntimeError, MemoryError))


@pytest.mark.parametrize("obj", [kfsc, kfsc.InnovationsModel, kfsc.identify], ids=lambda o: o.__name__)
def test_docstring_examples_run(obj: object) -> None:
    import doctest

    parser, runner = doctest.DocTestParser(), doctest.DocTestRunner(optionflags=doctest.ELLIPSIS)
    test = parser.get_doctest(obj.__doc__ or "", {}, getattr(obj, "__name__", "doc"), None, 0)
    assert test.examples
    result = runner.run(test)
    assert result.failed == 0
