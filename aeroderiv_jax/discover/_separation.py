"""Flow separation as a discovery candidate: the evidence, the output-error estimate, the test
and the report entries.

A stall is a dynamic effect: Kirchhoff's separation point X (1 attached, 0 separated) follows
alpha with a hysteresis on the down-stroke, X = X0(alpha - tau2 alphadot) when alphadot < 0,
X0(a) = 1/2 [1 - tanh(a1 (a - alpha_star))] (optionally lagged, tau1 Xdot + X = X0(...)), and
acts on CL through Kirchhoff's lift factor, CL_separation alpha [((1 + sqrt X)/2)^2 - 1], and on
Cm and CD as C_separation (1 - X) (:func:`aeroderiv_jax.oem._stall.separation_model`; the
simulator's hidden effect of the same form, :mod:`aeroderiv_jax.sim._separation`). No product
of channels represents it; a static slope break stands in for part of it.

1. **Evidence** (:func:`separation_evidence`). (a) The lift-curve slope collapses beyond an
   alpha: CL's baseline plus a hinge max(alpha - k, 0), the knot k profiled over a grid; the
   hinge's t in least squares prewhitened by an AR(p) model of the residuals with a Newey-West
   covariance (:func:`._stats.term_test`, honest under coloured residuals) must reach
   ``t_min`` and the slope beyond the knot must be below ``collapse_ratio`` times the slope
   below it. Local slopes per alpha bin (binned least squares on the up-stroke) are reported
   beside it. (b) A hysteresis loop: the baseline's CL residual, regressed on a static
   piecewise-linear function of alpha (one level and one slope per ``bin_deg`` bin) plus one
   down-stroke (alphadot < 0) level per bin from ``hysteresis_span_deg`` below the knot upward,
   prewhitened GLS with a HAC covariance; the Wald statistic of the down-stroke levels against
   chi^2 (as many degrees of freedom as levels) must fall below ``hysteresis_alpha``. A static
   nonlinearity of alpha, however bent, leaves the up- and down-stroke residuals equal at the
   same alpha. The evidence fires when (a) holds and (b) does (or ``require_hysteresis`` is
   False).
2. **Estimate** (:func:`separation_effect`). Start values by variable projection: for each
   (alpha_star, a1, tau2) of a grid around the knot the model is linear in the attached-flow
   parameters and amplitudes (least squares per coefficient; cost sum_c N ln SSE_c, the
   concentrated likelihood with a diagonal R), refined by Nelder-Mead; then every parameter
   (the baseline terms of each coefficient, the amplitudes, alpha_star, a1, tau2) by output
   error (:func:`aeroderiv_jax.oem.oem`: Gauss-Newton on det R, exact sensitivities) with
   Cramer-Rao bounds, white and coloured (Newey-West sandwich, lag by Andrews' rule on the
   residuals: the bounds reported). With ``lag`` the lag model (X a state) is fitted too and
   kept when the likelihood-ratio test against the quasi-steady model passes ``lag_alpha``.
3. **Test.** Per coefficient: |amplitude| / its coloured bound >= ``t_min``; a lower
   hv-block cross-validation error than the baseline (blocks of ``cv_block_s``, ``cv_gap_s``
   left out either side; on each fold alpha_star, a1 and tau2 are re-estimated on the training
   samples by variable projection, the quasi-steady form); and a gap (RMS residual) lower than
   the baseline's by at least ``min_gap_reduction``. The separation is named when CL passes;
   each other coefficient that passes gets its own entry with the same parameters.
4. **Report** entries (:meth:`SeparationEffect.entries`), angles in rad, times in s.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from typing import Any

import numpy as np
import scipy.optimize
import scipy.stats

from .._errors import AeroderivError
from ..sim._separation import kirchhoff_point, separation_argument, separation_increment
from ..sim._terms import term
from ._stats import andrews_lag, ols, prewhitened_fit, segment_bounds, term_test
from ._terms import design_matrix, linear_baseline, term_name

__all__ = ["SeparationConfig", "SeparationEvidence", "SeparationEffect", "separation_evidence",
           "separation_effect", "separation_cv", "SEPARATION_COVARIANCE"]

_D = math.pi / 180
#: the covariance the separation's standard errors and t statistics use (named in the report)
SEPARATION_COVARIANCE = ("output-error Cramer-Rao bound, coloured: the Newey-West (Bartlett) "
                         "sandwich of the OEM residuals, lag by Andrews' AR(1) rule")


@dataclasses.dataclass(frozen=True)
class SeparationConfig:
    """Settings of :func:`separation_evidence` and :func:`separation_effect` (module
    docstring). Angles in degrees where the name says so, times in s."""

    coefficients: tuple[str, ...] = ("CL", "Cm", "CD")  # acted on, where the flight has them
    bin_deg: float = 1.0
    min_bin_samples: int = 8
    knots: int = 60  # hinge knots profiled, between the quantiles below of alpha
    knot_quantiles: tuple[float, float] = (0.3, 0.98)
    collapse_ratio: float = 0.5
    t_min: float = 5.0
    hysteresis_alpha: float = 0.001
    hysteresis_span_deg: float = 3.0
    require_hysteresis: bool = True
    ar_order: int = 8
    grid_span_deg: float = 3.0  # alpha_star start grid: knot +- this, in grid_step_deg
    grid_step_deg: float = 0.25
    a1_grid: tuple[float, ...] = (10.0, 20.0, 35.0, 60.0)
    tau2_grid: tuple[float, ...] = (0.0, 0.25, 0.5, 0.75, 1.0, 1.5, 2.0, 3.0)
    lag: bool = False
    lag_alpha: float = 0.001
    max_iter: int = 50
    cv_block_s: float = 5.0
    cv_gap_s: float = 1.0
    min_gap_reduction: float = 0.05
    force: bool = False  # estimate and test even when the evidence does not fire

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


@dataclasses.dataclass(frozen=True, eq=False)
class SeparationEvidence:
    """What :func:`separation_evidence` found. ``fires``: the evidence points to separation.
    collapse: {knot (rad), t, estimate (the hinge's slope change), slope_below, slope_above,
    ratio, ar_order, lag}; slopes: local dCL/dalpha per bin on the up-stroke [{alpha_lo_deg,
    alpha_hi_deg, n, slope}]; hysteresis: per coefficient {chi2, dof, p, bins: [{alpha_lo_deg,
    alpha_hi_deg, n_up, n_down, down_minus_up, std_error}]} (CL decides; None where no bin near
    the knot holds both strokes); reasons: why it does or does not fire (sentences)."""

    fires: bool
    collapse: dict | None
    slopes: list
    hysteresis: dict
    reasons: list
    alphadot: np.ndarray = dataclasses.field(repr=False)

    def to_dict(self) -> dict:
        return {"fires": self.fires, "collapse": self.collapse, "slopes": self.slopes,
                "hysteresis": self.hysteresis, "reasons": self.reasons}


@dataclasses.dataclass(frozen=True, eq=False)
class SeparationEffect:
    """The separation named by :func:`separation_effect`.

    coefficients: those it acts on (passed the test; CL first). parameters: alpha_star (rad),
    a1 (1/rad), tau1 (s; 0 when quasi-steady), tau2 (s). amplitudes: {coefficient: value}.
    std_errors / std_errors_white: every OEM parameter's coloured / white bound (None for
    tau1 when not fitted). estimates: every OEM parameter (baseline terms too, by term name).
    gap: {c: {before, after, reduction}} (RMS residual of the baseline and of the separation
    model, every candidate coefficient); cv: {c: {baseline, separation}} hv-block CV sums of
    squares; tests: {c: {t, t_white, passed, why}}; likelihood_ratio: the lag test (None
    without ``lag``); oem: the OEM result kept; fitted / residuals: {c: (samples,)};
    model: the baseline terms {c: [Term]}; evidence: :class:`SeparationEvidence`; max_lag:
    the Newey-West lag of the bounds.
    """

    coefficients: tuple[str, ...]
    parameters: dict
    amplitudes: dict
    std_errors: dict
    std_errors_white: dict
    estimates: dict
    gap: dict
    cv: dict
    tests: dict
    likelihood_ratio: dict | None
    oem: Any = dataclasses.field(repr=False)
    fitted: dict = dataclasses.field(repr=False)
    residuals: dict = dataclasses.field(repr=False)
    model: dict = dataclasses.field(repr=False)
    evidence: SeparationEvidence = dataclasses.field(repr=False)
    max_lag: int = 0
    threshold: float = 5.0

    @property
    def alpha_star_deg(self) -> float:
        return math.degrees(self.parameters["alpha_star"])

    def sentence(self, coefficient: str) -> str:
        p, se = self.parameters, self.std_errors
        s = (f"flow separation: the lift curve breaks at alpha* = {self.alpha_star_deg:.1f} deg "
             f"(+- {math.degrees(se['alpha_star']):.2g} deg, steepness a1 = {p['a1']:.3g} +- "
             f"{se['a1']:.2g} /rad)")
        if se["tau2"] > 0 and p["tau2"] / se["tau2"] >= 2:
            s += (f"; the separation lags alpha by tau2 = {p['tau2']:.2f} s (+- {se['tau2']:.2g} s)"
                  " on the down-stroke")
        else:
            s += (f"; no hysteresis is resolved on the down-stroke (tau2 = {p['tau2']:.2f} +- "
                  f"{se['tau2']:.2g} s)")
        if p["tau1"] > 0:
            s += (f", and the separation point follows with a first-order lag tau1 = "
                  f"{p['tau1']:.2f} s (+- {se['tau1']:.2g} s)")
        a, sa = self.amplitudes[coefficient], se[f"{coefficient}_separation"]
        g = self.gap[coefficient]
        form = ("the Kirchhoff lift factor with slope" if coefficient == "CL"
                else "a change with the separated flow of")
        what = "alpha [((1 + sqrt X)/2)^2 - 1]" if coefficient == "CL" else "(1 - X)"
        s += (f". In {coefficient}: {form} {a:.4g} (+- {sa:.2g}, t = {a / sa:.1f}) times {what}; "
              f"the {coefficient} gap falls from {g['before']:.4g} to {g['after']:.4g} "
              f"(-{100 * g['reduction']:.0f}%).")
        return s

    def entries(self) -> list[dict]:
        """The report.json entries, one per coefficient acted on (coefficient, kind, factors, knot, parameters, std_errors, name, sentence, statistic)."""
        out = []
        params = {k: float(self.parameters[k]) for k in ("alpha_star", "a1", "tau1", "tau2")}
        for c in self.coefficients:
            se = {k: (None if self.std_errors.get(k) is None else float(self.std_errors[k]))
                  for k in ("alpha_star", "a1", "tau1", "tau2")}
            name = f"{c}_separation"
            a, sa = float(self.amplitudes[c]), float(self.std_errors[name])
            ev = self.evidence
            out.append({
                "coefficient": c, "kind": "separation", "factors": {"alpha": 1},
                "knot": {"alpha": params["alpha_star"]}, "parameters": params,
                "std_errors": se, "name": name, "sentence": self.sentence(c),
                "estimate": a, "std_error": sa,
                "statistic": {
                    "t": a / sa, "threshold": self.threshold, "covariance": SEPARATION_COVARIANCE,
                    "max_lag": self.max_lag, "t_white": self.tests[c]["t_white"],
                    "cv": self.cv[c], "gap": self.gap[c],
                    "collapse": ev.collapse, "hysteresis": ev.hysteresis.get("CL"),
                    "likelihood_ratio_lag": self.likelihood_ratio,
                    "oem": {"status": self.oem.status.name, "iterations": self.oem.iterations,
                            "det_R": self.oem.det_R, "verdict": self.oem.verdict},
                },
            })
        return out

    def extra_terms(self) -> list[dict]:
        """The simulator's JSON form of the effect (:mod:`aeroderiv_jax.sim._separation`)."""
        return [{"coefficient": c, "kind": "separation", "value": float(self.amplitudes[c]),
                 "parameters": {k: float(self.parameters[k]) for k in
                                ("alpha_star", "a1", "tau1", "tau2")}}
                for c in self.coefficients]


