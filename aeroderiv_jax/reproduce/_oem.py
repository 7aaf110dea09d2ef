"""Table 2's OEM column: the output-error method (``lateral_6dof``) on the aileron and rudder
manoeuvres, fitted to the measured states (:func:`measured_states_flight`, :func:`oem_column`).

The output-error method integrates the model with the measured inputs and fits the simulated
outputs to the measured ones; no measured signal is differentiated to form a regression. Its data
here (:func:`measured_states_flight`):

* outputs beta, p, r, phi, ay: beta carried from the noseboom to the CG with the measured
  (bias-corrected) rates, **not smoothed** (the coefficient chains smooth it, which colours its
  noise and would make the white-noise Cramer-Rao bound too small); p, r bias-corrected as
  measured; phi as measured; ay_acc, the accelerometer's lateral signal where it sits (bias
  removed), fitted with the model's own angular accelerations in its lever-arm term
  (``lateral_6dof(ay="sensor")``): carrying it to the CG, as the coefficient chains do, would need
  pdot and rdot differentiated from the rate gyros (on the twin that biased CY_p by about +1%);
* inputs da, dr, q, theta, thrust_l, thrust_r as measured, alpha and V at the CG (unsmoothed, as
  beta), qbar = rho V^2 / 2, ax, az at the CG from the chain (as ay).

Model: :func:`aeroderiv_jax.oem.lateral_6dof` (Table 2's keys), the initial state of each segment
**estimated** (x0="estimate"): fixing it at the first measured sample puts that sample's noise
into the whole simulated manoeuvre, which on the twin made the scatter of Cl_r 17 times its
bound; the output biases are held at 0 (the record's rate and accelerometer biases are removed
with the values the coefficient chain uses). Bounds: the white-residual Cramer-Rao bound and the
coloured-residual one (Morelli and Klein, every lag) beside it, and the bound with the inputs'
noise carried into the estimates (each input's white-noise level estimated from its own samples;
:mod:`aeroderiv_jax.oem._input_noise`): the white bound takes the inputs as exact.
"""

from __future__ import annotations

import time

import numpy as np

from .._errors import AeroderivError
from .._keys import lateral_keys
from ..flight import FlightData

__all__ = ["OEM_SEGMENT_NAMES", "measured_states_flight", "oem_segments", "oem_column", "neural_oe_column",
           "oem_table"]

#: The manoeuvres the OEM column is fitted to, as two segments: the paper's Ail1 and Rud1
#: records (the twin's "ail" and "rud" manoeuvres).
OEM_SEGMENT_NAMES = ("Ail", "Rud")


def measured_states_flight(raw: FlightData, chain_flight: FlightData, aircraft) -> FlightData:
    """The OEM's data (module docstring) from the raw sensor record ``raw`` and the same record
    through a coefficient chain (``chain_flight``: its CG accelerations and its bias values)."""
    from ..flight._coefficients import flow_to_cg

    if raw.n_samples != chain_flight.n_samples or tuple(raw.segments) != tuple(chain_flight.segments):
        raise AeroderivError(f"{raw.name}: the raw record and the processed flight differ in samples "
                             "or segments")
    need = ("V_nb", "alpha_nb", "beta_nb", "ay_acc", "p", "q", "r", "phi", "theta", "dr", "rho")
    missing = [c for c in need if c not in raw]
    if missing:
        raise AeroderivError(f"{raw.name}: the OEM needs raw channel(s) {', '.join(missing)}")
    biases = dict(chain_flight.meta.get("preprocessing", {}).get("biases") or {})
    p, q, r = (np.asarray(raw[c], float) - biases.get(c, 0.0) for c in ("p", "q", "r"))
    if raw.meta.get("flow_at", "noseboom") == "noseboom":
        V, alpha, beta = flow_to_cg(raw["V_nb"], raw["alpha_nb"], raw["beta_nb"],
                                    np.stack([p, q, r], -1), aircraft.noseboom)
    else:
        V, alpha, beta = (np.asarray(raw[c], float) for c in ("V_nb", "alpha_nb", "beta_nb"))
    ch = {c: np.asarray(chain_flight[c], float) for c in ("ax", "ay", "az")}
    ch["ay_acc"] = np.asarray(raw["ay_acc"], float) - biases.get("ay_acc", 0.0)
    ch.update(beta=beta, alpha=alpha, V=V, p=p, q=q, r=r, phi=np.asarray(raw["phi"], float),
              theta=np.asarray(raw["theta"], float), da=_aileron(raw),
              dr=np.asarray(raw["dr"], float), rho=np.asarray(raw["rho"], float),
              qbar=0.5 * np.asarray(raw["rho"], float) * V**2)
    for c in ("thrust_l", "thrust_r", "thrust"):
        if c in raw:
            ch[c] = np.asarray(raw[c], float)
    meta = {"aircraft": chain_flight.meta.get("aircraft"), "oem_data": "measured states",
            "biases": biases, "accelerations_from_chain": chain_flight.meta.get("preprocessing", {}).get("chain")}
    return FlightData(np.asarray(raw.t, float).copy(), ch, tuple(raw.segments), meta,
                      name=raw.name + ", measured states")


