"""Simulation of a coefficient model against a measured flight: the equations of motion
integrated with the measured controls, compared with the measured states.

States: alpha, q, theta (longitudinal group) and beta, p, r, phi (lateral group). A group is
integrated when its moment coefficients have a model (lateral: Cl and Cn; longitudinal: Cm);
otherwise its states are taken as measured inputs, and so are the airspeed V (no drag model),
rho, the thrust and every force coefficient without a model (CY, CL) as well as CX and CZ
(needed only for the moment transfer to the CG). With flat earth, constant gravity, body axes
x forward, y right, z down and the aircraft's Ixz (the conventions of
:mod:`aeroderiv_jax.sim` and :func:`aeroderiv_jax.flight.coefficients_from_raw`):

    alpha' = q - tan(beta)(p cos(alpha) + r sin(alpha))
             + [-qbar S CL - T sin(alpha)] / (m V cos(beta))
             + g (cos(alpha) cos(theta) cos(phi) + sin(alpha) sin(theta)) / (V cos(beta))
    beta'  = [qbar S CY / m + g cos(theta) sin(phi) + p w - r u - V' sin(beta)] / (V cos(beta)),
             u = V cos(alpha) cos(beta), w = V sin(alpha) cos(beta)
    Iyy q' = M - (Ixx - Izz) p r - Ixz (p^2 - r^2)
    [Ixx -Ixz; -Ixz Izz] [p'; r'] = [L + Ixz p q - (Izz - Iyy) q r; N - Ixz q r - (Iyy - Ixx) p q]
    phi'   = p + (q sin(phi) + r cos(phi)) tan(theta),   theta' = q cos(phi) - r sin(phi)

with the moments about the CG L, M, N = qbar S (l Cl, cbar Cm, l Cn) + r_arp x F_aero + thrust
moments (0, engine_z (T_l + T_r), engine_y (T_l - T_r)), F_aero = qbar S (CX, CY, CZ), l the
aircraft's lateral reference length, p* = p b/(2V), r* = r b/(2V), q* = q cbar/(2V) from the
integrated rates, g the simulator's standard gravity. The integrator is the simulator's RK4
step (:func:`aeroderiv_jax.sim.rk4_step`, ``substeps`` steps per sample interval) in a
``lax.scan``, the measured inputs linearly interpolated between samples; each segment starts
from the measured state at its first sample. The sensitivities d state / d theta are
forward-mode derivatives through that scan (``jax.jacfwd``).

A flow separation term (:class:`._terms.SeparationRegressor`, quasi-steady: tau1 = 0) reads the
*simulated* alpha where alpha is integrated: its regressor is computed at every evaluation from
the state's alpha and the angle-of-attack rate of these equations. The lift reads that rate and
the rate the lift, so the rate is the root of the scalar equation alpha' = y0 - k (CL(alpha') -
CL(0)), k = qbar S / (m V cos beta), solved as the simulator solves it
(:func:`aeroderiv_jax.sim._separation.downstroke_rate`). Elsewhere (alpha measured, or a lagged
separation, tau1 > 0, whose point would be a state of its own) the term reads its channel
``separation_<coefficient>``, computed from the measured alpha.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from .._compile import CompileCache, signature
from .._errors import AeroderivError
from ..aircraft import Aircraft
from ..sim._eom import G0, rk4_step
from ..sim._separation import (downstroke_rate, kirchhoff_point, separation_argument,
                               separation_increment)
from ..sim._terms import Term, evaluate_term
from ._terms import SeparationRegressor

__all__ = ["STATES", "SIMULATION_INPUTS", "simulated_groups", "missing_inputs", "simulate_model",
           "state_sensitivity", "make_derivative", "simulation_inputs", "state_separations"]

STATES = ("alpha", "q", "theta", "beta", "p", "r", "phi")
_LONG = ("alpha", "q", "theta")
_LAT = ("beta", "p", "r", "phi")
#: channels the simulation reads from the flight (optional ones default as stated)
SIMULATION_INPUTS = ("V", "rho", "alpha", "q", "theta", "beta", "p", "r", "phi", "da", "de", "dr")


def simulated_groups(model: Mapping) -> tuple[bool, bool]:
    """(longitudinal, lateral): which state groups a model lets us integrate."""
    return "Cm" in model, ("Cl" in model and "Cn" in model)


_NEED = ("V", "alpha", "q", "theta", "beta", "p", "r", "phi", "da", "de", "dr")


def missing_inputs(flight, model: Mapping) -> list[str]:
    """The channels the simulation of ``model`` needs and the flight lacks (empty: it can
    run): the states and controls, rho or qbar, a CY (CL) channel where the lateral
    (longitudinal) group is integrated without a CY (CL) model, and every channel of the
    model's terms (p*, q*, r* are computed)."""
    lon, lat = simulated_groups(model)
    out = [c for c in _NEED if c not in flight]
    if "rho" not in flight and "qbar" not in flight:
        out.append("rho (or qbar)")
    if lat and "CY" not in model and "CY" not in flight:
        out.append("CY")
    if lon and "CL" not in model and "CL" not in flight:
        out.append("CL")
    extra = sorted({c for terms in model.values() for t in terms for c in t.channels}
                   - set(_NEED) - {"pstar", "qstar", "rstar"})
    out += [c for c in extra if c not in flight]
    return out


