"""The Markdown report of the discovery workflow (``report.md``): what the flight cannot tell
apart, the checks before the work, the effects named and their form, the gap before and after,
the output-error refit, the confirmation on other flights, the disagreement windows and how a
term is tested.
"""

from __future__ import annotations

import math

from ._records import DiscoverResult

__all__ = ["report_markdown"]


def _fmt(x, digits=4):
    return "n/a" if x is None or (isinstance(x, float) and not math.isfinite(x)) else f"{x:.{digits}g}"


def _oem_lines(o: dict | None, gap: dict) -> list[str]:
    """The output-error refit's section (:mod:`._refit`)."""
    if o is None:
        return []
    L = ["## Output-error refit (every parameter against the measured states)", "",
         o["method"] + ".", ""]
    if o.get("verdict"):
        L.append(f"Fit: {o['verdict']} ({o['iterations']} iterations, det R {o['det_R']:.4g}).")
    if o.get("reason"):
        L.append(f"**{o['reason'][0].upper()}{o['reason'][1:]}.**")
    if o.get("separation_shape"):
        L.append(f"Flow separation's shape (alpha* in rad, a1 in 1/rad, tau2 in s): "
                 f"{o['separation_shape']}.")
    L.append("")
    if o.get("parameters"):
        L.append("| parameter | equation error (std. error) | output error (CRB; coloured) | z |")
        L.append("|---|---|---|---|")
        for p in o["parameters"]:
            ee, oe = p["equation_error"], p["output_error"]
            L.append(f"| {p['name']} | {_fmt(ee['estimate'])} ({_fmt(ee['std_error'], 2)}) | "
                     f"{_fmt(oe['estimate'])} ({_fmt(oe['crb'], 2)}; {_fmt(oe['crb_colored'], 2)}) "
                     f"| {_fmt(p['z'], 3)} |")
        L.append("")
    if o.get("gap"):
        L.append("| channel | baseline | named terms, equation error | named terms, output error |")
        L.append("|---|---|---|---|")
        for k, v in o["gap"].items():
            g = gap.get(k, {})
            L.append(f"| {k} | {_fmt(g.get('before'))} | {_fmt(g.get('after'))} | {_fmt(v)} |")
        L.append("")
    if "windows" in o:
        if o["windows"]:
            L.append("Where the output-error simulation leaves the band that noise and parameter "
                     "bounds explain:")
            L.append("")
            for w in o["windows"]:
                L.append(f"- {w['channel']}: {w['t_start']:.2f}-{w['t_end']:.2f} s (peak "
                         f"{w['peak']:.3g})")
        else:
            L.append("The output-error simulation stays within the band that noise and parameter "
                     "bounds explain.")
        L.append("")
    return L


def _confirm_lines(rows: list | None) -> list[str]:
    if not rows:
        return []
    L = ["## Confirmed on another flight", ""]
    for r in rows:
        L.append(f"- **{r['status']}**: {r['sentence']}")
    L.append("")
    return L


