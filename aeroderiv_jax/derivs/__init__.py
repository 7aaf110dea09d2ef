"""Derivatives of trained networks: the partial differential method and its baselines.

* PDM by autodiff (Eqs. 16-24): :func:`pdm`, :func:`pdm_hessian`, :func:`pdm_third`,
  :func:`pdm_seeds`;
* the hand-coded chain rule (Eqs. 16-24 with conforming shapes): :func:`chain_rule_jacobian`,
  :func:`check_chain_rule`;
* perturbation baselines: :func:`delta_method` (Eq. 26), :func:`zero_method`,
  :func:`modified_delta_method`;
* statistics (Eq. 25), constants, reconstruction, derivative RMS history and results tables.
"""

from ._chain_rule import chain_rule_jacobian as chain_rule_jacobian
from ._chain_rule import chain_rule_scaled as chain_rule_scaled
from ._chain_rule import check_chain_rule as check_chain_rule
from ._delta import DEFAULT_REL_STEP as DEFAULT_REL_STEP
from ._delta import SCHEMES as SCHEMES
from ._delta import default_steps as default_steps
from ._delta import delta_method as delta_method
from ._delta import differential_data as differential_data
from ._delta import modified_delta_method as modified_delta_method
from ._delta import zero_constants as zero_constants
from ._delta import zero_method as zero_method
from ._pdm import ORDERS as ORDERS
from ._pdm import pdm as pdm
from ._pdm import pdm_hessian as pdm_hessian
from ._pdm import pdm_seeds as pdm_seeds
from ._pdm import pdm_third as pdm_third
from ._stats import OVER as OVER
from ._stats import AvgRstd as AvgRstd
from ._stats import avg_rstd as avg_rstd
from ._stats import constants as constants
from ._stats import derivative_keys as derivative_keys
from ._stats import derivative_history as derivative_history
from ._stats import derivative_rms_history as derivative_rms_history
from ._stats import method_tables as method_tables
from ._stats import reconstruct as reconstruct
from ._stats import reconstruct_from_table as reconstruct_from_table
from ._stats import reconstruct_linear as reconstruct_linear
from ._stats import results_table as results_table
from ._stats import seed_stats as seed_stats
from ._stats import truth_table as truth_table
