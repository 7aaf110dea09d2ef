"""The output-error method: maximum likelihood by Gauss-Newton with relaxation.

Cost (unknown noise covariance, Jategaonkar ch. 4): J = det R, with R = (1/N) sum_k v_k v_k^T
the covariance of the residuals v_k = z_k - y_k(theta) over all N samples of all segments;
``diagonal_R=True`` (FVSysID's choice) keeps only its diagonal. Each iteration (relaxation):

1. R from the residuals at the current theta (held fixed for step 2);
2. one Gauss-Newton step on sum_k v_k^T R^-1 v_k: F = sum_k S_k^T R^-1 S_k,
   G = sum_k S_k^T R^-1 v_k, delta = F^-1 G, with S_k = dy_k/dtheta exact (``jax.jacfwd``
   through the RK4 recursion, :mod:`._simulate`);
3. the step is accepted if det R at theta + delta is finite and not larger than before;
   otherwise it is halved, at most ``max_halvings`` times.

Convergence (FVSysID's rule): |det R_new - det R_old| / det R_new < ``tol`` (1e-4) after an
accepted step; at most ``max_iter`` (50) iterations. A start whose simulation is not finite,
or a step that stays non-finite after every halving, ends with status DIVERGED and the last
finite estimates; a step that cannot lower the cost (finite) ends STALLED; the iteration limit
ends MAX_STEPS. Never a NaN result called converged.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np

from .._colored import colored_middle_segments, resolve_colored
from .._compile import CompileCache
from .._errors import AeroderivError
from ..train import Status, status_message
from . import _crb, _quality
from ._input_noise import input_noise_middle, input_noise_sigma
from ._model import OemData, OemModel, check_data
from ._simulate import Layout, outputs_and_sensitivities, simulate

__all__ = ["OemResult", "oem", "output_sensitivities", "simulate_outputs"]

_CACHE = CompileCache(maxsize=16)


@dataclass(frozen=True)
class OemResult:
    """What an output-error fit returns.

    estimates: name -> value of every model parameter (fixed ones at their values) and of the
    estimated initial states. crb: name -> Cramer-Rao bound (free quantities), rstd: name ->
    100 CRB / |estimate| (%); crb_colored: the coloured-residual bounds (None unless asked), by
    the estimator ``colored_method`` ("morelli" or "newey-west" with ``max_lag``).
    names: the free quantities in the order of ``correlation`` and ``information``.
    high_correlations: ((a, b, r), ...) with |r| > 0.9. residuals, y: per segment (N_i, ny).
    R, det_R: the noise covariance at the estimates. cost_history: det R at the start and after
    each iteration. status: a :class:`~aeroderiv_jax.train.Status`. compile_seconds: compiling
    the two programs (0 on a cache hit); seconds_per_iteration: the mean wall time of one.
    crb_input_noise: the bounds with the inputs' measurement noise ``input_noise`` ({channel:
    std}, as given or estimated; channels with none left out) carried into the estimates
    (:mod:`._input_noise`); None unless asked.
    """

    model: str
    names: tuple
    estimates: dict
    crb: dict
    rstd: dict
    correlation: np.ndarray
    high_correlations: tuple
    information: np.ndarray
    residuals: tuple
    y: tuple
    R: np.ndarray
    det_R: float
    iterations: int
    cost_history: tuple
    status: Status
    message: str
    crb_colored: dict | None
    compile_seconds: float
    seconds_per_iteration: float
    fit_ratios: dict = dataclasses.field(default_factory=dict)
    fit_quality: str = "unknown"
    eigenvalues: tuple = ()
    stable: bool | None = None
    colored_method: str | None = None
    max_lag: int | None = None
    crb_input_noise: dict | None = None
    input_noise: dict | None = None

    @property
    def success(self) -> bool:
        """Converged by det R's rule and not a poor fit (:mod:`._quality`)."""
        return int(self.status) == int(Status.CONVERGED) and self.fit_quality != "poor"

    @property
    def verdict(self) -> str:
        """One line for a report: the stopping status, the fit, the identified model's stability."""
        words = [self.status.name.lower()]
        if self.fit_ratios:
            worst = max(self.fit_ratios, key=lambda k: self.fit_ratios[k])
            med = float(np.median(list(self.fit_ratios.values())))
            words.append(f"fit {self.fit_quality} (residual variance {med:.3g} x the noise level "
                         f"of the data, median over outputs; worst {worst} {self.fit_ratios[worst]:.3g} x)")
        if self.eigenvalues:
            ev = ", ".join(_fmt_eig(e) for e in self.eigenvalues)
            words.append(f"identified model {'stable' if self.stable else 'UNSTABLE'} "
                         f"(eigenvalues {ev})")
        if not self.success:
            words.append("NOT a success" + (": the iteration converged, the model does not fit"
                                            if self.fit_quality == "poor" and
                                            int(self.status) == int(Status.CONVERGED) else ""))
        return "; ".join(words)


