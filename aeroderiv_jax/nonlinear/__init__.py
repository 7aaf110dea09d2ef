"""The paper's two claims beyond its test case: derivatives through the stall, and an unstable
aircraft.

The partial differential method integrates no equations of motion: it regresses measured
coefficients (or accelerations) on the measured motion with a network and reads the derivatives
off it. The paper concludes that it "can be extended to the nonlinear aerodynamic regime and to
unstable aircraft". Both are put to the test here, beside the methods a flight-test engineer
would use instead:

* ``_stall``: ATTAS's quasi-steady stall approach (``fAttas_qst01``): a general network's local
  dCL/dalpha and dCm/dalpha at every sample against the analytic slope of Kirchhoff's
  flow-separation model fitted by output error (:func:`aeroderiv_jax.oem.stall_kirchhoff`) and
  the equation-error constant, per 1-degree alpha bin and stroke (:func:`stall_study`,
  :func:`slope_bins`); a Kirchhoff twin of the record (:func:`kirchhoff_twin`) gives the same
  comparison with a known answer;
* ``_unstable``: FVSysID's simulated unstable aircraft (``unStabAC_sim.asc``): the PDM on
  numerically differentiated states (or the measured az), the EEM and every output-error method
  of :data:`aeroderiv_jax.oem.UNSTABLE_METHODS` in one table with the truth
  (:func:`unstable_table`);
* ``_closed_loop``: the same aircraft with a known truth, flown in closed loop by a stabilising
  feedback (the surface follows the states) with ATTAS's sensor noise (:func:`closed_loop_twin`,
  every method in one table: :func:`closed_loop_table`);
* ``_figures``: dC/dalpha against alpha through the stall, each method's estimates on the
  unstable aircraft; ``_files``: the results as JSON, Markdown and PNG.
"""

from ._stall import STALL_CONFIG as STALL_CONFIG
from ._stall import STALL_NET_INPUTS as STALL_NET_INPUTS
from ._stall import STALL_NET_OUTPUTS as STALL_NET_OUTPUTS
from ._stall import SlopeBins as SlopeBins
from ._stall import StallSlopes as StallSlopes
from ._stall import StallStudy as StallStudy
from ._stall import kirchhoff_slopes as kirchhoff_slopes
from ._stall import kirchhoff_twin as kirchhoff_twin
from ._stall import pdm_alpha_slopes as pdm_alpha_slopes
from ._stall import slope_bins as slope_bins
from ._stall import stall_flight as stall_flight
from ._stall import stall_study as stall_study
from ._unstable import UNSTABLE_CONFIG as UNSTABLE_CONFIG
from ._unstable import UNSTABLE_NAMES as UNSTABLE_NAMES
from ._unstable import UNSTABLE_TARGETS as UNSTABLE_TARGETS
from ._unstable import UnstableEstimate as UnstableEstimate
from ._unstable import UnstableTable as UnstableTable
from ._unstable import eem_unstable as eem_unstable
from ._unstable import oem_unstable as oem_unstable
from ._unstable import pdm_unstable as pdm_unstable
from ._unstable import short_period_eigenvalues as short_period_eigenvalues
from ._unstable import unstable_flight as unstable_flight
from ._unstable import unstable_table as unstable_table
from ._closed_loop import CLOSED_LOOP_CONFIG as CLOSED_LOOP_CONFIG
from ._closed_loop import CLOSED_LOOP_GAIN as CLOSED_LOOP_GAIN
from ._closed_loop import CLOSED_LOOP_TRUTH as CLOSED_LOOP_TRUTH
from ._closed_loop import closed_loop_eigenvalues as closed_loop_eigenvalues
from ._closed_loop import closed_loop_table as closed_loop_table
from ._closed_loop import closed_loop_twin as closed_loop_twin
from ._figures import fig_stall_slopes as fig_stall_slopes
from ._figures import fig_unstable as fig_unstable
from ._files import write_stall_results as write_stall_results
from ._files import write_unstable_results as write_unstable_results

__all__ = [
    "STALL_CONFIG", "STALL_NET_INPUTS", "STALL_NET_OUTPUTS", "SlopeBins", "StallSlopes",
    "StallStudy", "kirchhoff_slopes", "kirchhoff_twin", "pdm_alpha_slopes", "slope_bins",
    "stall_flight", "stall_study",
    "UNSTABLE_CONFIG", "UNSTABLE_NAMES", "UNSTABLE_TARGETS", "UnstableEstimate", "UnstableTable",
    "eem_unstable", "oem_unstable", "pdm_unstable", "short_period_eigenvalues", "unstable_flight",
    "unstable_table",
    "CLOSED_LOOP_CONFIG", "CLOSED_LOOP_GAIN", "CLOSED_LOOP_TRUTH", "closed_loop_eigenvalues",
    "closed_loop_table", "closed_loop_twin",
    "fig_stall_slopes", "fig_unstable", "write_stall_results", "write_unstable_results",
]
