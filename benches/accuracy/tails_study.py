#!/usr/bin/env python3
"""Issue 13's tail at small T: diagnosis and candidate rules, on FRESH seeds only.

Seeds are crc32("tails-study/system/T/trial"), a namespace disjoint from compare.py's
crc32("system/T/trial"), so nothing here is chosen on the benchmark's trials (`--namespace`
names another).

    .venv/bin/python benches/accuracy/tails_study.py diagnose --system paper --samples 500 --trials 200

Modes: `lr` (both routes, nfoursid with --peers, and the likelihood-ratio-test choice),
`diagnose` (in-sample costs of the truth and of each fit, PEM from the truth by scipy),
`candidates` (hold-out choice), `kfold` (k-fold choice), `scipy` (independent PEM with the
memory bound rho <= rho_0 and with an estimated initial state), `mle` (SARIMAX), `exact`
(the exact Gaussian MLE, SARIMAX's likelihood with the stationary initial state, iterated
from the default's estimate: would it be the better criterion for PEM?). The sweeps of
PEM's memory constant and stopping threshold in docs/accuracy.md were made with a
temporary build switch that is not in the library. The results are in docs/accuracy.md,
"Tails at small T".
"""

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse
import json
import math
import pathlib
import sys
import zlib
from multiprocessing import Pool

import numpy as np
from scipy import optimize, signal

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
import compare  # noqa: E402  (systems, peers)

kfsc = compare.kfsc


NAMESPACE = "tails-study"


def seed_of(system, samples, trial, namespace=None):
    return zlib.crc32(f"{namespace or NAMESPACE}/{system}/{samples}/{trial}".encode()) & 0x7FFFFFFF


def residuals(a, c, k, y):
    """e_k = y_k - C x^_k, x^_{k+1} = (A - K C) x^_k + K y_k, x^_0 = 0 (m = 1)."""
    f = a - k @ c
    # e = y - C (zI - F)^{-1} K z^{-1}... as a state-space filter from y to C x^.
    num, den = signal.ss2tf(f, k, c, np.zeros((1, 1)))
    yhat = signal.lfilter(num[0], den, y[:, 0])
    # ss2tf gives the transfer without delay for x_{k+1} = F x_k + K y_k, out C x_k: that has
    # D = 0, so yhat_k depends on y_{k-1}, ...: the predictor.
    return y[:, 0] - yhat


def cost(model, y, burn=5):
    e = residuals(np.asarray(model.A), np.asarray(model.C), np.asarray(model.K), y)
    return float(np.mean(e[burn:] ** 2))


def jout(truth, model):
    try:
        return kfsc.evaluate(truth, kfsc.ce_filter(model))["j_output"]
    except Exception:
        return math.inf


def pem_scipy(model, y, burn=5):
    """Independent PEM (full parametrisation, scipy LM-type trust region) from `model`."""
    a0, c0, k0 = (np.asarray(x, float) for x in (model.A, model.C, model.K))
    n = a0.shape[0]

    def unpack(th):
        return th[: n * n].reshape(n, n), th[n * n : n * n + n].reshape(1, n), th[n * n + n :].reshape(n, 1)

    def res(th):
        a, c, k = unpack(th)
        if max(abs(np.linalg.eigvals(a - k @ c))) >= 0.999:
            return np.full(y.shape[0] - burn, 1e3)
        return residuals(a, c, k, y)[burn:]

    th0 = np.concatenate([a0.ravel(), c0.ravel(), k0.ravel()])
    sol = optimize.least_squares(res, th0, method="trf", xtol=1e-10, ftol=1e-12, gtol=1e-10, max_nfev=2000)
    a, c, k = unpack(sol.x)
    r = np.mean(res(sol.x) ** 2)
    try:
        return kfsc.InnovationsModel(a, c, k, [[r]])
    except Exception:
        return None


