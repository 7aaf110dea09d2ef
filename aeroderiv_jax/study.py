"""Multi-seed studies: N initialisations trained in one jitted, vmapped call, the seed axis sharded.

The paper averages derivatives "computed for different sets of initial weights at different data
points". A study trains ``len(keys)`` seeds of the same architecture on one flight (with the
paper's architecture, one 5 -> 1 -> 13 -> 1 network per output, so seeds x outputs networks)
and puts the spread over the seeds beside the spread over the samples:

* **one call**: every seed (and output) is a member of a ``jax.vmap``-ed ``lax.while_loop`` of
  the training algorithm (SCG of Sec. II.C by default, :func:`aeroderiv_jax.train.scg_step`);
  each member carries its own status, so a seed that goes NaN stops alone and is reported
  (:attr:`StudyResult.failures`), never fatal to the batch;
* **scale-out on JAX's own machinery**: the seed axis is an array axis sharded over a
  ``jax.sharding.Mesh`` (axis name ``"seeds"``, :func:`seed_mesh`) with ``jax.shard_map``: one CPU,
  several host devices (``XLA_FLAGS=--xla_force_host_platform_device_count=N``), GPUs, or the
  global devices of several hosts after ``jax.distributed.initialize()``; arrays enter through
  ``jax.make_array_from_callback`` and results leave through
  ``multihost_utils.process_allgather``, so every process holds the whole result. Each device
  runs its own seeds' while loops with no per-iteration communication; the numbers do not
  depend on the number of devices;
* **statistics over seeds beside statistics over samples** (:func:`seed_statistics`): per seed,
  Eq. 25 over the samples; the seeds' sample averages with their AVG, RSTD and percentile
  bands; both pooled; and at every sample the band over the seeds.

What bounds the throughput on a CPU (measured in ``benchmarks/bench_study.py``): the work is
element-wise - the tanh of Eq. 8 over samples x hidden units and the passes of the backward
sweep over the same arrays - not the matrix products, whose inner dimensions are 1 to 16.
Batching the seeds therefore buys no arithmetic; worse, a vmap over all seeds at once makes every
element-wise pass stream (seeds x outputs x samples x hidden) arrays through the shared cache
instead of the core's own. Three things move it: (1) the **fused kernel** (``kernel="fused"``,
:func:`fused_cost`): Eq. 15 with a hand-written backward sweep on samples-minor arrays
(contiguous samples, the tiny inner products unrolled into the element-wise loops, tanh
evaluated once per forward pass and its derivative taken from the stored activation as
(lambda/2)(1 - f^2)); (2) **cache-sized seed blocks** (``block``): on a CPU each device loops
(``lax.map``) over blocks of seeds and vmaps within a block, so a block's activations stay in
the core's cache; on a GPU one block holds every seed; (3) **both cores**: the seed axis sharded
over host devices. float32 (``dtype="float32"``) halves the bytes of every pass again.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections import OrderedDict
from collections.abc import Sequence
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding
from jax.sharding import PartitionSpec as P

from ._errors import AeroderivError
from ._keys import derivative_key
from .fitting import DEFAULT_INPUTS, DEFAULT_OUTPUTS, FitConfig, parse_arch, prepare_arrays
from .flight import FlightData
from .nn import Model, fit_scaling, init_network, scale
from . import train as T
from .train import Status, status_message
from .train import cost as _train_cost
from .train._loop import drive_chunks, final_status

__all__ = [
    "StudyConfig",
    "StudyResult",
    "SeedStats",
    "study",
    "seed_keys",
    "seed_mesh",
    "init_study_params",
    "fused_cost",
    "seed_statistics",
    "study_summary",
    "study_json",
    "fig_seed_spread",
    "fig_seed_bands",
    "fig_study_costs",
    "METHODS",
    "KERNELS",
    "SEED_AXIS",
    "FAILED_STATUSES",
]

#: Training methods a study runs (each an init/step pair of :mod:`aeroderiv_jax.train`).
METHODS = ("scg", "gd")
#: ``"fused"``: :func:`fused_cost` (hand-written backward sweep, samples-minor); ``"autodiff"``:
#: :func:`aeroderiv_jax.train.cost` differentiated by ``jax.grad`` (the path of ``train``).
KERNELS = ("fused", "autodiff")
#: Name of the mesh axis that carries the seeds.
SEED_AXIS = "seeds"
_RUNNING = -1


#: Status codes that make a seed fail (its derivatives are left out of the statistics).
FAILED_STATUSES = (int(Status.NONFINITE), int(Status.DIVERGED), int(Status.SOLVER_FAILED))


# ----------------------------------------------------------------------------- configuration


@dataclasses.dataclass(frozen=True)
class StudyConfig:
    """Everything that decides a study; recorded in every result file.

    ``inputs``, ``outputs``, ``arch`` (see :func:`aeroderiv_jax.fitting.parse_arch`: "paper",
    "joint", "per_output:H1,...", "joint:H1,..."), ``method`` ("scg" or "gd") with
    ``method_options`` (pairs for :class:`aeroderiv_jax.train.ScgConfig` / ``GdConfig``, e.g.
    ``(("hvp", "exact"),)``), ``iterations``, initial weights ``init`` / ``init_scale``, the
    Eq. 8 ``gain``, ``dtype`` ("float64" or "float32"), ``kernel`` (:data:`KERNELS`),
    ``block`` (seeds vmapped together on a device; None: all of a device's seeds on a GPU/TPU,
    one on a CPU, see the module docstring), ``chunk`` (iterations per jitted call, between
    which the progress bar moves and Ctrl-C lands; None: about 50 chunks), ``percentiles`` of
    the seed bands, ``cpu_vector_width``: on a CPU, the vector width (bits) XLA's loop emitter
    should prefer for this study's executables (a per-executable compiler option; XLA's own
    default is 256 even where AVX-512 is there: 512 measured 15-20 % faster here on the
    element-wise passes; None leaves XLA's default).
    """

    inputs: tuple[str, ...] = DEFAULT_INPUTS
    outputs: tuple[str, ...] = DEFAULT_OUTPUTS
    arch: str = "paper"
    method: str = "scg"
    iterations: int = 3000
    init: str = "uniform"
    init_scale: float = 0.5
    gain: float = 1.0
    dtype: str = "float64"
    kernel: str = "fused"
    block: int | None = None
    chunk: int | None = None
    percentiles: tuple[float, ...] = (5.0, 25.0, 50.0, 75.0, 95.0)
    method_options: tuple = ()
    cpu_vector_width: int | None = 512

    def __post_init__(self):
        object.__setattr__(self, "inputs", tuple(self.inputs))
        object.__setattr__(self, "outputs", tuple(self.outputs))
        object.__setattr__(self, "percentiles", tuple(float(q) for q in self.percentiles))
        opts = self.method_options
        if isinstance(opts, dict):
            opts = tuple(sorted(opts.items()))
        object.__setattr__(self, "method_options", tuple(tuple(o) for o in opts))
        if not self.inputs or not self.outputs:
            raise AeroderivError("study: give at least one input and one output channel")
        if self.method not in METHODS:
            raise AeroderivError(f"study: method={self.method!r}: expected one of {', '.join(METHODS)} "
                                 "(other optimisers: aeroderiv_jax.train.train)")
        if self.kernel not in KERNELS:
            raise AeroderivError(f"study: kernel={self.kernel!r}: expected one of {', '.join(KERNELS)}")
        if self.dtype not in ("float64", "float32"):
            raise AeroderivError(f"study: dtype={self.dtype!r}: expected 'float64' or 'float32'")
        if isinstance(self.iterations, bool) or not isinstance(self.iterations, (int, np.integer)) \
                or self.iterations < 0:
            raise AeroderivError(f"study: iterations={self.iterations!r}: expected an integer >= 0")
        for name in ("block", "chunk"):
            v = getattr(self, name)
            if v is not None and (isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1):
                raise AeroderivError(f"study: {name}={v!r}: expected None or an integer >= 1")
        if self.cpu_vector_width is not None and self.cpu_vector_width not in (128, 256, 512):
            raise AeroderivError(f"study: cpu_vector_width={self.cpu_vector_width!r}: expected 128, 256, 512 or None")
        if not (np.isfinite(self.gain) and self.gain > 0):
            raise AeroderivError(f"study: gain={self.gain!r}: expected a finite value > 0")
        if any(not 0.0 <= q <= 100.0 for q in self.percentiles):
            raise AeroderivError(f"study: percentiles {self.percentiles}: expected values in [0, 100]")
        parse_arch(self.arch, len(self.inputs), len(self.outputs))  # raises on a bad arch

    @classmethod
    def from_fit_config(cls, config: FitConfig, **changes) -> "StudyConfig":
        """The study of a :class:`aeroderiv_jax.fitting.FitConfig` (same inputs, arch, ...)."""
        base = dict(inputs=config.inputs, outputs=config.outputs, arch=config.arch,
                    method=config.method, iterations=config.iterations, init=config.init,
                    init_scale=config.init_scale, gain=config.gain)
        return cls(**(base | changes))

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["method_options"] = dict(self.method_options)
        return d

    def replace(self, **changes) -> "StudyConfig":
        return dataclasses.replace(self, **changes)


def seed_keys(seed: int, n: int):
    """``jax.random.split(PRNGKey(seed), n)``: the keys of ``aeroderiv fit --seed S --seeds n``."""
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise AeroderivError(f"--seeds {n!r}: need at least one seed")
    return jax.random.split(jax.random.PRNGKey(int(seed)), int(n))


def seed_mesh(devices=None) -> Mesh:
    """A one-axis ``Mesh`` named :data:`SEED_AXIS` over ``devices`` (default: ``jax.devices()``,
    which after ``jax.distributed.initialize()`` are the devices of every host)."""
    devs = list(jax.devices() if devices is None else devices)
    if not devs:
        raise AeroderivError("seed_mesh: no devices")
    return Mesh(np.array(devs), (SEED_AXIS,))


def init_study_params(keys, layout: str, sizes: Sequence[int], n_out: int, *, init: str = "uniform",
                      init_scale: float = 0.5, dtype=None):
    """Initial weights for every key (leading seed axis), and for every output when per_output.

    The same draw as :func:`aeroderiv_jax.fitting.init_seed_params`: key ``k`` initialises a
    joint network, or is split into ``n_out`` keys for the per-output networks.
    """
    kw = dict(init=init, scale=init_scale, dtype=dtype)

    def one(k):
        if layout == "joint":
            return init_network(k, sizes, **kw)
        return jax.vmap(lambda kk: init_network(kk, sizes, **kw))(jax.random.split(k, n_out))

    return jax.vmap(one)(jnp.asarray(keys))


# ----------------------------------------------------------------------------- the fused kernel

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


def fused_cost(gain: float = 1.0):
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


# ----------------------------------------------------------------------------- the sharded run


class _Carry(NamedTuple):
    state: Any
    history: jax.Array


def _algorithm(config: StudyConfig):
    mconf = T.method_config(config.method, **dict(config.method_options))
    init, step = {"scg": (T.scg_init, T.scg_step), "gd": (T.gd_init, T.gd_step)}[config.method]
    return mconf, init, step


def _programs(config: StudyConfig, layout: str, mesh: Mesh | None, block: int, n_local: int):
    """(start, advance) as jitted functions of (params | carry, data...) with the seed axis
    leading; ``jax.shard_map`` over ``mesh`` when given (each device: its own seeds)."""
    mconf, init, step = _algorithm(config)
    gain = config.gain
    max_iters = config.iterations
    fused = fused_cost(gain) if config.kernel == "fused" else None

    def member_fun(A, Y):
        if fused is not None:
            return lambda p: fused(p, A, Y)
        return lambda p: _train_cost(p, A, Y, gain)

    def start_member(params, A, Y):
        state = init(member_fun(A, Y), params, mconf)
        history = jnp.full((max_iters + 1,), jnp.nan, state.cost.dtype).at[0].set(state.cost)
        return _Carry(state, history)

    def advance_member(carry, A, Y, k_stop):
        f = member_fun(A, Y)

        def cond(c):
            return (c.state.status == _RUNNING) & (c.state.k < k_stop)

        def body(c):
            s = step(f, c.state, mconf)
            # history[k] = cost after k iterations (a held step rewrites the same entry)
            return _Carry(s, c.history.at[s.k].set(s.cost))

        return jax.lax.while_loop(cond, body, carry)

    if layout == "per_output":  # member k of a seed fits Y[k] (see _member_targets)
        start_seed = jax.vmap(start_member, in_axes=(0, None, 0))
        advance_seed = jax.vmap(advance_member, in_axes=(0, None, 0, None))
    else:
        start_seed, advance_seed = start_member, advance_member

    def blocked(fn, n_shared):
        """vmap over a block of seeds; lax.map over the blocks of this device's seeds."""
        vfn = jax.vmap(fn, in_axes=(0,) + (None,) * n_shared)

        def run(lead, *shared):
            n_blocks = n_local // block
            if n_blocks == 1:
                return vfn(lead, *shared)
            tree = jax.tree_util.tree_map(lambda a: a.reshape((n_blocks, block) + a.shape[1:]), lead)
            out = jax.lax.map(lambda t: vfn(t, *shared), tree)
            return jax.tree_util.tree_map(lambda a: a.reshape((n_local,) + a.shape[2:]), out)

        return run

    start_local = blocked(start_seed, 2)
    advance_local = blocked(advance_seed, 3)
    if mesh is None:
        return jax.jit(start_local), jax.jit(advance_local)
    seeds, rep = P(SEED_AXIS), P()
    start_s = jax.shard_map(start_local, mesh=mesh, in_specs=(seeds, rep, rep), out_specs=seeds,
                            check_vma=False)
    advance_s = jax.shard_map(advance_local, mesh=mesh, in_specs=(seeds, rep, rep, rep),
                              out_specs=seeds, check_vma=False)
    return jax.jit(start_s), jax.jit(advance_s)