def simulation_inputs(flight, model, aircraft: Aircraft):
    """(names, U): the inputs the simulation of ``model`` reads, one column per name."""
    return _inputs(flight, model, aircraft)


def _inputs(flight, model, aircraft: Aircraft):
    lon, lat = simulated_groups(model)
    if not (lon or lat):
        raise AeroderivError("simulation: the model has no moment coefficient (Cm, or Cl and Cn)")
    missing = missing_inputs(flight, model)
    if missing:
        raise AeroderivError(f"{flight.name}: simulation needs channel(s) {', '.join(missing)}")
    need = list(_NEED)
    ch = {c: np.asarray(flight[c], float) for c in need}
    n = flight.n_samples
    ch["rho"] = np.asarray(flight["rho"], float) if "rho" in flight else (
        2 * np.asarray(flight["qbar"], float) / ch["V"] ** 2 if "qbar" in flight else None)
    if ch["rho"] is None:
        raise AeroderivError(f"{flight.name}: simulation needs rho or qbar")
    if "thrust_l" in flight and "thrust_r" in flight:
        ch["T_l"], ch["T_r"] = np.asarray(flight["thrust_l"]), np.asarray(flight["thrust_r"])
    elif "thrust" in flight:
        ch["T_l"] = ch["T_r"] = 0.5 * np.asarray(flight["thrust"])
    else:
        ch["T_l"] = ch["T_r"] = np.zeros(n)
    for c in ("CX", "CZ", "CY", "CL"):
        ch[c] = np.asarray(flight[c], float) if c in flight else np.zeros(n)
    if lat and "CY" not in model and "CY" not in flight:
        raise AeroderivError(f"{flight.name}: the lateral simulation needs a CY model or channel")
    if lon and "CL" not in model and "CL" not in flight:
        raise AeroderivError(f"{flight.name}: the longitudinal simulation needs a CL model or channel")
    extra = sorted({c for terms in model.values() for t in terms for c in t.channels}
                   - set(ch) - {"pstar", "qstar", "rstar"})
    for c in extra:
        ch[c] = np.asarray(flight[c], float)
    names = tuple(sorted(ch))
    return names, np.stack([ch[c] for c in names], axis=1)


def _structure(model: Mapping):
    """Static description: ((coefficient, (terms...)), ...) and the offsets into theta."""
    items, offs, pos = [], [], 0
    for c in sorted(model):
        terms = tuple(model[c])
        items.append((c, terms))
        offs.append(pos)
        pos += len(terms)
    return tuple(items), tuple(offs), pos


def _reads_simulated_alpha(t, lon: bool) -> bool:
    return lon and isinstance(t, SeparationRegressor) and t.parameter_dict["tau1"] == 0


def state_separations(items, lon: bool) -> tuple:
    """The separation terms of ``items`` (:func:`_structure`) that read the simulated alpha:
    quasi-steady (tau1 = 0) ones, where alpha is integrated (``lon``)."""
    return tuple(t for _, terms in items for t in terms if _reads_simulated_alpha(t, lon))


