"""The output-error refit: every parameter of the model with the named effects re-estimated
against the measured states.

The equation-error fit (:func:`._workflow.fit_model`) matches the coefficients computed from the
measured (differentiated) signals; the output-error method (:func:`aeroderiv_jax.oem.oem`)
integrates the equations of motion with the measured controls and matches the measured
states, so no measured signal is differentiated. The refit model is an
:class:`~aeroderiv_jax.oem.OemModel` built here from the workflow's own equations of motion
(:func:`._simulate.make_derivative`, the ones :func:`._simulate.simulate_model` integrates):

* states: the integrated groups (beta, p, r, phi where Cl and Cn have a model; alpha, q, theta
  where Cm has one); the other states, V (no drag model), rho, thrust and every coefficient
  without a model are measured inputs, V' its forward difference;
* outputs: the integrated states and the modelled force coefficients (CY, CL: the measured
  lateral and normal accelerations in coefficient form);
* parameters: every term of CY, Cl, Cn, CL, Cm (baseline and named), by name
  (``Cl_beta_alpha``), started at the equation-error estimates, and each segment's initial
  state (estimated, started at its first measured sample). A flow separation that reads the
  simulated alpha (quasi-steady, alpha integrated: :mod:`._simulate`) adds its shape,
  ``separation_alpha_star``, ``separation_a1``, ``separation_tau2`` (rad, 1/rad, s; one set
  shared by CL, Cm, as the workflow names it), started at the values it was named with; its
  amplitudes are terms like the others. A lagged separation (tau1 > 0) keeps its shape and
  reads its measured channel.

The fit is Gauss-Newton on det R (``oem``'s defaults, at most ``max_iter`` iterations), with
Cramer-Rao bounds white and coloured (Morelli and Klein's correction). Its gaps are computed
as the equation-error model's are: the coefficient gap as the RMS of the measured coefficient
minus the model evaluated on the measured channels with the output-error estimates, the state
gap as the RMS of the measured state minus :func:`._simulate.simulate_model` with those
estimates (each segment from its measured first sample). The band of each simulated state is
the parameter uncertainty (the sensitivities times the output-error covariance, the
correlation of the information matrix scaled to the coloured bounds) and the sensor noise;
:func:`._windows.excess_windows` marks where the simulation leaves it.

A fit that fails (diverges, stalls, a poor fit by :mod:`aeroderiv_jax.oem._quality`'s rule, an
error) is reported with the reason; the workflow goes on with the equation-error results.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import jax.numpy as jnp
import numpy as np

from .._errors import AeroderivError
from ._simulate import (STATES, _LAT, _LONG, _structure, make_derivative, simulate_model,
                        simulated_groups, simulation_inputs, state_separations)
from ._terms import (SeparationRegressor, design_matrix, separation_regressor, term_name,
                     with_separation_channels)
from ._windows import diff_noise_std

__all__ = ["refit_model", "oem_refit", "OEM_MAX_ITER", "OEM_METHOD"]

#: Gauss-Newton iterations of the refit at most
OEM_MAX_ITER = 30

#: how the refit estimates (recorded in report.json)
OEM_METHOD = ("output error (aeroderiv_jax.oem.oem): the equations of motion integrated with the "
              "measured controls (RK4, inputs linear across a step), Gauss-Newton on det R with "
              "exact sensitivities, initial states estimated per segment; Cramer-Rao bounds white "
              "and coloured (Morelli and Klein's correction)")

_FORCE = {"lat": "CY", "lon": "CL"}

#: the separation's shape parameters the refit estimates, their names' prefix and the
#: "coefficient" their rows carry
SHAPE_PARAMETERS = ("alpha_star", "a1", "tau2")
SHAPE_PREFIX = "separation_"
SHAPE_COEFFICIENT = "separation"


#: the shape is estimated only where at least this many samples lie beyond alpha_star
SHAPE_MIN_SAMPLES = 10


def shape_identifiable(flight, shape: Mapping) -> tuple[bool, str]:
    """(estimable, why not): a separation's shape is estimated by the refit only where the flight
    goes through the stall, i.e. at least :data:`SHAPE_MIN_SAMPLES` samples with alpha beyond
    alpha_star (X below 1/2); below it the data cannot place alpha_star, a1 and tau2."""
    n = int(np.count_nonzero(np.asarray(flight["alpha"], float) > shape["alpha_star"]))
    if n >= SHAPE_MIN_SAMPLES:
        return True, ""
    return False, (f"the flight has {n} samples beyond alpha* = "
                   f"{math.degrees(shape['alpha_star']):.2f} deg (fewer than {SHAPE_MIN_SAMPLES})")


def _with_shape(model: Mapping, shape: Mapping) -> dict:
    """``model`` with the shape of the separation terms of its simulated coefficients (CL, Cm)
    that read the simulated alpha replaced (tau1 = 0; a lagged one keeps its own). A coefficient
    outside the refit (CD) keeps its equation-error terms, shape included."""
    out = {}
    for c, terms in model.items():
        out[c] = [separation_regressor(t.coefficient, {**t.parameter_dict, **shape})
                  if c in ("CL", "Cm") and isinstance(t, SeparationRegressor)
                  and t.parameter_dict["tau1"] == 0 else t for t in terms]
    return out


def _shape_sensitivity(flight, model, theta, shape, aircraft):
    """d state / d (alpha_star, a1, tau2) of the simulation with the refitted model, by central
    differences ((samples, 7, 3)); the simulation's own sensitivities cover the terms only."""
    cols = []
    for k in SHAPE_PARAMETERS:
        h = 1e-6 * max(abs(shape[k]), 1.0)
        pm = []
        for sgn in (1.0, -1.0):
            m = _sim_model(_with_shape(model, {**shape, k: shape[k] + sgn * h}))
            sim = simulate_model(flight, m, {c: theta[c] for c in m}, aircraft, check_finite=False)
            pm.append(np.stack([sim[c] for c in STATES], axis=1))
        cols.append((pm[0] - pm[1]) / (2 * h))
    return np.stack(cols, axis=2)


