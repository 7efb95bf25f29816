#!/usr/bin/env python3
"""Why kfsc's PEM is worse than its start on noise2x4 at T = 500: an independent PEM in scipy.

FRESH seeds only: crc32("tails-study/noise2x4/T/trial") (tails_study.seed_of), trials 600..999
at T = 500 and 600..799 at T = 2000, off the trials 0..599 used before and off compare.py's
benchmark seeds.

    .venv/bin/python benches/accuracy/noise2x4_study.py --samples 500 --first 600 --last 800 --jobs 2

Every scipy PEM is `least_squares` over the full parametrisation theta = (A, C, K) (n^2 + 2 n m
entries; the similarity orbit's flat directions are harmless to the trust-region solver), the
predictor x^_{k+1} = (A - K C) x^_k + K y_k, e_k = y_k - C x^_k, with kfsc's memory bound
rho(A - K C) <= max(rho_0, 1 - 10/T) as a barrier, and:

  sW     V = (1/N) sum e' W e, W = R_0^{-1} fixed (kfsc's criterion), x^_0 = 0, burn-in 5
  sLD    log det (1/N) sum e e' (the Gaussian ML criterion): W = R(theta)^{-1} iterated to
         its fixed point (the stationary points of log det are those of V with W = R(theta)^{-1})
  sB50   as sW with a burn-in of 50 samples
  sX0    as sW with x^_0 estimated (no burn-in)
  sI     as sW with W = I: the in-sample mean of ||e||^2, whose expectation is tr R + J_output^2
  ML     exact Gaussian ML (time-varying Kalman filter from the stationary prior, R a parameter)
  MLT    exact ML started from the truth
  sT     as sW started from the truth (W = R_0^{-1} of the covariance route's start): the
         optimum the truth's basin leads to
  V_*    the in-sample cost (sW's criterion) of the truth, the start, kfsc PEM, sW and sT
  Jw_*   J_output with the outputs whitened by the truth's innovation covariance (the excess
         error in likelihood units), to see whether the plain J_output's weighting matters
"""

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse
import json
import math
import pathlib
import sys
import time
from multiprocessing import Pool

import numpy as np
from scipy import optimize, signal

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
import compare  # noqa: E402
import tails_study  # noqa: E402

kfsc = compare.kfsc
SYSTEM = "noise2x4"
PAST = 5


def mats(model):
    return tuple(np.asarray(x, float) for x in (model.A, model.C, model.K))


def predict(a, c, k, y, x0=None):
    """One-step predictions C x^_k, x^_0 = x0 (0 by default), T x m, by transfer functions."""
    f = a - k @ c
    m = y.shape[1]
    yhat = np.zeros_like(y)
    for j in range(m):
        num, den = signal.ss2tf(f, k, c, np.zeros((m, m)), input=j)
        for i in range(m):
            yhat[:, i] += signal.lfilter(num[i], den, y[:, j])
    if x0 is not None:
        x = x0.copy()
        free = np.empty_like(y)
        for t in range(y.shape[0]):
            free[t] = c @ x
            x = f @ x
        yhat += free
    return yhat


def resid(a, c, k, y, x0=None):
    return y - predict(a, c, k, y, x0)


def vcost(model, y, w, burn=PAST):
    e = resid(*mats(model), y)[burn:]
    return float(np.mean(np.einsum("ti,ij,tj->t", e, w, e)))


def rcov(e):
    s = e.T @ e / e.shape[0]
    return 0.5 * (s + s.T)


def pem(start, y, w, cap, burn=PAST, x0=False, logdet=False, max_nfev=400):
    """Independent PEM from `start` (see the module docs); returns (model, info)."""
    a0, c0, k0 = mats(start)
    n, m = a0.shape[0], c0.shape[0]
    burn = 0 if x0 else burn
    sizes = [n * n, m * n, n * m, n if x0 else 0]
    cuts = np.cumsum(sizes)

    def unpack(th):
        a = th[: cuts[0]].reshape(n, n)
        c = th[cuts[0] : cuts[1]].reshape(m, n)
        k = th[cuts[1] : cuts[2]].reshape(n, m)
        s0 = th[cuts[2] : cuts[3]] if x0 else None
        return a, c, k, s0

    def errors(th):
        a, c, k, s0 = unpack(th)
        return resid(a, c, k, y, s0)[burn:]

    def res_for(weight):
        lt = np.linalg.cholesky(weight).T  # e' W e = |L' e|^2, W = L L'

        def res(th):
            a, c, k, _ = unpack(th)
            if max(abs(np.linalg.eigvals(a - k @ c))) > cap:
                return np.full((y.shape[0] - burn) * m, 1e3)
            return (errors(th) @ lt.T).ravel()

        return res

    th = np.concatenate([a0.ravel(), c0.ravel(), k0.ravel(), np.zeros(sizes[3])])
    outer, nfev = 0, 0
    wk = w
    prev = math.inf
    while True:
        sol = optimize.least_squares(res_for(wk), th, method="trf", xtol=1e-10, ftol=1e-10,
                                     gtol=1e-10, max_nfev=max_nfev)
        th, nfev, outer = sol.x, nfev + sol.nfev, outer + 1
        if not logdet:
            break
        r = rcov(errors(th))
        ld = float(np.linalg.slogdet(r)[1])
        if abs(prev - ld) < 1e-9 or outer >= 15:
            break
        prev, wk = ld, np.linalg.inv(r)
    a, c, k, _ = unpack(th)
    e = errors(th)
    info = {"nfev": nfev, "outer": outer, "logdet": float(np.linalg.slogdet(rcov(e))[1])}
    try:
        return kfsc.InnovationsModel(a, c, k, rcov(e)), info
    except Exception:
        return None, info


