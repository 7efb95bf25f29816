"""kfsc on two recordings no one on the project produced (docs/real-data.md).

Data: statsmodels' bundled datasets (installed with statsmodels, read offline):
  * sunspots: yearly mean sunspot numbers 1700-2008 (statsmodels.datasets.sunspots);
  * macrodata: US quarterly real GDP and real consumption 1959Q1-2009Q3
    (statsmodels.datasets.macrodata), as quarterly growth in percent, 100 diff(log).

For each: the record is split into a training part and a held-out tail; the training mean
is removed (kfsc's models have no constant term); kfsc identifies a model on the training
part (order from `kfsc order`'s singular value rule), designs the CE filter, validates it on
the held-out tail (the filter runs over the whole record so that it is warmed up, and the
statistics use the tail only: `skip` = training length), and forecasts the tail from the
end of the training part. The held-out one-step prediction error is compared, through the
same Kalman predictor, with statsmodels' SARIMAX / VARMAX maximum likelihood and nfoursid
at the same order, and with the naive prediction (the training mean).

Usage:  python examples/real_data.py [--kfsc PATH_TO_KFSC_BINARY] [--out docs/figures/real-data]
With --kfsc, the CLI draws the figures (order, validation, forecast) into --out.
Needs: kfsc (the Python extension), numpy, pandas, statsmodels, nfoursid.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import subprocess
import tempfile
import warnings

import numpy as np

import kfsc


def load_sunspots() -> tuple[np.ndarray, int, int]:
    import statsmodels.api as sm

    y = sm.datasets.sunspots.load_pandas().data["SUNACTIVITY"].to_numpy(float)[:, None]
    return y, 250, 12  # train 1700-1949, held out 1950-2008; past = future = 12 (the ~11-year cycle)


def load_macro() -> tuple[np.ndarray, int, int]:
    import statsmodels.api as sm

    d = sm.datasets.macrodata.load_pandas().data
    y = 100 * np.diff(np.log(d[["realgdp", "realcons"]].to_numpy(float)), axis=0)
    return y, 160, 6  # train 1959Q2-1999Q1, held out 1999Q2-2009Q3


def observer_form(phis, thetas, sigma):
    """ARMA/VARMA coefficient matrices to the innovations form (as benches/accuracy)."""
    m = sigma.shape[0]
    r = max(len(phis), len(thetas), 1)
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


def fit_statsmodels(y: np.ndarray, n: int):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        if y.shape[1] == 1:
            from statsmodels.tsa.statespace.sarimax import SARIMAX

            res = SARIMAX(y[:, 0], order=(n, 0, n), trend="n").fit(disp=False)
            phis = [np.array([[v]]) for v in res.arparams]
            thetas = [np.array([[v]]) for v in res.maparams]
            sigma = np.array([[res.params[-1]]])
            name = f"statsmodels SARIMAX({n},0,{n})"
        else:
            from statsmodels.tsa.statespace.varmax import VARMAX

            m = y.shape[1]
            p = max(n // m, 1)
            res = VARMAX(y, order=(p, 0), trend="n").fit(disp=False, maxiter=500)
            phis = list(res.coefficient_matrices_var)
            thetas = []
            sigma = np.array(res.filter_results.state_cov[:m, :m, 0])
            name = f"statsmodels VARMAX({p},0)"
    return name, observer_form(phis, thetas, sigma)


def fit_nfoursid(y: np.ndarray, n: int, rows: int):
    import pandas as pd
    from nfoursid.nfoursid import NFourSID

    m = y.shape[1]
    cols = [f"y{i}" for i in range(m)]
    nf = NFourSID(pd.DataFrame(y, columns=cols), output_columns=cols, num_block_rows=rows)
    nf.subspace_identification()
    ss, cov = nf.system_identification(rank=n)
    r, s, q = cov[:m, :m], cov[m:, :m], cov[m:, m:]
    model = kfsc.NoiseModel(ss.a, ss.c, 0.5 * (q + q.T), 0.5 * (r + r.T), s).to_innovations()
    return f"nfoursid (block rows {rows})", model


def held_out_rmse(model, y: np.ndarray, train: int) -> list[float]:
    """RMSE of the model's Kalman one-step predictions on rows train.. (run over all rows)."""
    f = kfsc.ce_filter(model)
    e = y[train:] - f.predict(y)[train:]
    return [float(v) for v in np.sqrt(np.mean(e**2, axis=0))]