def _fmt_eig(e) -> str:
    e = complex(e)
    return f"{e.real:.5g}" if abs(e.imag) < 1e-12 else f"{e.real:.5g}{e.imag:+.5g}j"


def _kernels(layout: Layout, data: OemData, diagonal_R: bool, inputs: str):
    dt = data.dt
    N = sum(z.shape[0] for z in data.z)

    def covariance(v):
        R = v.T @ v / N
        return jnp.diag(jnp.diag(R)) if diagonal_R else R

    def cost(p, fixed_vals, x0s, us, z):
        y = simulate(layout, p, fixed_vals, x0s, us, dt, inputs)
        R = covariance(z - y)
        return jnp.linalg.det(R)

    def step(p, fixed_vals, x0s, us, z):
        y, S = outputs_and_sensitivities(layout, p, fixed_vals, x0s, us, dt, inputs)
        v = z - y
        R = covariance(v)
        Rinv = jnp.linalg.inv(R)
        F = jnp.einsum("kip,ij,kjq->pq", S, Rinv, S)
        G = jnp.einsum("kip,ij,kj->p", S, Rinv, v)
        return y, S, R, F, G

    return cost, step


def _compiled(layout: Layout, data: OemData, diagonal_R: bool, inputs: str, args):
    shapes = tuple((z.shape, u.shape) for z, u in zip(data.z, data.u))
    key = ("oem", layout.model.state, layout.model.output, layout.model.correct, layout.names,
           layout.fixed, shapes, data.dt, diagonal_R, inputs, str(args[0].dtype))

    def build():
        cost, step = _kernels(layout, data, diagonal_R, inputs)
        return (jax.jit(cost).lower(*args).compile(), jax.jit(step).lower(*args).compile())

    return _CACHE.get(key, build)


def _solve(F: np.ndarray, G: np.ndarray) -> np.ndarray:
    d = np.sqrt(np.abs(np.diag(F)))
    d = np.where(d > 0, d, 1.0)
    Fs = F / np.outer(d, d)
    try:
        x = np.linalg.solve(Fs, G / d)
    except np.linalg.LinAlgError:
        x = np.linalg.lstsq(Fs, G / d, rcond=None)[0]
    return x / d


def _prepare(model: OemModel, data: OemData, start: dict | None):
    if not isinstance(model, OemModel):
        raise AeroderivError(f"oem: model must be an OemModel, got {type(model).__name__}")
    check_data(model, data)
    if start:
        model = model.replace(start=start)
    layout = Layout(model, len(data.z))
    p0, fixed_vals = layout.pack(model.start, data.x0)
    x0s = tuple(jnp.asarray(x) for x in data.x0)
    us = tuple(jnp.asarray(u) for u in data.u)
    z = jnp.asarray(np.concatenate(data.z, axis=0))
    return model, layout, p0, (fixed_vals, x0s, us, z)


def output_sensitivities(model: OemModel, data: OemData, values: dict | None = None,
                         inputs: str = "linear"):
    """(y (N, ny), S = dy/dp (N, ny, n_p), names) at ``values`` (default: the start values).

    The exact sensitivities the fit uses (its compiled program), exposed for checks.
    """
    model, layout, p, rest = _prepare(model, data, values)
    (_, step_fn), _ = _compiled(layout, data, True, inputs, (p,) + rest)
    y, S = step_fn(p, *rest)[:2]
    return np.asarray(y), np.asarray(S), layout.names


