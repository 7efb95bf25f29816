#!/usr/bin/env python3
"""Output balancing (docs/method-notes.md, "Output balancing"): noise2x4 with its outputs in
units `1 : s`, identified with the outputs as given and balanced, each estimate judged
against the truth in three metrics.

    .venv/bin/python benches/accuracy/units_study.py --samples 500 --trials 200 --refine auto --units 0.01,100
    .venv/bin/python benches/accuracy/units_study.py --inputs --samples 500 --trials 100 --units 0.001,1000

`--inputs`: the 2-output, 2-input, 3-state system of docs/inputs.md (`mimo_with_inputs` of
the core's test systems, with `D`) driven by a white unit input (seeded by the same
namespace with "-u"), identified with `u`; scored with the input covariance `I`.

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


def transformed_with_inputs(model, m):
    """`transformed`, with `B` and `D` (`D` to the units `m y`)."""
    base = transformed(model, m)
    return kfsc.InnovationsModel(base.A, base.C, base.K, base.R, np.asarray(model.B), m @ np.asarray(model.D))


def j_output(truth, model, m, inputs=False):
    """Exact J_output of `model`'s CE filter against `truth`, both in the units `m y`."""
    if inputs:
        filt = kfsc.ce_filter(transformed_with_inputs(model, m))
        return kfsc.evaluate(transformed_with_inputs(truth, m), filt, input_covariance=np.eye(2))["j_output"]
    return kfsc.evaluate(transformed(truth, m), kfsc.ce_filter(transformed(model, m)))["j_output"]


def mimo_with_inputs():
    """The core's `test_systems::mimo_with_inputs(true)`."""
    return kfsc.InnovationsModel(
        [[0.7, 0.2, 0.0], [0.0, -0.5, 0.3], [0.0, 0.0, 0.3]],
        [[1.0, 0.0, 1.0], [0.0, 1.0, 0.5]],
        [[0.4, 0.1], [0.0, 0.3], [0.2, 0.0]],
        [[1.0, 0.2], [0.2, 0.5]],
        B=[[1.0, 0.0], [0.5, 1.0], [-1.0, 0.3]],
        D=[[0.4, 0.0], [0.1, -0.2]],
    )


def fmt(v):
    return f"{np.median(v):.4g} / {np.quantile(v, 0.95):.4g} / {np.max(v):.4g}"


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--samples", type=int, default=500)
    ap.add_argument("--trials", type=int, default=200)
    ap.add_argument("--refine", default="auto", choices=["auto", "pem", "none"])
    ap.add_argument("--units", default="0.01,100", help="comma-separated s: output 2 in units s times output 1's")
    ap.add_argument("--inputs", action="store_true", help="the 2x2 system with a measured white input")
    a = ap.parse_args()
    if a.inputs:
        sim = truth = mimo_with_inputs()
    else:
        sim, truth = compare.truth_models("noise2x4")
    white = np.linalg.inv(np.linalg.cholesky(np.asarray(truth.R)))
    for s in (float(x) for x in a.units.split(",")):
        d = np.diag([1.0, s])
        scores, steps, factors = [], [], set()
        for t in range(a.trials):
            seed = zlib.crc32(f"units/{a.samples}/{t}".encode()) & 0x7FFFFFFF
            u = None
            if a.inputs:
                u = np.random.default_rng(zlib.crc32(f"units-u/{a.samples}/{t}".encode())).standard_normal((a.samples, 2))
            y = sim.simulate(a.samples, seed, u=u) @ d if a.inputs else sim.simulate(a.samples, seed) @ d
            row, row_steps = [], []
            for balance in (False, True):
                fit = kfsc.identify(y, truth.n, refine=a.refine, balance_outputs=balance, u=u)
                if balance:
                    factors.add(tuple(fit.output_scales or ()))
                if a.inputs:
                    comparable = transformed_with_inputs(fit.model, np.linalg.inv(d))
                else:
                    comparable = transformed(fit.model, np.linalg.inv(d))
                row += [j_output(truth, comparable, m, a.inputs) for m in (np.eye(2), d, white)]
                row_steps.append(fit.refinement["iterations"] if fit.refinement else 0)
            scores.append(row)
            steps.append(row_steps)
        r, st = np.array(scores), np.array(steps)
        system = "mimo_with_inputs" if a.inputs else "noise2x4"
        print(f"{system} T={a.samples} refine={a.refine} s={s:g} ({a.trials} trials; balanced by {sorted(factors)}):")
        for i, name in enumerate(("comparable units", "user's units", "unit-free")):
            print(f"  {name:17s} as given {fmt(r[:, i])}   balanced {fmt(r[:, 3 + i])}")
        print(f"  PEM steps (mean)  as given {st[:, 0].mean():.1f}   balanced {st[:, 1].mean():.1f}")


if __name__ == "__main__":
    main()