def make_derivative(aircraft: Aircraft, items, offs, names, lon, lat):
    """The equations of motion of the module docstring as two pure functions of one instant:
    ``deriv(s, u, Vdot, theta)`` -> d(the 7 STATES)/dt (zero for a group not integrated) and
    ``coefficients(s, u, theta)`` -> {coefficient: value} of the model at that state. ``s``:
    the 7 STATES (entries of a group not integrated are ignored: read from ``u``); ``u``: the
    inputs named ``names`` (:func:`simulation_inputs`) at that instant; ``theta``: the flat
    vector of the model's estimates in the order of ``items`` (:func:`_structure`); ``shape``:
    None, or {alpha_star, a1, tau2} that replace the shape of every separation term that reads
    the simulated alpha (:func:`state_separations`; the output-error refit estimates them). The
    simulation and the output-error refit (:mod:`._refit`) integrate the same functions."""
    a = aircraft
    m, S, b, cbar, lref = a.mass, a.S, a.span, a.cbar, a.lateral_ref_length
    Ixx, Iyy, Izz, Ixz = a.Ixx, a.Iyy, a.Izz, a.Ixz
    rx, ry, rz = a.aero_ref_point
    ey, ez = a.engine_y, a.engine_z
    idx = {c: i for i, c in enumerate(names)}
    det = Ixx * Izz - Ixz * Ixz

    def coefs(theta, x, only=None):
        out = {}
        for (c, terms), o in zip(items, offs):
            if only is not None and c not in only:
                continue
            v = 0.0
            for k, t in enumerate(terms):
                v = v + theta[o + k] * evaluate_term(t, x, jnp)
            out[c] = v
        return out

    def local(s, u):
        meas = lambda c: u[idx[c]]  # noqa: E731
        alpha, q, th = (s[0], s[1], s[2]) if lon else (meas("alpha"), meas("q"), meas("theta"))
        beta, p, r, phi = (s[3], s[4], s[5], s[6]) if lat else (meas("beta"), meas("p"),
                                                                  meas("r"), meas("phi"))
        V = meas("V")
        x = {c: u[i] for c, i in idx.items()}
        x.update(alpha=alpha, beta=beta, q=q, p=p, r=r, phi=phi, theta=th,
                 pstar=p * b / (2 * V), qstar=q * cbar / (2 * V), rstar=r * b / (2 * V))
        return x

    # quasi-steady separation terms that read the simulated alpha: (theta index, term)
    seps = tuple((o + k, t) for (c, terms), o in zip(items, offs) for k, t in enumerate(terms)
                 if _reads_simulated_alpha(t, lon))
    lift_seps = tuple((j, t) for j, t in seps if t.coefficient == "CL")

    def separation_values(alpha, alphadot, shape):
        out = {}
        for _, t in seps:
            p = t.parameter_dict if shape is None else {**t.parameter_dict, **shape}
            X, sqrtX = kirchhoff_point(separation_argument(alpha, alphadot, p["tau2"]),
                                       p["alpha_star"], p["a1"])
            out[t.channels[0]] = separation_increment(t.coefficient, 1.0, X, sqrtX, alpha)
        return out

    def alpha_rate(x, CL, u):
        meas = lambda c: u[idx[c]]  # noqa: E731
        alpha, q, th, beta, p, r, phi = (x[c] for c in STATES)
        V, rho = meas("V"), meas("rho")
        T = meas("T_l") + meas("T_r")
        ca, sa, cb = jnp.cos(alpha), jnp.sin(alpha), jnp.cos(beta)
        return (q - jnp.tan(beta) * (p * ca + r * sa)
                + (-0.5 * rho * V * V * S * CL - T * sa) / (m * V * cb)
                + G0 * (ca * jnp.cos(th) * jnp.cos(phi) + sa * jnp.sin(th)) / (V * cb))

    def flow(s, u, theta, shape=None):
        """The channels at this instant, the separation regressors from the simulated alpha."""
        x = local(s, u)
        if not seps:
            return x
        alpha = x["alpha"]
        x0 = {**x, **separation_values(alpha, jnp.zeros_like(alpha), shape)}
        y0 = alpha_rate(x0, coefs(theta, x0, only=("CL",)).get("CL", u[idx["CL"]]), u)
        if lift_seps:
            V, rho = u[idx["V"]], u[idx["rho"]]
            gain = 0.5 * rho * V * S / (m * jnp.cos(x["beta"]))

            def lift(y):  # the part of CL that reads alphadot
                v = separation_values(alpha, y, shape)
                return sum(theta[j] * v[t.channels[0]] for j, t in lift_seps)

            y0 = downstroke_rate(y0, gain, lift)
        return {**x, **separation_values(alpha, y0, shape)}

    def coefficients(s, u, theta, shape=None):
        return coefs(theta, flow(s, u, theta, shape))

    def deriv(s, u, Vdot, theta, shape=None):
        # s: the 7 states; u: measured inputs at this instant
        meas = lambda c: u[idx[c]]  # noqa: E731
        x = flow(s, u, theta, shape)
        alpha, q, th, beta, p, r, phi = (x[c] for c in STATES)
        V, rho = meas("V"), meas("rho")
        C = coefs(theta, x)
        CY = C.get("CY", meas("CY"))
        CL = C.get("CL", meas("CL"))
        CX, CZ = meas("CX"), meas("CZ")
        qS = 0.5 * rho * V * V * S
        Fx, Fy, Fz = qS * CX, qS * CY, qS * CZ
        Tl, Tr = meas("T_l"), meas("T_r")
        T = Tl + Tr
        ca, sa, cb = jnp.cos(alpha), jnp.sin(alpha), jnp.cos(beta)
        sphi, cphi, cth = jnp.sin(phi), jnp.cos(phi), jnp.cos(th)
        zero = jnp.zeros_like(alpha)
        d = [zero] * 7
        if lon:
            Cm = C["Cm"]
            M = qS * cbar * Cm + (rz * Fx - rx * Fz) + ez * T
            d[0] = alpha_rate(x, CL, u)
            d[1] = (M - (Ixx - Izz) * p * r - Ixz * (p * p - r * r)) / Iyy
            d[2] = q * cphi - r * sphi
        if lat:
            L = qS * lref * C["Cl"] + (ry * Fz - rz * Fy)
            N = qS * lref * C["Cn"] + (rx * Fy - ry * Fx) + ey * (Tl - Tr)
            uu, ww = V * ca * cb, V * sa * cb
            vdot = Fy / m + G0 * cth * sphi + p * ww - r * uu
            d[3] = (vdot - Vdot * jnp.sin(beta)) / (V * cb)
            rhs1 = L + Ixz * p * q - (Izz - Iyy) * q * r
            rhs2 = N - Ixz * q * r - (Iyy - Ixx) * p * q
            d[4] = (Izz * rhs1 + Ixz * rhs2) / det
            d[5] = (Ixz * rhs1 + Ixx * rhs2) / det
            d[6] = p + (q * sphi + r * cphi) * jnp.tan(th)
        return jnp.stack(d)

    return deriv, coefficients


