"""The figure of docs/inputs.md: the worked input-output example of examples/inputs.toml.

Left: measured output, the CE filter's one-step prediction and the input, over 80 samples of
fresh validation data. Right: the input response D, C A^k B of the truth, of kfsc's identified
model and of nfoursid's on the same data. Run from the repository root with the test venv:
`.venv/bin/python scripts/inputs_figure.py` (writes docs/figures/inputs.png).
"""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from nfoursid.nfoursid import NFourSID

import kfsc

SYSTEM = dict(
    A=[[0.8, 0.2, 0.0], [0.0, -0.5, 0.0], [0.0, 0.0, 0.3]],
    C=[[1.0, 1.0, 1.0]],
    K=[[0.5], [-0.3], [0.1]],
    R=[[1.0]],
    B=[[1.0], [1.0], [1.0]],
    D=[[0.4]],
)


def prbs(samples: int, period: int, seed: int) -> np.ndarray:
    levels = np.random.default_rng(seed).choice([-1.0, 1.0], size=(samples + period - 1) // period)
    return np.repeat(levels, period)[:samples].reshape(-1, 1)


def response(a, b, c, d, count=12):
    out, ab = [float(np.asarray(d)[0, 0])], np.asarray(b)
    for _ in range(count):
        out.append(float((np.asarray(c) @ ab)[0, 0]))
        ab = np.asarray(a) @ ab
    return np.array(out)


def main() -> None:
    truth = kfsc.InnovationsModel(**SYSTEM)
    u = prbs(5000, 2, 11)
    y = truth.simulate(5000, seed=1, u=u) + 2.0  # an offset, removed by detrend="mean"
    ident = kfsc.identify(y, order=3, past=8, future=8, u=u, detrend="mean")
    ce = kfsc.ce_filter(ident)
    u_val = prbs(2000, 2, 12)
    y_val = truth.simulate(2000, seed=2, u=u_val) + 2.0
    pred = ce.predict(y_val, u_val)
    frame = pd.DataFrame(np.hstack([u, y - y.mean()]), columns=["u", "y"])
    peer = NFourSID(frame, output_columns=["y"], input_columns=["u"], num_block_rows=8)
    peer.subspace_identification()
    ss, _ = peer.system_identification(rank=3)

    fig, (left, right) = plt.subplots(1, 2, figsize=(11, 3.8))
    k = np.arange(1000, 1080)
    left.step(k, u_val[k, 0] - 4.0, where="post", color="0.6", lw=1, label="input u (shifted by -4)")
    left.plot(k, y_val[k, 0], "k.-", lw=0.8, ms=3, label="measured y")
    left.plot(k, pred[k, 0], "C0-", lw=1.5, label="CE one-step prediction")
    left.set_xlabel("time step k")
    left.set_ylim(top=15.5)
    left.legend(loc="upper left", fontsize=7, ncol=3)
    left.set_title("validation data: y and its one-step prediction")
    lags = np.arange(13)
    right.plot(lags, response(truth.A, truth.B, truth.C, truth.D), "ko-", label="truth")
    right.plot(lags, response(ident.A, ident.B, ident.C, ident.D), "C0s--", label="kfsc identify --inputs")
    right.plot(lags, response(ss.a, ss.b, ss.c, ss.d), "C1^:", label="nfoursid (same data)")
    right.set_xlabel("lag k (0: D, k >= 1: C A^(k-1) B)")
    right.set_title("input response (basis-free), T = 5000")
    right.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig("docs/figures/inputs.png", dpi=110)
    mse = float(np.mean((y_val - pred) ** 2))
    print(f"one-step MSE on validation data: {mse:.4f} (optimal: R = 1)")


if __name__ == "__main__":
    main()
