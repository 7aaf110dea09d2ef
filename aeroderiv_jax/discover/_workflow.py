"""The model-discrepancy workflow: baseline, the missing effect, the gap, where they disagree.

Four steps, each a function of the flight returning one record (:mod:`._records`):

1. **Baseline** (:func:`fit_baseline` -> :class:`Baseline`). Each coefficient's model (default:
   the paper's linear Eqs. 1-3 for CY, Cl, Cn, and CL(alpha), Cm(alpha, q*, de) for
   longitudinal data; or a starting model such as a ``model.json``) fitted by the
   equation-error method (least squares, coloured-residual standard errors), and, with an
   aircraft, simulated with the sensitivities of the states (:mod:`._simulate`).
1b. **Flow separation** (:func:`find_separation`). Where CL is modelled and alpha varies, the
   evidence of :func:`._separation.separation_evidence` (the lift-curve slope collapsing beyond
   a knot and a down-stroke hysteresis) is tested on the step-1 baseline; when it fires and
   :func:`._separation.separation_effect` accepts the output-error estimate (coloured t, block
   CV, gap), the separation joins the model *before* step 2: each coefficient it acts on gets a
   fixed-shape regressor (:class:`._terms.SeparationRegressor`: alpha_star, a1, tau1, tau2 held
   at the output-error estimates, its amplitude refitted with the other terms by least squares)
   and step 2 names the ordinary terms on top of that model, so no product, power or break is
   named for what the separation explains. ``config.separation`` turns it off.
2. **Naming the missing effect** (:func:`name_effects` -> :class:`Naming`). A general network
   over all candidate channels (:mod:`._network`) ranks pairs of channels by the curvature its
   PDM Hessians show; each pair becomes candidate terms, tested by forward selection per
   coefficient (:mod:`._select`). The threshold of the tests is max(t_min, z_(1 - alpha /
   (2 m))) with m the number of candidate terms of the whole flight (Bonferroni), t_min
   calibrated on clean flights with white and coloured noise (the Discovery section of
   benchmarks/README.md).
3. **The gap** (:func:`refit` -> :class:`Refit`). Refit with the terms found, re-simulate, RMS
   gap per coefficient and state before and after; a sentence per effect. With the states
   simulated, every parameter of that model is then re-estimated by output error against the
   measured states (:func:`output_error_refit`, :mod:`._refit`): its estimates and Cramer-Rao
   bounds beside the equation-error ones, its coefficient and state gaps, and the windows
   where its simulation leaves the band; a failed fit is reported, not raised.
4. **Where they disagree** (:func:`locate_disagreement` -> :class:`Disagreement`). Windows where
   a coefficient's residual is larger than the noise explains, and where a simulated state
   leaves the band that parameter uncertainty and sensor noise explain
   (:func:`._windows.excess_windows`), before and after. The noise level and colour of a
   coefficient are taken from the residual of the model with the named effects (step 3): a
   flexible network's residual would understate coloured noise, which it partly fits.
5. **Confirmed on another flight** (:func:`._confirm.confirm_effects`): each effect refitted on
   other flights of the same aircraft, confirmed or not.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence

import numpy as np
import scipy.stats
from jaxtyping import Float

from .._errors import AeroderivError
from ..aircraft import Aircraft
from ..flight import FlightData
from ..sim._terms import Term
from ._records import (Baseline, Disagreement, DiscoverConfig, DiscoverResult, Fit, Naming, Refit,
                       Simulation)
from ._checks import chain_margin, prepare
from ._lsq import ols
from ._prewhiten import andrews_lag, hac_covariance
from ._rows import _effect_row, _separation_rows
from ._select import check_rank, proposals, select_terms
from ._simulate import STATES, simulate_model
from ._terms import (Model, SeparationRegressor, design_matrix, linear_baseline, model_channels,
                     separation_regressor, with_separation_channels)
from ._windows import diff_noise_std, excess_windows

__all__ = ["discover", "default_outputs", "fit_model", "fit_baseline", "find_separation",
           "name_effects", "refit", "output_error_refit", "locate_disagreement"]

_LATERAL = ("CY", "Cl", "Cn")
_LONGITUDINAL = ("CL", "Cm")
_SIM_COEFS = _LATERAL + _LONGITUDINAL
_WINDOW_KEYS = ("statistic", "threshold", "nu", "alpha", "window_s")


def default_outputs(flight: FlightData) -> tuple[str, ...]:
    """CY, Cl, Cn when the flight has them and sideslip varies; CL, Cm when it has them and
    alpha and de vary (longitudinal data)."""
    def varies(c):
        return c in flight and np.ptp(flight[c]) > 0

    out = []
    if varies("beta"):
        out += [c for c in _LATERAL if varies(c)]
    if varies("alpha") and varies("de"):
        out += [c for c in _LONGITUDINAL if varies(c)]
    if not out:
        raise AeroderivError(f"{flight.name}: no coefficients to model (CY, Cl, Cn with varying "
                             "beta, or CL, Cm with varying alpha and de); give outputs")
    return tuple(out)


def fit_model(model: Model, data: Mapping[str, Float[np.ndarray, " samples"]],
              outputs: Sequence[str], segments: Sequence[int]) -> Fit:
    """Least squares of every output on its terms, with the coloured-residual covariance of
    the estimates (Bartlett window, Andrews lag)."""
    theta, res, se, cov, lags = {}, {}, {}, {}, {}
    for c in outputs:
        A = design_matrix(model[c], data)
        check_rank(A, c, model[c])
        th, r, xtx_inv = ols(A, data[c])
        lag = andrews_lag(r, segments)
        cv = hac_covariance(A, r, xtx_inv, segments, lag) * len(r) / (len(r) - A.shape[1])
        theta[c], res[c], se[c], cov[c] = th, r, np.sqrt(np.maximum(np.diag(cv), 0.0)), cv
        lags[c] = int(lag)
    return Fit({c: list(model[c]) for c in outputs}, theta, res, se, cov, lags)


def _simulate(flight, fit: Fit, aircraft, cfg, sensitivity) -> Simulation:
    sim_model = {c: fit.model[c] for c in fit.model if c in _SIM_COEFS}
    return simulate_model(flight, sim_model, {c: fit.theta[c] for c in sim_model}, aircraft,
                          substeps=cfg.substeps, sensitivity=sensitivity, check_finite=False)


def _simulates(aircraft, outputs, cfg, checks=None) -> bool:
    """Whether the states are simulated: an aircraft, a moment model (Cm, or Cl and Cn) and
    (given the checks of :func:`._checks.prepare`) every channel the simulation needs."""
    return (aircraft is not None and cfg.simulate
            and ("Cm" in outputs or ("Cl" in outputs and "Cn" in outputs))
            and (checks is None or checks.simulate))


# --- 1. baseline --------------------------------------------------------------------------


def fit_baseline(flight: FlightData, model: Model, outputs: Sequence[str],
                 aircraft: Aircraft | None, cfg: DiscoverConfig, checks=None) -> Baseline:
    """Step 1 (module docstring)."""
    fit = fit_model(model, flight.channels, outputs, flight.segments)
    sim = (_simulate(flight, fit, aircraft, cfg, True)
           if _simulates(aircraft, outputs, cfg, checks) else None)
    return Baseline(fit, sim)


# --- 1b. flow separation -----------------------------------------------------------------

_SEPARATION_COEFS = ("CL", "Cm", "CD")


def has_separation(model: Mapping) -> bool:
    return any(isinstance(t, SeparationRegressor) for terms in model.values() for t in terms)


def find_separation(flight: FlightData, baseline: Baseline, outputs: Sequence[str],
                    cfg: DiscoverConfig):
    """Step 1b (module docstring): (record, effect). ``record``: None where separation is no
    candidate (CL not modelled, alpha absent or constant), else {run, reason, evidence, named,
    parameters, std_errors, tests, gap, cv}; ``effect``: the accepted
    :class:`._separation.SeparationEffect` (acting on the modelled coefficients among CL, Cm,
    CD) or None."""
    from ._separation import SeparationConfig, separation_effect, separation_evidence

    if "CL" not in outputs or "alpha" not in flight or not np.ptp(flight["alpha"]) > 0:
        return None, None
    if not cfg.separation:
        return {"run": False, "named": False, "reason": "turned off (separation = False)"}, None
    if has_separation(baseline.fit.model):
        return {"run": False, "named": False,
                "reason": "the starting model holds a flow separation already"}, None
    scfg = SeparationConfig(coefficients=tuple(c for c in _SEPARATION_COEFS if c in outputs))
    try:
        ev = separation_evidence(flight, baseline, config=scfg)
    except AeroderivError as e:
        return {"run": False, "named": False, "reason": str(e)}, None
    rec = {"run": True, "named": False, "evidence": ev.to_dict(), "config": scfg.to_dict()}
    if not ev.fires:
        rec["reason"] = "the evidence does not point to flow separation: " + "; ".join(ev.reasons)
        return rec, None
    eff = separation_effect(flight, baseline, config=scfg, evidence=ev)
    if eff is None:
        rec["reason"] = ("the evidence fires but the separation fails its test in CL (coloured "
                         "t, block cross-validation, gap)")
        return rec, None
    rec.update(named=True, reason="named", parameters=eff.parameters, std_errors=eff.std_errors,
               coefficients=list(eff.coefficients), tests=eff.tests, gap=eff.gap, cv=eff.cv,
               likelihood_ratio_lag=eff.likelihood_ratio)
    return rec, eff


def separation_model(model: Model, effect) -> Model:
    """``model`` with a fixed-shape separation regressor appended in each coefficient the
    effect acts on."""
    p = {k: float(effect.parameters[k]) for k in ("alpha_star", "a1", "tau1", "tau2")}
    return {c: list(model[c]) + ([separation_regressor(c, p)] if c in effect.coefficients else [])
            for c in model}


# --- 2. naming the missing effect ---------------------------------------------------------


def name_effects(flight: FlightData, baseline: Baseline, channels: Sequence[str],
                 cfg: DiscoverConfig) -> Naming:
    """Step 2 (module docstring)."""
    from ._network import flexible_fit, linear_scores, pair_scores

    model = baseline.fit.model
    outputs = tuple(model)
    ff = flexible_fit(flight, channels, outputs, arch=cfg.arch, iterations=cfg.iterations,
                      seeds=cfg.seeds, seed=cfg.seed)
    s2, s1 = pair_scores(ff), linear_scores(ff)
    props = {c: proposals(k, model[c], channels, s2, s1, cfg) for k, c in enumerate(outputs)}
    m = sum(len(p.forms) for c in outputs for p in props[c])
    threshold = max(cfg.t_min, float(scipy.stats.norm.isf(cfg.alpha / (2 * max(m, 1)))))
    final, found, rows = {}, [], []
    for c in outputs:
        final[c], f, r = select_terms(c, model[c], flight.channels, props[c], flight.segments,
                                      threshold, cfg, flight.dt)
        found += f
        rows += r
    return Naming(ff, props, threshold, final, found, rows)


# --- 3. the gap ---------------------------------------------------------------------------


def _diverged_at(t, x):
    bad = ~np.isfinite(x)
    return float(t[int(np.argmax(bad))]) if bad.any() else None


def refit(flight: FlightData, baseline: Baseline, naming: Naming, aircraft: Aircraft | None,
          cfg: DiscoverConfig, separation=None) -> Refit:
    """Step 3 (module docstring). ``separation``: the accepted separation of step 1b (its
    rows come first; ``naming.model`` holds its regressors and ``flight`` their channels)."""
    before = baseline.fit
    outputs = tuple(before.model)
    fit = fit_model(naming.model, flight.channels, outputs, flight.segments)
    effects = (_separation_rows(separation, fit, flight.channels) if separation is not None
               else [])
    effects += [_effect_row(f, fit, naming.threshold) for f in naming.found]
    gap = {c: {"before": before.rms(c), "after": fit.rms(c)} for c in outputs}
    sim, notes = None, []
    if baseline.simulation is not None:
        sim = _simulate(flight, fit, aircraft, cfg, False)
        for s in baseline.simulation["simulated"]:
            g = {}
            for lab, who, x in (("before", "baseline", baseline.simulation[s]),
                                ("after", "new", sim[s])):
                at = _diverged_at(flight.t, x)
                g[lab] = None if at is not None else float(np.sqrt(np.mean((flight[s] - x) ** 2)))
                if at is not None:
                    notes.append(f"the {who} model's simulation of {s} diverges at t = {at:.2f} s")
            gap[s] = g
    return Refit(fit, sim, effects, gap, notes)


# --- 4. where they disagree ---------------------------------------------------------------


def _state_band(flight, sim: Simulation, fit: Fit, states) -> dict[str, np.ndarray]:
    """sd of each simulated state: parameter uncertainty (sensitivity and the coloured-residual
    covariance of the estimates) and the sensor noise of the measured state."""
    J, cols = sim["sensitivity"], sim["parameters"]
    P = len(cols)
    Sigma = np.zeros((P, P))
    pos = 0
    for c in sorted({c for c, _ in cols}):
        k = sum(1 for cc, _ in cols if cc == c)
        Sigma[pos:pos + k, pos:pos + k] = fit.covariance[c]
        pos += k
    out = {}
    for s in states:
        Ji = J[:, STATES.index(s), :]
        var_p = np.einsum("np,pq,nq->n", Ji, Sigma, Ji)
        sn = diff_noise_std(flight[s], flight.segments)
        floor = math.sqrt(np.finfo(float).eps) * max(float(np.std(flight[s])), 1e-12)
        out[s] = np.sqrt(np.maximum(var_p, 0.0) + sn**2 + floor**2)
    return out


def locate_disagreement(flight: FlightData, baseline: Baseline, refitted: Refit,
                        cfg: DiscoverConfig, margin: int | None = None) -> Disagreement:
    """Step 4 (module docstring). No window spans a join between segments; the coefficients'
    windows leave out the first and last ``margin`` samples of every segment (default
    :func:`._checks.chain_margin` of the flight's preprocessing), which the chain computed
    with its end formulas. The simulated states restart from the measurement at every
    segment and need no margin."""
    t, segs = flight.t, flight.segments
    window = max(3, int(round(cfg.window_s / flight.dt)))
    if margin is None:
        margin = chain_margin(flight.meta)[0]

    def windows(residual, edge=0, **noise):
        return excess_windows(t, residual, segs, window=window, alpha=cfg.window_alpha,
                              edge=edge, **noise)

    wins, wins_after, info = [], [], {}
    for c in baseline.fit.model:
        noise = refitted.fit.residuals[c]
        w0 = windows(baseline.fit.residuals[c], margin, noise=noise)
        w1 = windows(refitted.fit.residuals[c], margin, noise=noise)
        info[c] = {k: w0[k] for k in _WINDOW_KEYS}
        info[c]["max_before"], info[c]["max_after"] = w0["max"], w1["max"]
        wins += [{"channel": c, **w} for w in w0["windows"]]
        wins_after += [{"channel": c, **w} for w in w1["windows"]]
    sim0 = baseline.simulation
    if sim0 is not None:
        states = sim0["simulated"]
        if all(np.all(np.isfinite(sim0[s])) for s in states):
            band = _state_band(flight, sim0, baseline.fit, states)
            for s in states:
                w0 = windows(flight[s] - sim0[s], sd=band[s])
                info[s] = {k: w0[k] for k in _WINDOW_KEYS}
                info[s]["max_before"] = w0["max"]
                wins += [{"channel": s, **w} for w in w0["windows"]]
                if refitted.gap[s]["after"] is not None:
                    w1 = windows(flight[s] - refitted.simulation[s], sd=band[s])
                    info[s]["max_after"] = w1["max"]
                    wins_after += [{"channel": s, **w} for w in w1["windows"]]
                else:
                    info[s]["max_after"] = float("nan")
    return Disagreement(wins, wins_after, info)


# --- the workflow -------------------------------------------------------------------------


def _checked_model(flight, outputs, terms, channels) -> tuple[tuple[str, ...], Model]:
    if terms is not None:
        outputs = tuple(outputs) if outputs else tuple(terms)
        missing = [c for c in outputs if c not in terms]
        if missing:
            raise AeroderivError(f"terms: no model for {', '.join(missing)}")
    outputs = tuple(outputs) if outputs else default_outputs(flight)
    for c in outputs:
        if c not in flight:
            raise AeroderivError(f"{flight.name}: no coefficient channel {c!r}")
    model = ({c: list(terms[c]) for c in outputs} if terms is not None
             else linear_baseline(outputs, channels))
    need = set(outputs) | set(channels) | model_channels({c: model[c] for c in outputs})
    for ch in sorted(need):
        if not np.all(np.isfinite(flight[ch])):
            raise AeroderivError(f"{flight.name}: channel {ch!r} has NaN or inf")
    return outputs, model


def output_error_refit(flight: FlightData, refitted: Refit, aircraft: Aircraft | None,
                       cfg: DiscoverConfig, margin: int = 0, separation=None) -> dict | None:
    """Step 3b: the output-error refit (:func:`._refit.oem_refit`) of the model with the named
    effects against the measured states, where the states are simulated (None otherwise).
    ``separation``: step 1b's accepted separation, whose shape bounds (from its output-error
    fit on the coefficients) stand beside the refit's in the shape rows."""
    from ._refit import oem_refit

    if refitted.simulation is None or not cfg.oem:
        return None
    window = max(3, int(round(cfg.window_s / flight.dt)))

    def windows(residual, sd):
        return excess_windows(flight.t, residual, flight.segments, window=window,
                              alpha=cfg.window_alpha, sd=sd)

    shape_se = ({k: separation.std_errors.get(k) for k in ("alpha_star", "a1", "tau2")}
                if separation is not None else None)
    return oem_refit(flight, refitted.fit, aircraft, windows=windows, shape_std_errors=shape_se)


