"""Derivatives across seeds beside those across samples (Eq. 25 three ways, percentile bands)."""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float

from .._errors import AeroderivError
from ..nn import Model

__all__ = ["SeedStats", "seed_statistics"]


class SeedStats(NamedTuple):
    """Derivative statistics over seeds beside those over samples (:func:`seed_statistics`).

    Shapes with S the seeds kept (``seeds``), N samples, and (n_out, n_in) the derivative matrix
    (d output / d input, physical units); constants C0 (Table 2's CY0, Cl0, Cn0) per output.

    ``derivs`` (S, N, n_out, n_in) PDM at every seed and sample, ``constants`` (S, N, n_out);
    ``per_seed_*`` (S, ...) AVG and RSTD % (Eq. 25) over the samples of each seed;
    ``seed_*`` over the seeds of the seeds' sample averages: AVG, std, RSTD %, and ``seed_bands``
    (q, ...) their percentiles at ``percentiles``; ``pooled_*`` over seeds and samples together;
    ``sample_bands`` (q, N, n_out, n_in) percentiles over the seeds at every sample;
    ``tables`` results tables (keys ``CY_beta`` ...) for ``"pooled"`` and ``"seeds"``.
    """

    seeds: np.ndarray
    percentiles: tuple
    derivs: np.ndarray
    constants: np.ndarray
    per_seed_avg: np.ndarray
    per_seed_rstd: np.ndarray
    per_seed_const_avg: np.ndarray
    per_seed_const_rstd: np.ndarray
    seed_avg: np.ndarray
    seed_std: np.ndarray
    seed_rstd: np.ndarray
    seed_bands: np.ndarray
    seed_const_avg: np.ndarray
    seed_const_std: np.ndarray
    seed_const_rstd: np.ndarray
    seed_const_bands: np.ndarray
    pooled_avg: np.ndarray
    pooled_rstd: np.ndarray
    pooled_const_avg: np.ndarray
    pooled_const_rstd: np.ndarray
    sample_bands: np.ndarray
    tables: dict



def seed_statistics(model: Model, X: Float[Array, "samples inputs"], Y: Float[Array, "samples outputs"],
                    *, ok: Bool[Array, " seeds"] | None = None,
                    percentiles=(5.0, 25.0, 50.0, 75.0, 95.0)) -> SeedStats:
    """Derivatives across seeds beside those across samples, for a model with a seed axis.

    PDM (:func:`aeroderiv_jax.derivs.pdm_seeds`) at every sample of ``X`` (physical inputs) and
    the constant terms (:func:`aeroderiv_jax.derivs.constants`, with the measured ``Y``) for the
    seeds where ``ok`` is True (default: all), then Eq. 25 (population std, RSTD = 100 std/|AVG|)
    three ways - over each seed's samples; over the seeds of the seeds' sample averages, with
    percentile bands (``numpy.percentile``, linear interpolation); pooled - and the band over
    the seeds at every sample. See :class:`SeedStats`.
    """
    from ..derivs import constants, pdm_seeds, results_table

    n = int(np.shape(model.params[0])[0])
    ok = np.ones(n, bool) if ok is None else np.asarray(ok, bool)
    if ok.shape != (n,):
        raise AeroderivError(f"seed_statistics: ok has shape {ok.shape}; expected ({n},)")
    if not ok.any():
        raise AeroderivError("seed_statistics: no seed to average (every seed failed)")
    idx = np.flatnonzero(ok)
    m = model.replace(params=tuple(jnp.asarray(w)[idx] for w in model.params))
    X = np.asarray(X)
    D = np.asarray(pdm_seeds(m, X))
    C = np.asarray(constants(D, X, Y))
    q = tuple(float(v) for v in percentiles)

    def eq25(v, axis):
        avg = np.mean(v, axis=axis)
        std = np.std(v, axis=axis)
        with np.errstate(divide="ignore", invalid="ignore"):
            return avg, std, 100.0 * std / np.abs(avg)

    ps_avg, _, ps_rstd = eq25(D, 1)
    pc_avg, _, pc_rstd = eq25(C, 1)
    s_avg, s_std, s_rstd = eq25(ps_avg, 0)
    sc_avg, sc_std, sc_rstd = eq25(pc_avg, 0)
    b_avg, _, b_rstd = eq25(D, (0, 1))
    bc_avg, _, bc_rstd = eq25(C, (0, 1))
    tables = {
        "pooled": results_table(D, C, model.inputs, model.outputs, over="both"),
        "seeds": results_table(D, C, model.inputs, model.outputs, over="seeds"),
    }
    return SeedStats(
        seeds=idx, percentiles=q, derivs=D, constants=C,
        per_seed_avg=ps_avg, per_seed_rstd=ps_rstd, per_seed_const_avg=pc_avg,
        per_seed_const_rstd=pc_rstd,
        seed_avg=s_avg, seed_std=s_std, seed_rstd=s_rstd,
        seed_bands=np.percentile(ps_avg, q, axis=0),
        seed_const_avg=sc_avg, seed_const_std=sc_std, seed_const_rstd=sc_rstd,
        seed_const_bands=np.percentile(pc_avg, q, axis=0),
        pooled_avg=b_avg, pooled_rstd=b_rstd, pooled_const_avg=bc_avg, pooled_const_rstd=bc_rstd,
        sample_bands=np.percentile(D, q, axis=0),
        tables=tables,
    )