def _make_run(aircraft: Aircraft, items, offs, names, lon, lat, substeps):
    deriv, _ = make_derivative(aircraft, items, offs, names, lon, lat)
    idx = {c: i for i, c in enumerate(names)}

    state_cols = jnp.asarray([idx[c] for c in STATES])

    def run(theta, U, dts, reset):
        def interval(s, inp):
            u0, u1, dt, rs, meas1 = inp
            Vdot = (u1[idx["V"]] - u0[idx["V"]]) / dt
            h = dt / substeps

            def sub(s, j):
                def f(frac, ss):
                    a_ = (j + frac) / substeps
                    return deriv(ss, u0 + a_ * (u1 - u0), Vdot, theta)

                return rk4_step(f, s, h), None

            s_new, _ = jax.lax.scan(sub, s, jnp.arange(substeps, dtype=U.dtype))
            s_new = jnp.where(rs, meas1, s_new)
            return s_new, s_new

        meas = U[:, state_cols]
        inputs = (U[:-1], U[1:], dts, reset[1:], meas[1:])
        _, xs = jax.lax.scan(interval, meas[0], inputs)
        out = jnp.concatenate([meas[:1], xs], axis=0)
        keep = jnp.asarray([(lon if c in _LONG else lat) for c in STATES])
        return jnp.where(keep[None, :], out, meas)

    return run


#: the compiled simulations, per aircraft, model structure, inputs, substeps and sensitivity
_COMPILED = CompileCache(maxsize=32)


