"""Writes the larger benchmark systems benches/data/sys10.json and sys50.json.

Run once (their output is checked in); the benches and compare.py only read the files.
Each is a noise-form system {"system": {"A", "C", "Q", "R"}} in the spec's row-major
layout: A a seeded Gaussian matrix scaled to spectral radius 0.9, C Gaussian,
Q = 0.1 I + B B' with B of two columns, R = I.
"""

import json
import pathlib

import numpy as np

OUT = pathlib.Path(__file__).resolve().parent.parent / "data"


def system(n, m, seed):
    rng = np.random.default_rng(seed)
    a = rng.standard_normal((n, n))
    a *= 0.9 / max(abs(np.linalg.eigvals(a)))
    c = rng.standard_normal((m, n))
    b = 0.5 * rng.standard_normal((n, 2))
    q = 0.1 * np.eye(n) + b @ b.T
    q = 0.5 * (q + q.T)
    r = np.eye(m)
    rows = lambda x: [[float(v) for v in row] for row in x]
    return {"system": {"A": rows(a), "C": rows(c), "Q": rows(q), "R": rows(r)}}


if __name__ == "__main__":
    OUT.mkdir(exist_ok=True)
    for n, m, seed in [(10, 2, 10), (50, 5, 50)]:
        path = OUT / f"sys{n}.json"
        path.write_text(json.dumps(system(n, m, seed)) + "\n")
        print(f"wrote {path}")