# --- inputs -------------------------------------------------------------------------------


def _baseline_parts(flight, baseline, cfg: SeparationConfig):
    """(model {c: [Term]}, residuals {c: array}) of the candidate coefficients."""
    model, res = None, None
    if baseline is not None:
        fit = getattr(baseline, "fit", baseline)  # a Baseline record or a Fit
        if hasattr(fit, "model") and hasattr(fit, "residuals"):
            model, res = dict(fit.model), dict(fit.residuals)
        elif isinstance(fit, Mapping):
            model = {c: list(v) for c, v in fit.items()}
        else:
            raise AeroderivError("separation: baseline must be a discover Fit or Baseline, a "
                                 "model {coefficient: [Term]}, or None")
    if "CL" not in flight or "alpha" not in flight:
        raise AeroderivError(f"{flight.name}: flow separation needs channels alpha and CL")
    chans = [c for c in ("alpha", "qstar", "de") if c in flight and np.ptp(flight[c]) > 0]
    cands = [c for c in cfg.coefficients if c in flight]
    if "CL" not in cands:
        raise AeroderivError("separation: the candidate coefficients must include CL")
    if model is None:
        model = {}
    full = {}
    for c in cands:
        if c in model:
            full[c] = list(model[c])
        elif c == "CD":  # no CD baseline in the workflow: a drag polar in alpha
            full[c] = [term(), term({"alpha": 1}), term({"alpha": 2})]
        else:
            full[c] = linear_baseline([c], chans)[c]
    if not any(t.kind == "term" and t.factor_dict == {"alpha": 1} for t in full["CL"]):
        raise AeroderivError("separation: the CL baseline has no lift-curve slope (a term "
                             "{\"alpha\": 1})")
    ch = flight.channels
    for c, terms in full.items():
        for t in terms:
            for x in t.channels:
                if x not in flight:
                    raise AeroderivError(f"{flight.name}: the {c} baseline needs channel {x!r}")
    residuals = {}
    for c, terms in full.items():
        if res is not None and c in res and c in model:
            residuals[c] = np.asarray(res[c], float)
        else:
            residuals[c] = ols(design_matrix(terms, ch), np.asarray(flight[c], float))[1]
    return full, residuals


