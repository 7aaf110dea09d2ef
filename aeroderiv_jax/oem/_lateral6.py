"""Lateral-directional motion with nondimensional derivatives (Table 2's keys), the
longitudinal motion taken as measured, built from an aircraft description.

States beta (rad), p, r (rad/s), phi (rad); inputs da, dr (rad), V (m/s), alpha, theta (rad),
q (rad/s), qbar (Pa), ax, az (specific force at the CG, m/s^2, gravity not included),
thrust = T_l + T_r and thrust_diff = T_l - T_r (N); outputs beta, p, r, phi, ay (m/s^2).

With p* = p b/(2V), r* = r b/(2V) (b the full span) and, for C in CY, Cl, Cn,

    C = C_0 + C_beta beta + C_p p* + C_r r* + C_da da + C_dr dr,

the aerodynamic force and moments (Cl, Cn about the aerodynamic reference point r_arp, on the
aircraft's lateral reference length l; the convention of :mod:`aeroderiv_jax.sim._eom` and of the
coefficient preprocessing) are F = (m ax - T, qbar S CY, m az) and, about the CG,

    L = qbar S l Cl + (r_arp x F)_x,   N = qbar S l Cn + (r_arp x F)_z + engine_y (T_l - T_r).

Equations (body axes, inertia tensor with Ixz, Euler angles):

    ay = qbar S CY / m                                   (at the CG)
    ay_acc = ay + rdot x_acc - pdot z_acc + q (p x_acc + q y_acc + r z_acc)
             - y_acc (p^2 + q^2 + r^2)                   (at the accelerometer, r_acc = (x, y, z)_acc)
    betadot = p sin(alpha) - r cos(alpha) + [cos(beta) (ay + g cos(theta) sin(phi))
              - sin(beta) (cos(alpha) (ax - g sin(theta)) + sin(alpha) (az + g cos(theta) cos(phi)))] / V
    Ixx pdot - Ixz rdot = L - (Izz - Iyy) q r + Ixz p q
    Izz rdot - Ixz pdot = N - (Iyy - Ixx) p q - Ixz q r
    phidot = p + (q sin(phi) + r cos(phi)) tan(theta)

(the betadot equation is dbeta/dt of beta = asin(v/V) with the whole acceleration vector, so
no derivative of the measured V is needed). ay_acc is the y component of the specific force at
the accelerometer, a_cg + omega_dot x r_acc + omega x (omega x r_acc), with the model's own
angular accelerations pdot, rdot: fitted to the accelerometer's signal, no measured rate is
differentiated (carrying the signal to the CG, as the coefficient chain does, needs pdot and rdot
differentiated from the rate gyros; on the ATTAS twin that term biased CY_p by about +1%). Optional output biases by_beta, by_p, by_r, by_phi,
by_ay (``biases=True``) absorb sensor offsets of real flight data.
"""

from __future__ import annotations

import functools

import jax.numpy as jnp
import numpy as np

from .._errors import AeroderivError
from ..aircraft import ATTAS, Aircraft
from ..sim._eom import G0
from ._model import OemData, OemModel, check_finite_channels, segments_data

__all__ = ["lateral_6dof", "lateral_6dof_data", "lateral_6dof_outputs", "lateral_equations",
           "rate_regressors", "LATERAL_6DOF_INPUTS", "LATERAL_6DOF_OUTPUTS"]

_VARS = ("0", "beta", "p", "r", "da", "dr")
_COEFS = ("CY", "Cl", "Cn")
LATERAL_6DOF_STATES = ("beta", "p", "r", "phi")
LATERAL_6DOF_INPUTS = ("da", "dr", "V", "alpha", "theta", "q", "qbar", "ax", "az", "thrust",
                       "thrust_diff")
LATERAL_6DOF_OUTPUTS = ("beta", "p", "r", "phi", "ay")
_BIASES = tuple(f"by_{n}" for n in LATERAL_6DOF_OUTPUTS)
_AY = {"cg": "ay", "sensor": "ay_acc"}
#: Where lateral_6dof's fifth output sits: at the CG or where the accelerometer is.
AY_FORMS = tuple(_AY)


def _ay_channel(ay: str, where: str) -> str:
    if ay not in _AY:
        raise AeroderivError(f"{where}: ay must be 'cg' or 'sensor', got {ay!r}")
    return _AY[ay]


