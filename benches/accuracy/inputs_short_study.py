#!/usr/bin/env python3
"""PEM with measured inputs on short records: why refine = "auto" always refines with inputs.

Fresh seeds 9_000_000 + i (off every other study's and the benchmark's), 300 trials per cell,
white unit input drawn from the same seed; the SISO (n = 3, D = 0.4) and 2x2 (n = 3, with
feedthrough) systems of tests/pem_inputs.rs and docs/inputs.md; kfsc's defaults otherwise
(p = f = 5, covariance route, D estimated). Each cell prints the counted output values per
free parameter N m / d (d = 2 n m + n m_u + m m_u), the median / p95 / max of the CE filter's
exact J_output (white-input formula) without and with PEM, their ratios and how often PEM is
the better. A trial whose identification fails for either is left out and counted.

    .venv/bin/python benches/accuracy/inputs_short_study.py
"""

import numpy as np

import kfsc

SISO = kfsc.InnovationsModel(
    [[0.8, 0.2, 0], [0, -0.5, 0], [0, 0, 0.3]], [[1, 1, 1]], [[0.5], [-0.3], [0.1]], [[1.0]],
    B=[[1], [1], [1]], D=[[0.4]],
)
MIMO = kfsc.InnovationsModel(
    [[0.7, 0.2, 0], [0, -0.5, 0.3], [0, 0, 0.3]], [[1, 0, 1], [0, 1, 0.5]],
    [[0.4, 0.1], [0, 0.3], [0.2, 0]], [[1, 0.2], [0.2, 0.5]],
    B=[[1, 0], [0.5, 1], [-1, 0.3]], D=[[0.4, 0], [0.1, -0.2]],
)


def stats(v):
    return np.median(v), np.percentile(v, 95), v.max()


def main():
    for name, truth in [("siso", SISO), ("2x2", MIMO)]:
        n, m, mu = truth.n, truth.m, truth.B.shape[1]
        d = 2 * n * m + n * mu + m * mu
        for samples in [100, 150, 250, 500]:
            j_none, j_pem, fails = [], [], 0
            for trial in range(300):
                seed = 9_000_000 + trial
                u = np.random.default_rng(seed).standard_normal((samples, mu))
                y = truth.simulate(samples, seed=seed, u=u)
                try:
                    js = [
                        kfsc.evaluate(
                            truth, kfsc.ce_filter(kfsc.identify(y, n, u=u, refine=r)), input_covariance=np.eye(mu)
                        )["j_output"]
                        for r in ("none", "pem")
                    ]
                except ValueError:
                    fails += 1
                    continue
                j_none.append(js[0])
                j_pem.append(js[1])
            a, b = stats(np.array(j_none)), stats(np.array(j_pem))
            better = np.mean(np.array(j_pem) < np.array(j_none))
            print(
                f"{name} T={samples} Nm/d={(samples - 5) * m / d:.0f}: none {a[0]:.4f} / {a[1]:.4f} / {a[2]:.4f}, "
                f"pem {b[0]:.4f} / {b[1]:.4f} / {b[2]:.4f}, ratio {b[0] / a[0]:.3f} / {b[1] / a[1]:.3f} / "
                f"{b[2] / a[2]:.3f}, pem better in {100 * better:.0f} %, {fails} failed"
            )


if __name__ == "__main__":
    main()
