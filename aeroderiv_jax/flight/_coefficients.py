"""Aerodynamic coefficients from measured signals (the paper's Sec. III data preparation).

Conventions (shared with the simulator):

* body axes: x forward, y right, z down; every position is relative to the CG, in m;
* the velocity at a sensor is V_cg + omega x r_sensor, so the flow at the noseboom is carried to
  the CG by subtracting omega x r_noseboom from the body velocities (u, v, w) = V (cos(alpha)
  cos(beta), sin(beta), sin(alpha) cos(beta));
* the accelerometer measures the specific force a_cg + omega_dot x r + omega x (omega x r),
  with r its position;
* thrust acts along body x at (0, +-engine_y, engine_z) (right engine at +engine_y); its force
  (T_l + T_r, 0, 0) and its moments (0, engine_z (T_l + T_r), engine_y (T_l - T_r)) are removed;
* the aerodynamic moments are referred to the aerodynamic reference point:
  M_arp = M_cg - r_arp x F_aero;
* Cl = L / (qbar S l_ref), Cn = N / (qbar S l_ref) with l_ref = ``aircraft.lateral_ref_length``
  (10.75 m, the semi-span, for the ATTAS preset); Cm = M / (qbar S cbar);
* nondimensional rates with the full span: p* = p b / (2V), r* = r b / (2V), q* = q cbar / (2V).

The chain (:func:`coefficients_from_raw`):

1. biases are subtracted from rates and accelerations;
2. alpha, beta, V are carried from the noseboom to the CG with the (bias-corrected, unsmoothed)
   rates, then smoothed;
3. angular accelerations come from differentiating the *smoothed* rates; the rates themselves
   enter everything else unsmoothed (omega x r, the accelerometer transfer, the inertia terms of
   Euler's equations, p*, q*, r*);
4. the accelerations are carried from the accelerometer to the CG;
5. forces X = m a_x - T, Y = m a_y, Z = m a_z; moments from Euler's equations
   L = Ixx p' - Ixz (r' + p q) + (Izz - Iyy) q r,
   M = Iyy q' + (Ixx - Izz) p r + Ixz (p^2 - r^2),
   N = Izz r' - Ixz (p' - q r) + (Iyy - Ixx) p q, minus the thrust moments, referred to the
   aerodynamic reference point;
6. CX, CY, CZ = force / (qbar S), CL = -CZ cos(alpha) + CX sin(alpha),
   CD = -CX cos(alpha) - CZ sin(alpha), Cl, Cm, Cn as above, qbar = rho V^2 / 2.

Smoothing and differentiation restart at every segment boundary (:mod:`._filters`).

``chain="matched"`` (not the paper's) smooths every measured signal once, with the same smoother,
before step 2 - rates, accelerations, noseboom flow, controls, thrust, attitudes, density - and
then uses only those: the angular accelerations are the central differences (the 17-point
differentiator above, whichever smoother) of the smoothed rates, the rates, p*, r*, the controls
and the accelerations that enter the coefficients are the smoothed ones, and nothing is smoothed a
second time. Smoothing is linear, so a coefficient that is a linear combination of the regressors
stays, to first order (qbar, the rate products and the flow transfer are mildly nonlinear), the
same combination of the smoothed regressors. The paper's chain pairs smoothed angular
accelerations with unsmoothed rates and controls, which biases the equation-error fit wherever
the inputs change quickly (on the noise-free ATTAS twin: Cl_p -1.7%, Cl_da -1.7%, CY_p +1.5%;
matched: within 0.23%; ``tests/test_flight_coefficients.py`` checks it).
"""

from __future__ import annotations

import numpy as np

from .._errors import AeroderivError
from ..aircraft import Aircraft
from ._filters import derivative, smooth
from ._readers import ATTAS_BIASES
from ._record import FlightData

__all__ = ["coefficients_from_raw", "cross", "flow_to_cg", "accel_to_cg", "rigid_body_moments"]

_AUTO = "auto"


def cross(a, b) -> np.ndarray:
    """Row-wise cross product of (..., 3) arrays."""
    return np.cross(np.asarray(a, float), np.asarray(b, float))


def flow_to_cg(V, alpha, beta, omega, r_sensor):
    """(V, alpha, beta) at a sensor at ``r_sensor`` -> at the CG: V_cg = V_s - omega x r.

    ``omega`` is (n, 3) of (p, q, r); angles in rad. Returns (V, alpha, beta) at the CG.
    """
    V = np.asarray(V, float)
    alpha = np.asarray(alpha, float)
    beta = np.asarray(beta, float)
    uvw = np.stack(
        [V * np.cos(alpha) * np.cos(beta), V * np.sin(beta), V * np.sin(alpha) * np.cos(beta)], axis=-1
    )
    uvw = uvw - cross(omega, np.broadcast_to(np.asarray(r_sensor, float), uvw.shape))
    Vc = np.linalg.norm(uvw, axis=-1)
    return Vc, np.arctan2(uvw[..., 2], uvw[..., 0]), np.arcsin(uvw[..., 1] / Vc)