def lateral_6dof_outputs(ay: str = "cg") -> tuple[str, ...]:
    """The output names of :func:`lateral_6dof` with ``ay`` ("cg": ``ay``; "sensor": ``ay_acc``)."""
    return LATERAL_6DOF_OUTPUTS[:4] + (_ay_channel(ay, "lateral_6dof"),)


def _start_values() -> dict:
    from ..sim._aero import ATTAS_DERIVATIVES

    return {f"{c}_{v}": float(ATTAS_DERIVATIVES[f"{c}_{v}"]) for c in _COEFS for v in _VARS}


def lateral_equations(ac: Aircraft, g: float, coefs, ay: str = "cg"):
    """The state and output equations of the module docstring with the aerodynamic model
    ``coefs(x, u, theta) -> (CY, Cl, Cn)`` (x: beta, p, r, phi; u: :data:`LATERAL_6DOF_INPUTS`).

    Returns ``(state, output)`` for an :class:`OemModel`. ``theta`` is whatever ``coefs`` reads
    (a dict of Table 2's derivatives here, a network's weights in
    :mod:`aeroderiv_jax.neural_oem`), plus the output biases ``by_*`` when it is a mapping that
    holds them (absent: 0). ``ay``: the fifth output at the CG ("cg") or at the aircraft's
    accelerometer ("sensor", with the model's pdot and rdot).
    """
    _ay_channel(ay, "lateral_equations")
    xa, ya, za = (float(c) for c in ac.accelerometer)
    m, S, lref = ac.mass, ac.S, ac.lateral_ref_length
    Ixx, Iyy, Izz, Ixz = ac.Ixx, ac.Iyy, ac.Izz, ac.Ixz
    rx, ry, rz = (float(c) for c in ac.aero_ref_point)
    ey = float(ac.engine_y)
    det = Ixx * Izz - Ixz * Ixz

    def dynamics(x, u, th):
        """(xdot, CY): the state derivatives and the side-force coefficient they used."""
        beta, p, r, phi = x[0], x[1], x[2], x[3]
        V, alpha, theta, q, qbar, ax, az, T, dT = (u[i] for i in range(2, 11))
        CY, Cl, Cn = coefs(x, u, th)
        qs = qbar * S
        Fx, Fy, Fz = m * ax - T, qs * CY, m * az
        ay = Fy / m
        sa, ca, sb, cb = jnp.sin(alpha), jnp.cos(alpha), jnp.sin(beta), jnp.cos(beta)
        sth, cth, sph, cph = jnp.sin(theta), jnp.cos(theta), jnp.sin(phi), jnp.cos(phi)
        betadot = p * sa - r * ca + (cb * (ay + g * cth * sph)
                                     - sb * (ca * (ax - g * sth) + sa * (az + g * cth * cph))) / V
        L = qs * lref * Cl + (ry * Fz - rz * Fy) - (Izz - Iyy) * q * r + Ixz * p * q
        N = qs * lref * Cn + (rx * Fy - ry * Fx) + ey * dT - (Iyy - Ixx) * p * q - Ixz * q * r
        pdot = (Izz * L + Ixz * N) / det
        rdot = (Ixz * L + Ixx * N) / det
        phidot = p + (q * sph + r * cph) * jnp.tan(theta)
        return jnp.stack([betadot, pdot, rdot, phidot]), CY

    def state(x, u, th):
        return dynamics(x, u, th)[0]

    ay_at_sensor = ay == "sensor"

    def bias(th, name):
        return th[name] if isinstance(th, dict) and name in th else 0.0

    def output(x, u, th):
        if ay_at_sensor:  # the aerodynamic model evaluated once for CY, pdot and rdot
            xdot, CY = dynamics(x, u, th)
            p, r, q, pdot, rdot = x[1], x[2], u[5], xdot[1], xdot[2]
            ay = (u[6] * S * CY / m + rdot * xa - pdot * za + q * (p * xa + q * ya + r * za)
                  - ya * (p * p + q * q + r * r))
        else:
            ay = u[6] * S * coefs(x, u, th)[0] / m
        return jnp.stack([x[0] + bias(th, "by_beta"), x[1] + bias(th, "by_p"),
                          x[2] + bias(th, "by_r"), x[3] + bias(th, "by_phi"),
                          ay + bias(th, "by_ay")])

    return state, output


def rate_regressors(x, u, span: float):
    """(beta, p*, r*, da, dr) of one sample: p* = p b/(2V), r* = r b/(2V) with b the full span."""
    V = u[2]
    return x[0], x[1] * span / (2 * V), x[2] * span / (2 * V), u[0], u[1]


