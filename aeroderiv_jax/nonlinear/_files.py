"""The stall and unstable-aircraft results as files a user keeps: JSON, Markdown, PNG."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .._io import atomic_savefig, atomic_write_json, atomic_write_text, provenance
from ._stall import StallStudy, slope_bins
from ._unstable import UnstableTable

__all__ = ["write_stall_results", "write_unstable_results"]


def write_stall_results(study: StallStudy, out_dir, *, outputs=("CL", "Cm"), width_deg: float = 1.0,
                        inputs=(), label: str = "stall") -> list[Path]:
    """``<label>.json`` (per-bin tables, residual RMS, Kirchhoff parameters, EEM constants,
    network config, provenance), ``<label>.md`` (the tables) and ``<label>_slopes.png``
    (:func:`~aeroderiv_jax.nonlinear.fig_stall_slopes`) in ``out_dir``. ``inputs``: the
    records read, for the provenance's checksums."""
    from ._figures import fig_stall_slopes

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    bins = {o: slope_bins(study.slopes, o, width_deg=width_deg) for o in outputs}
    cfg = study.fit.config.to_dict()
    doc = {
        "kirchhoff_estimates": study.estimates,
        "eem_slope": {o: b.eem for o, b in bins.items()},
        "residual_rms": study.residual_rms,
        "seeds_ok": np.asarray(study.slopes.ok).tolist(),
        "bins": {o: b.rows() for o, b in bins.items()},
        "provenance": provenance(config=cfg, inputs=list(inputs), seeds=cfg.get("seeds")),
    }
    md = [f"# PDM through the stall ({label})", "",
          "Residual RMS per coefficient: " + "; ".join(
              f"{m}: " + ", ".join(f"{c} {v:.4f}" for c, v in d.items()) for m, d in study.residual_rms.items()),
          ""]
    for b in bins.values():
        md += [b.markdown(), ""]
    paths = [atomic_write_json(out / f"{label}.json", doc), atomic_write_text(out / f"{label}.md", "\n".join(md))]
    paths.append(atomic_savefig(fig_stall_slopes(study.slopes, outputs, width_deg=width_deg),
                                out / f"{label}_slopes.png"))
    return paths


def write_unstable_results(table: UnstableTable, out_dir, *, inputs=(), label: str = "unstable",
                           config: dict | None = None) -> list[Path]:
    """``<label>.json``, ``<label>.md`` (the table) and ``<label>.png``
    (:func:`~aeroderiv_jax.nonlinear.fig_unstable`) in ``out_dir``."""
    from ._figures import fig_unstable

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    doc = table.to_dict() | {"provenance": provenance(config=config, inputs=list(inputs))}
    md = "# Unstable aircraft (unStabAC_sim): every method against the truth\n\n" + table.markdown() + "\n"
    return [atomic_write_json(out / f"{label}.json", doc), atomic_write_text(out / f"{label}.md", md),
            atomic_savefig(fig_unstable(table), out / f"{label}.png")]