def simulate_outputs(model: OemModel, data: OemData, values: dict | None = None,
                     inputs: str = "linear") -> np.ndarray:
    """The model outputs y (N, ny) of all segments at ``values`` (default: the start values)."""
    model, layout, p, rest = _prepare(model, data, values)
    fixed_vals, x0s, us, _ = rest
    shapes = tuple(u.shape for u in data.u)
    key = ("oem-sim", model.state, model.output, model.correct, layout.names, layout.fixed,
           shapes, data.dt, inputs)
    fn, _ = _CACHE.get(key, lambda: jax.jit(
        lambda q, f, x, u: simulate(layout, q, f, x, u, data.dt, inputs)))
    return np.asarray(fn(p, fixed_vals, x0s, us))


def oem(
    model: OemModel,
    data: OemData,
    *,
    start: dict | None = None,
    max_iter: int = 50,
    tol: float = 1e-4,
    max_halvings: int = 10,
    diagonal_R: bool = True,
    inputs: str = "linear",
    colored: bool | str = False,
    max_lag: int | None = None,
    input_noise: dict | None = None,
) -> OemResult:
    """Fit ``model`` to ``data`` by the output-error method (see the module docstring).

    start: values replacing some of the model's start values. colored: also compute the
    coloured-residual bounds, by the estimator named ("morelli": every lag, no window, Morelli &
    Klein's correction; "newey-west": Bartlett window to ``max_lag`` samples; True: "morelli",
    or "newey-west" with ``max_lag``), the one the EEM uses (:mod:`aeroderiv_jax._colored`). inputs: the input
    over an integration step, "hold" (u_k) or "linear" (u_k to u_{k+1}; :mod:`._simulate`).
    input_noise: ``{input channel: noise std}`` (white, in the channel's units; channels not
    named: exact), or "estimate" (each input's white-noise level from its own samples), to also
    compute the bounds with that noise carried through the simulation into the estimates
    (``crb_input_noise``; the levels used in ``input_noise``; :mod:`._input_noise`); the
    white-residual Cramer-Rao bound assumes exact inputs.
    """
    if inputs not in ("hold", "linear"):
        raise AeroderivError(f"oem: inputs={inputs!r}: expected 'hold' or 'linear'")
    colored = resolve_colored(colored, max_lag)
    if int(max_iter) < 0 or not float(tol) > 0 or int(max_halvings) < 0:
        raise AeroderivError(f"oem: max_iter={max_iter}, tol={tol}, max_halvings={max_halvings}: "
                             "expected max_iter >= 0, tol > 0, max_halvings >= 0")
    model, layout, p, rest = _prepare(model, data, start)
    sigma_u = None if input_noise is None else input_noise_sigma(model, input_noise, data)
    (cost_fn, step_fn), compile_s = _compiled(layout, data, diagonal_R, inputs, (p,) + rest)

    t0 = time.perf_counter()
    y, S, R, F, G = (np.asarray(a) for a in step_fn(p, *rest))
    J = float(np.linalg.det(R))
    history = [J]
    status, it = None, 0
    finite = np.isfinite(J) and np.all(np.isfinite(S)) and np.all(np.isfinite(F))
    if not finite:
        status = Status.DIVERGED
    while status is None:
        if it >= max_iter:
            status = Status.MAX_STEPS
            break
        delta = _solve(F, G)
        accepted, any_finite = False, False
        for _ in range(max_halvings + 1):
            trial = p + jnp.asarray(delta)
            Jt = float(cost_fn(trial, *rest))
            if np.isfinite(Jt):
                any_finite = True
                if Jt <= J:
                    accepted = True
                    break
            delta = 0.5 * delta
        if not accepted:
            status = Status.STALLED if any_finite else Status.DIVERGED
            break
        it += 1
        outs = tuple(np.asarray(a) for a in step_fn(trial, *rest))
        if not all(np.all(np.isfinite(a)) for a in outs):
            status = Status.DIVERGED  # keep p: the last estimates with finite sensitivities
            break
        p = trial
        y, S, R, F, G = outs
        rel = abs(Jt - J) / Jt if Jt > 0 else 0.0
        J = float(np.linalg.det(R))
        history.append(J)
        if rel < tol:
            status = Status.CONVERGED
    seconds = time.perf_counter() - t0
    in_mid = None
    if sigma_u is not None and np.all(np.isfinite(F)) and np.all(np.isfinite(S)):
        in_mid = input_noise_middle(layout, data, p, *rest[:3], S, R, sigma_u, inputs)
    return _result(model, layout, data, np.asarray(p), y, S, R, F, it, history, status,
                   colored, compile_s, seconds / max(it, 1), tol, sigma_u, in_mid)


