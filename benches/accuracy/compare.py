#!/usr/bin/env python3
"""Accuracy of the learned one-step predictor: kfsc's routes against nfoursid and statsmodels.

    python3 -m venv .venv && .venv/bin/pip install -r crates/kfsc-py/requirements-test.txt
    .venv/bin/pip install -r benches/accuracy/requirements.txt
    (cd crates/kfsc-py && VIRTUAL_ENV=$PWD/../../.venv ../../.venv/bin/maturin develop --release)
    .venv/bin/python benches/accuracy/compare.py --trials 100 --jobs 2 --docs

Every method learns a model of order n (the true one) from the same seeded simulated
outputs; its one-step predictor, converted to innovations form (A, C, K, R), is scored by the
exact excess output error J_output of kfsc.evaluate against the truth (method.md section 5).
J_output is basis-free: the peers' models carry no O^_f and are aligned by their own
(A, C) (basis "model"), which changes J_state only.

Systems (docs/accuracy.md):
  paper   the paper's 3-state, 1-output innovations model (method.md section 6)
  noise2x4  a 2-output, 4-state noise-form model (A, C, Q, R below)
  arma22  a scalar ARMA(2,2) with poles 0.98, 0.5 and zeros 0.6, -0.3, unit innovation variance

Methods:
  kfsc paper       Algorithm 1's K^, R^, CE filter (noise="algorithm1", refine="none")
  kfsc covariance  covariance route, regular DARE (noise="covariance", refine="none")
  kfsc covariance+pem  covariance route, then PEM refinement (refine="pem")
  kfsc default     the library default: covariance route, PEM when the record holds at least
                   100 counted output values per free parameter and the order is at most one
                   above the one the canonical correlations support (refine="auto")
  nfoursid i=5/10  N4SID (PO-MOESP) with num_block_rows 5 and 10; its (A, C, Q, R, S)
                   converted by the Riccati equation (4). Its SVD is computed with
                   full_matrices=False (identical result, without the T x T factor), which
                   makes it faster than the package as shipped.
  SARIMAX / VARMAX statsmodels MLE of an ARMA(n, n) (scalar) or VARMA(2, 2) (2 outputs, state
                   dimension 4), no trend, converted to the observer canonical innovations form
                   A = [[Phi_1, I, ...], ..., [Phi_r, 0, ...]], C = [I, 0, ...], K_i = Phi_i + Theta_i.

A fit that fails (an exception, or a predictor that is unstable) scores J = inf.
kfsc times are the Python call (kfsc.identify), peers' the fit and the conversion.
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse
import datetime
import json
import math
import pathlib
import platform
import subprocess
import sys
import time
import warnings
import zlib
from multiprocessing import Pool

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[2]
try:
    import kfsc  # type: ignore
except ImportError:
    sys.path.insert(0, str(ROOT / "crates" / "kfsc-py" / "python"))
    import kfsc  # type: ignore

SYSTEMS = {
    "paper": {
        "form": "innovations",
        "A": [[0.8, 1.0, 0.0], [0.0, 0.9, 1.0], [0.0, 0.0, 0.9]],
        "C": [[1.0, 0.0, 0.0]],
        "K": [[1.5320], [0.9401], [0.1923]],
        "R": [[10.6414]],
    },
    "noise2x4": {
        "form": "noise",
        "A": [[0.9, 0.3, 0.0, 0.0], [-0.3, 0.9, 0.0, 0.0], [0.0, 0.0, 0.6, 0.0], [0.0, 0.0, 0.0, -0.7]],
        "C": [[1.0, 0.0, 1.0, 0.5], [0.0, 1.0, 0.5, 1.0]],
        "Q": [[0.2, 0.0, 0.0, 0.0], [0.0, 0.2, 0.0, 0.0], [0.0, 0.0, 0.5, 0.0], [0.0, 0.0, 0.0, 0.3]],
        "R": [[0.5, 0.1], [0.1, 0.8]],
    },
    # (1 - 0.98 L)(1 - 0.5 L) y = (1 - 0.6 L)(1 + 0.3 L) e: phi = (1.48, -0.49), theta = (-0.3, -0.18);
    # observer canonical form, K = phi + theta.
    "arma22": {
        "form": "innovations",
        "A": [[1.48, 1.0], [-0.49, 0.0]],
        "C": [[1.0, 0.0]],
        "K": [[1.18], [-0.67]],
        "R": [[1.0]],
    },
}

METHODS = [
    "kfsc paper",
    "kfsc covariance",
    "kfsc covariance+pem",
    "kfsc default",
    "nfoursid i=5",
    "nfoursid i=10",
    "statsmodels",
]

# The method whose verdict is reported: the library default (IdentifyOptions::with_order).
DEFAULT = "kfsc default"


def truth_models(name):
    s = {k: np.array(v, dtype=float) for k, v in SYSTEMS[name].items() if k != "form"}
    if SYSTEMS[name]["form"] == "noise":
        sim = kfsc.NoiseModel(s["A"], s["C"], s["Q"], s["R"], s.get("S"))
        return sim, sim.to_innovations()
    inn = kfsc.InnovationsModel(s["A"], s["C"], s["K"], s["R"])
    return inn, inn


# --------------------------------------------------------------------------- methods


def fit_kfsc(y, n, noise, refine):
    return kfsc.identify(y, n, past=5, future=5, noise=noise, refine=refine)


def fit_nfoursid(y, n, rows):
    import pandas as pd
    from nfoursid.nfoursid import NFourSID
    from nfoursid.utils import Decomposition, Utils

    def thin(matrix):
        u, s, vh = np.linalg.svd(matrix, full_matrices=False)
        return Decomposition(u, np.diag(s), vh)

    Utils.eigenvalue_decomposition = staticmethod(thin)
    m = y.shape[1]
    cols = [f"y{i}" for i in range(m)]
    nf = NFourSID(pd.DataFrame(y, columns=cols), output_columns=cols, num_block_rows=rows)
    nf.subspace_identification()
    ss, cov = nf.system_identification(rank=n)
    r, s, q = cov[:m, :m], cov[m:, :m], cov[m:, m:]
    return kfsc.NoiseModel(ss.a, ss.c, 0.5 * (q + q.T), 0.5 * (r + r.T), s).to_innovations()


def observer_form(phis, thetas, sigma):
    """ARMA/VARMA coefficient matrices (lists of m x m) to the innovations form."""
    m = sigma.shape[0]
    r = max(len(phis), len(thetas))
    zero = np.zeros((m, m))
    phis = list(phis) + [zero] * (r - len(phis))
    thetas = list(thetas) + [zero] * (r - len(thetas))
    a = np.zeros((m * r, m * r))
    k = np.zeros((m * r, m))
    for i in range(r):
        a[i * m : (i + 1) * m, :m] = phis[i]
        if i + 1 < r:
            a[i * m : (i + 1) * m, (i + 1) * m : (i + 2) * m] = np.eye(m)
        k[i * m : (i + 1) * m] = phis[i] + thetas[i]
    c = np.zeros((m, m * r))
    c[:, :m] = np.eye(m)
    return kfsc.InnovationsModel(a, c, k, 0.5 * (sigma + sigma.T))


def fit_statsmodels(y, n):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        if y.shape[1] == 1:
            from statsmodels.tsa.statespace.sarimax import SARIMAX

            res = SARIMAX(y[:, 0], order=(n, 0, n), trend="n").fit(disp=False)
            phis = [np.array([[v]]) for v in res.arparams]
            thetas = [np.array([[v]]) for v in res.maparams]
            sigma = np.array([[res.params[-1]]])
        else:
            from statsmodels.tsa.statespace.varmax import VARMAX

            m = y.shape[1]
            order = (n // m, n // m)
            res = VARMAX(y, order=order, trend="n").fit(disp=False, maxiter=200)
            phis = list(res.coefficient_matrices_var)
            thetas = list(res.coefficient_matrices_vma)
            sigma = np.array(res.filter_results.state_cov[:m, :m, 0])
    return observer_form(phis, thetas, sigma)


def fit(method, y, n):
    if method == "kfsc paper":
        return fit_kfsc(y, n, "algorithm1", "none")
    if method == "kfsc covariance":
        return fit_kfsc(y, n, "covariance", "none")
    if method == "kfsc covariance+pem":
        return fit_kfsc(y, n, "covariance", "pem")
    if method == "kfsc default":
        return fit_kfsc(y, n, "covariance", "auto")
    if method.startswith("nfoursid"):
        return fit_nfoursid(y, n, int(method.split("=")[1]))
    if method == "statsmodels":
        return fit_statsmodels(y, n)
    raise ValueError(method)


# --------------------------------------------------------------------------- trials


def seed_of(system, samples, trial):
    return zlib.crc32(f"{system}/{samples}/{trial}".encode()) & 0x7FFFFFFF


def run_trial(args):
    system, samples, trial, methods = args
    sim, truth = truth_models(system)
    n = truth.n
    y = sim.simulate(samples, seed_of(system, samples, trial))
    out = {"system": system, "samples": samples, "trial": trial}
    for method in methods:
        t0 = time.perf_counter()
        try:
            model = fit(method, y, n)
            seconds = time.perf_counter() - t0
            j = kfsc.evaluate(truth, kfsc.ce_filter(model))["j_output"]
            extra = {}
            if method.startswith("kfsc") and model.refinement is not None:
                extra = {"iterations": model.refinement["iterations"]}
        except Exception as e:  # a failed fit scores inf, with its reason
            seconds = time.perf_counter() - t0
            j, extra = math.inf, {"error": f"{type(e).__name__}: {e}"[:200]}
        out[method] = {"j": j, "seconds": seconds, **extra}
    return out


# --------------------------------------------------------------------------- report


def stats(values):
    v = np.array(values, dtype=float)
    return float(np.median(v)), float(np.percentile(v, 95)), float(np.max(v))


def fmt(x):
    return "inf" if not math.isfinite(x) else f"{x:.3g}"


def fmt_time(t):
    return f"{t * 1e6:.0f} us" if t < 1e-3 else f"{t * 1e3:.1f} ms" if t < 1 else f"{t:.2f} s"


def table(rows, methods):
    cells = sorted({(r["system"], r["samples"]) for r in rows}, key=lambda c: (list(SYSTEMS).index(c[0]), c[1]))
    lines = ["| system, T | trials | " + " | ".join(methods) + " |", "|---|---|" + "---|" * len(methods)]
    verdicts = []
    for system, samples in cells:
        sel = [r for r in rows if r["system"] == system and r["samples"] == samples]
        line = f"| {system}, {samples} | {len(sel)} |"
        summary = {}
        for method in methods:
            js = [r[method]["j"] for r in sel if method in r]
            ts = [r[method]["seconds"] for r in sel if method in r]
            if not js:
                line += " - |"
                continue
            med, p95, mx = stats(js)
            fails = sum(1 for j in js if not math.isfinite(j))
            summary[method] = (med, p95, mx, float(np.median(ts)))
            line += f" {fmt(med)} / {fmt(p95)} / {fmt(mx)}<br>{fmt_time(float(np.median(ts)))}" + (
                f", {fails} failed" if fails else ""
            ) + " |"
        lines.append(line)
        peers = [m for m in summary if not m.startswith("kfsc")]
        if DEFAULT in summary and peers:
            # Paired: each peer against the default on the trials that peer ran (statsmodels
            # may run on fewer); the default is no worse than the best peer in a statistic
            # when it is no worse than every peer in it.
            ratios = {"median": [], "p95": [], "max": [], "speed": []}
            for peer in peers:
                both = [r for r in sel if peer in r and DEFAULT in r]
                ours = stats([r[DEFAULT]["j"] for r in both])
                theirs = stats([r[peer]["j"] for r in both])
                for key, i in (("median", 0), ("p95", 1), ("max", 2)):
                    ratios[key].append((ours[i] / theirs[i] if theirs[i] > 0 else math.inf, peer))
                if peer.startswith("nfoursid"):
                    t_ours = float(np.median([r[DEFAULT]["seconds"] for r in both]))
                    t_peer = float(np.median([r[peer]["seconds"] for r in both]))
                    ratios["speed"].append((t_peer / t_ours, peer))
            verdicts.append(
                {
                    "cell": f"{system}, {samples}",
                    "median_ratio": max(ratios["median"]),
                    "p95_ratio": max(ratios["p95"]),
                    "max_ratio": max(ratios["max"]),
                    "speedup_vs_nfoursid": min(ratios["speed"]) if ratios["speed"] else None,
                }
            )
    return "\n".join(lines), verdicts


def verdict_table(verdicts):
    lines = [
        f"| cell | {DEFAULT}: median / peer's (target <= 1.05) | p95 / peer's (<= 1) | max / peer's (<= 1) | "
        "nfoursid time / its time (>= 10) |",
        "|---|---|---|---|---|",
    ]
    for v in verdicts:
        ok = lambda x, t: f"{x[0]:.2f} ({x[1]})" + ("" if x[0] <= t else " **behind**")
        sp = v["speedup_vs_nfoursid"]
        lines.append(
            f"| {v['cell']} | {ok(v['median_ratio'], 1.05)} | {ok(v['p95_ratio'], 1.0)} | {ok(v['max_ratio'], 1.0)} | "
            + ("-" if sp is None else f"{sp[0]:.1f}x ({sp[1]})" + ("" if sp[0] >= 10 else " **behind**"))
            + " |"
        )
    return "\n".join(lines)


def figure(rows, methods, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cells = sorted({(r["system"], r["samples"]) for r in rows}, key=lambda c: (list(SYSTEMS).index(c[0]), c[1]))
    systems = [s for s in SYSTEMS if any(c[0] == s for c in cells)]
    lengths = sorted({c[1] for c in cells})
    fig, axes = plt.subplots(len(systems), len(lengths), figsize=(4.2 * len(lengths), 3.2 * len(systems)), squeeze=False)
    for i, system in enumerate(systems):
        for j, samples in enumerate(lengths):
            ax = axes[i][j]
            sel = [r for r in rows if r["system"] == system and r["samples"] == samples]
            data, labels = [], []
            for method in methods:
                js = np.array([r[method]["j"] for r in sel if method in r], dtype=float)
                if js.size == 0:
                    continue
                finite = js[np.isfinite(js)]
                data.append(finite if finite.size else np.array([np.nan]))
                labels.append(method.replace("kfsc ", "kfsc\n").replace("+", "\n+").replace("nfoursid ", "n4sid\n"))
            if data:
                ax.boxplot(data, whis=(5, 95), showfliers=True, flierprops={"markersize": 2})
                ax.set_xticks(range(1, len(labels) + 1), labels, fontsize=5)
            ax.set_yscale("log")
            ax.set_title(f"{system}, T = {samples}", fontsize=9)
            if j == 0:
                ax.set_ylabel("J_output")
    fig.suptitle("J_output per trial (box: quartiles, whiskers: 5-95 %, dots: beyond)", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


BEGIN, END = "<!-- BEGIN GENERATED by benches/accuracy/compare.py -->", "<!-- END GENERATED -->"


def write_docs(doc, tab, verdicts):
    """Replaces the generated region of docs/accuracy.md (the prose around it is kept)."""
    path = ROOT / "docs" / "accuracy.md"
    counts = {}
    for r in doc["rows"]:
        for m in doc["methods"]:
            if m in r:
                counts[m] = counts.get(m, 0) + 1
    trials = ", ".join(f"{m}: {c}" for m, c in counts.items())
    body = "\n".join(
        [
            BEGIN,
            "",
            f"Command: `{doc['command']}` ({doc['date']}, {doc['wall_seconds']:.0f} s wall).",
            "",
            f"Machine: {doc['machine']}.",
            "",
            f"Trials (all cells together): {trials}.",
            "",
            "Each cell: median / 95th percentile / max of J_output, then the median time per fit.",
            "",
            tab,
            "",
            "Verdict for the library default, each ratio against every peer on the trials that",
            "peer ran (the largest ratio shown, with its peer):",
            "",
            verdicts,
            "",
            "![J_output distributions](figures/accuracy.png)",
            "",
            END,
        ]
    )
    text = path.read_text() if path.exists() else f"# Accuracy against the peers\n\n{BEGIN}\n{END}\n"
    head, rest = text.split(BEGIN, 1)
    _, tail = rest.split(END, 1)
    path.write_text(head + body + tail)


def machine():
    def sh(cmd):
        try:
            return subprocess.run(cmd, shell=True, capture_output=True, text=True).stdout.strip()
        except OSError:
            return "?"

    import statsmodels

    try:
        import importlib.metadata as md

        nf = md.version("nfoursid")
    except Exception:
        nf = "?"
    model = sh("lscpu | sed -n 's/^Model name: *//p'")
    return (
        f"{model}, {os.cpu_count()} cores (shared); Python {platform.python_version()}, numpy {np.__version__}, "
        f"statsmodels {statsmodels.__version__}, nfoursid {nf}, kfsc {kfsc.__version__}; BLAS threads "
        f"{os.environ.get('OPENBLAS_NUM_THREADS')}"
    )


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--trials", type=int, default=20, help="trials per (system, T) cell")
    parser.add_argument("--samples", default="500,2000,10000")
    parser.add_argument("--systems", default=",".join(SYSTEMS))
    parser.add_argument("--methods", default=",".join(METHODS))
    parser.add_argument(
        "--statsmodels-trials",
        type=int,
        default=None,
        help="trials per cell for the (slow) statsmodels peer (default: --trials)",
    )
    parser.add_argument(
        "--varmax-trials",
        type=int,
        default=None,
        help="trials per cell for VARMAX (the 2-output statsmodels peer; default: --statsmodels-trials)",
    )
    parser.add_argument("--jobs", type=int, default=1, help="worker processes")
    parser.add_argument("--results", default=str(ROOT / "benches" / "accuracy" / "results.json"))
    parser.add_argument("--report-only", action="store_true", help="redraw table and figure from --results")
    parser.add_argument(
        "--update",
        default=None,
        help="comma-separated methods to recompute on the trials of --results (same seeds, same data), "
        "on the systems of --systems; the other methods' results are kept",
    )
    parser.add_argument(
        "--update-trials",
        type=int,
        default=None,
        help="with --update: only the trials numbered below this (e.g. to extend a slow peer to more trials)",
    )
    parser.add_argument("--docs", action="store_true", help="write docs/accuracy.md and its figure")
    args = parser.parse_args()
    methods = args.methods.split(",")
    results = pathlib.Path(args.results)
    if args.report_only:
        doc = json.loads(results.read_text())
    elif args.update:
        doc = json.loads(results.read_text())
        redo = args.update.split(",")
        systems = set(args.systems.split(","))
        limit = args.update_trials if args.update_trials is not None else math.inf
        work = [
            (r["system"], r["samples"], r["trial"], redo)
            for r in doc["rows"]
            if r["system"] in systems and r["trial"] < limit
        ]
        start = time.time()
        with Pool(args.jobs) as pool:
            fresh = {(r["system"], r["samples"], r["trial"]): r for r in pool.imap_unordered(run_trial, work)}
        for r in doc["rows"]:
            if (r["system"], r["samples"], r["trial"]) in fresh:
                r.update({m: v for m, v in fresh[(r["system"], r["samples"], r["trial"])].items() if m in redo})
        doc["methods"] = [m for m in doc["methods"]] + [m for m in redo if m not in doc["methods"]]
        only = "" if systems == set(SYSTEMS) else f" --systems {args.systems}"
        if args.update_trials is not None:
            only += f" --update-trials {args.update_trials}"
        doc["command"] += f"; then --update {args.update}{only} ({datetime.datetime.now(datetime.timezone.utc).isoformat(timespec='seconds')}, {time.time() - start:.0f} s)"
        results.write_text(json.dumps(doc, indent=1) + "\n")
    else:
        sm_trials = args.statsmodels_trials if args.statsmodels_trials is not None else args.trials
        varmax_trials = args.varmax_trials if args.varmax_trials is not None else sm_trials
        work = []
        for system in args.systems.split(","):
            cap = varmax_trials if len(SYSTEMS[system]["C"]) > 1 else sm_trials
            for samples in [int(s) for s in args.samples.split(",")]:
                for trial in range(args.trials):
                    ms = [m for m in methods if m != "statsmodels" or trial < cap]
                    work.append((system, samples, trial, ms))
        work.sort(key=lambda w: -(w[1] * (10 if "statsmodels" in w[3] else 1)))
        start = time.time()
        rows = []
        with Pool(args.jobs) as pool:
            for i, row in enumerate(pool.imap_unordered(run_trial, work)):
                rows.append(row)
                if (i + 1) % 20 == 0:
                    print(f"  {i + 1}/{len(work)} trials, {time.time() - start:.0f} s", file=sys.stderr)
                    partial = pathlib.Path(str(results) + ".partial")
                    partial.write_text(json.dumps({"methods": methods, "rows": rows}) + "\n")
        rows.sort(key=lambda r: (r["system"], r["samples"], r["trial"]))
        doc = {
            "date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
            "machine": machine(),
            "command": " ".join(["benches/accuracy/compare.py", *sys.argv[1:]]),
            "wall_seconds": time.time() - start,
            "methods": methods,
            "rows": rows,
        }
        results.write_text(json.dumps(doc, indent=1) + "\n")
        pathlib.Path(str(results) + ".partial").unlink(missing_ok=True)
    tab, verdicts = table(doc["rows"], doc["methods"])
    print(tab)
    print()
    print(verdict_table(verdicts))
    if args.docs:
        fig_path = ROOT / "docs" / "figures" / "accuracy.png"
        figure(doc["rows"], doc["methods"], fig_path)
        write_docs(doc, tab, verdict_table(verdicts))
        print(f"wrote {fig_path} and docs/accuracy.md", file=sys.stderr)


if __name__ == "__main__":
    main()
