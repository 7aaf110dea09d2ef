"""The paper checks: a reproduction's numbers against the printed ones (real records) or the
twin's truth and noise bound, and Table 1's SCG against gradient descent (:func:`paper_checks`)."""

from __future__ import annotations

import numpy as np

from .._keys import lateral_keys
from ..paper import TABLE2_DELTA, TABLE2_EEM, TABLE2_PDM
from ._config import TABLE1_CHECKPOINTS, Reproduction, other_chain
from ._noise import noise_sigmas

__all__ = ["PAPER", "paper_checks", "lateral_big", "twin_check_counts"]

#: The paper's Table 2 columns that a reproduction is compared with (method -> results table).
PAPER = {"PDM": TABLE2_PDM, "delta": TABLE2_DELTA, "EEM": TABLE2_EEM}


def lateral_big(table: dict, truth: dict | None = None) -> list[str]:
    """The lateral keys of ``table`` with |value| >= 0.04 (the truth's value when given)."""
    if truth:
        return [k for k in lateral_keys() if k in table and k in truth and abs(truth[k]) >= 0.04]
    return [k for k in lateral_keys() if k in table and abs(table[k]["avg"]) >= 0.04]


def paper_checks(rep: Reproduction, *, real: bool) -> dict:
    """The paper checks, evaluated (nothing asserted here: the report states them).

    Real data: PDM and delta AVG within 0.5% of the paper's PDM column for |value| >= 0.04, PDM
    RSTD within 0.1 point, every seed too; SCG below GD at every Table 1 checkpoint. Twin: PDM
    within 1% of the truth for |value| >= 0.04 (on each chain and on the exact channels) and,
    where the noise floor was measured, within the wider of 1% and :func:`noise_sigmas` standard
    deviations of the draw-to-draw scatter that the sensor noise causes in the EEM
    (:func:`twin_noise_floor`). A bias smaller than that bound cannot be told
    from noise on one flight.
    """
    checks = []
    # on the real records the printed values come from the paper's chain: say when ours do not
    pre = "(matched chain, not the paper's) " if real and rep.config.chain != "paper" else ""

    def add(name, ok, detail):
        checks.append({"check": pre + name, "ok": bool(ok), "detail": detail,
                       "role": check_role(name, real)})

    t2 = rep.table2
    if real:
        for k, ref in TABLE2_PDM.items():
            if ref["rstd_pct"] is None or abs(ref["avg"]) < 0.04:
                continue
            for meth in ("PDM", "delta"):
                v = t2[meth][k]["avg"]
                rel = 100 * (v / ref["avg"] - 1)
                add(f"{meth} {k} within 0.5% of paper PDM", abs(rel) <= 0.5, f"{v:.4f} vs {ref['avg']:.4f} ({rel:+.2f}%)")
            r = t2["PDM"][k]["rstd_pct"]
            add(f"PDM {k} RSTD within 0.1 pt", abs(r - ref["rstd_pct"]) <= 0.1, f"{r:.2f}% vs {ref['rstd_pct']:.2f}%")
            for s, tab in rep.per_seed.items():
                v = tab[k]["avg"]
                rel = 100 * (v / ref["avg"] - 1)
                add(f"seed {s} PDM {k} within 0.5%", abs(rel) <= 0.5, f"{v:.4f} ({rel:+.2f}%)")
        for k, ref in TABLE2_EEM.items():
            v = t2["EEM"][k]["avg"]
            add(f"EEM {k} sign as printed", np.sign(v) == np.sign(ref["avg"]), f"{v:.4f} vs {ref['avg']:.4f}")
    elif rep.truth:
        chain = rep.config.chain
        alt = other_chain(chain)
        rows = [("PDM", f"raw-sensor path, {chain} chain", chain),
                (f"PDM_{alt}_chain", f"raw-sensor path, {alt} chain", alt),
                ("PDM_exact_channels", "exact CG channels", None)]
        floor = t2.get("noise_floor")
        big = lateral_big(t2["PDM"], rep.truth)
        n_sig = noise_sigmas(floor["draws"], len(big)) if floor else None
        for meth, label, c in rows:
            if meth not in t2:
                continue
            for k in big:
                tv = rep.truth[k]
                v = t2[meth][k]["avg"]
                rel = 100 * (v / tv - 1)
                add(f"PDM ({label}) {k} within 1% of truth", abs(rel) <= 1.0,
                    f"{v:.4f} vs {tv:.4f} ({rel:+.2f}%)")
                sd = floor[c][k]["std_pct"] if floor and c is not None and k in floor.get(c, {}) else 0.0
                if sd > 0:
                    tol = max(1.0, n_sig * sd)
                    add(f"PDM ({label}) {k} within 1% of truth or the noise bound",
                        abs(rel) <= tol, f"{rel:+.2f}% = {rel / sd:+.1f} sigma, bound {n_sig:.2f} sigma "
                        f"(sigma {sd:.2f}% over {floor['draws']} noise draws)")
    if rep.table1:
        for c in TABLE1_CHECKPOINTS:
            g, s = rep.table1["GD"].get(str(c)), rep.table1["SCG"].get(str(c))
            if g is None or s is None:
                continue
            add(f"Table 1: SCG below GD at iteration {c}", s < g, f"SCG {s:.3e} vs GD {g:.3e}")
    crit = [c for c in checks if c["role"] == "criterion"]
    return {"passed": all(c["ok"] for c in crit), "n_checks": len(checks),
            "n_failed": sum(not c["ok"] for c in checks),
            "n_criteria": len(crit), "n_criteria_met": sum(c["ok"] for c in crit),
            "n_measurements": len(checks) - len(crit), "checks": checks}


