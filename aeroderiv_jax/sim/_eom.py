"""Rigid-body equations of motion (6-DOF, flat earth), the RK4 integrator, sensor outputs.

State vector (``STATE_NAMES``)::

    u, v, w        velocity of the CG in body axes, m/s
    p, q, r        body rates, rad/s
    phi, theta, psi  Euler angles (yaw-pitch-roll sequence), rad
    x, y, z        position, north-east-down, m

Equations (body axes x forward, y right, z down; the inertia tensor has the product of inertia
Ixz = int x z dm, so ``I = [[Ixx, 0, -Ixz], [0, Iyy, 0], [-Ixz, 0, Izz]]``)::

    m (du/dt + q w - r v) = X - m g sin(theta)
    m (dv/dt + r u - p w) = Y + m g cos(theta) sin(phi)
    m (dw/dt + p v - q u) = Z + m g cos(theta) cos(phi)
    I domega/dt + omega x (I omega) = M_cg
    dphi/dt = p + (q sin(phi) + r cos(phi)) tan(theta),  dtheta/dt = q cos(phi) - r sin(phi),
    dpsi/dt = (q sin(phi) + r cos(phi)) / cos(theta)

(Euler angles are singular at theta = +-90 deg; the manoeuvres here stay far from it.)
Forces: aerodynamic qbar S (CX, CY, CZ) and the thrust of two engines along body x at
(0, -+engine_y, engine_z) (left, right). Moments about the CG: the aerodynamic moments
qbar S (l Cl, cbar Cm, l Cn) act at the aerodynamic reference point r_arp, so
M_cg = M_arp + r_arp x F_aero; the thrust adds sum_i r_i x (T_i, 0, 0). l is the aircraft's
lateral reference length; qbar = rho V^2 / 2 with V at the CG; rho is constant.

Sensors (used in reverse by the coefficient preprocessing):

* noseboom at r_nb: the local airspeed vector V_cg + omega x r_nb gives ``alpha_nb`` =
  atan2(w_nb, u_nb), ``beta_nb`` = asin(v_nb / V_nb), ``V_nb`` = |V_nb| (no flow distortion);
* accelerometer at r_acc: the specific force a_cg + domega/dt x r_acc + omega x (omega x r_acc),
  where a_cg = (F_aero + F_thrust) / m is the specific force at the CG (channels ax, ay, az).

An aerodynamic model with Kirchhoff flow separation (:mod:`._separation`) reads the angle-of-
attack rate alphadot = (u wdot - w udot) / (u^2 + w^2) of these equations (solved for, where the
coefficients depend on it) and may add states after the twelve (the lagging separation points,
x[12:], with their own first-order equations).

The integrator is the classical fourth-order Runge-Kutta method in a ``lax.scan``; controls and
thrust are given at the sample times and linearly interpolated between them; ``substeps`` RK4
steps are taken per sample interval.
"""

from __future__ import annotations

from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .._errors import AeroderivError
from ..aircraft import Aircraft
from ._aero import (_as_pytree, aero_state_count, aero_state_rates, alphadot_in_coefficients,
                    body_coefficients, needs_alphadot)
from ._separation import downstroke_rate

__all__ = [
    "STATE_NAMES",
    "CONTROL_NAMES",
    "G0",
    "AircraftParams",
    "aircraft_params",
    "flow_variables",
    "forces_and_moments",
    "state_derivative",
    "rk4_step",
    "simulate",
    "simulate_many",
    "sample_outputs",
]

STATE_NAMES = ("u", "v", "w", "p", "q", "r", "phi", "theta", "psi", "x", "y", "z")
CONTROL_NAMES = ("da", "de", "dr")
G0 = 9.80665  # standard gravity, m/s^2


class AircraftParams(NamedTuple):
    """The numbers of an :class:`~aeroderiv_jax.aircraft.Aircraft` as arrays (a pytree)."""

    mass: jax.Array
    S: jax.Array
    span: jax.Array
    cbar: jax.Array
    lref: jax.Array
    inertia: jax.Array
    inertia_inv: jax.Array
    r_arp: jax.Array
    r_nb: jax.Array
    r_acc: jax.Array
    engine_y: jax.Array
    engine_z: jax.Array


