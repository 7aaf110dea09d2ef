"""Training the network inside the equations of motion by output error.

:func:`train_output_error` minimises the cost of :mod:`._cost` with the project's hand-written
SCG (:func:`aeroderiv_jax.train._scg.scg_algorithm`, the paper's Sec. II.C) or optimistix BFGS
(:func:`aeroderiv_jax.train._optx.bfgs_algorithm`), the gradient by reverse mode through the RK4
recursion. The run goes through the training package's one driver (:mod:`aeroderiv_jax.train._loop`:
``member_programs`` -> ``compile_programs`` through a compile cache -> ``drive_chunks``): chunks
of iterations, a progress bar, Ctrl-C between chunks (status INTERRUPTED, the last finished
chunk's weights), one status per network. Several networks (a leading seed axis on the weights,
e.g. the seeds of :func:`aeroderiv_jax.fitting.fit_flight`) are trained together, ``jax.vmap``
over the seeds; one that fails stops alone.

A simulation that is not finite (a start far from the data, a step into a region where the
model leaves every bound) is a status, NONFINITE, with the last finite weights kept: the
optimisers check the cost and gradient at every step.

``method="gauss-newton"`` (:func:`._gauss_newton._train_gauss_newton`) is the output-error method's own
iteration, as :func:`aeroderiv_jax.oem.oem` runs it, on the network's weights and the initial
states flattened into one vector p (``jax.flatten_util.ravel_pytree``): relaxation (R from the
residuals at p, held for the step), the Gauss-Newton information F = sum_k S_k^T R^-1 S_k and
G = sum_k S_k^T R^-1 v_k with S_k = dy_k/dp exact by ``jax.jacfwd`` through the RK4 recursion
(some 150 tangents against 5 N outputs: forward mode is the cheaper one), a step accepted when
det R at p + delta is finite and not larger, and ``oem``'s convergence test (|det R_new -
det R_old| / det R_new < ``tol`` after an accepted step). It is a loop of its own, not ``oem``:
``oem`` takes named scalar parameters and solves F delta = G undamped, and the network's
weights have exactly or nearly singular directions in F (a one-neuron layer's scale against the
next layer's weights), so the step is Levenberg-Marquardt damped instead of halved: (F_s +
lambda I) x = G_s with F_s = F scaled to a unit diagonal (as ``oem``'s ``_solve``), lambda
starting at ``lm_lambda`` (1e-8: Gauss-Newton), times 10 after every rejected trial (at most
``lm_steps`` trials per iteration), over 10 after an accepted step. No trial that lowers the
cost: STALLED (some trial finite) or NONFINITE (none). The loop runs one seed after another in
Python between compiled programs (one linearisation, one cost), Ctrl-C between iterations
(INTERRUPTED, the last accepted weights).
"""

from __future__ import annotations

import dataclasses
import math
import time

import jax
import jax.numpy as jnp
import numpy as np

from .._compile import CompileCache, signature
from .._errors import AeroderivError
from ..aircraft import ATTAS, Aircraft
from ..derivs._checks import batch_ndim
from ..nn import Model
from ..oem._lateral6 import AY_FORMS
from ..oem._model import OemData, check_data
from ..sim._eom import G0
from ..train import Status, status_message, status_ok
from ..train._loop import RUNNING, compile_programs, drive_chunks, final_status, member_programs
from ._cost import initial_states, output_error_cost, residual_covariance, simulate_all
from ._equations import equations_of

__all__ = ["NeuralOemConfig", "NeuralOemResult", "train_output_error", "NEURAL_OEM_METHODS"]

#: The optimisers: the hand-written SCG, optimistix BFGS, and Gauss-Newton with relaxation and
#: Levenberg-Marquardt damping (the output-error method's iteration, module docstring).
NEURAL_OEM_METHODS = ("scg", "bfgs", "gauss-newton")
_X0 = ("estimate", "data")


