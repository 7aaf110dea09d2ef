"""The result files of a multi-seed study: study.json, study.md, the figures, model.npz and,
with the higher-order terms, higher_order.json and higher_order_terms.png.

:func:`study_results` assembles the records, :func:`write_study_results` writes them
atomically; ``aeroderiv study`` is these two calls after training, so a notebook gets the same
files. study.json is :func:`aeroderiv_jax.study.study_json` with ``provenance`` and ``flight``;
study.md the statistics over seeds, over samples and pooled (Eq. 25's RSTD) as a Markdown table.
"""

from __future__ import annotations

import os
import warnings
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["study_markdown", "study_provenance", "study_results", "write_study_results"]


def study_markdown(res, rows: list[dict], name: str) -> str:
    """study.md: the run (seeds, architecture, method, devices), the failed seeds, and one row
    per derivative of ``rows`` (:func:`aeroderiv_jax.study.study_summary`)."""
    from ..train import status_message

    lines = [f"# Multi-seed study of {name}", "",
             f"{res.n_seeds} seeds of `{res.config.arch}` ({res.layout}, sizes {list(res.sizes)}), "
             f"{res.config.method} for {res.config.iterations} iterations, {res.config.dtype}, on "
             f"{res.n_devices} device(s), block {res.block}: {int(res.ok.sum())} ok, "
             f"{len(res.failures)} failed ({status_message(res.status)}).", ""]
    if res.failures:
        lines += ["Failed seeds (left out of the statistics):", ""]
        lines += [f"- seed {f['seed']}: {f['status']} in {', '.join(f['networks'])}: {f['message']}"
                  for f in res.failures]
        lines.append("")
    if not rows:
        return "\n".join(lines) + "No seed is ok: no statistics.\n"
    qs = list(rows[0]["seeds_percentiles"])
    lines += ["Over the seeds: AVG, std and RSTD of the seeds' sample averages, and their percentiles. "
              "Over the samples: the median over seeds of each seed's RSTD (Eq. 25). Pooled: seeds "
              "and samples together.", "",
              "| derivative | AVG (seeds) | std (seeds) | RSTD % (seeds) | " + " | ".join(qs)
              + " | RSTD % (samples, median) | RSTD % (pooled) |",
              "|---|---:|---:|---:|" + "---:|" * len(qs) + "---:|---:|"]

    def g(x, fmt="{:.4g}"):
        return "-" if x is None else fmt.format(x)

    for r in rows:
        lines.append(f"| {r['key']} | {g(r['seeds_avg'])} | {g(r['seeds_std'])} | "
                     f"{g(r['seeds_rstd_pct'], '{:.2f}')} | "
                     + " | ".join(g(r["seeds_percentiles"][q]) for q in qs)
                     + f" | {g(r['samples_rstd_pct_median'], '{:.2f}')} | {g(r['pooled_rstd_pct'], '{:.2f}')} |")
    return "\n".join(lines) + "\n"


def study_provenance(res, *, seed: int | None = None, source: str | None = None) -> dict:
    """The provenance record of a study: its configuration with the number of seeds and the base
    ``seed`` (None when unknown), the flight file ``source`` (with its checksum) if any."""
    from .._io import provenance

    return provenance(config=res.config.to_dict() | {"seeds": res.n_seeds, "seed": seed},
                      inputs=[source] if source else [], seeds=list(range(res.n_seeds)))


def _higher_order(res, prov: dict) -> dict:
    from ..explore import RankOneHessianWarning, term_consistency, terms_table

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", RankOneHessianWarning)
        ts = term_consistency(res.model, res.X, res.Y, ok=res.ok)
    rank_one = any(issubclass(w.category, RankOneHessianWarning) for w in caught)
    return {"order": 2, "max_rstd_pct": ts.max_rstd_pct, "rank_one_hessians": rank_one,
            "terms": terms_table(ts), "provenance": prov}, ts


def study_results(res, *, source: str | None = None, provenance: dict | None = None,
                  higher_order: bool = False, t=None) -> dict[str, Any]:
    """The records of a study's result files, keyed by file name.

    ``res``: a :class:`~aeroderiv_jax.study.StudyResult`; ``source``: the flight file (recorded
    in study.json, names study.md); ``provenance`` (default :func:`study_provenance`).
    Returns ``study.json`` (dict), ``study.md`` (str), the matplotlib figures ``costs.png`` and,
    when a seed is ok, ``seed_spread.png`` and ``seed_bands.png``; with ``higher_order`` (and a
    seed ok) also ``higher_order.json`` (the second-order terms ranked by size and consistency
    over seeds; ``rank_one_hessians`` true for a network with one neuron in its first hidden
    layer) and ``higher_order_terms.png``. ``t``: the flight's time (s), the x axis of
    seed_bands.png (default: the sample number).
    """
    from ..study import fig_seed_bands, fig_seed_spread, fig_study_costs, study_json

    prov = study_provenance(res, source=source) if provenance is None else provenance
    name = Path(source).name if source else "the data"
    doc = study_json(res) | {"provenance": prov, "flight": None if source is None else str(source)}
    records: dict[str, Any] = {
        "study.json": doc,
        "study.md": study_markdown(res, doc["summary"], name),
        "costs.png": fig_study_costs(res),
    }
    if res.stats is not None:
        cfg = res.config
        pairs = [(o, i) for o in cfg.outputs for i in cfg.inputs]  # every derivative, one panel each
        records["seed_spread.png"] = fig_seed_spread(res)
        records["seed_bands.png"] = fig_seed_bands(res, t, pairs=pairs)
        if higher_order:
            from ..explore import fig_terms

            records["higher_order.json"], ts = _higher_order(res, prov)
            records["higher_order_terms.png"] = fig_terms(ts)
    return records


def _write(path: Path, record) -> Path:
    from .._io import atomic_savefig, atomic_write_json, atomic_write_text

    if path.suffix == ".json":
        return atomic_write_json(path, record)
    if path.suffix == ".md":
        return atomic_write_text(path, record)
    return atomic_savefig(record, path)  # a matplotlib Figure: no pyplot state to close


def write_study_results(res, out_dir: str | os.PathLike, *, source: str | None = None,
                        provenance: dict | None = None, higher_order: bool = False,
                        records: dict | None = None, t=None) -> list[Path]:
    """Write the records of :func:`study_results` (computed here unless ``records`` is given)
    and the trained multi-seed model, model.npz, into ``out_dir``, each file atomically
    (``t``: the flight's time in s, the x axis of seed_bands.png).

    Returns the paths: study.json, study.md, costs.png, model.npz, then those present of
    seed_spread.png, seed_bands.png, higher_order.json, higher_order_terms.png.
    """
    from .._store import save_model

    if records is None:
        records = study_results(res, source=source, provenance=provenance, higher_order=higher_order, t=t)
    out = Path(out_dir)
    prov = records["study.json"]["provenance"]
    order = ["study.json", "study.md", "costs.png", "model.npz"]
    order += [n for n in records if n not in order]
    paths = []
    for name in order:
        if name == "model.npz":
            paths.append(save_model(
                out / name, res.model,
                training={"method": res.config.method, "iterations": np.asarray(res.iterations).tolist(),
                          "status": np.asarray(res.status).tolist(), "ok": res.ok.tolist(),
                          "final_cost": np.asarray(res.cost).tolist()},
                extra={"provenance": prov}))
        else:
            paths.append(_write(out / name, records[name]))
    return paths