def aircraft_params(ac: Aircraft | AircraftParams) -> AircraftParams:
    if isinstance(ac, AircraftParams):
        return ac
    if not isinstance(ac, Aircraft):
        raise AeroderivError(f"expected an Aircraft, got {type(ac).__name__}")
    f = lambda v: jnp.asarray(v, dtype=float)  # noqa: E731
    inertia = [[ac.Ixx, 0.0, -ac.Ixz], [0.0, ac.Iyy, 0.0], [-ac.Ixz, 0.0, ac.Izz]]
    return AircraftParams(
        f(ac.mass), f(ac.S), f(ac.span), f(ac.cbar), f(ac.lateral_ref_length), f(inertia),
        f(np.linalg.inv(np.asarray(inertia))), f(ac.aero_ref_point), f(ac.noseboom),
        f(ac.accelerometer), f(ac.engine_y), f(ac.engine_z),
    )


def flow_variables(acp: AircraftParams, x) -> dict:
    """alpha, beta, V, p, q, r and p*, q*, r* at the CG from one state vector."""
    u, v, w, p, q, r = x[0], x[1], x[2], x[3], x[4], x[5]
    V = jnp.sqrt(u * u + v * v + w * w)
    alpha = jnp.arctan2(w, u)
    beta = jnp.arcsin(v / V)
    return dict(alpha=alpha, beta=beta, V=V, p=p, q=q, r=r,
                pstar=p * acp.span / (2 * V), qstar=q * acp.cbar / (2 * V),
                rstar=r * acp.span / (2 * V))


def forces_and_moments(acp: AircraftParams, aero, x, u, thrust, rho, flow=None) -> dict:
    """Body-axis forces and moments about the CG, with the coefficients and flow variables.

    ``u`` = (da, de, dr) rad, ``thrust`` = (left, right) N; ``flow``: the flow variables when
    already computed (with ``alphadot`` and ``aero_states`` for a model with a separation).
    """
    flow = flow_variables(acp, x) if flow is None else flow
    controls = dict(da=u[0], de=u[1], dr=u[2])
    coefs = body_coefficients(aero(flow, controls), flow["alpha"])
    qbar = 0.5 * rho * flow["V"] ** 2
    qs = qbar * acp.S
    f_aero = qs * jnp.stack([coefs["CX"], coefs["CY"], coefs["CZ"]])
    m_arp = qs * jnp.stack([acp.lref * coefs["Cl"], acp.cbar * coefs["Cm"], acp.lref * coefs["Cn"]])
    m_aero = m_arp + jnp.cross(acp.r_arp, f_aero)
    tl, tr = thrust[0], thrust[1]
    zero = jnp.zeros_like(tl)
    f_thrust = jnp.stack([tl + tr, zero, zero])
    # sum_i r_i x (T_i, 0, 0) with r_l = (0, -ey, ez), r_r = (0, ey, ez)
    m_thrust = jnp.stack([zero, acp.engine_z * (tl + tr), acp.engine_y * (tl - tr)])
    return dict(flow=flow, coefs=coefs, qbar=qbar, f_aero=f_aero, m_aero=m_aero,
                f_thrust=f_thrust, m_thrust=m_thrust)


def _alphadot(x, xdot):
    """d/dt atan2(w, u) = (u wdot - w udot) / (u^2 + w^2)."""
    u, w = x[0], x[2]
    return (u * xdot[2] - w * xdot[0]) / (u * u + w * w)


