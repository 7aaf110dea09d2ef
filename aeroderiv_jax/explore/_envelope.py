"""First-order derivatives over bins of a flight channel (envelopes) and derivatives on a grid of
two channels (surfaces)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
from jaxtyping import ArrayLike, Bool, Float

from .._errors import AeroderivError
from ..nn import Model
from ._maps import derivative_maps
from ._seeds import select_seeds

__all__ = ["Envelope", "derivative_envelope", "Surface", "derivative_surface"]


class Envelope(NamedTuple):
    """First-order derivatives over bins of a flight channel (:func:`derivative_envelope`).

    ``edges`` (B+1,), ``centres`` (B,) the median of the channel in each bin, ``counts`` (B,);
    ``mean`` (B, n_out, n_in) the seeds' mean of each seed's bin average, ``spread`` their std,
    ``bands`` (q, B, n_out, n_in) their percentiles at ``percentiles``; ``name`` of the channel.
    """

    name: str
    edges: np.ndarray
    centres: np.ndarray
    counts: np.ndarray
    mean: np.ndarray
    spread: np.ndarray
    bands: np.ndarray
    percentiles: tuple


def derivative_envelope(model: Model, X: Float[ArrayLike, "samples inputs"], by: Float[ArrayLike, " samples"], *,
                        bins: int = 8, name: str = "channel", ok: Bool[ArrayLike, " seeds"] | None = None,
                        percentiles=(5.0, 50.0, 95.0),
                        derivs: Float[ArrayLike, "seeds samples outputs inputs"] | None = None) -> Envelope:
    """How the first-order derivatives vary over the flight envelope.

    ``by`` (samples,): any flight channel (alpha, V, beta, an input ...); the samples are split
    into ``bins`` bins of equal count (quantile edges) and every seed's PDM derivatives averaged
    per bin; the mean, std and percentiles over the seeds follow. ``derivs``: precomputed
    first-order :func:`derivative_maps` (seeds, samples, n_out, n_in).
    """
    m, _ = select_seeds(model, ok)
    by = np.asarray(by, float)
    X = np.asarray(X, float)
    if by.shape != (X.shape[0],):
        raise AeroderivError(f"derivative_envelope: {name} has shape {by.shape}; expected ({X.shape[0]},)")
    if not isinstance(bins, (int, np.integer)) or bins < 1:
        raise AeroderivError(f"derivative_envelope: bins={bins!r}: expected an integer >= 1")
    D = derivative_maps(m, X, 1) if derivs is None else np.asarray(derivs)
    edges = np.quantile(by, np.linspace(0.0, 1.0, int(bins) + 1))
    which = np.clip(np.searchsorted(edges, by, side="right") - 1, 0, int(bins) - 1)
    counts = np.bincount(which, minlength=int(bins))
    per = np.full((D.shape[0], int(bins)) + D.shape[2:], np.nan)
    centres = np.full(int(bins), np.nan)
    for b in range(int(bins)):
        sel = which == b
        if sel.any():
            per[:, b] = D[:, sel].mean(axis=1)
            centres[b] = np.median(by[sel])
    q = tuple(float(v) for v in percentiles)
    return Envelope(name, edges, centres, counts, per.mean(axis=0), per.std(axis=0),
                    np.percentile(per, q, axis=0), q)



class Surface(NamedTuple):
    """A derivative on a grid of two channels, the other inputs held at ``reference``.

    ``channels`` (a, b) and their grid values ``a``, ``b`` (n,); ``values`` (S, n_b, n_a) per seed
    (rows follow b, columns a, as ``matplotlib`` expects); ``mean`` and ``std`` over the seeds;
    ``label`` e.g. "dCn/ddr" or "d2Cn/dbeta ddr"; ``reference`` (n_in,); ``index`` the positions
    of the two channels among the model's inputs.
    """

    channels: tuple
    a: np.ndarray
    b: np.ndarray
    values: np.ndarray
    mean: np.ndarray
    std: np.ndarray
    label: str
    output: str
    wrt: tuple
    reference: np.ndarray
    index: tuple


def derivative_surface(model: Model, X: Float[ArrayLike, "samples inputs"], channels: Sequence[str], output: str,
                       wrt: Sequence[str], *, n: int = 21, ranges=None,
                       reference: Float[ArrayLike, " inputs"] | None = None,
                       ok: Bool[ArrayLike, " seeds"] | None = None) -> Surface:
    """d output / d wrt (one name in ``wrt``) or d2 output / d wrt[0] d wrt[1] (two names) on an
    n x n grid over two input ``channels``, the other inputs at ``reference`` (default: the
    median of ``X``). ``ranges``: ((lo_a, hi_a), (lo_b, hi_b)), default the 2nd-98th percentile
    of the data (outside the data the network extrapolates: look at where the flight was)."""
    m, _ = select_seeds(model, ok)
    inputs = list(m.inputs)
    X = np.asarray(X, float)
    try:
        ia, ib = (inputs.index(c) for c in channels)
        j = list(m.outputs).index(output)
        w = [inputs.index(c) for c in wrt]
    except ValueError as e:
        raise AeroderivError(f"derivative_surface: {e.args[0].split(' is not')[0]} is not a channel "
                             f"of the model (inputs {tuple(inputs)}, outputs {m.outputs})") from None
    if len(channels) != 2 or ia == ib:
        raise AeroderivError(f"derivative_surface: channels={tuple(channels)!r}: give two different inputs")
    if len(w) not in (1, 2):
        raise AeroderivError(f"derivative_surface: wrt={tuple(wrt)!r}: give one or two inputs")
    if not isinstance(n, (int, np.integer)) or n < 2:
        raise AeroderivError(f"derivative_surface: n={n!r}: expected an integer >= 2")
    if ranges is None:
        ranges = [tuple(np.percentile(X[:, i], (2.0, 98.0))) for i in (ia, ib)]
    a = np.linspace(*ranges[0], int(n))
    b = np.linspace(*ranges[1], int(n))
    ref = np.median(X, axis=0) if reference is None else np.asarray(reference, float)
    if ref.shape != (len(inputs),):
        raise AeroderivError(f"derivative_surface: reference has shape {ref.shape}; expected ({len(inputs)},)")
    A, B = np.meshgrid(a, b)  # (n_b, n_a)
    G = np.repeat(ref[None], A.size, axis=0)
    G[:, ia] = A.ravel()
    G[:, ib] = B.ravel()
    D = derivative_maps(m, G, len(w))
    vals = D[(slice(None), slice(None), j) + tuple(w)].reshape((D.shape[0],) + A.shape)
    if len(w) == 1:
        label = f"d{output}/d{wrt[0]}"
    else:
        label = f"d2{output}/d{wrt[0]}2" if w[0] == w[1] else f"d2{output}/d{wrt[0]} d{wrt[1]}"
    return Surface(tuple(channels), a, b, vals, vals.mean(axis=0), vals.std(axis=0), label, output,
                   tuple(wrt), ref, (ia, ib))