@dataclasses.dataclass(frozen=True)
class NeuralOemConfig:
    """How the network is trained by output error.

    method: "scg", "bfgs" or "gauss-newton" (module docstring); iterations: the limit; x0: "estimate" (each segment's initial
    state a parameter, started at the data's x0: its first measured sample, or TC04's fixed x0
    in :func:`aeroderiv_jax.oem.tc04_data`) or "data" (held there);
    diagonal_R: R's diagonal only (as ``oem``); inputs: "linear" or "hold" over an RK4 step
    (:mod:`aeroderiv_jax.oem._simulate`); checkpoint: ``jax.checkpoint`` around the state
    equations (default; measured on the Ail+Rud records: 3.6 times less temporary memory and a
    gradient about 3 times faster on this CPU than storing every stage's intermediates); gtol: relative gradient tolerance (None: sqrt(eps); 0: run
    every iteration); chunk: iterations per compiled chunk (None: iterations/50, at least 10).
    Gauss-Newton only: tol, ``oem``'s convergence test on the relative change of det R;
    lm_lambda, the first damping; lm_steps, the trials (damping x 10 each) per iteration.
    ay: the lateral specific force fitted at the CG ("cg", data channel ``ay``) or where the
    accelerometer sits ("sensor", ``ay_acc``: nothing differentiated;
    :func:`~aeroderiv_jax.neural_oem.neural_lateral_6dof`); the lateral equations only.
    """

    method: str = "scg"
    iterations: int = 3000
    x0: str = "estimate"
    diagonal_R: bool = True
    inputs: str = "linear"
    checkpoint: bool = True
    gtol: float | None = None
    chunk: int | None = None
    tol: float = 1e-4
    lm_lambda: float = 1e-8
    lm_steps: int = 16
    ay: str = "cg"

    def __post_init__(self):
        if self.method not in NEURAL_OEM_METHODS:
            raise AeroderivError(f"output error: method={self.method!r}: expected one of "
                                 f"{', '.join(NEURAL_OEM_METHODS)}")
        it = self.iterations
        if isinstance(it, bool) or not isinstance(it, (int, np.integer)) or it < 0:
            raise AeroderivError(f"output error: iterations={it!r}: expected an integer >= 0")
        if self.x0 not in _X0:
            raise AeroderivError(f"output error: x0={self.x0!r}: expected 'estimate' or 'data'")
        if self.ay not in AY_FORMS:
            raise AeroderivError(f"output error: ay={self.ay!r}: expected one of {', '.join(map(repr, AY_FORMS))}")
        if self.inputs not in ("linear", "hold"):
            raise AeroderivError(f"output error: inputs={self.inputs!r}: expected 'linear' or 'hold'")
        if self.chunk is not None and (not isinstance(self.chunk, (int, np.integer)) or self.chunk < 1):
            raise AeroderivError(f"output error: chunk={self.chunk!r}: expected an integer >= 1")
        if not (float(self.tol) > 0 and float(self.lm_lambda) >= 0 and int(self.lm_steps) >= 1):
            raise AeroderivError(f"output error: tol={self.tol!r}, lm_lambda={self.lm_lambda!r}, "
                                 f"lm_steps={self.lm_steps!r}: expected tol > 0, lm_lambda >= 0, "
                                 "lm_steps >= 1")

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


@dataclasses.dataclass(frozen=True)
class NeuralOemResult:
    """What :func:`train_output_error` returns; arrays carry a leading seed axis.

    model: the trained network(s) (weights (seeds, ...), the start's scalings); start: the
    network it started from; x0: (seeds, segments, states) initial states (estimated or the
    data's); cost, start_cost: J at the end and at the start; history: (seeds, iterations + 1)
    J after each iteration (NaN after the end); status, iterations, n_fun, n_grad per seed;
    R: (seeds, ny, ny) the residual covariance at the end; y: per segment (seeds, N_i, ny) the
    simulated outputs; z: per segment the measured ones; memory: bytes of the compiled chunk
    program (XLA's memory analysis: arguments, outputs, temporaries); seconds of compilation
    and of the run. gradient: Gauss-Newton only, (seeds, parameters) dJ/dp at the end (p the
    flattened weights and initial-state offsets of :mod:`._cost`; -G/N of the last
    linearisation), else None.
    """

    model: Model
    start: Model
    x0: np.ndarray
    cost: np.ndarray
    start_cost: np.ndarray
    history: np.ndarray
    status: np.ndarray
    iterations: np.ndarray
    n_fun: np.ndarray
    n_grad: np.ndarray
    R: np.ndarray
    y: tuple
    z: tuple
    data: OemData
    aircraft: Aircraft
    config: NeuralOemConfig
    compile_seconds: float
    run_seconds: float
    wall_seconds: float
    memory: dict
    interrupted: bool = False
    gradient: np.ndarray | None = None

    @property
    def message(self) -> str:
        return status_message(self.status if self.status.size > 1 else self.status[0])

    @property
    def ok(self) -> np.ndarray:
        """(seeds,) True where the run is ok (a normal end or INTERRUPTED) with a finite cost."""
        return status_ok(self.status) & np.isfinite(self.cost)

    @property
    def seconds_per_iteration(self) -> float:
        """Run seconds over the iterations of the longest-running seed."""
        return self.run_seconds / max(int(np.max(self.iterations)), 1)

    @property
    def residuals(self) -> tuple:
        return tuple(z[None] - y for z, y in zip(self.z, self.y))