def _derivative_and_outputs(acp, aero, x, u, thrust, rho, g, alphadot=None):
    """dx/dt with the forces; for a model with a separation (:mod:`._separation`) also the
    angle-of-attack rate it reads and the rates of its states (x[12:]). ``alphadot``: the rate
    the separation reads, when given (trim: 0, steady flight), instead of the one solved for."""
    if not needs_alphadot(aero):
        return _rigid_body(acp, aero, x, None, u, thrust, rho, g)
    flow = flow_variables(acp, x)
    k = aero_state_count(aero)
    if k:
        flow["aero_states"] = x[12:12 + k]
    if alphadot is not None:
        flow["alphadot"] = jnp.asarray(alphadot, dtype=flow["alpha"].dtype)
        xdot, fm, spec, wdot = _rigid_body(acp, aero, x, flow, u, thrust, rho, g)
        if k:
            xdot = jnp.concatenate([xdot, aero_state_rates(aero, flow)])
        return xdot, fm, spec, wdot

    def rigid(y):
        return _rigid_body(acp, aero, x, {**flow, "alphadot": y}, u, thrust, rho, g)

    zero = jnp.zeros_like(flow["alpha"])
    y0 = _alphadot(x, rigid(zero)[0])
    y = y0
    if alphadot_in_coefficients(aero):
        # the rigid-body equations give alphadot = A - qbar S CL / (m V cos beta), A free of the
        # aerodynamic coefficients (CD acts along the airspeed, CY and the moments not in the
        # x-z force balance), so alphadot = y0 - k (CL(alphadot) - CL(0)): a scalar equation in
        # CL alone (:func:`._separation.downstroke_rate`)
        gain = 0.5 * rho * flow["V"] * acp.S / (acp.mass * jnp.cos(flow["beta"]))

        def lift(yy):  # the only part of CL that depends on alphadot
            return aero.alphadot_lift({**flow, "alphadot": yy})

        y = downstroke_rate(y0, gain, lift)
    flow["alphadot"] = y
    xdot, fm, spec, wdot = _rigid_body(acp, aero, x, flow, u, thrust, rho, g)
    if k:
        xdot = jnp.concatenate([xdot, aero_state_rates(aero, flow)])
    return xdot, fm, spec, wdot


def _rigid_body(acp, aero, x, flow, u, thrust, rho, g):
    fm = forces_and_moments(acp, aero, x, u, thrust, rho, flow)
    vel, omega = x[0:3], x[3:6]
    phi, theta, psi = x[6], x[7], x[8]
    sphi, cphi, sth, cth = jnp.sin(phi), jnp.cos(phi), jnp.sin(theta), jnp.cos(theta)
    spsi, cpsi = jnp.sin(psi), jnp.cos(psi)
    spec = (fm["f_aero"] + fm["f_thrust"]) / acp.mass  # specific force at the CG
    grav = g * jnp.stack([-sth, cth * sphi, cth * cphi])
    vdot = spec + grav - jnp.cross(omega, vel)
    inertia = acp.inertia
    moment = fm["m_aero"] + fm["m_thrust"]
    wdot = acp.inertia_inv @ (moment - jnp.cross(omega, inertia @ omega))
    p, q, r = omega[0], omega[1], omega[2]
    euler_dot = jnp.stack([
        p + (q * sphi + r * cphi) * jnp.tan(theta),
        q * cphi - r * sphi,
        (q * sphi + r * cphi) / cth,
    ])
    # body -> north-east-down rotation (yaw psi, pitch theta, roll phi)
    rot = jnp.stack([
        jnp.stack([cth * cpsi, sphi * sth * cpsi - cphi * spsi, cphi * sth * cpsi + sphi * spsi]),
        jnp.stack([cth * spsi, sphi * sth * spsi + cphi * cpsi, cphi * sth * spsi - sphi * cpsi]),
        jnp.stack([-sth, sphi * cth, cphi * cth]),
    ])
    xdot = jnp.concatenate([vdot, wdot, euler_dot, rot @ vel])
    return xdot, fm, spec, wdot


def state_derivative(acp: AircraftParams, aero, x, u, thrust, rho, g=G0, alphadot=None):
    """dx/dt of the equations of motion (module docstring) for one state, controls, thrust.
    ``alphadot``: for a model with a separation, the angle-of-attack rate it reads (default:
    the rate of these equations, solved for)."""
    return _derivative_and_outputs(acp, aero, x, u, thrust, rho, g, alphadot)[0]


_RK4_C = (0.0, 0.5, 0.5, 1.0)  # stage times (fractions of the step) = stage weights a_i
_RK4_B = (1.0, 2.0, 2.0, 1.0)  # weights of the stage slopes, over 6