def diagnose_trial(args):
    system, samples, trial = args
    sim, truth = compare.truth_models(system)
    n = truth.n
    y = sim.simulate(samples, seed_of(system, samples, trial))
    cov = compare.fit_kfsc(y, n, "covariance", "none")
    pem_id = compare.fit_kfsc(y, n, "covariance", "pem")
    pem = pem_id.model
    cov = cov.model
    nf = compare.fit_nfoursid(y, n, 5)
    out = {"trial": trial}
    for name, model in (("cov", cov), ("pem", pem), ("nf5", nf), ("truth", truth)):
        out[f"J_{name}"] = jout(truth, model) if name != "truth" else 0.0
        out[f"V_{name}"] = cost(model, y)
        out[f"rho_{name}"] = model.rho_closed_loop
    ref = pem_id.refinement
    out["iters"] = ref["iterations"]
    out["converged"] = ref["converged"]
    out["kfsc_ratio"] = ref["cost_after"] / ref["cost_before"]
    for name, start in (("pemT", truth), ("pemS", cov)):
        m = pem_scipy(start, y)
        out[f"J_{name}"] = jout(truth, m) if m is not None else math.inf
        out[f"V_{name}"] = cost(m, y) if m is not None else math.inf
        out[f"rho_{name}"] = m.rho_closed_loop if m is not None else math.inf
    return out


def q(v, p):
    return float(np.quantile(np.asarray(v), p))


def summary(rows, keys):
    for k in keys:
        v = [r[k] for r in rows]
        print(f"  {k:8s} median {q(v, .5):.4g}  p90 {q(v, .9):.4g}  p95 {q(v, .95):.4g}  max {max(v):.4g}")


def main():
    global NAMESPACE
    ap = argparse.ArgumentParser()
    ap.add_argument("mode", choices=["diagnose", "candidates", "lr", "mle", "exact", "kfold", "scipy", "distance"])
    ap.add_argument("--namespace", default=NAMESPACE, help="seed namespace (crc32 of 'NAMESPACE/system/T/trial')")
    ap.add_argument("--peers", action="store_true")
    ap.add_argument("--first", type=int, default=0, help="first trial (kfold, scipy, mle, exact)")
    ap.add_argument("--folds", type=int, default=5)
    ap.add_argument("--fractions", default="0.2,0.3")
    ap.add_argument("--system", default="paper")
    ap.add_argument("--samples", type=int, default=500)
    ap.add_argument("--trials", type=int, default=200)
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument("--out", default=None)
    a = ap.parse_args()
    NAMESPACE = a.namespace
    if a.mode == "candidates":
        return candidates(a)
    if a.mode == "lr":
        return lr(a)
    if a.mode == "mle":
        return mle(a)
    if a.mode == "exact":
        return exact(a)
    if a.mode == "kfold":
        return kfold(a)
    if a.mode == "scipy":
        return scipy_variants(a)
    if a.mode == "distance":
        return distance(a)
    jobs = [(a.system, a.samples, t) for t in range(a.trials)]
    with Pool(a.jobs) as pool:
        rows = pool.map(diagnose_trial, jobs)
    if a.out:
        pathlib.Path(a.out).write_text(json.dumps(rows))
    print(f"{a.system} T={a.samples}, {a.trials} fresh trials")
    summary(rows, ["J_cov", "J_pem", "J_nf5", "J_pemT", "J_pemS"])


# --------------------------------------------------------------------------- candidate rules


def residuals_m(model, y):
    """Residuals of the predictor (x^_0 = 0) for any m, T x m."""
    a, c, k = (np.asarray(x, float) for x in (model.A, model.C, model.K))
    f = a - k @ c
    x = np.zeros(a.shape[0])
    e = np.empty_like(y)
    for t in range(y.shape[0]):
        e[t] = y[t] - c @ x
        x = f @ x + k @ y[t]
    return e


def criterion(e):
    """log det of the residual covariance (the mean square for m = 1, in logs)."""
    s = e.T @ e / e.shape[0]
    return float(np.linalg.slogdet(s)[1])


