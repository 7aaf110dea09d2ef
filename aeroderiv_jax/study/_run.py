"""The sharded run: :func:`study` trains one seed per key, every seed a member of the shared
training driver, the seed axis sharded over the devices."""

from __future__ import annotations

import math
import time

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh
from jax.sharding import PartitionSpec as P
from jaxtyping import Array, UInt32

from .._errors import AeroderivError
from ..fitting import init_study_params, parse_arch, prepare_arrays
from ..flight import FlightData
from ..nn import Model, fit_scaling, scale
from ..train._loop import RUNNING, drive_chunks, final_status, snapshot_iters
from ._config import SEED_AXIS, StudyConfig, seed_mesh
from ._programs import compiled, default_block, member_targets, put, to_host
from ._result import StudyResult, failures, seed_failed, seed_ok
from ._stats import seed_statistics

__all__ = ["study"]


def _prepare(data, config: StudyConfig):
    if isinstance(data, FlightData):
        X, Y = prepare_arrays(data, config.inputs, config.outputs)
    else:
        try:
            X, Y = data
        except (TypeError, ValueError):
            raise AeroderivError("study: data must be a FlightData or a pair (X, Y) of "
                                 "samples x inputs and samples x outputs arrays") from None
        X, Y = np.asarray(X, float), np.asarray(Y, float)
        if Y.ndim == 1:
            Y = Y[:, None]
        if X.ndim != 2 or Y.ndim != 2 or X.shape[0] != Y.shape[0]:
            raise AeroderivError(f"study: X {X.shape} and Y {Y.shape} must be samples x channels "
                                 "with the same number of samples")
        if X.shape[1] != len(config.inputs) or Y.shape[1] != len(config.outputs):
            raise AeroderivError(f"study: X {X.shape} and Y {Y.shape} do not match inputs "
                                 f"{config.inputs} and outputs {config.outputs}")
        for name, M, names in (("X", X, config.inputs), ("Y", Y, config.outputs)):
            bad = ~np.isfinite(M).all(axis=0)
            if bad.any():
                raise AeroderivError(f"study: channel {names[int(np.argmax(bad))]!r} of {name} has NaN or inf")
    if X.shape[0] < 2:
        raise AeroderivError(f"study: {X.shape[0]} sample(s); need at least 2")
    return X, Y


def _dtype(config: StudyConfig):
    if config.dtype == "float64":
        if not jax.config.read("jax_enable_x64"):
            raise AeroderivError("study: dtype='float64' needs jax.config.update('jax_enable_x64', "
                                 "True) at program start (or use dtype='float32')")
        return np.float64
    return np.float32


