from kfsc._kfsc import DareSolution as DareSolution
from kfsc._kfsc import Filter as Filter
from kfsc._kfsc import IdentifiedModel as IdentifiedModel
from kfsc._kfsc import InnovationsModel as InnovationsModel
from kfsc._kfsc import NoiseModel as NoiseModel
from kfsc._kfsc import OrderSelection as OrderSelection
from kfsc._kfsc import RiccatiError as RiccatiError
from kfsc._kfsc import SolverError as SolverError
from kfsc._kfsc import SpecError as SpecError
from kfsc._kfsc import __version__ as __version__
from kfsc._kfsc import AUTO_SAMPLES_PER_PARAMETER as AUTO_SAMPLES_PER_PARAMETER
from kfsc._kfsc import ce_filter as ce_filter
from kfsc._kfsc import dare as dare
from kfsc._kfsc import evaluate as evaluate
from kfsc._kfsc import identify as identify
from kfsc._kfsc import robust_filter as robust_filter
from kfsc._kfsc import validate as validate
from kfsc._kfsc import forecast as forecast
from kfsc._run import run as run

__all__ = [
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
    "AUTO_SAMPLES_PER_PARAMETER",
    "ce_filter",
    "dare",
    "evaluate",
    "identify",
    "robust_filter",
    "run",
    "validate",
    "forecast",
]