def _compiled(aircraft, model, names, substeps, sens: bool, args):
    items, offs, P = _structure(model)
    lon, lat = simulated_groups(model)

    def build():
        run = _make_run(aircraft, items, offs, names, lon, lat, substeps)
        if sens:  # states and their sensitivities in one compiled function
            def both(th, *a):
                return jax.jacfwd(lambda x: (run(x, *a), run(x, *a)), has_aux=True)(th)

            return jax.jit(both)
        return jax.jit(run)

    fn, _ = _COMPILED.get((aircraft, items, names, substeps, sens, signature(args)), build)
    return fn, items, P


def _flatten(items, theta: Mapping) -> np.ndarray:
    out = []
    for c, terms in items:
        v = np.asarray(theta[c], float).reshape(-1)
        if v.shape[0] != len(terms):
            raise AeroderivError(f"simulation: {c} has {len(terms)} terms, {v.shape[0]} estimates")
        out.append(v)
    return np.concatenate(out)


def _prepare(flight, model, aircraft, theta, substeps):
    if not isinstance(aircraft, Aircraft):
        raise AeroderivError(f"simulation: aircraft must be an Aircraft, got {type(aircraft).__name__}")
    if not (isinstance(substeps, int) and substeps >= 1):
        raise AeroderivError(f"simulation: substeps must be a positive integer, got {substeps!r}")
    model = {c: tuple(ts) for c, ts in model.items() if c in ("CY", "Cl", "Cn", "CL", "Cm")}
    names, U = _inputs(flight, model, aircraft)
    t = np.asarray(flight.t, float)
    dts = np.diff(t)
    reset = np.zeros(len(t), bool)
    reset[list(flight.segments)] = True
    dts = np.where(reset[1:], 1.0, dts)  # intervals across a segment join are not integrated
    if not np.all(dts > 0):
        raise AeroderivError(f"{flight.name}: time must increase within each segment")
    return model, names, U, dts, reset


def simulate_model(flight, model: Mapping[str, Sequence[Term]],
                   theta: Mapping[str, Float[Array, " terms"]], aircraft: Aircraft, *,
                   substeps: int = 1, sensitivity: bool = False, check_finite: bool = True
                   ) -> dict:
    """Integrate the equations of motion (module docstring) with the model's coefficients.

    ``model``: {coefficient: [Term]} (coefficients other than CY, Cl, Cn, CL, Cm are ignored);
    ``theta``: {coefficient: estimates in the order of the terms}. Returns {state: (n,) array}
    for the seven STATES (measured ones where a group is not integrated) and "simulated": the
    names of the integrated states; with ``sensitivity`` also "sensitivity": d state / d theta
    (samples, 7, n_params, forward-mode autodiff through the RK4 scan) and "parameters": the
    (coefficient, term index) of each column. A simulation that diverges raises
    :class:`AeroderivError` unless ``check_finite`` is False (then its states hold inf/NaN from
    where it diverged).
    """
    model, names, U, dts, reset = _prepare(flight, model, aircraft, theta, substeps)
    args = (jnp.asarray(U), jnp.asarray(dts), jnp.asarray(reset))
    fn, items, _ = _compiled(aircraft, model, names, substeps, sensitivity, args)
    th = _flatten(items, theta)
    out_ = fn(jnp.asarray(th), *args)
    X = np.asarray(out_[1] if sensitivity else out_)
    lon, lat = simulated_groups(model)
    out = {c: X[:, i] for i, c in enumerate(STATES)}
    out["simulated"] = tuple(c for c in STATES if (lon if c in _LONG else lat))
    if check_finite and not np.all(np.isfinite(X)):
        raise AeroderivError(f"{flight.name}: the simulation of the model diverged (non-finite states)")
    if sensitivity:
        out["sensitivity"] = np.asarray(out_[0])
        out["parameters"] = [(c, k) for c, terms in items for k in range(len(terms))]
    return out


def state_sensitivity(flight, model: Mapping[str, Sequence[Term]],
                      theta: Mapping[str, Float[Array, " terms"]], aircraft: Aircraft, *,
                      substeps: int = 1
                      ) -> tuple[Float[np.ndarray, "samples 7 params"], list[tuple[str, int]]]:
    """d state / d theta along the simulation (forward-mode autodiff through the RK4 scan).

    Returns (samples, 7, n_params) and the (coefficient, term index) of each parameter column.
    """
    out = simulate_model(flight, model, theta, aircraft, substeps=substeps, sensitivity=True)
    return out["sensitivity"], out["parameters"]
