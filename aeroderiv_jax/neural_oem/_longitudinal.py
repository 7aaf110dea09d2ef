"""The longitudinal hybrid model: the HFB-320 equations of motion of
:func:`aeroderiv_jax.oem.hfb320_longitudinal` (FVSysID TC04) with CD, CL, Cm given by the
paper's network, and the coefficients of the record that start it the paper's way.

The equations are :func:`aeroderiv_jax.oem._models.hfb320_equations` itself (one copy of the
HFB-320 point-mass equations in the project); only the aerodynamic model differs: at every RK4
stage

    chi = (vhat, alpha, qhat, de),  vhat = V/V0,  qhat = q cbar/V0        (states and input)
    (CD, CL, Cm) = unscale(f_net(scale(chi)))                             (Eqs. 4-14, Eq. 13)

with V0 = 104.67 m/s and cbar = 1.215 m of the model's constants (``HFB320``). These are the
variables of TC04's linear model (CD = CD_0 + CD_V V/V0 + CD_alpha alpha, Cm = ... + Cm_q q
cbar/V0 + Cm_de de), so the network's partial derivatives are TC04's derivatives directly:
dCD/dvhat is CD_V, dCm/dqhat is Cm_q (qhat is TC04's normalisation by the reference speed, not
the q cbar/(2V) of the channel ``qstar``). The derivative tables name them as TC04 does
(:data:`LONGITUDINAL_KEYS`: vhat -> V, qhat -> q).

States V (m/s), alpha, theta (rad), q (rad/s); inputs de (rad), thrust (N); outputs V, alpha,
theta, q, qdot (the pitch equation), ax, az (m/s^2): :func:`aeroderiv_jax.oem.tc04_data`'s layout.

:func:`hfb320_coefficients` inverts the output equations at the measured samples (the record
measures qdot, ax and az, so nothing is differentiated): with qbar = rho V^2/2 from the measured
V and thrust F,

    CX = (ax - F cos(sigma_T)/m) / (qbar S/m),   CZ = (az + F sin(sigma_T)/m) / (qbar S/m),
    CL = CX sin(alpha) - CZ cos(alpha),          CD = -CX cos(alpha) - CZ sin(alpha),
    Cm = (qdot + 7.0153e-6 F) / (qbar S cbar/Iy)

(the inverse of ax = qbar (S/m) CX + F cos(sigma_T)/m, az = qbar (S/m) CZ - F sin(sigma_T)/m,
CX = CL sin(alpha) - CD cos(alpha), CZ = -CL cos(alpha) - CD sin(alpha), qdot = (S cbar/Iy) qbar
Cm - 7.0153e-6 F).
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from .._errors import AeroderivError
from ..flight import FlightData
from ..nn import predict
from ..oem._model import OemData, OemModel
from ..oem._models import (HFB320, HFB320_INPUTS, HFB320_OUTPUTS, HFB320_STATES,
                           hfb320_equations, hfb320_regressors)

__all__ = ["neural_hfb320_longitudinal", "hfb320_coefficients", "hfb320_segment_regressors",
           "LONGITUDINAL_INPUTS", "LONGITUDINAL_OUTPUTS", "LONGITUDINAL_KEYS"]

#: The longitudinal network's inputs (module docstring) and outputs.
LONGITUDINAL_INPUTS = ("vhat", "alpha", "qhat", "de")
LONGITUDINAL_OUTPUTS = ("CD", "CL", "Cm")
#: How the derivative tables name the inputs (TC04's parameter names: CD_V, Cm_q, ...).
LONGITUDINAL_KEYS = ("V", "alpha", "q", "de")


@functools.lru_cache(maxsize=4)
def _functions(checkpoint: bool):
    def coefs(x, u, net):
        from ._equations import check_network

        check_network(net, "hfb320_longitudinal")  # at trace time: names are static
        c = predict(net, jnp.stack(hfb320_regressors(x, u)))
        return c[0], c[1], c[2]

    state, output = hfb320_equations(coefs)
    if checkpoint:  # as the lateral model: each RK4 stage's residuals recomputed in reverse mode
        state = jax.checkpoint(state)
    return state, output


def neural_hfb320_longitudinal(*, checkpoint: bool = False) -> OemModel:
    """The HFB-320 longitudinal equations with the network as aerodynamic model (module
    docstring): an :class:`~aeroderiv_jax.oem.OemModel` whose ``theta`` is an
    :class:`~aeroderiv_jax.nn.Model` of (vhat, alpha, qhat, de) -> (CD, CL, Cm).

    Its data are :func:`aeroderiv_jax.oem.tc04_data`'s (x0 fixed at TC04's, or each segment's
    first measured state); it is trained by :func:`~aeroderiv_jax.neural_oem.train_output_error`
    (``start`` empty: no scalar parameters). ``checkpoint``: ``jax.checkpoint`` around the state
    equations. A network of other inputs or outputs is one clear error when the equations are
    evaluated.
    """
    state, output = _functions(bool(checkpoint))
    return OemModel("neural_hfb320_longitudinal", states=HFB320_STATES, inputs=HFB320_INPUTS,
                    outputs=HFB320_OUTPUTS, start={}, state=state, output=output,
                    doc=neural_hfb320_longitudinal.__doc__)


def _check_layout(data: OemData, where: str) -> None:
    if not isinstance(data, OemData):
        raise AeroderivError(f"{where}: expected an OemData (tc04_data's), got {type(data).__name__}")
    for i, (z, u) in enumerate(zip(data.z, data.u)):
        if np.shape(z)[1:] != (len(HFB320_OUTPUTS),) or np.shape(u)[1:] != (len(HFB320_INPUTS),):
            raise AeroderivError(
                f"{where}: segment {i}: z {np.shape(z)} and u {np.shape(u)}; expected outputs "
                f"{', '.join(HFB320_OUTPUTS)} and inputs {', '.join(HFB320_INPUTS)} (tc04_data's layout)")


def hfb320_segment_regressors(data: OemData) -> np.ndarray:
    """(N, 4) chi = (vhat, alpha, qhat, de) at every sample of the segments of ``data``
    (:func:`aeroderiv_jax.oem.tc04_data`'s layout) from the measured V, alpha, q and de."""
    _check_layout(data, "hfb320_segment_regressors")
    z = np.concatenate(data.z, axis=0)
    u = np.concatenate(data.u, axis=0)
    return np.column_stack(hfb320_regressors(z.T[:4], u.T))


def hfb320_coefficients(data: OemData, name: str = "hfb320 coefficients") -> FlightData:
    """The coefficient flight of ``data`` (:func:`aeroderiv_jax.oem.tc04_data`'s layout): the
    network's inputs vhat, alpha, qhat, de and CD, CL, Cm from the measured channels by the
    module docstring's inversion, one FlightData segment per data segment; what
    :func:`aeroderiv_jax.fitting.fit_flight` fits the start network on (``FitConfig(inputs=
    LONGITUDINAL_INPUTS, outputs=LONGITUDINAL_OUTPUTS)``)."""
    X = hfb320_segment_regressors(data)
    z = np.concatenate(data.z, axis=0)
    u = np.concatenate(data.u, axis=0)
    c = HFB320
    V, alpha, qdot, ax, az, F = z[:, 0], z[:, 1], z[:, 4], z[:, 5], z[:, 6], u[:, 1]
    if not np.all(V > 0):
        raise AeroderivError(f"{name}: V must be positive at every sample")
    qbar = 0.5 * c["rho"] * V**2
    qs = qbar * c["S_m"]
    CX = (ax - F * np.cos(c["sigma_T"]) / c["m"]) / qs
    CZ = (az + F * np.sin(c["sigma_T"]) / c["m"]) / qs
    sa, ca = np.sin(alpha), np.cos(alpha)
    ch = dict(zip(LONGITUDINAL_INPUTS, X.T))
    ch.update(CD=-CX * ca - CZ * sa, CL=CX * sa - CZ * ca,
              Cm=(qdot - c["F_m"] * F) / (qbar * c["Sc_Iy"]))
    n = [z_.shape[0] for z_ in data.z]
    if data.t and len(data.t) == len(n):
        t = np.concatenate([np.asarray(a, float) for a in data.t])
    else:
        t = np.arange(sum(n)) * data.dt
    return FlightData(t, ch, tuple(np.cumsum([0] + n[:-1])), name=name)