def _alphadot(flight) -> np.ndarray:
    from ..flight import differentiate

    return differentiate(np.asarray(flight["alpha"], float), flight.t, flight.segments)


# --- 1. evidence --------------------------------------------------------------------------


def _hinge(alpha, k):
    return np.maximum(alpha - k, 0.0)


def _collapse(flight, model, cfg):
    alpha = np.asarray(flight["alpha"], float)
    y = np.asarray(flight["CL"], float)
    A = design_matrix(model["CL"], flight.channels)
    ia = next(i for i, t in enumerate(model["CL"]) if t.kind == "term" and
              t.factor_dict == {"alpha": 1})
    lo, hi = np.quantile(alpha, cfg.knot_quantiles)
    best = None
    for k in np.linspace(lo, hi, int(cfg.knots)):
        h = _hinge(alpha, k)
        if np.count_nonzero(h) < max(10, cfg.min_bin_samples):
            continue
        M = np.column_stack([A, h])
        r = y - M @ np.linalg.lstsq(M, y, rcond=None)[0]
        sse = float(r @ r)
        if best is None or sse < best[0]:
            best = (sse, k)
    if best is None:
        return None
    k = best[1]
    test = term_test(A, _hinge(alpha, k), y, flight.segments, max_order=cfg.ar_order)
    th = test["fit"]["theta"]
    below = float(th[ia])
    above = below + float(th[-1])
    return {"knot": float(k), "knot_deg": math.degrees(k), "t": float(test["t"]),
            "estimate": float(th[-1]), "std_error": float(test["std_error"]),
            "slope_below": below, "slope_above": above,
            "ratio": above / below if below != 0 else math.inf,
            "ar_order": test["ar_order"], "lag": test["lag"]}


