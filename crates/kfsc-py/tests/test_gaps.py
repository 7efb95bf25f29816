"""Missing outputs in Filter.predict (NaN and numpy masked entries, with and without
measured inputs) and kfsc.validate with inputs: the innovations' cross-correlation with u."""

from __future__ import annotations

import numpy as np
import pytest

import kfsc

SISO = {
    "A": [[0.8, 0.2, 0.0], [0.0, -0.5, 0.0], [0.0, 0.0, 0.3]],
    "C": [[1.0, 1.0, 1.0]],
    "K": [[0.5], [-0.3], [0.1]],
    "R": [[1.0]],
    "B": [[1.0], [1.0], [1.0]],
    "D": [[0.4]],
}


def check_gappy(full: np.ndarray, gappy: np.ndarray, first_gap: int) -> None:
    assert np.all(np.isfinite(gappy))
    # y^_k uses y_0 .. y_{k-1}: identical through the first missing row, different after.
    np.testing.assert_allclose(gappy[: first_gap + 1], full[: first_gap + 1], rtol=1e-12, atol=1e-12)
    assert np.max(np.abs(gappy[first_gap + 1 :] - full[first_gap + 1 :])) > 1e-6


@pytest.mark.parametrize("design", ["ce", "robust"])
def test_predict_skips_nan_and_masked_entries(paper: kfsc.InnovationsModel, design: str) -> None:
    f = kfsc.ce_filter(paper) if design == "ce" else kfsc.robust_filter(paper)
    y = paper.simulate(800, seed=11)
    full = f.predict(y)
    mask = np.zeros(y.shape, dtype=bool)
    mask[300:320] = True
    mask[500] = True
    nan = np.where(mask, np.nan, y)
    a = f.predict(nan)
    check_gappy(full, a, 300)
    b = f.predict(np.ma.masked_array(y, mask=mask))
    np.testing.assert_array_equal(a, b)
    with pytest.raises(ValueError):
        f.predict(np.where(mask, np.inf, y))


def test_predict_with_inputs_and_gaps() -> None:
    truth = kfsc.InnovationsModel(**SISO)
    u = np.random.default_rng(2).standard_normal((800, 1))
    y = truth.simulate(800, seed=12, u=u)
    for f in (kfsc.ce_filter(truth), kfsc.robust_filter(truth)):
        full = f.predict(y, u)
        gappy = y.copy()
        gappy[200:230] = np.nan
        check_gappy(full, f.predict(gappy, u), 200)
        with pytest.raises(ValueError):
            f.predict(gappy)  # a model with inputs needs them
        bad_u = u.copy()
        bad_u[5] = np.nan
        with pytest.raises(ValueError):
            f.predict(y, bad_u)  # a missing input is not allowed


def test_validate_with_inputs_cross_correlation() -> None:
    rng = np.random.default_rng(7)
    truth = kfsc.InnovationsModel(**SISO)
    wrong = kfsc.InnovationsModel(**{**SISO, "B": [[0.0], [1.0], [1.0]]})
    # 40 runs x 21 lags = 840 correlations of the exact model, each outside the 99% band
    # with probability about 0.01: Binomial(840, 0.01), mean 8.4; [0, 22] holds it with
    # probability above 0.999.
    outside = 0
    for seed in range(40):
        u = rng.standard_normal((2000, 1))
        y = truth.simulate(2000, seed=seed, u=u)
        v = kfsc.validate(kfsc.ce_filter(truth), y, u, lags=20, skip=20)
        x = v["input_cross_correlation"]
        assert x["lags"] == 20 and len(x["values"]) == 1 and len(x["values"][0][0]) == 21
        assert x["band_99"] == pytest.approx(2.5758293035489004 / np.sqrt(1980), rel=1e-12)
        r = np.asarray(x["values"][0][0])
        outside += int(np.sum(np.abs(r) > x["band_99"]))
        if seed == 0:
            # An independent computation of the lag-l cross-correlation.
            f = kfsc.ce_filter(truth)
            assert x is not None and v["innovation_covariance"][0][0] == pytest.approx(1.0, rel=1e-9)
            e = (y - f.predict(y, u))[20:, 0]  # S = R = 1 for the exact CE filter (L = K)
            uu = u[:, 0]
            e_c, u_c = e - e.mean(), uu - uu.mean()
            for lag in (0, 1, 5):
                # Steps k = 20 .. 1999 against u_{k - lag}.
                want = np.sum(e_c * u_c[20 - lag : 2000 - lag]) / (len(e) * e.std() * uu.std())
                assert r[lag] == pytest.approx(want, abs=1e-10)
            vw = kfsc.validate(kfsc.ce_filter(wrong), y, u, lags=20, skip=20)
            rw = np.asarray(vw["input_cross_correlation"]["values"][0][0])
            assert np.max(np.abs(rw)) > 5 * x["band_99"], rw
    assert outside <= 22, outside
    out_only = kfsc.InnovationsModel(**{k: v for k, v in SISO.items() if k not in "BD"})
    assert "input_cross_correlation" not in kfsc.validate(kfsc.ce_filter(out_only), y)
    with pytest.raises(ValueError, match="`u`"):
        kfsc.validate(kfsc.ce_filter(truth), y)
    with pytest.raises(ValueError, match="`u`"):
        kfsc.validate(kfsc.ce_filter(out_only), y, u)
