"""Eq. 15 with a hand-written backward sweep on samples-minor arrays: the fused kernel.

The cost and gradient of one network (Eqs. 4-15) as :func:`aeroderiv_jax.train.cost` and
``jax.grad`` compute them, rearranged for a CPU's vector units: the samples are the last
(contiguous) axis, the tiny inner products (dimensions 1 to 16) are written out so that XLA fuses
them into the element-wise loops, tanh is evaluated once per forward pass and its derivative
taken from the stored activation as (gain/2)(1 - f^2). Equal to the autodiff cost to rounding.
"""

from __future__ import annotations

from collections.abc import Callable

import jax
import jax.numpy as jnp
from jaxtyping import Array, Float

__all__ = ["fused_cost"]

_UNROLL_MAX = 16


def _contract(w, x):
    """sum_i w[i, j] x[i, :] for w (n_in, n_out), x (n_in, P) -> (n_out, P).

    For inner dimensions up to 16 the sum is written out, so that XLA fuses it into the
    element-wise loop that follows (activation, residual) instead of calling a matrix product
    with an inner dimension of 1 to 16.
    """
    if w.shape[0] > _UNROLL_MAX:
        return w.T @ x
    acc = w[0][:, None] * x[0][None, :]
    for i in range(1, w.shape[0]):
        acc = acc + w[i][:, None] * x[i][None, :]
    return acc


def _contract_back(w, d):
    """sum_j w[i, j] d[j, :] for w (n_in, n_out), d (n_out, P) -> (n_in, P)."""
    if w.shape[1] > _UNROLL_MAX:
        return w @ d
    acc = w[:, 0][:, None] * d[0][None, :]
    for j in range(1, w.shape[1]):
        acc = acc + w[:, j][:, None] * d[j][None, :]
    return acc


def _outer_sum(x, d):
    """dE/dw = sum_p [-1; x][:, p] d[:, p]^T for w = [bias row; weights] (the bias input is -1):
    (n_in + 1, n_out), a matrix product over the samples axis and a row sum for the bias.
    (Measured: faster here than a broadcast-multiply-and-reduce, which XLA rewrites into a
    product of its own after materialising the broadcast.)"""
    return jnp.concatenate([-jnp.sum(d, axis=1)[None, :], x @ d.T], axis=0)


def _forward_T(params, XT, gain):
    """Eqs. 4-14 on samples-minor data: XT (n_in, P) -> z (n_out, P) and every layer's output."""
    xs = [XT]
    x = XT
    for w in params[:-1]:
        # row 0 of w multiplies the bias input -1 (Eq. 4); f(a) = tanh(gain a / 2) (Eq. 8)
        x = jnp.tanh(0.5 * gain * (_contract(w[1:], x) - w[0][:, None]))
        xs.append(x)
    z = _contract(params[-1][1:], x) - params[-1][0][:, None]
    return z, xs


def fused_cost(
    gain: float = 1.0,
) -> Callable[[tuple, Float[Array, "inputs samples"], Float[Array, "outputs samples"]],
              Float[Array, ""]]:
    """Eq. 15 for one network on samples-minor scaled data, with a hand-written backward sweep.

    Returns ``cost(params, XT, YT)`` = 1/(2P) sum (d - z)^2 with ``XT`` (n_in, P) and ``YT``
    (n_out, P) the transposes of :func:`aeroderiv_jax.train.cost`'s ``Xn`` and ``Yn``, equal to
    it to rounding, and differentiable (``jax.grad``) with respect to ``params`` through a
    ``jax.custom_vjp``: the forward pass keeps each layer's output f, the backward pass runs the
    chain rule layer by layer with f' = (gain/2)(1 - f^2) taken from the kept f (tanh is
    evaluated once per forward pass, never in the backward one), on arrays whose last axis is
    the samples. The data get zero cotangents (they are not trained).
    """
    gain = float(gain)

    @jax.custom_vjp
    def cost(params, XT, YT):
        z, _ = _forward_T(params, XT, gain)
        r = z - YT
        return 0.5 * jnp.sum(r * r) / XT.shape[1]

    def fwd(params, XT, YT):
        z, xs = _forward_T(params, XT, gain)
        r = z - YT
        n = XT.shape[1]
        return 0.5 * jnp.sum(r * r) / n, (params, xs, r / n, XT, YT)

    def bwd(res, g):
        params, xs, e, XT, YT = res
        d = g * e  # dE / d(pre-activation) of the current layer, (n_{k+1}, P)
        grads = [None] * len(params)
        for k in range(len(params) - 1, -1, -1):
            x = xs[k]
            grads[k] = _outer_sum(x, d)
            if k > 0:
                d = _contract_back(params[k][1:], d) * ((0.5 * gain) * (1.0 - x * x))
        return tuple(grads), jnp.zeros_like(XT), jnp.zeros_like(YT)

    cost.defvjp(fwd, bwd)
    return cost