def _sim_model(model: Mapping) -> dict:
    return {c: tuple(model[c]) for c in sorted(model) if c in ("CY", "Cl", "Cn", "CL", "Cm")}


def refit_model(flight, model: Mapping, theta: Mapping, aircraft, *, x0: str = "estimate",
                estimate_shape: bool = True):
    """(OemModel, OemData, names): the output-error model of ``model`` (module docstring) on
    ``flight``, started at ``theta`` ({coefficient: estimates in term order}); ``names``: the
    (coefficient, term index, parameter name) of every aerodynamic parameter, and ("separation",
    shape key, parameter name) of a separation's shape where it is estimated
    (``estimate_shape`` and :func:`shape_identifiable`; module docstring)."""
    from ..oem import OemModel, oem_data

    sim = _sim_model(model)
    lon, lat = simulated_groups(sim)
    if not (lon or lat):
        raise AeroderivError("output-error refit: the model has no moment coefficient (Cm, or Cl "
                             "and Cn) to integrate")
    items, offs, _ = _structure(sim)
    names, U = simulation_inputs(flight, sim, aircraft)
    deriv, coefficients = make_derivative(aircraft, items, offs, names, lon, lat)
    idx = {c: i for i, c in enumerate(names)}
    integ = [i for i, c in enumerate(STATES) if (c in _LONG and lon) or (c in _LAT and lat)]
    states = tuple(STATES[i] for i in integ)
    forces = tuple(c for c, ok in (("CY", lat), ("CL", lon)) if ok and c in sim)
    pnames, start = [], {}
    for (c, terms), o in zip(items, offs):
        th = np.asarray(theta[c], float).reshape(-1)
        for k, t in enumerate(terms):
            n = term_name(c, t)
            pnames.append((c, k, n))
            start[n] = float(th[k])
    order = tuple(n for _, _, n in pnames)
    shapes = _shapes(items, lon)
    shape_keys = ()
    if estimate_shape and shapes and _shape_held_reason(flight, shapes) is None:
        # one separation (CL, Cm with the same shape) that the flight goes through
        shared = dict(next(iter(shapes)))
        shape_keys = SHAPE_PARAMETERS
        for k in shape_keys:
            n = SHAPE_PREFIX + k
            pnames.append((SHAPE_COEFFICIENT, k, n))
            start[n] = float(shared[k])
    integ_a = jnp.asarray(integ)
    nU = U.shape[1]

    def shape(th):
        return {k: th[SHAPE_PREFIX + k] for k in shape_keys} if shape_keys else None

    def full(x, u):
        s = jnp.stack([u[idx[c]] for c in STATES])
        return s.at[integ_a].set(x)

    def vec(th):
        return jnp.stack([th[n] for n in order])

    def state(x, u, th):
        return deriv(full(x, u), u[:nU], u[nU], vec(th), shape(th))[integ_a]

    def output(x, u, th):
        if not forces:
            return x
        C = coefficients(full(x, u), u[:nU], vec(th), shape(th))
        return jnp.concatenate([x, jnp.stack([C[c] for c in forces])])

    zs, us, x0s, ts = [], [], [], []
    for s in flight.segment_slices():
        if s.stop - s.start < 4:
            raise AeroderivError(f"{flight.name}: output-error refit: a segment has fewer than 4 "
                                 "samples")
        t = np.asarray(flight.t[s], float)
        V = np.asarray(flight["V"][s], float)
        vd = np.diff(V) / np.diff(t)
        vd = np.concatenate([vd, vd[-1:]])
        us.append(np.column_stack([U[s], vd]))
        z = np.column_stack([np.asarray(flight[c][s], float) for c in states + forces])
        zs.append(z)
        x0s.append(z[0, :len(states)].copy())
        ts.append(t)
    om = OemModel("discover_refit", states=states, inputs=tuple(names) + ("Vdot",),
                  outputs=states + forces, start=start, state=state, output=output, x0=x0,
                  doc=__doc__)
    return om, oem_data(zs, us, flight.dt, x0s, ts), pnames