_CACHE = CompileCache(maxsize=8)


def _algorithm(method: str, gtol):
    from ..train._optx import BfgsConfig, bfgs_algorithm
    from ..train._scg import ScgConfig, scg_algorithm

    if method == "scg":
        return lambda fun: scg_algorithm(fun, ScgConfig(gtol=gtol))
    return lambda fun: bfgs_algorithm(fun, BfgsConfig(gtol=gtol))


def _programs(config: NeuralOemConfig, model, template: Model, dt: float, n_data: int):
    kw = dict(model=model, template=template, dt=dt, inputs=config.inputs,
              diagonal_R=config.diagonal_R)
    build = _algorithm(config.method, config.gtol)

    def algorithm_of(*args):
        return build(lambda p: output_error_cost(p, args, **kw))

    start_m, advance_m = member_programs(algorithm_of, config.iterations)
    none = (None,) * n_data
    start_b = jax.vmap(start_m, in_axes=(0,) + none)
    advance_b = jax.vmap(advance_m, in_axes=(0, None) + none)
    sim = jax.vmap(lambda p, *args: simulate_all(p, args, model=model, template=template, dt=dt,
                                                 inputs=config.inputs), in_axes=(0,) + none)
    return jax.jit(start_b), jax.jit(advance_b), jax.jit(sim)


def _memory(executable) -> dict:
    try:
        m = executable.memory_analysis()
    except Exception:  # not every backend reports it
        return {}
    if m is None:
        return {}
    out = {k: int(getattr(m, f"{k}_size_in_bytes", 0) or 0)
           for k in ("argument", "output", "temp", "generated_code")}
    out["total"] = out["argument"] + out["output"] + out["temp"]
    return out


def _problem(start: Model, data: OemData, aircraft, config, g, equations=None):
    eq = equations_of(start, equations)
    model = eq.model(aircraft, g, config.checkpoint, config.ay)
    check_data(model, data)
    nb = batch_ndim(start)
    if nb > 1:
        raise AeroderivError(f"output error: the network's weights carry {nb} leading axes; "
                             "expected none or one (seeds)")
    dt_ = jnp.result_type(float)
    w = jax.tree_util.tree_map(lambda a: jnp.asarray(a, dt_)[None] if nb == 0 else jnp.asarray(a, dt_),
                               start.params)
    n_seeds = w[0].shape[0]
    x0_data = jnp.asarray(np.stack([np.asarray(x, float) for x in data.x0]), dt_)
    zcat = np.concatenate(data.z, axis=0)
    s = zcat[:, :len(model.states)].std(axis=0)
    x0_scale = jnp.asarray(np.where(s > 0, s, 1.0), dt_)
    params = {"w": w}
    if config.x0 == "estimate":
        params["dx0"] = jnp.zeros((n_seeds,) + x0_data.shape, dt_)
    args = (start.x_scaling, start.y_scaling, x0_data, x0_scale,
            tuple(jnp.asarray(u, dt_) for u in data.u), jnp.asarray(zcat, dt_))
    template = start.replace(params=())
    return model, template, params, args, nb


