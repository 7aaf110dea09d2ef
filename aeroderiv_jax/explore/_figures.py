"""The exploration's figures: surfaces, envelopes and the higher-order terms, as matplotlib
Figures (no pyplot, as :mod:`aeroderiv_jax.report` draws them)."""

from __future__ import annotations

import numpy as np
from jaxtyping import ArrayLike, Float

from ..report import legend_above, stacked_axes
from ._envelope import Envelope, Surface
from ._terms import TermStats

__all__ = ["fig_surface", "fig_envelope", "fig_terms"]


def fig_surface(surface: Surface, X: Float[ArrayLike, "samples inputs"] | None = None, *, title=None):
    """The seeds' mean of a :class:`Surface` (filled contours) beside their std, with the flight's
    samples of the two channels over it (``X``, physical inputs, optional)."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(10.0, 4.0), layout="constrained")
    axs = fig.subplots(1, 2)
    for ax, field, what in ((axs[0], surface.mean, "mean over seeds"), (axs[1], surface.std, "std over seeds")):
        cs = ax.contourf(surface.a, surface.b, field, levels=15, cmap="viridis")
        fig.colorbar(cs, ax=ax, label=f"{surface.label} ({what.split()[0]})")
        if X is not None:  # where the flight was: outside it the network extrapolates
            Xa = np.asarray(X)
            ax.plot(Xa[:, surface.index[0]], Xa[:, surface.index[1]], ".", color="w", ms=1.5, alpha=0.5)
            ax.set_xlim(surface.a[0], surface.a[-1])
            ax.set_ylim(surface.b[0], surface.b[-1])
        ax.set_xlabel(surface.channels[0])
        ax.set_ylabel(surface.channels[1])
        ax.set_title(f"{surface.label}: {what}", fontsize=9)
    if title:
        fig.suptitle(title, fontsize=10)
    return fig


def fig_envelope(env: Envelope, keys_and_index, *, title=None):
    """Selected first-order derivatives against the bin centres of :class:`Envelope`: the seeds'
    mean with the band between the lowest and highest percentile. ``keys_and_index``: list of
    (label, output index, input index)."""
    fig, axs = stacked_axes(len(keys_and_index), width=8.0, height=2.0)
    lo, hi = 0, len(env.percentiles) - 1
    for ax, (label, j, i) in zip(axs, keys_and_index):
        ax.fill_between(env.centres, env.bands[lo, :, j, i], env.bands[hi, :, j, i], color="C0",
                        alpha=0.3, lw=0, label=f"p{env.percentiles[lo]:g}-p{env.percentiles[hi]:g} over seeds")
        ax.plot(env.centres, env.mean[:, j, i], "o-", color="C0", ms=3, label="mean over seeds")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    legend_above(fig)
    axs[-1].set_xlabel(env.name + " (bin median)")
    axs[0].set_title(title or f"First-order derivatives over {env.name}", fontsize=9)
    return fig


def fig_terms(ts: TermStats, *, top: int = 12, truth: dict | None = None, title=None):
    """The ``top`` terms by contribution: their mean over seeds with the seeds' values as dots,
    consistent terms filled, inconsistent hollow; ``truth`` (key -> value) marked where known."""
    from matplotlib.figure import Figure

    rows = sorted(range(len(ts.keys)), key=lambda t: -np.nan_to_num(ts.contribution_pct[t], nan=-1.0))[:top]
    fig = Figure(figsize=(8.0, 0.35 * len(rows) + 1.2), layout="constrained")
    ax = fig.subplots()
    seen = set()

    def once(name):  # each kind of marker in the legend once
        if name in seen:
            return None
        seen.add(name)
        return name

    for y, t in enumerate(rows[::-1]):
        scale = max(abs(float(ts.mean[t])), 1e-300)
        ax.plot(ts.seed_values[:, t] / scale, np.full(ts.seed_values.shape[0], y), ".", color="0.5", ms=4,
                label=once("each seed"))
        cons = bool(ts.consistent[t])
        ax.plot([ts.mean[t] / scale], [y], "o", ms=7, color="C0", mfc="C0" if cons else "white",
                label=once("mean over seeds, consistent" if cons else "mean over seeds, not consistent"))
        if truth and ts.keys[t] in truth:
            ax.plot([truth[ts.keys[t]] / scale], [y], "x", color="C3", ms=8, label=once("truth"))
    ax.set_yticks(range(len(rows)), [f"{ts.keys[t]}  ({_pct(ts.contribution_pct[t])})" for t in rows[::-1]])
    ax.axvline(1.0, color="0.7", lw=0.8)
    ax.axvline(0.0, color="0.7", lw=0.8)
    legend_above(fig)
    ax.set_xlabel("value / |mean over seeds|  (in brackets: contribution to the coefficient's variation)")
    ax.grid(alpha=0.3)
    ax.set_title(title or f"Order-{ts.order} terms by contribution to the coefficient's variation", fontsize=9)
    return fig


def _pct(x) -> str:
    """A contribution in percent with two significant digits (a small one is not "0%")."""
    x = float(x)
    return "n/a" if not np.isfinite(x) else f"{x:.2g}%"
