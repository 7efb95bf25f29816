#!/usr/bin/env python3
"""How each stage's time grows with the problem's sizes (docs/performance.md, "Scaling").

    .venv/bin/python benches/peers/scaling.py [--quick] [--out docs/figures/scaling.svg]

Times the core routines in Rust through the Python extension (`kfsc._kfsc._core_time`, the
routine alone on converted arguments, no binding overhead) on seeded random systems:

  identify   against T (m = 1, p = f = 10), against m (T = 1e5, p = f = 10), and against
             the horizons p = f (T = 1e5, m = 1; the order n is at most m f)
  dare       against n (m = 1 and m = n / 10 rounded up), the certainty-equivalent equation
  robust     the design of problem (7) against n (m = 1, T_h = 30), m (n = 10, T_h = 30)
             and T_h (n = 3 and n = 10, m = 1)
  evaluate   exact J of the CE filter against n, and of the FIR filter against T_h

and writes a four-panel figure (log-log, one line per sweep, with the fitted exponent in
each label) and a table of the times on stdout. Systems: `A` Gaussian scaled to spectral
radius 0.9, `C` Gaussian, `K` Gaussian scaled until `rho(A - K C) <= 0.95`, `R = I`; every
draw seeded.
"""

from __future__ import annotations

import argparse
import math
import pathlib
import sys

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[2]
try:
    import kfsc
except ImportError:
    sys.path.insert(0, str(ROOT / "crates" / "kfsc-py" / "python"))
    import kfsc


def system(n: int, m: int, seed: int) -> kfsc.InnovationsModel:
    rng = np.random.default_rng(seed)
    a = rng.standard_normal((n, n))
    a *= 0.9 / max(abs(np.linalg.eigvals(a)))
    c = rng.standard_normal((m, n))
    k = rng.standard_normal((n, m))
    # rho(A - s K C) tends to rho(A) = 0.9 as s -> 0: stop at 0.95.
    scale = 1.0
    while max(abs(np.linalg.eigvals(a - scale * k @ c))) > 0.95:
        scale *= 0.7
    return kfsc.InnovationsModel(a, c, scale * k, np.eye(m))


def seconds(routine: str, args: tuple, budget: float) -> float:
    once = kfsc._kfsc._core_time(routine, args, 1)
    reps = max(1, min(10_000, int(budget / max(once, 1e-7))))
    return min(kfsc._kfsc._core_time(routine, args, reps) for _ in range(3))


