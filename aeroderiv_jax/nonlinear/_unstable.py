"""The PDM on an unstable aircraft: FVSysID's simulated short period (``unStabAC_sim.asc``).

The model (:mod:`aeroderiv_jax.oem._unstable`), states w, q, input de, u0 = 44.5695 m/s:

    wdot = Z_w w + (u0 + Z_q) q + Z_de de,   qdot = M_w w + M_q q + M_de de,
    az   = Z_w w + Z_q q + Z_de de.

The PDM integrates no equations of motion, so an unstable mode cannot make it diverge: it is a
regression of the state derivatives (or of a measured acceleration) on the states and the input.
The state derivatives come from the measured w, q by numerical differentiation, as the project's
coefficient chain differentiates rates (:func:`aeroderiv_jax.flight.coefficients_from_raw`:
Spencer smoothing then the 8-point central difference, ``differentiation="chain"``; or the
8-point difference alone, ``"plain"``). Two sets of network targets (:data:`UNSTABLE_TARGETS`):

* ``"rates"``: (wdot, qdot): Z_w = dwdot/dw, Z_q = dwdot/dq - u0, Z_de = dwdot/dde, M_* = dqdot/d*;
* ``"az"``: (az, qdot): Z_* = daz/d* straight from the measured acceleration, M_* as above.

Each derivative is the network's Jacobian averaged over the samples, per seed; the table gives
the mean over the ok seeds and their spread. Beside it: the equation-error method on the same
targets and regressors (with its Cramer-Rao bound) and the output-error methods of
:data:`aeroderiv_jax.oem.UNSTABLE_METHODS` (with theirs; Z_q fixed at the truth there).
"""

from __future__ import annotations

import os
from typing import NamedTuple

import numpy as np

from .._errors import AeroderivError
from ..fitting import FitConfig, FitResult, fit_flight
from ..flight import FlightData

__all__ = ["UNSTABLE_TARGETS", "UNSTABLE_NAMES", "UNSTABLE_CONFIG", "UnstableEstimate",
           "UnstableTable", "unstable_flight", "pdm_unstable", "eem_unstable", "oem_unstable",
           "unstable_table", "short_period_eigenvalues"]

UNSTABLE_TARGETS = {"rates": ("wdot", "qdot"), "az": ("az", "qdot")}
UNSTABLE_NAMES = ("Z_w", "Z_q", "Z_de", "M_w", "M_q", "M_de")
_INPUTS = ("w", "q", "de")
#: the default networks: one 3 -> 6 -> 1 network per target
UNSTABLE_CONFIG = FitConfig(inputs=_INPUTS, outputs=UNSTABLE_TARGETS["rates"], arch="per_output:6",
                            iterations=3000, seeds=5)


class UnstableEstimate(NamedTuple):
    """One method's estimates on the unstable aircraft.

    method: a label ("PDM (rates)", "EEM (az)", "OEM plain", ...). estimates: name -> value;
    spread: name -> the seed std (PDM) or the Cramer-Rao bound (EEM, OEM), absent where none
    (a fixed parameter); fixed: names held at their truth. eigenvalues: of the estimated
    short-period matrix [[Z_w, u0 + Z_q], [M_w, M_q]], largest real part first. success:
    False where the method itself reports a failed fit (OEM's verdict); note: a few words.
    """

    method: str
    estimates: dict
    spread: dict
    fixed: tuple
    eigenvalues: tuple
    success: bool
    note: str = ""


class UnstableTable(NamedTuple):
    """Every method's estimates beside the truth (:func:`unstable_table`)."""

    names: tuple
    truth: dict
    truth_eigenvalues: tuple
    rows: tuple

    def to_dict(self) -> dict:
        return {"names": list(self.names), "truth": dict(self.truth),
                "truth_eigenvalues": list(self.truth_eigenvalues),
                "rows": [r._asdict() | {"fixed": list(r.fixed), "eigenvalues": list(r.eigenvalues)}
                         for r in self.rows]}

    def errors(self, method: str) -> dict:
        """name -> (estimate - truth) / |truth| of one method, for the names with a truth."""
        row = next((r for r in self.rows if r.method == method), None)
        if row is None:
            raise AeroderivError(f"no method {method!r} (have {', '.join(r.method for r in self.rows)})")
        return {n: (row.estimates[n] - t) / abs(t) for n, t in self.truth.items() if n in row.estimates}

    def markdown(self) -> str:
        """One row per method: estimate (spread) per derivative, the unstable eigenvalue."""
        head = "| method | " + " | ".join(self.names) + " | eigenvalues | ok |"
        lines = [head, "|---|" + "---:|" * len(self.names) + "---|:---:|"]
        tr = [f"{self.truth[n]:.4f}" if n in self.truth else "—" for n in self.names]
        ev = ", ".join(f"{e:+.3f}" for e in self.truth_eigenvalues)
        lines.append("| **truth** | " + " | ".join(tr) + f" | {ev} | |")
        for r in self.rows:
            cells = []
            for n in self.names:
                v = r.estimates.get(n)
                if v is None:
                    cells.append("—")
                elif n in r.fixed:
                    cells.append(f"{v:.4f} (fixed)")
                elif n in r.spread:
                    cells.append(f"{v:.4f} ({r.spread[n]:.1e})")
                else:
                    cells.append(f"{v:.4f}")
            ev = ", ".join(f"{e:+.3f}" for e in r.eigenvalues)
            lines.append(f"| {r.method} | " + " | ".join(cells) + f" | {ev} | {'yes' if r.success else 'no'} |")
        return "\n".join(lines)


