"""The reproduction in Markdown: Table 1, Table 2 (table2.md) and the report (report.md)."""

from __future__ import annotations

from ..report import table2_markdown
from ._checks import PAPER, lateral_big, reproduction_outcome
from ._config import TABLE1_CHECKPOINTS, Reproduction, other_chain
from ._noise import noise_sigmas

__all__ = ["table1_markdown", "table2_body", "table2_page", "chain_sentence", "report_markdown"]

def table2_body(rep: Reproduction, *, real: bool) -> str:
    """Table 2 in the paper's layout: PDM, delta, EEM, OEM (when fitted; and the twin's truth),
    beside the printed values on the real records (the paper has no OEM column)."""
    names = {"PDM": "PDM", "delta": "delta", "EEM": "EEM", "OEM": "OEM", "neural_OE": "neural OE",
             "truth": "truth"}
    tabs = {label: rep.table2[k] for k, label in names.items() if k in rep.table2}
    return table2_markdown(tabs, paper=PAPER if real else None)


def neural_oe_sentence(rep: Reproduction) -> str:
    """What the neural output-error column is, and how its training ended ("" without it)."""
    fit = rep.table2.get("neural_OE_fit")
    if not fit:
        return ""
    n = rep.config.neural_oe_iterations
    drop = ", ".join(f"{a:.3f} -> {b:.3f}" for a, b in zip(fit["start_cost"], fit["cost"]))
    return (f"neural OE: the PDM column's networks trained {n} SCG iterations by output error inside "
            f"`lateral_6dof`'s equations on the {' and '.join(fit['segments'])} manoeuvres "
            f"({fit['samples']} samples; beta, p, r, phi and ay at the accelerometer measured, initial "
            "states estimated, nothing differentiated), then read off by the PDM at the PDM column's "
            "samples (the constants: the networks' prediction less the derivative terms); its RSTD is "
            f"over samples and seeds, as the PDM's. Training: {fit['message']}; "
            f"J per seed {drop}.")


def oem_sentence(rep: Reproduction) -> str:
    """What the OEM column is, and what its fit says about itself ("" without it)."""
    fit = rep.table2.get("OEM_fit")
    if not fit:
        return ""
    return (f"OEM: output error, `lateral_6dof` on the {' and '.join(fit['segments'])} manoeuvres "
            f"({fit['samples']} samples) fitted to the measured states (beta, p, r, phi unsmoothed, ay "
            "where the accelerometer sits; nothing differentiated), initial states "
            "estimated; its RSTD is 100 CRB / |estimate| (the Cramer-Rao bound, white residuals), not an "
            f"RSTD over samples as the PDM's. Fit: {fit['verdict']}.")


def table2_page(rep: Reproduction, *, real: bool, aircraft=None) -> str:
    """table2.md: what was fitted, on which data and chain, then :func:`table2_body`."""
    lref = aircraft.lateral_ref_length if aircraft is not None else None
    head = [
        "# Table 2: lateral-directional derivatives (AVG, RSTD %)",
        "",
        f"Flight: {rep.flight_name}, {rep.X.shape[0]} samples. PDM and delta: {rep.config.seeds} seeds x "
        f"{rep.config.iterations} SCG iterations, one 5-1-13-1 network per coefficient, pooled over seeds "
        "and samples. EEM: least squares with Cramer-Rao bounds.",
        chain_sentence(rep.config.chain, real),
    ]
    if "OEM_fit" in rep.table2:
        head.append(oem_sentence(rep))
    if "neural_OE_fit" in rep.table2:
        head.append(neural_oe_sentence(rep))
    if lref:
        head.append(f"Cl and Cn are referred to {lref} m; p = p b/(2V), r = r b/(2V) with b = {aircraft.span} m.")
    return "\n".join(head) + "\n\n" + table2_body(rep, real=real) + "\n"


