"""The records of the discovery workflow: its settings, one record per step, and the result.

:func:`aeroderiv_jax.discover.discover` runs four steps (:mod:`._workflow`), each a function
returning one record: :class:`Baseline` (step 1), :class:`Naming` (step 2), :class:`Refit`
(step 3), :class:`Disagreement` (step 4); :class:`DiscoverResult` holds them with the flight.
Rows that go to ``report.json`` as they are (effects, candidates, windows) are JSON-ready dicts.
"""

from __future__ import annotations

import dataclasses
from typing import Any, NamedTuple

import numpy as np
from jaxtyping import Float

from ..flight import FlightData
from ..sim._terms import Term
from ._checks import CHANNEL_CORRELATION, MIN_CHANNEL_SNR, MIN_GAP_REDUCTION
from ._network import FlexibleFit
from ._terms import CANDIDATE_CHANNELS, Model, model_to_json, term_name

__all__ = ["DiscoverConfig", "Fit", "Proposal", "Found", "Baseline", "Naming", "Refit",
           "Disagreement", "DiscoverResult", "TEST_STATISTIC"]

#: a simulation of the states (:func:`aeroderiv_jax.discover.simulate_model`'s dict: the
#: states, "simulated", and with sensitivities "sensitivity" and "parameters")
Simulation = dict[str, Any]

#: what the threshold of the term tests applies to (recorded in report.json)
TEST_STATISTIC = ("t of the term in least squares prewhitened by an AR(p) model of the residuals "
                  "(p by BIC), with a Newey-West covariance of the prewhitened problem (t = the "
                  "GLS estimate / its standard error, both reported); a term is named when "
                  "|t| >= threshold, its least-squares and GLS estimates agree in sign, it lowers "
                  "the hv-block cross-validation error and it lowers the RMS gap of its "
                  f"coefficient by at least {100 * MIN_GAP_REDUCTION:g}%, and still passes the "
                  "t and gap tests in the final model with every named term")


@dataclasses.dataclass(frozen=True)
class DiscoverConfig:
    """Settings of :func:`discover` (recorded in the report)."""

    candidate_channels: tuple[str, ...] = CANDIDATE_CHANNELS
    arch: str = "per_output:10,10"
    iterations: int = 1500
    seeds: int = 3
    seed: int = 0
    max_pairs: int = 6  # channel pairs proposed per coefficient (by Hessian score)
    max_linear: int = 2  # linear terms of absent channels proposed per coefficient
    alpha: float = 0.01  # family-wise level of the term tests (Bonferroni)
    t_min: float = 5.0  # floor of the threshold, calibrated on clean flights
    max_effects: int = 3  # terms added per coefficient at most
    ar_order: int = 8
    cv_block_s: float = 5.0
    cv_gap_s: float = 1.0
    n_knots: int = 40
    window_s: float = 1.0
    window_alpha: float = 0.01
    simulate: bool = True
    substeps: int = 1
    oem: bool = True  # the output-error refit of the model with the named effects (_refit)
    separation: bool = True  # flow separation as a candidate where CL is modelled (_workflow)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


class Fit(NamedTuple):
    """A model fitted by least squares (equation error), per coefficient: the estimates in the
    order of the terms, the residuals, the coloured-residual standard errors and covariance
    (least squares with a Newey-West covariance, Bartlett window, lag ``lags[c]``)."""

    model: Model
    theta: dict[str, Float[np.ndarray, " terms"]]
    residuals: dict[str, Float[np.ndarray, " samples"]]
    std_errors: dict[str, Float[np.ndarray, " terms"]]
    covariance: dict[str, Float[np.ndarray, "terms terms"]]
    lags: dict[str, int] | None = None  # Newey-West lag of each coefficient's covariance

    def estimates(self) -> dict[str, float]:
        """{term name: estimate} over all coefficients."""
        return {term_name(c, t): float(v) for c in self.model
                for t, v in zip(self.model[c], self.theta[c])}

    def rms(self, coefficient: str) -> float:
        return float(np.sqrt(np.mean(self.residuals[coefficient] ** 2)))


class Proposal(NamedTuple):
    """Candidate forms of one channel pair (or one absent channel) and the network's score."""

    pair: tuple[str, ...]
    score: float
    forms: tuple[Term, ...]


class Found(NamedTuple):
    """A term that passed the tests, with what the tests said."""

    coefficient: str
    term: Term
    proposal: Proposal
    test: dict[str, Any]  # term_test's record: t, estimate, std_error, ar_order, lag
    t_white: float
    aliases: list[dict[str, Any]]
    form: dict[str, Any] | None = None  # the form comparison (_forms.compare_forms)
    final: dict[str, Any] | None = None  # its test in the final model (_select.final_statistics)


class Baseline(NamedTuple):
    """Step 1: the starting model fitted, and (with an aircraft) simulated with sensitivities."""

    fit: Fit
    simulation: Simulation | None


