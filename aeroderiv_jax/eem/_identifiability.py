"""Identifiability on the flight at hand: which estimates the flight cannot determine (the
criteria are in the package docstring)."""

from __future__ import annotations

from collections.abc import Mapping
from types import MappingProxyType
from typing import TYPE_CHECKING

import numpy as np

from .._errors import AeroderivError
from .._keys import derivative_key

if TYPE_CHECKING:
    from ._fit import EemResult

__all__ = ["EXCITATION_REFERENCE", "EXCITATION_MIN", "RSTD_MAX_PCT", "CORRELATION_MAX", "FLAG_CODES",
           "identifiability", "flag_codes"]

# Standard deviation of each regressor on the paper's ATTAS records (load_paper_flight(): Elv1 +
# Ail1 + Rud1 through the paper's chain; rad, or nondimensional for p*, q*, r*): the excitation of
# flights designed for identification (tests/test_eem_identifiability.py recomputes them).
EXCITATION_REFERENCE = MappingProxyType({
    "alpha": 1.21e-2, "qstar": 2.96e-4, "de": 1.05e-2,
    "beta": 1.64e-2, "pstar": 8.88e-3, "rstar": 2.19e-3, "da": 4.66e-2, "dr": 1.04e-2,
})
EXCITATION_MIN = 1.0 / 3.0  # flag a regressor whose std is below this fraction of the reference
RSTD_MAX_PCT = 50.0  # flag an estimate whose RSTD exceeds this (%)
CORRELATION_MAX = 0.9  # flag a regressor pair correlated above this (absolute value)
FLAG_CODES = {"excitation": "E", "rstd": "R", "correlation": "C"}


def identifiability(X, regressors, outputs, params, rstd_pct, excitation_reference=EXCITATION_REFERENCE,
                    label: str = "eem"):
    """The identifiability flags of a fit (module docstring); NumPy, for the result record.

    X: (N, n_r) regressors; rstd_pct: (outputs, params). Returns (std (n_r,), reference std
    (n_r,), excitation ratio (n_r,), flags {derivative key: ((criterion, message), ...)},
    correlated pairs ((a, b, r), ...)).
    """
    X = np.asarray(X, float)
    regressors, outputs, params = tuple(regressors), tuple(outputs), tuple(params)
    if excitation_reference is not None and not isinstance(excitation_reference, Mapping):
        raise AeroderivError(f"{label}: excitation_reference must be a dict channel -> std or None")
    ref = dict(excitation_reference or {})
    for c, v in ref.items():
        if isinstance(v, bool) or not isinstance(v, (int, float, np.floating)) or not np.isfinite(v) or v <= 0:
            raise AeroderivError(f"{label}: excitation_reference[{c!r}] must be a positive number, got {v!r}")
    std = X.std(axis=0) if X.shape[1] else np.zeros(0)
    ref_std = np.array([float(ref[c]) if c in ref else np.nan for c in regressors])
    ratio = std / ref_std if len(regressors) else np.zeros(0)
    pairs = []
    if X.shape[1] > 1:
        cr = np.corrcoef(X, rowvar=False)
        for i in range(len(regressors)):
            for j in range(i + 1, len(regressors)):
                if abs(cr[i, j]) > CORRELATION_MAX:
                    pairs.append((regressors[i], regressors[j], float(cr[i, j])))
    reg_msgs: dict[str, list[tuple[str, str]]] = {c: [] for c in regressors}
    for j, c in enumerate(regressors):
        if np.isfinite(ratio[j]) and ratio[j] < EXCITATION_MIN:
            reg_msgs[c].append(("excitation", f"{c} barely varies on this flight (std {std[j]:.3g}, "
                                f"{ratio[j]:.2f} of its reference {ref[c]:.3g}; flagged below "
                                f"{EXCITATION_MIN:.2f})"))
    for a, b, r in pairs:
        reg_msgs[a].append(("correlation", f"{a} and {b} correlated (r = {r:+.3f}, |r| > {CORRELATION_MAX:g})"))
        reg_msgs[b].append(("correlation", f"{a} and {b} correlated (r = {r:+.3f}, |r| > {CORRELATION_MAX:g})"))
    flags: dict[str, tuple[str, ...]] = {}
    for i, coef in enumerate(outputs):
        for j, p in enumerate(params):
            msgs = list(reg_msgs.get(p, ())) if p != "0" else []
            v = float(rstd_pct[i, j])
            if not v <= RSTD_MAX_PCT:
                msgs.append(("rstd", f"RSTD {v:.3g}% > {RSTD_MAX_PCT:g}%"))
            if msgs:
                flags[derivative_key(coef, p)] = tuple(msgs)
    return std, ref_std, ratio, flags, tuple(pairs)


def flag_codes(result: "EemResult", key: str) -> list[str]:
    """The criteria met by derivative ``key`` of ``result``: a list of "excitation", "rstd",
    "correlation" (empty when none)."""
    return [code for code, _ in (result.flags or {}).get(key, ())]


