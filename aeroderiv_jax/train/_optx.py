"""optimistix solvers behind the shared driver: BFGS on Eq. 15, a least-squares solver on the
residual vector (d - z)/sqrt(P) (whose half squared norm is Eq. 15 exactly).

The solver's own ``init``/``step`` are called here inside our ``lax.while_loop`` (instead of
``optimistix.minimise``), so that the cost is recorded at every iteration and a run can be
chunked. One iteration is one optimistix step, i.e. one trial point: optimistix's BFGS
(backtracking Armijo search) and Levenberg-Marquardt (trust region) may reject a trial, in
which case the parameters and the cost stay as they were. ``n_fun`` counts trial points,
``n_grad`` gradients (BFGS, accepted steps) or Jacobians (least squares, every trial).

The first optimistix step only evaluates the function at y0; it is taken in ``init``, so that
the state after ``init`` holds E(y0) and its gradient like the other methods.

Stopping: |grad| <= max(gtol |grad_0|, gtol_abs) as for SCG, or optimistix's own Cauchy test
on the change of y and f with ``rtol``, ``atol`` (default: eps of the dtype, i.e. the change
is at rounding level), both CONVERGED; an optimistix failure is SOLVER_FAILED; a non-finite
accepted cost or gradient NONFINITE (the previous state is kept).
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Any, NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import lineax as lx
import numpy as np
import optimistix as optx
from jax.flatten_util import ravel_pytree
from jaxtyping import Array, Float, PyTree

from .._errors import AeroderivError
from ._loop import RUNNING, Algorithm, RunOutput, gradient_tolerance, run_algorithm, tree_all_finite
from ._loop import bind_args
from ._status import Status

__all__ = [
    "BfgsConfig",
    "LmConfig",
    "OptxState",
    "bfgs_algorithm",
    "lm_algorithm",
    "bfgs_run",
    "lm_run",
]

LEAST_SQUARES_SOLVERS = ("levenberg_marquardt", "gauss_newton")


def _check_common(name, cfg):
    for field in ("rtol", "atol"):
        v = getattr(cfg, field)
        if v is not None and not v >= 0.0:
            raise AeroderivError(f"{name} {field}={v!r}: expected >= 0")
    if cfg.gtol is not None and not (0.0 <= cfg.gtol < 1.0):
        raise AeroderivError(f"{name} gtol={cfg.gtol!r}: expected 0 <= gtol < 1 (relative)")
    if not cfg.gtol_abs >= 0.0:
        raise AeroderivError(f"{name} gtol_abs={cfg.gtol_abs!r}: expected >= 0")


@dataclasses.dataclass(frozen=True)
class BfgsConfig:
    """optimistix.BFGS: ``rtol``/``atol`` of its Cauchy termination (None: eps), gradient tol."""

    rtol: float | None = None
    atol: float | None = None
    gtol: float | None = None
    gtol_abs: float = 0.0

    def __post_init__(self):
        _check_common("bfgs", self)


@dataclasses.dataclass(frozen=True)
class LmConfig:
    """optimistix least squares on the residuals: ``solver`` "levenberg_marquardt" (default)
    or "gauss_newton"; ``jac`` "fwd" (n_weights JVPs, default) or "bwd"; ``linear_solver``
    "cholesky" (normal equations (J^T J + lambda I) d = J^T r, default) or "qr" (QR of the
    stacked [J; sqrt(lambda) I], better conditioned but about 100 times slower on CPU for a
    paper-size network: XLA's CPU QR is slow)."""

    rtol: float | None = None
    atol: float | None = None
    gtol: float | None = None
    gtol_abs: float = 0.0
    solver: str = "levenberg_marquardt"
    jac: str = "fwd"
    linear_solver: str = "cholesky"

    def __post_init__(self):
        _check_common("lm", self)
        if self.solver not in LEAST_SQUARES_SOLVERS:
            raise AeroderivError(
                f"lm solver={self.solver!r}: expected one of {LEAST_SQUARES_SOLVERS}"
            )
        if self.jac not in ("fwd", "bwd"):
            raise AeroderivError(f"lm jac={self.jac!r}: expected 'fwd' or 'bwd'")
        if self.linear_solver not in ("cholesky", "qr"):
            raise AeroderivError(
                f"lm linear_solver={self.linear_solver!r}: expected 'cholesky' or 'qr'"
            )


class OptxState(NamedTuple):
    params: Any
    cost: jax.Array
    solver_state: Any  # the array part of the optimistix state
    k: jax.Array
    status: jax.Array
    n_fun: jax.Array
    n_grad: jax.Array
    gtol_abs: jax.Array


def _is_shape(x):
    return isinstance(x, jax.ShapeDtypeStruct)


def _dtype_of(params):
    w, _ = ravel_pytree(params)
    if not jnp.issubdtype(w.dtype, jnp.floating):
        raise AeroderivError(f"optimistix: parameters must be floating point, got {w.dtype}")
    return w.dtype


def _tree_norm(tree):
    w, _ = ravel_pytree(tree)
    return jnp.linalg.norm(w)


def _make(fun, config, least_squares: bool) -> Algorithm:
    """Algorithm over an optimistix solver; ``fun`` is the cost (BFGS) or the residual (lm)."""
    tags = frozenset()

    def fn(y, args):
        return fun(y), None

    def solver_for(dtype):
        eps = float(np.finfo(dtype).eps)
        rtol = eps if config.rtol is None else config.rtol
        atol = eps if config.atol is None else config.atol
        if not least_squares:
            return optx.BFGS(rtol=rtol, atol=atol), {}
        if config.linear_solver == "qr":
            linear_solver = lx.QR()
        else:
            linear_solver = lx.Normal(lx.Cholesky())
        cls = optx.GaussNewton if config.solver == "gauss_newton" else optx.LevenbergMarquardt
        return cls(rtol=rtol, atol=atol, linear_solver=linear_solver), {"jac": config.jac}

    def cost_and_grad(st):
        if least_squares:
            return st.f_info.as_min(), st.f_info.compute_grad()
        return st.f_info.f, st.f_info.grad

    def full_init(y):
        dtype = _dtype_of(y)
        solver, options = solver_for(dtype)
        out = jax.eval_shape(fun, y)
        f_struct = jax.ShapeDtypeStruct(out.shape, out.dtype)
        st = solver.init(fn, y, None, options, f_struct, None, tags)
        y, st, _ = solver.step(fn, y, None, options, st, tags)  # evaluates f at y0, accepts
        return y, st

    def init(params):
        dtype = _dtype_of(params)
        y, st = full_init(params)
        cost, grad = cost_and_grad(st)
        cost = jnp.asarray(cost, dtype)
        gnorm = _tree_norm(grad)
        tol = gradient_tolerance(gnorm, config.gtol, config.gtol_abs, dtype)
        finite = jnp.isfinite(cost) & tree_all_finite(grad) & tree_all_finite(params)
        failed = st.result != optx.RESULTS.successful
        status = jnp.where(
            ~finite,
            jnp.int32(Status.NONFINITE),
            jnp.where(
                gnorm <= tol,
                jnp.int32(Status.CONVERGED),
                jnp.where(failed, jnp.int32(Status.SOLVER_FAILED), jnp.int32(RUNNING)),
            ),
        )
        return OptxState(
            params=y,
            cost=cost,
            solver_state=eqx.filter(st, eqx.is_array),
            k=jnp.int32(0),
            status=status.astype(jnp.int32),
            n_fun=jnp.int32(1),
            n_grad=jnp.int32(1),
            gtol_abs=tol,
        )

    def step(state: OptxState) -> OptxState:
        dtype = _dtype_of(state.params)
        solver, options = solver_for(dtype)
        # the non-array part (structure, jaxprs) is rebuilt in this trace, as optimistix's own
        # loop keeps it out of the carry
        static = eqx.partition(eqx.filter_eval_shape(full_init, state.params)[1], _is_shape)[1]
        st = eqx.combine(state.solver_state, static)
        y, st_new, _ = solver.step(fn, state.params, None, options, st, tags)
        accepted = st_new.num_accepted_steps > st.num_accepted_steps
        cost, grad = cost_and_grad(st_new)
        cost = jnp.asarray(cost, dtype)
        finite = jnp.isfinite(cost) & tree_all_finite(grad) & tree_all_finite(y)
        terminate, result = solver.terminate(fn, y, None, options, st_new, tags)
        converged = terminate | (_tree_norm(grad) <= state.gtol_abs)
        failed = result != optx.RESULTS.successful
        n_fun = state.n_fun + 1
        n_grad = state.n_grad + (1 if least_squares else accepted.astype(jnp.int32))
        advanced = OptxState(
            params=y,
            cost=cost,
            solver_state=eqx.filter(st_new, eqx.is_array),
            k=state.k + 1,
            status=jnp.where(
                failed,
                jnp.int32(Status.SOLVER_FAILED),
                jnp.where(converged, jnp.int32(Status.CONVERGED), jnp.int32(RUNNING)),
            ),
            n_fun=n_fun,
            n_grad=n_grad,
            gtol_abs=state.gtol_abs,
        )
        held = state._replace(status=jnp.int32(Status.NONFINITE), n_fun=n_fun, n_grad=n_grad)
        return jax.tree_util.tree_map(lambda a, b: jnp.where(finite, a, b), advanced, held)

    return Algorithm(init=init, step=step)


def bfgs_algorithm(fun, config: BfgsConfig = BfgsConfig()) -> Algorithm:
    """optimistix.BFGS minimising the scalar ``fun(params)`` (Eq. 15)."""
    return _make(fun, config, least_squares=False)


def lm_algorithm(residual_fun, config: LmConfig = LmConfig()) -> Algorithm:
    """optimistix Levenberg-Marquardt / Gauss-Newton on ``residual_fun(params)`` (a vector r);
    the recorded cost is 0.5 |r|^2 (Eq. 15 for r = (d - z)/sqrt(P))."""
    return _make(residual_fun, config, least_squares=True)


@functools.partial(jax.jit, static_argnames=("fun", "config", "max_iters"))
def bfgs_run(
    fun,
    params: PyTree[Float[Array, "..."]],
    config: BfgsConfig = BfgsConfig(),
    max_iters: int = 1000,
    args: PyTree[Array] | None = None,
) -> RunOutput:
    """optimistix BFGS on the scalar ``fun(params)`` or ``fun(params, args)`` (the data as
    traced arguments, as :func:`scg_run`), one jitted ``lax.while_loop``."""
    return run_algorithm(bfgs_algorithm(bind_args(fun, args), config), params, max_iters)


@functools.partial(jax.jit, static_argnames=("residual_fun", "config", "max_iters"))
def lm_run(
    residual_fun,
    params: PyTree[Float[Array, "..."]],
    config: LmConfig = LmConfig(),
    max_iters: int = 1000,
    args: PyTree[Array] | None = None,
) -> RunOutput:
    """optimistix least squares on ``residual_fun(params)`` or ``residual_fun(params, args)``
    (as :func:`scg_run`); cost recorded as 0.5 |r|^2."""
    return run_algorithm(lm_algorithm(bind_args(residual_fun, args), config), params, max_iters)