def candidates_trial(args):
    system, samples, trial, fractions = args
    sim, truth = compare.truth_models(system)
    n = truth.n
    y = sim.simulate(samples, seed_of(system, samples, trial))
    out = {"trial": trial}
    cov = compare.fit_kfsc(y, n, "covariance", "none").model
    pem_id = compare.fit_kfsc(y, n, "covariance", "pem")
    pem = pem_id.model
    out["J_cov"], out["J_pem"] = jout(truth, cov), jout(truth, pem)
    out["rho_cov"], out["rho_pem"] = cov.rho_closed_loop, pem.rho_closed_loop
    for frac in fractions:
        cut = int(round(samples * (1 - frac)))
        tr = y[:cut]
        c_tr = compare.fit_kfsc(tr, n, "covariance", "none").model
        p_tr = compare.fit_kfsc(tr, n, "covariance", "pem").model
        # Held-out one-step errors: the predictor runs over the whole record, only the
        # samples after the cut are scored.
        h_c = criterion(residuals_m(c_tr, y)[cut:])
        h_p = criterion(residuals_m(p_tr, y)[cut:])
        out[f"hold{frac}_pick_pem"] = bool(h_p < h_c)
    return out


def candidates(a):
    fr = [float(v) for v in a.fractions.split(",")]
    jobs = [(a.system, a.samples, t, fr) for t in range(a.trials)]
    with Pool(a.jobs) as pool:
        rows = pool.map(candidates_trial, jobs)
    if a.out:
        pathlib.Path(a.out).write_text(json.dumps(rows))
    print(f"{a.system} T={a.samples}, {a.trials} fresh trials")
    J = lambda k: np.array([r[k] for r in rows])
    jc, jp = J("J_cov"), J("J_pem")
    line = lambda name, v: print(f"  {name:14s} median {q(v, .5):.4g}  p95 {q(v, .95):.4g}  max {max(v):.4g}")
    line("cov", jc)
    line("pem", jp)
    line("oracle", np.minimum(jc, jp))
    for f in fr:
        pick = J(f"hold{f}_pick_pem")
        line(f"hold {f} ({pick.mean():.2f})", np.where(pick, jp, jc))


def lr_trial(args):
    system, samples, trial, peers = args
    sim, truth = compare.truth_models(system)
    n = truth.n
    y = sim.simulate(samples, seed_of(system, samples, trial))
    cov = compare.fit_kfsc(y, n, "covariance", "none").model
    pem_id = compare.fit_kfsc(y, n, "covariance", "pem")
    ref = pem_id.refinement
    out = {"trial": trial, "J_cov": jout(truth, cov), "J_pem": jout(truth, pem_id.model)}
    # The likelihood-ratio statistic of the subspace estimate against the refined one,
    # Gaussian innovations: 2 (logL_pem - logL_cov) = N (log det R_cov - log det R_pem).
    counted = samples - 5
    out["lr"] = counted * (ref["log_det_before"] - ref["log_det_after"])
    out["d"] = 2 * n * truth.m
    if peers:
        for rows in (5, 10):
            try:
                out[f"J_nf{rows}"] = jout(truth, compare.fit_nfoursid(y, n, rows))
            except Exception:
                out[f"J_nf{rows}"] = math.inf
    return out


def lr(a):
    from scipy.stats import chi2

    jobs = [(a.system, a.samples, t, a.peers) for t in range(a.trials)]
    with Pool(a.jobs) as pool:
        rows = pool.map(lr_trial, jobs)
    if a.out:
        pathlib.Path(a.out).write_text(json.dumps(rows))
    J = lambda k: np.array([r[k] for r in rows])
    jc, jp, stat, d = J("J_cov"), J("J_pem"), J("lr"), rows[0]["d"]
    print(f"{a.system} T={a.samples}, {a.trials} fresh trials; LR statistic quantiles "
          f"{np.round(np.quantile(stat, [0.1, 0.5, 0.9]), 2)} (d = {d})")
    line = lambda name, v: print(f"  {name:22s} median {q(v, .5):.4g}  p95 {q(v, .95):.4g}  max {max(v):.4g}")
    line("cov", jc)
    line("pem", jp)
    for k in ("J_nf5", "J_nf10"):
        if k in rows[0]:
            line(k[2:], J(k))
    for level in (0.01, 0.05, 0.1, 0.2):
        pick = stat > chi2.ppf(1 - level, d)
        line(f"LR test {level} ({pick.mean():.2f})", np.where(pick, jp, jc))


