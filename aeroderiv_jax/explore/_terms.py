"""Higher-order terms: their names, their agreement across seeds, their size over the data and
how far the data can tell them from lower-order ones."""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
from jaxtyping import ArrayLike, Bool, Float

from .._errors import AeroderivError
from .._keys import short_channel
from ..nn import Model, predict_batch
from ._maps import derivative_maps
from ._seeds import select_seeds

__all__ = ["term_key", "term_index", "TermStats", "term_consistency", "monomial_collinearity", "terms_table"]


def term_key(output: str, channels: Sequence[str]) -> str:
    """``term_key("Cn", ("beta", "dr")) == "Cn_beta_dr"`` (d2Cn/dbeta ddr); pstar -> p etc."""
    return "_".join([output] + [short_channel(c) for c in channels])


def term_index(inputs: Sequence[str], outputs: Sequence[str], order: int):
    """Every distinct term of ``order``: (key, output index, input index tuple a <= b <= ...)."""
    out = []
    for j, o in enumerate(outputs):
        for idx in itertools.combinations_with_replacement(range(len(inputs)), order):
            out.append((term_key(o, [inputs[i] for i in idx]), j, idx))
    return out


class TermStats(NamedTuple):
    """Higher-order terms and how well the seeds agree on them (:func:`term_consistency`).

    Per term (arrays of length T, in :func:`term_index` order): ``keys``; ``seed_values`` (S, T)
    each seed's average over the samples of the derivative; ``mean`` over seeds; ``spread`` the
    std over seeds; ``rstd_pct`` = 100 spread / |mean| (Eq. 25 over the seeds); ``sample_std``
    the median over seeds of each seed's std over the samples (how much the term varies over the
    flight); ``contribution_pct``: 100 |mean| std(term monomial) / (multiplicity std(C)), the
    size of the term's Taylor contribution over the data relative to the coefficient's
    variation; ``consistent``: rstd_pct <= ``max_rstd_pct``; ``collinearity_r2``: R^2 of the
    term's centred monomial regressed on every monomial of lower order (constant included) over
    the data (:func:`monomial_collinearity`): near 1, the data cannot tell the term from
    lower-order ones and neither its size nor the seeds' agreement on it means much; ``order``.
    """

    keys: list
    outputs: list
    channels: list
    seed_values: np.ndarray
    mean: np.ndarray
    spread: np.ndarray
    rstd_pct: np.ndarray
    sample_std: np.ndarray
    contribution_pct: np.ndarray
    consistent: np.ndarray
    collinearity_r2: np.ndarray
    order: int
    max_rstd_pct: float