def discover(flight: FlightData, aircraft: Aircraft | None = None, *,
             outputs: Sequence[str] | None = None, terms: Mapping[str, Sequence[Term]] | None = None,
             config: DiscoverConfig = DiscoverConfig(),
             confirm: Sequence[FlightData] | Mapping[str, FlightData] = ()
             ) -> DiscoverResult:
    """Run the workflow (module docstring) on a flight with CG channels and coefficients.

    Before any work :func:`._checks.prepare` validates the settings, outputs, model and
    channels, keeps out of the candidates every channel that barely moves above its noise,
    finds the channels the flight cannot tell apart, and skips the simulation (one note) where
    the flight lacks a channel it needs (e.g. ``theta``); the coefficient part goes on.

    ``aircraft``: needed for the simulation of the states (None: coefficients only).
    ``outputs``: the coefficients to model (default :func:`default_outputs`, or the
    coefficients of ``terms``). ``terms``: a starting model {coefficient: [Term]} (e.g. from
    :func:`aeroderiv_jax.discover.model_from_json`) instead of the linear baseline.
    ``confirm``: other flights of the same aircraft on which each effect is refitted
    (:func:`._confirm.confirm_effects`; a mapping names them by its keys, a sequence by the
    flights' names; empty: every effect is "unconfirmed: one flight").
    With the states simulated, the model with the named effects is refitted by output error
    (:func:`output_error_refit`; ``config.oem``). Where CL is modelled, flow separation is a
    candidate (:func:`find_separation`, step 1b; ``config.separation``); a starting model's
    separation (``model.json``) is a fixed-shape term whose amplitude is refitted. The
    separation's regressors are channels ``separation_<coefficient>`` of the result's flight
    (computed from the measured alpha, for the coefficient fits); the simulation of the states
    evaluates a quasi-steady separation at the simulated alpha instead, and the output-error
    refit estimates its shape with the other parameters (:mod:`._simulate`, :mod:`._refit`).
    """
    cfg = config
    # every setting, channel and the simulation's inputs are checked before any work
    outputs, model, _varying, checks = prepare(flight, aircraft, outputs, terms, cfg)
    channels = checks.candidates
    flight = with_separation_channels(flight, model)  # a starting model's separation
    baseline = fit_baseline(flight, model, outputs, aircraft, cfg, checks)
    sep_record, sep = find_separation(flight, baseline, outputs, cfg)
    base_naming = baseline
    if sep is not None:  # the separation joins the model before the ordinary terms are named
        model = separation_model(model, sep)
        flight = with_separation_channels(flight, model)
        base_naming = Baseline(fit_model(model, flight.channels, outputs, flight.segments), None)
    naming = name_effects(flight, base_naming, channels, cfg)
    refitted = refit(flight, baseline, naming, aircraft, cfg, sep)
    if checks.simulation_note:
        refitted = refitted._replace(notes=[checks.simulation_note] + list(refitted.notes))
    disagreement = locate_disagreement(flight, baseline, refitted, cfg, checks.margin)
    oem_fit = output_error_refit(flight, refitted, aircraft, cfg, separation=sep)
    res = DiscoverResult(flight, outputs, channels, cfg, baseline, naming, refitted, disagreement,
                         checks, oem_fit, separation=sep_record)
    from ._confirm import confirm_effects

    if isinstance(confirm, Mapping):
        rows = confirm_effects(res, list(confirm.values()), names=list(confirm))
    else:
        rows = confirm_effects(res, list(confirm))
    return dataclasses.replace(res, confirmation=rows)
