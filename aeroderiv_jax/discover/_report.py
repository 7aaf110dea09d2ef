"""Report of the discovery workflow: report.json, report.md, model.json and the figures.

Files written by :func:`write_report` into the output directory (each through a temporary file
and a rename):

* ``report.json``: ``effects`` [{coefficient, kind, factors, knot, name, sentence, estimate,
  std_error, statistic}], ``windows`` [{channel, t_start, t_end}], ``gap`` {name: {before,
  after}} for every coefficient and simulated state, and the details (thresholds, candidates,
  network scores, configuration, provenance);
* ``report.md``: the same for a reader;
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


def report_markdown(res: DiscoverResult, report: dict | None = None) -> str:
    """The Markdown report of a :class:`DiscoverResult`."""
    rep = report or res.report()
    effects, gap, notes = res.refit.effects, res.refit.gap, res.refit.notes
    threshold, dis = res.naming.threshold, res.disagreement
    L = [f"# Model discrepancy: {res.flight.name}", ""]
    L.append(f"Coefficients modelled: {', '.join(res.outputs)}; candidate channels: "
             f"{', '.join(res.channels)}.")
    L.append("")
    L.append("## Effects named")
    L.append("")
    if not effects:
        L.append("No effect is missing: no candidate term passed the test "
                 f"(|t| >= {threshold:.2f} and a lower cross-validation error).")
    else:
        L.append("| name | estimate | std. error | t (threshold) | t if residuals were white |")
        L.append("|---|---|---|---|---|")
        for e in effects:
            s = e["statistic"]
            L.append(f"| {e['name']} | {_fmt(e['estimate'])} | {_fmt(e['std_error'], 2)} | "
                     f"{s['t']:.1f} ({s['threshold']:.2f}) | {s['t_white']:.1f} |")
        L.append("")
        for e in effects:
            L.append(f"- {e['sentence']}")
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
    L.append(rep["threshold"]["statistic"] + "; the least-squares and GLS estimates must agree in "
             f"sign. Threshold |t| >= {threshold:.2f} "
             f"(max(t_min = {res.config.t_min}, Bonferroni at alpha = {res.config.alpha})).")
    L.append("")
    L.append("| coefficient | candidate | network score | t | t white | AR order | HAC lag | named |")
    L.append("|---|---|---|---|---|---|---|---|")
    for c in res.naming.candidates:
        L.append(f"| {c['coefficient']} | {c['name']} | {c['score']:.2f} | {c['t']:.2f} | "
                 f"{c['t_white']:.2f} | {c['ar_order']} | {c['hac_lag']} | "
                 f"{'yes' if c['accepted'] else ''} |")
    L.append("")
    return "\n".join(L)


def _shade(ax, windows, channel, t):
    """Shade the windows of ``channel`` (times in s) on an axis of sample numbers."""
    for w in windows:
        if w["channel"] == channel:
            i0, i1 = np.searchsorted(t, [w["t_start"], w["t_end"]])
            ax.axvspan(i0, i1, color="tab:red", alpha=0.15, lw=0)


def figures(res: DiscoverResult) -> dict:
    """matplotlib figures of a :class:`DiscoverResult`: {"residuals", "derivative_map",
    "simulation" (when simulated)}."""
    from matplotlib.figure import Figure

    figs = {}
    n = len(res.outputs)
    t = res.flight.t
    before, after = res.baseline, res.refit
    windows = res.disagreement.windows
    idx = np.arange(len(t))
    fig = Figure(figsize=(10, 1.9 * n + 0.6), layout="constrained")
    axes = fig.subplots(n, 1, sharex=True, squeeze=False)
    for ax, c in zip(axes[:, 0], res.outputs):
        _shade(ax, windows, c, t)
        ax.plot(idx, before.fit.residuals[c], color="0.55", lw=0.7, label="baseline")
        ax.plot(idx, after.fit.residuals[c], color="tab:blue", lw=0.7, label="with the effects")
        ax.set_ylabel(f"{c} residual")
    axes[0, 0].legend(loc="upper right", fontsize=8)
    axes[0, 0].set_title("Measured minus model (shaded: windows beyond the noise)")
    axes[-1, 0].set_xlabel("sample (segments joined)")
    figs["residuals"] = fig

    ff = res.naming.flexible
    chans = list(ff.inputs)
    data = {c: ff.X[:, i] for i, c in enumerate(chans)}
    panels = []
    for e in after.effects:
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
        fig = Figure(figsize=(5 * len(panels), 4), layout="constrained")
        axes = fig.subplots(1, len(panels), squeeze=False)
        for ax, (c, d_ch, vs_ch, name) in zip(axes[0], panels):
            k, i, j = ff.outputs.index(c), chans.index(d_ch), chans.index(vs_ch)
            D = ff.jacobian[:, :, k, i].mean(axis=0)
            ax.scatter(data[vs_ch], D, s=3, color="0.5", alpha=0.5, label="network PDM")
            order = np.argsort(data[vs_ch])
            for fit, lab, col in ((before.fit, "baseline", "k"),
                                  (after.fit, "with the effect", "tab:red")):
                dm = sum(th * term_derivative(u, d_ch, data)
                         for u, th in zip(fit.model[c], fit.theta[c]))
                ax.scatter(data[vs_ch][order], np.broadcast_to(dm, D.shape)[order], color=col, s=2,
                           label=lab)
            key = f"{c}_{term_name('X', Term(((d_ch, 1.0),))).split('_', 1)[1]}"
            ax.set_xlabel(f"{vs_ch} ({'rad' if vs_ch in ('alpha', 'beta', 'da', 'de', 'dr') else '-'})")
            ax.set_ylabel(f"d{c}/d{d_ch} ({key})")
            ax.set_title(name or f"strongest curvature: {d_ch}, {vs_ch} (nothing named)", fontsize=9)
            ax.legend(fontsize=7)
        figs["derivative_map"] = fig

    if before.simulation is not None:
        states = list(before.simulation["simulated"])
        fig = Figure(figsize=(10, 1.7 * len(states) + 0.6), layout="constrained")
        axes = fig.subplots(len(states), 1, sharex=True, squeeze=False)
        for ax, s in zip(axes[:, 0], states):
            _shade(ax, windows, s, t)
            f = 180 / math.pi
            ax.plot(idx, f * res.flight[s], color="k", lw=0.9, label="measured")
            for sim, kw in ((before.simulation, dict(color="0.55", ls="--", label="baseline")),
                            (after.simulation, dict(color="tab:red", label="with the effects"))):
                x = np.where(np.isfinite(sim[s]), sim[s], np.nan)
                ax.plot(idx, f * x, lw=0.8, **kw)
            ax.set_ylabel(f"{s} ({'deg/s' if s in ('p', 'q', 'r') else 'deg'})")
        axes[0, 0].legend(loc="upper right", fontsize=8)
        axes[0, 0].set_title("Simulation with the measured controls against the measurement")
        axes[-1, 0].set_xlabel("sample (segments joined)")
        figs["simulation"] = fig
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