def accel_to_cg(a_sensor, omega, omega_dot, r_sensor) -> np.ndarray:
    """Specific force at the CG: a_cg = a_s - omega_dot x r - omega x (omega x r). Arrays (n, 3)."""
    r = np.broadcast_to(np.asarray(r_sensor, float), np.shape(a_sensor))
    return np.asarray(a_sensor, float) - cross(omega_dot, r) - cross(omega, cross(omega, r))


def rigid_body_moments(omega, omega_dot, aircraft: Aircraft) -> np.ndarray:
    """Total moments about the CG (n, 3) from Euler's equations (x-z plane of symmetry)."""
    p, q, r = np.moveaxis(np.asarray(omega, float), -1, 0)
    pd, qd, rd = np.moveaxis(np.asarray(omega_dot, float), -1, 0)
    a = aircraft
    L = a.Ixx * pd - a.Ixz * (rd + p * q) + (a.Izz - a.Iyy) * q * r
    M = a.Iyy * qd + (a.Ixx - a.Izz) * p * r + a.Ixz * (p**2 - r**2)
    N = a.Izz * rd - a.Ixz * (pd - q * r) + (a.Iyy - a.Ixx) * p * q
    return np.stack([L, M, N], axis=-1)


def _channel(raw: FlightData, name: str) -> np.ndarray:
    x = raw[name]
    if not np.all(np.isfinite(x)):
        i = int(np.flatnonzero(~np.isfinite(x))[0])
        raise AeroderivError(f"{raw.name}: channel {name!r} is not finite at sample {i}")
    return x


def _thrust(raw: FlightData, get=None):
    get = get or (lambda c: _channel(raw, c))
    if "thrust_l" in raw and "thrust_r" in raw:
        return get("thrust_l"), get("thrust_r")
    if "thrust" in raw:  # total thrust on the centre line: split evenly, no yawing moment
        half = 0.5 * get("thrust")
        return half, half
    raise AeroderivError(f"{raw.name}: no thrust channels (thrust_l and thrust_r, or thrust)")