def short_period_eigenvalues(est: dict, u0: float | None = None) -> tuple:
    """Eigenvalues of [[Z_w, u0 + Z_q], [M_w, M_q]] (real parts, largest first; complex pairs
    give their real part twice)."""
    from ..oem._unstable import UNSTABLE_U0

    u0 = UNSTABLE_U0 if u0 is None else u0
    A = np.array([[est["Z_w"], u0 + est["Z_q"]], [est["M_w"], est["M_q"]]], float)
    return tuple(float(e) for e in np.sort(np.linalg.eigvals(A).real)[::-1])


def unstable_flight(source, *, differentiation: str = "chain") -> FlightData:
    """The record's channels t, w, q, de, az plus wdot, qdot by numerical differentiation of
    the measured w, q (module docstring: ``"chain"`` or ``"plain"``). ``source``: the .asc
    record, a CSV (t, w, q, de, az) or a dict of those arrays."""
    from ..flight import differentiate, spencer_smooth
    from ..oem._unstable import _columns

    if differentiation not in ("chain", "plain"):
        raise AeroderivError(f"unstable_flight: differentiation={differentiation!r}: expected "
                             "'chain' or 'plain'")
    ch, name = _columns(source)
    t = np.asarray(ch["t"], float)
    out = {c: np.asarray(ch[c], float) for c in ("w", "q", "de", "az")}
    for c in ("w", "q"):
        x = spencer_smooth(out[c]) if differentiation == "chain" else out[c]
        out[c + "dot"] = differentiate(x, t)
    label = os.path.basename(name) if isinstance(name, str) else "unstable"
    return FlightData(t, out, (0,), {"differentiation": differentiation}, name=label)


def _derivs_from_jacobian(J, targets) -> dict:
    """name -> value from a Jacobian (targets x (w, q, de)) of one seed, averaged already."""
    from ..oem._unstable import UNSTABLE_U0

    first, second = targets
    if second != "qdot" or first not in ("wdot", "az"):
        raise AeroderivError(f"targets {targets}: expected (wdot, qdot) or (az, qdot)")
    z = {"Z_w": J[0, 0], "Z_q": J[0, 1] - (UNSTABLE_U0 if first == "wdot" else 0.0), "Z_de": J[0, 2]}
    m = {"M_w": J[1, 0], "M_q": J[1, 1], "M_de": J[1, 2]}
    return {k: float(v) for k, v in (z | m).items()}


def _targets(targets) -> tuple:
    if isinstance(targets, str):
        if targets not in UNSTABLE_TARGETS:
            raise AeroderivError(f"targets={targets!r}: expected one of {', '.join(UNSTABLE_TARGETS)}")
        return UNSTABLE_TARGETS[targets]
    return tuple(targets)


def _label(targets) -> str:
    t = _targets(targets)
    return next((k for k, v in UNSTABLE_TARGETS.items() if v == t), ",".join(t))