def _band(flight, sim, cov_of, states):
    """sd of each simulated state: parameter uncertainty (sensitivity, covariance ``cov_of``
    over the simulation's parameter columns) and the sensor noise of the measured state."""
    J = sim["sensitivity"]
    out = {}
    for s in states:
        Ji = J[:, STATES.index(s), :]
        var_p = np.einsum("np,pq,nq->n", Ji, cov_of, Ji)
        sn = diff_noise_std(flight[s], flight.segments)
        floor = math.sqrt(np.finfo(float).eps) * max(float(np.std(flight[s])), 1e-12)
        out[s] = np.sqrt(np.maximum(var_p, 0.0) + sn**2 + floor**2)
    return out


def _shapes(items, lon: bool) -> set:
    """The distinct shapes of the separation terms that read the simulated alpha."""
    return {tuple(sorted(t.parameter_dict.items())) for t in state_separations(items, lon)}


def _model_shapes(model: Mapping) -> set:
    sim = _sim_model(model)
    return _shapes(_structure(sim)[0], simulated_groups(sim)[0])


def _shape_held_reason(flight, shapes: set) -> str | None:
    """None where the refit estimates the separation's shape (one shape, the flight through the
    stall), else why it is held."""
    if len(shapes) > 1:
        return "the separation terms have different shapes"
    ok, why = shape_identifiable(flight, dict(next(iter(shapes))))
    return None if ok else why


def _shape_trouble(flight, res, shape: Mapping) -> str | None:
    """Why a refitted shape cannot be used (None: it can): a1 or tau2 outside their range, or
    alpha_star outside the flown alpha, or the fit not a success."""
    a = np.asarray(flight["alpha"], float)
    if not res.success:
        return "comes from a fit that is not a success (" + res.verdict + ")"
    if not all(math.isfinite(v) for v in shape.values()):
        return "is not finite"
    if shape["a1"] <= 0 or shape["tau2"] < 0:
        return f"leaves its range (a1 {shape['a1']:.4g}, tau2 {shape['tau2']:.4g})"
    if not a.min() < shape["alpha_star"] < a.max():
        return (f"puts alpha* at {math.degrees(shape['alpha_star']):.4g} deg, outside the flown "
                f"{math.degrees(a.min()):.4g} to {math.degrees(a.max()):.4g} deg")
    return None


