"""kfsc: learn a Kalman filter for an unknown linear system from one output trajectory.

The pipeline of Tsiamis, Matni and Pappas, "Sample Complexity of Kalman Filtering for
Unknown Systems" (L4DC 2020), for the innovations form (2)

    x_{k+1} = A x_k + K e_k,   y_k = C x_k + e_k,   e_k ~ N(0, R)

1. :func:`identify`: stochastic subspace identification (Algorithm 1) of ``A^, C^, K^, R^``
   from one or several output trajectories;
2. :func:`ce_filter`: the certainty-equivalent Kalman filter (Sec. 3), through the Riccati
   equation (4) (:func:`dare`) when needed;
3. :func:`robust_filter`: the robust filter of problem (7), by System Level Synthesis;
4. :func:`evaluate`: the exact prediction error ``J`` of a filter against a true system;
5. :func:`run`: the Monte Carlo experiment of Sec. 6 on a spec, locally or on any
   ``concurrent.futures.Executor`` (Dask, Ray, MPI, a process pool).
6. :func:`validate` and :func:`forecast`: a filter on held-out data (whiteness of its
   innovations, NIS, fit percent) and its h-step forecast with error bands; NaN (or a
   masked entry) in ``y`` means not observed.

Arrays are numpy arrays: matrices are 2-D, trajectories ``(T, m)`` with one row per time
step. Bad input raises ``ValueError`` naming the argument; :class:`RiccatiError` and
:class:`SolverError` report algorithmic failures. The work is done by the Rust library
kfsc-core; the functions release the GIL while it runs.

Example
-------
>>> import kfsc
>>> truth = kfsc.InnovationsModel(
...     A=[[0.8, 1.0, 0.0], [0.0, 0.9, 1.0], [0.0, 0.0, 0.9]], C=[[1.0, 0.0, 0.0]],
...     K=[[1.5320], [0.9401], [0.1923]], R=[[10.6414]])
>>> y = truth.simulate(5000, seed=42)
>>> model = kfsc.identify(y, order=3, past=5, future=5)
>>> ce = kfsc.ce_filter(model)
>>> kfsc.evaluate(truth, ce)["j_state"] < 2.0
True
"""

from kfsc._kfsc import (
    AUTO_SAMPLES_PER_PARAMETER,
    DareSolution,
    Filter,
    IdentifiedModel,
    InnovationsModel,
    NoiseModel,
    OrderSelection,
    RiccatiError,
    SolverError,
    SpecError,
    __version__,
    ce_filter,
    dare,
    evaluate,
    identify,
    robust_filter,
    validate,
    forecast,
)

from kfsc._run import run


def _to_control(self):  # type: ignore[no-untyped-def]
    """The model as a python-control ``StateSpace`` (discrete time, ``dt=True``).

    An :class:`InnovationsModel` (or an :class:`IdentifiedModel`'s model) is the system from
    the innovations ``e`` to the output ``y``: ``StateSpace(A, K, C, I)``. A
    :class:`NoiseModel` has the inputs ``[w; v]``: ``StateSpace(A, [I 0], C, [0 I])``.

    Needs python-control (``pip install control``), an optional dependency of kfsc.

    Raises
    ------
    ImportError
        When python-control is not installed.
    """
    try:
        import control  # type: ignore[import-not-found]
    except ImportError as e:
        raise ImportError("to_control() needs python-control: pip install control") from e
    import numpy as np

    if isinstance(self, NoiseModel):
        n, m = self.n, self.m
        b = np.hstack([np.eye(n), np.zeros((n, m))])
        d = np.hstack([np.zeros((m, n)), np.eye(m)])
        return control.ss(self.A, b, self.C, d, dt=True)
    model = self.model if isinstance(self, IdentifiedModel) else self
    return control.ss(model.A, model.K, model.C, np.eye(model.m), dt=True)


# Defined here, in Python, since python-control is a Python package (and optional).
for _cls in (InnovationsModel, NoiseModel, IdentifiedModel):
    _cls.to_control = _to_control  # type: ignore[attr-defined]
del _cls

__all__ = [
    "AUTO_SAMPLES_PER_PARAMETER",
    "DareSolution",
    "Filter",
    "IdentifiedModel",
    "InnovationsModel",
    "NoiseModel",
    "OrderSelection",
    "RiccatiError",
    "SolverError",
    "SpecError",
    "__version__",
    "ce_filter",
    "dare",
    "evaluate",
    "identify",
    "robust_filter",
    "run",
    "validate",
    "forecast",
]