def run_cli(binary: str, name: str, y: np.ndarray, train: int, past: int, order: int, out: pathlib.Path) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        t = pathlib.Path(tmp)
        np.savetxt(t / "train.csv", y[:train], delimiter=",")
        np.savetxt(t / "all.csv", y, delimiter=",")
        run = lambda *a: subprocess.run([binary, *map(str, a)], check=True, capture_output=True, text=True).stdout
        (out / f"{name}_order.txt").write_text(run("order", t / "train.csv", "--past", past, "--future", past, "-o", t / "order"))
        run("identify", t / "train.csv", "--order", order, "--past", past, "--future", past, "-o", t / "model.json")
        run("design", t / "model.json", "-o", t / "filter.json")
        run("validate", t / "filter.json", t / "all.csv", "--skip", train, "--lags", 10, "--horizon", 2, "-o", t / "val")
        run("forecast", t / "filter.json", t / "train.csv", "--steps", len(y) - train, "--figure", out / f"{name}_forecast.svg")
        for src, dst in [("order/order.svg", "order"), ("val/innovations_acf.svg", "acf"), ("val/prediction.svg", "prediction")]:
            (out / f"{name}_{dst}.svg").write_bytes((t / src).read_bytes())


def study(name: str, y: np.ndarray, train: int, past: int, args) -> dict:
    mean = y[:train].mean(axis=0)
    y = y - mean
    ident = kfsc.identify(y[:train], order="auto", past=past, future=past)
    n = ident.order
    f = kfsc.ce_filter(ident)
    v = kfsc.validate(f, y, lags=10, horizon=2, skip=train)
    fc = kfsc.forecast(f, y[:train], steps=len(y) - train)
    inside = np.abs(y[train:] - fc["mean"]) <= 2 * fc["std"]
    # The default refine="auto" refines only from 100 counted output values per free
    # parameter (docs/accuracy.md); both records here are shorter, so PEM is also shown.
    auto = ident.auto_refine
    label = "kfsc defaults (" + ("subspace + PEM" if auto is None or auto["refined"] else "subspace") + ")"
    peers = {label: held_out_rmse(ident.model, y, train)}
    pem = kfsc.identify(y[:train], order=n, past=past, future=past, refine="pem")
    peers["kfsc refine='pem'"] = held_out_rmse(pem.model, y, train)
    for fit in (lambda: fit_statsmodels(y[:train], n), lambda: fit_nfoursid(y[:train], n, past)):
        try:
            label, model = fit()
            peers[label] = held_out_rmse(model, y, train)
        except Exception as e:  # a peer that fails is reported, not hidden
            peers[f"failed: {type(e).__name__}"] = [float("nan")] * y.shape[1]
            print(f"{name}: a peer failed: {e}")
    peers["naive (training mean)"] = [float(x) for x in np.sqrt(np.mean(y[train:] ** 2, axis=0))]
    if args.kfsc:
        run_cli(args.kfsc, name, y, train, past, n, pathlib.Path(args.out))
    return {
        "samples": len(y),
        "train": train,
        "past_future": past,
        "order_rule": n,
        "singular_values": [float(s) for s in ident.singular_values],
        "ljung_box": v["ljung_box"],
        "nis": v["nis"],
        "fit_percent": v["fit_percent"],
        "forecast_inside_2sigma": float(inside.mean()),
        "held_out_rmse": peers,
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--kfsc", help="path to the kfsc binary (draws the figures)")
    p.add_argument("--out", default="docs/figures/real-data")
    args = p.parse_args()
    pathlib.Path(args.out).mkdir(parents=True, exist_ok=True)
    results = {}
    for name, loader in [("sunspots", load_sunspots), ("macro", load_macro)]:
        y, train, past = loader()
        results[name] = study(name, y, train, past, args)
    text = json.dumps(results, indent=2)
    (pathlib.Path(args.out) / "results.json").write_text(text + "\n")
    print(text)


if __name__ == "__main__":
    main()
