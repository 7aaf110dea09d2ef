"""jaxopt LBFGS and NonlinearCG behind the shared driver. The only module that imports jaxopt.

jaxopt is no longer maintained (its import emits a DeprecationWarning, silenced here and only
here); it stays for comparison with the solvers the literature used. Keep every use of it in
this file so that it can be dropped in one place.

The solver's ``init_state``/``update`` run inside our ``lax.while_loop``: one iteration is one
jaxopt ``update`` (a full line-search iteration, several cost evaluations, counted in n_fun /
n_grad from jaxopt's own counters). Stopping: |grad| <= max(gtol |grad_0|, gtol_abs); a
non-finite cost or gradient gives NONFINITE (previous state kept); an update that leaves every
parameter unchanged gives STALLED (the next update would be the same).
"""

from __future__ import annotations

import dataclasses
import functools
import warnings
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
from jax.flatten_util import ravel_pytree
from jaxtyping import Array, Float, PyTree

with warnings.catch_warnings():
    warnings.filterwarnings(
        "ignore", message="JAXopt is no longer maintained", category=DeprecationWarning
    )
    import jaxopt

from .._errors import AeroderivError
from ._loop import RUNNING, Algorithm, RunOutput, gradient_tolerance, run_algorithm, tree_all_finite
from ._loop import bind_args
from ._status import Status

__all__ = [
    "LbfgsConfig",
    "NcgConfig",
    "JaxoptState",
    "lbfgs_algorithm",
    "ncg_algorithm",
    "lbfgs_run",
    "ncg_run",
]

LINESEARCHES = ("zoom", "backtracking", "hager-zhang")
NCG_METHODS = ("polak-ribiere", "fletcher-reeves", "hestenes-stiefel")


def _check_common(name, cfg):
    if cfg.gtol is not None and not (0.0 <= cfg.gtol < 1.0):
        raise AeroderivError(f"{name} gtol={cfg.gtol!r}: expected 0 <= gtol < 1 (relative)")
    if not cfg.gtol_abs >= 0.0:
        raise AeroderivError(f"{name} gtol_abs={cfg.gtol_abs!r}: expected >= 0")
    if cfg.linesearch not in LINESEARCHES:
        raise AeroderivError(
            f"{name} linesearch={cfg.linesearch!r}: expected one of {LINESEARCHES}"
        )
    if int(cfg.maxls) < 1:
        raise AeroderivError(f"{name} maxls={cfg.maxls!r}: expected >= 1")


@dataclasses.dataclass(frozen=True)
class LbfgsConfig:
    """jaxopt.LBFGS: ``history_size`` pairs kept, ``linesearch``, ``maxls`` trials per search."""

    history_size: int = 10
    linesearch: str = "zoom"
    maxls: int = 30
    max_stepsize: float = 1.0
    gtol: float | None = None
    gtol_abs: float = 0.0

    def __post_init__(self):
        _check_common("lbfgs", self)
        if int(self.history_size) < 1:
            raise AeroderivError(f"lbfgs history_size={self.history_size!r}: expected >= 1")


@dataclasses.dataclass(frozen=True)
class NcgConfig:
    """jaxopt.NonlinearCG: ``beta`` formula (its ``method``), ``linesearch``, ``maxls``,
    ``max_stepsize``."""

    beta: str = "polak-ribiere"
    linesearch: str = "zoom"
    maxls: int = 30
    max_stepsize: float = 1.0
    gtol: float | None = None
    gtol_abs: float = 0.0

    def __post_init__(self):
        _check_common("ncg", self)
        if self.beta not in NCG_METHODS:
            raise AeroderivError(f"ncg beta={self.beta!r}: expected one of {NCG_METHODS}")


class JaxoptState(NamedTuple):
    params: Any
    cost: jax.Array
    solver_state: Any
    k: jax.Array
    status: jax.Array
    n_fun: jax.Array
    n_grad: jax.Array
    gtol_abs: jax.Array


def _flat_norm(tree):
    w, _ = ravel_pytree(tree)
    return jnp.linalg.norm(w)