def report_markdown(res: DiscoverResult, report: dict | None = None) -> str:
    """The Markdown report of a :class:`DiscoverResult`."""
    rep = report or res.report()
    effects, gap, notes = res.refit.effects, res.refit.gap, res.refit.notes
    threshold, dis = res.naming.threshold, res.disagreement
    L = [f"# Model discrepancy: {res.flight.name}", ""]
    L.append(f"Coefficients modelled: {', '.join(res.outputs)}; candidate channels: "
             f"{', '.join(res.channels)}.")
    L.append("")
    L.append("## What this flight cannot tell apart")
    L.append("")
    cta = rep.get("cannot_tell_apart") or []
    if cta:
        for row in cta:
            L.append(f"- {row['sentence']}")
    else:
        L.append("Nothing found: no two candidate channels vary together (|r| >= "
                 f"{rep['criteria']['channel_correlation']:g}) and no named term has an alias.")
    L.append("")
    ck = res.checks
    if ck is not None and (ck.excluded or ck.simulation_note or ck.margin):
        L.append("## Checked before the work")
        L.append("")
        if ck.simulation_note:
            L.append(f"- {ck.simulation_note[0].upper()}{ck.simulation_note[1:]}.")
        for x in ck.excluded:
            L.append(f"- {x['reason']}.")
        if ck.margin:
            L.append(f"- {ck.margin_note[0].upper()}{ck.margin_note[1:]}.")
        L.append("")
    L.append("## Effects named")
    L.append("")
    if not effects:
        L.append("No effect is missing: no candidate term passed the test "
                 f"(|t| >= {threshold:.2f}, a lower cross-validation error and a gap at least "
                 f"{100 * rep['criteria']['min_gap_reduction']:g}% smaller).")
    else:
        L.append("Estimate, standard error and t = estimate / standard error from the same fit "
                 "(the test's, named in the covariance column); the least-squares estimate that "
                 "model.json holds is given beside it.")
        L.append("")
        L.append("| name | estimate | std. error | t (threshold) | covariance | gap closed | "
                 "least squares (std. error) | t if residuals were white |")
        L.append("|---|---|---|---|---|---|---|---|")
        for e in effects:
            s = e["statistic"]
            ls = e["least_squares"]
            L.append(f"| {e['name']} | {_fmt(e['estimate'])} | {_fmt(e['std_error'], 2)} | "
                     f"{s['t']:.1f} ({s['threshold']:.2f}) | {e['covariance']} | "
                     f"{100 * e['gap_reduction']:.1f}% | {_fmt(ls['estimate'])} "
                     f"({_fmt(ls['std_error'], 2)}) | {s['t_white']:.1f} |")
        L.append("")
        for e in effects:
            L.append(f"- {e['sentence']}")
        forms = [e for e in effects if e.get("form") and len(e["form"]["scores"]) > 1]
        if forms:
            L.append("")
            L.append("Form of each effect (" + forms[0]["form"]["criterion"] + "):")
            L.append("")
            L.append("| effect | forms compared (BIC above the best) | decided |")
            L.append("|---|---|---|")
            for e in forms:
                sc = ", ".join(f"{z['name']} {z['delta_bic']:+.1f}" for z in e["form"]["scores"])
                L.append(f"| {e['name']} | {sc} | {'yes' if e['form']['decided'] else 'no'} |")
    L.append("")
    sep = rep.get("separation")
    if sep is not None:
        L.append("Flow separation (a candidate where CL is modelled): " + (
            "named; its fixed shape (alpha*, a1, tau1, tau2) is held in the coefficient "
            "model and its amplitudes refitted with the other terms (the output-error "
            "refit below, where the states are simulated, estimates the shape of a "
            "quasi-steady one too)." if sep.get("named") else
            f"not named: {sep.get('reason')}."))
        L.append("")
    L.append("## Gap (RMS of measured minus model) before and after")
    L.append("")
    L.append("| channel | before | after | change |")
    L.append("|---|---|---|---|")
    for k, g in gap.items():
        if g["before"] is None or g["after"] is None:
            L.append(f"| {k} | {_fmt(g['before'])} | {_fmt(g['after'])} | diverged |")
            continue
        ch = (1 - g["after"] / g["before"]) if g["before"] > 0 else 0.0
        L.append(f"| {k} | {g['before']:.4g} | {g['after']:.4g} | {-100 * ch:+.0f}% |")
    L.append("")
    for n in notes:
        L.append(f"Note: {n}.")
    if notes:
        L.append("")
    L += _oem_lines(rep.get("oem"), gap)
    L += _confirm_lines(rep.get("confirmation"))
    L.append("## Where the baseline disagrees with the measurement")
    L.append("")
    if dis.windows:
        L.append("| channel | t start (s) | t end (s) | peak statistic |")
        L.append("|---|---|---|---|")
        for w in dis.windows:
            L.append(f"| {w['channel']} | {w['t_start']:.2f} | {w['t_end']:.2f} | {w['peak']:.3g} |")
    else:
        L.append("Nowhere beyond what the noise explains.")
    L.append("")
    L.append(f"Windows after adding the effects: {len(dis.windows_after)}.")
    L.append("")
    L.append("Statistic per channel:")
    L.append("")
    for k, v in dis.statistics.items():
        L.append(f"- {k}: {v['statistic']}; threshold {v['threshold']:.3g} at family-wise "
                 f"level {v['alpha']} over {v['window_s']:.2f} s windows "
                 f"(largest: before {_fmt(v['max_before'], 3)}, after {_fmt(v['max_after'], 3)}).")
    L.append("")
    L.append("## How a term is tested")
    L.append("")
    L.append(rep["threshold"]["statistic"] + ". Threshold |t| >= "
             f"{threshold:.2f} (max(t_min = {res.config.t_min}, Bonferroni at alpha = "
             f"{res.config.alpha})).")
    L.append("")
    L.append("| coefficient | candidate | network score | t | t white | AR order | HAC lag | "
             "gap closed | named |")
    L.append("|---|---|---|---|---|---|---|---|---|")
    for c in res.naming.candidates:
        named = "yes" if c["accepted"] else ("dropped: " + c["dropped"] if c.get("dropped") else "")
        L.append(f"| {c['coefficient']} | {c['name']} | {c['score']:.2f} | {c['t']:.2f} | "
                 f"{c['t_white']:.2f} | {c['ar_order']} | {c['hac_lag']} | "
                 f"{100 * c.get('gap_reduction', 0.0):.1f}% | {named} |")
    L.append("")
    return "\n".join(L)