def mle_trial(args):
    system, samples, trial = args
    sim, truth = compare.truth_models(system)
    y = sim.simulate(samples, seed_of(system, samples, trial))
    j_default = jout(truth, compare.fit_kfsc(y, truth.n, "covariance", "auto").model)
    try:
        return {"trial": trial, "J_mle": jout(truth, compare.fit_statsmodels(y, truth.n)), "J_default": j_default}
    except Exception:
        return {"trial": trial, "J_mle": math.inf, "J_default": j_default}


def mle(a):
    rows = rows_of(a, mle_trial)
    v = np.array([r["J_mle"] for r in rows])
    k = np.array([r["J_default"] for r in rows])
    print(f"{a.system} T={a.samples}, {a.trials} fresh trials: SARIMAX MLE median {q(v, .5):.4g}  "
          f"p95 {q(v, .95):.4g}  max {max(v):.4g}; kfsc default median {q(k, .5):.4g}  "
          f"p95 {q(k, .95):.4g}  max {max(k):.4g}; per-trial default / MLE median "
          f"{np.median(k / v):.4g}, the default lower in {int((k < v).sum())}")


def arma_params(model):
    """SARIMAX's (phi, theta) of a scalar innovations model: det(zI - A), det(zI - A + K C)."""
    a, c, k = (np.asarray(x, float) for x in (model.A, model.C, model.K))
    return -np.poly(a)[1:], np.poly(a - k @ c)[1:]


def exact_trial(args):
    """The default, the exact Gaussian MLE (SARIMAX's likelihood, stationary initial state)
    started from the default's estimate and iterated tightly (L-BFGS, pgtol 1e-12), and
    SARIMAX's own fit."""
    import warnings

    from statsmodels.tsa.statespace.sarimax import SARIMAX

    system, samples, trial = args
    sim, truth = compare.truth_models(system)
    n = truth.n
    y = sim.simulate(samples, seed_of(system, samples, trial))
    default = compare.fit_kfsc(y, n, "covariance", "auto")
    phi, theta = arma_params(default)
    start = np.r_[phi, theta, float(np.asarray(default.R)[0, 0])]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        model = SARIMAX(y[:, 0], order=(n, 0, n), trend="n")
        res = model.fit(start_params=start, disp=False, method="lbfgs", pgtol=1e-12, factr=10, maxiter=2000)
        own = model.fit(disp=False)  # SARIMAX as the benchmark runs it, from its own start
    as_model = lambda r: compare.observer_form(  # noqa: E731
        [np.array([[v]]) for v in r.arparams], [np.array([[v]]) for v in r.maparams], np.array([[r.params[-1]]])
    )
    return {
        "trial": trial,
        "J_default": jout(truth, default),
        "J_exact": jout(truth, as_model(res)),
        "J_sarimax": jout(truth, as_model(own)),
        "loglik_default": float(model.loglike(start)),
        "loglik_exact": float(res.llf),
    }


def exact(a):
    """Would the exact likelihood be the better criterion for PEM? (docs/accuracy.md)"""
    rows = rows_of(a, exact_trial)
    k = np.array([r["J_default"] for r in rows])
    v = np.array([r["J_exact"] for r in rows])
    gap = np.array([r["loglik_exact"] - r["loglik_default"] for r in rows])
    print(f"{a.system} T={a.samples}, {a.trials} trials ({NAMESPACE}): default median {q(k, .5):.4g}  "
          f"p95 {q(k, .95):.4g}  max {max(k):.4g}; exact MLE from it median {q(v, .5):.4g}  "
          f"p95 {q(v, .95):.4g}  max {max(v):.4g}; per-trial default / exact median {np.median(k / v):.4g}, "
          f"the default higher in {int((k > v).sum())}; log-likelihood gained median {np.median(gap):.3g}, "
          f"max {gap.max():.3g}")
    own = np.array([r["J_sarimax"] for r in rows]) / v
    print(f"  SARIMAX from its own start / exact MLE from the default's: median {np.median(own):.4g}, "
          f"range {own.min():.4g} - {own.max():.4g}")