def _member_targets(Xn, Yn, layout: str, kernel: str):
    """The data as the members see them: samples-minor for the fused kernel; one target per
    network (leading output axis) for per-output networks."""
    if kernel == "fused":
        A = Xn.T  # (n_in, P)
        B = Yn.T[:, None, :] if layout == "per_output" else Yn.T  # (K, 1, P) or (n_out, P)
    else:
        A = Xn
        B = Yn.T[:, :, None] if layout == "per_output" else Yn  # (K, P, 1) or (P, n_out)
    return np.ascontiguousarray(A), np.ascontiguousarray(B)


_COMPILED: OrderedDict = OrderedDict()
_COMPILED_MAX = 16


def _compiled(config: StudyConfig, layout, mesh, block, n_local, params, A, B):
    """(start, advance) executables, compiled once per program and argument signature."""
    prog = config.replace(percentiles=(), chunk=None)
    leaves = jax.tree_util.tree_leaves((params, A, B))
    key = (prog, layout, mesh, block, n_local, tuple((x.shape, str(x.dtype)) for x in leaves))
    if key in _COMPILED:
        _COMPILED.move_to_end(key)
        return _COMPILED[key], 0.0
    t0 = time.perf_counter()
    start_fn, advance_fn = _programs(config, layout, mesh, block, n_local)
    devs = list(mesh.devices.flat) if mesh is not None else jax.devices()[:1]
    opts = {}
    if devs[0].platform == "cpu" and config.cpu_vector_width is not None:
        opts["xla_cpu_prefer_vector_width"] = int(config.cpu_vector_width)
    start_c = start_fn.lower(params, A, B).compile(compiler_options=opts or None)
    carry = jax.eval_shape(start_fn, params, A, B)
    k = jax.ShapeDtypeStruct((), jnp.int32)
    advance_c = advance_fn.lower(carry, A, B, k).compile(compiler_options=opts or None)
    seconds = time.perf_counter() - t0
    _COMPILED[key] = (start_c, advance_c)
    while len(_COMPILED) > _COMPILED_MAX:
        _COMPILED.popitem(last=False)
    return (start_c, advance_c), seconds