def table1_markdown(table1: dict) -> str:
    lines = [
        "# Table 1: training cost (Eq. 15 on the [-0.9, 0.9] scale, summed over the CY, Cl, Cn networks)",
        "",
        "| iteration | gradient descent | SCG | GD / SCG |",
        "|---:|---:|---:|---:|",
    ]
    for c in TABLE1_CHECKPOINTS:
        g, s = table1["GD"].get(str(c)), table1["SCG"].get(str(c))
        if g is None and s is None:
            continue
        ratio = f"{g / s:.1f}" if g and s else "-"
        fmt = lambda v: "-" if v is None else f"{v:.4e}"  # noqa: E731
        lines.append(f"| {c} | {fmt(g)} | {fmt(s)} | {ratio} |")
    lines += [
        "",
        f"GD: {table1.get('GD_status', '')}; SCG: {table1.get('SCG_status', '')}.",
        "The paper prints absolute costs down to 3.4e-7, which these noisy records cannot give with",
        "Eq. 15 on this scale (a faithful run levels off near 3e-5 for Cl, 1.6e-4 for CY and 4.4e-4",
        "for Cn); compare the shape: SCG far below gradient descent at every checkpoint.",
        "",
    ]
    return "\n".join(lines)


def chain_sentence(chain: str, real: bool) -> str:
    if chain == "paper":
        return "Coefficients through the paper's preprocessing chain."
    return ("Coefficients through the matched preprocessing chain (every signal smoothed alike), not the "
            "paper's" + (": the printed values came from the paper's chain, so the comparison with them is "
                         "not expected to hold to 0.5%." if real else "."))



def _chains_markdown(rep: Reproduction) -> list[str]:
    """The derivatives through the two preprocessing chains, side by side."""
    chain, alt = rep.config.chain, other_chain(rep.config.chain)
    t2 = rep.table2
    if f"EEM_{alt}_chain" not in t2:
        return []
    has_pdm = f"PDM_{alt}_chain" in t2
    n_alt = min(rep.config.compare_seeds, rep.config.seeds)
    lines = [
        "## Preprocessing chain",
        "",
        f"The same records through the {alt!r} chain" + (f" (PDM: {n_alt} seed(s))" if has_pdm else "")
        + ". The paper's chain pairs angular accelerations from smoothed rates with unsmoothed rates "
        "and controls; the matched chain smooths every signal once, alike (see `coefficients_from_raw`).",
        "",
    ]
    head = ["key"] + ([f"PDM {chain}", f"PDM {alt}", "change %"] if has_pdm else []) + [f"EEM {chain}", f"EEM {alt}", "change %"]
    lines += ["| " + " | ".join(head) + " |", "|---|" + "---:|" * (len(head) - 1)]
    for k in lateral_big(t2["PDM"]):
        cells = [k]
        pairs = ([("PDM", f"PDM_{alt}_chain")] if has_pdm else []) + [("EEM", f"EEM_{alt}_chain")]
        for m0, m1 in pairs:
            a_, b_ = t2[m0][k]["avg"], t2[m1][k]["avg"]
            cells += [f"{a_:.4f}", f"{b_:.4f}", f"{100 * (b_ / a_ - 1):+.2f}"]
        lines.append("| " + " | ".join(cells) + " |")
    return lines + [""]


