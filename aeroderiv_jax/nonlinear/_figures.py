"""Figures of the stall and unstable-aircraft studies, as matplotlib Figures (no pyplot)."""

from __future__ import annotations

import numpy as np

from ..report import legend_above
from ._stall import StallSlopes, slope_bins
from ._unstable import UnstableTable

__all__ = ["fig_stall_slopes", "fig_unstable"]


def fig_stall_slopes(slopes: StallSlopes, outputs=("CL", "Cm"), *, width_deg: float = 1.0,
                     min_samples: int = 5, title=None):
    """dC/dalpha against alpha, up-stroke (alphadot >= 0) and down-stroke side by side, one row
    per coefficient: Kirchhoff's analytic slope at every sample (grey dots) and per bin (black
    line), the PDM's (the ok seeds' mean) at every sample (coloured dots) and per bin with the
    seeds' range (error bars), the EEM constant (dashed)."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(10.0, 3.2 * len(outputs) + 0.6), layout="constrained")
    axs = fig.subplots(len(outputs), 2, sharex=True, squeeze=False)
    a = np.degrees(slopes.alpha)
    ok = np.asarray(slopes.ok, bool)
    for r, out in enumerate(outputs):
        j = slopes.index(out)
        bins = slope_bins(slopes, out, width_deg=width_deg, min_samples=min_samples)
        P = slopes.pdm[ok][:, :, j].mean(axis=0)
        for c, (stroke, mask) in enumerate((("up", slopes.upstroke), ("down", ~slopes.upstroke))):
            ax = axs[r, c]
            ax.plot(a[mask], slopes.kirchhoff[mask, j], ".", color="0.6", ms=2,
                    label="Kirchhoff, each sample")
            ax.plot(a[mask], P[mask], ".", color="C0", ms=2, alpha=0.5, label="PDM (mean of seeds), each sample")
            s = bins.strokes.index(stroke)
            good = np.isfinite(bins.pdm[s])
            x = bins.centres_deg[good]
            ax.plot(x, bins.kirchhoff[s, good], "k-", lw=1.2, label="Kirchhoff, bin mean")
            ax.errorbar(x, bins.pdm[s, good], yerr=[bins.pdm[s, good] - bins.lo[s, good],
                                                   bins.hi[s, good] - bins.pdm[s, good]],
                        fmt="o", color="C3", ms=4, capsize=2, label="PDM, bin mean (seed range)")
            ax.axhline(bins.eem, color="C2", ls="--", lw=1, label="EEM constant")
            ax.set_title(f"d{out}/dalpha, {stroke}-stroke ({'alphadot >= 0' if stroke == 'up' else 'alphadot < 0'})",
                         fontsize=9)
            ax.set_ylabel(f"d{out}/dalpha (1/rad)")
            ax.grid(alpha=0.3)
        lo = np.nanmin([np.nanmin(bins.kirchhoff), np.nanmin(bins.lo), bins.eem])
        hi = np.nanmax([np.nanmax(bins.kirchhoff), np.nanmax(bins.hi), bins.eem])
        pad = 0.15 * (hi - lo) + 1e-12
        for ax in axs[r]:
            ax.set_ylim(lo - pad, hi + pad)
    for ax in axs[-1]:
        ax.set_xlabel("alpha (deg)")
    legend_above(fig, ncol=3, loc="outside lower center")
    if title:
        fig.suptitle(title, fontsize=10)
    return fig


def fig_unstable(table: UnstableTable, names=("Z_w", "Z_q", "M_w", "M_q"), *, title=None):
    """Each method's estimate of each derivative (one panel per derivative, methods down the
    side) with its spread (seed std or Cramer-Rao bound) as error bars and the truth as a
    vertical line; a method whose fit failed by its own verdict in red, a fixed value hollow."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(3.0 * len(names) + 1.5, 0.35 * len(table.rows) + 1.4), layout="constrained")
    axs = fig.subplots(1, len(names), sharey=True, squeeze=False)[0]
    y = np.arange(len(table.rows))[::-1]
    for ax, n in zip(axs, names):
        for yi, r in zip(y, table.rows):
            v = r.estimates.get(n)
            if v is None:
                continue
            colour = "C0" if r.method.startswith("PDM") else "C2" if r.method.startswith("EEM") else "C1"
            if not r.success:
                colour = "C3"
            ax.errorbar([v], [yi], xerr=[[r.spread.get(n, 0.0)], [r.spread.get(n, 0.0)]], fmt="o",
                        color=colour, mfc="none" if n in r.fixed else colour, ms=5, capsize=2)
        if n in table.truth:
            ax.axvline(table.truth[n], color="k", lw=1, ls="--")
        ax.set_title(f"{n} (truth {table.truth[n]:.4f})" if n in table.truth else n, fontsize=9)
        ax.grid(alpha=0.3)
    axs[0].set_yticks(y, [r.method for r in table.rows], fontsize=8)
    fig.suptitle(title or "Unstable aircraft: each method's estimate (dashed: truth; red: failed "
                 "fit by its own verdict; hollow: fixed)", fontsize=9)
    return fig
