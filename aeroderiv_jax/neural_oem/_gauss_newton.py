"""Gauss-Newton for the neural output error: the output-error method's iteration on the
network's weights (the information matrix F = sum_k S_k^T R^-1 S_k and gradient G from the
exact sensitivities S_k = dy_k/dp, a Levenberg-Marquardt damped step, relaxation by halving),
seed by seed; :func:`._train.train_output_error` with ``method="gauss-newton"`` runs it."""

from __future__ import annotations

import math
import time

import jax
import jax.numpy as jnp
import numpy as np
from jax.flatten_util import ravel_pytree

from .._compile import signature
from ..nn import Model
from ..train import Status
from ._cost import initial_states, output_error_cost, residual_covariance, simulate_all
from ._equations import equations_of
from ._train import _CACHE, NeuralOemConfig, NeuralOemResult, _memory


def _gn_programs(model, template: Model, dt: float, config: NeuralOemConfig, params1, args):
    """Compiled (linearise, cost, simulate) of one seed's flattened parameters (module docstring)."""
    _, unravel = ravel_pytree(params1)
    kw = dict(model=model, template=template, dt=dt, inputs=config.inputs)

    def outputs(flat, args):
        y = simulate_all(unravel(flat), args, **kw)
        return y, y

    def linearise(flat, *args):
        S, y = jax.jacfwd(outputs, has_aux=True)(flat, args)  # (N, ny, n_p)
        v = args[-1] - y
        R = residual_covariance(v, config.diagonal_R)
        Rinv = jnp.linalg.inv(R)
        F = jnp.einsum("kip,ij,kjq->pq", S, Rinv, S)
        G = jnp.einsum("kip,ij,kj->p", S, Rinv, v)
        return 0.5 * jnp.linalg.slogdet(R)[1], F, G

    def cost(flat, *args):
        return output_error_cost(unravel(flat), args, diagonal_R=config.diagonal_R, **kw)

    def sim(flat, *args):
        return simulate_all(unravel(flat), args, **kw)

    flat0 = ravel_pytree(params1)[0]
    lin_c = jax.jit(linearise).lower(flat0, *args).compile()
    cost_c = jax.jit(cost).lower(flat0, *args).compile()
    return lin_c, cost_c, jax.jit(sim), unravel


def damped_step(F, G, lam: float) -> np.ndarray:
    """The Levenberg-Marquardt step (F_s + lam I) x = G_s, delta = x / d, with d = sqrt(diag F)
    and F_s = F / (d d^T) (lam = 0: Gauss-Newton, ``oem``'s ``_solve``; a singular F_s falls back
    to least squares)."""
    F, G = np.asarray(F, float), np.asarray(G, float)
    d = np.sqrt(np.abs(np.diag(F)))
    d = np.where(d > 0, d, 1.0)
    A = F / np.outer(d, d) + lam * np.eye(F.shape[0])
    try:
        x = np.linalg.solve(A, G / d)
    except np.linalg.LinAlgError:
        x = np.linalg.lstsq(A, G / d, rcond=None)[0]
    return x / d


def _gn_seed(flat, lin, cost, config: NeuralOemConfig, args, seed: int, callback, bar):
    """One seed's Gauss-Newton loop: (flat, status, k, J0, J, history, n_fun, n_grad, grad, N)."""
    N = int(args[-1].shape[0])
    hist = [np.nan] * (config.iterations + 1)
    J, F, G = (np.asarray(a) for a in lin(flat, *args))
    J, n_fun, n_grad, k = float(J), 1, 1, 0
    J0, hist[0] = J, J
    if not (np.isfinite(J) and np.all(np.isfinite(F)) and np.all(np.isfinite(G))):
        return flat, Status.NONFINITE, 0, J0, J, hist, n_fun, n_grad, -G / N
    lam = float(config.lm_lambda)
    status = None
    try:
        while status is None:
            if k >= config.iterations:
                status = Status.MAX_STEPS
                break
            accepted, any_finite = False, False
            for _ in range(int(config.lm_steps)):
                delta = damped_step(F, G, lam)
                if np.all(np.isfinite(delta)):
                    trial = flat + jnp.asarray(delta, flat.dtype)
                    Jt = float(cost(trial, *args))
                    n_fun += 1
                    if np.isfinite(Jt):
                        any_finite = True
                        if Jt <= J:
                            accepted = True
                            break
                lam = max(10.0 * lam, 1e-12)
            if not accepted:
                status = Status.STALLED if any_finite else Status.NONFINITE
                break
            outs = tuple(np.asarray(a) for a in lin(trial, *args))
            n_grad += 1
            if not all(np.all(np.isfinite(a)) for a in outs):
                status = Status.NONFINITE  # keep the last weights with a finite linearisation
                break
            k += 1
            flat, lam = trial, lam / 10.0
            J_old = J
            J, F, G = float(outs[0]), outs[1], outs[2]
            hist[k] = J
            # oem's test: |det R_new - det R_old| / det R_new, det R = exp(2 J)
            if abs(1.0 - math.exp(2.0 * (J_old - J))) < config.tol:
                status = Status.CONVERGED
            if bar is not None:
                bar.update(1)
                bar.set_postfix(J=f"{J:.6g}", seed=seed)
            if callback is not None:
                callback(k, np.asarray([J]), np.asarray([int(Status.RUNNING if status is None else status)]))
    except KeyboardInterrupt:
        status = Status.INTERRUPTED
    return flat, status, k, J0, J, hist, n_fun, n_grad, -G / N