def term_consistency(model: Model, X: Float[ArrayLike, "samples inputs"],
                     Y: Float[ArrayLike, "samples outputs"] | None = None, *, order: int = 2,
                     ok: Bool[ArrayLike, " seeds"] | None = None, max_rstd_pct: float = 25.0,
                     derivs: Float[ArrayLike, "seeds samples outputs *inputs"] | None = None) -> TermStats:
    """Which terms of ``order`` (2 or 3) are consistent across seeds: their spread across seeds
    against their size.

    For every distinct term (d2C/dx_a dx_b with a <= b; third order likewise) each seed's average
    over the samples of ``X`` is taken; the seeds' mean, std and RSTD = 100 std/|mean| say how well
    the initialisations agree. A term is ``consistent`` when that RSTD is at most
    ``max_rstd_pct``. Its size over the data: the Taylor term c x_a x_b with c = mean /
    multiplicity (2 for a == b, 1 for a != b; 6, 2, 1 at third order), measured as
    std over the samples of the centred monomial times |c|, relative to the std of the
    coefficient (``Y``, else the models' mean prediction). ``derivs``: precomputed
    :func:`derivative_maps` of this order for the selected seeds (saves a pass).
    """
    if order not in (2, 3):
        raise AeroderivError(f"term_consistency: order={order!r}: expected 2 or 3")
    m, _ = select_seeds(model, ok)
    X = np.asarray(X, float)
    D = derivative_maps(m, X, order) if derivs is None else np.asarray(derivs)
    S = D.shape[0]
    if D.shape[1] != X.shape[0]:
        raise AeroderivError(f"term_consistency: derivatives for {D.shape[1]} samples, X has {X.shape[0]}")
    terms = term_index(m.inputs, m.outputs, order)
    Xc = X - X.mean(axis=0)
    if Y is None:
        Yp = np.mean([np.asarray(predict_batch(m.replace(params=tuple(w[s] for w in m.params)), X))
                      for s in range(S)], axis=0)
    else:
        Yp = np.asarray(Y, float)
    c_std = np.std(Yp, axis=0)
    vals, smp, contrib = [], [], []
    for key, j, idx in terms:
        d = D[(slice(None), slice(None), j) + tuple(idx)]  # (S, N)
        vals.append(d.mean(axis=1))
        smp.append(np.median(d.std(axis=1)))
        mult = math.prod(math.factorial(idx.count(i)) for i in set(idx))
        mono = np.prod(Xc[:, list(idx)], axis=1)
        contrib.append((np.std(mono) / mult, c_std[j]))
    vals = np.stack(vals, axis=1)  # (S, T)
    mean = vals.mean(axis=0)
    spread = vals.std(axis=0)
    with np.errstate(divide="ignore", invalid="ignore"):
        rstd = 100.0 * spread / np.abs(mean)
        contribution = np.array([100.0 * abs(mu) * s_m / c for mu, (s_m, c) in zip(mean, contrib)])
    return TermStats(
        keys=[t[0] for t in terms],
        outputs=[m.outputs[t[1]] for t in terms],
        channels=[tuple(m.inputs[i] for i in t[2]) for t in terms],
        seed_values=vals, mean=mean, spread=spread, rstd_pct=rstd,
        sample_std=np.asarray(smp), contribution_pct=contribution,
        consistent=np.asarray(rstd <= max_rstd_pct),
        collinearity_r2=monomial_collinearity(X, [t[2] for t in terms]), order=int(order),
        max_rstd_pct=float(max_rstd_pct),
    )


def monomial_collinearity(X: Float[ArrayLike, "samples inputs"], terms: Sequence[tuple[int, ...]]
                          ) -> Float[np.ndarray, " terms"]:
    """For each term (a tuple of input indices, e.g. (0, 4) for beta dr), R^2 of its monomial
    prod_i (x_i - mean x_i) over the rows of ``X`` regressed (least squares) on every monomial of
    lower order in all inputs, constant included. Channels are standardised first. A value near
    1 means the data cannot separate the term from lower-order ones (e.g. p*^2 da in a bank-to-bank
    manoeuvre where p* follows da)."""
    X = np.asarray(X, float)
    Z = (X - X.mean(axis=0)) / np.where(X.std(axis=0) > 0, X.std(axis=0), 1.0)
    n_in = Z.shape[1]
    cache = {}
    out = []
    for idx in terms:
        k = len(idx)
        if k not in cache:
            cols = [np.ones(Z.shape[0])]
            for order in range(1, k):
                for c in itertools.combinations_with_replacement(range(n_in), order):
                    cols.append(np.prod(Z[:, list(c)], axis=1))
            cache[k] = np.stack(cols, axis=1)
        L = cache[k]
        m = np.prod(Z[:, list(idx)], axis=1)
        coef, *_ = np.linalg.lstsq(L, m, rcond=None)
        var = np.var(m)
        out.append(1.0 - np.var(m - L @ coef) / var if var > 0 else 1.0)
    return np.asarray(out)


def terms_table(ts: TermStats, *, sort: str = "contribution") -> list[dict]:
    """The terms as JSON-serialisable rows, largest contribution first (``sort="contribution"``)
    or in :func:`term_index` order (``sort=None``)."""
    order = range(len(ts.keys))
    if sort == "contribution":
        order = sorted(order, key=lambda t: -np.nan_to_num(ts.contribution_pct[t], nan=-1.0))
    elif sort is not None:
        raise AeroderivError(f"terms_table: sort={sort!r}: expected 'contribution' or None")

    def f(x):
        x = float(x)
        return x if np.isfinite(x) else None

    return [{"key": ts.keys[t], "output": ts.outputs[t], "channels": list(ts.channels[t]),
             "mean": f(ts.mean[t]), "spread": f(ts.spread[t]), "rstd_pct": f(ts.rstd_pct[t]),
             "sample_std": f(ts.sample_std[t]), "contribution_pct": f(ts.contribution_pct[t]),
             "consistent": bool(ts.consistent[t]), "collinearity_r2": f(ts.collinearity_r2[t])}
            for t in order]
