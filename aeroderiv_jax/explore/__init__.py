"""Higher-order exploration of trained networks: second and third derivative maps, first-order
derivatives over the flight envelope, derivative surfaces, and which higher-order terms the seeds
agree on.

The paper reads only first derivatives off its networks (Eqs. 16-24). A network of general
architecture holds more: its second derivatives (``jax.hessian`` semantics, forward over forward,
:func:`aeroderiv_jax.derivs.pdm_seeds` with ``order=2``) such as d2Cl/dbeta2 or d2Cn/dbeta ddr,
third derivatives (nested ``jax.jacfwd``), and Taylor coefficients along any direction of the input
space (``jax.experimental.jet``, :func:`taylor_along`). A trained network is not the aerodynamics,
though: what it says beyond first order is believable only where the seeds agree and where the
flight data are. :func:`term_consistency` sets each term's spread across seeds against its size.

**The paper's architecture cannot answer these questions.** With one neuron in the first hidden
layer (inputs -> 1 -> 13 -> 1 per output) every input reaches the output through the single
scalar a = u^T chi, so the network is g(u^T chi) and its Hessian is g''(a) u u^T: rank one at every
sample, every cross term d2C/dx_a dx_b fixed by the first-order weights (u_a u_b / u_a^2 ...).
Every function here that computes second or higher derivatives emits a
:class:`RankOneHessianWarning` for such a model; use e.g. ``arch="per_output:8,8"``.

Names of terms: ``<coef>_<x>_<y>[_<z>]`` with the channel short names of
:func:`aeroderiv_jax._keys.derivative_key` (``Cl_beta_beta`` = d2Cl/dbeta2, ``Cn_beta_dr`` =
d2Cn/dbeta ddr, ``Cl_beta_beta_dr``), channels in the model's input order.

The modules: ``_seeds`` (the seed axis, the rank-one warning), ``_maps`` (derivative maps of every
order, Taylor mode), ``_terms`` (term names and their statistics), ``_envelope`` (envelopes and
surfaces), ``_figures`` (the figures of all of these).
"""

from ._seeds import RankOneHessianWarning as RankOneHessianWarning
from ._seeds import bottleneck_width as bottleneck_width
from ._seeds import with_seed_axis as with_seed_axis
from ._maps import derivative_maps as derivative_maps
from ._maps import hessian_maps as hessian_maps
from ._maps import third_maps as third_maps
from ._maps import taylor_along as taylor_along
from ._terms import term_key as term_key
from ._terms import term_index as term_index
from ._terms import TermStats as TermStats
from ._terms import term_consistency as term_consistency
from ._terms import monomial_collinearity as monomial_collinearity
from ._terms import terms_table as terms_table
from ._envelope import Envelope as Envelope
from ._envelope import derivative_envelope as derivative_envelope
from ._envelope import Surface as Surface
from ._envelope import derivative_surface as derivative_surface
from ._figures import fig_surface as fig_surface
from ._figures import fig_envelope as fig_envelope
from ._figures import fig_terms as fig_terms

__all__ = [
    "RankOneHessianWarning",
    "bottleneck_width",
    "with_seed_axis",
    "derivative_maps",
    "hessian_maps",
    "third_maps",
    "taylor_along",
    "term_key",
    "term_index",
    "TermStats",
    "term_consistency",
    "monomial_collinearity",
    "terms_table",
    "Envelope",
    "derivative_envelope",
    "Surface",
    "derivative_surface",
    "fig_surface",
    "fig_envelope",
    "fig_terms",
]
