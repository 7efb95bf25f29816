#!/usr/bin/env python3
"""PEM against the covariance route on random high-order systems (docs/accuracy.md, "Outside
the benchmark: random systems").

    .venv/bin/python benches/accuracy/high_order_study.py
    .venv/bin/python benches/accuracy/high_order_study.py --orders
    .venv/bin/python benches/accuracy/high_order_study.py --shapes
    .venv/bin/python benches/accuracy/high_order_study.py --mle

System `s` of a cell (n states, m outputs) is drawn with numpy's default_rng(100 + s): `A`
Gaussian scaled to spectral radius 0.9, `C` Gaussian, `Q = 0.2 G G' / n + 0.05 I` (G
Gaussian), `R = I`, `S = 0`, converted to innovations form; its record (T samples) is
simulated with seed `s`. Each record is identified with `past = future = p` by the covariance
route alone (refine="none") and refined by PEM (refine="pem"), at the true order and at the
order chosen by `order="auto"`; every filter is scored by the exact J_output against the truth.

`--orders`: how often `order="auto"` (defaults p = f = 5) chooses each order on the accuracy
benchmark's systems, 100 fresh trials per cell (seeds 15_000_000 + i, off every other study's).

`--shapes`: ten shapes (n, m) of random system, 10 systems each (default_rng(1100 + s),
record seed s), T such that the record holds 200 counted output values per parameter at the
true order, p = max(5, ceil(2n/m) + 1): median J_output of the covariance route, of PEM and
of the candidate rule "refine only if n <= a + 1" (a the order of order="auto").

`--memory`: per record of `--shapes` and of 30 fresh trials (seeds 16_000_000 + i) of each
benchmark system at the same 200 values per parameter, both routes' J_output and the
covariance estimate's predictor memory rho(A^ - K^ C^) and singular values, as JSON lines.

`--memory-summary FILE`: the table of docs/accuracy.md ("The predictor's memory is not the
statistic") from `--memory`'s JSON lines: per band of rho(A^ - K^ C^), the records and the
median PEM / route ratio (PEM better in), for the random systems and the benchmark's; the
correlation of log(PEM / route) with rho; the ratio by quarter of z = sigma_n sqrt(N).

`--rule`: the rule "refine only if n <= a + 1" of `refine = "auto"` (a the order of
order="auto"; candidate of `--shapes`, adopted 2026-12-24) on fresh seeds, as JSON lines: the
ten shapes with 30 fresh systems each (default_rng(5100 + s), record seed 17_000_000 + s),
and the benchmark's systems at lengths where the count of `refine = "auto"` refines (200
fresh trials per cell, seeds 18_000_000 + i); per record both routes' J_output, the order
`a` and the default's J_output and decision. `--rule-summary FILE` tabulates them and
checks that the default is the rule on every record.

`--rule-inputs`: why the order test is not made with measured inputs. The ten shapes with
one white unit input, 10 systems each (`system_with_input`: the random system from
default_rng(7000 + s), then a Gaussian B from the same stream, D = 0), T at 200 counted output values per
parameter (d = 2 n m + n + m), input and noise from seed 19_000_000 + s: median J_output of
the covariance route, of PEM and of the rule, how often the rule would refine and how often
PEM is the better.

`--mle`: the first shape (4 states, 1 output, T = 1609) against statsmodels' SARIMAX(4, 0, 4)
exact maximum likelihood (benches/accuracy/compare.py's conversion), per system.
"""

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import collections
import math
import pathlib
import sys

import numpy as np

import kfsc

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
import compare  # noqa: E402  (the benchmark's systems)

CELLS = [(10, 2, 10, 5000), (12, 6, 15, 3000), (20, 4, 10, 5000), (30, 2, 20, 20000)]
SYSTEMS = 8


def system(n, m, s):
    return random_system(n, m, np.random.default_rng(100 + s))


def random_system(n, m, rng):
    a = rng.standard_normal((n, n))
    a *= 0.9 / max(abs(np.linalg.eigvals(a)))
    c = rng.standard_normal((m, n))
    g = rng.standard_normal((n, n))
    q = 0.2 * g @ g.T / n + 0.05 * np.eye(n)
    return kfsc.NoiseModel(a, c, q, np.eye(m)).to_innovations()