def train_output_error(
    start: Model,
    data: OemData,
    aircraft: Aircraft = ATTAS,
    config: NeuralOemConfig = NeuralOemConfig(),
    *,
    g: float = G0,
    progress: bool = False,
    callback=None,
    equations: str | None = None,
) -> NeuralOemResult:
    """Train ``start`` (an :class:`~aeroderiv_jax.nn.Model`, weights with or without a leading
    seed axis: e.g. ``fit_flight(...).model``) by output error (module docstring) inside the
    equations its outputs name: (beta, pstar, rstar, da, dr) -> (CY, Cl, Cn) in
    :func:`~aeroderiv_jax.neural_oem.neural_lateral_6dof` on ``data`` from
    :func:`aeroderiv_jax.oem.lateral_6dof_data`, or (vhat, alpha, qhat, de) -> (CD, CL, Cm) in
    :func:`~aeroderiv_jax.neural_oem.neural_hfb320_longitudinal` on ``data`` from
    :func:`aeroderiv_jax.oem.tc04_data` (``aircraft``, ``g`` and ``config.ay`` are the lateral
    equations' only; the HFB-320's constants are its own). ``equations``: None (chosen by the
    network's outputs) or one of :data:`~aeroderiv_jax.neural_oem.NEURAL_OEM_EQUATIONS`, checked
    against the network.

    ``callback(iteration, cost (seeds,), status (seeds,))`` after every chunk; ``progress``: a
    bar (a plain line without a terminal). Bad input (shapes, channels, non-finite data) raises
    :class:`AeroderivError`; a simulation that is not finite does not: it is the status
    NONFINITE of that seed.
    """
    t_wall = time.perf_counter()
    if not isinstance(config, NeuralOemConfig):
        raise AeroderivError(f"output error: config must be a NeuralOemConfig, got {type(config).__name__}")
    model, template, params, args, nb = _problem(start, data, aircraft, config, g, equations)
    if config.method == "gauss-newton":
        from ._gauss_newton import _train_gauss_newton

        return _train_gauss_newton(start, data, aircraft, config, g, params, args, template,
                                   progress, callback, t_wall, equations)
    key = ("neural_oem", config.method, config.iterations, config.inputs, config.diagonal_R,
           config.gtol, model.state, model.output, template.inputs, template.outputs,
           template.gain, template.layout, float(data.dt), signature((params, args)))

    def build():
        start_fn, advance_fn, sim_fn = _programs(config, model, template, float(data.dt), len(args))
        s_c, a_c = compile_programs(start_fn, advance_fn, params, args)
        return s_c, a_c, sim_fn

    (start_c, advance_c, sim_fn), compile_seconds = _CACHE.get(key, build)
    max_iters = config.iterations
    chunk = config.chunk or max(10, math.ceil(max_iters / 50))

    def on_chunk(carry, k, bar):
        cost = np.asarray(carry.state.cost)
        if bar is not None:
            fin = cost[np.isfinite(cost)]
            if fin.size:
                bar.set_postfix(J=f"{float(fin.max()):.5g}")
        if callback is not None:
            callback(k, cost, np.asarray(carry.state.status))

    t_run = time.perf_counter()
    carry = jax.block_until_ready(start_c(params, *args))
    start_cost = np.asarray(carry.state.cost)
    carry, interrupted = drive_chunks(
        lambda c, k: advance_c(c, jnp.int32(k), *args), carry, max_iters, chunk,
        running=lambda c: bool((np.asarray(c.state.status) == RUNNING).any()),
        on_chunk=on_chunk if progress or callback is not None else None,
        desc=f"output error ({config.method})" if progress else None,
    )
    run_seconds = time.perf_counter() - t_run
    s = carry.state
    k = np.asarray(s.k)
    status = np.asarray(final_status(s.status, k, max_iters, interrupted))
    p = s.params
    y = np.asarray(sim_fn(p, *args))
    zcat = np.asarray(args[-1])
    R = np.stack([np.asarray(residual_covariance(jnp.asarray(zcat - yi), config.diagonal_R))
                  for yi in y])
    cuts = np.cumsum([a.shape[0] for a in data.z])[:-1]
    x0 = np.asarray(jax.vmap(lambda q: initial_states(q, args[2], args[3]))(p))
    return NeuralOemResult(
        model=start.replace(params=p["w"]), start=start.replace(params=params["w"]), x0=x0,
        cost=np.asarray(s.cost), start_cost=start_cost, history=np.asarray(carry.history),
        status=status, iterations=k, n_fun=np.asarray(s.n_fun), n_grad=np.asarray(s.n_grad),
        R=R, y=tuple(np.split(y, cuts, axis=1)), z=tuple(np.asarray(a) for a in data.z), data=data,
        aircraft=aircraft, config=config, compile_seconds=compile_seconds, run_seconds=run_seconds,
        wall_seconds=time.perf_counter() - t_wall, memory=_memory(advance_c),
        interrupted=bool(interrupted or (status == int(Status.INTERRUPTED)).any()),
    )
