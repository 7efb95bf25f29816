"""Agreement with the independent reference implementation on tests/data/ (see its
README.md): only basis-free quantities, to 1e-8 relative for identification, CE filter and
its J, and to the SOCP's accuracy (1e-5) for the robust filter."""

from __future__ import annotations

import json
from typing import Any

import numpy as np
import pytest

import kfsc
from conftest import DATA, markov

NAMES = [
    "paper_T2000",
    "paper_T2000_identity",
    "paper_T20000",
    "paper_T500_riccati",
    "paper_T500_relaxed",
    "noise2x3_T4000",
    "noise2x3_two",
]

REL_ID = 1e-8
REL_SOCP = 1e-5


def load(name: str) -> dict[str, Any]:
    return json.loads((DATA / f"{name}.expected.json").read_text())


def data(fx: dict[str, Any]) -> np.ndarray | list[np.ndarray]:
    files = fx["data"]
    if isinstance(files, str):
        return np.loadtxt(DATA / files, delimiter=",", ndmin=2)
    return [np.loadtxt(DATA / f, delimiter=",", ndmin=2) for f in files]


def truth(fx: dict[str, Any]) -> kfsc.InnovationsModel:
    s = fx["system"]
    return kfsc.InnovationsModel(s["A"], s["C"], s["K"], s["R"])


def identified(fx: dict[str, Any]) -> kfsc.IdentifiedModel:
    # The fixtures hold the paper's pipeline (Algorithm 1's K^, R^, no refinement).
    return kfsc.identify(
        data(fx),
        fx["order"],
        past=fx["past"],
        future=fx["future"],
        weighting=fx["weighting"],
        noise="algorithm1",
        refine="none",
    )


def close(got: float, want: float, rel: float) -> None:
    assert abs(got - want) <= rel * abs(want), f"got {got!r}, reference {want!r}"


def close_list(got: np.ndarray, want: Any, rel: float) -> None:
    """Entrywise, relative to the largest entry of the list."""
    want = np.asarray(want, dtype=float)
    assert got.shape == want.shape
    scale = np.max(np.abs(want))
    assert np.max(np.abs(got - want)) <= rel * scale, np.max(np.abs(got - want)) / scale


@pytest.mark.parametrize("name", NAMES)
def test_identification(name: str) -> None:
    fx = load(name)
    exp = fx["identified"]
    id_ = identified(fx)
    close_list(markov(id_.A, id_.C, id_.K), exp["markov_CAkK"], REL_ID)
    r_ref = np.asarray(exp["R"])
    assert np.max(np.abs(id_.R - r_ref)) <= REL_ID * np.max(np.abs(r_ref))
    sv_ref = np.asarray(exp["singular_values"])
    assert id_.singular_values.shape == sv_ref.shape
    assert np.max(np.abs(id_.singular_values - sv_ref)) <= REL_ID * sv_ref[0]
    close(id_.model.rho_closed_loop, exp["rho_A_minus_KC"], REL_ID)
    samples = fx["samples"]
    assert id_.samples == (sum(samples) if isinstance(samples, list) else samples)
    assert id_.order == fx["order"] and id_.past == fx["past"] and id_.future == fx["future"]
    assert id_.weighting == fx["weighting"]
    assert id_.observability.shape == (id_.C.shape[0] * fx["future"], fx["order"])


@pytest.mark.parametrize("name", NAMES)
def test_ce_filter_and_its_error(name: str) -> None:
    fx = load(name)
    exp = fx["ce"]
    id_ = identified(fx)
    ce = kfsc.ce_filter(id_)
    assert ce.kind == "ce"
    assert ce.used_riccati is exp["used_riccati"]
    assert ce.rho_closed_loop is not None
    close(ce.rho_closed_loop, exp["rho_closed_loop"], REL_ID)
    gain = ce.gain
    assert gain is not None
    closed = id_.A - gain @ id_.C
    close_list(markov(closed, id_.C, gain), exp["markov_C_AmLC_k_L"], REL_ID)
    j = kfsc.evaluate(truth(fx), ce)
    assert j["stable"] is True and j["basis"] == "observability"
    close(j["j_state"], exp["J_state"], REL_ID)
    close(j["j_output"], exp["J_output"], REL_ID)


def check_robust(fx: dict[str, Any], f: kfsc.Filter, exp: dict[str, Any], bound: float) -> None:
    close(f.c_min, fx["robust"]["C_min"], REL_SOCP)
    assert f.kind == "robust" and f.gain is None and f.status == "solved"
    close(f.regularization_used, bound, 1e-8)
    if exp["objective"] < 1e-6:
        assert abs(f.objective - exp["objective"]) < 1e-6
    else:
        close(f.objective, exp["objective"], REL_SOCP)
    close(f.response_norm, exp["response_norm"], REL_SOCP)
    j = kfsc.evaluate(truth(fx), f)
    close(j["j_state"], exp["J_state"], REL_SOCP)
    close(j["j_output"], exp["J_output"], REL_SOCP)
    phi_v, phi_w = f.phi_v, f.phi_w
    horizon = fx["robust"]["horizon"]
    n, m = f.model.n, f.model.m
    assert phi_v.shape == (horizon, n, m) and phi_w.shape == (horizon, n, n)
    assert np.array_equal(phi_w[0], np.eye(n))
    if exp.get("fir_markov_Phi_v") is not None:
        close_list(-np.einsum("ij,tjk->tik", f.model.C, phi_v), exp["fir_markov_Phi_v"], REL_SOCP)


@pytest.mark.parametrize("name", NAMES)
def test_robust_filter(name: str) -> None:
    fx = load(name)
    rob = fx["robust"]
    id_ = identified(fx)
    f = kfsc.robust_filter(id_, regularization=rob["regularization"], horizon=rob["horizon"])
    if rob["relaxed"] is None:
        assert f.policy_applied == "none"
        check_robust(fx, f, rob, rob["regularization"])
    else:
        relaxed = rob["relaxed"]
        assert f.policy_applied == "relax"
        check_robust(fx, f, relaxed, relaxed["regularization"])
        with pytest.raises(kfsc.SolverError, match="C_min"):
            kfsc.robust_filter(id_, regularization=rob["regularization"], horizon=rob["horizon"], on_infeasible="error")
        fallback = kfsc.robust_filter(id_, regularization=rob["regularization"], on_infeasible="ce")
        assert fallback.policy_applied == "ce" and fallback.phi_v is None and fallback.objective is None
        ce = kfsc.ce_filter(id_)
        assert np.array_equal(fallback.gain, ce.gain)
        assert kfsc.evaluate(truth(fx), fallback) == kfsc.evaluate(truth(fx), ce)


@pytest.mark.parametrize("name", ["noise2x3_T4000", "noise2x3_two"])
def test_noise_form_converts_to_the_reference(name: str) -> None:
    fx = load(name)
    ns = fx["noise_system"]
    noise = kfsc.NoiseModel(ns["A"], ns["C"], ns["Q"], ns["R"], ns["S"])
    inn = noise.to_innovations()
    ref = truth(fx)
    for got, want in [(inn.K, ref.K), (inn.R, ref.R)]:
        assert np.max(np.abs(got - want)) <= 1e-9 * np.max(np.abs(want))
    # The same filter evaluated against either form of the truth.
    ce = kfsc.ce_filter(identified(fx))
    a, b = kfsc.evaluate(noise, ce), kfsc.evaluate(ref, ce)
    close(a["j_state"], b["j_state"], 1e-9)
    close(a["j_output"], b["j_output"], 1e-9)
