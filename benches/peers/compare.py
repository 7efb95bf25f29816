#!/usr/bin/env python3
"""kfsc against the Python stack, stage by stage, on the same inputs, in one run.

    python3 -m venv .venv-peers && .venv-peers/bin/pip install -r benches/peers/requirements.txt
    cargo build --release -p kfsc-cli          # target/release/kfsc
    cargo bench --workspace                    # optional: criterion numbers for the kfsc column
    .venv-peers/bin/python benches/peers/compare.py [--quick] [--markdown]

The inputs are built with the `kfsc` binary exactly as the criterion benches build them
(benches/common/mod.rs): the same systems, sample lengths, seeds and horizons, so the
simulated data and the identified models are bit for bit the ones the benches time.

Peers (what a user would otherwise write):
  identify   numpy: explicit block-Hankel stacks, lstsq, eigh for the MOESP weight, SVD
  dare       scipy.linalg.solve_discrete_are; SLICOT SB02OD through slycot
  sls        problem (7) in cvxpy (solved by Clarabel); the same program through Clarabel's
             own Python API (matrices built with numpy/scipy.sparse)
  evaluate   scipy.linalg.solve_discrete_lyapunov on the joint (system, filter) state
  trial      the whole pipeline of one Monte Carlo trial at T = 5000 with the above

The Python binding's overhead is reported per function in a second table: the Python call
against the same core routine timed in Rust on the same arguments (`kfsc._kfsc._core_time`),
interleaved in the same process.

kfsc is timed three ways where it can be: from criterion's last run (target/criterion,
in-process Rust), through its Python extension (`import kfsc`, in-process, includes the
numpy conversions) and through the CLI binary (a process per call: start-up and file I/O
included). Every ratio is peer time / kfsc time (> 1: kfsc is faster). Each peer result is
checked against kfsc's before it is timed. The peers run on one core (BLAS threads = 1).
"""

from __future__ import annotations

import os

# One core for the peers, as for kfsc (whose linear algebra is sequential): the targets are
# per-core ratios. Set before numpy loads its BLAS; override from the environment if wanted.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse
import datetime
import json
import math
import pathlib
import platform
import statistics
import subprocess
import sys
import tempfile
import time

import numpy as np
import scipy
import scipy.linalg
import scipy.sparse as sp

ROOT = pathlib.Path(__file__).resolve().parents[2]
TARGET = pathlib.Path(os.environ.get("CARGO_TARGET_DIR", ROOT / "target"))
KFSC = TARGET / "release" / "kfsc"
CRITERION = TARGET / "criterion"

try:
    import kfsc  # type: ignore
except ImportError:  # the extension built in place by `maturin develop`, another venv
    sys.path.insert(0, str(ROOT / "crates" / "kfsc-py" / "python"))
    try:
        import kfsc  # type: ignore
    except ImportError:
        kfsc = None

try:
    import cvxpy as cp
except ImportError:
    cp = None
try:
    import clarabel
except ImportError:
    clarabel = None
try:
    import slycot
except ImportError:
    slycot = None


# --------------------------------------------------------------------------- timing


def clock(fn, budget: float, min_reps: int = 3, max_reps: int = 100_000) -> float:
    """Median wall time of `fn()` in seconds over repetitions filling `budget` seconds."""
    fn()  # warm-up (imports, caches, first-call allocations)
    times = []
    start = time.perf_counter()
    while len(times) < max_reps and (len(times) < min_reps or time.perf_counter() - start < budget):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def batch_time(fn, budget: float) -> float:
    """Median over batches of the mean time of `fn()` in a loop, in seconds: the same
    measure as `kfsc._kfsc._core_time` (a mean over a loop), so the two subtract."""
    fn()
    t0 = time.perf_counter()
    fn()
    once = max(time.perf_counter() - t0, 1e-7)
    reps = max(1, int(0.02 / once))
    means = []
    start = time.perf_counter()
    while len(means) < 5 or (time.perf_counter() - start < budget and len(means) < 200):
        t0 = time.perf_counter()
        for _ in range(reps):
            fn()
        means.append((time.perf_counter() - t0) / reps)
    return statistics.median(means)