def _truth_markdown(rep: Reproduction) -> list[str]:
    """Twin: every estimate's error against the truth, beside the scatter the noise causes."""
    chain, alt = rep.config.chain, other_chain(rep.config.chain)
    t2, truth = rep.table2, rep.truth
    cols = [("PDM", f"PDM {chain}"), (f"PDM_{alt}_chain", f"PDM {alt}"), ("EEM", f"EEM {chain}"),
            (f"EEM_{alt}_chain", f"EEM {alt}"), ("OEM", "OEM"), ("neural_OE", "neural OE"),
            ("PDM_exact_channels", "PDM exact channels")]
    cols = [(m, lab) for m, lab in cols if m in t2]
    pdms = [(m, c) for m, c in (("PDM", chain), (f"PDM_{alt}_chain", alt)) if m in t2]
    floor = t2.get("noise_floor")
    head = ["key", "truth"] + [f"{lab} error %" for _, lab in cols]
    if floor:
        head += [f"sigma % ({c})" for _, c in pdms] + [f"PDM {c} / sigma" for _, c in pdms]
    lines = ["## Against the truth", ""]
    if floor:
        big = lateral_big(t2["PDM"], truth)
        lines += [
            "Error of each estimate against the twin's truth, %. sigma is the draw-to-draw standard "
            f"deviation of the EEM error over {floor['draws']} other draws of the same sensor noise "
            "(`twin_noise_floor`, per chain): the scale of what the noise alone moves an estimate fitted "
            "to one flight. An error of a few sigma is noise; a larger one is bias of the chain or of the "
            f"method. The noise bound of the checks is {noise_sigmas(floor['draws'], len(big)):.2f} sigma "
            "(all 13 derivatives at once, 5% family-wise: `noise_sigmas`).",
            "",
        ]
    else:
        lines += ["Error of each estimate against the twin's truth, %.", ""]
    if "OEM" in t2:
        lines += ["The OEM is fitted to the Ail and Rud manoeuvres only, to the measured states (no "
                  "preprocessing chain); the noise floor's sigma is the EEM's, not the OEM's "
                  "(`python -m benchmarks.oem_twin` measures the OEM's own scatter).", ""]
    lines += ["| " + " | ".join(head) + " |", "|---|" + "---:|" * (len(head) - 1)]
    for k in lateral_big(t2["PDM"], truth):
        err = {m: 100 * (t2[m][k]["avg"] / truth[k] - 1) for m, _ in cols}
        cells = [k, f"{truth[k]:.4f}"] + [f"{err[m]:+.2f}" for m, _ in cols]
        if floor:
            sd = {c: floor.get(c, {}).get(k, {}).get("std_pct", 0.0) for _, c in pdms}
            cells += [f"{sd[c]:.2f}" if sd[c] > 0 else "-" for _, c in pdms]
            cells += [f"{err[m] / sd[c]:+.1f}" if sd[c] > 0 else "-" for m, c in pdms]
        lines.append("| " + " | ".join(cells) + " |")
    return lines + [""]


def _oem_markdown(rep: Reproduction, real: bool) -> list[str]:
    """The OEM column against the PDM and the EEM, in units of the OEM's bound."""
    t2 = rep.table2
    if "OEM" not in t2:
        return []
    fit = t2["OEM_fit"]
    oem = t2["OEM"]
    colored = any("crb_colored" in v for v in oem.values())
    noisy = any("crb_input_noise" in v for v in oem.values())
    lines = ["## Output error (OEM)", "", oem_sentence(rep), "",
             f"Status {fit['status']}, {fit['iterations']} iterations, det R {fit['det_R']:.4e}, "
             f"success: {'yes' if fit['success'] else '**no**'}; "
             f"{rep.timings.get('oem_seconds', float('nan')):.1f} s "
             f"({rep.timings.get('oem_compile_seconds', float('nan')):.1f} s of it compiling). "
             "The OEM is a measurement beside the "
             "paper's columns: no paper check reads it. Differences in units of the OEM's bound"
             + (" (white; the coloured-residual bound beside)" if colored else "")
             + (" and the bound with the inputs' noise (levels estimated from the inputs)" if noisy else "")
             + ":", ""]
    head = ["key", "OEM", "CRB"] + (["CRB coloured"] if colored else []) + (
        ["bound with input noise"] if noisy else []) + [
        "PDM", "(PDM - OEM) / CRB", "EEM", "(EEM - OEM) / CRB"]
    if rep.truth:
        head += ["truth", "(OEM - truth) / CRB"]
    lines += ["| " + " | ".join(head) + " |", "|---|" + "---:|" * (len(head) - 1)]
    for k in lateral_big(t2["PDM"], rep.truth):
        if k not in oem:
            continue
        o, c = oem[k]["avg"], oem[k]["crb"]
        cells = [k, f"{o:.4f}", f"{c:.4f}"] + ([f"{oem[k].get('crb_colored', float('nan')):.4f}"] if colored else [])
        cells += [f"{oem[k].get('crb_input_noise', float('nan')):.4f}"] if noisy else []
        for m in ("PDM", "EEM"):
            v = t2[m][k]["avg"]
            cells += [f"{v:.4f}", f"{(v - o) / c:+.1f}" if c > 0 else "-"]
        if rep.truth:
            cells += [f"{rep.truth[k]:.4f}", f"{(o - rep.truth[k]) / c:+.1f}" if c > 0 else "-"]
        lines.append("| " + " | ".join(cells) + " |")
    if fit["high_correlations"]:
        lines += ["", "Correlations above 0.9: " + ", ".join(f"{a}/{b} {r:+.3f}" for a, b, r in fit["high_correlations"]) + "."]
    return lines + [""]