def _default_block(mesh: Mesh | None, n_local: int) -> int:
    devs = mesh.devices.flat if mesh is not None else jax.devices()[:1]
    platform = next(iter(devs)).platform
    return n_local if platform != "cpu" else 1


def _put(x, mesh: Mesh | None, spec):
    """A host array as a (global) jax array: sharded by ``spec`` over ``mesh``, or plain."""
    x = np.asarray(x)
    if mesh is None:
        return jnp.asarray(x)
    sharding = NamedSharding(mesh, spec)
    return jax.make_array_from_callback(x.shape, sharding, lambda idx: x[idx])


def _to_host(x) -> np.ndarray:
    """A (possibly multi-host sharded) array gathered into a NumPy array on this process."""
    if isinstance(x, jax.Array) and not x.is_fully_addressable:
        from jax.experimental import multihost_utils

        return np.asarray(multihost_utils.process_allgather(x, tiled=True))
    return np.asarray(x)


class SeedStats(NamedTuple):
    """Derivative statistics over seeds beside those over samples (:func:`seed_statistics`).

    Shapes with S the seeds kept (``seeds``), N samples, and (n_out, n_in) the derivative matrix
    (d output / d input, physical units); constants C0 (Table 2's CY0, Cl0, Cn0) per output.

    ``derivs`` (S, N, n_out, n_in) PDM at every seed and sample, ``constants`` (S, N, n_out);
    ``per_seed_*`` (S, ...) AVG and RSTD % (Eq. 25) over the samples of each seed;
    ``seed_*`` over the seeds of the seeds' sample averages: AVG, std, RSTD %, and ``seed_bands``
    (q, ...) their percentiles at ``percentiles``; ``pooled_*`` over seeds and samples together;
    ``sample_bands`` (q, N, n_out, n_in) percentiles over the seeds at every sample;
    ``tables`` results tables (keys ``CY_beta`` ...) for ``"pooled"`` and ``"seeds"``.
    """

    seeds: np.ndarray
    percentiles: tuple
    derivs: np.ndarray
    constants: np.ndarray
    per_seed_avg: np.ndarray
    per_seed_rstd: np.ndarray
    per_seed_const_avg: np.ndarray
    per_seed_const_rstd: np.ndarray
    seed_avg: np.ndarray
    seed_std: np.ndarray
    seed_rstd: np.ndarray
    seed_bands: np.ndarray
    seed_const_avg: np.ndarray
    seed_const_std: np.ndarray
    seed_const_rstd: np.ndarray
    seed_const_bands: np.ndarray
    pooled_avg: np.ndarray
    pooled_rstd: np.ndarray
    pooled_const_avg: np.ndarray
    pooled_const_rstd: np.ndarray
    sample_bands: np.ndarray
    tables: dict


