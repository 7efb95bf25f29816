"""kfsc.validate and kfsc.forecast, against independent computations (statsmodels'
acorr_ljungbox, a numpy Hosking statistic, numpy fit percent), and missing values."""

from __future__ import annotations

import numpy as np
import pytest

import kfsc

acorr = pytest.importorskip("statsmodels.stats.diagnostic")

TWO = dict(
    A=[[0.7, 0.2], [-0.1, 0.5]],
    C=[[1.0, 0.0], [0.3, 1.0]],
    K=[[0.4, 0.1], [0.0, 0.3]],
    R=[[1.0, 0.2], [0.2, 0.5]],
)


def normalised_innovations(f: kfsc.Filter, y: np.ndarray) -> np.ndarray:
    """R^-1/2 (y - y^) for a CE filter with L = K^ (its innovation covariance is R^)."""
    w, v = np.linalg.eigh(f.model.R)
    return (y - f.predict(y)) @ (v @ np.diag(w**-0.5) @ v.T).T


def hosking(e: np.ndarray, lags: int) -> float:
    t = e.shape[0]
    c = e - e.mean(axis=0)
    cov = [c[l:].T @ c[: t - l] / t for l in range(lags + 1)]
    inv = np.linalg.inv(cov[0])
    return t * t * sum(np.trace(cov[l].T @ inv @ cov[l] @ inv) / (t - l) for l in range(1, lags + 1))


def test_ljung_box_equals_statsmodels(paper: kfsc.InnovationsModel) -> None:
    y = paper.simulate(3000, seed=5)
    f = kfsc.ce_filter(paper)
    v = kfsc.validate(f, y, lags=12)
    nu = normalised_innovations(f, y)[:, 0]
    ref = acorr.acorr_ljungbox(nu, lags=[12], return_df=True)
    assert v["ljung_box"]["statistic"] == pytest.approx(float(ref["lb_stat"].iloc[0]), rel=1e-10)
    assert v["ljung_box"]["p_value"] == pytest.approx(float(ref["lb_pvalue"].iloc[0]), rel=1e-8)
    assert v["ljung_box"]["dof"] == 12 and v["ljung_box"]["lags"] == 12
    assert v["nis"]["mean"] == pytest.approx(float(np.mean(nu**2)), rel=1e-10)


def test_hosking_for_two_outputs_and_fit_percent() -> None:
    truth = kfsc.InnovationsModel(**TWO)
    y = truth.simulate(2000, seed=9)
    f = kfsc.ce_filter(truth)
    v = kfsc.validate(f, y, lags=8, horizon=1)
    nu = normalised_innovations(f, y)
    assert v["ljung_box"]["statistic"] == pytest.approx(hosking(nu, 8), rel=1e-10)
    assert v["ljung_box"]["dof"] == 4 * 8
    y_hat = f.predict(y)
    fit = 100 * (1 - np.linalg.norm(y - y_hat, axis=0) / np.linalg.norm(y - y.mean(axis=0), axis=0))
    np.testing.assert_allclose(v["fit_percent"]["one_step"], fit, rtol=1e-12)
    assert v["fit_percent"]["k_step"] == v["fit_percent"]["one_step"]
    assert set(v) == {
        "samples", "rows_used", "skip", "innovation_covariance", "ljung_box", "autocorrelation", "nis", "fit_percent",
    }


def test_masked_array_is_nan(paper: kfsc.InnovationsModel) -> None:
    y = paper.simulate(1500, seed=3)
    f = kfsc.ce_filter(paper)
    mask = np.zeros_like(y, dtype=bool)
    mask[200:260] = True
    nan = y.copy()
    nan[mask] = np.nan
    a = kfsc.validate(f, nan)
    b = kfsc.validate(f, np.ma.masked_array(y, mask=mask))
    assert a == b and a["rows_used"] == 1500 - 60
    fa = kfsc.forecast(f, nan, steps=4)
    fb = kfsc.forecast(f, np.ma.masked_array(y, mask=mask), steps=4)
    np.testing.assert_array_equal(fa["mean"], fb["mean"])
    with pytest.raises(ValueError, match="finite"):
        kfsc.validate(f, np.where(mask, np.inf, y))


