"""A study as JSON: one row per derivative (:func:`study_summary`), everything (:func:`study_json`)."""

from __future__ import annotations

import numpy as np

from .._keys import derivative_key
from ..train import Status
from ._result import StudyResult

__all__ = ["study_summary", "study_json"]


def _f(x):
    x = float(x)
    return x if np.isfinite(x) else None


def study_summary(result: StudyResult) -> list[dict]:
    """One row per derivative (and constant): key; over the seeds AVG, std, RSTD % and the
    percentile band of the seeds' sample averages; the median over seeds of each seed's RSTD
    over the samples; pooled AVG and RSTD %. JSON-serialisable."""
    st = result.stats
    if st is None:
        return []
    m = result.model
    rows = []
    for j, o in enumerate(m.outputs):
        entries = [(derivative_key(o, "0"), st.seed_const_avg[j], st.seed_const_std[j],
                    st.seed_const_rstd[j], st.seed_const_bands[:, j], st.per_seed_const_rstd[:, j],
                    st.pooled_const_avg[j], st.pooled_const_rstd[j])]
        for i, name in enumerate(m.inputs):
            entries.append((derivative_key(o, name), st.seed_avg[j, i], st.seed_std[j, i],
                            st.seed_rstd[j, i], st.seed_bands[:, j, i], st.per_seed_rstd[:, j, i],
                            st.pooled_avg[j, i], st.pooled_rstd[j, i]))
        for key, a, s, r, band, per_seed, pa, pr in entries:
            rows.append({
                "key": key,
                "seeds_avg": _f(a), "seeds_std": _f(s), "seeds_rstd_pct": _f(r),
                "seeds_percentiles": {f"p{q:g}": _f(v) for q, v in zip(st.percentiles, band)},
                "samples_rstd_pct_median": _f(np.median(per_seed)),
                "pooled_avg": _f(pa), "pooled_rstd_pct": _f(pr),
            })
    return rows


def study_json(result: StudyResult) -> dict:
    """Everything a study found, as one JSON-serialisable dict (what ``aeroderiv study`` writes)."""
    def names(a):
        return np.vectorize(lambda c: Status(int(c)).name if int(c) in set(map(int, Status))
                            else f"code {int(c)}", otypes=[object])(a).tolist()

    st = result.stats
    return {
        "config": result.config.to_dict(),
        "layout": result.layout,
        "sizes": list(result.sizes),
        "n_seeds": result.n_seeds,
        "n_ok": int(result.ok.sum()),
        "n_devices": result.n_devices,
        "block": result.block,
        "interrupted": result.interrupted,
        "seeds": [
            {"seed": int(i), "ok": bool(result.ok[i]), "status": names(result.status[i]),
             "final_cost": np.asarray(result.cost[i]).tolist(),
             "iterations": np.asarray(result.iterations[i]).tolist()}
            for i in range(result.n_seeds)
        ],
        "failures": result.failures,
        "message": result.message,
        "compile_seconds": result.compile_seconds,
        "run_seconds": result.run_seconds,
        "summary": study_summary(result),
        "tables": st.tables if st is not None else None,
    }