@dataclasses.dataclass
class StudyResult:
    """A multi-seed study: the trained model (params with a leading seed axis), a status per
    seed and network, cost histories, timings, and the statistics over seeds and samples.

    ``status``, ``cost``, ``iterations``, ``n_fun``, ``n_grad``: (seeds,) for a joint network,
    (seeds, outputs) per output; ``history`` (..., iterations + 1), NaN after a member's end;
    ``ok`` (seeds,) True where every network of the seed ended normally (not in
    :data:`FAILED_STATUSES`, finite cost); ``failures`` one dict per failed seed;
    ``stats`` the :class:`SeedStats` of the ok seeds (None when none is ok).
    """

    model: Model
    status: np.ndarray
    cost: np.ndarray
    iterations: np.ndarray
    history: np.ndarray
    n_fun: np.ndarray
    n_grad: np.ndarray
    ok: np.ndarray
    failures: list
    stats: SeedStats | None
    X: np.ndarray
    Y: np.ndarray
    config: StudyConfig
    layout: str
    sizes: tuple
    keys: np.ndarray
    n_devices: int
    block: int
    compile_seconds: float
    run_seconds: float
    wall_seconds: float
    interrupted: bool = False

    @property
    def n_seeds(self) -> int:
        return int(self.ok.shape[0])

    @property
    def message(self) -> str:
        return status_message(self.status)

    def seed_model(self, i: int) -> Model:
        """The model of seed ``i`` (no seed axis)."""
        from .nn import seed_slice

        return seed_slice(self.model, i)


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


