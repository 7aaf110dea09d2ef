"""The paper end to end: Table 1, Table 2 and Figs. 2-13 from a flight (real ATTAS or its twin).

:func:`run_reproduction` is pure computation (arrays in, a result record out);
:func:`paper_checks` sets it against the printed values (or the twin's truth);
:func:`write_reproduction` turns the record into files. The ``aeroderiv reproduce`` command
chains them. The choices, with the evidence behind each, are in the README:

* architecture: one network per output, inputs -> 1 -> 13 -> 1 (``arch="paper"``), three
  networks trained together by vmap; a joint 5 -> 13 -> 3 network is run beside it;
* SCG for ``iterations`` (default 3000) from ``seeds`` initialisations (default 5, U(-0.5, 0.5));
  the derivatives are read at that iteration. Fig. 4-5's derivative histories are taken from
  snapshots kept during the same run;
* Table 1: one more pair of runs (seed 0, the three output networks) of SCG and of gradient
  descent for ``table1_iterations`` (default 15000), the cost (Eq. 15, summed over the three
  networks) read at iterations 1, 500, 5000 and 15000;
* preprocessing: the coefficients come through the paper's chain (``chain="paper"``); the same
  records through the other chain (``"matched"``: every signal smoothed alike, see
  :func:`aeroderiv_jax.flight.coefficients_from_raw`) are fitted beside it with fewer seeds
  (``compare_seeds``), so the report shows what the choice of preprocessing moves;
* on the twin, the scatter that the sensor noise alone causes: the EEM on ``noise_draws`` more
  noise draws of the same flight (:func:`twin_noise_floor`), against which each PDM error is
  read;
* Table 2's OEM column beside (``config.oem``): the output-error method, ``lateral_6dof`` on the
  Ail and Rud manoeuvres as two segments, fitted to the measured states
  (:func:`measured_states_flight`, :func:`oem_column`); a measurement, read by no paper check.

The modules, one job each: ``_config`` (the settings and the result record), ``_flights`` (the
real records or the twin, in every form), ``_noise`` (the twin's noise floor and bound), ``_run``
(the computation), ``_checks`` (the paper checks), ``_markdown`` (Table 1, Table 2, the report),
``_figures`` (Figs. 2-13 and Table 1's picture), ``_write`` (the files), ``_oem`` (the OEM
column).
"""

from ._config import CHAINS as CHAINS
from ._config import MIN_NOISE_DRAWS as MIN_NOISE_DRAWS
from ._config import TABLE1_CHECKPOINTS as TABLE1_CHECKPOINTS
from ._config import ReproduceConfig as ReproduceConfig
from ._config import Reproduction as Reproduction
from ._config import other_chain as other_chain
from ._flights import ReproductionFlights as ReproductionFlights
from ._flights import reproduction_flights as reproduction_flights
from ._flights import simulated_twin as simulated_twin
from ._flights import twin_flights as twin_flights
from ._noise import NOISE_FAMILY_ALPHA as NOISE_FAMILY_ALPHA
from ._noise import noise_sigmas as noise_sigmas
from ._noise import twin_noise_floor as twin_noise_floor
from ._oem import OEM_SEGMENT_NAMES as OEM_SEGMENT_NAMES
from ._oem import fit_lateral_6dof as fit_lateral_6dof
from ._oem import measured_states_flight as measured_states_flight
from ._oem import oem_column as oem_column
from ._oem import oem_table as oem_table
from ._run import run_reproduction as run_reproduction
from ._checks import PAPER as PAPER
from ._checks import paper_checks as paper_checks
from ._checks import twin_check_counts as twin_check_counts
from ._markdown import report_markdown as report_markdown
from ._markdown import table1_markdown as table1_markdown
from ._markdown import table2_page as table2_page
from ._figures import fig_cost_history as fig_cost_history
from ._figures import fig_derivative_history as fig_derivative_history
from ._figures import fig_derivatives_over_data as fig_derivatives_over_data
from ._figures import fig_measured_vs_predicted as fig_measured_vs_predicted
from ._figures import fig_reconstruction as fig_reconstruction
from ._figures import reproduction_figures as reproduction_figures
from ._write import write_reproduction as write_reproduction

__all__ = [
    "CHAINS",
    "MIN_NOISE_DRAWS",
    "TABLE1_CHECKPOINTS",
    "ReproduceConfig",
    "Reproduction",
    "other_chain",
    "ReproductionFlights",
    "reproduction_flights",
    "simulated_twin",
    "twin_flights",
    "NOISE_FAMILY_ALPHA",
    "noise_sigmas",
    "twin_noise_floor",
    "OEM_SEGMENT_NAMES",
    "fit_lateral_6dof",
    "measured_states_flight",
    "oem_column",
    "oem_table",
    "run_reproduction",
    "PAPER",
    "paper_checks",
    "twin_check_counts",
    "report_markdown",
    "table1_markdown",
    "table2_page",
    "fig_cost_history",
    "fig_derivative_history",
    "fig_derivatives_over_data",
    "fig_measured_vs_predicted",
    "fig_reconstruction",
    "reproduction_figures",
    "write_reproduction",
]