class Naming(NamedTuple):
    """Step 2: the flexible network, its proposals, the threshold, the terms found (``model``:
    the baseline plus them) and every candidate tested (``candidates``: report rows)."""

    flexible: FlexibleFit
    proposals: dict[str, list[Proposal]]
    threshold: float
    model: Model
    found: list[Found]
    candidates: list[dict[str, Any]]

    def scores(self) -> dict[str, dict]:
        return {c: {"pairs": [{"pair": list(p.pair), "score": p.score} for p in props]}
                for c, props in self.proposals.items()}


class Refit(NamedTuple):
    """Step 3: the model with the effects refitted and re-simulated; ``effects`` (report rows:
    name, sentence, estimate, std_error, statistic ...), the RMS ``gap`` before and after per
    coefficient and simulated state (None where a simulation diverged) and ``notes``."""

    fit: Fit
    simulation: Simulation | None
    effects: list[dict[str, Any]]
    gap: dict[str, dict[str, float | None]]
    notes: list[str]


class Disagreement(NamedTuple):
    """Step 4: windows where the baseline (``windows``) and the new model (``windows_after``)
    leave what the noise explains, and the statistic of each channel (``statistics``)."""

    windows: list[dict[str, Any]]
    windows_after: list[dict[str, Any]]
    statistics: dict[str, dict[str, Any]]


@dataclasses.dataclass(frozen=True, eq=False)
class DiscoverResult:
    """What :func:`discover` found: the flight, its settings and the four steps' records.
    ``report()`` gives the JSON record of ``report.json``, ``model_json()`` that of
    ``model.json``."""

    flight: FlightData
    outputs: tuple[str, ...]
    channels: tuple[str, ...]
    config: DiscoverConfig
    baseline: Baseline
    naming: Naming
    refit: Refit
    disagreement: Disagreement
    checks: Any = None  # what was checked before any work (_checks.Checks)
    oem: dict | None = None  # the output-error refit (_refit.oem_refit), None when not run
    confirmation: list | None = None  # per effect: confirmed on other flights (_confirm)
    separation: dict | None = None  # the flow-separation candidate (_workflow.find_separation)

    def oem_report(self) -> dict | None:
        """The output-error refit's JSON record (without its arrays)."""
        if self.oem is None:
            return None
        return {k: v for k, v in self.oem.items() if not k.startswith("_")}

    def cannot_tell_apart(self) -> list[dict]:
        """What this flight cannot tell apart, each with what data would separate it: pairs of
        candidate channels that vary together (:func:`._checks.confounded_channels`) and named
        terms with an alias (a candidate whose part orthogonal to the model correlates with
        the term's by |r| >= 0.9). Rows: {kind ("channels" or "alias"), what, correlation,
        sentence, separate_by}."""
        out = []
        for row in (self.checks.confounded if self.checks is not None else []):
            out.append({"kind": "channels", "what": list(row["channels"]),
                        "correlation": row["correlation"], "sentence": row["sentence"],
                        "separate_by": row["separate_by"]})
        for e in self.refit.effects:
            for a in e.get("aliases") or []:
                same = a["channels"] == sorted(e["factors"])
                sep = (f"fly {' and '.join(sorted(e['factors']))} at more amplitudes" if same else
                       f"fly manoeuvres that vary {', '.join(sorted(set(a['channels']) | set(e['factors'])))} "
                       "independently")
                out.append({"kind": "alias", "what": [e["name"], a["name"]],
                            "correlation": a["correlation"],
                            "sentence": (f"{e['name']} cannot be told apart from {a['name']} on this "
                                         f"flight (their parts not explained by the model correlate "
                                         f"by r = {a['correlation']:+.2f}); to separate them, {sep}."),
                            "separate_by": sep})
        return out

    def model_json(self) -> dict:
        fit = self.refit.fit
        se = {term_name(c, t): float(v) for c in fit.model
              for t, v in zip(fit.model[c], fit.std_errors[c])}
        return model_to_json(fit.model, fit.estimates(), se, [e["name"] for e in self.refit.effects])

    def report(self) -> dict:
        d, cfg = self.disagreement, self.config
        return {
            "flight": self.flight.name,
            "outputs": list(self.outputs),
            "channels": list(self.channels),
            "cannot_tell_apart": self.cannot_tell_apart(),
            "effects": self.refit.effects,
            "windows": [{k: w[k] for k in ("channel", "t_start", "t_end")} for w in d.windows],
            "gap": self.refit.gap,
            "oem": self.oem_report(),
            "confirmation": self.confirmation,
            "separation": self.separation,
            "notes": self.refit.notes,
            "threshold": {"t": self.naming.threshold, "alpha": cfg.alpha, "t_min": cfg.t_min,
                          "statistic": TEST_STATISTIC},
            "window_details": d.windows,
            "windows_after": d.windows_after,
            "window_statistics": d.statistics,
            "candidates": self.naming.candidates,
            "scores": self.naming.scores(),
            "baseline": model_to_json(self.baseline.fit.model, self.baseline.fit.estimates()),
            "config": cfg.to_dict(),
            "checks": self.checks.to_dict() if self.checks is not None else None,
            "criteria": {"min_gap_reduction": MIN_GAP_REDUCTION, "min_channel_snr": MIN_CHANNEL_SNR,
                         "channel_correlation": CHANNEL_CORRELATION},
        }