def rk4_step(f, x, h):
    """One classical Runge-Kutta step of dx/dt = f(s, x), s in [0, 1] the fraction of the step:
    k1 = f(0, x), k2 = f(1/2, x + h k1 / 2), k3 = f(1/2, x + h k2 / 2), k4 = f(1, x + h k3),
    x + h (k1 + 2 k2 + 2 k3 + k4) / 6. The four stages run in a ``lax.scan`` so that ``f`` is
    traced (and compiled) once."""
    x = jnp.asarray(x)
    c = jnp.asarray(_RK4_C, dtype=x.dtype)
    b = jnp.asarray(_RK4_B, dtype=x.dtype)

    def stage(carry, cb):
        k_prev, acc = carry
        ci, bi = cb
        k = f(ci, x + (ci * h) * k_prev)
        return (k, acc + bi * k), None

    zero = jnp.zeros_like(x)
    (_, acc), _ = jax.lax.scan(stage, (zero, zero), (c, b))
    return x + (h / 6.0) * acc


@partial(jax.jit, static_argnames=("substeps",))
def _simulate_jit(acp, aero, controls, thrust, x0, dt, rho, g, substeps):
    h = dt / substeps

    def interval(x, inp):
        u0, u1, t0, t1 = inp

        def sub(x, j):
            def f(s, xx):
                a = (j + s) / substeps
                return state_derivative(acp, aero, xx, u0 + a * (u1 - u0), t0 + a * (t1 - t0),
                                        rho, g)

            return rk4_step(f, x, h), None

        x, _ = jax.lax.scan(sub, x, jnp.arange(substeps, dtype=x.dtype))
        return x, x

    inputs = (controls[:-1], controls[1:], thrust[:-1], thrust[1:])
    _, xs = jax.lax.scan(interval, x0, inputs)
    return jnp.concatenate([x0[None], xs], axis=0)


def _check_inputs(controls, thrust, x0, dt, substeps, n_aero=0):
    controls = jnp.asarray(controls, dtype=float)
    thrust = jnp.asarray(thrust, dtype=float)
    x0 = jnp.asarray(x0, dtype=float)
    if controls.ndim < 2 or controls.shape[-1] != 3:
        raise AeroderivError(
            f"controls: expected shape (samples, 3) for da, de, dr, got {controls.shape}")
    if thrust.shape != controls.shape[:-1] + (2,):
        raise AeroderivError(
            f"thrust: expected shape {controls.shape[:-1] + (2,)} (left, right), got {thrust.shape}"
        )
    n_x = len(STATE_NAMES) + int(n_aero)
    if x0.shape != controls.shape[:-2] + (n_x,):
        raise AeroderivError(f"x0: expected shape {controls.shape[:-2] + (n_x,)}, got {x0.shape}"
                             + (f" (12 rigid-body states and {n_aero} of the aerodynamic model)"
                                if n_aero else ""))
    if controls.shape[-2] < 1:
        raise AeroderivError("controls: need at least one sample")
    if not (isinstance(substeps, (int, np.integer)) and substeps >= 1):
        raise AeroderivError(f"substeps must be a positive integer, got {substeps!r}")
    if not float(dt) > 0:
        raise AeroderivError(f"dt must be positive, got {dt!r}")
    return controls, thrust, x0


def simulate(aircraft, aero, controls, thrust, x0, *, dt=0.04, rho=0.730, substeps=2, g=G0):
    """States at the sample times (samples x 12, the first row is ``x0``).

    ``controls``: samples x 3 (da, de, dr, rad); ``thrust``: samples x 2 (left, right engine, N);
    both linearly interpolated between samples. ``substeps`` RK4 steps per sample interval dt.
    """
    aero = _as_pytree(aero)
    controls, thrust, x0 = _check_inputs(controls, thrust, x0, dt, substeps, aero_state_count(aero))
    if controls.ndim != 2:
        raise AeroderivError("simulate: one run at a time (use simulate_many for a batch)")
    return _simulate_jit(aircraft_params(aircraft), _as_pytree(aero), controls, thrust, x0,
                         float(dt), float(rho), float(g), int(substeps))