def study(keys, data, config: StudyConfig = StudyConfig(), *, mesh: Mesh | str | None = "auto",
          init_params=None, progress=False, callback=None, statistics: bool = True) -> StudyResult:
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

    This is a driver at the edge of the library (like :func:`aeroderiv_jax.train.train`): it
    reads the clock for ``compile_seconds`` and ``run_seconds`` and draws the progress bar.
    """
    t_wall = time.perf_counter()
    if not isinstance(config, StudyConfig):
        raise AeroderivError(f"study: config must be a StudyConfig, got {type(config).__name__}")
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
    block = config.block or _default_block(mesh, per_dev)
    block = min(block, per_dev)
    n_local = math.ceil(per_dev / block) * block
    n_pad = n_local * n_dev
    if n_pad > n_seeds:  # repeat the last seed; the copies are dropped below
        params0 = tuple(np.concatenate([w, np.repeat(w[-1:], n_pad - n_seeds, axis=0)]) for w in params0)

    A, B = _member_targets(Xn, Yn, layout, config.kernel)
    p_dev = tuple(_put(w, mesh, P(SEED_AXIS)) for w in params0)
    A_dev, B_dev = _put(A, mesh, P()), _put(B, mesh, P())
    (start_c, advance_c), compile_seconds = _compiled(config, layout, mesh, block, n_local,
                                                      p_dev, A_dev, B_dev)

    max_iters = config.iterations
    chunk = config.chunk or max(1, math.ceil(max_iters / 50))
    def on_chunk(carry, k, bar):
        cost_h = _to_host(carry.state.cost)[:n_seeds]
        status_h = _to_host(carry.state.status)[:n_seeds]
        if bar is not None:
            bar.set_postfix(median_cost=f"{float(np.nanmedian(cost_h)):.4g}",
                            failed=int(_seed_failed(status_h, cost_h, layout).sum()))
        if callback is not None:
            callback(k, cost_h, status_h)

    show_bar = progress and jax.process_index() == 0  # one bar, on the first host
    t_run = time.perf_counter()
    carry = start_c(p_dev, A_dev, B_dev)
    carry, interrupted = drive_chunks(
        lambda c, k: advance_c(c, A_dev, B_dev, _put(np.int32(k), mesh, P())), carry, max_iters, chunk,
        running=lambda c: bool((_to_host(c.state.status) == _RUNNING).any()),
        on_chunk=on_chunk if show_bar or callback is not None else None,
        desc=f"study {n_seeds} seeds" if show_bar else None,
    )
    run_seconds = time.perf_counter() - t_run

    s = carry.state
    kk = _to_host(s.k)[:n_seeds]
    status = np.asarray(final_status(_to_host(s.status)[:n_seeds], kk, max_iters, interrupted))
    cost = _to_host(s.cost)[:n_seeds]
    params = tuple(_to_host(w)[:n_seeds] for w in s.params)
    history = _to_host(carry.history)[:n_seeds]
    n_fun = _to_host(s.n_fun)[:n_seeds]
    n_grad = _to_host(s.n_grad)[:n_seeds]

    seed_bad = _seed_failed(status, cost, layout)
    ok = ~seed_bad
    failures = _failures(status, cost, seed_bad, layout, config.outputs)

    model = Model(tuple(jnp.asarray(w) for w in params), xs, ys, tuple(config.inputs),
                  tuple(config.outputs), config.gain, layout)
    stats = None
    if statistics and ok.any():
        stats = seed_statistics(model, X, Y, ok=ok, percentiles=config.percentiles)
    return StudyResult(
        model=model, status=status, cost=cost, iterations=kk.astype(np.int32), history=history,
        n_fun=n_fun, n_grad=n_grad, ok=ok, failures=failures, stats=stats, X=X, Y=Y,
        config=config, layout=layout, sizes=tuple(sizes), keys=keys, n_devices=n_dev,
        block=int(block), compile_seconds=compile_seconds, run_seconds=run_seconds,
        wall_seconds=time.perf_counter() - t_wall, interrupted=interrupted,
    )


def _seed_failed(status, cost, layout) -> np.ndarray:
    """(seeds,) True where a network of the seed ended in a failed status or a non-finite cost."""
    bad = np.isin(status, FAILED_STATUSES) | ~np.isfinite(cost)
    return bad.any(axis=1) if layout == "per_output" else bad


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


def _failures(status, cost, seed_bad, layout, outputs) -> list:
    out = []
    for i in np.flatnonzero(seed_bad):
        st = np.atleast_1d(status[i])
        c = np.atleast_1d(cost[i])
        bad = np.isin(st, FAILED_STATUSES) | ~np.isfinite(c)
        which = [outputs[j] for j in np.flatnonzero(bad)] if layout == "per_output" else list(outputs)
        code = int(st[bad][0]) if bad.any() else int(st[0])
        try:
            name = Status(code).name
        except ValueError:
            name = f"code {code}"
        out.append({"seed": int(i), "status": name, "networks": which,
                    "message": status_message(code) if np.isin(code, FAILED_STATUSES)
                    else "non-finite final cost"})
    return out


# ----------------------------------------------------------------------------- statistics


def seed_statistics(model: Model, X, Y, *, ok=None, percentiles=(5.0, 25.0, 50.0, 75.0, 95.0)) -> SeedStats:
    """Derivatives across seeds beside those across samples, for a model with a seed axis.

    PDM (:func:`aeroderiv_jax.derivs.pdm_seeds`) at every sample of ``X`` (physical inputs) and
    the constant terms (:func:`aeroderiv_jax.derivs.constants`, with the measured ``Y``) for the
    seeds where ``ok`` is True (default: all), then Eq. 25 (population std, RSTD = 100 std/|AVG|)
    three ways - over each seed's samples; over the seeds of the seeds' sample averages, with
    percentile bands (``numpy.percentile``, linear interpolation); pooled - and the band over
    the seeds at every sample. See :class:`SeedStats`.
    """
    from .derivs import constants, pdm_seeds, results_table

    n = int(np.shape(model.params[0])[0])
    ok = np.ones(n, bool) if ok is None else np.asarray(ok, bool)
    if ok.shape != (n,):
        raise AeroderivError(f"seed_statistics: ok has shape {ok.shape}; expected ({n},)")
    if not ok.any():
        raise AeroderivError("seed_statistics: no seed to average (every seed failed)")
    idx = np.flatnonzero(ok)
    m = model.replace(params=tuple(jnp.asarray(w)[idx] for w in model.params))
    X = np.asarray(X)
    D = np.asarray(pdm_seeds(m, X))
    C = np.asarray(constants(D, X, Y))
    q = tuple(float(v) for v in percentiles)

    def eq25(v, axis):
        avg = np.mean(v, axis=axis)
        std = np.std(v, axis=axis)
        with np.errstate(divide="ignore", invalid="ignore"):
            return avg, std, 100.0 * std / np.abs(avg)

    ps_avg, _, ps_rstd = eq25(D, 1)
    pc_avg, _, pc_rstd = eq25(C, 1)
    s_avg, s_std, s_rstd = eq25(ps_avg, 0)
    sc_avg, sc_std, sc_rstd = eq25(pc_avg, 0)
    b_avg, _, b_rstd = eq25(D, (0, 1))
    bc_avg, _, bc_rstd = eq25(C, (0, 1))
    tables = {
        "pooled": results_table(D, C, model.inputs, model.outputs, over="both"),
        "seeds": results_table(D, C, model.inputs, model.outputs, over="seeds"),
    }
    return SeedStats(
        seeds=idx, percentiles=q, derivs=D, constants=C,
        per_seed_avg=ps_avg, per_seed_rstd=ps_rstd, per_seed_const_avg=pc_avg,
        per_seed_const_rstd=pc_rstd,
        seed_avg=s_avg, seed_std=s_std, seed_rstd=s_rstd,
        seed_bands=np.percentile(ps_avg, q, axis=0),
        seed_const_avg=sc_avg, seed_const_std=sc_std, seed_const_rstd=sc_rstd,
        seed_const_bands=np.percentile(pc_avg, q, axis=0),
        pooled_avg=b_avg, pooled_rstd=b_rstd, pooled_const_avg=bc_avg, pooled_const_rstd=bc_rstd,
        sample_bands=np.percentile(D, q, axis=0),
        tables=tables,
    )


def _f(x):
    x = float(x)
    return x if np.isfinite(x) else None


def study_summary(result: StudyResult) -> list[dict]:
    """One row per derivative (and constant): key; over the seeds AVG, std, RSTD % and the
    percentile band of the seeds' sample averages; the median over seeds of each seed's RSTD
    over the samples; pooled AVG and RSTD %. JSON-serialisable."""
    st = result.stats
    if st is None:
        return []
    m = result.model
    rows = []
    for j, o in enumerate(m.outputs):
        entries = [(derivative_key(o, "0"), st.seed_const_avg[j], st.seed_const_std[j],
                    st.seed_const_rstd[j], st.seed_const_bands[:, j], st.per_seed_const_rstd[:, j],
                    st.pooled_const_avg[j], st.pooled_const_rstd[j])]
        for i, name in enumerate(m.inputs):
            entries.append((derivative_key(o, name), st.seed_avg[j, i], st.seed_std[j, i],
                            st.seed_rstd[j, i], st.seed_bands[:, j, i], st.per_seed_rstd[:, j, i],
                            st.pooled_avg[j, i], st.pooled_rstd[j, i]))
        for key, a, s, r, band, per_seed, pa, pr in entries:
            rows.append({
                "key": key,
                "seeds_avg": _f(a), "seeds_std": _f(s), "seeds_rstd_pct": _f(r),
                "seeds_percentiles": {f"p{q:g}": _f(v) for q, v in zip(st.percentiles, band)},
                "samples_rstd_pct_median": _f(np.median(per_seed)),
                "pooled_avg": _f(pa), "pooled_rstd_pct": _f(pr),
            })
    return rows


def study_json(result: StudyResult) -> dict:
    """Everything a study found, as one JSON-serialisable dict (what ``aeroderiv study`` writes)."""
    def names(a):
        return np.vectorize(lambda c: Status(int(c)).name if int(c) in set(map(int, Status))
                            else f"code {int(c)}", otypes=[object])(a).tolist()

    st = result.stats
    return {
        "config": result.config.to_dict(),
        "layout": result.layout,
        "sizes": list(result.sizes),
        "n_seeds": result.n_seeds,
        "n_ok": int(result.ok.sum()),
        "n_devices": result.n_devices,
        "block": result.block,
        "interrupted": result.interrupted,
        "seeds": [
            {"seed": int(i), "ok": bool(result.ok[i]), "status": names(result.status[i]),
             "final_cost": np.asarray(result.cost[i]).tolist(),
             "iterations": np.asarray(result.iterations[i]).tolist()}
            for i in range(result.n_seeds)
        ],
        "failures": result.failures,
        "message": result.message,
        "compile_seconds": result.compile_seconds,
        "run_seconds": result.run_seconds,
        "summary": study_summary(result),
        "tables": st.tables if st is not None else None,
    }


# ----------------------------------------------------------------------------- figures


def fig_seed_spread(result: StudyResult, *, title=None):
    """Each derivative's seed averages (dots), their percentile band and the pooled AVG; one panel
    per output. Shows at a glance which derivatives the initial weights move."""
    from matplotlib.figure import Figure

    st = result.stats
    m = result.model
    if st is None:
        raise AeroderivError("fig_seed_spread: no seed is ok; nothing to plot")
    n_out, n_in = len(m.outputs), len(m.inputs)
    fig = Figure(figsize=(1.3 * n_in + 2.5, 2.4 * n_out + 0.6), layout="constrained")
    axs = fig.subplots(n_out, 1, squeeze=False)[:, 0]
    q = st.percentiles
    lo_i, hi_i = int(np.argmin(q)), int(np.argmax(q))
    for j, ax in enumerate(axs):
        for i in range(n_in):
            v = st.per_seed_avg[:, j, i]
            ref = max(abs(float(st.seed_avg[j, i])), 1e-300)
            rel = (v - st.seed_avg[j, i]) / ref * 100.0
            ax.plot(i + np.linspace(-0.15, 0.15, v.size), rel, "o", ms=3, color="C0")
            lo = (st.seed_bands[lo_i, j, i] - st.seed_avg[j, i]) / ref * 100.0
            hi = (st.seed_bands[hi_i, j, i] - st.seed_avg[j, i]) / ref * 100.0
            ax.vlines(i + 0.25, lo, hi, color="C3", lw=3, alpha=0.6)
        ax.axhline(0.0, color="0.5", lw=0.8)
        ax.set_xticks(range(n_in), [derivative_key(m.outputs[j], x) for x in m.inputs])
        ax.set_ylabel("seed avg - AVG\n(% of |AVG|)")
        ax.grid(alpha=0.3)
    axs[0].set_title(title or f"Spread over {len(st.seeds)} seeds (dots: each seed's sample average; "
                     f"bar: p{q[lo_i]:g}-p{q[hi_i]:g})", fontsize=9)
    return fig


def fig_seed_bands(result: StudyResult, t=None, *, pairs=None, title=None):
    """Derivatives over the samples: median over the seeds and the band between the lowest and
    highest percentile, for ``pairs`` of (output, input) names (default: every derivative of
    the first output)."""
    from matplotlib.figure import Figure

    st = result.stats
    m = result.model
    if st is None:
        raise AeroderivError("fig_seed_bands: no seed is ok; nothing to plot")
    if pairs is None:
        pairs = [(m.outputs[0], x) for x in m.inputs]
    n = st.derivs.shape[1]
    t_given = t is not None
    t = np.arange(n) if t is None else np.asarray(t)
    if t.shape != (n,):
        raise AeroderivError(f"fig_seed_bands: t has shape {t.shape}; expected ({n},)")
    q = st.percentiles
    lo_i, hi_i = int(np.argmin(q)), int(np.argmax(q))
    med_i = int(np.argmin(np.abs(np.asarray(q) - 50.0)))
    fig = Figure(figsize=(9.0, 1.9 * len(pairs) + 0.6), layout="constrained")
    axs = fig.subplots(len(pairs), 1, sharex=True, squeeze=False)[:, 0]
    for ax, (o, x) in zip(axs, pairs):
        try:
            j, i = m.outputs.index(o), m.inputs.index(x)
        except ValueError:
            raise AeroderivError(f"fig_seed_bands: no derivative d{o}/d{x} in this model") from None
        x_axis = t
        ax.fill_between(x_axis, st.sample_bands[lo_i, :, j, i], st.sample_bands[hi_i, :, j, i],
                        color="C0", alpha=0.3, lw=0, label=f"p{q[lo_i]:g}-p{q[hi_i]:g} over seeds")
        ax.plot(x_axis, st.sample_bands[med_i, :, j, i], color="C0", lw=0.9, label="median over seeds")
        ax.axhline(st.pooled_avg[j, i], color="C3", lw=0.9, ls="--", label="pooled AVG")
        ax.set_ylabel(derivative_key(o, x))
        ax.grid(alpha=0.3)
    axs[0].legend(loc="upper right", fontsize=7, ncol=3)
    axs[-1].set_xlabel("time (s)" if t_given else "sample")
    axs[0].set_title(title or "PDM derivatives at every sample: spread over the seeds", fontsize=9)
    return fig


def fig_study_costs(result: StudyResult, *, title=None):
    """Eq. 15 cost against iteration for every seed (and output), failed seeds in red."""
    from matplotlib.figure import Figure

    h = np.asarray(result.history)
    fig = Figure(figsize=(8.0, 3.6), layout="constrained")
    ax = fig.subplots()
    it = np.arange(h.shape[-1])
    for s in range(h.shape[0]):
        rows = h[s] if h.ndim == 3 else h[s][None]
        for k, row in enumerate(rows):
            label = None
            if s == 0 and h.ndim == 3:
                label = result.config.outputs[k]
            color = "C3" if not result.ok[s] else (f"C{k}" if h.ndim == 3 else "C0")
            ax.semilogy(it, row, color=color, lw=0.7, alpha=0.7, label=label)
    if h.ndim == 3:
        ax.legend(fontsize=8)
    ax.set_xlabel("iteration")
    ax.set_ylabel("cost (Eq. 15, scaled)")
    ax.grid(alpha=0.3, which="both")
    ax.set_title(title or f"{result.n_seeds} seeds, {result.config.method}: "
                 f"{int(result.ok.sum())} ok, {len(result.failures)} failed", fontsize=9)
    return fig
