"""Figure helpers shared by the package's figures (matplotlib Figures, no pyplot).

Built on ``matplotlib.figure.Figure`` directly (no pyplot, no global backend switch), so the
figures work headless and in notebooks alike; :func:`aeroderiv_jax._io.atomic_savefig` writes
them. The figures themselves live with their feature (``reproduce``, ``explore``, ``study``,
``discover``).
"""

from __future__ import annotations

from matplotlib.figure import Figure

__all__ = ["stacked_axes"]


def stacked_axes(n: int, *, width: float = 9.0, height: float = 2.3, sharex: bool = True):
    """A Figure of ``n`` axes stacked in one column (``height`` inches each, shared x axis by
    default) and the axes as a 1-d array: the layout of every time-history figure."""
    fig = Figure(figsize=(width, height * n + 0.6), layout="constrained")
    axs = fig.subplots(n, 1, sharex=sharex, squeeze=False)[:, 0]
    return fig, axs