def _oem_attempt(flight, fit, aircraft, max_iter, estimate_shape: bool,
                 shape_std_errors: Mapping | None = None) -> dict:
    """One output-error fit of ``fit``'s model: its model, result, names, report rows, the
    estimates {coefficient: terms} and the refitted shape ({} where held); or {"error": why}."""
    from ..oem import oem

    try:
        om, data, pnames = refit_model(flight, fit.model, fit.theta, aircraft,
                                       estimate_shape=estimate_shape)
        res = oem(om, data, max_iter=max_iter, colored="morelli")
    except (AeroderivError, FloatingPointError, np.linalg.LinAlgError) as e:
        return {"error": f"the output-error fit could not run: {e}"}
    theta = {c: np.asarray(fit.theta[c], float).copy() for c in fit.model}
    rows, shape = [], {}
    for c, k, n in pnames:
        est = float(res.estimates[n])
        crb = float(res.crb.get(n, float("nan")))
        crbc = float((res.crb_colored or {}).get(n, float("nan")))
        if c == SHAPE_COEFFICIENT:  # held in the equation-error fit: the separation's own bound
            shape[k] = est
            v = (shape_std_errors or {}).get(k)
            ee, se = float(om.start[n]), float(v) if v is not None else float("nan")
        else:
            theta[c][k] = est
            ee, se = float(fit.theta[c][k]), float(fit.std_errors[c][k])
        bound = crbc if np.isfinite(crbc) else crb
        den = math.sqrt(se**2 + bound**2) if np.isfinite(se) else float("nan")
        rows.append({"name": n, "coefficient": c,
                     "equation_error": {"estimate": ee, "std_error": se},
                     "output_error": {"estimate": est, "crb": crb, "crb_colored": crbc},
                     "z": (est - ee) / den if den > 0 else float("nan")})
    return {"om": om, "res": res, "pnames": pnames, "rows": rows, "theta": theta,
            "shape": shape}


