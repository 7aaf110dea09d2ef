"""The output-error method (OEM): maximum-likelihood estimation of the parameters of a
state-space model from measured outputs, with exact (forward-mode) output sensitivities.

A model is a pair of pure functions ``state(x, u, theta)`` and ``output(x, u, theta)``
(:class:`OemModel`); :func:`oem` fits it to one or more segments of data (:class:`OemData`) by
Gauss-Newton with relaxation on the cost det R and returns an :class:`OemResult` (estimates,
Cramer-Rao bounds, RSTD, correlations, residuals, R, status). Ready models and the data of
FVSysID's test cases: :func:`lateral` / :func:`tc01_data`, :func:`lateral_pr` /
:func:`tc03_data`, :func:`short_period` / :func:`tc11_data`, :func:`hfb320_longitudinal` /
:func:`tc04_data`; the lateral-directional equations with Table 2's nondimensional
derivatives for any aircraft, :func:`lateral_6dof` / :func:`lateral_6dof_data` (CG channels of a
FlightData).
"""

from ._cases import HFB320_X0 as HFB320_X0
from ._cases import tc01_data as tc01_data
from ._cases import tc03_data as tc03_data
from ._cases import tc04_data as tc04_data
from ._cases import tc11_data as tc11_data
from ._gn import OemResult as OemResult
from ._lateral6 import lateral_6dof as lateral_6dof
from ._lateral6 import lateral_6dof_data as lateral_6dof_data
from ._gn import oem as oem
from ._gn import output_sensitivities as output_sensitivities
from ._gn import simulate_outputs as simulate_outputs
from ._model import OemData as OemData
from ._model import OemModel as OemModel
from ._model import oem_data as oem_data
from ._models import hfb320_longitudinal as hfb320_longitudinal
from ._models import lateral as lateral
from ._models import lateral_pr as lateral_pr
from ._models import short_period as short_period
from ._simulate import simulate_segment as simulate_segment

__all__ = [
    "OemModel", "OemData", "OemResult", "oem", "oem_data", "output_sensitivities", "simulate_outputs",
    "simulate_segment", "lateral", "lateral_pr", "short_period", "hfb320_longitudinal",
    "tc01_data", "tc03_data", "tc04_data", "tc11_data", "HFB320_X0",
    "lateral_6dof", "lateral_6dof_data",
]
