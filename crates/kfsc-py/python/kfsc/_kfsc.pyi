"""Type stubs of the native module kfsc._kfsc (hand-written; checked by mypy's stubtest)."""

from typing import Any, Literal, NotRequired, Sequence, TypedDict, Union, final

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "__version__",
    "AUTO_SAMPLES_PER_PARAMETER",
    "SpecError",
    "RiccatiError",
    "SolverError",
    "InnovationsModel",
    "NoiseModel",
    "IdentifiedModel",
    "OrderSelection",
    "DareSolution",
    "Filter",
    "identify",
    "dare",
    "ce_filter",
    "robust_filter",
    "evaluate",
    "validate",
    "forecast",
    "_restore_identified_model",
    "_plan",
    "_report",
    "_run_local",
    "_run_unit",
    "_input_hash",
    "_core_time",
]

__version__: str
AUTO_SAMPLES_PER_PARAMETER: float

_Float2D = NDArray[np.float64]

class SpecError(ValueError): ...
class RiccatiError(RuntimeError): ...
class SolverError(RuntimeError): ...

@final
class InnovationsModel:
    def __new__(
        cls,
        A: ArrayLike,
        C: ArrayLike,
        K: ArrayLike,
        R: ArrayLike,
        B: ArrayLike | None = None,
        D: ArrayLike | None = None,
    ) -> InnovationsModel: ...
    @property
    def B(self) -> _Float2D: ...
    @property
    def D(self) -> _Float2D: ...
    @property
    def A(self) -> _Float2D: ...
    @property
    def C(self) -> _Float2D: ...
    @property
    def K(self) -> _Float2D: ...
    @property
    def R(self) -> _Float2D: ...
    @property
    def n(self) -> int: ...
    @property
    def m(self) -> int: ...
    @property
    def rho_a(self) -> float: ...
    @property
    def rho_closed_loop(self) -> float: ...
    def to_innovations(self) -> InnovationsModel: ...
    def simulate(
        self, samples: int, seed: int = 0, allow_unstable: bool = False, u: ArrayLike | None = None
    ) -> _Float2D: ...
    # Set by kfsc/__init__.py: a control.StateSpace (python-control, optional).
    def to_control(self) -> Any: ...

@final
class NoiseModel:
    def __new__(
        cls,
        A: ArrayLike,
        C: ArrayLike,
        Q: ArrayLike,
        R: ArrayLike,
        S: ArrayLike | None = None,
        B: ArrayLike | None = None,
        D: ArrayLike | None = None,
    ) -> NoiseModel: ...
    @property
    def B(self) -> _Float2D: ...
    @property
    def D(self) -> _Float2D: ...
    @property
    def A(self) -> _Float2D: ...
    @property
    def C(self) -> _Float2D: ...
    @property
    def Q(self) -> _Float2D: ...
    @property
    def R(self) -> _Float2D: ...
    @property
    def S(self) -> _Float2D: ...
    @property
    def n(self) -> int: ...
    @property
    def m(self) -> int: ...
    @property
    def rho_a(self) -> float: ...
    @property
    def rho_closed_loop(self) -> float: ...
    def to_innovations(self) -> InnovationsModel: ...
    def simulate(
        self, samples: int, seed: int = 0, allow_unstable: bool = False, u: ArrayLike | None = None
    ) -> _Float2D: ...
    # Set by kfsc/__init__.py: a control.StateSpace (python-control, optional).
    def to_control(self) -> Any: ...

@final
class OrderSelection:
    @property
    def canonical_correlations(self) -> NDArray[np.float64]: ...
    @property
    def criterion(self) -> NDArray[np.float64]: ...
    @property
    def order(self) -> int: ...

