"""The output-error cost of the hybrid model over all segments, and the simulation it rests on.

For segments i = 1..n with measured outputs z_k (beta, p, r, phi, ay in the lateral equations;
V, alpha, theta, q, qdot, ax, az in the HFB-320's) and the model outputs
y_k(w, x0_i) of :func:`aeroderiv_jax.oem.simulate_segment` (the project's RK4, inputs linear
over a step as the OEM), the residuals v_k = z_k - y_k over all N samples give

    R(w) = (1/N) sum_k v_k v_k^T          (diagonal part only with ``diagonal_R``, as ``oem``)
    J(w) = (1/2) log det R(w)

J is the negative log-likelihood per sample of Gaussian output noise with the covariance R
estimated from the residuals (constants dropped): N J + N ny (1 + log 2 pi)/2 is the full
-log L. ``oem``'s Gauss-Newton minimises det R by relaxation (R from the residuals, then a step
on sum v^T R^-1 v with R held). The gradient of J at w is exactly the gradient of the
relaxation cost (1/2N) sum_k v_k^T R^-1 v_k with R held at R(w) (the derivative of log det R
through R is R^-1 dR, which is that cost's derivative at fixed R): a gradient method on J
re-estimates R at every evaluation, the limit of relaxation, and has the same minimum.

Parameters ``{"w": network weights, "dx0": (segments, states)}``: each segment's initial state is
x0_i = x0_data_i + dx0_i * s, with s the standard deviation of each measured state over all
samples (so that the initial states and the weights are of one scale for the optimiser);
without "dx0" the initial states are the data's (each segment's first measured sample).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from ..nn import Model, Scaling
from ..oem._simulate import simulate_segment

__all__ = ["simulate_all", "output_error_cost", "residual_covariance"]


def _network(template: Model, weights, xs: Scaling, ys: Scaling) -> Model:
    return Model(weights, xs, ys, template.inputs, template.outputs, template.gain, template.layout)


def initial_states(params, x0_data, x0_scale):
    """(segments, states) initial states from the parameters (module docstring)."""
    if "dx0" in params:
        return x0_data + params["dx0"] * x0_scale
    return x0_data


def simulate_all(params, args, *, model, template: Model, dt: float, inputs: str = "linear"):
    """Model outputs (N, ny) of all segments stacked (segment 0 first)."""
    xs, ys, x0_data, x0_scale, us, _ = args
    net = _network(template, params["w"], xs, ys)
    x0s = initial_states(params, x0_data, x0_scale)
    return jnp.concatenate([simulate_segment(model, net, x0s[i], u, dt, inputs)
                            for i, u in enumerate(us)], axis=0)


def residual_covariance(v, diagonal_R: bool = True):
    """R = v^T v / N (its diagonal only with ``diagonal_R``)."""
    R = v.T @ v / v.shape[0]
    return jnp.diag(jnp.diag(R)) if diagonal_R else R


def output_error_cost(params, args, *, model, template: Model, dt: float, inputs: str = "linear",
                      diagonal_R: bool = True):
    """J = (1/2) log det R(w) (module docstring). ``args`` = (x_scaling, y_scaling, x0_data
    (segments, states), x0_scale (states,), inputs per segment (tuple), z (N, ny))."""
    z = args[-1]
    v = z - simulate_all(params, args, model=model, template=template, dt=dt, inputs=inputs)
    if diagonal_R:
        return 0.5 * jnp.sum(jnp.log(jnp.mean(v * v, axis=0)))
    return 0.5 * jnp.linalg.slogdet(residual_covariance(v, False))[1]


def cost_and_gradient(params, args, **kw):
    """(J, dJ/dparams) by reverse mode through the integration."""
    return jax.value_and_grad(lambda p: output_error_cost(p, args, **kw))(params)