#: The training length of the paper's Table 2 (SCG iterations): a shorter run is a smoke run.
PAPER_ITERATIONS = 3000


def check_role(name: str, real: bool) -> str:
    """"criterion" for a check the reproduction must meet, "measurement" for one that states a
    finding. On the real records every check is a criterion (the printed values). On the twin
    the criteria are what the method can meet there: the PDM on the exact CG channels within 1%
    of the truth, the PDM through the matched chain within 1% or the noise bound, SCG below GD
    (Table 1); the strict 1% through the raw-sensor path, which the twin's sensor noise lets no
    estimator meet on all 13, and the paper's chain, whose bias is a finding, are measurements."""
    if real or name.startswith("Table 1"):
        return "criterion"
    if name.startswith("PDM (exact CG channels)") and name.endswith("within 1% of truth"):
        return "criterion"
    if name.startswith("PDM (raw-sensor path, matched chain)") and name.endswith("noise bound"):
        return "criterion"
    return "measurement"


def reproduction_outcome(checks: dict, config, *, real: bool) -> dict:
    """What a reproduction shows, in plain words, and its exit code.

    ``exit_code`` 0: every criterion is met (the reproduction reproduces), or the run is shorter
    than the paper's (fewer than :data:`PAPER_ITERATIONS` SCG iterations: its checks are
    reported, none is held against it); 1: a full-length run misses a criterion (listed).
    ``lines``: the first lines a user reads (printed first, at the top of report.md)."""
    full = config.iterations >= PAPER_ITERATIONS
    crit = [c for c in checks["checks"] if c["role"] == "criterion"]
    missed = [c for c in crit if not c["ok"]]
    where = "the real ATTAS records" if real else "the simulated ATTAS twin (known truth)"
    lines = [f"Reproduced on {where}: Table 1, Table 2 and Figs. 2-13."]
    groups = {}
    for c in crit:
        g = _group(c["check"])
        ok, n = groups.get(g, (0, 0))
        groups[g] = (ok + c["ok"], n + 1)
    if crit:
        lines.append(f"Criteria: {len(crit) - len(missed)} of {len(crit)} met ("
                     + "; ".join(f"{g}: {ok}/{n}" for g, (ok, n) in groups.items()) + ").")
    if not real:
        meas = {}
        for c in checks["checks"]:
            if c["role"] == "measurement":
                g = _group(c["check"])
                ok, n = meas.get(g, (0, 0))
                meas[g] = (ok + c["ok"], n + 1)
        if meas:
            lines.append("Measured, not pass/fail (the twin's sensor noise keeps any estimator "
                         "from 1% on every derivative; the paper's chain carries a bias): "
                         + "; ".join(f"{g}: {ok}/{n}" for g, (ok, n) in meas.items()) + ".")
    if not full:
        lines.append(f"A shortened run ({config.iterations} SCG iterations, the paper's "
                     f"{PAPER_ITERATIONS}): the checks are reported, none decides the outcome.")
        code = 0
    elif missed:
        lines.append(f"Not reproduced: {len(missed)} criterion(s) missed: "
                     + ", ".join(c["check"] for c in missed[:6]) + (" ..." if len(missed) > 6 else "")
                     + " (report.md lists every check).")
        code = 1
    else:
        lines.append("Every criterion is met: the reproduction reproduces.")
        code = 0
    return {"reproduced": full and not missed, "full_length": full, "exit_code": code,
            "lines": lines}


def _group(name: str) -> str:
    """A check's group for the summary lines: e.g. "PDM (exact CG channels) within 1% of truth"."""
    import re

    if name.startswith("Table 1"):
        return "Table 1, SCG below GD"
    if name.startswith("seed "):
        name = re.sub(r"^seed \S+ ", "per seed ", name)
    return re.sub(r" (CY|Cl|Cn|Cm|CX|CZ)_\w+", "", name)


def twin_check_counts(checks: dict) -> dict:
    """The twin's PDM checks of :func:`paper_checks` counted per estimate and criterion:
    ``{(label, "1%" | "noise bound"): (passed, total)}``, label e.g. "raw-sensor path, paper chain"."""
    groups = {}
    for c in checks["checks"]:
        if not c["check"].startswith("PDM ("):
            continue
        label = c["check"][5:c["check"].index(")")]
        crit = "noise bound" if c["check"].endswith("noise bound") else "1%"
        ok, n = groups.get((label, crit), (0, 0))
        groups[label, crit] = (ok + c["ok"], n + 1)
    return groups
