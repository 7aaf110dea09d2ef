"""Derivatives of the network trained by output error: the PDM (Eqs. 16-24 by autodiff) and its
Hessians, with the statistics of Eq. 25, through :mod:`aeroderiv_jax.derivs`.

The network is differentiated at the samples of the output-error segments: chi = (beta, p*, r*,
da, dr) from the measured beta, p, r, the measured V and controls (p* = p b/(2V), r* = r b/(2V)).
The constant terms (CY_0, Cl_0, Cn_0) are, as in Table 2, the intercepts of the network's tangent
plane at each sample, C0(k) = f(chi_k) - sum_i (df/dchi_i)(k) chi_i(k), with the network's own
prediction f (an output-error fit has no measured coefficients). With several seeds the table
pools seeds and samples (``over="both"``) and a second table gives the spread of the seeds'
averages (``over="seeds"``).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from .._keys import short_channel
from ..derivs import pdm_seeds, results_table
from ..nn import predict_batch

__all__ = ["segment_regressors", "neural_oem_tables", "neural_oem_hessians"]


def segment_regressors(data, aircraft) -> np.ndarray:
    """(N, 5) chi = (beta, p*, r*, da, dr) at every sample of the segments of ``data``
    (:func:`aeroderiv_jax.oem.lateral_6dof_data`'s layout)."""
    z = np.concatenate(data.z, axis=0)
    u = np.concatenate(data.u, axis=0)
    V = u[:, 2]
    b = aircraft.span
    return np.column_stack([z[:, 0], z[:, 1] * b / (2 * V), z[:, 2] * b / (2 * V), u[:, 0], u[:, 1]])


def neural_oem_tables(result, X=None, *, model=None) -> dict:
    """``{"PDM": table, "PDM_seeds": table}``: Eq. 25 AVG and RSTD of every derivative (Table 2's
    keys) of ``result.model`` (a :class:`~aeroderiv_jax.neural_oem.NeuralOemResult`'s, leading
    seed axis; or ``model``, e.g. ``result.start``) over the samples ``X`` (default
    :func:`segment_regressors` of its data), pooled over the seeds, and the seeds' spread. Of
    the trained networks only the seeds whose run is ok enter (all of them if none is)."""
    if model is None:
        model = result.model
        ok = np.asarray(result.ok)
        if ok.any() and not ok.all():
            keep = np.flatnonzero(ok)
            model = model.replace(params=jax.tree_util.tree_map(lambda w: w[keep], model.params))
    X = segment_regressors(result.data, result.aircraft) if X is None else np.asarray(X, float)
    Xj = jnp.asarray(X)
    D = pdm_seeds(model, Xj)
    Yh = jax.vmap(lambda p: predict_batch(model.replace(params=p), Xj))(model.params)
    C = Yh - jnp.einsum("skji,ki->skj", D, Xj)
    ins, outs = model.inputs, model.outputs
    return {"PDM": results_table(D, C, ins, outs, over="both"),
            "PDM_seeds": results_table(D, C, ins, outs, over="seeds")}


def neural_oem_hessians(result, X=None) -> dict:
    """Second derivatives of the trained network (``jax.hessian`` vmapped over samples and seeds,
    :func:`aeroderiv_jax.derivs.pdm_seeds` with ``order=2``): per output ``{"Cl": {"p,da":
    {"avg", "rstd_pct"}, ...}}``, Eq. 25 over seeds and samples, the upper triangle. (The paper's
    one-neuron networks have rank-one Hessians; a general network gives general ones.)"""
    model = result.model
    X = segment_regressors(result.data, result.aircraft) if X is None else np.asarray(X, float)
    H = np.asarray(pdm_seeds(model, jnp.asarray(X), order=2))  # (seeds, samples, out, in, in)
    avg = H.mean(axis=(0, 1))
    sd = H.std(axis=(0, 1))
    names = [short_channel(i) for i in model.inputs]
    out = {}
    for j, o in enumerate(model.outputs):
        entries = {}
        for a in range(len(names)):
            for b in range(a, len(names)):
                m = float(avg[j, a, b])
                entries[f"{names[a]},{names[b]}"] = {
                    "avg": m, "rstd_pct": float(100 * sd[j, a, b] / abs(m)) if m else None}
        out[o] = entries
    return out