class Overhead:
    """The binding's overhead per function: the Python call against the core routine alone,
    timed in Rust on the same arguments in the same process (`kfsc._kfsc._core_time`),
    interleaved so that both see the same machine load."""

    def __init__(self):
        self.rows = []

    def add(self, function, case, call, routine, args, budget):
        core = getattr(kfsc._kfsc, "_core_time", None) if kfsc else None
        if core is None:
            return
        once = core(routine, args, 1)
        reps = max(1, int(0.02 / max(once, 1e-7)))
        py_times, rust_times = [], []
        for _ in range(5):
            py_times.append(batch_time(call, budget / 10))
            rust_times.append(statistics.median(core(routine, args, reps) for _ in range(5)))
        self.rows.append((function, case, statistics.median(py_times), statistics.median(rust_times)))

    def render(self, markdown: bool) -> str:
        heads = ["function", "input", "Python call", "Rust (same routine)", "overhead", "overhead / call"]
        fmt = lambda t: f"{t * 1e6:.2f} us" if t < 1e-3 else f"{t * 1e3:.3f} ms"
        body = [[f, c, fmt(p), fmt(r), f"{(p - r) * 1e6:+.2f} us", f"{100 * (p - r) / p:+.1f}%"] for f, c, p, r in self.rows]
        if markdown:
            lines = ["| " + " | ".join(heads) + " |", "|" + "|".join("---" for _ in heads) + "|"]
            return "\n".join(lines + ["| " + " | ".join(r) + " |" for r in body])
        widths = [max(len(h), *(len(r[i]) for r in body)) for i, h in enumerate(heads)] if body else [len(h) for h in heads]
        return "\n".join(["  ".join(h.ljust(w) for h, w in zip(heads, widths))] + ["  ".join(c.ljust(w) for c, w in zip(r, widths)) for r in body])


def criterion(bench_id: str) -> float | None:
    """Median of criterion's last run of `group/function/value`, in seconds."""
    path = CRITERION / bench_id / "new" / "estimates.json"
    if not path.exists():
        return None
    return json.loads(path.read_text())["median"]["point_estimate"] * 1e-9


def run_cli(*args: str) -> str:
    return subprocess.run([str(KFSC), *args], check=True, capture_output=True, text=True).stdout


# --------------------------------------------------------------------------- inputs


def toml_matrix(rows) -> str:
    return "[" + ", ".join("[" + ", ".join(repr(float(v)) for v in row) + "]" for row in rows) + "]"


def write_spec(path: pathlib.Path, system: dict) -> pathlib.Path:
    lines = ["[system]"] + [f"{key} = {toml_matrix(value)}" for key, value in system.items()]
    path.write_text("\n".join(lines) + "\n")
    return path


def data_system(name: str) -> dict:
    return json.loads((ROOT / "benches" / "data" / f"{name}.json").read_text())["system"]


PAPER = {
    "A": [[0.8, 1.0, 0.0], [0.0, 0.9, 1.0], [0.0, 0.0, 0.9]],
    "C": [[1.0, 0.0, 0.0]],
    "K": [[1.5320], [0.9401], [0.1923]],
    "R": [[10.6414]],
}
NOISE2X3 = {
    "A": [[0.9, 0.3, 0.0], [-0.3, 0.9, 0.0], [0.0, 0.0, 0.6]],
    "C": [[1.0, 0.0, 1.0], [0.0, 1.0, 0.5]],
    "Q": [[0.2, 0.0, 0.0], [0.0, 0.2, 0.0], [0.0, 0.0, 0.5]],
    "R": [[0.5, 0.1], [0.1, 0.8]],
    "S": [[0.05, 0.0], [0.0, 0.0], [0.0, 0.05]],
}

# name: (system, T, seed, order, p = f); as in benches/common/mod.rs
CASES = {
    "n3": ("paper", 5000, 1, 3, 5),
    "n3_riccati": ("paper", 500, 0, 3, 5),
    "n10": ("sys10", 5000, 1, 10, 10),
    "n50": ("sys50", 20000, 1, 50, 15),
}


