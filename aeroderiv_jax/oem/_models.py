"""Ready output-error models: FVSysID's test cases, written as a user writes his own.

Each is a function returning an :class:`~aeroderiv_jax.oem.OemModel`; the start values are
FVSysID's. Angles and rates in radians, accelerations in m/s^2, speeds in m/s.
"""

from __future__ import annotations

import jax.numpy as jnp

from ._model import OemModel

__all__ = ["lateral", "lateral_pr", "short_period", "hfb320_longitudinal", "hfb320_equations",
           "hfb320_regressors", "HFB320"]

_LAT = ("L_p", "L_r", "L_da", "L_dr", "L_beta", "N_p", "N_r", "N_da", "N_dr", "N_beta",
        "Y_p", "Y_r", "Y_da", "Y_dr", "Y_beta")
_LAT_START = (-3.53744, 0.475534, -4.93279, 0.73334, -4.34076, -0.086939, -0.169526,
              -0.192049, -0.74855, 1.55155, 0.0364, 2.130, 0.740, 2.279, -5.193)


def _lin(th, prefix, p, r, u):
    da, dr, beta = u[0], u[1], u[2]
    return (th[f"{prefix}_p"] * p + th[f"{prefix}_r"] * r + th[f"{prefix}_da"] * da
            + th[f"{prefix}_dr"] * dr + th[f"{prefix}_beta"] * beta)


def _lateral_state(x, u, th):
    p, r = x[0], x[1]
    return jnp.stack([_lin(th, "L", p, r, u) + th["bx_p"], _lin(th, "N", p, r, u) + th["bx_r"]])


def _lateral_output(x, u, th):
    p, r = x[0], x[1]
    return jnp.stack([
        _lin(th, "L", p, r, u) + th["by_pdot"],
        _lin(th, "N", p, r, u) + th["by_rdot"],
        _lin(th, "Y", p, r, u) + th["by_ay"],
        p + th["by_p"],
        r + th["by_r"],
    ])


def lateral() -> OemModel:
    """ATTAS lateral-directional motion (FVSysID TC01).

    States p, r (rad/s); inputs da, dr, beta (rad; beta measured, used as an input);
    outputs pdot, rdot (rad/s^2), ay (m/s^2), p, r (rad/s):

        pdot = L_p p + L_r r + L_da da + L_dr dr + L_beta beta + bx_p      (state)
        rdot = N_p p + N_r r + N_da da + N_dr dr + N_beta beta + bx_r      (state)
        y = [L(.) + by_pdot, N(.) + by_rdot, Y_p p + ... + Y_beta beta + by_ay, p + by_p, r + by_r]

    where L(.) and N(.) are the state equations without their state biases (the output bias
    absorbs the offset of the measured acceleration). x0 = 0 (the biases lump the offsets).
    """
    start = dict(zip(_LAT, _LAT_START))
    start.update({n: 0.02 for n in ("bx_p", "bx_r", "by_pdot", "by_rdot", "by_ay", "by_p", "by_r")})
    return OemModel("lateral", states=("p", "r"), inputs=("da", "dr", "beta"),
                    outputs=("pdot", "rdot", "ay", "p", "r"), start=start,
                    state=_lateral_state, output=_lateral_output, doc=lateral.__doc__)


def _lateral_pr_state(x, u, th):
    p, r = x[0], x[1]
    return jnp.stack([_lin(th, "L", p, r, u) + th["L_0"], _lin(th, "N", p, r, u) + th["N_0"]])


def _states_out(x, u, th):
    return x


