"""Bounds of an output-error fit whose inputs are measured with noise.

The output-error method takes its inputs as exact; the Cramer-Rao bound it reports assumes that
all the noise is on the outputs. When an input u_k carries measurement noise n_k (white, of
standard deviation sigma per channel, independent across channels and samples), that noise drives
the simulated outputs, y(u + n) ~ y(u) + J n with J = dy/du, and moves the estimate, to first
order, by

    delta theta = F^-1 S^T R^-1 (e + J n),    F = S^T R^-1 S,

(S = dy/dtheta, R the output-noise covariance of the fit, e the output noise), so that

    Cov(theta) = F^-1 + F^-1 W diag(sigma^2) W^T F^-1,    W = S^T R^-1 J,

summed over samples and segments. This module computes W exactly: one reverse-mode product of the
simulation with respect to its inputs per estimated quantity (``jax.vjp`` through the RK4
recursion, vmapped over the quantities), never the (N ny) x (N nu) matrix J itself.

R is the fit's, estimated from the residuals, which contain J n too, so that part of the inputs'
noise is counted twice (on the ATTAS twin, taking the inputs' share out of R changed the bounds by
up to about 10%; not done here). The noise levels are the user's (sensor specifications, or a noise estimate of the
input signals: ``input_noise="estimate"`` takes each input's white-noise level from its own
samples, :func:`estimate_input_noise`); what the bound predicts is only as good as they are.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import jax
import jax.numpy as jnp
import numpy as np

from .._compile import CompileCache
from .._errors import AeroderivError
from .._noise_level import white_noise_std
from ._simulate import simulate

__all__ = ["estimate_input_noise", "input_noise_sigma", "input_noise_middle"]

_CACHE = CompileCache(maxsize=8)


def estimate_input_noise(model, data) -> dict:
    """{input channel: std}: each input's white-noise level from its own samples, pooled over the
    segments (:func:`aeroderiv_jax._noise_level.white_noise_std`: the robust second-difference
    estimate; a noise-free input of steps gives 0, smoothed noise reads low)."""
    return {c: white_noise_std([np.asarray(u)[:, j] for u in data.u])
            for j, c in enumerate(model.inputs)}


def input_noise_sigma(model, input_noise, data=None) -> np.ndarray:
    """(nu,) standard deviations in the model's input order from ``{channel: std}`` (channels
    not named: 0) or "estimate" (:func:`estimate_input_noise` on ``data``). One clear error for
    an unknown channel or a value that is not a finite number >= 0."""
    if isinstance(input_noise, str) and input_noise == "estimate" and data is not None:
        input_noise = estimate_input_noise(model, data)
    if not isinstance(input_noise, Mapping):
        raise AeroderivError("oem: input_noise must be a mapping {input channel: noise std} or "
                             f"'estimate', got {input_noise!r}")
    unknown = sorted(set(input_noise) - set(model.inputs))
    if unknown:
        raise AeroderivError(f"oem: input_noise names {', '.join(map(repr, unknown))}, not inputs of "
                             f"model {model.name} ({', '.join(model.inputs)})")
    sig = np.zeros(len(model.inputs))
    for c, v in input_noise.items():
        ok = isinstance(v, (int, float, np.floating, np.integer)) and not isinstance(v, bool)
        if not ok or not math.isfinite(float(v)) or float(v) < 0:
            raise AeroderivError(f"oem: input_noise[{c!r}] must be a finite number >= 0, got {v!r}")
        sig[model.inputs.index(c)] = float(v)
    return sig


def input_noise_middle(layout, data, p, fixed_vals, x0s, us, S, R, sigma, inputs: str) -> np.ndarray:
    """W diag(sigma^2) W^T (module docstring) at the estimates ``p``: (n_p, n_p).

    S: (N, ny, n_p) the output sensitivities at ``p``; R: (ny, ny) the fit's noise covariance.
    """
    Rinv = np.linalg.inv(np.asarray(R, float))
    cots = jnp.asarray(np.einsum("kip,ij->pkj", np.asarray(S, float), Rinv), dtype=p.dtype)
    shapes = tuple(u.shape for u in us)
    key = ("oem-input-noise", layout.model.state, layout.model.output, layout.model.correct,
           layout.names, layout.fixed, shapes, data.dt, inputs, str(p.dtype))

    def build():
        def ws(q, f, x, u, c):
            _, vjp = jax.vjp(lambda uu: simulate(layout, q, f, x, uu, data.dt, inputs), u)
            return jax.vmap(lambda cj: vjp(cj)[0])(c)

        return jax.jit(ws)

    fn, _ = _CACHE.get(key, build)
    W = fn(p, fixed_vals, x0s, us, cots)  # per segment: (n_p, N_i, nu)
    s2 = np.asarray(sigma, float) ** 2
    return sum(np.einsum("pkc,c,qkc->pq", np.asarray(w), s2, np.asarray(w)) for w in W)
