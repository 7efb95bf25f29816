"""Measured inputs from Python: models with B, D, identification with u, filters and
evaluation with inputs, and a comparison with a peer PO-MOESP implementation (nfoursid)."""

from __future__ import annotations

import pickle

import numpy as np
import pandas as pd
import pytest
import scipy.linalg
from nfoursid.nfoursid import NFourSID

import kfsc

SISO = {
    "A": [[0.8, 0.2, 0.0], [0.0, -0.5, 0.0], [0.0, 0.0, 0.3]],
    "C": [[1.0, 1.0, 1.0]],
    "K": [[0.5], [-0.3], [0.1]],
    "R": [[1.0]],
    "B": [[1.0], [1.0], [1.0]],
    "D": [[0.4]],
}
MIMO = {
    "A": [[0.7, 0.2, 0.0], [0.0, -0.5, 0.3], [0.0, 0.0, 0.3]],
    "C": [[1.0, 0.0, 1.0], [0.0, 1.0, 0.5]],
    "K": [[0.4, 0.1], [0.0, 0.3], [0.2, 0.0]],
    "R": [[1.0, 0.2], [0.2, 0.5]],
    "B": [[1.0, 0.0], [0.5, 1.0], [-1.0, 0.3]],
    "D": [[0.4, 0.0], [0.1, -0.2]],
}


def input_markov(a, b, c, d, count: int = 10) -> np.ndarray:
    """D, C B, C A B, ...: the basis-free input response, shape (count + 1, m, m_u)."""
    out = [np.asarray(d)]
    ab = np.asarray(b)
    for _ in range(count):
        out.append(np.asarray(c) @ ab)
        ab = np.asarray(a) @ ab
    return np.array(out)


def data(system: dict, samples: int, seed: int) -> tuple[kfsc.InnovationsModel, np.ndarray, np.ndarray]:
    truth = kfsc.InnovationsModel(**system)
    mu = truth.B.shape[1]
    u = np.random.default_rng(10_000 + seed).standard_normal((samples, mu))
    return truth, truth.simulate(samples, seed=seed, u=u), u


def test_models_carry_b_and_d_and_round_trip_through_pickle():
    m = kfsc.InnovationsModel(**SISO)
    assert m.B.shape == (3, 1) and m.D.shape == (1, 1)
    assert kfsc.InnovationsModel(**{k: v for k, v in SISO.items() if k not in "BD"}).B.shape == (3, 0)
    back = pickle.loads(pickle.dumps(m))
    np.testing.assert_array_equal(back.B, m.B)
    np.testing.assert_array_equal(back.D, m.D)
    noise = kfsc.NoiseModel(A=SISO["A"], C=SISO["C"], Q=np.eye(3) * 0.1, R=[[1.0]], B=SISO["B"])
    np.testing.assert_array_equal(noise.D, [[0.0]])
    np.testing.assert_array_equal(noise.to_innovations().B, noise.B)
    with pytest.raises(ValueError, match="`D` was given without `B`"):
        kfsc.InnovationsModel(A=[[0.5]], C=[[1.0]], K=[[0.1]], R=[[1.0]], D=[[1.0]])
    with pytest.raises(ValueError, match="pass `u`"):
        m.simulate(10)
    with pytest.raises(ValueError, match="`u`"):
        m.simulate(10, u=np.zeros((9, 1)))


def test_identify_recovers_the_input_response_and_records_its_defaults():
    truth, y, u = data(SISO, 20_000, 1)
    ident = kfsc.identify(y, order=3, past=8, future=8, u=u)
    # The default with u, as without: prediction-error refinement, with its report.
    assert ident.refinement is not None and ident.refinement["cost_after"] <= ident.refinement["cost_before"]
    assert kfsc.identify(y, order=3, past=8, future=8, u=u, refine="none").refinement is None
    want = input_markov(truth.A, truth.B, truth.C, truth.D)
    got = input_markov(ident.A, ident.B, ident.C, ident.D)
    # About 1% relative error at T = 2e4 (the 1/sqrt(T) slope is tested in the Rust crate).
    assert np.abs(got - want).max() < 0.05 * np.abs(want).max()
    np.testing.assert_array_equal(ident.y_mean, [0.0])
    back = pickle.loads(pickle.dumps(ident))
    np.testing.assert_array_equal(back.B, ident.B)
    np.testing.assert_array_equal(back.u_mean, ident.u_mean)
    detrended = kfsc.identify(y + 3.0, order=3, past=8, future=8, u=u - 1.0, detrend="mean")
    assert abs(detrended.y_mean[0] - 3.0 - y.mean()) < 1e-12
    with pytest.raises(ValueError, match="persistently exciting"):
        kfsc.identify(y, order=3, u=np.ones_like(u))
    with pytest.raises(ValueError, match="`u`"):
        kfsc.identify(y, order=3, u=u[:-1])
    bad = u.copy()
    bad[5, 0] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        kfsc.identify(y, order=3, u=bad)
    with pytest.raises(ValueError, match="inputs"):
        kfsc.identify(y, order=3, u=[u, u])