def system_with_input(n, m, seed):
    """`random_system` from default_rng(seed), then a Gaussian B (n x 1) from the same stream, D = 0."""
    rng = np.random.default_rng(seed)
    inn = random_system(n, m, rng)
    return kfsc.InnovationsModel(inn.A, inn.C, inn.K, inn.R, B=rng.standard_normal((n, 1)), D=np.zeros((m, 1)))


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


SHAPES = [(4, 1), (6, 1), (6, 2), (8, 2), (8, 4), (10, 3), (6, 6), (12, 6), (16, 8), (4, 4)]


def shape_record(n, m, s, system_seed=1000, record_seed=0):
    """System s of a shape (`system(n, m, system_seed + s)`, so default_rng(100 + system_seed + s))
    and its record (seed record_seed + s)."""
    p = max(5, math.ceil(2 * n / m) + 1)
    samples = 200 * 2 * n + p  # N m / d = 200 at the true order, d = 2 n m
    truth = system(n, m, system_seed + s)
    return truth, truth.simulate(samples, seed=record_seed + s), p, samples


def j_of(truth, y, order, p, refine):
    return kfsc.evaluate(truth, kfsc.ce_filter(kfsc.identify(y, order, past=p, future=p, refine=refine)))["j_output"]


def shape_table_header(refines):
    print(f"| n, m | T | covariance route | PEM | rule n <= a + 1 ({refines}) | PEM better |")
    print("|---|---|---|---|---|---|")


def shape_table_row(n, m, samples, records):
    """One shape's row from its records' (J of the route, J of PEM, order a of order="auto")."""
    j0, j1, a = (np.array(x) for x in zip(*records))
    on = n <= a + 1
    print(
        f"| {n}, {m} | {samples} | {np.median(j0):.3f} | {np.median(j1):.3f} | "
        f"{np.median(np.where(on, j1, j0)):.3f} ({int(on.sum())} of {len(records)}) | {int((j1 < j0).sum())} of "
        f"{len(records)} |",
        flush=True,
    )


def shapes():
    shape_table_header("refines in")
    for n, m in SHAPES:
        records = []
        for s in range(10):
            truth, y, p, samples = shape_record(n, m, s)
            a = np.asarray(kfsc.identify(y, "auto", past=p, future=p, refine="none").A).shape[0]
            records.append((j_of(truth, y, n, p, "none"), j_of(truth, y, n, p, "pem"), a))
        shape_table_row(n, m, samples, records)


def rule_row(label, truth, y, n, p):
    """Both routes on one record and the order a of order="auto" (same p, f)."""
    a = np.asarray(kfsc.identify(y, "auto", past=p, future=p, refine="none").A).shape[0]
    auto = kfsc.identify(y, n, past=p, future=p)
    return {"system": label, "n": n, "T": y.shape[0], "a": a,
            "j_cov": j_of(truth, y, n, p, "none"), "j_pem": j_of(truth, y, n, p, "pem"),
            "j_default": kfsc.evaluate(truth, kfsc.ce_filter(auto))["j_output"],
            "auto_refine": auto.auto_refine}


RULE_CELLS = [("paper", 700), ("paper", 1000), ("paper", 2000), ("noise2x4", 1000), ("noise2x4", 2000),
              ("arma22", 500), ("arma22", 1000), ("arma22", 2000), ("arma22", 10000)]


def rule():
    """`--rule` (module docs): fresh seeds for the candidate rule "refine only if n <= a + 1"."""
    import json

    for n, m in SHAPES:
        for s in range(30):
            truth, y, p, _ = shape_record(n, m, s, system_seed=5000, record_seed=17_000_000)
            print(json.dumps(rule_row(f"random {n}x{m}", truth, y, n, p)), flush=True)
    for name, samples in RULE_CELLS:
        sim, truth = compare.truth_models(name)
        for trial in range(200):
            y = sim.simulate(samples, 18_000_000 + trial)
            print(json.dumps(rule_row(f"{name} {samples}", truth, y, truth.n, 5)), flush=True)


