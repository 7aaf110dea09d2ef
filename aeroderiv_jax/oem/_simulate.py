"""Simulation of an output-error model and its exact output sensitivities.

Integration (FVSysID's convention): at sample k the output is y_k = g(x_k, u_k, theta), then
x_{k+1} = one classical RK4 step of dx/dt = f(x, u(s), theta) over the sample time dt
(:func:`aeroderiv_jax.sim._eom.rk4_step`, s in [0, 1] the fraction of the step). The input over
the step is, by default (``inputs="linear"``), interpolated linearly between the samples,
u(s) = u_k + s (u_{k+1} - u_k): the stages see u_k, (u_k + u_{k+1})/2 twice, and u_{k+1}, as
FVSysID's published ``ruku4`` does (and only this reproduces its TC01/TC04 results to all
quoted digits; holding u_k fits better, det R 25% lower on TC01, with derivatives
up to 9% away: Cm_q of TC04).
``inputs="hold"`` keeps u_k over the whole step. The last sample of a segment needs no step.
A model with a ``correct`` hook (artificial stabilisation, :func:`~aeroderiv_jax.oem.stabilized`)
has its state replaced by ``correct(x_k, u_k)`` after y_k and before the step (FVSysID's TC09:
only this order reproduces its estimates). A model without states (``states=()``) is algebraic:
y_k = g(x0 = (), u_k), no integration.
x_0 is the segment's initial state. Segments are
simulated one after another (each from its own x_0) in one traced program.

Sensitivities dy_k/dtheta are forward-mode derivatives (``jax.jacfwd``) through the whole
recursion: exact to rounding, not finite differences.
"""

from __future__ import annotations

from collections.abc import Sequence

import jax
import jax.numpy as jnp
from jaxtyping import Array, Float

from ..sim._eom import rk4_step
from ._model import OemModel

__all__ = ["simulate_segment", "simulate", "Layout"]


def simulate_segment(
    model: OemModel,
    theta: dict,
    x0: Float[Array, " states"],
    u: Float[Array, "samples inputs"],
    dt: float,
    inputs: str = "linear",
) -> Float[Array, "samples outputs"]:
    """Model outputs of one segment: y_k = g(x_k, u_k), x_{k+1} = RK4(f(., u(s)), x_k, dt).

    inputs="hold": u(s) = u_k over the whole step; "linear": u(s) = u_k + s (u_{k+1} - u_k),
    s in [0, 1] the fraction of the step (FVSysID's published ``ruku4``: u_k, the mean of u_k
    and u_{k+1} at mid-step, u_{k+1} at the end).
    """
    x0 = jnp.asarray(x0, dtype=u.dtype)
    if inputs not in ("hold", "linear"):
        raise ValueError(f"inputs={inputs!r}: expected 'hold' or 'linear'")
    if x0.shape[0] == 0:  # algebraic model: every sample at once, no recursion
        return jax.vmap(lambda uk: jnp.asarray(model.output(x0, uk, theta),
                                               dtype=u.dtype).reshape(-1))(u)
    u_next = jnp.concatenate([u[1:], u[-1:]], axis=0)

    def step(x, uu):
        uk, un = uu
        y = jnp.asarray(model.output(x, uk, theta), dtype=u.dtype).reshape(-1)

        def f(s, xx):
            us = uk if inputs == "hold" else uk + s * (un - uk)
            return jnp.asarray(model.state(xx, us, theta)).reshape(-1)

        if model.correct is not None:  # after the output: y_k sees the uncorrected state
            x = jnp.asarray(model.correct(x, uk, theta), dtype=u.dtype).reshape(-1)
        return rk4_step(f, x, dt), y

    _, ys = jax.lax.scan(step, x0, (u, u_next))
    return ys


class Layout:
    """Where each estimated quantity sits in the free-parameter vector p.

    p = [free model parameters (model order) | initial states, segment by segment (when the
    model's x0 is "estimate")]. ``names`` labels every entry of p.
    """

    def __init__(self, model: OemModel, n_segments: int):
        self.model = model
        self.free = model.free
        self.fixed = tuple(n for n in model.params if n in model.fixed)
        self.n_segments = n_segments
        self.estimate_x0 = model.x0 == "estimate"
        x0_names = (
            tuple(f"x0_{s}_{i}" for i in range(n_segments) for s in model.states)
            if self.estimate_x0 else ()
        )
        self.names = self.free + x0_names

    def pack(self, values: dict, x0s: Sequence) -> tuple:
        """(p, fixed values) from a dict of parameter values and the segments' initial states."""
        p = [values[n] for n in self.free]
        if self.estimate_x0:
            for x0 in x0s:
                p.extend(list(x0))
        return jnp.asarray(p, float), jnp.asarray([values[n] for n in self.fixed], float)

    def unpack(self, p, fixed_vals, x0s_data) -> tuple[dict, list]:
        theta = {n: p[i] for i, n in enumerate(self.free)}
        theta.update({n: fixed_vals[j] for j, n in enumerate(self.fixed)})
        if self.estimate_x0:
            nf, nx = len(self.free), len(self.model.states)
            x0s = [p[nf + i * nx: nf + (i + 1) * nx] for i in range(self.n_segments)]
        else:
            x0s = list(x0s_data)
        return theta, x0s


def simulate(layout: Layout, p, fixed_vals, x0s, us, dt,
             inputs: str = "linear") -> Float[Array, "samples outputs"]:
    """The outputs of all segments, stacked along the samples (segment 0 first)."""
    theta, x0s = layout.unpack(p, fixed_vals, x0s)
    ys = [simulate_segment(layout.model, theta, x0, u, dt, inputs) for x0, u in zip(x0s, us)]
    return jnp.concatenate(ys, axis=0)


def outputs_and_sensitivities(layout: Layout, p, fixed_vals, x0s, us, dt, inputs: str = "linear"):
    """(y (N, ny), S = dy/dp (N, ny, n_p)) by forward-mode differentiation of :func:`simulate`."""

    def f(q):
        y = simulate(layout, q, fixed_vals, x0s, us, dt, inputs)
        return y, y

    S, y = jax.jacfwd(f, has_aux=True)(p)
    return y, S
