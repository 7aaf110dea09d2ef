"""Stall by output error: Kirchhoff's flow-separation model (FVSysID's test case 27).

Quasi-steady stall approaches of ATTAS (``fAttas_qst*``), the coefficients CD, CL, Cm from the
project's coefficient chain (:func:`~aeroderiv_jax.flight.coefficients_from_raw`; the records
are stored bias-corrected with the flow at the CG). With the separation point X (0 separated,
1 attached), cbar the mean chord, A = 7.22 the aspect ratio:

    X = X0(alpha - tau2n alphadot),  X0(a) = 1/2 [1 - tanh(a1 (a - alpha_star))]
    tau2n = tau2 cbar/V when alphadot < 0, 0 when alphadot >= 0   (hysteresis on the down-stroke)
    CL_att = CL_0 + (CL_alpha + CL_Ma Mach) alpha + CL_de de,   CL_de = -Cm_de cbar/15
    CL = CL_att + CL_alpha alpha [((1 + sqrt X)/2)^2 - 1]
    CD = CD_0 + CL_att^2 / (e pi A) + CD_X (1 - X)
    Cm = Cm_0 + Cm_alpha alpha + Cm_q q cbar/V + Cm_de de + Cm_X (1 - X)

``alpha_star`` is in rad, ``tau2`` (and ``tau1``) in units of cbar/V, as FVSysID's. The model
has no states (:func:`stall_kirchhoff`: the OEM evaluates it sample by sample, no integration).
:func:`stall_kirchhoff_lag` adds the lag of the separation point as a state,

    tau1n Xdot + X = X0(alpha - tau2n alphadot),   tau1n = tau1 cbar/V,

with the same tau2n (so that tau1 -> 0 gives the static model back and the two are nested for
the likelihood-ratio test, :func:`likelihood_ratio`); X(0) = 1 (attached flow at the start).

sqrt(X) is computed as exp(log_sigmoid(-2 s)/2), s = a1 (alpha - tau2n alphadot - alpha_star)
(X = 1/2 (1 - tanh s) = sigmoid(-2 s)): finite with finite derivatives where X underflows.

Inputs alpha (rad), alphadot (rad/s: the 8-point derivative of the Spencer-smoothed alpha,
:func:`~aeroderiv_jax.flight.differentiate`), q (rad/s), V (m/s), de (rad), Mach: record
channel 31 when the data have it; otherwise V / a with the speed of sound a of the ISA
troposphere at the density rho = 2 qbar / V^2 (on fAttas_qst01 that Mach is 2.5-3% below
the recorded one - a 2-5 K warmer day than standard; see :func:`stall_data`).

:func:`separation_model` is the same separation on top of any attached-flow model linear in
its parameters, with times in seconds and free amplitudes per coefficient: the form the
discovery workflow estimates (:mod:`aeroderiv_jax.discover._separation`).
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np

from .._errors import AeroderivError
from ..aircraft import ATTAS, Aircraft
from ._model import OemData, OemModel, check_finite_channels, oem_data, selected_segments

__all__ = ["stall_kirchhoff", "stall_kirchhoff_lag", "stall_data", "stall_data_from_record",
           "likelihood_ratio", "separation_model", "STALL_INPUTS", "STALL_OUTPUTS",
           "ASPECT_RATIO", "SEPARATION_START"]

ASPECT_RATIO = 7.22
STALL_INPUTS = ("alpha", "alphadot", "q", "V", "de", "mach")
STALL_OUTPUTS = ("CD", "CL", "Cm")
_NAMES = ("CD_0", "e", "CL_0", "CL_alpha", "CL_Ma", "Cm_0", "Cm_alpha", "Cm_q", "Cm_de", "a1",
          "alpha_star", "tau2", "CD_X", "Cm_X")
_START = (0.05, 1.0, 0.25, 5.0, 0.0, 0.22, -1.2, -11.0, -1.8, 35.0, 0.29, 21.0, 0.05, -0.1)
TAU1_START = 10.0
# ISA troposphere
_R_AIR, _GAMMA, _T0, _RHO0, _LAPSE = 287.053, 1.4, 288.15, 1.225, 0.0065
_EXP = 9.80665 / (_LAPSE * _R_AIR) - 1.0  # rho/rho0 = (T/T0)^_EXP


def _arg(u, th, cbar):
    alpha, alphadot, V = u[0], u[1], u[3]
    tau2n = jnp.where(alphadot < 0, th["tau2"] * cbar / V, 0.0)
    return alpha - tau2n * alphadot


def _x0(a, th):
    """X0(a) and log X0(a), X0 = 1/2 (1 - tanh(a1 (a - alpha_star))) = sigmoid(-2 s)."""
    s = th["a1"] * (a - th["alpha_star"])
    return jax.nn.sigmoid(-2.0 * s), jax.nn.log_sigmoid(-2.0 * s)


def _coefficients(X, sqrtX, u, th, cbar):
    alpha, q, V, de, mach = u[0], u[2], u[3], u[4], u[5]
    CL_de = -th["Cm_de"] * cbar / 15.0
    CL_att = th["CL_0"] + (th["CL_alpha"] + th["CL_Ma"] * mach) * alpha + CL_de * de
    CL = CL_att + th["CL_alpha"] * alpha * (((1.0 + sqrtX) / 2.0) ** 2 - 1.0)
    CD = th["CD_0"] + CL_att**2 / (th["e"] * math.pi * ASPECT_RATIO) + th["CD_X"] * (1.0 - X)
    Cm = (th["Cm_0"] + th["Cm_alpha"] * alpha + th["Cm_q"] * q * cbar / V + th["Cm_de"] * de
          + th["Cm_X"] * (1.0 - X))
    return jnp.stack([CD, CL, Cm])


def _static_functions(cbar: float):
    def state(x, u, th):
        return jnp.zeros(0, dtype=u.dtype)

    def output(x, u, th):
        X, logX = _x0(_arg(u, th, cbar), th)
        return _coefficients(X, jnp.exp(0.5 * logX), u, th, cbar)

    return state, output


def _lag_functions(cbar: float):
    def state(x, u, th):
        X0, _ = _x0(_arg(u, th, cbar), th)
        return jnp.stack([(X0 - x[0]) * u[3] / (th["tau1"] * cbar)])

    def output(x, u, th):
        X = x[0]
        return _coefficients(X, jnp.sqrt(jnp.maximum(X, 0.0)), u, th, cbar)

    return state, output


_FUNCS: dict = {}


def _functions(kind: str, cbar: float):
    key = (kind, float(cbar))
    if key not in _FUNCS:  # one pair of functions per geometry: compiled once
        _FUNCS[key] = (_static_functions if kind == "static" else _lag_functions)(float(cbar))
    return _FUNCS[key]


def _cbar(aircraft) -> float:
    if not isinstance(aircraft, Aircraft):
        raise AeroderivError(f"stall model: expected an Aircraft, got {type(aircraft).__name__}")
    return float(aircraft.cbar)


def stall_kirchhoff(aircraft: Aircraft = ATTAS) -> OemModel:
    """Kirchhoff's quasi-steady stall model (module docstring; FVSysID TC27): no states,
    outputs CD, CL, Cm, inputs :data:`STALL_INPUTS`, 14 parameters from FVSysID's start values
    (alpha_star 0.29 rad, tau2 21 cbar/V). Data: :func:`stall_data`."""
    state, output = _functions("static", _cbar(aircraft))
    return OemModel("stall_kirchhoff", states=(), inputs=STALL_INPUTS, outputs=STALL_OUTPUTS,
                    start=dict(zip(_NAMES, _START)), state=state, output=output,
                    doc=stall_kirchhoff.__doc__)


def stall_kirchhoff_lag(aircraft: Aircraft = ATTAS, start: dict | None = None) -> OemModel:
    """The stall model with the lag of the separation point, tau1 cbar/V Xdot + X = X0(...)
    (module docstring): one state X, X(0) = 1, 15 parameters (``tau1``, in cbar/V, starts at
    10; ``start``: other start values, e.g. the static fit's estimates). Data:
    :func:`stall_data` with ``states=1``."""
    state, output = _functions("lag", _cbar(aircraft))
    s = dict(zip(_NAMES, _START))
    s["tau1"] = TAU1_START
    if start:
        s.update({k: float(v) for k, v in start.items() if k in s})
    return OemModel("stall_kirchhoff_lag", states=("X",), inputs=STALL_INPUTS,
                    outputs=STALL_OUTPUTS, start=s, state=state, output=output,
                    doc=stall_kirchhoff_lag.__doc__)


SEPARATION_START = {"alpha_star": 0.28, "a1": 30.0, "tau2": 0.5}
SEPARATION_TAU1_START = 0.2


def _separation_functions(outputs: tuple, names: tuple, lag: bool):
    """state, output of :func:`separation_model` for a layout (compiled once per layout)."""
    key = ("separation", outputs, names, lag)
    if key in _FUNCS:
        return _FUNCS[key]
    index = [[2 + sum(len(n) for n in names[:i]) + j for j in range(len(names[i]))]
             for i in range(len(outputs))]

    def arg(u, th):
        alpha, alphadot = u[0], u[1]
        return alpha - jnp.where(alphadot < 0, th["tau2"] * alphadot, 0.0)

    def coefficients(X, sqrtX, u, th):
        alpha, out = u[0], []
        for c, ns, ix in zip(outputs, names, index):
            y = 0.0
            for n, i in zip(ns, ix):
                y = y + th[n] * u[i]
            amp = th[f"{c}_separation"]
            y = y + (amp * alpha * (((1.0 + sqrtX) / 2.0) ** 2 - 1.0) if c == "CL"
                     else amp * (1.0 - X))
            out.append(y)
        return jnp.stack(out)

    if lag:
        def state(x, u, th):
            X0, _ = _x0(arg(u, th), th)
            return jnp.stack([(X0 - x[0]) / th["tau1"]])

        def output(x, u, th):
            return coefficients(x[0], jnp.sqrt(jnp.maximum(x[0], 0.0)), u, th)
    else:
        def state(x, u, th):
            return jnp.zeros(0, dtype=u.dtype)

        def output(x, u, th):
            X, logX = _x0(arg(u, th), th)
            return coefficients(X, jnp.exp(0.5 * logX), u, th)

    _FUNCS[key] = (state, output)
    return _FUNCS[key]


def separation_model(regressors, *, lag: bool = False, start: dict | None = None,
                     fixed=()) -> OemModel:
    """Kirchhoff flow separation on top of an attached-flow model linear in its parameters,
    with the times in SECONDS (the discovery workflow's form; :func:`stall_kirchhoff` is
    FVSysID's fixed TC27 model with times in cbar/V):

        X = X0(alpha - tau2 alphadot) on the down-stroke (alphadot < 0), X0(alpha) otherwise,
        X0(a) = 1/2 [1 - tanh(a1 (a - alpha_star))]     (``lag``: tau1 Xdot + X = X0(...))
        CL = sum_j CL_j phi_j + CL_separation alpha [((1 + sqrt X)/2)^2 - 1]
        Cm = sum_j Cm_j phi_j + Cm_separation (1 - X),   CD likewise

    ``regressors``: {output: (parameter names, ...)} in output order, e.g. ``{"CL": ("CL_0",
    "CL_alpha"), "Cm": ("Cm_0", "Cm_alpha", "Cm_q", "Cm_de")}``; each parameter multiplies
    the input of the same name (its regressor phi_j, e.g. 1 or alpha). Inputs: alpha,
    alphadot, then the regressors in that order; outputs: the keys of ``regressors`` (CL,
    Cm, CD). Parameters: the regressors' names, ``<output>_separation`` per output, alpha_star
    (rad), a1 (1/rad), tau2 (s), and with ``lag`` tau1 (s; one state X, x0 from the data).
    ``start``: start values (the others: 0 for the regressors and amplitudes,
    :data:`SEPARATION_START`); ``fixed``: names held at their start values."""
    outputs = tuple(regressors)
    bad = [c for c in outputs if c not in ("CL", "Cm", "CD")]
    if bad or not outputs:
        raise AeroderivError(f"separation_model: outputs must be among CL, Cm, CD, got {outputs}")
    names = tuple(tuple(str(n) for n in regressors[c]) for c in outputs)
    flat = [n for ns in names for n in ns]
    if len(set(flat)) != len(flat):
        raise AeroderivError(f"separation_model: parameter names repeat in {names}")
    st = {n: 0.0 for n in flat}
    st.update({f"{c}_separation": 0.0 for c in outputs})
    st.update(SEPARATION_START)
    if lag:
        st["tau1"] = SEPARATION_TAU1_START
    for k, v in (start or {}).items():
        if k not in st:
            raise AeroderivError(f"separation_model: start names unknown parameter {k!r}")
        st[k] = float(v)
    state, output = _separation_functions(outputs, names, bool(lag))
    return OemModel("separation" + ("_lag" if lag else ""), states=("X",) if lag else (),
                    inputs=("alpha", "alphadot", *flat), outputs=outputs, start=st,
                    state=state, output=output, fixed=frozenset(fixed),
                    doc=separation_model.__doc__)


def isa_mach(V, rho) -> np.ndarray:
    """V / a with a = sqrt(gamma R T), T the ISA-troposphere temperature at density rho."""
    T = _T0 * (np.asarray(rho, float) / _RHO0) ** (1.0 / _EXP)
    return np.asarray(V, float) / np.sqrt(_GAMMA * _R_AIR * T)


def stall_data(flight, *, mach=None, states: int = 0, segments=None) -> OemData:
    """:func:`stall_kirchhoff`'s data from a FlightData with the chain's channels (t, alpha, V,
    q, de, CD, CL, Cm and qbar or rho; ``aeroderiv data attas``'s CSV): outputs CD, CL, Cm;
    inputs alpha, alphadot (8-point derivative of alpha, per segment: the chain's alpha is
    Spencer-smoothed already), q, V, de, Mach (``mach`` if given, else a channel ``mach``, else
    :func:`isa_mach` from V and rho = 2 qbar / V^2). One segment per manoeuvre (``segments``:
    their indices, default all); ``states=1``: x0 = (1,) for :func:`stall_kirchhoff_lag`."""
    from ..flight import differentiate

    name = getattr(flight, "name", "flight")
    need = ["alpha", "V", "q", "de", *STALL_OUTPUTS]
    missing = [c for c in need if c not in flight]
    if mach is None and "mach" not in flight and "qbar" not in flight and "rho" not in flight:
        missing.append("mach (or qbar or rho, for the ISA speed of sound)")
    if missing:
        raise AeroderivError(f"{name}: stall_kirchhoff needs channel(s) {', '.join(missing)}")
    ch = {c: np.asarray(flight[c], float) for c in need}
    if mach is not None:
        ch["mach"] = np.asarray(mach, float)
        if ch["mach"].shape != ch["V"].shape:
            raise AeroderivError(f"{name}: mach has {ch['mach'].shape} samples, the flight "
                                 f"{ch['V'].shape}")
    elif "mach" in flight:
        ch["mach"] = np.asarray(flight["mach"], float)
    else:
        rho = (np.asarray(flight["rho"], float) if "rho" in flight
               else 2.0 * np.asarray(flight["qbar"], float) / ch["V"] ** 2)
        ch["mach"] = isa_mach(ch["V"], rho)
    check_finite_channels(ch, name)
    if np.any(ch["V"] <= 0):
        raise AeroderivError(f"{name}: channel 'V' not positive at sample "
                             f"{int(np.argmax(ch['V'] <= 0))}")
    ch["alphadot"] = differentiate(ch["alpha"], flight.t, flight.segments)
    zs, us, x0s, ts = [], [], [], []
    for _, s in selected_segments(flight, segments, name):
        zs.append(np.column_stack([ch[c][s] for c in STALL_OUTPUTS]))
        us.append(np.column_stack([ch[c][s] for c in STALL_INPUTS]))
        x0s.append(np.ones(states))
        ts.append(flight.t[s])
    return oem_data(zs, us, flight.dt, x0s, ts)


def stall_data_from_record(paths, aircraft: Aircraft = ATTAS, *, states: int = 0) -> OemData:
    """:func:`stall_data` straight from ``fAttas_qst*`` records: the project's coefficient chain
    (``read_attas(kind="corrected")``, :func:`~aeroderiv_jax.flight.coefficients_from_raw`),
    Mach from channel 31. Several records are several segments."""
    from ..flight import coefficients_from_raw, read_attas

    paths = [paths] if isinstance(paths, (str, bytes)) or hasattr(paths, "__fspath__") else paths
    parts = []
    for p in paths:
        raw = read_attas([p], kind="corrected")
        fd = coefficients_from_raw(raw, aircraft)
        parts.append(stall_data(fd, mach=raw["mach"], states=states))
    if len({round(d.dt, 9) for d in parts}) > 1:
        raise AeroderivError(f"records have different sample times {[d.dt for d in parts]}")
    return oem_data([z for d in parts for z in d.z], [u for d in parts for u in d.u],
                    parts[0].dt, [x for d in parts for x in d.x0], [t for d in parts for t in d.t])


def likelihood_ratio(restricted, full) -> dict:
    """The likelihood-ratio test of two nested output-error fits on the same data.

    With the unknown (diagonal) noise covariance concentrated out, -2 ln L = N ln det R + const,
    so LR = N (ln det R_restricted - ln det R_full), chi-square distributed with as many degrees
    of freedom as the full model has more free parameters (Wilks). N: the samples.
    Returns dict(statistic, dof, p_value, samples).
    """
    from scipy.stats import chi2

    n = sum(r.shape[0] for r in restricted.residuals)
    n_full = sum(r.shape[0] for r in full.residuals)
    if n != n_full:
        raise AeroderivError(f"likelihood_ratio: fits on different data ({n} and {n_full} samples)")
    dof = len(full.names) - len(restricted.names)
    if dof <= 0:
        raise AeroderivError(f"likelihood_ratio: the full model ({full.model}) must have more "
                             f"free parameters than the restricted one ({restricted.model})")
    stat = float(n * (np.log(restricted.det_R) - np.log(full.det_R)))
    return {"statistic": stat, "dof": dof, "p_value": float(chi2.sf(stat, dof)), "samples": n}
