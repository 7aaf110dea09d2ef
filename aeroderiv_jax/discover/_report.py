"""Report of the discovery workflow: report.json, report.md, model.json and the figures.

Files written by :func:`write_report` into the output directory (each through a temporary file
and a rename):

* ``report.json``: ``cannot_tell_apart`` [{kind, what, correlation, sentence, separate_by}],
  ``effects`` [{coefficient, kind, factors, knot, name, sentence, estimate, std_error,
  covariance (how the standard error is computed; statistic.t = estimate / std_error),
  gap_reduction, least_squares {estimate, std_error, covariance} (the refit model.json holds),
  statistic}], ``checks`` (what was checked before any work), ``windows`` [{channel, t_start, t_end}], ``gap`` {name: {before,
  after}} for every coefficient and simulated state, ``oem`` (the output-error refit,
  :mod:`._refit`: status, verdict, parameters with both estimates and bounds, gap, windows; or
  null), ``confirmation`` [{name, coefficient, status, sentence, flights}] (:mod:`._confirm`),
  and the details (thresholds, candidates,
  network scores, configuration, provenance);
* ``report.md``: the same for a reader, starting with what the flight cannot tell apart;
* ``model.json``: the baseline plus the effects found, per coefficient (readable by
  :func:`read_model`, a starting model of ``discover(terms=...)``);
* ``residuals.png`` (residual before and after, windows shaded), ``derivative_map.png`` (the
  network's PDM derivative against the channel that revealed each effect, with the baseline and
  the new model), ``simulation.png`` (states: measured, simulated before and after).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from .._io import read_json
from ..sim._terms import Term
from ..sim._terms import term as _term
from ._records import DiscoverResult
from ._terms import Model, _order_key, model_from_json, term_name

__all__ = ["read_model", "report_markdown", "figures", "write_report", "term_derivative"]


def read_model(path) -> Model:
    """A model from a ``model.json`` file (or a starting model in its format)."""
    p = Path(path)
    d = read_json(p, "terms")
    return model_from_json(d, source=str(p))


def term_derivative(t: Term, channel: str, channels) -> np.ndarray:
    """d phi / d channel of a term (analytic; the hinge's derivative is 1 beyond the knot)."""
    n = len(next(iter(channels.values())))
    if channel not in t.factor_dict:
        return np.zeros(n)
    knot = t.knot_dict
    out = np.ones(n)
    for ch, p in t.factors:
        x = np.asarray(channels[ch], float)
        if ch in knot:
            h = np.sign(x) * np.maximum(np.abs(x) - knot[ch], 0.0)
            dh = (np.abs(x) > knot[ch]).astype(float)
        else:
            h, dh = x, np.ones(n)
        if ch == channel:
            out = out * (p * h ** (p - 1) * dh if p != 1 else dh)
        else:
            out = out * (h**p)
    return out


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
            "named; its fixed shape (alpha*, a1, tau1, tau2) is held in the model and its "
            "amplitudes refitted with the other terms." if sep.get("named") else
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


def _shade(ax, windows, channel):
    """Shade the windows of ``channel`` on an axis of time in seconds (the windows' own unit);
    the first is labelled for the legend."""
    label = "window beyond the noise"
    for w in windows:
        if w["channel"] == channel:
            ax.axvspan(w["t_start"], w["t_end"], color="tab:red", alpha=0.15, lw=0, label=label)
            label = None


def _time_axis(flight):
    """The flight's time (s) and segment starts, for plots that break their lines between
    segments (a line across the gap between two manoeuvres would be drawn data)."""
    return np.asarray(flight.t, float), tuple(flight.segments)


def fig_residuals(t, residuals_before: dict, residuals_after: dict, outputs, windows, *,
                  segments=(0,), title="Measured minus model (shaded: windows beyond the noise)"):
    """Residual of each coefficient before and after the effects against time (s), the
    disagreement windows (``t_start``/``t_end`` in s) shaded, lines broken at ``segments``."""
    from matplotlib.figure import Figure

    from ..report import break_at, legend_above

    n = len(outputs)
    tb = break_at(t, segments)
    fig = Figure(figsize=(10, 1.9 * n + 0.8), layout="constrained")
    axes = fig.subplots(n, 1, sharex=True, squeeze=False)
    for ax, c in zip(axes[:, 0], outputs):
        ax.plot(tb, break_at(residuals_before[c], segments), color="0.55", lw=0.7, label="baseline")
        ax.plot(tb, break_at(residuals_after[c], segments), color="tab:blue", lw=0.7, label="with the effects")
        _shade(ax, windows, c)  # drawn below the lines all the same (a patch's zorder)
        ax.set_ylabel(f"{c} residual")
        ax.grid(alpha=0.3)
    legend_above(fig)
    axes[0, 0].set_title(title)
    axes[-1, 0].set_xlabel("time (s)")
    return fig


def _angle(ch: str) -> bool:
    return ch in ("alpha", "beta", "da", "de", "dr")


def fig_derivative_map(panels, data: dict, *, ncols: int = 3):
    """The network's PDM derivative against the channel that revealed each effect, with the
    baseline's and the new model's derivative: one panel per entry of ``panels``, at most
    ``ncols`` a row. ``panels``: (coefficient, d_channel, vs_channel, title, pdm (n,),
    baseline (n,), with the effect (n,)); ``data``: channel -> values (n,), angles in rad
    (drawn in deg; the derivatives stay per rad, as the tables give them)."""
    from matplotlib.figure import Figure
    from matplotlib.ticker import MaxNLocator

    from ..report import legend_above

    n = len(panels)
    cols = max(1, min(ncols, n))
    rows = -(-n // cols)
    fig = Figure(figsize=(4.3 * cols, 3.4 * rows + 0.5), layout="constrained")
    axes = fig.subplots(rows, cols, squeeze=False)
    for ax in axes.ravel()[n:]:
        ax.set_visible(False)
    for ax, (c, d_ch, vs_ch, name, D, dm_before, dm_after) in zip(axes.ravel(), panels):
        x = np.asarray(data[vs_ch], float) * (180 / math.pi if _angle(vs_ch) else 1.0)
        order = np.argsort(x)
        ax.scatter(x, D, s=3, color="0.5", alpha=0.5, lw=0, label="network PDM", rasterized=True)
        for dm, lab, col in ((dm_before, "baseline", "k"), (dm_after, "with the effect", "tab:red")):
            ax.scatter(x[order], np.broadcast_to(dm, np.shape(D))[order], color=col, s=2, lw=0, label=lab,
                       rasterized=True)
        key = f"{c}_{term_name('X', Term(((d_ch, 1.0),))).split('_', 1)[1]}"
        ax.set_xlabel(f"{vs_ch} ({'deg' if _angle(vs_ch) else '-'})")
        ax.set_ylabel(f"d{c}/d{d_ch} ({key}{', 1/rad' if _angle(d_ch) else ''})")
        ax.set_title(name, fontsize=9)
        ax.xaxis.set_major_locator(MaxNLocator(5))
        ax.yaxis.set_major_locator(MaxNLocator(6))
        ax.ticklabel_format(style="sci", scilimits=(-2, 3), useMathText=True)
        ax.grid(alpha=0.3)
    legend_above(fig, markerscale=4)
    return fig


def fig_simulation(t, measured: dict, before: dict, after: dict, states, windows, *, segments=(0,),
                   title="Simulation with the measured controls against the measurement"):
    """Each simulated state (rad, rad/s; drawn in deg, deg/s) measured, simulated with the
    baseline and with the effects, against time (s); windows shaded, lines broken at segments."""
    from matplotlib.figure import Figure

    from ..report import break_at, legend_above

    tb = break_at(t, segments)
    fig = Figure(figsize=(10, 1.7 * len(states) + 0.8), layout="constrained")
    axes = fig.subplots(len(states), 1, sharex=True, squeeze=False)
    f = 180 / math.pi
    for ax, s in zip(axes[:, 0], states):
        ax.plot(tb, f * break_at(measured[s], segments), color="k", lw=0.9, label="measured")
        for sim, kw in ((before, dict(color="0.55", ls="--", label="baseline")),
                        (after, dict(color="tab:red", label="with the effects"))):
            x = np.where(np.isfinite(sim[s]), sim[s], np.nan)
            ax.plot(tb, f * break_at(x, segments), lw=0.8, **kw)
        _shade(ax, windows, s)
        ax.set_ylabel(f"{s} ({'deg/s' if s in ('p', 'q', 'r') else 'deg'})")
        ax.grid(alpha=0.3)
    legend_above(fig)
    axes[0, 0].set_title(title)
    axes[-1, 0].set_xlabel("time (s)")
    return fig


def figures(res: DiscoverResult) -> dict:
    """matplotlib figures of a :class:`DiscoverResult`: {"residuals", "derivative_map",
    "simulation" (when simulated)}."""
    figs = {}
    t, segments = _time_axis(res.flight)
    before, after = res.baseline, res.refit
    windows = res.disagreement.windows
    figs["residuals"] = fig_residuals(t, before.fit.residuals, after.fit.residuals, res.outputs, windows,
                                      segments=segments)

    ff = res.naming.flexible
    chans = list(ff.inputs)
    data = {c: ff.X[:, i] for i, c in enumerate(chans)}
    panels = []
    for e in after.effects:
        if e["kind"] == "separation":  # a dynamic effect: no derivative map of its own
            continue
        tt = _term(e["factors"], e["kind"], e.get("knot"))
        facs = sorted(tt.channels, key=_order_key)
        panels.append((e["coefficient"], facs[0], facs[1] if len(facs) > 1 else facs[0],
                       term_name(e["coefficient"], tt)))
    if not panels:
        for c in res.outputs:
            sc = res.naming.proposals[c]
            if sc and len(sc[0].pair) == 2:
                panels.append((c, sc[0].pair[0], sc[0].pair[1], None))
                break
    if panels:
        drawn = []
        for c, d_ch, vs_ch, name in panels:
            k, i = ff.outputs.index(c), chans.index(d_ch)
            D = ff.jacobian[:, :, k, i].mean(axis=0)
            dms = [sum(th * term_derivative(u, d_ch, data) for u, th in zip(fit.model[c], fit.theta[c]))
                   for fit in (before.fit, after.fit)]
            drawn.append((c, d_ch, vs_ch, name or f"strongest curvature: {d_ch}, {vs_ch} (nothing named)",
                          D, *dms))
        figs["derivative_map"] = fig_derivative_map(drawn, data)

    if before.simulation is not None:
        states = list(before.simulation["simulated"])
        figs["simulation"] = fig_simulation(t, {s: res.flight[s] for s in states}, before.simulation,
                                            after.simulation, states, windows, segments=segments)
    return figs


def write_report(res: DiscoverResult, out_dir, *, force: bool = False,
                 provenance: dict | None = None) -> dict:
    """Write report.json, report.md, model.json and the figures into ``out_dir``; returns
    {name: path}."""
    from .._io import atomic_savefig, atomic_write_json, atomic_write_text, prepare_output_dir, to_jsonable

    out = prepare_output_dir(out_dir, force=force)
    rep = res.report()
    if provenance is not None:
        rep["provenance"] = provenance
    paths = {"report.json": out / "report.json", "report.md": out / "report.md",
             "model.json": out / "model.json"}
    atomic_write_json(paths["report.json"], to_jsonable(rep))
    atomic_write_json(paths["model.json"], to_jsonable(res.model_json()))
    atomic_write_text(paths["report.md"], report_markdown(res, rep))
    for name, fig in figures(res).items():
        p = out / f"{name}.png"
        atomic_savefig(fig, p)
        paths[f"{name}.png"] = p
    return paths
