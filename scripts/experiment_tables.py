#!/usr/bin/env python3
"""Markdown tables of docs/experiments.md from a `kfsc run` output folder.

    python3 scripts/experiment_tables.py RUN_DIR            # one-point run (examples/paper.toml)
    python3 scripts/experiment_tables.py RUN_DIR --sweep    # a [sweep] run (examples/paper-sweep.toml)

Reads only report.json and trials.jsonl; prints the tables the page shows, so every number
there comes from a run anyone can repeat. Standard library only.
"""

import argparse
import json
import sys
from pathlib import Path


def g(x, digits=3):
    """Three significant digits, '-' for a missing or undefined value."""
    if x is None:
        return "-"
    if x == float("inf"):
        return "inf"
    if abs(x) >= 1000:
        return f"{x:.0f}"
    return f"{x:.{digits}g}"


def pct(x):
    return f"{100 * x:.1f}%"


def main_table(per):
    print("| T | CE median | robust median | CE mean | robust mean | CE p97.5 | robust p97.5 "
          "| CE max | robust max | event freq. | relaxed | robust failed | failed |")
    print("|---:|" + "---:|" * 12)
    for p in per:
        a = p["all"]
        ce, rob = a["ce_j_state"], a["robust_j_state"]
        print(f"| {p['samples']} | {g(ce['median'])} | {g(rob['median'])} | {g(ce['mean'])} | {g(rob['mean'])} "
              f"| {g(ce['p97_5'])} | {g(rob['p97_5'])} | {g(ce['max'])} | {g(rob['max'])} "
              f"| {pct(p['conditioned_frequency'])} | {p['relaxed']} | {p['robust_failed']} | {p['failed']} |")


def event_table(per):
    print("| T | trials on the event | worst CE | worst robust | worst-case reduction | median CE | median robust |")
    print("|---:|---:|---:|---:|---:|---:|---:|")
    for p in per:
        if not p["conditioned_count"]:
            continue
        c = p["conditioned"]
        print(f"| {p['samples']} | {p['conditioned_count']} | {g(c['ce_j_state']['max'])} "
              f"| {g(c['robust_j_state']['max'])} | {g(p['worst_case_reduction'], 2)}x "
              f"| {g(c['ce_j_state']['median'])} | {g(c['robust_j_state']['median'])} |")


def tail_table(rows, per, share=0.025):
    """Who the worst CE trials are: route through the Riccati path, relaxed designs, the event."""
    print(f"| T | worst {pct(share)} of CE trials | on the event | CE via the Riccati path | robust design relaxed "
          "| median rho(A^ - K^ C^) | median C_min | largest robust / CE among them |")
    print("|---:|---:|---:|---:|---:|---:|---:|---:|")
    for p in per:
        rs = sorted((r for r in rows if r["samples"] == p["samples"] and r.get("ce")),
                    key=lambda r: -r["ce"]["j_state"])
        top = rs[:max(1, int(len(rs) * share))]
        med = lambda v: sorted(v)[len(v) // 2]
        ratio = max(r["robust"]["j_state"] / r["ce"]["j_state"] for r in top if r.get("robust"))
        print(f"| {p['samples']} | {len(top)} | {sum(r['rho_ce'] > 0.97 for r in top)} "
              f"| {sum(bool(r['ce_used_riccati']) for r in top)} | {sum(r['robust_policy'] == 'relax' for r in top)} "
              f"| {g(med([r['rho_a_minus_kc'] for r in top]))} | {g(med([r['c_min'] for r in top]))} | {g(ratio)} |")


def sweep_table(report):
    print("| C | T | relaxed | median | p95 | p97.5 | max | worst on the event | largest robust/CE |")
    print("|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for point in report["points"]:
        c = point["values"].get("robust.regularization")
        for p in point["per_samples"]:
            rob = p["all"]["robust_j_state"]
            ev = p["conditioned"]["robust_j_state"]["max"] if p["conditioned_count"] else None
            print(f"| {g(c)} | {p['samples']} | {p['relaxed']} | {g(rob['median'])} | {g(rob['p95'])} "
                  f"| {g(rob['p97_5'])} | {g(rob['max'])} | {g(ev)} | {g(p['max_robust_over_ce'])} |")
    ce = [p["all"]["ce_j_state"] for p in report["points"][0]["per_samples"]]
    print("\nCE (every point): median " + " / ".join(g(c["median"]) for c in ce)
          + ", p97.5 " + " / ".join(g(c["p97_5"]) for c in ce) + ", max " + " / ".join(g(c["max"]) for c in ce))


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("run_dir", type=Path)
    ap.add_argument("--sweep", action="store_true", help="the run is a [sweep] run")
    args = ap.parse_args()
    report = json.loads((args.run_dir / "report.json").read_text())
    if args.sweep:
        sweep_table(report)
        return 0
    per = report["per_samples"]
    rows = [json.loads(line) for line in (args.run_dir / "trials.jsonl").read_text().splitlines() if line.strip()]
    main_table(per)
    print()
    event_table(per)
    print()
    print("Largest ratio J_robust / J_CE: " + ", ".join(f"{g(p['max_robust_over_ce'])} (T = {p['samples']})" for p in per))
    print("Slope of log median J_state against log T: CE " + g(report["slope"]["ce_j_state"], 3)
          + ", robust " + g(report["slope"]["robust_j_state"], 3))
    print()
    tail_table(rows, per)
    return 0


if __name__ == "__main__":
    sys.exit(main())
