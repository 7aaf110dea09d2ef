"""The reproduction's figures: Figs. 2-13 of the paper and Table 1 as a picture, as matplotlib
Figures, and the set of them a reproduction writes (:func:`reproduction_figures`).

Built on ``matplotlib.figure.Figure`` directly (no pyplot, no global backend switch), so they
work headless and in notebooks alike; :func:`aeroderiv_jax._io.atomic_savefig` writes them.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
from jaxtyping import ArrayLike, Float
from matplotlib.figure import Figure

from .._keys import derivative_key
from ..report import legend_above, stacked_axes
from ._config import TABLE1_CHECKPOINTS, Reproduction

__all__ = [
    "fig_measured_vs_predicted",
    "fig_derivative_history",
    "fig_derivatives_over_data",
    "fig_reconstruction",
    "fig_cost_history",
    "reproduction_figures",
]


def fig_measured_vs_predicted(t: Float[ArrayLike, " samples"], Y: Float[ArrayLike, "samples outputs"],
                              Yhat: Float[ArrayLike, "samples outputs"], names: Sequence[str], *,
                              title="Measured and network-predicted coefficients") -> Figure:
    """Figs. 2-3: measured coefficient against the trained network's output over time."""
    fig, axs = stacked_axes(len(names))
    for i, (ax, n) in enumerate(zip(axs, names)):
        ax.plot(t, Y[:, i], color="0.3", lw=1.0, label="measured")
        ax.plot(t, Yhat[:, i], color="C3", lw=1.0, ls="--", label="network")
        ax.set_ylabel(n)
        ax.grid(alpha=0.3)
    legend_above(fig)
    axs[0].set_title(title)
    axs[-1].set_xlabel("sample time (s, records joined)")
    return fig


#: Seeds drawn with a legend entry each up to this many; beyond it a colour bar numbers them.
_SEED_LEGEND_MAX = 10


def fig_derivative_history(iters: Float[ArrayLike, " snapshots"],
                           values: Float[ArrayLike, "*seeds snapshots keys"], keys: Sequence[str], *,
                           ylabel="derivative", title="Derivatives against training iterations",
                           mark=None) -> Figure:
    """Figs. 4-5: a derivative statistic (RMS or AVG over samples) at each kept iterate.

    ``values`` is (n_iters, n_keys) or (n_seeds, n_iters, n_keys); one line per seed, named in
    a legend (up to 10 seeds) or numbered by a colour bar (more), ``ylabel`` the statistic.
    """
    from matplotlib import colormaps
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import Normalize

    v = np.asarray(values)
    if v.ndim == 2:
        v = v[None]
    n, n_seeds = len(keys), v.shape[0]
    fig, axs = stacked_axes(n, height=1.5)
    few = n_seeds <= _SEED_LEGEND_MAX
    cmap, norm = colormaps["viridis"], Normalize(0, max(n_seeds - 1, 1))
    for j, (ax, k) in enumerate(zip(axs, keys)):
        for s in range(n_seeds):
            ax.plot(iters, v[s, :, j], lw=0.9, alpha=0.8, color=f"C{s}" if few else cmap(norm(s)),
                    label=f"seed {s}" if few and n_seeds > 1 else None)
        if mark is not None:
            ax.axvline(mark, color="k", lw=0.8, ls=":")
        ax.set_ylabel(f"{k}\n({ylabel})" if ylabel else k, fontsize=8)
        ax.grid(alpha=0.3)
    if few:
        legend_above(fig)
    else:
        fig.colorbar(ScalarMappable(norm, cmap), ax=list(axs), label="seed", aspect=40)
    axs[0].set_title(title + (f" (dotted: iteration {mark})" if mark is not None else ""))
    axs[-1].set_xlabel("iteration")
    axs[-1].set_xscale("symlog", linthresh=10)
    return fig


def fig_derivatives_over_data(t: Float[ArrayLike, " samples"], D: Float[ArrayLike, "samples keys"],
                              keys: Sequence[str], *, reference: Mapping | None = None,
                              truth: Mapping | None = None, reference_label: str = "EEM",
                              title="PDM derivatives at every sample") -> Figure:
    """Figs. 6-7: each derivative over the samples, with a reference value (e.g. EEM, labelled
    ``reference_label``) dashed and, where known (the simulated twin), the ``truth`` solid.
    ``reference`` and ``truth`` map a key to a number (None or a missing key: not drawn)."""
    D = np.asarray(D)
    fig, axs = stacked_axes(len(keys), height=1.4)
    for j, (ax, k) in enumerate(zip(axs, keys)):
        ax.plot(t, D[:, j], lw=0.8, color="C0", label="PDM")
        if reference and reference.get(k) is not None:
            ax.axhline(reference[k], color="C1", ls="--", lw=1.1, label=reference_label)
        if truth and truth.get(k) is not None:
            ax.axhline(truth[k], color="k", ls="-", lw=1.0, alpha=0.8, label="truth")
        ax.set_ylabel(k, fontsize=8)
        ax.margins(y=0.08)
        ax.grid(alpha=0.3)
    legend_above(fig)
    axs[0].set_title(title)
    axs[-1].set_xlabel("sample time (s, records joined)")
    return fig