@final
class IdentifiedModel:
    @property
    def model(self) -> InnovationsModel: ...
    # Set by kfsc/__init__.py: a control.StateSpace (python-control, optional).
    def to_control(self) -> Any: ...
    @property
    def A(self) -> _Float2D: ...
    @property
    def C(self) -> _Float2D: ...
    @property
    def K(self) -> _Float2D: ...
    @property
    def R(self) -> _Float2D: ...
    @property
    def B(self) -> _Float2D: ...
    @property
    def D(self) -> _Float2D: ...
    @property
    def y_mean(self) -> NDArray[np.float64] | None: ...
    @property
    def u_mean(self) -> NDArray[np.float64] | None: ...
    @property
    def bd_route(self) -> Literal["simulation", "state_sequence"] | None: ...
    @property
    def singular_values(self) -> NDArray[np.float64]: ...
    @property
    def observability(self) -> _Float2D: ...
    @property
    def order(self) -> int: ...
    @property
    def past(self) -> int: ...
    @property
    def future(self) -> int: ...
    @property
    def weighting(self) -> Literal["moesp", "identity"]: ...
    @property
    def samples(self) -> int: ...
    @property
    def columns(self) -> int: ...
    @property
    def order_selection(self) -> OrderSelection | None: ...
    @property
    def output_scales(self) -> list[float] | None: ...
    @property
    def noise(self) -> Literal["covariance", "algorithm1"]: ...
    @property
    def refinement(self) -> _Refinement | None: ...
    @property
    def auto_refine(self) -> _AutoRefine | None: ...

@final
class DareSolution:
    @property
    def P(self) -> _Float2D: ...
    @property
    def gain(self) -> _Float2D: ...
    @property
    def innovation_covariance(self) -> _Float2D: ...
    @property
    def closed_loop_eigenvalues(self) -> NDArray[np.complex128]: ...
    @property
    def residual(self) -> float: ...

@final
class Filter:
    def predict(self, y: ArrayLike, u: ArrayLike | None = None) -> _Float2D: ...
    def forecast(
        self,
        y: ArrayLike,
        steps: int | None = None,
        u: ArrayLike | None = None,
        u_future: ArrayLike | None = None,
    ) -> _Forecast: ...
    @property
    def kind(self) -> Literal["ce", "robust"]: ...
    @property
    def model(self) -> InnovationsModel: ...
    @property
    def gain(self) -> _Float2D | None: ...
    @property
    def phi_v(self) -> NDArray[np.float64] | None: ...
    @property
    def phi_w(self) -> NDArray[np.float64] | None: ...
    @property
    def used_riccati(self) -> bool | None: ...
    @property
    def rho_closed_loop(self) -> float | None: ...
    @property
    def objective(self) -> float | None: ...
    @property
    def response_norm(self) -> float | None: ...
    @property
    def c_min(self) -> float | None: ...
    @property
    def status(self) -> Literal["solved", "almost_solved"] | None: ...
    @property
    def solver(self) -> Literal["structured", "clarabel"] | None: ...
    @property
    def policy_applied(self) -> Literal["none", "relax", "ce"] | None: ...
    @property
    def regularization_used(self) -> float | None: ...

class _Refinement(TypedDict):
    iterations: int
    iteration_cap: int
    evaluations: int
    cost_before: float
    cost_after: float
    log_det_before: float
    log_det_after: float
    converged: bool
    gain: float | None
    shift: float | None
    accepted: bool | None

class _AutoRefine(TypedDict):
    samples_per_parameter: float
    supported_order: int | None
    refined: bool

class _Evaluation(TypedDict):
    j_state: float
    j_output: float
    stable: bool
    basis: Literal["observability", "true", "model"]
    method: Literal["error_coordinates", "direct_coordinates", "fir_closed_form", "unstable"]