def exact_ml(start, y, cap, maxiter=300):
    """Exact Gaussian ML of the innovations model (A, C, K, R): the time-varying Kalman filter
    from the stationary state distribution (statsmodels' filter; state [x; e], obs_cov = 0),
    minimised by BFGS over (A, C, K, chol R) from `start`, with rho(A - K C) <= cap and
    rho(A) < 0.999 (the stationary prior) as barriers."""
    from statsmodels.tsa.statespace.kalman_filter import KalmanFilter

    a0, c0, k0 = mats(start)
    n, m = a0.shape[0], c0.shape[0]
    kf = KalmanFilter(k_endog=m, k_states=n + m, k_posdef=m)
    kf.bind(np.asfortranarray(y.T.copy()))
    tril = np.tril_indices(m)
    cuts = np.cumsum([n * n, m * n, n * m])

    def unpack(th):
        a = th[: cuts[0]].reshape(n, n)
        c = th[cuts[0] : cuts[1]].reshape(m, n)
        k = th[cuts[1] : cuts[2]].reshape(n, m)
        low = np.zeros((m, m))
        low[tril] = th[cuts[2] :]
        return a, c, k, low @ low.T

    def nll(th):
        a, c, k, r = unpack(th)
        if max(abs(np.linalg.eigvals(a - k @ c))) > cap or max(abs(np.linalg.eigvals(a))) >= 0.999:
            return 1e6
        big = np.zeros((n + m, n + m))
        big[:n, :n], big[:n, n:] = a, k
        sel = np.zeros((n + m, m))
        sel[n:] = np.eye(m)
        kf["design"] = np.hstack([c, np.eye(m)])
        kf["transition"] = big
        kf["selection"] = sel
        kf["state_cov"] = r
        kf["obs_cov"] = np.zeros((m, m))
        try:
            kf.initialize_stationary()
            v = -kf.loglike() / y.shape[0]
        except Exception:
            return 1e6
        return v if np.isfinite(v) else 1e6

    r0 = rcov(resid(a0, c0, k0, y)[PAST:])
    th0 = np.concatenate([a0.ravel(), c0.ravel(), k0.ravel(), np.linalg.cholesky(r0)[tril]])
    sol = optimize.minimize(nll, th0, method="BFGS", options={"maxiter": maxiter, "gtol": 1e-7})
    a, c, k, r = unpack(sol.x)
    info = {"nfev": int(sol.nfev), "nit": int(sol.nit), "nll": float(sol.fun), "nll0": float(nll(th0))}
    try:
        return kfsc.InnovationsModel(a, c, k, 0.5 * (r + r.T)), info
    except Exception:
        return None, info


def jw(truth, model):
    try:
        return tails_study.jout(*tails_study.whitened(truth, model))
    except Exception:
        return math.inf