def _aileron(raw: FlightData) -> np.ndarray:
    if "da" in raw:
        return np.asarray(raw["da"], float)
    if "da_l" in raw and "da_r" in raw:
        return 0.5 * (np.asarray(raw["da_r"], float) - np.asarray(raw["da_l"], float))
    raise AeroderivError(f"{raw.name}: the OEM needs the aileron (da, or da_l and da_r)")


def oem_segments(flight: FlightData) -> list[int]:
    """The indices of the aileron and rudder manoeuvres: the paper's three records (or the twin's
    three manoeuvres) are Elv, Ail, Rud in that order."""
    if len(flight.segments) != 3:
        raise AeroderivError(f"{flight.name}: the OEM column expects the paper's three manoeuvres "
                             f"(Elv, Ail, Rud), found {len(flight.segments)} segment(s)")
    return [1, 2]


def oem_table(result, keys=None) -> dict:
    """Table 2's entries of an :class:`~aeroderiv_jax.oem.OemResult`: per key ``avg`` (the
    estimate), ``crb`` (its Cramer-Rao bound), ``rstd_pct`` (100 crb / |avg|: the bound's, as the
    EEM's; the OEM has no spread over samples as the PDM has) and, when computed, ``crb_colored``
    and ``rstd_colored_pct`` (coloured residuals) and ``crb_input_noise`` (the bound with the
    inputs' noise, :mod:`aeroderiv_jax.oem._input_noise`)."""
    keys = [k for k in (keys or lateral_keys()) if k in result.crb]
    out = {}
    for k in keys:
        avg, crb = float(result.estimates[k]), float(result.crb[k])
        e = {"avg": avg, "crb": crb, "rstd_pct": 100.0 * crb / abs(avg) if avg else None}
        if result.crb_colored:
            c = float(result.crb_colored[k])
            e["crb_colored"] = c
            e["rstd_colored_pct"] = 100.0 * c / abs(avg) if avg else None
        if result.crb_input_noise:
            e["crb_input_noise"] = float(result.crb_input_noise[k])
        out[k] = e
    return out


def fit_lateral_6dof(oem_flight: FlightData, aircraft, *, colored: str | bool = "morelli",
                     input_noise: dict | None = None):
    """The OEM fit of the column: ``lateral_6dof(aircraft, ay="sensor")`` with estimated initial
    states on the Ail and Rud segments of ``oem_flight`` (:func:`measured_states_flight`);
    ``input_noise`` as :func:`~aeroderiv_jax.oem.oem`'s. Returns the
    :class:`~aeroderiv_jax.oem.OemResult` and the segment indices."""
    from .. import oem as O

    segs = oem_segments(oem_flight)
    data = O.lateral_6dof_data(oem_flight, aircraft, segments=segs, ay="sensor")
    model = O.lateral_6dof(aircraft, ay="sensor").replace(x0="estimate")
    return O.oem(model, data, colored=colored, input_noise=input_noise), segs