def rule_summary(path):
    """`--rule-summary FILE`: per cell, median / p95 / max of the covariance route, PEM and
    the rule, how often the rule refines and how often PEM is the better."""
    import json

    rows = [json.loads(line) for line in pathlib.Path(path).read_text().splitlines() if line.strip()]
    cells = list(dict.fromkeys(r["system"] for r in rows))
    stats = lambda v: " / ".join(f"{x:.4g}" for x in (np.median(v), np.quantile(v, 0.95), np.max(v)))  # noqa: E731
    print("| cell (records) | covariance route | PEM | rule n <= a + 1 | rule refines in | PEM better in |")
    print("|---|---|---|---|---|---|")
    for cell in cells:
        sel = [r for r in rows if r["system"] == cell]
        cov = np.array([r["j_cov"] for r in sel])
        pem = np.array([r["j_pem"] for r in sel])
        on = np.array([r["n"] <= r["a"] + 1 for r in sel])
        rule_j = np.where(on, pem, cov)
        if "j_default" in sel[0]:  # the default (refine="auto") must be the rule, record by record
            off = [r["system"] for r, j in zip(sel, rule_j) if r["j_default"] != j]
            assert not off, f"{len(off)} records of {cell} where the default is not the rule"
        print(f"| {cell} ({len(sel)}) | {stats(cov)} | {stats(pem)} | {stats(rule_j)} | {int(on.sum())} | "
              f"{int((pem < cov).sum())} |")
    for kind in ("random", "benchmark"):
        sel = [r for r in rows if r["system"].startswith("random") == (kind == "random")]
        cov, pem = np.array([r["j_cov"] for r in sel]), np.array([r["j_pem"] for r in sel])
        on = np.array([r["n"] <= r["a"] + 1 for r in sel])
        rule_j = np.where(on, pem, cov)
        print(f"{kind}: {len(sel)} records; the rule refines in {int(on.sum())}; PEM better than the route in "
              f"{int((pem < cov).sum())}; where the rule does not refine, PEM better in {int((pem < cov)[~on].sum())} "
              f"of {int((~on).sum())}; median rule / PEM {np.median(rule_j / pem):.3f}, rule / route "
              f"{np.median(rule_j / cov):.3f}")


def rule_inputs():
    """`--rule-inputs` (module docs)."""
    shape_table_header("would refine in")
    for n, m in SHAPES:
        records = []
        for s in range(10):
            truth = system_with_input(n, m, 7000 + s)
            p = max(5, math.ceil(2 * n / m) + 1)
            samples = math.ceil(200 * (2 * n * m + n + m) / m) + p
            u = np.random.default_rng(19_000_000 + s).standard_normal((samples, 1))
            y = truth.simulate(samples, seed=19_000_000 + s, u=u)
            score = lambda refine: kfsc.evaluate(  # noqa: E731
                truth, kfsc.ce_filter(kfsc.identify(y, n, u=u, past=p, future=p, refine=refine)), input_covariance=np.eye(1)
            )["j_output"]
            a = np.asarray(kfsc.identify(y, "auto", u=u, past=p, future=p, refine="none").A).shape[0]
            records.append((score("none"), score("pem"), a))
        shape_table_row(n, m, samples, records)


def mle():
    import warnings

    warnings.filterwarnings("ignore")
    n, m = SHAPES[0]
    print("| system | rho(A - K C) | covariance route | PEM | SARIMAX MLE |")
    print("|---|---|---|---|---|")
    for s in range(10):
        truth, y, p, _ = shape_record(n, m, s)
        a, c, k = (np.asarray(x) for x in (truth.A, truth.C, truth.K))
        rho = max(abs(np.linalg.eigvals(a - k @ c)))
        j_mle = kfsc.evaluate(truth, kfsc.ce_filter(compare.fit_statsmodels(y, n)))["j_output"]
        print(
            f"| {s} | {rho:.2f} | {j_of(truth, y, n, p, 'none'):.4f} | {j_of(truth, y, n, p, 'pem'):.4f} | "
            f"{j_mle:.4f} |",
            flush=True,
        )


