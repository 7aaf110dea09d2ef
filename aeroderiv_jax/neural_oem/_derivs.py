"""Derivatives of the network trained by output error: the PDM (Eqs. 16-24 by autodiff) and its
Hessians, with the statistics of Eq. 25, through :mod:`aeroderiv_jax.derivs`.

The network is differentiated at the samples of the output-error segments, in the variables of
its equations (:mod:`._equations`, chosen by the network's outputs): chi = (beta, p*, r*, da, dr)
from the measured beta, p, r, the measured V and controls (p* = p b/(2V), r* = r b/(2V)) for the
lateral equations, chi = (vhat, alpha, qhat, de) from the measured V, alpha, q and de (vhat =
V/V0, qhat = q cbar/V0) for the HFB-320's, whose keys are TC04's (CD_V, CL_alpha, Cm_q, Cm_de,
...). The constant terms (CY_0, Cl_0, Cn_0; CD_0, CL_0, Cm_0) are, as in Table 2, the intercepts
of the network's tangent plane at each sample, C0(k) = f(chi_k) - sum_i (df/dchi_i)(k) chi_i(k),
with the network's own prediction f (an output-error fit has no measured coefficients). With
several seeds the table pools seeds and samples (``over="both"``) and a second table gives the
spread of the seeds' averages (``over="seeds"``).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from .._errors import AeroderivError
from .._keys import short_channel
from ..aircraft import ATTAS
from ..derivs import pdm_seeds, results_table
from ..nn import predict_batch
from ._equations import EQUATIONS, equations_of, key_names

__all__ = ["segment_regressors", "neural_oem_tables", "neural_oem_hessians"]


def segment_regressors(data, aircraft=ATTAS, *, equations: str = "lateral_6dof") -> np.ndarray:
    """The network's inputs at every sample of the segments of ``data``: (N, 5) chi = (beta, p*,
    r*, da, dr) for ``equations="lateral_6dof"`` (:func:`aeroderiv_jax.oem.lateral_6dof_data`'s
    layout; ``aircraft``'s span), (N, 4) chi = (vhat, alpha, qhat, de) for
    ``"hfb320_longitudinal"`` (:func:`aeroderiv_jax.oem.tc04_data`'s layout)."""
    if equations not in EQUATIONS:
        raise AeroderivError(f"segment_regressors: equations={equations!r}: expected one of "
                             f"{', '.join(EQUATIONS)}")
    return EQUATIONS[equations].regressors(data, aircraft)


def _regressors(result, model):
    return equations_of(model).regressors(result.data, result.aircraft)


def neural_oem_tables(result, X=None, *, model=None) -> dict:
    """``{"PDM": table, "PDM_seeds": table}``: Eq. 25 AVG and RSTD of every derivative (Table 2's
    keys; TC04's for the longitudinal network) of ``result.model`` (a
    :class:`~aeroderiv_jax.neural_oem.NeuralOemResult`'s, leading seed axis; or ``model``, e.g.
    ``result.start``) over the samples ``X`` (default :func:`segment_regressors` of its data in
    its equations' variables), pooled over the seeds, and the seeds' spread. Of the trained
    networks only the seeds whose run is ok enter (all of them if none is)."""
    if model is None:
        model = result.model
        ok = np.asarray(result.ok)
        if ok.any() and not ok.all():
            keep = np.flatnonzero(ok)
            model = model.replace(params=jax.tree_util.tree_map(lambda w: w[keep], model.params))
    X = _regressors(result, model) if X is None else np.asarray(X, float)
    Xj = jnp.asarray(X)
    D = pdm_seeds(model, Xj)
    Yh = jax.vmap(lambda p: predict_batch(model.replace(params=p), Xj))(model.params)
    C = Yh - jnp.einsum("skji,ki->skj", D, Xj)
    ins, outs = key_names(model), model.outputs
    return {"PDM": results_table(D, C, ins, outs, over="both"),
            "PDM_seeds": results_table(D, C, ins, outs, over="seeds")}


def neural_oem_hessians(result, X=None) -> dict:
    """Second derivatives of the trained network (``jax.hessian`` vmapped over samples and seeds,
    :func:`aeroderiv_jax.derivs.pdm_seeds` with ``order=2``): per output ``{"Cl": {"p,da":
    {"avg", "rstd_pct"}, ...}}``, Eq. 25 over seeds and samples, the upper triangle. (The paper's
    one-neuron networks have rank-one Hessians; a general network gives general ones.)"""
    model = result.model
    X = _regressors(result, model) if X is None else np.asarray(X, float)
    H = np.asarray(pdm_seeds(model, jnp.asarray(X), order=2))  # (seeds, samples, out, in, in)
    avg = H.mean(axis=(0, 1))
    sd = H.std(axis=(0, 1))
    names = [short_channel(i) for i in key_names(model)]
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