def study(keys: UInt32[Array, "seeds 2"], data, config: StudyConfig = StudyConfig(), *,
          mesh: Mesh | str | None = "auto", init_params=None, progress=False, callback=None,
          statistics: bool = True, keep_every: int | None = None) -> StudyResult:
    """Train one seed per key on ``data`` together: one jitted, vmapped call, seeds sharded.

    ``keys``: PRNG keys (e.g. :func:`seed_keys`), one seed each; ``data``: a FlightData (the
    channels ``config.inputs`` and ``config.outputs``) or a pair (X, Y) of physical arrays.
    Eq. 13 scalings are fitted to the data, the initial weights drawn from the keys
    (:func:`init_study_params`; ``init_params`` overrides them: a params stack with a leading
    seed axis, e.g. to restart from a previous study), and every seed trained by
    ``config.method`` for ``config.iterations`` iterations.

    ``mesh``: a Mesh whose axis :data:`SEED_AXIS` carries the seeds (:func:`seed_mesh`);
    ``"auto"`` (default): all devices when there are several, else none; None: no sharding
    (plain ``jax.jit``). Seeds are padded to a multiple of devices x block and the padding
    dropped. ``progress``: a tqdm bar over the iterations; ``callback(iteration, cost, status)``
    after every chunk. Ctrl-C ends the run between chunks; the result then has
    ``interrupted=True`` and status INTERRUPTED where a member was still running.
    ``statistics``: compute :func:`seed_statistics` of the ok seeds (PDM over every sample).
    ``keep_every``: keep every member's params every so many iterations (the result's
    ``snapshots`` at ``snapshot_iters``), as :func:`aeroderiv_jax.train.train` does.

    This is a driver at the edge of the library (like :func:`aeroderiv_jax.train.train`, whose
    start / advance / chunk loop it shares): it reads the clock for ``compile_seconds`` and
    ``run_seconds`` and draws the progress bar.
    """
    t_wall = time.perf_counter()
    if not isinstance(config, StudyConfig):
        raise AeroderivError(f"study: config must be a StudyConfig, got {type(config).__name__}")
    if keep_every is not None and (isinstance(keep_every, bool)
                                   or not isinstance(keep_every, (int, np.integer)) or keep_every < 1):
        raise AeroderivError(f"study: keep_every={keep_every!r}: expected None or an integer >= 1")
    keep_every = None if keep_every is None else int(keep_every)
    keys = np.asarray(keys)
    if keys.ndim != 2 or keys.shape[0] < 1:
        raise AeroderivError(f"study: keys of shape {keys.shape}; expected (seeds, 2) PRNG keys "
                             "(e.g. seed_keys(0, 8))")
    n_seeds = int(keys.shape[0])
    X, Y = _prepare(data, config)
    dt = _dtype(config)
    n_in, n_out = X.shape[1], Y.shape[1]
    layout, sizes = parse_arch(config.arch, n_in, n_out)
    xs = fit_scaling(X, config.inputs)
    ys = fit_scaling(Y, config.outputs)
    Xn = np.asarray(scale(xs, jnp.asarray(X)), dt)
    Yn = np.asarray(scale(ys, jnp.asarray(Y)), dt)

    if isinstance(mesh, str):
        if mesh != "auto":
            raise AeroderivError(f"study: mesh={mesh!r}: expected a Mesh, 'auto' or None")
        mesh = seed_mesh() if len(jax.devices()) > 1 else None
    if mesh is not None:
        if not isinstance(mesh, Mesh) or SEED_AXIS not in mesh.axis_names or len(mesh.axis_names) != 1:
            raise AeroderivError(f"study: mesh must be a one-axis Mesh named {SEED_AXIS!r} (seed_mesh())")
    n_dev = 1 if mesh is None else int(mesh.devices.size)

    if init_params is None:
        params0 = init_study_params(keys, layout, sizes, n_out, init=config.init,
                                    init_scale=config.init_scale, dtype=dt)
    else:
        params0 = _check_init_params(init_params, layout, sizes, n_out, n_seeds)
    params0 = tuple(np.asarray(w, dt) for w in params0)

    per_dev = math.ceil(n_seeds / n_dev)
    block = config.block or default_block(mesh, per_dev)
    block = min(block, per_dev)
    n_local = math.ceil(per_dev / block) * block
    n_pad = n_local * n_dev
    if n_pad > n_seeds:  # repeat the last seed; the copies are dropped below
        params0 = tuple(np.concatenate([w, np.repeat(w[-1:], n_pad - n_seeds, axis=0)]) for w in params0)

    A, B = member_targets(Xn, Yn, layout, config.kernel)
    p_dev = tuple(put(w, mesh, P(SEED_AXIS)) for w in params0)
    A_dev, B_dev = put(A, mesh, P()), put(B, mesh, P())
    (start_c, advance_c), compile_seconds = compiled(config, layout, mesh, block, n_local,
                                                     keep_every, p_dev, A_dev, B_dev)

    max_iters = config.iterations
    chunk = config.chunk or max(1, math.ceil(max_iters / 50))

    def on_chunk(carry, k, bar):
        cost_h = to_host(carry.state.cost)[:n_seeds]
        status_h = to_host(carry.state.status)[:n_seeds]
        if bar is not None:
            bar.set_postfix(median_cost=f"{float(np.nanmedian(cost_h)):.4g}",
                            failed=int(seed_failed(status_h, cost_h, layout).sum()))
        if callback is not None:
            callback(k, cost_h, status_h)

    show_bar = progress and jax.process_index() == 0  # one bar, on the first host
    t_run = time.perf_counter()
    carry = start_c(p_dev, A_dev, B_dev)
    carry, interrupted = drive_chunks(
        lambda c, k: advance_c(c, put(np.int32(k), mesh, P()), A_dev, B_dev), carry, max_iters, chunk,
        running=lambda c: bool((to_host(c.state.status) == RUNNING).any()),
        on_chunk=on_chunk if show_bar or callback is not None else None,
        desc=f"study {n_seeds} seeds" if show_bar else None,
    )
    run_seconds = time.perf_counter() - t_run

    s = carry.state
    kk = to_host(s.k)[:n_seeds]
    status = np.asarray(final_status(to_host(s.status)[:n_seeds], kk, max_iters, interrupted))
    cost = to_host(s.cost)[:n_seeds]
    params = tuple(to_host(w)[:n_seeds] for w in s.params)
    history = to_host(carry.history)[:n_seeds]
    n_fun = to_host(s.n_fun)[:n_seeds]
    n_grad = to_host(s.n_grad)[:n_seeds]
    snapshots = None
    if keep_every is not None:
        snapshots = jax.tree_util.tree_map(lambda w: jnp.asarray(to_host(w)[:n_seeds]), carry.snapshots)

    ok = seed_ok(status, cost, layout)
    model = Model(tuple(jnp.asarray(w) for w in params), xs, ys, tuple(config.inputs),
                  tuple(config.outputs), config.gain, layout)
    stats = None
    if statistics and ok.any():
        stats = seed_statistics(model, X, Y, ok=ok, percentiles=config.percentiles)
    return StudyResult(
        model=model, status=status, cost=cost, iterations=kk.astype(np.int32), history=history,
        n_fun=n_fun, n_grad=n_grad, ok=ok, failures=failures(status, cost, layout, config.outputs),
        stats=stats, X=X, Y=Y, config=config, layout=layout, sizes=tuple(sizes), keys=keys,
        n_devices=n_dev, block=int(block), compile_seconds=compile_seconds, run_seconds=run_seconds,
        wall_seconds=time.perf_counter() - t_wall, interrupted=interrupted, snapshots=snapshots,
        snapshot_iters=snapshot_iters(max_iters, keep_every),
    )


def _check_init_params(params, layout, sizes, n_out, n_seeds):
    if not isinstance(params, (tuple, list)) or len(params) != len(sizes) - 1:
        raise AeroderivError(f"study: init_params must be a tuple of {len(sizes) - 1} weight matrices "
                             f"for the architecture {tuple(sizes)}")
    lead = (n_seeds, n_out) if layout == "per_output" else (n_seeds,)
    out = []
    for i, (w, a, b) in enumerate(zip(params, sizes[:-1], sizes[1:])):
        w = np.asarray(w)
        want = lead + (a + 1, b)
        if w.shape != want:
            raise AeroderivError(f"study: init_params[{i}] has shape {w.shape}; expected {want} "
                                 f"({layout}, {n_seeds} seeds)")
        out.append(w)
    return tuple(out)
