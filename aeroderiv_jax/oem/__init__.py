"""The output-error method (OEM): maximum-likelihood estimation of the parameters of a
state-space model from measured outputs, with exact (forward-mode) output sensitivities.

A model is a pair of pure functions ``state(x, u, theta)`` and ``output(x, u, theta)``
(:class:`OemModel`); :func:`oem` fits it to one or more segments of data (:class:`OemData`) by
Gauss-Newton with relaxation on the cost det R and returns an :class:`OemResult` (estimates,
Cramer-Rao bounds, RSTD, correlations, residuals, R, status; optionally the bounds for
coloured residuals and, given the inputs' noise levels, the bounds with that noise carried into
the estimates, :mod:`._input_noise`). Ready models and the data of
FVSysID's test cases: :func:`lateral` / :func:`tc01_data`, :func:`lateral_pr` /
:func:`tc03_data`, :func:`short_period` / :func:`tc11_data`, :func:`hfb320_longitudinal` /
:func:`tc04_data` (the record) or :func:`hfb320_data` (a FlightData of ``aeroderiv data
hfb320``'s channels); the lateral-directional equations with Table 2's nondimensional
derivatives for any aircraft, :func:`lateral_6dof` / :func:`lateral_6dof_data` (CG channels of a
FlightData); Kirchhoff's stall model (TC27), :func:`stall_kirchhoff` (algebraic: no states) and
:func:`stall_kirchhoff_lag` / :func:`stall_data`, :func:`likelihood_ratio`; FVSysID's unstable aircraft (TC06-10), :func:`unstable_short_period` /
:func:`unstable_data`, with the transformations for unstable systems (:func:`decoupled`,
:func:`stabilized`, :func:`eigen_shifted`, :func:`measured_states_as_inputs`). Every result
carries a fit quality and the identified model's eigenvalues (:mod:`._quality`,
``OemResult.verdict``, ``OemResult.success``).
"""

from ._cases import HFB320_X0 as HFB320_X0
from ._cases import tc01_data as tc01_data
from ._cases import tc03_data as tc03_data
from ._cases import tc04_data as tc04_data
from ._cases import hfb320_data as hfb320_data
from ._cases import tc11_data as tc11_data
from ._input_noise import estimate_input_noise as estimate_input_noise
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
from ._stall import likelihood_ratio as likelihood_ratio
from ._stall import stall_data as stall_data
from ._stall import stall_data_from_record as stall_data_from_record
from ._stall import stall_kirchhoff as stall_kirchhoff
from ._stall import stall_kirchhoff_lag as stall_kirchhoff_lag
from ._transforms import decoupled as decoupled
from ._transforms import eigen_shift_data as eigen_shift_data
from ._transforms import eigen_shifted as eigen_shifted
from ._transforms import measured_states_as_inputs as measured_states_as_inputs
from ._transforms import stabilized as stabilized
from ._transforms import with_measured_states as with_measured_states
from ._unstable import UNSTABLE_METHODS as UNSTABLE_METHODS
from ._unstable import UNSTABLE_TRUTH as UNSTABLE_TRUTH
from ._unstable import read_unstable as read_unstable
from ._unstable import unstable_data as unstable_data
from ._unstable import unstable_short_period as unstable_short_period

__all__ = [
    "OemModel", "OemData", "OemResult", "oem", "oem_data", "output_sensitivities", "simulate_outputs",
    "simulate_segment", "lateral", "lateral_pr", "short_period", "hfb320_longitudinal",
    "tc01_data", "tc03_data", "tc04_data", "tc11_data", "hfb320_data", "HFB320_X0",
    "lateral_6dof", "lateral_6dof_data", "estimate_input_noise",
    "decoupled", "eigen_shift_data", "eigen_shifted", "measured_states_as_inputs", "stabilized",
    "with_measured_states",
    "stall_kirchhoff", "stall_kirchhoff_lag", "stall_data", "stall_data_from_record",
    "likelihood_ratio",
    "unstable_short_period", "unstable_data", "read_unstable", "UNSTABLE_METHODS", "UNSTABLE_TRUTH",
]