def kfold_trial(args):
    """K-fold choice between the routes: each fold's block held out, both routes fitted on
    the rest (as separate trajectories), the predictor run over the whole record and scored
    on the block; the route with the lower pooled criterion is picked."""
    system, samples, trial, folds = args
    sim, truth = compare.truth_models(system)
    n = truth.n
    y = sim.simulate(samples, seed_of(system, samples, trial))
    cov = compare.fit_kfsc(y, n, "covariance", "none").model
    pem = compare.fit_kfsc(y, n, "covariance", "pem").model
    edges = np.linspace(0, samples, folds + 1).astype(int)
    held = {"none": [], "pem": []}
    for i in range(folds):
        a, b = edges[i], edges[i + 1]
        parts = [p for p in (y[:a], y[b:]) if len(p) >= 30]
        for refine in held:
            m = kfsc.identify(parts, n, past=5, future=5, noise="covariance", refine=refine).model
            held[refine].append(residuals_m(m, y)[a:b])
    pick = criterion(np.vstack(held["pem"])) < criterion(np.vstack(held["none"]))
    return {"trial": trial, "J_cov": jout(truth, cov), "J_pem": jout(truth, pem), "pick_pem": bool(pick)}


def pem_bounded(model, y, bound, burn=5, x0=False):
    """Independent PEM (scipy least squares, full parametrisation, m = 1) from `model` with
    rho(A - K C) <= bound, optionally estimating the predictor's initial state (no burn-in)."""
    a0, c0, k0 = (np.asarray(v, float) for v in (model.A, model.C, model.K))
    n = a0.shape[0]
    burn = 0 if x0 else burn

    def unpack(th):
        return (th[: n * n].reshape(n, n), th[n * n : n * n + n].reshape(1, n),
                th[n * n + n : n * n + 2 * n].reshape(n, 1), th[n * n + 2 * n :])

    def res(th):
        a, c, k, s0 = unpack(th)
        f = a - k @ c
        if max(abs(np.linalg.eigvals(f))) > bound:
            return np.full(y.shape[0] - burn, 1e3)
        if not x0:
            return residuals(a, c, k, y)[burn:]
        x, e = s0.copy(), np.empty(y.shape[0])
        for t in range(y.shape[0]):
            e[t] = y[t, 0] - c[0] @ x
            x = f @ x + k[:, 0] * y[t, 0]
        return e

    th0 = np.concatenate([a0.ravel(), c0.ravel(), k0.ravel(), np.zeros(n if x0 else 0)])
    sol = optimize.least_squares(res, th0, method="trf", max_nfev=500)
    a, c, k, _ = unpack(sol.x)
    return kfsc.InnovationsModel(a, c, k, [[float(np.mean(res(sol.x) ** 2))]])


def scipy_trial(args):
    system, samples, trial = args
    sim, truth = compare.truth_models(system)
    y = sim.simulate(samples, seed_of(system, samples, trial))
    cov = compare.fit_kfsc(y, truth.n, "covariance", "none").model
    pem = compare.fit_kfsc(y, truth.n, "covariance", "pem").model
    rho0 = cov.rho_closed_loop
    cap = max(rho0, 1 - 10 / samples)
    return {"trial": trial, "J_cov": jout(truth, cov), "J_pem": jout(truth, pem),
            "J_scipy": jout(truth, pem_bounded(cov, y, cap)),
            "J_rho0": jout(truth, pem_bounded(cov, y, rho0)),
            "J_x0": jout(truth, pem_bounded(cov, y, cap, x0=True))}


def rows_of(a, fn, extra=()):
    jobs = [(a.system, a.samples, t, *extra) for t in range(a.first, a.trials)]
    with Pool(a.jobs) as pool:
        rows = pool.map(fn, jobs)
    if a.out:
        pathlib.Path(a.out).write_text(json.dumps(rows))
    print(f"{a.system} T={a.samples}, fresh trials {a.first}..{a.trials - 1}")
    return rows


def show(name, v):
    v = np.asarray(v)
    print(f"  {name:24s} median {q(v, .5):.4g}  p95 {q(v, .95):.4g}  max {max(v):.4g}")