def lateral_pr() -> OemModel:
    """ATTAS lateral-directional motion, roll and yaw rate only (FVSysID TC03).

    States and outputs p, r (rad/s); inputs da, dr, beta (rad):
    pdot = L_p p + L_r r + L_da da + L_dr dr + L_beta beta + L_0, rdot likewise with N_*.
    x0 = each segment's first measured p, r.
    """
    names = ("L_p", "L_r", "L_da", "L_dr", "L_beta", "L_0",
             "N_p", "N_r", "N_da", "N_dr", "N_beta", "N_0")
    values = (-3.53744, 0.675534, -4.93279, 0.73334, -4.34076, 6.50204e-3,
              -0.086939, -0.169526, -0.192049, -0.74855, 2.05155, 1.98767e-2)
    return OemModel("lateral_pr", states=("p", "r"), inputs=("da", "dr", "beta"),
                    outputs=("p", "r"), start=dict(zip(names, values)),
                    state=_lateral_pr_state, output=_states_out, doc=lateral_pr.__doc__)


def _short_period_state(x, u, th):
    alpha, q, de = x[0], x[1], u[0]
    return jnp.stack([
        th["Z_0"] + th["Z_alpha"] * alpha + (1.0 + th["Z_q"]) * q + th["Z_de"] * de,
        th["M_0"] + th["M_alpha"] * alpha + th["M_q"] * q + th["M_de"] * de,
    ])


def short_period() -> OemModel:
    """ATTAS short-period motion (FVSysID TC11).

    States and outputs alpha (rad), q (rad/s); input de (rad):
    alphadot = Z_0 + Z_alpha alpha + (1 + Z_q) q + Z_de de,
    qdot = M_0 + M_alpha alpha + M_q q + M_de de. x0 = each segment's first measured sample.
    """
    names = ("Z_0", "Z_alpha", "Z_q", "Z_de", "M_0", "M_alpha", "M_q", "M_de")
    values = (-2.52504e-3, -0.213832, 2.78189e-2, 0.166147, 0.271618, -2.73646, -1.08034,
              -3.18940)
    return OemModel("short_period", states=("alpha", "q"), inputs=("de",),
                    outputs=("alpha", "q"), start=dict(zip(names, values)),
                    state=_short_period_state, output=_states_out, doc=short_period.__doc__)


# HFB-320 constants (FVSysID TC04)
HFB320 = dict(rho=0.792, S_m=4.0280e-3, Sc_Iy=8.0027e-4, F_m=-7.0153e-6, V0=104.67, m=7472.0,
              sigma_T=0.0524, cbar=1.215, g=9.80665)


def hfb320_regressors(x, u):
    """(vhat, alpha, qhat, de) of one sample of the HFB-320 model: vhat = V/V0, qhat = q cbar/V0
    (TC04's normalisation, with the reference speed V0 of ``HFB320``, not the q cbar/(2V) of the
    channel qstar): the variables TC04's derivatives are taken with respect to."""
    c = HFB320
    return x[0] / c["V0"], x[1], x[3] * c["cbar"] / c["V0"], u[0]


def _hfb_coeffs(x, u, th):
    V, alpha, q, de = x[0], x[1], x[3], u[0]
    c = HFB320
    CD = th["CD_0"] + th["CD_V"] * V / c["V0"] + th["CD_alpha"] * alpha
    CL = th["CL_0"] + th["CL_V"] * V / c["V0"] + th["CL_alpha"] * alpha
    Cm = (th["Cm_0"] + th["Cm_V"] * V / c["V0"] + th["Cm_alpha"] * alpha
          + th["Cm_q"] * q * c["cbar"] / c["V0"] + th["Cm_de"] * de)
    return CD, CL, Cm