def test_masked_inputs_are_missing_not_their_hidden_values() -> None:
    # A masked entry of u is a missing input, an error naming u; its hidden value was used (a
    # fuzzing find). A masked y inside a list of trajectories is a missing output, like NaN.
    truth = kfsc.InnovationsModel([[0.8]], [[1.0]], [[0.5]], [[1.0]], B=[[1.0]], D=[[0.0]])
    u = np.random.default_rng(1).standard_normal((800, 1))
    y = truth.simulate(800, seed=1, u=u)
    masked = np.ma.masked_array(u, mask=np.zeros_like(u, dtype=bool))
    masked.mask[10, 0] = True
    with pytest.raises(ValueError, match="`u`.*row 10"):
        kfsc.identify(y, 1, u=masked)
    f = kfsc.ce_filter(kfsc.identify(y, 1, u=u))
    with pytest.raises(ValueError, match="`u`"):
        f.predict(y, u=masked)
    np.testing.assert_array_equal(kfsc.identify(y, 1, u=np.ma.masked_array(u)).A, kfsc.identify(y, 1, u=u).A)
    ys = [y[:400].copy(), y[400:].copy()]
    nan = [a.copy() for a in ys]
    nan[0][100, 0] = np.nan
    mask = np.zeros_like(ys[0], dtype=bool)
    mask[100, 0] = True
    both = [np.ma.masked_array(ys[0], mask=mask), ys[1]]
    no_inputs = kfsc.identify(nan, 1, refine="none")
    np.testing.assert_array_equal(kfsc.identify(both, 1, refine="none").A, no_inputs.A)


def test_forecast_follows_the_model(paper: kfsc.InnovationsModel) -> None:
    y = paper.simulate(400, seed=1)
    f = kfsc.ce_filter(paper)
    fc = kfsc.forecast(f, y, steps=5)
    a, c, k, r = paper.A, paper.C, paper.K, paper.R
    x = np.zeros(3)
    for yk in y:
        x = a @ x + k @ (yk - c @ x)
    np.testing.assert_allclose(fc["state"], x, rtol=1e-10, atol=1e-10)
    p = np.zeros((3, 3))
    for i in range(5):
        np.testing.assert_allclose(fc["mean"][i], c @ x, rtol=1e-10)
        np.testing.assert_allclose(fc["covariance"][i], c @ p @ c.T + r, rtol=1e-10)
        x, p = a @ x, a @ p @ a.T + k @ r @ k.T
    np.testing.assert_allclose(fc["std"][:, 0], np.sqrt(fc["covariance"][:, 0, 0]))
    np.testing.assert_array_equal(f.forecast(y, steps=5)["mean"], fc["mean"])
    with pytest.raises(ValueError, match="steps"):
        kfsc.forecast(f, y, steps=0)


def test_identify_drops_windows_with_gaps(paper: kfsc.InnovationsModel) -> None:
    y = paper.simulate(20000, seed=4)
    gappy = y.copy()
    gappy[5000:6000] = np.nan
    full = kfsc.identify(y, order=3)
    gap = kfsc.identify(gappy, order=3)
    # Two complete segments, 5000 and 14000 rows: 2 * 9 columns lost at their ends.
    assert gap.columns == 19000 - 2 * 9
    masked = kfsc.identify(np.ma.masked_invalid(gappy), order=3)
    np.testing.assert_array_equal(masked.A, gap.A)
    markov = lambda m: np.concatenate([m.C @ np.linalg.matrix_power(m.A, i) @ m.K for i in range(20)])
    assert np.linalg.norm(markov(gap) - markov(full)) < 0.05 * np.linalg.norm(markov(paper))
    mostly = y.copy()
    mostly[np.arange(20000) % 3 != 0] = np.nan
    with pytest.raises(ValueError, match="too few complete windows"):
        kfsc.identify(mostly, order=3)