class Inputs:
    """Specs, simulated data and identified models, made with the kfsc binary."""

    def __init__(self, tmp: pathlib.Path):
        self.tmp = tmp
        self.specs = {
            "paper": write_spec(tmp / "paper.toml", PAPER),
            "noise2x3": write_spec(tmp / "noise2x3.toml", NOISE2X3),
            "sys10": write_spec(tmp / "sys10.toml", data_system("sys10")),
            "sys50": write_spec(tmp / "sys50.toml", data_system("sys50")),
        }
        self._models: dict[str, dict] = {}

    def outputs(self, system: str, samples: int, seed: int) -> pathlib.Path:
        path = self.tmp / f"{system}_T{samples}_s{seed}.csv"
        if not path.exists():
            run_cli("simulate", str(self.specs[system]), "--samples", str(samples), "--seed", str(seed), "-o", str(path))
        return path

    def model_path(self, case: str) -> pathlib.Path:
        system, samples, seed, order, h = CASES[case]
        path = self.tmp / f"{case}.model.json"
        if not path.exists():
            y = self.outputs(system, samples, seed)
            # The paper's Algorithm 1 (its K^, R^, no refinement), as benches/common/mod.rs.
            run_cli("identify", str(y), "--order", str(order), "--past", str(h), "--future", str(h),
                    "--noise-route", "algorithm1", "--refine", "none", "-o", str(path))
        return path

    def model(self, case: str) -> dict:
        if case not in self._models:
            doc = json.loads(self.model_path(case).read_text())
            self._models[case] = {k: np.array(v, dtype=float) for k, v in doc.items() if k in "ACKR"} | {
                "observability": np.array(doc["observability"], dtype=float),
                "doc": doc,
            }
        return self._models[case]


def load_csv(path: pathlib.Path) -> np.ndarray:
    y = np.loadtxt(path, delimiter=",", ndmin=2)
    return np.ascontiguousarray(y)


# --------------------------------------------------------------------------- the Python stack


def identify_numpy(y: np.ndarray, n: int, p: int, f: int):
    """Algorithm 1 with explicit block-Hankel stacks (the textbook numpy route)."""
    t, m = y.shape
    cols = t - p - f + 1
    yp = np.empty((m * p, cols))
    yf = np.empty((m * f, cols))
    for i in range(p):
        yp[i * m : (i + 1) * m] = y[i : i + cols].T
    for i in range(f):
        yf[i * m : (i + 1) * m] = y[p + i : p + i + cols].T
    g = np.linalg.lstsq(yp.T, yf.T, rcond=None)[0].T  # (19)
    sigma = yp @ yp.T / cols
    ev, u = np.linalg.eigh(sigma)
    w = (u * np.sqrt(ev)) @ u.T
    w_inv = (u / np.sqrt(ev)) @ u.T
    uu, s, vt = np.linalg.svd(g @ w)  # (25)
    root = np.sqrt(s[:n])
    o_f = uu[:, :n] * root  # (26)
    k_p = (root[:, None] * vt[:n]) @ w_inv
    c = o_f[:m]
    k = k_p[:, -m:]
    a = np.linalg.pinv(o_f[:-m]) @ o_f[m:]
    eps = yf[:m] - g[:m] @ yp
    r = eps @ eps.T / cols
    return {"A": a, "C": c, "K": k, "R": 0.5 * (r + r.T), "singular_values": s, "observability": o_f}


def markov(a, c, k, count=10):
    out, x = [], k
    for _ in range(count):
        out.append(c @ x)
        x = a @ x
    return np.concatenate([o.ravel() for o in out])


def ce_riccati_data(model):
    kr = model["K"] @ model["R"]
    return kr @ model["K"].T, kr


def dare_scipy(a, c, q, r, s):
    return scipy.linalg.solve_discrete_are(a.T, c.T, q, r, s=s)


def dare_slycot(a, c, q, r, s):
    n, m = a.shape[0], c.shape[0]
    return slycot.sb02od(n, m, a.T, c.T, q, r, "D", L=s)[0]


def riccati_residual(a, c, q, r, s, p):
    cross = a @ p @ c.T + s
    res = a @ p @ a.T + q - cross @ np.linalg.solve(c @ p @ c.T + r, cross.T) - p
    return np.linalg.norm(res) / max(1.0, np.linalg.norm(p))


def ce_gain(model):
    """The CE filter: K^ when A^ - K^ C^ is stable, else the Riccati gain (scipy)."""
    a, c, k, r = model["A"], model["C"], model["K"], model["R"]
    if max(abs(np.linalg.eigvals(a - k @ c))) < 1.0 - 1e-8:
        return k
    q, s = ce_riccati_data(model)
    p = scipy.linalg.solve_discrete_are(a.T, c.T, q, r, s=s)
    return (a @ p @ c.T + s) @ np.linalg.inv(c @ p @ c.T + r)


