#!/usr/bin/env python3
"""Output balancing (docs/method-notes.md, "Output balancing"): noise2x4 with its outputs in
units `1 : s`, identified with the outputs as given and balanced, each estimate judged
against the truth in three metrics.

    .venv/bin/python benches/accuracy/units_study.py --samples 500 --trials 200 --refine none --units 0.01,100

Per trial (seed crc32("units/T/trial"), a namespace no other study uses), for each `s`:
`kfsc.identify(y * [1, s], 4, refine=..., balance_outputs=False / True)`, the model mapped
back to the comparable units and scored by the exact `J_output` of its CE filter
(`kfsc.evaluate`) in the comparable units (the simulated ones), in the user's units
(`1 : s`), and in the unit-free whitened units (`tr(R^{-1} E)`, `R` the true innovation
covariance). Prints median / p95 / max of each and the mean accepted PEM steps.
"""

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse
import pathlib
import sys
import zlib

import numpy as np

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
import compare  # noqa: E402  (systems)

kfsc = compare.kfsc


def transformed(model, m):
    """The innovations model of `m y` from that of `y`."""
    a, c, k, r = (np.asarray(x) for x in (model.A, model.C, model.K, model.R))
    return kfsc.InnovationsModel(a, m @ c, k @ np.linalg.inv(m), m @ r @ m.T)


def j_output(truth, model, m):
    """Exact J_output of `model`'s CE filter against `truth`, both in the units `m y`."""
    return kfsc.evaluate(transformed(truth, m), kfsc.ce_filter(transformed(model, m)))["j_output"]


def fmt(v):
    return f"{np.median(v):.4g} / {np.quantile(v, 0.95):.4g} / {np.max(v):.4g}"


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--samples", type=int, default=500)
    ap.add_argument("--trials", type=int, default=200)
    ap.add_argument("--refine", default="auto", choices=["auto", "pem", "none"])
    ap.add_argument("--units", default="0.01,100", help="comma-separated s: output 2 in units s times output 1's")
    a = ap.parse_args()
    sim, truth = compare.truth_models("noise2x4")
    white = np.linalg.inv(np.linalg.cholesky(np.asarray(truth.R)))
    for s in (float(x) for x in a.units.split(",")):
        d = np.diag([1.0, s])
        scores, steps, factors = [], [], set()
        for t in range(a.trials):
            seed = zlib.crc32(f"units/{a.samples}/{t}".encode()) & 0x7FFFFFFF
            y = sim.simulate(a.samples, seed) @ d
            row, row_steps = [], []
            for balance in (False, True):
                fit = kfsc.identify(y, truth.n, refine=a.refine, balance_outputs=balance)
                if balance:
                    factors.add(tuple(fit.output_scales or ()))
                comparable = transformed(fit.model, np.linalg.inv(d))
                row += [j_output(truth, comparable, m) for m in (np.eye(2), d, white)]
                row_steps.append(fit.refinement["iterations"] if fit.refinement else 0)
            scores.append(row)
            steps.append(row_steps)
        r, st = np.array(scores), np.array(steps)
        print(f"noise2x4 T={a.samples} refine={a.refine} s={s:g} ({a.trials} trials; balanced by {sorted(factors)}):")
        for i, name in enumerate(("comparable units", "user's units", "unit-free")):
            print(f"  {name:17s} as given {fmt(r[:, i])}   balanced {fmt(r[:, 3 + i])}")
        print(f"  PEM steps (mean)  as given {st[:, 0].mean():.1f}   balanced {st[:, 1].mean():.1f}")


if __name__ == "__main__":
    main()