def identify(
    y: ArrayLike | Sequence[NDArray[np.generic]],
    order: Union[int, Literal["auto"]],
    past: int = 5,
    future: int = 5,
    weighting: Literal["moesp", "identity"] = "moesp",
    noise: Literal["covariance", "algorithm1"] = "covariance",
    refine: Literal["auto", "pem", "none"] | None = None,
    u: ArrayLike | Sequence[NDArray[np.generic]] | None = None,
    feedthrough: bool = True,
    detrend: Literal["none", "mean"] = "none",
    balance_outputs: bool = True,
) -> IdentifiedModel: ...
def dare(
    A: ArrayLike, C: ArrayLike, Q: ArrayLike, R: ArrayLike, S: ArrayLike | None = None
) -> DareSolution: ...
def ce_filter(model: InnovationsModel | IdentifiedModel) -> Filter: ...
def robust_filter(
    model: InnovationsModel | IdentifiedModel,
    regularization: float | Literal["auto"] = 10.0,
    horizon: int = 30,
    on_infeasible: Literal["relax", "error", "ce"] = "relax",
    relax_factor: float = 2.0,
    solver: Literal["structured", "clarabel"] = "structured",
) -> Filter: ...
def evaluate(
    true_model: InnovationsModel | NoiseModel,
    filter: Filter,
    basis: Literal["true"] | None = None,
    input_covariance: ArrayLike | None = None,
    input_prbs: tuple[float, int] | None = None,
    input_signal: ArrayLike | None = None,
) -> _Evaluation: ...

# Building blocks of kfsc.run (specs, plans, rows and reports cross as JSON text).
def _plan(spec_json: str, signal: ArrayLike | None = None) -> str: ...
def _run_unit(spec_json: str, index: int, signal: ArrayLike | None = None) -> str: ...
def _report(spec_json: str, rows_json: str) -> str: ...
def _run_local(spec_json: str, threads: int, signal: ArrayLike | None = None) -> tuple[str, str]: ...
def _input_hash(signal: ArrayLike) -> str: ...

# Pickling support of IdentifiedModel (the callable its __reduce__ names).
def _restore_identified_model(
    matrices: tuple[ArrayLike, ArrayLike, ArrayLike, ArrayLike],
    singular_values: Sequence[float],
    observability: ArrayLike,
    settings: tuple[int, int, str, int, int],
    selection: tuple[Sequence[float], Sequence[float], int] | None,
    extras: tuple[str, tuple[int, int, int, float, float, float, float, bool] | None],
    inputs: tuple[
        tuple[ArrayLike, ArrayLike],
        tuple[str, Sequence[float], Sequence[float], bool],
        tuple[Sequence[Sequence[float]] | None, int, str],
    ]
    | None,
    check: tuple[float, float, bool] | None = None,
    auto_refine: tuple[float, bool] | None = None,
    output_scales: Sequence[float] | None = None,
    supported_order: int | None = None,
) -> IdentifiedModel: ...

# Validation on held-out data and forecasting (issue 15).
class _LjungBox(TypedDict):
    statistic: float
    dof: int
    p_value: float
    lags: int

class _Autocorrelation(TypedDict):
    lags: int
    band_99: float
    fraction_outside_band: float
    values: list[list[float]]

class _Nis(TypedDict):
    mean: float
    expected: float
    fraction_outside_99: float

class _FitPercent(TypedDict):
    one_step: list[float]
    k_step: list[float]
    horizon: int

class _InputCrossCorrelation(TypedDict):
    lags: int
    band_99: float
    fraction_outside_band: float
    values: list[list[list[float]]]

class _Validation(TypedDict):
    samples: int
    rows_used: int
    skip: int
    innovation_covariance: list[list[float]]
    ljung_box: _LjungBox
    autocorrelation: _Autocorrelation
    nis: _Nis
    fit_percent: _FitPercent
    input_cross_correlation: NotRequired[_InputCrossCorrelation]

class _Forecast(TypedDict):
    mean: _Float2D
    std: _Float2D
    covariance: NDArray[np.float64]
    state: NDArray[np.float64]

def validate(
    filter: Filter,
    y: ArrayLike,
    u: ArrayLike | None = None,
    lags: int = 20,
    horizon: int = 5,
    skip: int = 0,
) -> _Validation: ...
def forecast(
    filter: Filter,
    y: ArrayLike,
    steps: int | None = None,
    u: ArrayLike | None = None,
    u_future: ArrayLike | None = None,
) -> _Forecast: ...

# The core routine's time alone on a call's arguments (benches/peers/compare.py).
def _core_time(routine: str, args: tuple[object, ...], reps: int) -> float: ...