def sls_cvxpy(a, c, k, bound=10.0, horizon=30):
    """Problem (7) as a user writes it in cvxpy: both responses as variables."""
    n, m = a.shape[0], c.shape[0]
    pw = cp.Variable((n, n * horizon))
    pv = cp.Variable((n, m * horizon))
    w = [pw[:, t * n : (t + 1) * n] for t in range(horizon)]
    v = [pv[:, t * m : (t + 1) * m] for t in range(horizon)]
    cons = [w[0] == np.eye(n)]
    cons += [w[t + 1] == w[t] @ a + v[t] @ c for t in range(horizon - 1)]
    cons += [w[-1] @ a + v[-1] @ c == 0]
    cons += [cp.norm(cp.hstack([cp.vec(pw, order="F"), cp.vec(pv, order="F")]), 2) <= bound]
    objective = cp.sum_squares(cp.hstack([w[t] @ k + v[t] for t in range(horizon)]))
    prob = cp.Problem(cp.Minimize(objective), cons)
    prob.solve(solver=cp.CLARABEL)
    return math.sqrt(max(prob.value, 0.0)), pv.value


def sls_clarabel(a, c, k, bound=10.0, horizon=30):
    """Problem (7) through Clarabel's own API: x = [vec Phi_w,1..T; vec Phi_v,1..T] (row-major
    vec of each block), the objective as P = 2 M'M, the equalities as a zero cone and the norm
    bound as one second-order cone [C; x]."""
    n, m = a.shape[0], c.shape[0]
    nw, nv = n * n * horizon, n * m * horizon
    eye_n = sp.identity(n, format="csc")
    ia = sp.kron(eye_n, sp.csc_matrix(a.T))  # vec_r(W A) = (I (x) A') vec_r(W)
    ic = sp.kron(eye_n, sp.csc_matrix(c.T))  # vec_r(V C)
    ik = sp.kron(eye_n, sp.csc_matrix(k.T))  # vec_r(W K)
    # Objective residual: vec_r(Phi_w,t K + Phi_v,t) for every t.
    mmat = sp.hstack([sp.kron(sp.identity(horizon), ik), sp.identity(nv)], format="csc")
    pmat = sp.triu(2.0 * (mmat.T @ mmat), format="csc")
    q = np.zeros(nw + nv)
    # Equality block rows r = 0..T: w_0 = I; w_r - A-step(w_{r-1}) - C-step(v_{r-1}) = 0;
    # the terminal row r = T: A-step(w_{T-1}) + C-step(v_{T-1}) = 0.
    diag = sp.eye(horizon + 1, horizon, 0)
    sub = sp.eye(horizon + 1, horizon, -1)
    a_eq = sp.hstack(
        [sp.kron(diag, sp.identity(n * n)) - sp.kron(sub, ia), -sp.kron(sub, ic)],
        format="csc",
    )
    b_eq = np.zeros((horizon + 1) * n * n)
    b_eq[: n * n] = np.eye(n).ravel()
    # SOC: s = b - A x = [C; x].
    a_soc = sp.vstack([sp.csc_matrix((1, nw + nv)), -sp.identity(nw + nv)], format="csc")
    b_soc = np.concatenate([[bound], np.zeros(nw + nv)])
    amat = sp.vstack([a_eq, a_soc], format="csc")
    b = np.concatenate([b_eq, b_soc])
    cones = [clarabel.ZeroConeT(a_eq.shape[0]), clarabel.SecondOrderConeT(1 + nw + nv)]
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    solver = clarabel.DefaultSolver(pmat, q, amat, b, cones, settings)
    sol = solver.solve()
    x = np.array(sol.x)
    return math.sqrt(max(sol.obj_val, 0.0)), x[nw:].reshape(horizon, n, m)


def observability(a, c, f):
    blocks, x = [], c
    for _ in range(f):
        blocks.append(x)
        x = x @ a
    return np.vstack(blocks)


