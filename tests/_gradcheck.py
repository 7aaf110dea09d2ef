"""A reverse-mode gradient against central differences along random directions (float64).

``check_directional(cost, p, seed)``: J and its gradient at the pytree ``p`` by
``jax.value_and_grad``, then for ``n`` random unit directions d in the flattened parameters the
central difference (J(p + h d) - J(p - h d)) / 2h with h = eps^(1/3) max(1, |p|_inf) against
grad . d, within ``rtol`` of grad . d. Returns J, the gradient and the jitted cost (for the
caller's own per-element checks)."""

from __future__ import annotations

import jax
import jax.flatten_util
import jax.numpy as jnp
import numpy as np


def check_directional(cost_fn, p, seed: int, *, n: int = 3, rtol: float = 1e-6):
    cost = jax.jit(cost_fn)
    J, g = jax.jit(jax.value_and_grad(cost_fn))(p)
    assert np.isfinite(J)
    flat, unravel = jax.flatten_util.ravel_pytree(p)
    gflat = jax.flatten_util.ravel_pytree(g)[0]
    eps = np.finfo(np.float64).eps
    rng = np.random.default_rng(seed)
    for _ in range(n):
        d = rng.standard_normal(flat.shape)
        d /= np.linalg.norm(d)
        h = eps ** (1 / 3) * max(1.0, float(jnp.max(jnp.abs(flat))))
        fd = (cost(unravel(flat + h * d)) - cost(unravel(flat - h * d))) / (2 * h)
        ad = float(gflat @ d)
        assert abs(fd - ad) <= rtol * abs(ad), (fd, ad)
    return J, g, cost
