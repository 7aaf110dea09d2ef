"""Figure helpers shared by the package's figures (matplotlib Figures, no pyplot).

Built on ``matplotlib.figure.Figure`` directly (no pyplot, no global backend switch), so the
figures work headless and in notebooks alike; :func:`aeroderiv_jax._io.atomic_savefig` writes
them. The figures themselves live with their feature (``reproduce``, ``explore``, ``study``,
``discover``).
"""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure

__all__ = ["stacked_axes", "legend_above", "break_at"]


def stacked_axes(n: int, *, width: float = 9.0, height: float = 2.3, sharex: bool = True):
    """A Figure of ``n`` axes stacked in one column (``height`` inches each, shared x axis by
    default) and the axes as a 1-d array: the layout of every time-history figure."""
    fig = Figure(figsize=(width, height * n + 0.6), layout="constrained")
    axs = fig.subplots(n, 1, sharex=sharex, squeeze=False)[:, 0]
    return fig, axs


def legend_above(fig, axes=None, *, fontsize: float = 8, ncol: int | None = None, **kwargs):
    """One legend for the whole figure, in a row above its axes, outside every one of them, so
    that it never covers a curve (the constrained layout makes room for it).

    The entries are the labelled artists of ``axes`` (default: all of the figure's axes), each
    label once, in the order first met. Returns the Legend, or None when nothing is labelled.
    """
    handles, labels = [], []
    for ax in (fig.axes if axes is None else np.atleast_1d(axes).ravel()):
        for h, lab in zip(*ax.get_legend_handles_labels()):
            if lab not in labels:
                handles.append(h)
                labels.append(lab)
    if not handles:
        return None
    kwargs.setdefault("loc", "outside upper right")
    return fig.legend(handles, labels, ncol=ncol or len(handles), fontsize=fontsize, **kwargs)


def break_at(x, starts):
    """``x`` (n,) as float with NaN inserted before each index of ``starts`` (segment starts,
    0 ignored), so that a line plot does not join the end of one segment to the start of the
    next; pass every array of the plot through it with the same ``starts``."""
    x = np.asarray(x, float)
    cut = sorted(int(s) for s in starts if 0 < int(s) < x.shape[0])
    return np.insert(x, cut, np.nan, axis=0) if cut else x