def alignment(truth, o_hat):
    m = truth["C"].shape[0]
    return np.linalg.pinv(observability(truth["A"], truth["C"], o_hat.shape[0] // m)) @ o_hat


def evaluate_ce_scipy(truth, model, gain, s):
    """J of the static filter from the joint state [x; x~] (one discrete Lyapunov solve)."""
    a, c, k, r = truth["A"], truth["C"], truth["K"], truth["R"]
    n, nh = a.shape[0], model["A"].shape[0]
    f_hat = model["A"] - gain @ model["C"]
    f = np.block([[a, np.zeros((n, nh))], [gain @ c, f_hat]])
    g = np.vstack([k, gain])
    sigma = scipy.linalg.solve_discrete_lyapunov(f, g @ r @ g.T)
    e_state = np.hstack([np.eye(n), -s])
    e_output = np.hstack([c, -model["C"]])
    j = lambda e: math.sqrt(max(np.trace(e @ sigma @ e.T), 0.0))
    return j(e_state), j(e_output)


def evaluate_fir_scipy(truth, model, phi_v, s):
    """J of the FIR filter x~_k = -sum_t Phi_v,t y_{k-t} from the joint state
    [x_k; y_{k-1}; ...; y_{k-T}] (one discrete Lyapunov solve of dimension n + T m)."""
    a, c, k, r = truth["A"], truth["C"], truth["K"], truth["R"]
    n, m = a.shape[0], c.shape[0]
    horizon = len(phi_v)
    dim = n + horizon * m
    f = np.zeros((dim, dim))
    f[:n, :n] = a
    f[n : n + m, :n] = c
    for t in range(1, horizon):
        f[n + t * m : n + (t + 1) * m, n + (t - 1) * m : n + t * m] = np.eye(m)
    g = np.zeros((dim, m))
    g[:n] = k
    g[n : n + m] = np.eye(m)
    sigma = scipy.linalg.solve_discrete_lyapunov(f, g @ r @ g.T)
    e_state = np.hstack([np.eye(n)] + [s @ p for p in phi_v])
    e_output = np.hstack([c] + [model["C"] @ p for p in phi_v])
    j = lambda e: math.sqrt(max(np.trace(e @ sigma @ e.T), 0.0))
    return j(e_state), j(e_output)


def simulate_numpy(truth, samples, seed):
    """x+ = A x + K e, y = C x + e, e ~ N(0, R): the loop a numpy user writes."""
    a, c, k, r = truth["A"], truth["C"], truth["K"], truth["R"]
    rng = np.random.default_rng(seed)
    e = rng.standard_normal((samples, r.shape[0])) @ np.linalg.cholesky(r).T
    x = np.zeros(a.shape[0])
    y = np.empty_like(e)
    for t in range(samples):
        y[t] = c @ x + e[t]
        x = a @ x + k @ e[t]
    return y


def trial_python(truth, samples, seed):
    """One trial of the paper's experiment with the Python stack."""
    y = simulate_numpy(truth, samples, seed)
    model = identify_numpy(y, 3, 5, 5)
    gain = ce_gain(model)
    _, pv = sls_cvxpy(model["A"], model["C"], model["K"])
    phi_v = [pv[:, t : t + 1] for t in range(pv.shape[1])]
    s = alignment(truth, model["observability"])
    return evaluate_ce_scipy(truth, model, gain, s), evaluate_fir_scipy(truth, model, phi_v, s)


# --------------------------------------------------------------------------- report


class Table:
    def __init__(self):
        self.rows = []

    def add(self, stage, case, peer, peer_time, kfsc_times: dict):
        self.rows.append((stage, case, peer, peer_time, kfsc_times))

    def render(self, markdown: bool) -> str:
        heads = ["stage", "input", "peer", "peer", "kfsc (criterion)", "ratio", "kfsc (Python)", "ratio", "kfsc (CLI)", "ratio"]
        lines = []
        fmt = lambda t: "-" if t is None else (f"{t * 1e6:.1f} us" if t < 1e-3 else f"{t * 1e3:.2f} ms" if t < 1 else f"{t:.2f} s")
        ratio = lambda p, k: "-" if (k is None or p is None) else f"{p / k:.1f}x"
        body = []
        for stage, case, peer, pt, kt in self.rows:
            cells = [stage, case, peer, fmt(pt)]
            for key in ("criterion", "python", "cli"):
                cells += [fmt(kt.get(key)), ratio(pt, kt.get(key))]
            body.append(cells)
        if markdown:
            lines.append("| " + " | ".join(heads) + " |")
            lines.append("|" + "|".join("---" for _ in heads) + "|")
            lines += ["| " + " | ".join(r) + " |" for r in body]
        else:
            widths = [max(len(h), *(len(r[i]) for r in body)) for i, h in enumerate(heads)]
            lines.append("  ".join(h.ljust(w) for h, w in zip(heads, widths)))
            lines += ["  ".join(c.ljust(w) for c, w in zip(r, widths)) for r in body]
        return "\n".join(lines)


def machine() -> str:
    def sh(cmd):
        try:
            return subprocess.run(cmd, shell=True, capture_output=True, text=True).stdout.strip()
        except OSError:
            return "?"

    model = sh("lscpu | sed -n 's/^Model name: *//p'")
    mem = sh("free -g | awk '/^Mem:/ {print $2 \" GiB\"}'")
    return f"{model}, {os.cpu_count()} cores, {mem}; peers on {os.environ.get('OPENBLAS_NUM_THREADS')} BLAS thread(s); Python {platform.python_version()}, numpy {np.__version__}, scipy {scipy.__version__}" + (
        f", cvxpy {cp.__version__}" if cp else ""
    ) + (f", clarabel {clarabel.__version__}" if clarabel else "") + (f", slycot {slycot.__version__}" if slycot else "")


def check(what, ok, detail=""):
    if not ok:
        raise SystemExit(f"check failed: {what} {detail}")
    print(f"  ok: {what} {detail}", file=sys.stderr)


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help="short timing budgets (a rough table in a minute)")
    parser.add_argument("--markdown", action="store_true", help="print the table as markdown")
    parser.add_argument("--skip-trial", action="store_true", help="leave out the whole-trial row")
    args = parser.parse_args()
    budget = 0.3 if args.quick else 1.5
    if not KFSC.exists():
        raise SystemExit(f"{KFSC} not found: cargo build --release -p kfsc-cli")

    table = Table()
    overhead = Overhead()
    print(f"# {datetime.datetime.now().isoformat(timespec='seconds')}  {machine()}", file=sys.stderr)
    print(f"# kfsc extension: {'yes' if kfsc else 'no (not importable)'}", file=sys.stderr)
    with tempfile.TemporaryDirectory(prefix="kfsc-peers-") as tmp:
        inputs = Inputs(pathlib.Path(tmp))

        # ---------------------------------------------------------------- identify
        print("identify", file=sys.stderr)
        y_path = inputs.outputs("paper", 1_000_000, 1)
        y = load_csv(y_path)
        ref = identify_numpy(y, 3, 10, 10)
        kt = {"criterion": criterion("identify/m1_p10/1000000")}
        if kfsc:
            ours = kfsc.identify(y, 3, past=10, future=10, noise="algorithm1", refine="none")
            rel = np.max(np.abs(markov(ours.A, ours.C, ours.K) - markov(ref["A"], ref["C"], ref["K"])))
            check("identify: numpy and kfsc Markov parameters agree", rel < 1e-8 * np.max(np.abs(markov(ref["A"], ref["C"], ref["K"]))), f"({rel:.1e})")
            check("identify: singular values agree", np.allclose(ours.singular_values, ref["singular_values"], rtol=1e-9))
            kt["python"] = clock(lambda: kfsc.identify(y, 3, past=10, future=10, noise="algorithm1", refine="none"), budget)
            overhead.add("identify", "T=1e6, m=1, p=f=10", lambda: kfsc.identify(y, 3, past=10, future=10, noise="algorithm1", refine="none"), "identify", (y, 3, 10, 10), budget)
        kt["cli"] = clock(lambda: run_cli("identify", str(y_path), "--order", "3", "--past", "10", "--future", "10", "--noise-route", "algorithm1", "--refine", "none"), budget, min_reps=3)
        table.add("identify", "T=1e6, m=1, p=f=10", "numpy Hankel+lstsq+SVD", clock(lambda: identify_numpy(y, 3, 10, 10), budget), kt)

        # ---------------------------------------------------------------- dare
        print("dare", file=sys.stderr)
        dare_inputs = []
        for case, n in [("n3_riccati", 3), ("n10", 10), ("n50", 50)]:
            model = inputs.model(case)
            q, s = ce_riccati_data(model)
            dare_inputs.append((f"ce/{n}", f"CE, identified n={n}", model["A"], model["C"], q, model["R"], s))
        for name, n, system in [("noise2x3", 3, NOISE2X3), ("sys10", 10, data_system("sys10")), ("sys50", 50, data_system("sys50"))]:
            mats = {k: np.array(v, dtype=float) for k, v in system.items()}
            s = mats.get("S", np.zeros((n, mats["C"].shape[0])))
            dare_inputs.append((f"noise/{n}", f"noise form {name}", mats["A"], mats["C"], mats["Q"], mats["R"], s))
        for bench, label, a, c, q, r, s in dare_inputs:
            p_ref = dare_scipy(a, c, q, r, s)
            check(f"dare {bench}: scipy residual", riccati_residual(a, c, q, r, s, p_ref) < 1e-8, f"({riccati_residual(a, c, q, r, s, p_ref):.1e})")
            kt = {"criterion": criterion(f"dare/{bench}")}
            if kfsc:
                sol = kfsc.dare(a, c, q, r, s)
                diff = np.linalg.norm(sol.P - p_ref) / max(1.0, np.linalg.norm(p_ref))
                check(f"dare {bench}: kfsc and scipy agree", diff < 1e-7, f"({diff:.1e})")
                kt["python"] = clock(lambda: kfsc.dare(a, c, q, r, s), budget)
                overhead.add("dare", label, lambda: kfsc.dare(a, c, q, r, s), "dare", (a, c, q, r, s), budget)
            table.add("dare", label, "scipy solve_discrete_are", clock(lambda: dare_scipy(a, c, q, r, s), budget), kt)
            if slycot:
                p_sly = dare_slycot(a, c, q, r, s)
                diff = np.linalg.norm(p_sly - p_ref) / max(1.0, np.linalg.norm(p_ref))
                check(f"dare {bench}: slycot and scipy agree", diff < 1e-7, f"({diff:.1e})")
                table.add("dare", label, "SLICOT SB02OD (slycot)", clock(lambda: dare_slycot(a, c, q, r, s), budget), kt)

        # ---------------------------------------------------------------- sls
        # The peers solve (7) once at the bound kfsc's design used (10, or relax_factor *
        # C_min when C = 10 is infeasible); kfsc's time is its whole design: C_min, then the
        # SOCP. On the typical n = 3 model the CE responses are feasible and the optimum is
        # ~0, so the check compares the responses Phi_v as well as the objective.
        print("sls", file=sys.stderr)
        for case, n in [("n3", 3), ("n3_riccati", 3), ("n10", 10)]:
            model = inputs.model(case)
            a, c, k = model["A"], model["C"], model["K"]
            m = c.shape[0]
            kt = {"criterion": criterion(f"sls/design/{case}_T30")}
            bound, ours = 10.0, None
            if kfsc:
                inn = kfsc.InnovationsModel(a, c, k, model["R"])
                ours = kfsc.robust_filter(inn)
                bound = ours.regularization_used
                kt["python"] = clock(lambda: kfsc.robust_filter(inn), budget)
                overhead.add("robust_filter", f"{case}, T_h=30", lambda: kfsc.robust_filter(inn), "robust_filter", (inn,), budget)
            model_path = str(inputs.model_path(case))
            kt["cli"] = clock(lambda: run_cli("design", model_path, "--method", "robust"), budget)
            label = f"n={n}, T_h=30, C={bound:.4g}" + (" (relaxed)" if ours is not None and ours.policy_applied != "none" else "")
            for peer, fn in [("cvxpy + Clarabel", sls_cvxpy if cp else None), ("Clarabel Python API", sls_clarabel if clarabel else None)]:
                if fn is None:
                    continue
                objective, pv = fn(a, c, k, bound=bound)
                pv = np.asarray(pv)
                if pv.ndim == 2:  # cvxpy: n x mT
                    pv = np.stack([pv[:, t * m : (t + 1) * m] for t in range(30)])
                if ours is not None:
                    ref = np.asarray(ours.phi_v)
                    diff = np.linalg.norm(pv - ref) / np.linalg.norm(ref)
                    check(
                        f"sls {case}: {peer} agrees with kfsc",
                        abs(objective - ours.objective) <= 1e-6 * max(1.0, ours.objective) and diff < 1e-6,
                        f"(objective {objective:.9g} vs {ours.objective:.9g}, Phi_v {diff:.1e})",
                    )
                table.add("sls", label, peer, clock(lambda: fn(a, c, k, bound=bound), budget), kt)
        model = inputs.model("n3")
        a, c, k = model["A"], model["C"], model["K"]

        # ---------------------------------------------------------------- evaluate
        print("evaluate", file=sys.stderr)
        truth = {k_: np.array(v, dtype=float) for k_, v in PAPER.items()}
        s_align = alignment(truth, model["observability"])
        gain = ce_gain(model)
        j_ref = evaluate_ce_scipy(truth, model, gain, s_align)
        kt = {"criterion": criterion("evaluate/ce/n3")}
        if kfsc:
            true_model = kfsc.InnovationsModel(truth["A"], truth["C"], truth["K"], truth["R"])
            ident = kfsc.identify(load_csv(inputs.outputs("paper", 5000, 1)), 3, past=5, future=5, noise="algorithm1", refine="none")
            ce = kfsc.ce_filter(ident)
            j = kfsc.evaluate(true_model, ce)
            check("evaluate CE: kfsc and scipy agree", abs(j["j_state"] - j_ref[0]) < 1e-6 * j_ref[0], f"({j['j_state']:.9f} vs {j_ref[0]:.9f})")
            kt["python"] = clock(lambda: kfsc.evaluate(true_model, ce), budget)
            overhead.add("evaluate", "CE filter, n=3", lambda: kfsc.evaluate(true_model, ce), "evaluate", (true_model, ce), budget)
            overhead.add("ce_filter", "identified n=3", lambda: kfsc.ce_filter(ident), "ce_filter", (ident,), budget)
            y5 = load_csv(inputs.outputs("paper", 5000, 1))
            overhead.add("identify", "T=5000, m=1, p=f=5", lambda: kfsc.identify(y5, 3, past=5, future=5, noise="algorithm1", refine="none"), "identify", (y5, 3, 5, 5), budget)
            overhead.add("Filter.predict", "CE filter, T=5000", lambda: ce.predict(y5), "predict", (ce, y5), budget)
            overhead.add("InnovationsModel.simulate", "paper system, T=5000", lambda: true_model.simulate(5000, 1), "simulate", (true_model, 5000, 1), budget)
        table.add("evaluate", "CE filter, n=3", "scipy solve_discrete_lyapunov", clock(lambda: evaluate_ce_scipy(truth, model, gain, s_align), budget), kt)
        kt = {"criterion": criterion("evaluate/fir/n3")}
        if kfsc:
            rob = kfsc.robust_filter(ident)
            pv = np.asarray(rob.phi_v)
            phi_v = [pv[t] for t in range(pv.shape[0])]
            j_fir = evaluate_fir_scipy(truth, model, phi_v, s_align)
            j = kfsc.evaluate(true_model, rob)
            check("evaluate FIR: kfsc and scipy agree", abs(j["j_state"] - j_fir[0]) < 1e-6 * j_fir[0], f"({j['j_state']:.9f} vs {j_fir[0]:.9f})")
            kt["python"] = clock(lambda: kfsc.evaluate(true_model, rob), budget)
            overhead.add("evaluate", "FIR filter, n=3, T_h=30", lambda: kfsc.evaluate(true_model, rob), "evaluate", (true_model, rob), budget)
            overhead.add("Filter.predict", "FIR filter, T_h=30, T=5000", lambda: rob.predict(y5), "predict", (rob, y5), budget)
        else:
            _, pv = sls_clarabel(a, c, k)
            phi_v = list(pv)
        table.add("evaluate", "FIR filter, n=3, T_h=30", "scipy solve_discrete_lyapunov", clock(lambda: evaluate_fir_scipy(truth, model, phi_v, s_align), budget), kt)

        # ---------------------------------------------------------------- trial
        if not args.skip_trial and cp:
            print("trial", file=sys.stderr)
            kt = {"criterion": criterion("trial/paper/5000")}
            if kfsc:
                true_model = kfsc.InnovationsModel(truth["A"], truth["C"], truth["K"], truth["R"])

                def trial_kfsc():
                    yy = true_model.simulate(5000, 1)
                    ident = kfsc.identify(yy, 3, past=5, future=5, noise="algorithm1", refine="none")
                    kfsc.evaluate(true_model, kfsc.ce_filter(ident))
                    kfsc.evaluate(true_model, kfsc.robust_filter(ident))

                kt["python"] = clock(trial_kfsc, budget)
            table.add("trial", "T=5000, paper system", "numpy+scipy+cvxpy", clock(lambda: trial_python(truth, 5000, 1), budget), kt)

    print()
    print(table.render(args.markdown))
    if overhead.rows:
        print()
        print("Python binding overhead (the call from Python minus the core routine timed in Rust on the same arguments, same process):")
        print()
        print(overhead.render(args.markdown))


if __name__ == "__main__":
    main()
