"""The hybrid model: the lateral-directional equations of motion of
:func:`aeroderiv_jax.oem.lateral_6dof` with CY, Cl, Cn given by the paper's network.

The equations are :func:`aeroderiv_jax.oem._lateral6.lateral_equations` itself (one copy of the
rigid-body equations in the project); only the aerodynamic model differs: at every RK4 stage

    chi = (beta, p*, r*, da, dr),  p* = p b/(2V), r* = r b/(2V)          (states and inputs)
    (CY, Cl, Cn) = unscale(f_net(scale(chi)))                               (Eqs. 4-14, Eq. 13)

with :func:`aeroderiv_jax.nn.predict` (the network of :mod:`aeroderiv_jax.nn`, any layout: the
paper's one network 5 -> 1 -> 13 -> 1 per output by default, or a joint one). The model's
``theta`` is the :class:`~aeroderiv_jax.nn.Model` (weights and both Eq. 13 scalings, a pytree),
so that the same compiled program serves every network of the same shapes. The scalings are
those of the network's coefficient fit and stay fixed in training: the network's inputs and
outputs keep their physical meaning, and the derivatives read off it (PDM) are in the units of
Table 2.

States beta, p, r, phi; inputs and outputs those of ``lateral_6dof``
(:data:`~aeroderiv_jax.oem._lateral6.LATERAL_6DOF_INPUTS`, outputs beta, p, r, phi and ay at
the CG or ay_acc at the accelerometer, ``ay="cg"|"sensor"``); no output biases.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp

from .._errors import AeroderivError
from ..aircraft import ATTAS, Aircraft
from ..nn import predict
from ..oem._lateral6 import (LATERAL_6DOF_INPUTS, LATERAL_6DOF_STATES, lateral_6dof_outputs,
                             lateral_equations, rate_regressors)
from ..oem._model import OemModel
from ..sim._eom import G0

__all__ = ["neural_lateral_6dof", "NETWORK_INPUTS", "NETWORK_OUTPUTS"]

#: The network's inputs and outputs, in the order of the coefficient fit (``aeroderiv fit``'s
#: default channels).
NETWORK_INPUTS = ("beta", "pstar", "rstar", "da", "dr")
NETWORK_OUTPUTS = ("CY", "Cl", "Cn")


@functools.lru_cache(maxsize=16)
def _functions(ac: Aircraft, g: float, checkpoint: bool, ay: str):
    b = ac.span

    def coefs(x, u, net):
        chi = jnp.stack(rate_regressors(x, u, b))
        c = predict(net, chi)
        return c[0], c[1], c[2]

    state, output = lateral_equations(ac, g, coefs, ay)
    if checkpoint:
        # the residuals of each RK4 stage (network activations, the equations' intermediates) are
        # recomputed in the backward pass instead of stored: only the stage's (x, u) are kept
        state = jax.checkpoint(state)
    return state, output


def neural_lateral_6dof(aircraft: Aircraft = ATTAS, *, g: float = G0,
                        checkpoint: bool = False, ay: str = "cg") -> OemModel:
    """The lateral-directional equations of ``aircraft`` with the network as aerodynamic model
    (module docstring), an :class:`~aeroderiv_jax.oem.OemModel` whose ``theta`` is an
    :class:`~aeroderiv_jax.nn.Model` of (beta, pstar, rstar, da, dr) -> (CY, Cl, Cn).

    Simulate it with :func:`aeroderiv_jax.oem.simulate_segment` (the project's one RK4
    integrator); its data are :func:`aeroderiv_jax.oem.lateral_6dof_data`'s. ``checkpoint``:
    wrap the state equations in ``jax.checkpoint`` (less memory for reverse mode, one more
    forward evaluation per stage). ``ay``: the fifth output at the CG ("cg", output ``ay``) or
    at the accelerometer ("sensor", output ``ay_acc``, with the network's own pdot and rdot in
    the lever-arm term: no differentiated rate in the data), as :func:`aeroderiv_jax.oem.lateral_6dof`'s;
    give :func:`~aeroderiv_jax.oem.lateral_6dof_data` the same ``ay``. It has no scalar parameters (``start`` is empty): it is fitted
    by :func:`~aeroderiv_jax.neural_oem.train_output_error`, not by the Gauss-Newton ``oem``.
    """
    if not isinstance(aircraft, Aircraft):
        raise AeroderivError(f"neural_lateral_6dof: expected an Aircraft, got {type(aircraft).__name__}")
    outputs = lateral_6dof_outputs(ay)  # one clear error for a bad ay
    state, output = _functions(aircraft, float(g), bool(checkpoint), ay)
    return OemModel("neural_lateral_6dof", states=LATERAL_6DOF_STATES, inputs=LATERAL_6DOF_INPUTS,
                    outputs=outputs, start={}, state=state, output=output,
                    doc=neural_lateral_6dof.__doc__)
