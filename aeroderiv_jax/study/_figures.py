"""Figures of a study (PNG through matplotlib's Figure; no pyplot state)."""

from __future__ import annotations

import numpy as np

from .._errors import AeroderivError
from .._keys import derivative_key
from ..report import legend_above
from ._result import StudyResult

__all__ = ["fig_seed_spread", "fig_seed_bands", "fig_study_costs"]


def fig_seed_spread(result: StudyResult, *, title=None):
    """Each derivative's seed averages (dots), their percentile band and the pooled AVG; one panel
    per output. Shows at a glance which derivatives the initial weights move."""
    from matplotlib.figure import Figure

    st = result.stats
    m = result.model
    if st is None:
        raise AeroderivError("fig_seed_spread: no seed is ok; nothing to plot")
    n_out, n_in = len(m.outputs), len(m.inputs)
    fig = Figure(figsize=(1.3 * n_in + 2.5, 2.4 * n_out + 0.6), layout="constrained")
    axs = fig.subplots(n_out, 1, squeeze=False)[:, 0]
    q = st.percentiles
    lo_i, hi_i = int(np.argmin(q)), int(np.argmax(q))
    for j, ax in enumerate(axs):
        for i in range(n_in):
            v = st.per_seed_avg[:, j, i]
            ref = max(abs(float(st.seed_avg[j, i])), 1e-300)
            rel = (v - st.seed_avg[j, i]) / ref * 100.0
            ax.plot(i + np.linspace(-0.15, 0.15, v.size), rel, "o", ms=3, color="C0",
                    label="each seed's sample average")
            lo = (st.seed_bands[lo_i, j, i] - st.seed_avg[j, i]) / ref * 100.0
            hi = (st.seed_bands[hi_i, j, i] - st.seed_avg[j, i]) / ref * 100.0
            ax.vlines(i + 0.25, lo, hi, color="C3", lw=3, alpha=0.6,
                      label=f"p{q[lo_i]:g}-p{q[hi_i]:g} over seeds")
        ax.axhline(0.0, color="0.5", lw=0.8)
        ax.set_xticks(range(n_in), [derivative_key(m.outputs[j], x) for x in m.inputs])
        ax.set_ylabel("seed avg - AVG\n(% of |AVG|)")
        ax.grid(alpha=0.3)
    legend_above(fig)
    axs[0].set_title(title or f"Spread over {len(st.seeds)} seeds of each derivative's sample average",
                     fontsize=9)
    return fig


def fig_seed_bands(result: StudyResult, t=None, *, pairs=None, title=None):
    """Derivatives over the samples: median over the seeds and the band between the lowest and
    highest percentile, for ``pairs`` of (output, input) names (default: every derivative of
    the first output)."""
    from matplotlib.figure import Figure

    st = result.stats
    m = result.model
    if st is None:
        raise AeroderivError("fig_seed_bands: no seed is ok; nothing to plot")
    if pairs is None:
        pairs = [(m.outputs[0], x) for x in m.inputs]
    n = st.derivs.shape[1]
    t_given = t is not None
    t = np.arange(n) if t is None else np.asarray(t)
    if t.shape != (n,):
        raise AeroderivError(f"fig_seed_bands: t has shape {t.shape}; expected ({n},)")
    q = st.percentiles
    lo_i, hi_i = int(np.argmin(q)), int(np.argmax(q))
    med_i = int(np.argmin(np.abs(np.asarray(q) - 50.0)))
    fig = Figure(figsize=(9.0, 1.9 * len(pairs) + 0.6), layout="constrained")
    axs = fig.subplots(len(pairs), 1, sharex=True, squeeze=False)[:, 0]
    for ax, (o, x) in zip(axs, pairs):
        try:
            j, i = m.outputs.index(o), m.inputs.index(x)
        except ValueError:
            raise AeroderivError(f"fig_seed_bands: no derivative d{o}/d{x} in this model") from None
        x_axis = t
        ax.fill_between(x_axis, st.sample_bands[lo_i, :, j, i], st.sample_bands[hi_i, :, j, i],
                        color="C0", alpha=0.3, lw=0, label=f"p{q[lo_i]:g}-p{q[hi_i]:g} over seeds")
        ax.plot(x_axis, st.sample_bands[med_i, :, j, i], color="C0", lw=0.9, label="median over seeds")
        ax.axhline(st.pooled_avg[j, i], color="C3", lw=0.9, ls="--", label="pooled AVG")
        ax.set_ylabel(derivative_key(o, x))
        ax.grid(alpha=0.3)
    legend_above(fig)
    axs[-1].set_xlabel("time (s)" if t_given else "sample")
    axs[0].set_title(title or "PDM derivatives at every sample: spread over the seeds", fontsize=9)
    return fig


#: Line colours of the outputs of ok seeds: the colour cycle without red (C3), a failed seed's.
_OK_COLOURS = tuple(f"C{i}" for i in range(10) if i != 3)


def fig_study_costs(result: StudyResult, *, title=None):
    """Eq. 15 cost against iteration for every seed (and output), failed seeds in red."""
    from matplotlib.figure import Figure

    h = np.asarray(result.history)
    fig = Figure(figsize=(8.0, 3.6), layout="constrained")
    ax = fig.subplots()
    it = np.arange(h.shape[-1])
    labelled = set()
    for s in range(h.shape[0]):
        rows = h[s] if h.ndim == 3 else h[s][None]
        for k, row in enumerate(rows):
            if not result.ok[s]:
                color, label = "C3", "failed seed"
            elif h.ndim == 3:
                color, label = _OK_COLOURS[k % len(_OK_COLOURS)], result.config.outputs[k]
            else:
                color, label = "C0", "each seed"
            ax.semilogy(it, row, color=color, lw=0.7, alpha=0.7, label=None if label in labelled else label)
            labelled.add(label)
    legend_above(fig)
    ax.set_xlabel("iteration")
    ax.set_ylabel("cost (Eq. 15, scaled)")
    ax.grid(alpha=0.3, which="both")
    ax.set_title(title or f"{result.n_seeds} seeds, {result.config.method}: "
                 f"{int(result.ok.sum())} ok, {len(result.failures)} failed", fontsize=9)
    return fig