def hfb320_equations(coefs):
    """The state and output equations of :func:`hfb320_longitudinal` with the aerodynamic model
    ``coefs(x, u, theta) -> (CD, CL, Cm)`` (x: V, alpha, theta, q; u: de, thrust).

    Returns ``(state, output)`` for an :class:`OemModel`; ``theta`` is whatever ``coefs`` reads
    (TC04's linear derivatives here, a network in :mod:`aeroderiv_jax.neural_oem`). The output
    evaluates the aerodynamic model and the state equations once (qdot is the pitch equation).
    """
    c = HFB320

    def dynamics(x, u, th):
        """(xdot, CD, CL, qbar): the state derivatives and what the outputs reuse."""
        V, alpha, theta, q, F = x[0], x[1], x[2], x[3], u[1]
        CD, CL, Cm = coefs(x, u, th)
        qbar = 0.5 * c["rho"] * V**2
        sa = alpha + c["sigma_T"]
        xdot = jnp.stack([
            -c["S_m"] * qbar * CD + F * jnp.cos(sa) / c["m"] + c["g"] * jnp.sin(alpha - theta),
            (-c["S_m"] * qbar * CL / V - F * jnp.sin(sa) / (c["m"] * V) + q
             + c["g"] * jnp.cos(alpha - theta) / V),
            q,
            c["Sc_Iy"] * qbar * Cm + c["F_m"] * F,
        ])
        return xdot, CD, CL, qbar

    def state(x, u, th):
        return dynamics(x, u, th)[0]

    def output(x, u, th):
        alpha, F = x[1], u[1]
        xdot, CD, CL, qbar = dynamics(x, u, th)
        CX = CL * jnp.sin(alpha) - CD * jnp.cos(alpha)
        CZ = -CL * jnp.cos(alpha) - CD * jnp.sin(alpha)
        return jnp.stack([
            x[0], alpha, x[2], x[3], xdot[3],
            qbar * c["S_m"] * CX + F * jnp.cos(c["sigma_T"]) / c["m"],
            qbar * c["S_m"] * CZ - F * jnp.sin(c["sigma_T"]) / c["m"],
        ])

    return state, output


_hfb_state, _hfb_output = hfb320_equations(_hfb_coeffs)
#: The HFB-320 model's names (TC04): states, inputs, outputs.
HFB320_STATES = ("V", "alpha", "theta", "q")
HFB320_INPUTS = ("de", "thrust")
HFB320_OUTPUTS = ("V", "alpha", "theta", "q", "qdot", "ax", "az")


def hfb320_longitudinal() -> OemModel:
    """HFB-320 longitudinal motion, nonlinear point-mass model (FVSysID TC04).

    States V (m/s), alpha, theta (rad), q (rad/s); inputs de (rad), thrust F (N); outputs V,
    alpha, theta, q, qdot (the pitch equation), ax, az (m/s^2). With qbar = rho V^2 / 2:
    CD = CD_0 + CD_V V/V0 + CD_alpha alpha, CL likewise, Cm = Cm_0 + Cm_V V/V0 + Cm_alpha alpha
    + Cm_q q cbar/V0 + Cm_de de;
    Vdot = -(S/m) qbar CD + F cos(alpha + sigma_T)/m + g sin(alpha - theta),
    alphadot = -(S/m) qbar CL/V - F sin(alpha + sigma_T)/(m V) + q + g cos(alpha - theta)/V,
    thetadot = q, qdot = (S cbar/Iy) qbar Cm - 7.0153e-6 F;
    ax = qbar (S/m) (CL sin alpha - CD cos alpha) + F cos(sigma_T)/m,
    az = qbar (S/m) (-CL cos alpha - CD sin alpha) - F sin(sigma_T)/m. Constants: ``HFB320``.
    x0 = (106.023, 0.111685, 0.104887, -3.32659e-3), fixed. The equations are
    :func:`hfb320_equations` with these linear coefficients (the network's in
    :func:`aeroderiv_jax.neural_oem.neural_hfb320_longitudinal`).
    """
    names = ("CD_0", "CD_V", "CD_alpha", "CL_0", "CL_V", "CL_alpha", "Cm_0", "Cm_V",
             "Cm_alpha", "Cm_q", "Cm_de")
    values = (5.67516e-3, 7.72612e-3, 0.674256, -0.318267, 0.260317, 5.37576, 4.98218e-2,
              1.89182e-2, -0.498586, -25.8439, -0.990687)
    return OemModel("hfb320_longitudinal", states=HFB320_STATES, inputs=HFB320_INPUTS,
                    outputs=HFB320_OUTPUTS,
                    start=dict(zip(names, values)), state=_hfb_state, output=_hfb_output,
                    doc=hfb320_longitudinal.__doc__)
