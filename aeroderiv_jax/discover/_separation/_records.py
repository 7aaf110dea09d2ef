"""The records of a flow-separation candidate: its settings, the evidence, the estimate and
its report entries (the package docstring describes the steps)."""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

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