def oem_refit(flight, fit, aircraft, *, equation_gap: Mapping | None = None,
              windows=None, max_iter: int = OEM_MAX_ITER,
              shape_std_errors: Mapping | None = None) -> dict:
    """The output-error refit of ``fit`` (a :class:`._records.Fit` of the model with the named
    effects) against ``flight``'s measured states (module docstring). Returns a JSON-ready dict:
    status, success, verdict, iterations, det_R, parameters [{name, coefficient, equation_error
    {estimate, std_error}, output_error {estimate, crb, crb_colored}, z (their difference over
    the root sum of squares of the two bounds)}], gap {coefficient or state: RMS with the
    output-error estimates}, windows (``windows(t, residual, sd=...)`` of each simulated state,
    when given; the band includes the separation's shape), ``separation`` {alpha_star, a1,
    tau2} where a separation's shape was refitted (its rows have ``coefficient`` "separation";
    the equation-error fit holds the shape, so the standard error beside it is
    ``shape_std_errors``' {alpha_star, a1, tau2}, the bounds of the separation's own fit on the
    coefficients, where given, else NaN),
    ``separation_shape`` ("estimated", or "held at the equation-error values: " and why: the
    flight does not go through the stall (:func:`shape_identifiable`), or the estimate left its
    range or the flown alpha, or its fit failed; then the refit is run again with the shape
    held), and ``reason`` where it failed. Private keys ``_simulation`` (the states with the
    output-error estimates) and ``_theta`` ({coefficient: estimates}) hold arrays for the
    figures."""
    out = {"method": OEM_METHOD, "status": "failed", "success": False}
    shapes = _model_shapes(fit.model)
    why_held = _shape_held_reason(flight, shapes) if shapes else None
    for estimate_shape in ((True, False) if shapes and why_held is None else (False,)):
        attempt = _oem_attempt(flight, fit, aircraft, max_iter, estimate_shape,
                               shape_std_errors)
        if "error" in attempt:
            if estimate_shape:  # try again with the shape held
                why_held = f"the fit with it could not run ({attempt['error']})"
                continue
            out["reason"] = attempt["error"]
            return out
        om, res, pnames, rows, theta, shape = (attempt[k] for k in ("om", "res", "pnames", "rows",
                                                                   "theta", "shape"))
        bad = _shape_trouble(flight, res, shape) if shape else None
        if bad is None:
            break
        why_held = f"its estimate {bad}, so the refit was run again with the shape held"
    status = res.status.name.lower()
    out.update(status=status, success=bool(res.success), verdict=res.verdict,
               iterations=int(res.iterations), det_R=float(res.det_R),
               fit_quality=res.fit_quality, outputs=list(om.outputs))
    if shapes:
        out["separation_shape"] = ("estimated" if shape else
                                   "held at the equation-error values: " + why_held)
    finite = all(np.isfinite(res.estimates[n]) for _, _, n in pnames)
    if not res.success:
        out["reason"] = ("the output-error fit is not a success (" + res.verdict + "); its "
                         "estimates are shown but the equation-error ones stand")
    if not finite:
        out["reason"] = "the output-error fit diverged (non-finite estimates)"
        return out
    out["parameters"] = rows
    out["_theta"] = theta
    model = dict(fit.model)
    if shape:
        model = _with_shape(fit.model, shape)
        flight = with_separation_channels(flight, model)
        out["separation"] = dict(shape)
    gap = {}
    for c in model:
        A = design_matrix(model[c], flight.channels)
        gap[c] = float(np.sqrt(np.mean((np.asarray(flight[c]) - A @ theta[c]) ** 2)))
    sim_model = _sim_model(model)
    try:
        sim = simulate_model(flight, sim_model, {c: theta[c] for c in sim_model}, aircraft,
                             sensitivity=True, check_finite=False)
    except AeroderivError as e:
        out["reason"] = f"the simulation with the output-error estimates failed: {e}"
        out["gap"] = gap
        return out
    out["_simulation"] = sim
    ok = True
    for s in sim["simulated"]:
        x = sim[s]
        if np.all(np.isfinite(x)):
            gap[s] = float(np.sqrt(np.mean((np.asarray(flight[s]) - x) ** 2)))
        else:
            gap[s], ok = None, False
    out["gap"] = gap
    if ok and windows is not None:
        # covariance of the simulation's parameter columns: the information matrix's
        # correlation scaled to the coloured bounds (white where those are missing)
        names = list(res.names)
        F = np.asarray(res.information, float)
        try:
            C = np.linalg.inv(F)
        except np.linalg.LinAlgError:
            C = np.linalg.pinv(F)
        col = {n: names.index(n) for _, _, n in pnames if n in names}
        lookup = {(c, k): n for c, k, n in pnames}
        params = [tuple(ck) for ck in sim["parameters"]]
        if shape:  # the shape's columns beside the terms' (central differences)
            J = _shape_sensitivity(flight, model, theta, shape, aircraft)
            sim = {**sim, "sensitivity": np.concatenate([sim["sensitivity"], J], axis=2)}
            params += [(SHAPE_COEFFICIENT, k) for k in SHAPE_PARAMETERS]
        P = len(params)
        cov = np.zeros((P, P))
        for i, ck in enumerate(params):
            for j, ck2 in enumerate(params):
                a, b = lookup.get(ck), lookup.get(ck2)
                if a in col and b in col:
                    sa = math.sqrt(max(C[col[a], col[a]], 0.0))
                    sb = math.sqrt(max(C[col[b], col[b]], 0.0))
                    r = C[col[a], col[b]] / (sa * sb) if sa > 0 and sb > 0 else 0.0
                    ba = (res.crb_colored or {}).get(a, sa)
                    bb = (res.crb_colored or {}).get(b, sb)
                    cov[i, j] = r * ba * bb
        band = _band(flight, sim, cov, sim["simulated"])
        out["windows"], out["window_statistics"] = [], {}
        for s in sim["simulated"]:
            w = windows(flight[s] - sim[s], sd=band[s])
            out["windows"] += [{"channel": s, **ww} for ww in w["windows"]]
            out["window_statistics"][s] = {"max": w["max"], "threshold": w["threshold"]}
    return out