def memory_row(label, truth, y, n, p):
    """Both routes on one record, with the covariance estimate's predictor memory."""
    cov = kfsc.identify(y, n, past=p, future=p, refine="none")
    pem = kfsc.identify(y, n, past=p, future=p, refine="pem")
    score = lambda model: kfsc.evaluate(truth, kfsc.ce_filter(model))["j_output"]  # noqa: E731
    return {
        "system": label,
        "n": n,
        "m": y.shape[1],
        "p": p,
        "T": y.shape[0],
        "rho_cov": float(cov.model.rho_closed_loop),
        "rho_true": float(truth.rho_closed_loop),
        "singular_values": [float(v) for v in np.asarray(cov.singular_values).ravel()],
        "j_cov": score(cov),
        "j_pem": score(pem),
    }


def memory():
    """Per record: J of both routes and the subspace estimate's memory rho(A^ - K^ C^), the
    candidate statistic for when PEM pays (its p-step truncation of the predictor, rho^p),
    on the random shapes and on the benchmark's systems (fresh seeds 16_000_000 + i, T at
    200 counted output values per parameter). JSON lines on stdout."""
    import json

    for n, m in SHAPES:
        for s in range(10):
            truth, y, p, _ = shape_record(n, m, s)
            print(json.dumps(memory_row(f"random {n}x{m} #{s}", truth, y, n, p)), flush=True)
    for name in ("paper", "noise2x4", "arma22"):
        sim, truth = compare.truth_models(name)
        samples = 200 * 2 * truth.n + 5
        for trial in range(30):
            y = sim.simulate(samples, 16_000_000 + trial)
            print(json.dumps(memory_row(f"{name} #{trial}", truth, y, truth.n, 5)), flush=True)


def memory_summary(path):
    """`--memory-summary` (module docs)."""
    import json

    rows = [json.loads(line) for line in pathlib.Path(path).read_text().splitlines() if line.strip()]
    bands = [(0.0, 0.5, "below 0.5"), (0.5, 0.6, "0.5-0.6"), (0.6, 0.7, "0.6-0.7"), (0.7, 0.8, "0.7-0.8"),
             (0.8, 0.9, "0.8-0.9"), (0.9, math.inf, "0.9 and above")]
    for kind in ("random", "benchmark"):
        sel = [r for r in rows if r["system"].startswith("random") == (kind == "random")]
        ratio = np.array([r["j_pem"] / r["j_cov"] for r in sel])
        rho = np.array([r["rho_cov"] for r in sel])
        print(f"{kind}: {len(sel)} records")
        for lo, hi, name in bands:
            q = ratio[(rho >= lo) & (rho < hi)]
            if q.size:
                print(f"  rho {name}: {q.size}, median PEM / route {np.median(q):.3f} (PEM better in {int((q < 1).sum())})")
        print(f"  correlation of log(PEM / route) with rho: {np.corrcoef(np.log(ratio), rho)[0, 1]:.2f}")
        z = np.array([r["singular_values"][r["n"] - 1] * math.sqrt(r["T"] - 2 * r["p"] + 1) for r in sel])
        cuts = np.quantile(z, [0.25, 0.5, 0.75])
        edges = [-math.inf, *cuts, math.inf]
        quarters = [np.median(ratio[(z > a) & (z <= b)]) for a, b in zip(edges, edges[1:])]
        print(f"  z: {z.min():.1f}-{z.max():.1f}, median {np.median(z):.1f}, quartiles {', '.join(f'{c:.1f}' for c in cuts)}; "
              f"median ratio by quarter {' / '.join(f'{x:.3f}' for x in quarters)}, lower half {np.median(ratio[z <= cuts[1]]):.3f}")


def main():
    if "--memory-summary" in sys.argv[1:]:
        return memory_summary(sys.argv[sys.argv.index("--memory-summary") + 1])
    if "--rule-summary" in sys.argv[1:]:
        return rule_summary(sys.argv[sys.argv.index("--rule-summary") + 1])
    if "--rule-inputs" in sys.argv[1:]:
        return rule_inputs()
    if "--rule" in sys.argv[1:]:
        return rule()
    if "--memory" in sys.argv[1:]:
        return memory()
    if "--orders" in sys.argv[1:]:
        return chosen_orders()
    if "--shapes" in sys.argv[1:]:
        return shapes()
    if "--mle" in sys.argv[1:]:
        return mle()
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