def fig_reconstruction(t: Float[ArrayLike, " samples"], Y: Float[ArrayLike, "samples outputs"],
                       Y_pdm: Float[ArrayLike, "samples outputs"], Y_eem: Float[ArrayLike, "samples outputs"],
                       names: Sequence[str], title="Coefficients reconstructed from the derivatives") -> Figure:
    """Figs. 8-13: measured coefficients against those rebuilt from PDM and from EEM estimates."""
    fig = Figure(figsize=(11, 2.4 * len(names) + 0.6), layout="constrained")
    axs = fig.subplots(len(names), 2, squeeze=False, gridspec_kw=dict(width_ratios=[3, 1]))
    for i, n in enumerate(names):
        ax, sc = axs[i]
        ax.plot(t, Y[:, i], color="0.3", lw=1.0, label="measured")
        ax.plot(t, Y_pdm[:, i], color="C0", lw=0.9, ls="--", label="PDM")
        ax.plot(t, Y_eem[:, i], color="C1", lw=0.9, ls=":", label="EEM")
        ax.set_ylabel(n)
        ax.grid(alpha=0.3)
        lo = float(min(np.min(Y_pdm[:, i]), np.min(Y_eem[:, i])))
        hi = float(max(np.max(Y_pdm[:, i]), np.max(Y_eem[:, i])))
        sc.plot(Y_eem[:, i], Y_pdm[:, i], ".", ms=1.5, color="C2", label="PDM against EEM, each sample")
        sc.plot([lo, hi], [lo, hi], "k-", lw=0.6, label="equal")
        sc.set_xlabel(f"{n} from EEM", fontsize=8)
        sc.set_ylabel(f"{n} from PDM", fontsize=8)
        sc.grid(alpha=0.3)
    legend_above(fig, markerscale=4)
    axs[0, 0].set_title(title)
    axs[-1, 0].set_xlabel("sample time (s, records joined)")
    return fig


def fig_cost_history(histories: Mapping[str, np.ndarray], *, checkpoints=TABLE1_CHECKPOINTS,
                     title="Training cost (Eq. 15, summed over outputs)") -> Figure:
    """Table 1 as a picture: cost against iteration for each method (from iteration 1, the
    log axis has no 0), the checkpoints the runs reach dotted."""
    fig = Figure(figsize=(7, 4), layout="constrained")
    ax = fig.subplots()
    last = 1
    for name, h in histories.items():
        h = np.asarray(h)
        it = np.arange(h.shape[-1])
        ax.loglog(it[1:], h[..., 1:], label=name, lw=1.1)
        last = max(last, int(it[-1]))
    shown = [c for c in checkpoints if c <= last]
    for i, c in enumerate(shown):
        ax.axvline(c, color="0.6", lw=0.7, ls=":", label="Table 1 checkpoints" if i == 0 else None)
    ax.set_xlabel("iteration")
    ax.set_ylabel("cost E(w)")
    ax.grid(alpha=0.3, which="both")
    legend_above(fig)
    ax.set_title(title)
    return fig


def reproduction_figures(rep: Reproduction) -> dict[str, Figure]:
    """Every figure of a reproduction, by file name: Table 1's cost histories (when run), Figs. 2-3,
    Figs. 4-5 and 6-7 per output, Figs. 8-13."""
    figs = {}
    if rep.table1:
        figs["table1_cost.png"] = fig_cost_history(rep.table1_histories)
    names = list(rep.outputs)
    figs["fig02_03_measured_vs_network.png"] = fig_measured_vs_predicted(rep.t_plot, rep.Y, rep.predicted, names)
    keys = [[derivative_key(o, i) for i in rep.inputs] for o in rep.outputs]
    truth = rep.table2.get("truth") or {}  # the twin's known derivatives (truth_table)
    for jo, o in enumerate(rep.outputs):
        figs[f"fig04_05_rms_history_{o}.png"] = fig_derivative_history(
            rep.rms_iters, np.moveaxis(rep.rms_history[:, :, jo, :], 1, 0), keys[jo],
            ylabel="RMS", title=f"RMS over samples of the {o} derivatives against iterations")
        figs[f"fig06_07_derivatives_{o}.png"] = fig_derivatives_over_data(
            rep.t_plot, np.mean(rep.pdm_samples[:, :, jo, :], axis=0), keys[jo],
            reference={k: rep.table2["EEM"][k]["avg"] for k in keys[jo]},
            truth={k: truth[k]["avg"] for k in keys[jo] if k in truth} or None,
            title=f"PDM {o} derivatives at every sample (seed mean), EEM estimates"
                  + (" and the truth" if truth else ""))
    figs["fig08_13_reconstruction.png"] = fig_reconstruction(rep.t_plot, rep.Y, rep.recon_pdm, rep.recon_eem, names)
    return figs
