#!/usr/bin/env python3
"""PEM against the covariance route on random high-order systems (docs/accuracy.md, "Outside
the benchmark: random high-order systems").

    .venv/bin/python benches/accuracy/high_order_study.py
    .venv/bin/python benches/accuracy/high_order_study.py --orders

System `s` of a cell (n states, m outputs) is drawn with numpy's default_rng(100 + s): `A`
Gaussian scaled to spectral radius 0.9, `C` Gaussian, `Q = 0.2 G G' / n + 0.05 I` (G
Gaussian), `R = I`, `S = 0`, converted to innovations form; its record (T samples) is
simulated with seed `s`. Each record is identified with `past = future = p` by the covariance
route alone (refine="none") and refined by PEM (refine="pem"), at the true order and at the
order chosen by `order="auto"`; every filter is scored by the exact J_output against the truth.

`--orders`: how often `order="auto"` (defaults p = f = 5) chooses each order on the accuracy
benchmark's systems, 100 fresh trials per cell (seeds 15_000_000 + i, off every other study's).
"""

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import collections
import pathlib
import sys

import numpy as np

import kfsc

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
import compare  # noqa: E402  (the benchmark's systems)

CELLS = [(10, 2, 10, 5000), (12, 6, 15, 3000), (20, 4, 10, 5000), (30, 2, 20, 20000)]
SYSTEMS = 8


def system(n, m, s):
    rng = np.random.default_rng(100 + s)
    a = rng.standard_normal((n, n))
    a *= 0.9 / max(abs(np.linalg.eigvals(a)))
    c = rng.standard_normal((m, n))
    g = rng.standard_normal((n, n))
    q = 0.2 * g @ g.T / n + 0.05 * np.eye(n)
    return kfsc.NoiseModel(a, c, q, np.eye(m)).to_innovations()


def chosen_orders():
    print("| system, T | true order | order = \"auto\" chose (trials of 100) |")
    print("|---|---|---|")
    for name in ("paper", "noise2x4", "arma22"):
        sim, truth = compare.truth_models(name)
        for samples in (700, 1000, 2000, 10000):
            chosen = collections.Counter()
            for trial in range(100):
                y = sim.simulate(samples, 15_000_000 + trial)
                chosen[np.asarray(kfsc.identify(y, "auto", refine="none").A).shape[0]] += 1
            counts = ", ".join(f"{k}: {v}" for k, v in sorted(chosen.items()))
            print(f"| {name}, {samples} | {truth.n} | {counts} |", flush=True)


def main():
    if "--orders" in sys.argv[1:]:
        return chosen_orders()
    print("| n, m, p, T | order | covariance route: median J | PEM: median J | PEM / route, per system | PEM better |")
    print("|---|---|---|---|---|---|")
    for n, m, p, samples in CELLS:
        for order in (n, "auto"):
            j = {"none": [], "pem": []}
            orders = []
            for s in range(SYSTEMS):
                truth = system(n, m, s)
                y = truth.simulate(samples, seed=s)
                for refine in j:
                    model = kfsc.identify(y, order, past=p, future=p, refine=refine)
                    j[refine].append(kfsc.evaluate(truth, kfsc.ce_filter(model))["j_output"])
                orders.append(np.asarray(model.A).shape[0])
            a, b = np.array(j["none"]), np.array(j["pem"])
            label = f"true ({n})" if order == n else f"auto ({min(orders)}-{max(orders)})"
            ratios = " ".join(f"{x:.2f}" for x in b / a)
            print(
                f"| {n}, {m}, {p}, {samples} | {label} | {np.median(a):.3f} | {np.median(b):.3f} | {ratios} | "
                f"{int((b < a).sum())} of {SYSTEMS} |",
                flush=True,
            )


if __name__ == "__main__":
    main()
