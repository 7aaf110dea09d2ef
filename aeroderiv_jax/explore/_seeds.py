"""The seed axis of a model under exploration, and the warning for the paper's architecture.

A model explored here may carry a leading seed axis (a study) or not (one fit); every function
of :mod:`aeroderiv_jax.explore` works on the seed axis and can pick seeds (``ok``).
"""

from __future__ import annotations

import warnings

import jax.numpy as jnp
import numpy as np

from .._errors import AeroderivError
from ..nn import Model

__all__ = ["RankOneHessianWarning", "with_seed_axis", "bottleneck_width", "warn_rank_one", "select_seeds"]


class RankOneHessianWarning(UserWarning):
    """Second or higher derivatives asked of a network whose first hidden layer has one neuron."""


def _own_ndim(model: Model) -> int:
    return 2 if model.layout == "joint" else 3


def with_seed_axis(model: Model) -> Model:
    """The model with a leading seed axis (a single model becomes a study of one seed)."""
    extra = np.ndim(model.params[0]) - _own_ndim(model)
    if extra == 1:
        return model
    if extra == 0:
        return model.replace(params=tuple(jnp.asarray(w)[None] for w in model.params))
    raise AeroderivError(f"model params: first weight matrix has shape {np.shape(model.params[0])}; "
                         f"expected ([seeds,] {'outputs, ' if model.layout == 'per_output' else ''}n+1, m)")


def bottleneck_width(model: Model) -> int:
    """Width of the first hidden layer (1 for the paper's architecture; the inputs' count for a
    network with no hidden layer)."""
    return int(np.shape(model.params[0])[-1]) if len(model.params) > 1 else 0


def warn_rank_one(model: Model, what: str) -> bool:
    if bottleneck_width(model) == 1:
        warnings.warn(
            f"{what}: the first hidden layer has a single neuron (the paper's inputs -> 1 -> ... "
            "architecture), so every Hessian of this network is rank one, g''(a) u u^T, and its "
            "higher-order terms are fixed by the first-order weights: they say nothing about the "
            "aerodynamics. Train a general network (e.g. arch='per_output:8,8') for higher-order "
            "work.",
            RankOneHessianWarning,
            stacklevel=3,
        )
        return True
    return False


def select_seeds(model: Model, ok) -> tuple[Model, np.ndarray]:
    """The model with a seed axis, restricted to the seeds ``ok`` selects, and their indices."""
    m = with_seed_axis(model)
    n = int(np.shape(m.params[0])[0])
    if ok is None:
        return m, np.arange(n)
    ok = np.asarray(ok, bool)
    if ok.shape != (n,):
        raise AeroderivError(f"ok has shape {ok.shape}; expected ({n},) seeds")
    if not ok.any():
        raise AeroderivError("no seed selected (ok is all False)")
    idx = np.flatnonzero(ok)
    return m.replace(params=tuple(jnp.asarray(w)[idx] for w in m.params)), idx