def kfold(a):
    rows = rows_of(a, kfold_trial, (a.folds,))
    jc, jp = np.array([r["J_cov"] for r in rows]), np.array([r["J_pem"] for r in rows])
    pick = np.array([r["pick_pem"] for r in rows])
    show("cov", jc)
    show("pem", jp)
    show(f"{a.folds}-fold pick ({pick.mean():.2f} pem)", np.where(pick, jp, jc))
    show("oracle min", np.minimum(jc, jp))


def scipy_variants(a):
    rows = rows_of(a, scipy_trial)
    for k, name in (("J_cov", "cov"), ("J_pem", "pem (kfsc)"), ("J_scipy", "scipy pem, same bound"),
                    ("J_rho0", "scipy pem, rho <= rho_0"), ("J_x0", "scipy pem, x0 estimated")):
        show(name, [r[k] for r in rows])


def whitened(truth, model):
    """Both models with outputs whitened by the truth's innovation covariance, so that
    J_output^2 is the excess error in likelihood units (per sample)."""
    u = np.linalg.inv(np.linalg.cholesky(np.asarray(truth.R)))
    ui = np.linalg.inv(u)
    out = []
    for x in (truth, model):
        r = u @ np.asarray(x.R) @ u.T
        out.append(kfsc.InnovationsModel(np.asarray(x.A), u @ np.asarray(x.C), np.asarray(x.K) @ ui, 0.5 * (r + r.T)))
    return out


def distance_trial(args):
    system, samples, trial, peers = args
    sim, truth = compare.truth_models(system)
    n, m = truth.n, truth.m
    y = sim.simulate(samples, seed_of(system, samples, trial))
    cov = compare.fit_kfsc(y, n, "covariance", "none").model
    pem_id = compare.fit_kfsc(y, n, "covariance", "pem")
    pem, ref = pem_id.model, pem_id.refinement
    counted = samples - 5
    out = {"trial": trial, "J_cov": jout(truth, cov), "J_pem": jout(truth, pem), "rho_pem": pem.rho_closed_loop}
    # In-sample gain of the refinement in likelihood units (V is normalised to start at m).
    out["gain"] = counted * (ref["cost_before"] - ref["cost_after"])
    # The library's own check (None where it does not apply).
    out["accepted"] = ref.get("accepted")
    out["lib_shift"] = ref.get("shift")
    # How far the refinement moved the predictor, in the same units: the excess error of
    # each model's predictor when the other is the truth.
    out["moved_cov"] = counted * jout(*whitened(cov, pem)) ** 2
    out["moved_pem"] = counted * jout(*whitened(pem, cov)) ** 2
    if peers:
        out["J_nf5"] = jout(truth, compare.fit_nfoursid(y, n, 5))
    return out


def distance(a):
    rows = rows_of(a, distance_trial, (a.peers,))
    J = lambda k: np.array([r[k] for r in rows])
    jc, jp, gain = J("J_cov"), J("J_pem"), J("gain")
    moved = J("moved_cov")
    ratio = moved / np.maximum(gain, 1e-12)
    show("cov", jc)
    show("pem", jp)
    if "J_nf5" in rows[0]:
        show("nf5", J("J_nf5"))
    worse = jp > 1.2 * jc
    print(f"  gain quantiles {np.round(np.quantile(gain, [.1, .5, .9]), 2)}; moved {np.round(np.quantile(moved, [.1, .5, .9]), 2)}")
    print(f"  ratio moved/gain quantiles {np.round(np.quantile(ratio, [.1, .5, .9, .95]), 2)}")
    print(f"  ratio where pem > 1.2 cov ({worse.sum()}): {np.round(np.quantile(ratio[worse], [.1, .5, .9]), 2) if worse.any() else '-'}")
    # J_pem is the library's default, which applies its own check (kappa = SHIFT_RATIO, 2 when
    # this study was run, 1.5 since 2026-12-24): the rows below are meaningful for kappa <=
    # SHIFT_RATIO only (a rejected trial's PEM model is gone). `pem_fresh_seeds --kappa`
    # refines before the check, for any kappa.
    for kappa in (1.5, 2, 3, 5):
        pick = ratio <= kappa
        show(f"moved/gain <= {kappa} ({pick.mean():.2f})", np.where(pick, jp, jc))


if __name__ == "__main__":
    main()
