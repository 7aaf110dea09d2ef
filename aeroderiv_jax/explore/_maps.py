"""Derivative maps of every order at every seed and sample: first, second (``jax.hessian``
semantics), third (nested ``jax.jacfwd``), and Taylor coefficients along a direction
(``jax.experimental.jet``)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import ArrayLike, Bool, Float

from .._errors import AeroderivError
from ..derivs import pdm_seeds
from ..nn import Model, predict_scaled, scale, unscale
from ._seeds import select_seeds, warn_rank_one

__all__ = ["derivative_maps", "hessian_maps", "third_maps", "taylor_along"]


def derivative_maps(model: Model, X: Float[ArrayLike, "samples inputs"], order: int = 1, *,
                    ok: Bool[ArrayLike, " seeds"] | None = None) -> Float[np.ndarray, "seeds samples outputs *inputs"]:
    """Derivatives of ``order`` 1, 2 or 3 at every seed and row of ``X`` (physical units):
    (seeds, samples, n_out) + (n_in,) * order. ``ok`` selects seeds (e.g. ``StudyResult.ok``)."""
    if order >= 2:
        warn_rank_one(model, f"derivatives of order {order}")
    m, _ = select_seeds(model, ok)
    return np.asarray(pdm_seeds(m, X, order))


def hessian_maps(model: Model, X: Float[ArrayLike, "samples inputs"], *, ok: Bool[ArrayLike, " seeds"] | None = None
                 ) -> Float[np.ndarray, "seeds samples outputs inputs inputs"]:
    """Second derivatives d2 output_j / d x_a d x_b at every seed and sample:
    (seeds, samples, n_out, n_in, n_in), symmetric in the last two axes."""
    warn_rank_one(model, "hessian_maps")
    m, _ = select_seeds(model, ok)
    return np.asarray(pdm_seeds(m, X, 2))


def third_maps(model: Model, X: Float[ArrayLike, "samples inputs"], *, ok: Bool[ArrayLike, " seeds"] | None = None
               ) -> Float[np.ndarray, "seeds samples outputs inputs inputs inputs"]:
    """Third derivatives (nested ``jax.jacfwd``): (seeds, samples, n_out, n_in, n_in, n_in)."""
    warn_rank_one(model, "third_maps")
    m, _ = select_seeds(model, ok)
    return np.asarray(pdm_seeds(m, X, 3))


def taylor_along(model: Model, X: Float[ArrayLike, "samples inputs"], direction: Float[ArrayLike, " inputs"],
                 order: int = 3, *, ok: Bool[ArrayLike, " seeds"] | None = None
                 ) -> Float[np.ndarray, "seeds samples order outputs"]:
    """d^k/dt^k of the outputs along x + t v at t = 0, k = 1..order, by ``jax.experimental.jet``
    (one Taylor-mode pass instead of the n_in^k entries of a k-th derivative tensor).

    ``direction`` v: (n_in,) in physical units (e.g. a unit step in beta with dr following at
    a fixed ratio). Returns (seeds, samples, order, n_out); entry k-1 equals the k-th derivative
    tensor contracted k times with v.
    """
    from jax.experimental import jet

    if order >= 2:
        warn_rank_one(model, "taylor_along")
    if not isinstance(order, (int, np.integer)) or order < 1:
        raise AeroderivError(f"taylor_along: order={order!r}: expected an integer >= 1")
    m, _ = select_seeds(model, ok)
    dt = m.params[0].dtype
    X = jnp.asarray(X, dt)
    v = jnp.asarray(direction, dt)
    if X.ndim != 2 or v.shape != (X.shape[1],):
        raise AeroderivError(f"taylor_along: X {X.shape} and direction {v.shape} do not conform")
    series = (v,) + (jnp.zeros_like(v),) * (int(order) - 1)

    @jax.jit
    def run(params, X):
        def one(p, x):
            mm = m.replace(params=p)

            def f(z):
                # predict() without its far-out-of-range clip: jet's rule for min/max does not
                # broadcast a scalar bound (JAX 0.10), and the clip is inactive at any real input
                return unscale(mm.y_scaling, predict_scaled(mm, scale(mm.x_scaling, z)))

            _, terms = jet.jet(f, (x,), (series,))
            return jnp.stack(terms)

        return jax.vmap(lambda p: jax.vmap(lambda x: one(p, x))(X))(params)

    return np.asarray(run(m.params, X))