def _bins(alpha, width_deg):
    a = np.degrees(alpha)
    lo = math.floor(a.min() / width_deg) * width_deg
    nb = max(1, int(math.ceil((a.max() - lo) / width_deg + 1e-9)))
    edges = lo + width_deg * np.arange(nb + 1)
    which = np.clip(np.searchsorted(edges, a, side="right") - 1, 0, nb - 1)
    return edges, which


def _local_slopes(alpha, cl, up, cfg):
    edges, which = _bins(alpha, cfg.bin_deg)
    out = []
    for b in range(edges.size - 1):
        sel = up & (which == b)
        n = int(sel.sum())
        if n < cfg.min_bin_samples or np.ptp(alpha[sel]) <= 0:
            continue
        A = np.column_stack([np.ones(n), alpha[sel]])
        slope = float(np.linalg.lstsq(A, cl[sel], rcond=None)[0][1])
        out.append({"alpha_lo_deg": float(edges[b]), "alpha_hi_deg": float(edges[b + 1]),
                    "n": n, "slope": slope})
    return out


def _hysteresis(alpha, alphadot, r, knot, segments, cfg):
    """Wald test of the down-stroke rate per alpha bin near and above the knot, beside a static
    piecewise-linear function of alpha and a rate term symmetric in the strokes (module
    docstring, 1b)."""
    edges, which = _bins(alpha, cfg.bin_deg)
    down = alphadot < 0
    rate_down = np.minimum(alphadot, 0.0)
    cols, down_cols, rows = [], [], []
    lo_deg = math.degrees(knot) - cfg.hysteresis_span_deg
    for b in range(edges.size - 1):
        inb = which == b
        if inb.sum() < cfg.min_bin_samples:
            continue
        c = 0.5 * (edges[b] + edges[b + 1]) * _D
        cols.append(inb.astype(float))
        if np.ptp(alpha[inb]) > 0:
            cols.append(inb * (alpha - c))
        n_dn, n_up = int((inb & down).sum()), int((inb & ~down).sum())
        if edges[b + 1] > lo_deg and min(n_dn, n_up) >= cfg.min_bin_samples:
            cols.append(inb * alphadot)
            down_cols.append(inb * rate_down)
            rows.append({"alpha_lo_deg": float(edges[b]), "alpha_hi_deg": float(edges[b + 1]),
                         "n_up": n_up, "n_down": n_dn})
    if not down_cols:
        return None
    A = np.column_stack(cols + down_cols)
    m = len(down_cols)
    fit = prewhitened_fit(A, r, segments, max_order=cfg.ar_order)
    g = fit["theta"][-m:]
    C = fit["cov"][-m:, -m:]
    try:
        chi2 = float(g @ np.linalg.solve(C, g))
    except np.linalg.LinAlgError:
        chi2 = float(g @ np.linalg.pinv(C) @ g)
    se = np.sqrt(np.maximum(np.diag(C), 0.0))
    for row, gi, si in zip(rows, g, se):
        row["down_minus_up_slope"] = float(gi)  # d(residual)/d(alphadot), down minus up
        row["std_error"] = float(si)
    return {"chi2": chi2, "dof": m, "p": float(scipy.stats.chi2.sf(chi2, m)), "bins": rows,
            "ar_order": int(len(fit["ar"])), "lag": int(fit["lag"])}


