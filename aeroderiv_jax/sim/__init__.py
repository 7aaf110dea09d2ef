"""Flight simulator with a known truth: aerodynamic models, 6-DOF equations of motion (RK4),
trim, the paper's manoeuvres, sensors, noise and biases, simulated FlightData.

The ATTAS twin (:func:`attas_aero`) uses Table 2's EEM lateral derivatives of the paper and the
EEM longitudinal fits on the same records; :func:`simulate_flight` flies the paper's 85 s
sequence (elevator 3-2-1-1, bank-to-bank, rudder doublet) from trim and returns both the true
CG channels and the raw sensor signals. Hidden effects are :class:`Term` s added to a
coefficient (:class:`ExtraTerm`, :func:`parse_extra_terms`) and Kirchhoff flow separation with a
separation state (:class:`Separation`, entries of kind "separation"; :func:`stall_approach` flies
a quasi-steady stall approach).

* aerodynamic models: :func:`linear_model`, :func:`attas_aero`, :data:`ATTAS_DERIVATIVES`,
  :func:`with_extra_terms`, :func:`body_coefficients`;
* terms: :class:`Term`, :func:`term`, :class:`ExtraTerm`, :func:`extra_term`,
  :func:`parse_extra_terms`; flow separation: :class:`Separation`, :class:`SeparationTerm`,
  :func:`separation_term`;
* equations of motion: :func:`state_derivative`, :func:`rk4_step`, :func:`simulate`,
  :func:`simulate_many`, :func:`sample_outputs`, :func:`trim`;
* manoeuvres: :class:`Manoeuvre`, :func:`paper_sequence`, :func:`multistep_3211`,
  :func:`bank_to_bank`, :func:`rudder_doublet`, :func:`stall_approach`,
  :func:`manoeuvres_by_name`;
* noise: :class:`NoiseSpec`, :data:`ATTAS_NOISE`, :func:`coloured_noise`,
  :func:`coefficient_noise`, :func:`add_coefficient_noise`;
* flights: :func:`simulate_flight`.
"""

from ._aero import ATTAS_DERIVATIVES as ATTAS_DERIVATIVES
from ._aero import attas_aero as attas_aero
from ._aero import body_coefficients as body_coefficients
from ._aero import linear_model as linear_model
from ._aero import with_extra_terms as with_extra_terms
from ._eom import rk4_step as rk4_step
from ._eom import sample_outputs as sample_outputs
from ._eom import simulate as simulate
from ._eom import simulate_many as simulate_many
from ._eom import state_derivative as state_derivative
from ._flight import add_coefficient_noise as add_coefficient_noise
from ._flight import simulate_flight as simulate_flight
from ._manoeuvres import Manoeuvre as Manoeuvre
from ._manoeuvres import bank_to_bank as bank_to_bank
from ._manoeuvres import manoeuvres_by_name as manoeuvres_by_name
from ._manoeuvres import multistep_3211 as multistep_3211
from ._manoeuvres import paper_sequence as paper_sequence
from ._manoeuvres import rudder_doublet as rudder_doublet
from ._manoeuvres import stall_approach as stall_approach
from ._noise import ATTAS_NOISE as ATTAS_NOISE
from ._noise import NoiseSpec as NoiseSpec
from ._noise import coefficient_noise as coefficient_noise
from ._noise import coloured_noise as coloured_noise
from ._separation import Separation as Separation
from ._separation import SeparationTerm as SeparationTerm
from ._separation import separation_term as separation_term
from ._terms import ExtraTerm as ExtraTerm
from ._terms import Term as Term
from ._terms import extra_term as extra_term
from ._terms import parse_extra_terms as parse_extra_terms
from ._terms import term as term
from ._trim import TrimResult as TrimResult
from ._trim import trim as trim