def test_filters_predict_with_inputs_and_apply_the_means():
    truth, y, u = data(SISO, 5000, 2)
    ident = kfsc.identify(y + 2.0, order=3, past=8, future=8, u=u + 5.0, detrend="mean")
    plain = kfsc.identify(y, order=3, past=8, future=8, u=u, detrend="mean")
    for design in (kfsc.ce_filter, kfsc.robust_filter):
        shifted = design(ident).predict(y + 2.0, u + 5.0)
        base = design(plain).predict(y, u)
        np.testing.assert_allclose(shifted - 2.0, base, atol=1e-6)
        with pytest.raises(ValueError, match="pass `u`"):
            design(ident).predict(y)
    # The exact model's filters have no input error: J = 0 for the CE filter.
    ev = kfsc.evaluate(truth, kfsc.ce_filter(truth), basis="true", input_covariance=[[4.0]])
    assert ev["j_state"] < 1e-9
    with pytest.raises(ValueError, match="input_covariance"):
        kfsc.evaluate(truth, kfsc.ce_filter(truth), basis="true")


def nfoursid_predictor(y: np.ndarray, u: np.ndarray, order: int, rows: int):
    """nfoursid's (A, B, C, D) and the stationary Kalman gain of its noise covariance."""
    m, mu = y.shape[1], u.shape[1]
    frame = pd.DataFrame(np.hstack([u, y]), columns=[f"u{i}" for i in range(mu)] + [f"y{i}" for i in range(m)])
    peer = NFourSID(frame, output_columns=[f"y{i}" for i in range(m)], input_columns=[f"u{i}" for i in range(mu)],
                    num_block_rows=rows)
    peer.subspace_identification()
    ss, cov = peer.system_identification(rank=order)
    r, s, q = cov[:m, :m], cov[m:, :m], cov[m:, m:]
    p = scipy.linalg.solve_discrete_are(ss.a.T, ss.c.T, q, r, s=s)
    gain = (ss.a @ p @ ss.c.T + s) @ np.linalg.inv(ss.c @ p @ ss.c.T + r)
    return ss, gain


def one_step_mse(a, b, c, d, gain, y, u) -> float:
    x = np.zeros(a.shape[0])
    err = 0.0
    for k in range(y.shape[0]):
        e = y[k] - c @ x - d @ u[k]
        err += float(e @ e)
        x = a @ x + b @ u[k] + gain @ e
    return err / y.shape[0]


@pytest.mark.parametrize("system", [SISO, MIMO], ids=["siso", "2x2"])
def test_as_good_as_nfoursid_on_the_same_data(system):
    # Same data, same horizons (nfoursid's num_block_rows = p = f), T = 4000 (nfoursid forms a
    # dense SVD whose cost grows with T^2). Both are consistent estimators of the same
    # basis-free input response D, C A^k B: measured, each is 1.5-5% off the truth here and
    # they differ by 0.2-2%, so 10% (errors) and 6% (difference) leave a factor 2-3 of
    # statistical margin. On fresh data the one-step predictors' mean square errors differ by
    # about 0.1%; the sampling error of such an MSE is sqrt(2 / 4000) = 2.2% of tr R, and the
    # paired difference of two near-optimal predictors on the same data is far smaller.
    truth, y, u = data(system, 4000, 3)
    _, y_val, u_val = data(system, 4000, 4)
    ident = kfsc.identify(y, order=3, past=8, future=8, u=u, refine="pem")
    assert ident.refinement["iterations"] > 0
    ss, peer_gain = nfoursid_predictor(y, u, order=3, rows=8)
    want = input_markov(truth.A, truth.B, truth.C, truth.D)
    ours = input_markov(ident.A, ident.B, ident.C, ident.D)
    theirs = input_markov(ss.a, ss.b, ss.c, ss.d)
    scale = np.abs(want).max()
    err_ours, err_theirs = np.abs(ours - want).max() / scale, np.abs(theirs - want).max() / scale
    assert err_ours < 0.1 and err_theirs < 0.1, (err_ours, err_theirs)
    assert np.abs(ours - theirs).max() / scale < 0.06
    pred = kfsc.ce_filter(ident).predict(y_val, u_val)
    mse_ours = float(np.mean(np.sum((y_val - pred) ** 2, axis=1)))
    mse_theirs = one_step_mse(ss.a, ss.b, ss.c, ss.d, peer_gain, y_val, u_val)
    # The optimal predictor's error is tr R.
    assert mse_ours < 1.08 * float(np.trace(truth.R)), mse_ours
    assert mse_ours < 1.01 * mse_theirs, (mse_ours, mse_theirs)


