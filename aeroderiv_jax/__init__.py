"""aeroderiv_jax: aircraft stability and control derivatives from flight data with neural networks.

The public API is re-exported here; implementations live in private modules.
"""

from ._errors import AeroderivError as AeroderivError
from ._version import __version__ as __version__
from .aircraft import ATTAS as ATTAS
from .aircraft import Aircraft as Aircraft
from .aircraft import load_aircraft as load_aircraft
from .flight import FlightData as FlightData
from .nn import Model as Model
from .nn import Scaling as Scaling
from .nn import fit_scaling as fit_scaling
from .nn import forward as forward
from .nn import init_network as init_network
from .nn import init_stack as init_stack
from .nn import predict as predict
from .nn import predict_batch as predict_batch
from ._store import SavedModel as SavedModel
from ._store import load_model as load_model
from ._store import save_model as save_model
from .eem import eem as eem
from .eem import eem_table as eem_table
from .flight import coefficients_from_raw as coefficients_from_raw
from .flight import load_paper_flight as load_paper_flight
from .flight import read_attas as read_attas
from .flight import read_csv as read_csv
from .flight import write_csv as write_csv

# What a notebook user reaches for first, loaded on first use (PEP 562) so that ``import
# aeroderiv_jax`` and every CLI call stay quick: the subpackages (``aeroderiv_jax.train.train``,
# ``aeroderiv_jax.study.study``, ``aeroderiv_jax.discover.discover``, ...) and the everyday
# functions. The training, study and discovery entry points keep their subpackage's name, so
# ``import aeroderiv_jax.train as T`` still gives the package.
_SUBPACKAGES = ("derivs", "discover", "explore", "fitting", "flight", "neural_oem", "nn", "nonlinear",
                "oem", "report", "reproduce", "sim", "study", "train")
_LAZY = {
    "pdm": "derivs", "pdm_hessian": "derivs", "pdm_seeds": "derivs", "delta_method": "derivs",
    "results_table": "derivs", "check_chain_rule": "derivs",
    "FitConfig": "fitting", "fit_flight": "fitting", "seed_keys": "fitting",
    "StudyConfig": "study", "TrainResult": "train", "Status": "train",
    "simulate_flight": "sim",
}


def __getattr__(name: str):
    import importlib

    if name in _SUBPACKAGES:
        return importlib.import_module(f"{__name__}.{name}")
    if name in _LAZY:
        value = getattr(importlib.import_module(f"{__name__}.{_LAZY[name]}"), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_SUBPACKAGES) | set(_LAZY))