def oem_column(oem_flight: FlightData, aircraft) -> tuple[dict, dict, dict]:
    """(table, fit, timings): Table 2's OEM entries (:func:`oem_table`) and what the fit says about itself
    (status, verdict, success, iterations, det R, fit ratios, correlations above 0.9, the
    identified model's eigenvalues) and, apart, its timings (seconds, compile_seconds: they
    belong to the run's timings, not to the table, so that the same seed gives the same table)."""
    t0 = time.perf_counter()
    res, segs = fit_lateral_6dof(oem_flight, aircraft, input_noise="estimate")
    seconds = time.perf_counter() - t0
    fit = {
        "model": "lateral_6dof", "data": oem_flight.name,
        "segments": [f"{OEM_SEGMENT_NAMES[i]} (segment {s})" for i, s in enumerate(segs)],
        "samples": int(sum(a.shape[0] for a in res.residuals)),
        "x0": "estimated per segment", "output_biases": "held at 0",
        "ay": "ay_acc at the accelerometer (the model's own pdot, rdot in the lever-arm term)",
        "status": res.status.name, "message": res.message, "verdict": res.verdict,
        "success": bool(res.success), "iterations": int(res.iterations), "det_R": float(res.det_R),
        "fit_quality": res.fit_quality, "fit_ratios": {k: float(v) for k, v in res.fit_ratios.items()},
        "high_correlations": [list(c) for c in res.high_correlations],
        "stable": res.stable, "eigenvalues": [[float(np.real(e)), float(np.imag(e))] for e in res.eigenvalues],
        "colored_method": res.colored_method,
        "input_noise": dict(res.input_noise or {}),
        "bound_note": "rstd_pct is 100 CRB / |estimate| (white residuals), rstd_colored_pct the same with "
                      "the coloured-residual bound; crb_input_noise the bound with the inputs' noise "
                      "(levels estimated from the inputs, input_noise); no RSTD over samples as for the PDM",
    }
    return oem_table(res), fit, {"seconds": seconds, "compile_seconds": float(res.compile_seconds)}


def neural_oe_column(model, oem_flight: FlightData, aircraft, iterations: int, X, *,
                     progress: bool = True) -> tuple[dict, dict, dict, dict]:
    """(table, seeds, fit, timings): Table 2's neural output-error column. ``model``: the PDM
    networks of the reproduction (every seed), trained ``iterations`` SCG iterations by output
    error inside ``lateral_6dof``'s equations
    (:func:`~aeroderiv_jax.neural_oem.train_output_error`, ``ay="sensor"``, initial states
    estimated) on the Ail and Rud manoeuvres of ``oem_flight`` (the OEM column's data), then read
    off by the PDM at the samples ``X`` (the reproduction's, so that the column stands on the
    same samples as the PDM column it started from): ``table`` pooled over the seeds whose run is
    ok, ``seeds`` the spread over those seeds (Eq. 25 over seeds), ``fit`` the training's status
    and cost per seed."""
    from ..neural_oem import NeuralOemConfig, neural_oem_tables, train_output_error
    from ..oem import lateral_6dof_data
    from ..train import Status

    segs = oem_segments(oem_flight)
    data = lateral_6dof_data(oem_flight, aircraft, segments=segs, ay="sensor")
    config = NeuralOemConfig(iterations=int(iterations), ay="sensor")
    t0 = time.perf_counter()
    res = train_output_error(model, data, aircraft, config, progress=progress)
    seconds = time.perf_counter() - t0
    tabs = neural_oem_tables(res, X)
    keys = [k for k in lateral_keys() if k in tabs["PDM"]]
    fit = {
        "model": "neural_lateral_6dof", "data": oem_flight.name,
        "segments": [f"{OEM_SEGMENT_NAMES[i]} (segment {s})" for i, s in enumerate(segs)],
        "samples": int(sum(z.shape[0] for z in data.z)), "x0": "estimated per segment",
        "ay": "ay_acc at the accelerometer (the networks' own pdot, rdot in the lever-arm term)",
        "start": "the PDM column's networks (every seed)", "method": "scg",
        "iterations": [int(i) for i in np.asarray(res.iterations)],
        "status": [Status(int(c)).name for c in np.asarray(res.status)], "message": res.message,
        "ok": [bool(o) for o in np.asarray(res.ok)],
        "start_cost": [float(c) for c in np.asarray(res.start_cost)],
        "cost": [float(c) for c in np.asarray(res.cost)],
        "cost_definition": "J = 0.5 log det R (R: the residuals' diagonal covariance), per sample",
        "derivatives_at": "the PDM column's samples (the whole flight)",
    }
    return ({k: tabs["PDM"][k] for k in keys}, {k: tabs["PDM_seeds"][k] for k in keys}, fit,
            {"seconds": seconds, "compile_seconds": float(res.compile_seconds)})
