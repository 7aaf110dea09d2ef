"""Simulated flights with a known truth: trim, manoeuvres, equations of motion, sensors, noise.

Channels of the FlightData that :func:`simulate_flight` returns (SI units):

* The exact truth at the CG, noise-free, under the vocabulary names: alpha, beta, V, qbar, rho,
  pstar, qstar, rstar (from the true rates), ax, ay, az (specific force at the CG, gravity not
  included: about (0, 0, -g) in level flight), and the coefficients CX, CY, CZ (body axes), CD, CL
  (stability axes), Cl, Cm, Cn (about the aerodynamic reference point; Cl, Cn on the aircraft's
  lateral reference length). Also pdot, qdot, rdot (rad/s^2) and h (m above the start of each
  segment). With a flow separation (:mod:`._separation`) also alphadot (rad/s, the true rate
  of alpha that the separation read) and X_separation (its separation point; X_separation_2 ...
  for more than one).
* Every channel a sensor delivers holds the MEASURED signal (truth + bias + noise as the
  :class:`NoiseSpec` says; identical to the truth for channels it does not name): the raw sensor
  channels alpha_nb, beta_nb, V_nb (noseboom), ax_acc, ay_acc, az_acc (accelerometer), p, q, r
  (rate gyros), thrust_l, thrust_r, and the attitude and control channels phi, theta, psi, da,
  de, dr.
* The truth of each measured channel is kept as ``<name>_true`` (p_true, q_true, r_true,
  alpha_nb_true, da_true ...), so p, q, r are what the coefficient preprocessing reads and
  p_true, q_true, r_true are the rates that drove the simulation.

``meta`` holds: ``truth`` (the derivative keys of the linear model, e.g. "CY_beta"),
``extra_terms`` (list of term dicts), ``biases`` (the bias added to each channel),
``noise`` (the spec), ``trim`` (the trimmed condition), ``aircraft``, ``lateral_ref_length``,
``seed``, ``substeps``, ``manoeuvres`` (names) and ``source``.
"""

from __future__ import annotations

from collections.abc import Sequence

import jax
import jax.numpy as jnp
import numpy as np

from .._errors import AeroderivError
from ..aircraft import ATTAS, Aircraft
from ..flight import FlightData
from ._aero import (AugmentedAero, LinearAero, aero_state_count, aero_steady_states, attas_aero,
                    extra_term_dicts, with_extra_terms)
from ._eom import G0, sample_outputs, simulate_many
from ._manoeuvres import Manoeuvre, paper_sequence
from ._noise import ATTAS_NOISE, MEASURED_CHANNELS, NoiseSpec, apply_noise, coefficient_noise
from ._trim import trim

__all__ = ["simulate_flight", "simulate_manoeuvres", "add_coefficient_noise", "TRUTH_CHANNELS",
           "truth_derivatives"]

TRUTH_CHANNELS = (
    "alpha", "beta", "V", "qbar", "rho", "pstar", "qstar", "rstar", "ax", "ay", "az",
    "CX", "CY", "CZ", "CD", "CL", "Cl", "Cm", "Cn", "pdot", "qdot", "rdot", "h",
)


def truth_derivatives(aero) -> dict | None:
    """The derivative dict of a linear model (with or without extra terms), else None."""
    base = aero.base if isinstance(aero, AugmentedAero) else aero
    if isinstance(base, LinearAero):
        return {k: float(v) for k, v in base.derivs.items()}
    return None


def _check_manoeuvres(manoeuvres) -> tuple[Manoeuvre, ...]:
    if isinstance(manoeuvres, Manoeuvre):
        manoeuvres = (manoeuvres,)
    manoeuvres = tuple(manoeuvres)
    if not manoeuvres:
        raise AeroderivError("simulate_flight: no manoeuvres given")
    dts = []
    for i, m in enumerate(manoeuvres):
        if not isinstance(m, Manoeuvre):
            raise AeroderivError(f"manoeuvre {i}: expected a Manoeuvre, got {type(m).__name__}")
        n = m.t.shape[0]
        if n < 2 or m.controls.shape != (n, 3) or m.thrust.shape != (n, 2):
            raise AeroderivError(f"manoeuvre {i} ({m.name}): needs >= 2 samples, controls (n, 3), "
                                 f"thrust (n, 2)")
        d = np.diff(m.t)
        if not np.all(d > 0) or np.ptp(d) > 1e-6 * d.mean():
            raise AeroderivError(f"manoeuvre {i} ({m.name}): time must be uniformly spaced")
        dts.append(d.mean())
    dt = float(dts[0])
    if any(abs(x - dt) > 1e-6 * dt for x in dts):
        raise AeroderivError("simulate_flight: all manoeuvres need the same sampling interval")
    for i in range(1, len(manoeuvres)):
        if manoeuvres[i].t[0] <= manoeuvres[i - 1].t[-1] + 1.5 * dt:
            raise AeroderivError(
                f"manoeuvre {i} ({manoeuvres[i].name}) must start more than 1.5 dt after the "
                f"previous one ends, so that the segments can be found from the time column"
            )
    return manoeuvres


