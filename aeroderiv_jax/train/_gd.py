"""Gradient descent ("gradient learning", the paper's comparison in Table 1), with momentum.

    v_{k+1} = m v_k - eta E'(w_k),    w_{k+1} = w_k + v_{k+1}

(m = 0: plain gradient descent with learning rate eta). One cost-and-gradient evaluation per
iteration. A learning rate that is too large shows as a cost that grows: the run stops with
``DIVERGED`` once E(w_{k+1}) > E(w_1) + diverge_factor max(|E(w_1)|, tiny), or ``NONFINITE``
if it reached inf/NaN first; either way the parameters before the bad step are kept.
Convergence: |E'(w_k)| <= max(gtol |E'(w_1)|, gtol_abs) (gtol default sqrt(eps)).
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.flatten_util import ravel_pytree
from jaxtyping import Array, Float, PyTree

from .._errors import AeroderivError
from ._loop import RUNNING, Algorithm, RunOutput, gradient_tolerance, run_algorithm
from ._loop import bind_args
from ._status import Status

__all__ = ["GdConfig", "GdState", "gd_init", "gd_step", "gd_run", "gd_algorithm"]


@dataclasses.dataclass(frozen=True)
class GdConfig:
    """``learning_rate`` eta > 0, ``momentum`` m in [0, 1), ``diverge_factor`` (None: off)."""

    learning_rate: float = 0.1
    momentum: float = 0.0
    gtol: float | None = None
    gtol_abs: float = 0.0
    diverge_factor: float | None = 1e6

    def __post_init__(self):
        if not self.learning_rate > 0.0:
            raise AeroderivError(f"gd learning_rate={self.learning_rate!r}: expected > 0")
        if not (0.0 <= self.momentum < 1.0):
            raise AeroderivError(f"gd momentum={self.momentum!r}: expected 0 <= momentum < 1")
        if self.gtol is not None and not (0.0 <= self.gtol < 1.0):
            raise AeroderivError(f"gd gtol={self.gtol!r}: expected 0 <= gtol < 1 (relative)")
        if not self.gtol_abs >= 0.0:
            raise AeroderivError(f"gd gtol_abs={self.gtol_abs!r}: expected >= 0")
        if self.diverge_factor is not None and not self.diverge_factor > 0.0:
            raise AeroderivError(f"gd diverge_factor={self.diverge_factor!r}: expected > 0")


class GdState(NamedTuple):
    params: Any
    cost: jax.Array
    grad: jax.Array  # E'(w_k), flat
    velocity: jax.Array  # v_k, flat
    cost0: jax.Array
    k: jax.Array
    status: jax.Array
    n_fun: jax.Array
    n_grad: jax.Array
    gtol_abs: jax.Array


def gd_init(fun, params, config: GdConfig = GdConfig()) -> GdState:
    w, unravel = ravel_pytree(params)
    if not jnp.issubdtype(w.dtype, jnp.floating):
        raise AeroderivError(f"gd: parameters must be floating point, got {w.dtype}")
    dtype = w.dtype
    E, g = jax.value_and_grad(lambda v: fun(unravel(v)))(w)
    E = jnp.asarray(E, dtype)
    gnorm = jnp.linalg.norm(g)
    tol = gradient_tolerance(gnorm, config.gtol, config.gtol_abs, dtype)
    finite = jnp.isfinite(E) & jnp.all(jnp.isfinite(g)) & jnp.all(jnp.isfinite(w))
    status = jnp.where(
        ~finite,
        jnp.int32(Status.NONFINITE),
        jnp.where(gnorm <= tol, jnp.int32(Status.CONVERGED), jnp.int32(RUNNING)),
    )
    return GdState(
        params=unravel(w),
        cost=E,
        grad=g,
        velocity=jnp.zeros_like(w),
        cost0=E,
        k=jnp.int32(0),
        status=status.astype(jnp.int32),
        n_fun=jnp.int32(1),
        n_grad=jnp.int32(1),
        gtol_abs=tol,
    )


def gd_step(fun, state: GdState, config: GdConfig = GdConfig()) -> GdState:
    w, unravel = ravel_pytree(state.params)
    dtype = w.dtype
    v = config.momentum * state.velocity - config.learning_rate * state.grad
    w_new = w + v
    E_new, g_new = jax.value_and_grad(lambda u: fun(unravel(u)))(w_new)
    E_new = jnp.asarray(E_new, dtype)
    nonfinite = (
        ~jnp.isfinite(E_new) | ~jnp.all(jnp.isfinite(g_new)) | ~jnp.all(jnp.isfinite(w_new))
    )
    if config.diverge_factor is None:
        diverged = jnp.asarray(False)
    else:
        tiny = jnp.asarray(np.finfo(dtype).tiny, dtype)
        bound = state.cost0 + config.diverge_factor * jnp.maximum(jnp.abs(state.cost0), tiny)
        diverged = E_new > bound
    converged = jnp.linalg.norm(g_new) <= state.gtol_abs
    advanced = GdState(
        params=unravel(w_new),
        cost=E_new,
        grad=g_new,
        velocity=v,
        cost0=state.cost0,
        k=state.k + 1,
        status=jnp.where(converged, jnp.int32(Status.CONVERGED), jnp.int32(RUNNING)),
        n_fun=state.n_fun + 1,
        n_grad=state.n_grad + 1,
        gtol_abs=state.gtol_abs,
    )
    stop = nonfinite | diverged
    held = state._replace(
        status=jnp.where(nonfinite, jnp.int32(Status.NONFINITE), jnp.int32(Status.DIVERGED)),
        n_fun=state.n_fun + 1,
        n_grad=state.n_grad + 1,
    )
    return jax.tree_util.tree_map(lambda a, b: jnp.where(stop, a, b), held, advanced)


def gd_algorithm(fun, config: GdConfig = GdConfig()) -> Algorithm:
    return Algorithm(
        init=lambda params: gd_init(fun, params, config),
        step=lambda state: gd_step(fun, state, config),
    )


@functools.partial(jax.jit, static_argnames=("fun", "config", "max_iters"))
def gd_run(
    fun,
    params: PyTree[Float[Array, "..."]],
    config: GdConfig = GdConfig(),
    max_iters: int = 1000,
    args: PyTree[Array] | None = None,
) -> RunOutput:
    """Gradient descent for at most ``max_iters`` iterations as one jitted ``lax.while_loop``.

    ``fun(params)``, or ``fun(params, args)`` with the data ``args`` as traced arguments (a new
    data set of the same shapes reuses the compiled program), as :func:`scg_run`.
    """
    return run_algorithm(gd_algorithm(bind_args(fun, args), config), params, max_iters)
