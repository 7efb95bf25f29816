"""Shared fixtures: the paper's system and the reference data in tests/data/."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import kfsc

DATA = Path(__file__).resolve().parent.parent.parent.parent / "tests" / "data"

PAPER = {
    "A": [[0.8, 1.0, 0.0], [0.0, 0.9, 1.0], [0.0, 0.0, 0.9]],
    "C": [[1.0, 0.0, 0.0]],
    "K": [[1.5320], [0.9401], [0.1923]],
    "R": [[10.6414]],
}


@pytest.fixture(scope="session")
def paper() -> kfsc.InnovationsModel:
    """The paper's true system (Sec. 6) in innovations form."""
    return kfsc.InnovationsModel(**PAPER)


@pytest.fixture(scope="session")
def paper_y(paper: kfsc.InnovationsModel) -> np.ndarray:
    return paper.simulate(3000, seed=7)


@pytest.fixture(scope="session")
def paper_id(paper_y: np.ndarray) -> kfsc.IdentifiedModel:
    return kfsc.identify(paper_y, order=3)


def markov(a: np.ndarray, c: np.ndarray, k: np.ndarray, count: int = 10) -> np.ndarray:
    """C A^i K for i = 0 .. count-1, shape (count, m, m): basis-free."""
    out = []
    ak = np.array(k, dtype=float)
    for _ in range(count):
        out.append(c @ ak)
        ak = a @ ak
    return np.array(out)