def separation_evidence(flight, baseline=None, *, config: SeparationConfig = SeparationConfig()
                        ) -> SeparationEvidence:
    """The evidence test (module docstring, step 1) on ``flight`` (see
    :func:`separation_effect` for the arguments)."""
    cfg = config
    model, residuals = _baseline_parts(flight, baseline, cfg)
    return _evidence(flight, model, residuals, cfg)


def _evidence(flight, model, residuals, cfg):
    alpha = np.asarray(flight["alpha"], float)
    alphadot = _alphadot(flight)
    down = alphadot < 0
    collapse = _collapse(flight, model, cfg)
    slopes = _local_slopes(alpha, np.asarray(flight["CL"], float), ~down, cfg)
    hyst, reasons = {}, []
    if collapse is None:
        reasons.append("alpha does not vary enough to place a knot")
        return SeparationEvidence(False, None, slopes, {}, reasons, alphadot)
    for c in model:
        hyst[c] = _hysteresis(alpha, alphadot, residuals[c], collapse["knot"], flight.segments,
                              cfg)
    ok_t = abs(collapse["t"]) >= cfg.t_min and collapse["estimate"] < 0
    ok_r = collapse["ratio"] <= cfg.collapse_ratio
    h = hyst.get("CL")
    ok_h = h is not None and h["p"] < cfg.hysteresis_alpha
    reasons.append(
        f"lift-curve slope beyond alpha = {collapse['knot_deg']:.1f} deg: "
        f"{collapse['slope_above']:.3g} /rad against {collapse['slope_below']:.3g} below "
        f"(ratio {collapse['ratio']:.2f}, limit {cfg.collapse_ratio:g}; t = {collapse['t']:.1f},"
        f" threshold {cfg.t_min:g})")
    if h is None:
        reasons.append("no alpha bin near the knot holds both up- and down-stroke samples: "
                       "the hysteresis cannot be tested")
    else:
        reasons.append(f"CL residual's response to alphadot, down- minus up-stroke at the same "
                       f"alpha, {h['dof']} bins "
                       f"from {h['bins'][0]['alpha_lo_deg']:.0f} deg: chi2 = {h['chi2']:.1f}, "
                       f"p = {h['p']:.2g} (level {cfg.hysteresis_alpha:g})")
    fires = ok_t and ok_r and (ok_h or not cfg.require_hysteresis)
    return SeparationEvidence(bool(fires), collapse, slopes, hyst, reasons, alphadot)