def _train_gauss_newton(start, data, aircraft, config, g, params, args, template, progress,
                        callback, t_wall, equations=None) -> NeuralOemResult:
    # forward mode needs no jax.checkpoint: the tangents travel with the primal, nothing is stored
    model = equations_of(start, equations).model(aircraft, g, False, config.ay)
    n_seeds = params["w"][0].shape[0]
    one = jax.tree_util.tree_map(lambda a: a[0], params)
    key = ("neural_oem_gn", config.inputs, config.diagonal_R, model.state, model.output,
           template.inputs, template.outputs, template.gain, template.layout, float(data.dt),
           signature((one, args)))
    (lin, cost, sim, unravel), compile_seconds = _CACHE.get(
        key, lambda: _gn_programs(model, template, float(data.dt), config, one, args))
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(desc="output error (gauss-newton)", unit="it")
    t_run = time.perf_counter()
    rows = []
    try:
        for i in range(n_seeds):
            flat = ravel_pytree(jax.tree_util.tree_map(lambda a: a[i], params))[0]
            rows.append(_gn_seed(flat, lin, cost, config, args, i, callback, bar))
            if int(rows[-1][1]) == int(Status.INTERRUPTED):
                break
    finally:
        if bar is not None:
            bar.close()
    run_seconds = time.perf_counter() - t_run
    for i in range(len(rows), n_seeds):  # seeds not started after a Ctrl-C: the start, as is
        flat = ravel_pytree(jax.tree_util.tree_map(lambda a: a[i], params))[0]
        J = float(cost(flat, *args))
        rows.append((flat, Status.INTERRUPTED, 0, J, J, [J] + [np.nan] * config.iterations, 1, 0,
                     np.full(flat.shape, np.nan)))
    flats = [r[0] for r in rows]
    p = jax.tree_util.tree_map(lambda *a: jnp.stack(a), *[unravel(f) for f in flats])
    y = np.stack([np.asarray(sim(f, *args)) for f in flats])
    zcat = np.asarray(args[-1])
    R = np.stack([np.asarray(residual_covariance(jnp.asarray(zcat - yi), config.diagonal_R))
                  for yi in y])
    cuts = np.cumsum([a.shape[0] for a in data.z])[:-1]
    x0 = np.asarray(jax.vmap(lambda q: initial_states(q, args[2], args[3]))(p))
    status = np.asarray([int(r[1]) for r in rows], np.int32)
    return NeuralOemResult(
        model=start.replace(params=p["w"]), start=start.replace(params=params["w"]), x0=x0,
        cost=np.asarray([r[4] for r in rows]), start_cost=np.asarray([r[3] for r in rows]),
        history=np.asarray([r[5] for r in rows], float), status=status,
        iterations=np.asarray([r[2] for r in rows], np.int32),
        n_fun=np.asarray([r[6] for r in rows], np.int32),
        n_grad=np.asarray([r[7] for r in rows], np.int32),
        R=R, y=tuple(np.split(y, cuts, axis=1)), z=tuple(np.asarray(a) for a in data.z), data=data,
        aircraft=aircraft, config=config, compile_seconds=compile_seconds, run_seconds=run_seconds,
        wall_seconds=time.perf_counter() - t_wall, memory=_memory(lin),
        interrupted=bool((status == int(Status.INTERRUPTED)).any()),
        gradient=np.stack([np.asarray(r[8]) for r in rows]),
    )