@partial(jax.jit, static_argnames=("substeps",))
def _simulate_many_jit(acp, aero, controls, thrust, x0, dt, rho, g, substeps):
    run = lambda c, t, x: _simulate_jit(acp, aero, c, t, x, dt, rho, g, substeps)  # noqa: E731
    return jax.vmap(run)(controls, thrust, x0)


def simulate_many(aircraft, aero, controls, thrust, x0, *, dt=0.04, rho=0.730, substeps=2, g=G0):
    """:func:`simulate` over a leading batch axis (runs x samples x ..., one compilation)."""
    aero = _as_pytree(aero)
    controls, thrust, x0 = _check_inputs(controls, thrust, x0, dt, substeps, aero_state_count(aero))
    if controls.ndim != 3:
        raise AeroderivError("simulate_many: controls must be runs x samples x 3")
    return _simulate_many_jit(aircraft_params(aircraft), _as_pytree(aero), controls, thrust, x0,
                              float(dt), float(rho), float(g), int(substeps))


def _outputs_one(acp, aero, x, u, thrust, rho, g):
    xdot, fm, spec, wdot = _derivative_and_outputs(acp, aero, x, u, thrust, rho, g)
    omega = x[3:6]
    vel_nb = x[0:3] + jnp.cross(omega, acp.r_nb)
    V_nb = jnp.linalg.norm(vel_nb)
    acc = spec + jnp.cross(wdot, acp.r_acc) + jnp.cross(omega, jnp.cross(omega, acp.r_acc))
    flow = fm["flow"]
    out = {k: flow[k] for k in ("alpha", "beta", "V", "p", "q", "r", "pstar", "qstar", "rstar")}
    out.update({n: x[i] for i, n in enumerate(STATE_NAMES) if n in ("phi", "theta", "psi")})
    out.update(da=u[0], de=u[1], dr=u[2], qbar=fm["qbar"], rho=rho * jnp.ones_like(fm["qbar"]),
               ax=spec[0], ay=spec[1], az=spec[2])
    out.update(fm["coefs"])
    if "alphadot" in flow:  # a model with a separation: the rate it read and its points
        out["alphadot"] = flow["alphadot"]
        for i, (X, _) in enumerate(aero.separation_points(flow)):
            out["X_separation" + (f"_{i + 1}" if i else "")] = X
    out.update(alpha_nb=jnp.arctan2(vel_nb[2], vel_nb[0]), beta_nb=jnp.arcsin(vel_nb[1] / V_nb),
               V_nb=V_nb, ax_acc=acc[0], ay_acc=acc[1], az_acc=acc[2],
               thrust_l=thrust[0], thrust_r=thrust[1],
               pdot=wdot[0], qdot=wdot[1], rdot=wdot[2], h=-x[11])
    return out


@jax.jit
def _outputs_jit(acp, aero, states, controls, thrust, rho, g):
    return jax.vmap(_outputs_one, in_axes=(None, None, 0, 0, 0, None, None))(
        acp, aero, states, controls, thrust, rho, g)


def sample_outputs(aircraft, aero, states, controls, thrust, *, rho=0.730, g=G0) -> dict:
    """Every channel at the samples: the CG truth of the vocabulary (alpha ... Cn, specific force
    ax, ay, az at the CG), the raw sensor signals (alpha_nb, beta_nb, V_nb, ax_acc, ay_acc,
    az_acc, thrust_l, thrust_r), the angular accelerations pdot, qdot, rdot and the altitude h
    (m above the start of the run). Arrays of shape (samples,), noise-free."""
    states = jnp.asarray(states, dtype=float)
    controls = jnp.asarray(controls, dtype=float)
    thrust = jnp.asarray(thrust, dtype=float)
    aero = _as_pytree(aero)
    n_x = len(STATE_NAMES) + aero_state_count(aero)
    if states.ndim != 2 or states.shape[1] != n_x:
        raise AeroderivError(f"states: expected shape (samples, {n_x}), got {states.shape}")
    if controls.shape != (states.shape[0], 3) or thrust.shape != (states.shape[0], 2):
        raise AeroderivError("sample_outputs: controls (samples, 3) and thrust (samples, 2) needed")
    return _outputs_jit(aircraft_params(aircraft), aero, states, controls, thrust,
                        float(rho), float(g))