def _outcome_lines(lines: list[str]) -> list[str]:
    """The outcome at the top of report.md: the first line in bold, the others as a list."""
    return [f"**{lines[0]}**", "", *(f"- {ln}" for ln in lines[1:])]


def report_markdown(rep: Reproduction, checks: dict, *, real: bool) -> str:
    """report.md: the data, Table 2, the chains, the truth (twin), Table 1, the architecture,
    the seeds, every paper check (:func:`paper_checks`) and the timings."""
    acc = checks
    lines = [
        "# Reproduction of 'Neural Partial Differential Method' (DOI 10.2514/1.46053)",
        "",
        *_outcome_lines(reproduction_outcome(acc, rep.config, real=real)["lines"]),
        "",
        f"Data: {'real ATTAS records' if real else 'simulated ATTAS twin (known truth)'} ({rep.flight_name}, "
        f"{rep.X.shape[0]} samples).",
        chain_sentence(rep.config.chain, real),
        "",
        "## Table 2",
        "",
        table2_body(rep, real=real),
        "",
    ]
    lines += _oem_markdown(rep, real)
    lines += _chains_markdown(rep)
    if rep.truth:
        lines += _truth_markdown(rep)
    if rep.table1:
        lines += [table1_markdown(rep.table1).replace("# Table 1", "## Table 1"), ""]
    if rep.joint is not None:
        lines += ["## Architecture", "",
                  "RSTD range (min-max) of each output's derivatives; the paper prints one value per output "
                  "(CY 1.68%, Cl 0.49%, Cn 2.39%).", "",
                  "| output | per-output 5-1-13-1 | joint 5-13-3 |", "|---|---|---|"]
        for o in rep.outputs:
            a, b = rep.train_info["rstd_pattern"][o], rep.joint["rstd_pattern"][o]
            lines.append(f"| {o} | {a['min']:.2f} - {a['max']:.2f} % | {b['min']:.2f} - {b['max']:.2f} % |")
        lines.append("")
    lines += ["## Seeds", "", "| key | min | max | spread % |", "|---|---:|---:|---:|"]
    for k, v in rep.seed_spread.items():
        sp = "-" if v["spread_pct"] is None else f"{v['spread_pct']:.2f}"
        lines.append(f"| {k} | {v['min']:.4f} | {v['max']:.4f} | {sp} |")
    lines += ["", "## Checks", "",
              "A criterion is what the reproduction must meet; a measurement states a finding "
              "(on the twin: how far each estimate lies from the truth, against 1% and against "
              "the noise bound) and fails nothing.", "",
              "| check | role | met | detail |", "|---|---|---|---|"]
    for c in acc["checks"]:
        crit = c.get("role", "criterion") == "criterion"
        met = "yes" if c["ok"] else ("**no**" if crit else "no")
        lines.append(f"| {c['check']} | {c.get('role', 'criterion')} | {met} | {c['detail']} |")
    lines += ["", "## Timings (s)", ""]
    lines += [f"- {k}: {v:.1f}" for k, v in rep.timings.items()]
    return "\n".join(lines) + "\n"