def coefficients_from_raw(
    raw: FlightData,
    aircraft: Aircraft,
    *,
    biases=_AUTO,
    smoother: str = "spencer",
    flow_at: str = _AUTO,
    savgol_window: int = 15,
    savgol_order: int = 3,
    chain: str = "paper",
) -> FlightData:
    """Coefficients and CG flow variables from raw sensor channels (module docstring, Sec. III).

    ``raw`` channels: t, alpha_nb, beta_nb, V_nb, ax_acc, ay_acc, az_acc, p, q, r, phi, theta,
    da (or da_l and da_r), de, dr, rho, thrust_l and thrust_r (or thrust); psi is kept if
    present. ``biases``: a dict over those names (missing ones are zero), None for no
    correction, or "auto": ``raw.meta["biases"]`` when the record says, else
    :data:`ATTAS_BIASES`. ``flow_at``: "noseboom" (carry alpha_nb, beta_nb, V_nb to the CG) or
    "cg" (they are at the CG already; alpha, beta, V are used when present); "auto":
    ``raw.meta["flow_at"]``, default "noseboom". ``smoother``: "spencer" (the paper's) or
    "savgol" (``savgol_window``, ``savgol_order``) for smoothing and differentiation. ``chain``:
    "paper" (steps 1-6 above, the preprocessing behind Table 2) or "matched" (every signal
    smoothed once, alike; module docstring).

    Returns a FlightData on the same time and segments with t, alpha, beta, V, p, q, r, phi,
    theta, (psi), da, de, dr, rho, qbar, pstar, qstar, rstar, ax, ay, az (the specific force at
    the CG), ay_acc (the accelerometer's lateral signal where it sits, less its bias: what
    lateral_6dof's ``ay="sensor"`` output fits), pdot, qdot, rdot, CX, CY, CZ, CD, CL, Cl, Cm, Cn
    and meta (aircraft with its reference lengths, segments,
    settings, sources).
    """
    if not isinstance(aircraft, Aircraft):
        raise AeroderivError(f"coefficients_from_raw: aircraft must be an Aircraft, got {type(aircraft).__name__}")
    if biases == _AUTO:
        biases = raw.meta["biases"] if "biases" in raw.meta else ATTAS_BIASES
    biases = dict(biases or {})
    unknown = sorted(set(biases) - {"ax_acc", "ay_acc", "az_acc", "p", "q", "r"})
    if unknown:
        raise AeroderivError(f"coefficients_from_raw: biases for unknown channel(s) {', '.join(unknown)}")
    if flow_at == _AUTO:
        flow_at = raw.meta.get("flow_at", "noseboom")
    if flow_at not in ("noseboom", "cg"):
        raise AeroderivError(f"coefficients_from_raw: flow_at must be 'noseboom' or 'cg', got {flow_at!r}")
    if smoother not in ("spencer", "savgol"):
        raise AeroderivError(f"coefficients_from_raw: smoother must be 'spencer' or 'savgol', got {smoother!r}")
    if chain not in ("paper", "matched"):
        raise AeroderivError(f"coefficients_from_raw: chain must be 'paper' or 'matched', got {chain!r}")
    kw = {"window": savgol_window, "order": savgol_order} if smoother == "savgol" else {}
    segs = raw.segments
    t = raw.t
    if not np.all(np.isfinite(t)):
        raise AeroderivError(f"{raw.name}: time is not finite")
    sm = lambda x: smooth(x, segs, method=smoother, **kw)  # noqa: E731
    dd = lambda x: derivative(x, t, segs, method=smoother, **kw)  # noqa: E731
    matched = chain == "matched"
    # the matched chain smooths each measured signal once, here; the paper's chain reads them raw
    get = (lambda c: sm(_channel(raw, c))) if matched else (lambda c: _channel(raw, c))  # noqa: E731

    # 1. biases
    p, q, r = (get(c) - biases.get(c, 0.0) for c in ("p", "q", "r"))
    acc = np.stack([get(c) - biases.get(c, 0.0) for c in ("ax_acc", "ay_acc", "az_acc")], -1)
    omega = np.stack([p, q, r], axis=-1)

    # 2. flow variables at the CG, then smoothed (the matched chain smoothed their inputs already)
    if flow_at == "noseboom":
        V, alpha, beta = flow_to_cg(get("V_nb"), get("alpha_nb"), get("beta_nb"), omega, aircraft.noseboom)
    else:
        pick = lambda cg, nb: get(cg if cg in raw else nb)  # noqa: E731
        V, alpha, beta = pick("V", "V_nb"), pick("alpha", "alpha_nb"), pick("beta", "beta_nb")
    if np.any(V <= 0):
        raise AeroderivError(f"{raw.name}: airspeed not positive at sample {int(np.argmax(V <= 0))}")
    if not matched:
        V, alpha, beta = sm(V), sm(alpha), sm(beta)

    # 3. angular accelerations from the smoothed rates; the matched chain's rates are smoothed
    # already and take the plain central difference, so that a Savitzky-Golay differentiator does
    # not smooth them a second time
    if matched:
        omega_dot = np.stack([derivative(x, t, segs, method="spencer") for x in (p, q, r)], axis=-1)
    else:
        omega_dot = np.stack([dd(sm(x)) for x in (p, q, r)], axis=-1)

    # 4. accelerations at the CG
    a_cg = accel_to_cg(acc, omega, omega_dot, aircraft.accelerometer)

    # 5. forces and moments
    tl, tr = _thrust(raw, get)
    F = aircraft.mass * a_cg
    F[:, 0] -= tl + tr
    M = rigid_body_moments(omega, omega_dot, aircraft)
    M[:, 1] -= aircraft.engine_z * (tl + tr)
    M[:, 2] -= aircraft.engine_y * (tl - tr)
    M = M - cross(np.broadcast_to(np.asarray(aircraft.aero_ref_point, float), F.shape), F)

    # 6. coefficients
    rho = get("rho")
    qbar = 0.5 * rho * V**2
    qS = qbar * aircraft.S
    CX, CY, CZ = (F[:, i] / qS for i in range(3))
    lref = aircraft.lateral_ref_length
    Cl, Cm, Cn = M[:, 0] / (qS * lref), M[:, 1] / (qS * aircraft.cbar), M[:, 2] / (qS * lref)
    ca, sa = np.cos(alpha), np.sin(alpha)
    CL = -CZ * ca + CX * sa
    CD = -CX * ca - CZ * sa
    if "da" in raw:
        da = get("da")
    else:
        da = 0.5 * (get("da_r") - get("da_l"))

    ch = {
        "alpha": alpha,
        "beta": beta,
        "V": V,
        "p": p,
        "q": q,
        "r": r,
        "phi": get("phi"),
        "theta": get("theta"),
    }
    if "psi" in raw:
        ch["psi"] = get("psi")
    ch.update(
        da=da,
        de=get("de"),
        dr=get("dr"),
        rho=rho,
        qbar=qbar,
        pstar=p * aircraft.span / (2 * V),
        qstar=q * aircraft.cbar / (2 * V),
        rstar=r * aircraft.span / (2 * V),
        ax=a_cg[:, 0],
        ay=a_cg[:, 1],
        az=a_cg[:, 2],
        ay_acc=acc[:, 1],
        pdot=omega_dot[:, 0],
        qdot=omega_dot[:, 1],
        rdot=omega_dot[:, 2],
        CX=CX,
        CY=CY,
        CZ=CZ,
        CD=CD,
        CL=CL,
        Cl=Cl,
        Cm=Cm,
        Cn=Cn,
    )
    meta = {
        "aircraft": aircraft.to_dict(),
        "moment_ref_length": lref,
        "rate_ref_length": aircraft.span,
        "segments": list(segs),
        "preprocessing": {
            "chain": chain,
            "smoother": smoother,
            **({"savgol_window": savgol_window, "savgol_order": savgol_order} if smoother == "savgol" else {}),
            "biases": biases,
            "flow_at": flow_at,
        },
        "sources": raw.meta.get("sources", []),
        "raw_name": raw.name,
    }
    return FlightData(t.copy(), ch, segs, meta, name=raw.name)