def slope(xs, ts) -> float:
    lx, lt = np.log(np.asarray(xs, float)), np.log(np.asarray(ts, float))
    return float(np.polyfit(lx, lt, 1)[0])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help="smaller sizes and budgets")
    parser.add_argument("--out", default=str(ROOT / "docs" / "figures" / "scaling.svg"))
    args = parser.parse_args()
    budget = 0.05 if args.quick else 0.2
    sweeps: dict[str, list[tuple[str, list, list]]] = {"identify": [], "dare": [], "robust design": [], "evaluate": []}

    def sweep(panel: str, label: str, xs, make):
        times = []
        for x in xs:
            routine, call_args = make(x)
            times.append(seconds(routine, call_args, budget))
            print(f"  {panel:14s} {label:28s} x = {x:>8}: {times[-1] * 1e6:12.1f} us", file=sys.stderr)
        sweeps[panel].append((label, list(xs), times))

    # identify
    base = system(3, 1, 1).simulate(1_000_000, seed=1)
    ts = [10_000, 100_000, 1_000_000] if not args.quick else [10_000, 100_000]
    sweep("identify", "against T (m=1, p=f=10)", ts, lambda t: ("identify", (np.ascontiguousarray(base[:t]), 3, 10, 10)))
    ms = [1, 2, 5, 10] if not args.quick else [1, 2, 5]
    ys = {m: system(max(3, m), m, 2).simulate(100_000, seed=2) for m in ms}
    sweep("identify", "against m (T=1e5, p=f=10)", ms, lambda m: ("identify", (ys[m], max(3, m), 10, 10)))
    hs = [5, 10, 20, 40]
    y1 = system(3, 1, 3).simulate(100_000, seed=3)
    sweep("identify", "against p=f (T=1e5, m=1)", hs, lambda h: ("identify", (y1, 3, h, h)))

    # dare: the CE equation Q = K R K', S = K R of an identified-looking model.
    ns = [3, 10, 30, 100] if not args.quick else [3, 10, 30]

    def dare_args(n, m):
        s = system(n, m, 4)
        k, r = s.K, s.R
        return ("dare", (s.A, s.C, k @ r @ k.T + 1e-3 * np.eye(n), r, k @ r))

    sweep("dare", "against n (m=1)", ns, lambda n: dare_args(n, 1))
    sweep("dare", "against n (m=ceil(n/10))", ns, lambda n: dare_args(n, math.ceil(n / 10)))

    # robust design (problem (7)), default options (structured solver, T_h = 30).
    # With one output the terminal constraint needs T_h >= n (the observability index), so
    # the T_h = 30 sweep stops at n = 30; n = 100 is designed with m = 10 outputs.
    robust_ns = [n for n in ns if n <= 30]
    sweep("robust design", "against n (m=1, T_h=30)", robust_ns, lambda n: ("robust_filter", (system(n, 1, 5),)))
    if 100 in ns:
        sweep("robust design", "n=100 (m=10, T_h=30)", [100], lambda n: ("robust_filter", (system(n, 10, 5),)))
    sweep("robust design", "against m (n=10, T_h=30)", [1, 2, 5, 10], lambda m: ("robust_filter", (system(10, m, 6),)))
    # T_h through the filter's own evaluation below; the design's horizon is an option of
    # the public function, timed here through it.
    # evaluate
    truth = {n: system(n, 1, 7) for n in ns}
    ce = {n: kfsc.ce_filter(truth[n]) for n in ns}
    sweep("evaluate", "CE filter against n (m=1)", ns, lambda n: ("evaluate", (truth[n], ce[n])))
    th = [10, 30, 100, 300] if not args.quick else [10, 30, 100]
    t3 = system(3, 1, 8)
    fir = {h: kfsc.robust_filter(t3, horizon=h) for h in th}
    sweep("evaluate", "FIR filter against T_h (n=3)", th, lambda h: ("evaluate", (t3, fir[h])))

    import time

    design_times = []
    for h in th:
        kfsc.robust_filter(t3, horizon=h)
        start, reps = time.perf_counter(), 0
        while time.perf_counter() - start < budget or reps < 3:
            kfsc.robust_filter(t3, horizon=h)
            reps += 1
        design_times.append((time.perf_counter() - start) / reps)
        print(f"  robust design  against T_h (n=3, m=1)       x = {h:>8}: {design_times[-1] * 1e6:12.1f} us", file=sys.stderr)
    sweeps["robust design"].append(("against T_h (n=3, m=1; Python call)", th, design_times))

    print("| stage | sweep | sizes | times | fitted exponent |")
    print("|---|---|---|---|---|")
    for panel, lines in sweeps.items():
        for label, xs, times in lines:
            fmt = ", ".join(f"{t * 1e3:.3g} ms" if t >= 1e-3 else f"{t * 1e6:.3g} us" for t in times)
            print(f"| {panel} | {label} | {', '.join(map(str, xs))} | {fmt} | {slope(xs, times):.2f} |")

    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        print("matplotlib not installed: no figure", file=sys.stderr)
        return
    fig, axes = plt.subplots(1, 4, figsize=(18, 4.6))
    for ax, (panel, lines) in zip(axes, sweeps.items()):
        for label, xs, times in lines:
            ax.loglog(xs, times, "o-", label=f"{label}: slope {slope(xs, times):.2f}")
        ax.set_title(panel)
        ax.set_xlabel("size (see legend)")
        ax.set_ylabel("seconds per call")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
    fig.suptitle("kfsc: time of each stage against n, m, T, p = f and T_h (Rust, one core)")
    fig.tight_layout()
    out = pathlib.Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)
    print(f"wrote {out}", file=sys.stderr)


if __name__ == "__main__":
    main()
