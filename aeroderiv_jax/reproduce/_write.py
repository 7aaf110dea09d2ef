"""A reproduction into files: tables (JSON, Markdown), figures (PNG), the model and a summary
(:func:`write_reproduction`). The only part of the reproduction that touches files."""

from __future__ import annotations

from pathlib import Path

from .._io import atomic_savefig, atomic_write_json, atomic_write_text
from .._store import save_model
from ._checks import paper_checks
from ._config import Reproduction
from ._figures import reproduction_figures
from ._markdown import report_markdown, table1_markdown, table2_page

__all__ = ["write_reproduction", "table2_file"]

#: The Table 2 columns of table2.json (one results table each); the ``*_chain`` tables join them.
TABLE2_FILE_COLUMNS = ("PDM", "delta", "EEM", "OEM", "OEM_fit", "neural_OE", "neural_OE_seeds", "neural_OE_fit",
                      "truth", "PDM_exact_channels")


def table2_file(rep: Reproduction) -> dict:
    """The results tables written to table2.json."""
    return {k: v for k, v in rep.table2.items() if k in TABLE2_FILE_COLUMNS or k.endswith("_chain")}


def write_reproduction(rep: Reproduction, out_dir, *, real: bool, provenance: dict, aircraft=None) -> dict:
    """Write tables (JSON, Markdown), figures (PNG), the model and a summary into ``out_dir``;
    returns the summary (also summary.json), whose ``"paper_checks"`` are :func:`paper_checks`."""
    out = Path(out_dir)
    checks = paper_checks(rep, real=real)
    files = []

    def j(name, obj):
        atomic_write_json(out / name, obj)
        files.append(name)

    def m(name, text):
        atomic_write_text(out / name, text)
        files.append(name)

    if rep.table1:
        j("table1.json", {"GD": rep.table1["GD"], "SCG": rep.table1["SCG"]})
        m("table1.md", table1_markdown(rep.table1))
    j("table2.json", table2_file(rep))
    if "noise_floor" in rep.table2:
        j("noise_floor.json", rep.table2["noise_floor"])
    m("table2.md", table2_page(rep, real=real, aircraft=aircraft))
    j("per_seed.json", {"per_seed": rep.per_seed, "spread": rep.seed_spread})
    if rep.joint is not None:
        j("joint.json", rep.joint)
    for name, fig in reproduction_figures(rep).items():
        atomic_savefig(fig, out / name)
        files.append(name)
    save_model(out / "model.npz", rep.model, aircraft=aircraft, training=rep.train_info,
               extra={"provenance": provenance})
    files.append("model.npz")
    summary = {
        "provenance": provenance,
        "config": rep.config.to_dict(),
        "data": {"flight": rep.flight_name, "samples": int(rep.X.shape[0]), "real": real,
                 "moment_ref_length_m": aircraft.lateral_ref_length if aircraft is not None else None},
        "training": rep.train_info,
        "timings": rep.timings,
        "paper_checks": checks,
        "files": sorted(files + ["summary.json", "report.md"]),
    }
    m("report.md", report_markdown(rep, checks, real=real))
    j("summary.json", summary)
    return summary