# --- 2. estimate --------------------------------------------------------------------------


def _regressor(c, alpha, X, sqrtX):
    return separation_increment(c, 1.0, X, sqrtX, alpha)


def _projection(phi, alpha, alphadot, designs, ys, mask=None):
    """Concentrated cost sum_c n ln(SSE_c / n) at phi = (alpha_star, a1, tau2) and the linear
    parameters per coefficient (least squares on the samples of ``mask``)."""
    alpha_star, a1, tau2 = phi
    X, sqrtX = kirchhoff_point(separation_argument(alpha, alphadot, tau2, np), alpha_star, a1,
                               np)
    cost, thetas = 0.0, {}
    for c, A in designs.items():
        M = np.column_stack([A, _regressor(c, alpha, X, sqrtX)])
        y = ys[c]
        if mask is not None:
            M, y = M[mask], y[mask]
        th, *_ = np.linalg.lstsq(M, y, rcond=None)
        r = y - M @ th
        n = r.shape[0]
        cost += n * math.log(max(float(r @ r) / n, 1e-300))
        thetas[c] = th
    return cost, thetas


def _start(alpha, alphadot, designs, ys, knot, cfg, mask=None, x0=None):
    """Grid (or ``x0``) then Nelder-Mead on (alpha_star, ln a1, tau2)."""
    def f(z):
        if z[2] < 0:
            return 1e300
        return _projection((z[0], math.exp(z[1]), z[2]), alpha, alphadot, designs, ys, mask)[0]

    if x0 is None:
        best = None
        span = cfg.grid_span_deg * _D
        for a_s in np.arange(knot - span, knot + span + 1e-12, cfg.grid_step_deg * _D):
            for a1 in cfg.a1_grid:
                for t2 in cfg.tau2_grid:
                    v = f((a_s, math.log(a1), t2))
                    if best is None or v < best[0]:
                        best = (v, (a_s, math.log(a1), t2))
        z0 = np.asarray(best[1])
    else:
        z0 = np.asarray([x0[0], math.log(x0[1]), x0[2]])
    r = scipy.optimize.minimize(f, z0, method="Nelder-Mead",
                                options={"xatol": 1e-5, "fatol": 1e-6, "maxiter": 600})
    z = r.x
    return (float(z[0]), float(math.exp(z[1])), float(max(z[2], 0.0)))


def _oem_data(flight, alphadot, model, cands, x0_fn=None):
    from ..oem import oem_data

    ch = flight.channels
    alpha = np.asarray(flight["alpha"], float)
    zs, us, x0s, ts = [], [], [], []
    U = np.column_stack([alpha, alphadot] + [design_matrix(model[c], ch) for c in cands])
    Z = np.column_stack([np.asarray(flight[c], float) for c in cands])
    for a, b in segment_bounds(flight.n_samples, flight.segments):
        zs.append(Z[a:b])
        us.append(U[a:b])
        x0s.append(np.zeros(0) if x0_fn is None else np.asarray([x0_fn(a)]))
        ts.append(flight.t[a:b])
    return oem_data(zs, us, flight.dt, x0s, ts)


def _colored_bounds(model, data, res, segments, cfg):
    from ..oem import oem

    lag = max(1, max(andrews_lag(np.concatenate([r[:, j] for r in res.residuals]), segments)
                     for j in range(res.residuals[0].shape[1])))
    col = oem(model, data, start={k: res.estimates[k] for k in model.params}, max_iter=0,
              colored="newey-west", max_lag=int(lag))
    return col.crb_colored, int(lag)