def _make(fun, config, kind: str) -> Algorithm:
    def solver():
        if kind == "lbfgs":
            return jaxopt.LBFGS(
                fun=fun,
                history_size=int(config.history_size),
                linesearch=config.linesearch,
                maxls=int(config.maxls),
                max_stepsize=float(config.max_stepsize),
            )
        return jaxopt.NonlinearCG(
            fun=fun,
            method=config.beta,
            linesearch=config.linesearch,
            maxls=int(config.maxls),
            max_stepsize=float(config.max_stepsize),
        )

    def init(params):
        w, _ = ravel_pytree(params)
        if not jnp.issubdtype(w.dtype, jnp.floating):
            raise AeroderivError(f"{kind}: parameters must be floating point, got {w.dtype}")
        dtype = w.dtype
        st = solver().init_state(params)
        cost = jnp.asarray(st.value, dtype)
        gnorm = _flat_norm(st.grad)
        tol = gradient_tolerance(gnorm, config.gtol, config.gtol_abs, dtype)
        finite = jnp.isfinite(cost) & tree_all_finite(st.grad) & tree_all_finite(params)
        status = jnp.where(
            ~finite,
            jnp.int32(Status.NONFINITE),
            jnp.where(gnorm <= tol, jnp.int32(Status.CONVERGED), jnp.int32(RUNNING)),
        )
        return JaxoptState(
            params=params,
            cost=cost,
            solver_state=st,
            k=jnp.int32(0),
            status=status.astype(jnp.int32),
            n_fun=jnp.asarray(st.num_fun_eval, jnp.int32),
            n_grad=jnp.asarray(st.num_grad_eval, jnp.int32),
            gtol_abs=tol,
        )

    def step(state: JaxoptState) -> JaxoptState:
        dtype = state.cost.dtype
        params, st = solver().update(state.params, state.solver_state)
        cost = jnp.asarray(st.value, dtype)
        finite = jnp.isfinite(cost) & tree_all_finite(st.grad) & tree_all_finite(params)
        w_old, _ = ravel_pytree(state.params)
        w_new, _ = ravel_pytree(params)
        stalled = jnp.all(w_old == w_new)
        converged = _flat_norm(st.grad) <= state.gtol_abs
        n_fun = jnp.asarray(st.num_fun_eval, jnp.int32)
        n_grad = jnp.asarray(st.num_grad_eval, jnp.int32)
        advanced = JaxoptState(
            params=params,
            cost=cost,
            solver_state=st,
            k=state.k + 1,
            status=jnp.where(converged, jnp.int32(Status.CONVERGED), jnp.int32(RUNNING)),
            n_fun=n_fun,
            n_grad=n_grad,
            gtol_abs=state.gtol_abs,
        )
        stop = ~finite | stalled
        held = state._replace(
            status=jnp.where(finite, jnp.int32(Status.STALLED), jnp.int32(Status.NONFINITE)),
            n_fun=n_fun,
            n_grad=n_grad,
        )
        return jax.tree_util.tree_map(lambda a, b: jnp.where(stop, a, b), held, advanced)

    return Algorithm(init=init, step=step)


def lbfgs_algorithm(fun, config: LbfgsConfig = LbfgsConfig()) -> Algorithm:
    """jaxopt.LBFGS minimising the scalar ``fun(params)``."""
    return _make(fun, config, "lbfgs")


def ncg_algorithm(fun, config: NcgConfig = NcgConfig()) -> Algorithm:
    """jaxopt.NonlinearCG minimising the scalar ``fun(params)``."""
    return _make(fun, config, "ncg")


@functools.partial(jax.jit, static_argnames=("fun", "config", "max_iters"))
def lbfgs_run(
    fun,
    params: PyTree[Float[Array, "..."]],
    config: LbfgsConfig = LbfgsConfig(),
    max_iters: int = 1000,
    args: PyTree[Array] | None = None,
) -> RunOutput:
    """jaxopt LBFGS on the scalar ``fun(params)`` or ``fun(params, args)`` (the data as traced
    arguments, as :func:`scg_run`), one jitted ``lax.while_loop``."""
    return run_algorithm(lbfgs_algorithm(bind_args(fun, args), config), params, max_iters)


@functools.partial(jax.jit, static_argnames=("fun", "config", "max_iters"))
def ncg_run(
    fun,
    params: PyTree[Float[Array, "..."]],
    config: NcgConfig = NcgConfig(),
    max_iters: int = 1000,
    args: PyTree[Array] | None = None,
) -> RunOutput:
    """jaxopt NonlinearCG on the scalar ``fun(params)`` or ``fun(params, args)`` (as
    :func:`scg_run`), one jitted ``lax.while_loop``."""
    return run_algorithm(ncg_algorithm(bind_args(fun, args), config), params, max_iters)