@functools.lru_cache(maxsize=8)
def _functions(ac: Aircraft, g: float, ay: str):
    b = ac.span

    def coefs(x, u, th):
        beta, ps, rs, da, dr = rate_regressors(x, u, b)
        reg = dict(beta=beta, p=ps, r=rs, da=da, dr=dr)
        return [th[f"{c}_0"] + sum(th[f"{c}_{v}"] * reg[v] for v in _VARS[1:]) for c in _COEFS]

    return lateral_equations(ac, g, coefs, ay)


def lateral_6dof(aircraft: Aircraft = ATTAS, *, biases: bool = False, g: float = G0,
                 ay: str = "cg") -> OemModel:
    """The lateral-directional output-error model of ``aircraft`` (module docstring).

    Parameters CY_0 ... Cn_dr (Table 2's keys; start values the ATTAS twin's, Table 2's EEM
    column) and the output biases by_* (held at 0 unless ``biases``). x0: each segment's first
    measured beta, p, r, phi (:func:`lateral_6dof_data`). ``ay``: the lateral specific force
    fitted at the CG ("cg", output ``ay``: what ``aeroderiv data`` writes) or at the
    accelerometer ("sensor", output ``ay_acc``: nothing differentiated; give
    :func:`lateral_6dof_data` the same ``ay``).
    """
    if not isinstance(aircraft, Aircraft):
        raise AeroderivError(f"lateral_6dof: expected an Aircraft, got {type(aircraft).__name__}")
    outputs = lateral_6dof_outputs(ay)
    state, output = _functions(aircraft, float(g), ay)
    start = _start_values()
    start.update({n: 0.0 for n in _BIASES})
    return OemModel("lateral_6dof", states=LATERAL_6DOF_STATES, inputs=LATERAL_6DOF_INPUTS,
                    outputs=outputs, start=start, state=state, output=output,
                    fixed=frozenset() if biases else frozenset(_BIASES),
                    doc=lateral_6dof.__doc__)


_NEEDED_INPUTS = ("da", "dr", "V", "alpha", "theta", "q", "ax", "az")


def lateral_6dof_data(flight, aircraft: Aircraft = ATTAS, *, segments=None,
                      ay: str = "cg") -> OemData:
    """:func:`lateral_6dof`'s data from a :class:`~aeroderiv_jax.flight.FlightData` with CG
    channels (``aeroderiv data attas``'s CSV, or :func:`~aeroderiv_jax.sim.simulate_flight`):
    outputs beta, p, r, phi and ay (``ay="cg"``) or the accelerometer's ay_acc, biases removed
    (``ay="sensor"``); inputs da, dr, V, alpha, theta, q, qbar (or rho V^2 / 2), ax,
    az, thrust_l + thrust_r and thrust_l - thrust_r (or the channel ``thrust``, no difference;
    zeros without thrust channels). One segment per manoeuvre of the record (``segments``:
    their indices, default all); x0 = each segment's first measured beta, p, r, phi.
    """
    name = getattr(flight, "name", "flight")
    _ay_channel(ay, f"{name}: lateral_6dof_data")
    outputs = lateral_6dof_outputs(ay)
    needed = outputs + _NEEDED_INPUTS
    missing = [c for c in needed if c not in flight]
    if "qbar" not in flight and "rho" not in flight:
        missing.append("qbar (or rho)")
    if missing:
        raise AeroderivError(f"{name}: lateral_6dof needs channel(s) {', '.join(missing)}")
    ch = {c: np.asarray(flight[c], float) for c in needed}
    ch["qbar"] = (np.asarray(flight["qbar"], float) if "qbar" in flight
                  else 0.5 * np.asarray(flight["rho"], float) * ch["V"] ** 2)
    n = flight.n_samples
    if "thrust_l" in flight and "thrust_r" in flight:
        tl, tr = np.asarray(flight["thrust_l"], float), np.asarray(flight["thrust_r"], float)
        ch["thrust"], ch["thrust_diff"] = tl + tr, tl - tr
    elif "thrust" in flight:
        ch["thrust"], ch["thrust_diff"] = np.asarray(flight["thrust"], float), np.zeros(n)
    else:
        ch["thrust"], ch["thrust_diff"] = np.zeros(n), np.zeros(n)
    check_finite_channels(ch, name)
    return segments_data(flight, ch, outputs, LATERAL_6DOF_INPUTS, 4, segments, name)