def separation_cv(flight, model, phi, alphadot=None, *, config: SeparationConfig =
                  SeparationConfig()) -> dict:
    """hv-block cross-validation sums of squares {c: {baseline, separation}}: blocks of
    ``cv_block_s`` within segments, each predicted by fits on the samples outside it and
    outside ``cv_gap_s`` either side; the separation's alpha_star, a1, tau2 re-estimated per
    fold (Nelder-Mead from ``phi``), its linear parts and the baseline by least squares."""
    cfg = config
    alpha = np.asarray(flight["alpha"], float)
    alphadot = _alphadot(flight) if alphadot is None else alphadot
    designs = {c: design_matrix(model[c], flight.channels) for c in model}
    ys = {c: np.asarray(flight[c], float) for c in model}
    n = alpha.shape[0]
    block = max(5, int(round(cfg.cv_block_s / flight.dt)))
    gap = max(0, int(round(cfg.cv_gap_s / flight.dt)))
    out = {c: {"baseline": 0.0, "separation": 0.0} for c in model}
    for s0, s1 in segment_bounds(n, flight.segments):
        m = s1 - s0
        nb = max(1, m // block)
        edges = [s0 + (i * m) // nb for i in range(nb)] + [s1]
        for b0, b1 in zip(edges[:-1], edges[1:]):
            train = np.ones(n, bool)
            train[max(s0, b0 - gap):min(s1, b1 + gap)] = False
            test = np.zeros(n, bool)
            test[b0:b1] = True
            ph = _start(alpha, alphadot, designs, ys, phi[0], cfg, train, x0=phi)
            _, th = _projection(ph, alpha, alphadot, designs, ys, train)
            X, sqrtX = kirchhoff_point(separation_argument(alpha[test], alphadot[test], ph[2], np),
                                       ph[0], ph[1], np)
            for c in model:
                A = designs[c]
                tb = np.linalg.lstsq(A[train], ys[c][train], rcond=None)[0]
                rb = ys[c][test] - A[test] @ tb
                M = np.column_stack([A[test], _regressor(c, alpha[test], X, sqrtX)])
                rs = ys[c][test] - M @ th[c]
                out[c]["baseline"] += float(rb @ rb)
                out[c]["separation"] += float(rs @ rs)
    return out


def separation_effect(flight, baseline=None, *, config: SeparationConfig = SeparationConfig(),
                      evidence: SeparationEvidence | None = None) -> SeparationEffect | None:
    """Flow separation as a candidate effect of ``flight`` (module docstring): the evidence,
    the output-error estimate and the test; None when the evidence does not fire or CL fails
    the test.

    ``flight``: a :class:`~aeroderiv_jax.flight.FlightData` with t, segments, alpha (rad, at
    the CG) and CL, plus Cm, CD (used when present and named in ``config.coefficients``) and
    the channels of the baseline terms (qstar, de for the default Cm baseline). alphadot is
    the 8-point derivative of alpha per segment (:func:`aeroderiv_jax.flight.differentiate`).
    ``baseline``: the workflow's step-1 record (a :class:`~aeroderiv_jax.discover.Baseline` or
    its :class:`~aeroderiv_jax.discover.Fit`: its terms are the attached-flow model, refitted
    here, and its residuals feed the evidence), a model {coefficient: [Term]}, or None (the
    linear baseline, CL(alpha), Cm(alpha, q*, de), CD = a polar in alpha). A coefficient the
    baseline lacks gets those defaults. ``evidence``: a precomputed
    :func:`separation_evidence` (else computed here).
    """
    from ..oem import likelihood_ratio, oem
    from ..oem._stall import separation_model
    from ..train import Status

    cfg = config
    model, residuals = _baseline_parts(flight, baseline, cfg)
    ev = _evidence(flight, model, residuals, cfg) if evidence is None else evidence
    if not (ev.fires or cfg.force) or ev.collapse is None:
        return None
    cands = tuple(model)
    alpha = np.asarray(flight["alpha"], float)
    alphadot = ev.alphadot
    ch = flight.channels
    designs = {c: design_matrix(model[c], ch) for c in cands}
    ys = {c: np.asarray(flight[c], float) for c in cands}
    phi = _start(alpha, alphadot, designs, ys, ev.collapse["knot"], cfg)
    _, thetas = _projection(phi, alpha, alphadot, designs, ys)
    regs = {c: tuple(term_name(c, t) for t in model[c]) for c in cands}
    start = {"alpha_star": phi[0], "a1": phi[1], "tau2": phi[2]}
    for c in cands:
        start.update(dict(zip(regs[c], thetas[c][:-1])))
        start[f"{c}_separation"] = float(thetas[c][-1])
    m_static = separation_model(regs, start=start)
    data = _oem_data(flight, alphadot, model, cands)
    res = oem(m_static, data, max_iter=cfg.max_iter)
    lr, kept, kept_model, kept_data = None, res, m_static, data
    if cfg.lag:
        est = res.estimates

        def x0_fn(a):  # the quasi-steady point at the segment's first sample
            return float(kirchhoff_point(separation_argument(alpha[a], alphadot[a], est["tau2"], np),
                                         est["alpha_star"], est["a1"], np)[0])

        m_lag = separation_model(regs, lag=True, start={k: est[k] for k in m_static.params})
        data_lag = _oem_data(flight, alphadot, model, cands, x0_fn)
        res_lag = oem(m_lag, data_lag, max_iter=cfg.max_iter)
        if int(res_lag.status) == int(Status.CONVERGED) and res_lag.det_R < res.det_R:
            lr = likelihood_ratio(res, res_lag)
            lr["tau1"] = float(res_lag.estimates["tau1"])
            lr["kept"] = bool(lr["p_value"] < cfg.lag_alpha and res_lag.estimates["tau1"] > 0)
            if lr["kept"]:
                kept, kept_model, kept_data = res_lag, m_lag, data_lag
        else:
            lr = {"kept": False, "status": res_lag.status.name,
                  "note": "the lag model did not converge below the quasi-steady det R"}
    col, max_lag = _colored_bounds(kept_model, kept_data, kept, flight.segments, cfg)
    est = dict(kept.estimates)
    se_w = {k: float(v) for k, v in kept.crb.items()}
    se_c = {k: float(v) for k, v in col.items()}
    for d in (se_w, se_c):
        d.setdefault("tau1", None)
    params = {"alpha_star": est["alpha_star"], "a1": est["a1"], "tau2": est["tau2"],
              "tau1": est.get("tau1", 0.0)}
    resid_all = np.concatenate(kept.residuals, axis=0)
    y_all = np.concatenate(kept.y, axis=0)
    fitted = {c: y_all[:, j] for j, c in enumerate(cands)}
    resid = {c: resid_all[:, j] for j, c in enumerate(cands)}
    gap = {}
    for c in cands:
        before = float(np.sqrt(np.mean(residuals[c] ** 2)))
        after = float(np.sqrt(np.mean(resid[c] ** 2)))
        gap[c] = {"before": before, "after": after, "reduction": 1.0 - after / before}
    cv = separation_cv(flight, model, (params["alpha_star"], params["a1"], params["tau2"]),
                       alphadot, config=cfg)
    tests, acted = {}, []
    for c in cands:
        name = f"{c}_separation"
        a = est[name]
        t = a / se_c[name] if se_c[name] > 0 else math.inf
        tw = a / se_w[name] if se_w[name] > 0 else math.inf
        why = []
        if abs(t) < cfg.t_min:
            why.append(f"|t| = {abs(t):.1f} below {cfg.t_min:g}")
        if not cv[c]["separation"] < cv[c]["baseline"]:
            why.append("no lower cross-validated error than the baseline")
        if gap[c]["reduction"] < cfg.min_gap_reduction:
            why.append(f"the gap falls by {100 * gap[c]['reduction']:.0f}%, less than "
                       f"{100 * cfg.min_gap_reduction:.0f}%")
        if c == "CL" and a <= 0:
            why.append("the lift factor's amplitude is not positive (no lift loss)")
        tests[c] = {"t": float(t), "t_white": float(tw), "passed": not why, "why": why}
        if not why:
            acted.append(c)
    if "CL" not in acted:
        return None
    return SeparationEffect(
        coefficients=tuple(acted), parameters=params,
        amplitudes={c: float(est[f"{c}_separation"]) for c in cands},
        std_errors=se_c, std_errors_white=se_w, estimates=est, gap=gap, cv=cv, tests=tests,
        likelihood_ratio=lr, oem=kept, fitted=fitted, residuals=resid,
        model={c: list(model[c]) for c in cands}, evidence=ev, max_lag=max_lag,
        threshold=cfg.t_min)