def _result(model, layout, data, p, y, S, R, F, it, history, status, colored, compile_s, spi, tol,
            sigma_u=None, in_mid=None):
    names = layout.names
    cov = _crb._inverse(F) if np.all(np.isfinite(F)) else np.full_like(F, np.nan)
    crb = _crb.bounds(cov)
    C = _crb.correlation(cov)
    est = dict(model.start)
    est.update({n: float(v) for n, v in zip(names, p)})
    z = np.concatenate(data.z, axis=0)
    v = z - y
    cuts = np.cumsum([a.shape[0] for a in data.z])[:-1]
    crb_col = None
    method, max_lag = colored
    if method is not None and np.all(np.isfinite(cov)):
        Rinv = np.linalg.inv(R)
        M = colored_middle_segments(v, S, cuts.tolist(), Rinv, method=method, max_lag=max_lag, xp=np)
        crb_col = dict(zip(names, _crb.bounds(cov @ M @ cov).tolist()))
    crb_in = None  # the inputs' noise carried into the estimates (._input_noise)
    if in_mid is not None and np.all(np.isfinite(cov)):
        crb_in = dict(zip(names, _crb.bounds(cov + cov @ in_mid @ cov).tolist()))
    with np.errstate(divide="ignore", invalid="ignore"):
        rstd = 100.0 * crb / np.abs(p)
    ratios = _quality.fit_ratios(np.split(v, cuts), data.z)
    phys = model.base or model
    ev = _quality.eigenvalues(phys, est, _x0_of(layout, p, data), data.u[0][0])
    stable = bool(np.all(ev.real < 0)) if ev.size and np.all(np.isfinite(ev)) else None
    return OemResult(
        model=model.name, names=names, estimates=est, crb=dict(zip(names, crb.tolist())),
        rstd=dict(zip(names, rstd.tolist())), correlation=C,
        high_correlations=_crb.high_correlations(C, names), information=F,
        residuals=tuple(np.split(v, cuts)), y=tuple(np.split(y, cuts)), R=R,
        det_R=float(np.linalg.det(R)), iterations=it, cost_history=tuple(history),
        status=status, message=_message(status, tol), crb_colored=crb_col,
        colored_method=method, max_lag=max_lag,
        compile_seconds=compile_s, seconds_per_iteration=spi,
        fit_ratios=dict(zip(model.outputs, ratios.tolist())),
        fit_quality=_quality.fit_quality(ratios),
        eigenvalues=tuple(complex(e) for e in ev), stable=stable,
        crb_input_noise=crb_in,
        input_noise=None if sigma_u is None else {
            c: float(v) for c, v in zip(model.inputs, sigma_u) if v > 0},
    )


def _x0_of(layout, p, data):
    """The first segment's initial state (estimated or given)."""
    if layout.estimate_x0:
        nf = len(layout.free)
        return np.asarray(p[nf:nf + len(layout.model.states)])
    return np.asarray(data.x0[0])


def _message(status, tol: float) -> str:
    """The status in the words of this method: it converges on the change of det R, not on a
    gradient norm as the trainer's runs do."""
    if int(status) == int(Status.CONVERGED):
        return f"det R changed by less than {tol:g} (relative) in the last iteration"
    return status_message(status)