def trial(args):
    samples, t, variants = args
    t0 = time.perf_counter()
    sim, truth = compare.truth_models(SYSTEM)
    n = truth.n
    y = sim.simulate(samples, tails_study.seed_of(SYSTEM, samples, t))
    cov = compare.fit_kfsc(y, n, "covariance", "none").model
    pid = compare.fit_kfsc(y, n, "covariance", "pem")
    kp = pid.model
    try:
        nf = compare.fit_nfoursid(y, n, 5)
    except Exception:
        nf = None
    e0 = resid(*mats(cov), y)[PAST:]
    w0 = np.linalg.inv(rcov(e0))
    cap = max(cov.rho_closed_loop, 1 - 10 / samples)
    out = {"trial": t, "iters": pid.refinement["iterations"], "cap": cap}
    models = {"cov": cov, "pem": kp, "nf5": nf}
    infos = {}
    specs = {
        "sW": dict(start=cov),
        "sLD": dict(start=cov, logdet=True),
        "sB50": dict(start=cov, burn=50),
        "sLDB50": dict(start=cov, logdet=True, burn=50),
        "sX0": dict(start=cov, x0=True),
        "sI": dict(start=cov, weight=np.eye(truth.m)),
        "sT": dict(start=truth),
        "sTLD": dict(start=truth, logdet=True),
    }
    for name in variants:
        if name in ("ML", "MLT"):
            start = cov if name == "ML" else truth
            models[name], infos[name] = exact_ml(start, y, max(cap, start.rho_closed_loop))
            continue
        kw = dict(specs[name])
        start = kw.pop("start")
        weight = kw.pop("weight", w0)
        models[name], infos[name] = pem(start, y, weight, max(cap, start.rho_closed_loop), **kw)
    for name, mdl in models.items():
        out[f"J_{name}"] = tails_study.jout(truth, mdl) if mdl is not None else math.inf
        out[f"Jw_{name}"] = jw(truth, mdl) if mdl is not None else math.inf
        out[f"V_{name}"] = vcost(mdl, y, w0) if mdl is not None else math.inf
        out[f"LD_{name}"] = (float(np.linalg.slogdet(rcov(resid(*mats(mdl), y)[PAST:]))[1])
                             if mdl is not None else math.inf)
        out[f"rho_{name}"] = mdl.rho_closed_loop if mdl is not None else math.inf
    out["V_truth"] = vcost(truth, y, w0)
    out["LD_truth"] = float(np.linalg.slogdet(rcov(resid(*mats(truth), y)[PAST:]))[1])
    out["Jw_truth"] = 0.0
    for name, info in infos.items():
        out[f"info_{name}"] = info
    out["seconds"] = time.perf_counter() - t0
    return out


def q(v, p):
    return float(np.quantile(np.asarray(v, float), p))


def show(name, v):
    v = np.asarray(v, float)
    print(f"  {name:28s} median {q(v, .5):.4g}  p95 {q(v, .95):.4g}  max {max(v):.4g}")


def report(rows, variants):
    names = ["cov", "pem", "nf5", *variants]
    print("J_output:")
    for k in names:
        show(k, [r[f"J_{k}"] for r in rows])
    print("J_output, outputs whitened by the truth's R (likelihood units):")
    for k in names:
        show(k, [r[f"Jw_{k}"] for r in rows])
    n = len(rows)
    base = rows[0]
    print("in-sample, relative to the truth: N (V_x - V_truth), V with W = R_0^{-1}, N = T - 5:")
    counted = None
    for k in ["cov", "pem", "nf5", *variants]:
        d = [(r["samples_counted"]) * (r[f"V_{k}"] - r["V_truth"]) for r in rows]
        show(k, d)
    print("  N (logdet_x - logdet_truth):")
    for k in ["cov", "pem", "nf5", *variants]:
        d = [(r["samples_counted"]) * (r[f"LD_{k}"] - r["LD_truth"]) for r in rows]
        show(k, d)
    del base, counted
    print(f"  paired: fraction of trials where J_x < J_cov ({n} trials):")
    for k in ["pem", "nf5", *variants]:
        print(f"    {k:8s} {np.mean([r[f'J_{k}'] < r['J_cov'] for r in rows]):.2f}")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--samples", type=int, default=500)
    ap.add_argument("--first", type=int, default=600)
    ap.add_argument("--last", type=int, default=800, help="one past the last trial")
    ap.add_argument("--variants", default="sW,sLD,sB50,sLDB50,sX0,sT,sTLD")
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument("--out", default=None)
    ap.add_argument("--load", default=None, help="report a saved --out instead of running")
    a = ap.parse_args()
    variants = [v for v in a.variants.split(",") if v]
    if a.load:
        rows = json.loads(pathlib.Path(a.load).read_text())
    else:
        assert a.first >= 600, "trials 0..599 were used before this study"
        jobs = [(a.samples, t, variants) for t in range(a.first, a.last)]
        with Pool(a.jobs) as pool:
            rows = pool.map(trial, jobs)
        for r in rows:
            r["samples_counted"] = a.samples - PAST
        if a.out:
            pathlib.Path(a.out).write_text(json.dumps(rows))
    print(f"{SYSTEM} T={a.samples}, fresh trials {rows[0]['trial']}..{rows[-1]['trial']} ({len(rows)})")
    report(rows, variants)


if __name__ == "__main__":
    main()