def simulate_manoeuvres(aircraft: Aircraft, aero, manoeuvres, trimmed, *, substeps: int = 2,
                        g: float = G0):
    """Fly each manoeuvre from the trimmed state; noise-free channels of all segments joined.

    Returns ``(t, channels, segments)`` with the channels of :func:`sample_outputs` plus the
    states' phi, theta, psi, p, q, r and the absolute controls and thrust.
    """
    manoeuvres = _check_manoeuvres(manoeuvres)
    dt = float(np.diff(manoeuvres[0].t).mean())
    n = [m.n_samples for m in manoeuvres]
    n_max = max(n)

    def pad(a):
        return np.concatenate([a, np.repeat(a[-1:], n_max - a.shape[0], axis=0)], axis=0)

    controls = np.stack([pad(trimmed.controls[None, :] + m.controls) for m in manoeuvres])
    thrust = np.stack([pad(trimmed.thrust[None, :] + m.thrust) for m in manoeuvres])
    x_trim = np.asarray(trimmed.state)
    if aero_state_count(aero):  # the separation points of the trimmed flight (steady)
        x_trim = np.concatenate([x_trim, np.asarray(aero_steady_states(aero, trimmed.alpha))])
    x0 = np.repeat(x_trim[None, :], len(manoeuvres), axis=0)
    states = simulate_many(aircraft, aero, controls, thrust, x0, dt=dt, rho=trimmed.rho,
                           substeps=substeps, g=g)
    states = np.concatenate([np.asarray(states[i, : n[i]]) for i in range(len(n))])
    controls = np.concatenate([controls[i, : n[i]] for i in range(len(n))])
    thrust = np.concatenate([thrust[i, : n[i]] for i in range(len(n))])
    out = sample_outputs(aircraft, aero, states, controls, thrust, rho=trimmed.rho, g=g)
    channels = {k: np.asarray(v) for k, v in out.items()}
    if not all(np.all(np.isfinite(v)) for v in channels.values()):
        raise AeroderivError("simulation diverged (non-finite states); check the model and inputs")
    t = np.concatenate([m.t for m in manoeuvres])
    segments = tuple(int(s) for s in np.cumsum([0] + n[:-1]))
    return t, channels, segments


def simulate_flight(aircraft: Aircraft = ATTAS, aero=None, manoeuvres: Sequence[Manoeuvre] | None
                    = None, noise: NoiseSpec | None = ATTAS_NOISE, seed: int = 0,
                    extra_terms=None, *, V: float = 130.5, rho: float = 0.730,
                    lateral_trim: str = "bank", substeps: int = 2, g: float = G0,
                    name: str = "simulated") -> FlightData:
    """A simulated flight test with a known truth (module docstring for the channels).

    ``aero`` defaults to the ATTAS twin (:func:`attas_aero`); ``extra_terms`` are added to it;
    ``manoeuvres`` default to :func:`paper_sequence` (each segment starts from the trim at ``V``,
    ``rho``); ``noise`` None means noise-free; ``seed`` drives the noise and random biases.
    """
    if aero is None:
        aero = attas_aero()
    aero = with_extra_terms(aero, extra_terms)
    noise = NoiseSpec() if noise is None else noise
    if not isinstance(noise, NoiseSpec):
        raise AeroderivError(f"noise must be a NoiseSpec or None, got {type(noise).__name__}")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise AeroderivError(f"seed must be a non-negative integer, got {seed!r}")
    manoeuvres = paper_sequence() if manoeuvres is None else manoeuvres
    trimmed = trim(aircraft, aero, V, rho, lateral=lateral_trim, g=g)
    t, truth, segments = simulate_manoeuvres(aircraft, aero, manoeuvres, trimmed,
                                             substeps=substeps, g=g)
    dt = float(np.median(np.diff(t)))
    measured, biases = apply_noise(truth, noise, jax.random.PRNGKey(int(seed)), dt, segments)
    channels = {k: truth[k] for k in TRUTH_CHANNELS}
    channels.update({k: v for k, v in truth.items()  # a separation's alphadot and points
                     if k == "alphadot" or k.startswith("X_separation")})
    for ch in MEASURED_CHANNELS:
        channels[ch] = np.asarray(measured.get(ch, truth[ch]))
        channels[f"{ch}_true"] = truth[ch]
    terms = extra_term_dicts(aero)
    meta = {
        "source": "aeroderiv_jax.sim.simulate_flight",
        "truth": truth_derivatives(aero),
        "extra_terms": terms,
        "biases": biases,
        "noise": noise.to_dict(),
        "trim": trimmed.to_dict(),
        "lateral_trim": lateral_trim,
        "aircraft": aircraft.to_dict(),
        "lateral_ref_length": aircraft.lateral_ref_length,
        "seed": int(seed),
        "substeps": int(substeps),
        "manoeuvres": [m.name for m in _check_manoeuvres(manoeuvres)],
    }
    return FlightData(t, channels, segments, meta, name)


def add_coefficient_noise(flight: FlightData, fraction: float, *, seed: int = 0,
                          tau: float = 0.0, names: Sequence[str] = ("CY", "Cl", "Cn")
                          ) -> FlightData:
    """Measurement noise added directly on coefficients: std = ``fraction`` * std(channel)
    over the flight, white or low-pass with time constant ``tau`` (s), restarted at each
    segment. The clean values are kept as ``<name>_true`` (unless already there);
    ``meta["coefficient_noise"]`` records fraction, tau, seed and the std used per channel."""
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise AeroderivError(f"seed must be a non-negative integer, got {seed!r}")
    key = jax.random.PRNGKey(int(seed))
    new, used = {}, {}
    for i, ch in enumerate(names):
        clean = flight[ch]
        noisy = coefficient_noise(jax.random.fold_in(key, i), jnp.asarray(clean), fraction,
                                  tau=tau, dt=flight.dt, segments=flight.segments)
        new[ch] = np.asarray(noisy)
        if f"{ch}_true" not in flight:
            new[f"{ch}_true"] = clean
        used[ch] = float(fraction * np.std(clean))
    out = flight.with_channels(**new)
    out.meta["coefficient_noise"] = {"fraction": float(fraction), "tau": float(tau),
                                     "seed": int(seed), "std": used}
    return out