def test_the_bd_route_is_reported() -> None:
    # An unstable truth (poles 1.02 and 0.5, D = 0.3) over a short, low-noise record: B, D
    # come from the estimated states (the simulated regressors of A^ would grow without
    # bound), and the model says so; a stable truth takes the simulation route; output-only
    # models have no input record.
    unstable = kfsc.InnovationsModel(
        [[1.02, 0.1], [0.0, 0.5]], [[1.0, 1.0]], [[0.6], [0.1]], [[0.0025]], B=[[1.0], [1.0]], D=[[0.3]]
    )
    u = np.random.default_rng(3).standard_normal((400, 1))
    y = unstable.simulate(400, seed=4, allow_unstable=True, u=u)
    ident = kfsc.identify(y, order=2, past=4, future=4, u=u)
    assert ident.bd_route == "state_sequence"
    assert abs(ident.D[0, 0] - 0.3) < 0.02
    assert np.max(np.abs(np.linalg.eigvals(ident.A - ident.K @ ident.C))) < 1.0
    stable = kfsc.InnovationsModel(
        [[0.8, 0.1], [0.0, 0.5]], [[1.0, 1.0]], [[0.6], [0.1]], [[1.0]], B=[[1.0], [1.0]], D=[[0.3]]
    )
    u2 = np.random.default_rng(6).standard_normal((2000, 1))
    assert kfsc.identify(stable.simulate(2000, seed=5, u=u2), order=2, u=u2).bd_route == "simulation"
    output_only = kfsc.InnovationsModel([[0.8, 0.1], [0.0, 0.5]], [[1.0, 1.0]], [[0.6], [0.1]], [[1.0]])
    assert kfsc.identify(output_only.simulate(2000, seed=5), order=2).bd_route is None


def test_forecast_with_inputs_follows_the_model_over_the_future_inputs():
    truth, y, u = data(MIMO, 600, 7)
    f = kfsc.ce_filter(truth)
    t, h = 500, 6
    fc = kfsc.forecast(f, y[:t], u=u[:t], u_future=u[t : t + h])
    assert fc["mean"].shape == (h, 2) and fc["covariance"].shape == (h, 2, 2)
    # Independently, in numpy: the predictor x+ = A x + B u + G (y - C x - D u) from x = 0
    # with the filter's gain G, then the model without innovations over the future inputs.
    a, b, c, d = (np.asarray(truth.A), np.asarray(truth.B), np.asarray(truth.C), np.asarray(truth.D))
    g = np.asarray(f.gain)
    x = np.zeros(3)
    for k in range(t):
        x = a @ x + b @ u[k] + g @ (y[k] - c @ x - d @ u[k])
    np.testing.assert_allclose(fc["state"], x, rtol=1e-10, atol=1e-10)
    for i in range(h):
        np.testing.assert_allclose(fc["mean"][i], c @ x + d @ u[t + i], rtol=1e-10, atol=1e-10)
        x = a @ x + b @ u[t + i]
    # The bands are the output-only model's: the future inputs are known.
    plain = kfsc.InnovationsModel(A=truth.A, C=truth.C, K=truth.K, R=truth.R)
    np.testing.assert_allclose(fc["covariance"], kfsc.forecast(kfsc.ce_filter(plain), y[:t], h)["covariance"], rtol=1e-12)
    np.testing.assert_allclose(f.forecast(y[:t], u=u[:t], u_future=u[t : t + h])["mean"], fc["mean"])


def test_forecast_with_inputs_applies_the_means_and_needs_the_future_inputs():
    truth, y, u = data(SISO, 3006, 4)
    ident = kfsc.identify(y[:3000] + 2.0, order=3, past=8, future=8, u=u[:3000] + 5.0, detrend="mean")
    plain = kfsc.identify(y[:3000], order=3, past=8, future=8, u=u[:3000], detrend="mean")
    shifted = kfsc.forecast(kfsc.ce_filter(ident), y[:3000] + 2.0, u=u[:3000] + 5.0, u_future=u[3000:] + 5.0)
    base = kfsc.forecast(kfsc.ce_filter(plain), y[:3000], u=u[:3000], u_future=u[3000:])
    np.testing.assert_allclose(shifted["mean"] - 2.0, base["mean"], atol=1e-6)
    f = kfsc.ce_filter(ident)
    with pytest.raises(ValueError, match="u_future"):
        kfsc.forecast(f, y[:3000], 6, u=u[:3000])
    with pytest.raises(ValueError, match="pass `u`"):
        kfsc.forecast(f, y[:3000], u_future=u[3000:])
    with pytest.raises(ValueError, match=r"`u_future` must have shape \(4, 1\)"):
        kfsc.forecast(f, y[:3000], 4, u=u[:3000], u_future=u[3000:])
    output_only = kfsc.ce_filter(kfsc.InnovationsModel(A=truth.A, C=truth.C, K=truth.K, R=truth.R))
    with pytest.raises(ValueError, match="no input"):
        kfsc.forecast(output_only, y[:3000], 6, u_future=u[3000:])
    with pytest.raises(TypeError, match="steps"):
        kfsc.forecast(output_only, y[:3000])