def pdm_unstable(flight: FlightData, targets="rates", config: FitConfig = UNSTABLE_CONFIG, *,
                 progress: bool = False) -> tuple[UnstableEstimate, FitResult]:
    """The PDM on the unstable aircraft: networks from (w, q, de) to ``targets`` (module
    docstring), the Jacobian averaged over the samples per seed, then over the ok seeds
    (spread: their std, ddof 1). Returns the estimate and the fit."""
    from ..derivs import pdm_seeds

    tg = _targets(targets)
    config = config.replace(inputs=_INPUTS, outputs=tg)
    fit = fit_flight(flight, config, progress=progress)
    ok = np.asarray(fit.ok, bool)
    if not ok.any():
        raise AeroderivError("pdm_unstable: no seed trained successfully")
    J = np.asarray(pdm_seeds(fit.model, fit.X)).mean(axis=1)   # (seeds, targets, inputs)
    per_seed = [_derivs_from_jacobian(J[i], tg) for i in np.flatnonzero(ok)]
    est = {n: float(np.mean([d[n] for d in per_seed])) for n in UNSTABLE_NAMES}
    spread = ({n: float(np.std([d[n] for d in per_seed], ddof=1)) for n in UNSTABLE_NAMES}
              if len(per_seed) > 1 else {})
    note = (f"{int(ok.sum())}/{ok.size} seeds, {config.arch}, {config.iterations} SCG iterations, "
            f"{flight.meta.get('differentiation', '?')} differentiation")
    return UnstableEstimate(f"PDM ({_label(tg)})", est, spread, (), short_period_eigenvalues(est),
                            True, note), fit


def eem_unstable(flight: FlightData, targets="rates") -> UnstableEstimate:
    """The equation-error method on the same targets: least squares on (1, w, q, de), the
    white-noise Cramer-Rao bounds as spread (for Z_q from wdot: the bound of dwdot/dq)."""
    from ..eem import eem

    tg = _targets(targets)
    r = eem(flight, tg, _INPUTS, excitation_reference=None)
    th = np.asarray(r.theta)[:, 1:]
    se = np.asarray(r.std_error)[:, 1:]
    est = _derivs_from_jacobian(th, tg)
    spread = dict(zip(("Z_w", "Z_q", "Z_de", "M_w", "M_q", "M_de"), se.ravel().astype(float)))
    return UnstableEstimate(f"EEM ({_label(tg)})", est, spread, (), short_period_eigenvalues(est),
                            True, f"{flight.meta.get('differentiation', '?')} differentiation")


def oem_unstable(source, methods=None) -> list[UnstableEstimate]:
    """The output-error methods (:data:`aeroderiv_jax.oem.UNSTABLE_METHODS` by default) on the
    record: estimates, Cramer-Rao bounds, Z_q fixed, success = the fit's own verdict."""
    from .. import oem as O

    out = []
    for m in (O.UNSTABLE_METHODS if methods is None else methods):
        res = O.oem(O.unstable_short_period(m), O.unstable_data(source, m))
        est = {n: float(res.estimates[n]) for n in UNSTABLE_NAMES}
        fixed = tuple(n for n in UNSTABLE_NAMES if n not in res.names)
        spread = {n: float(res.crb[n]) for n in UNSTABLE_NAMES if n in res.crb}
        out.append(UnstableEstimate(f"OEM {m}", est, spread, fixed, short_period_eigenvalues(est),
                                    bool(res.success), f"{res.fit_quality} fit, {res.iterations} iterations"))
    return out


def unstable_table(source, *, targets=("rates", "az"), differentiation=("chain",),
                   config: FitConfig = UNSTABLE_CONFIG, oem_methods=None, truth: dict | None = None,
                   progress: bool = False) -> tuple[UnstableTable, dict]:
    """PDM and EEM for each of ``targets`` and each way of ``differentiation`` (a name or a
    sequence of "chain", "plain": :func:`unstable_flight`), then the OEM methods, with the
    simulation's truth (``truth``: name -> value, default FVSysID's :data:`~aeroderiv_jax.oem.
    UNSTABLE_TRUTH`; the closed-loop twin's is :data:`CLOSED_LOOP_TRUTH`). Rows are labelled
    e.g. "PDM (rates, chain)". Returns the table and the PDM fits (row label -> FitResult)."""
    from .. import oem as O

    diffs = (differentiation,) if isinstance(differentiation, str) else tuple(differentiation)
    rows, fits = [], {}
    for d in diffs:
        flight = unstable_flight(source, differentiation=d)
        for tg in targets:
            est, fit = pdm_unstable(flight, tg, config, progress=progress)
            est = est._replace(method=f"PDM ({_label(tg)}, {d})")
            rows.append(est)
            fits[est.method] = fit
        for tg in targets:
            e = eem_unstable(flight, tg)
            rows.append(e._replace(method=f"EEM ({_label(tg)}, {d})"))
    rows += oem_unstable(source, oem_methods)
    truth = dict(O.UNSTABLE_TRUTH if truth is None else truth)
    return UnstableTable(UNSTABLE_NAMES, truth, short_period_eigenvalues(truth), tuple(rows)), fits
