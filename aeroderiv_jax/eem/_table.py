"""The EEM results as the project's tables (keys as Table 2's), with the identifiability flags."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from .._keys import derivative_key
from ._fit import EemResult
from ._identifiability import CORRELATION_MAX, EXCITATION_MIN, RSTD_MAX_PCT, flag_codes

__all__ = ["eem_table"]

def eem_table(result: EemResult | Sequence[EemResult]) -> dict:
    """``{"EEM": {"CY_0": {"avg", "std", "rstd_pct", "flags"}, ...}, "R2": {coef: value},
    "identifiability": {...}}``.

    Keys as :func:`aeroderiv_jax._keys.derivative_key` ("CY_beta", "Cl_p", "Cm_q"); several
    results are merged in order. ``flags``: the identifiability criteria the estimate meets
    ("excitation", "rstd", "correlation"; module docstring), empty when none. ``identifiability``:
    the criteria (``criteria``), per regressor its std, reference std and their ratio
    (``regressors``), the correlated pairs (``correlated_pairs``) and, per flagged derivative, the
    messages (``flagged``).
    """
    results = [result] if isinstance(result, EemResult) else list(result)
    table: dict = {"EEM": {}, "R2": {}}
    ident: dict = {
        "criteria": {
            "excitation_min": EXCITATION_MIN,
            "excitation": "regressor std on this flight / its reference std (the paper's ATTAS records)",
            "rstd_max_pct": RSTD_MAX_PCT,
            "correlation_max": CORRELATION_MAX,
        },
        "regressors": {},
        "correlated_pairs": [],
        "flagged": {},
    }
    for res in results:
        for i, coef in enumerate(res.outputs):
            for j, p in enumerate(res.params):
                key = derivative_key(coef, p)
                table["EEM"][key] = {
                    "avg": float(res.theta[i, j]),
                    "std": float(res.std_error[i, j]),
                    "rstd_pct": float(res.rstd_pct[i, j]),
                    "flags": flag_codes(res, key),
                }
                if res.flags and key in res.flags:
                    ident["flagged"][key] = [m for _, m in res.flags[key]]
            table["R2"][coef] = float(res.r2[i])
        if res.regressor_std is not None:
            for j, c in enumerate(res.regressors):
                ratio = float(res.excitation[j])
                ident["regressors"][c] = {
                    "std": float(res.regressor_std[j]),
                    "reference_std": float(res.reference_std[j]) if np.isfinite(ratio) else None,
                    "excitation": ratio if np.isfinite(ratio) else None,
                }
        for a, b, r in res.correlated_pairs:
            if not any(set(e["pair"]) == {a, b} for e in ident["correlated_pairs"]):
                ident["correlated_pairs"].append({"pair": [a, b], "r": r})
    table["identifiability"] = ident
    return table
