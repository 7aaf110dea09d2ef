"""Output error for unstable (or nearly unstable) systems: model and data transformations.

Plain output error integrates the model open loop; when the system is unstable, a small
parameter error makes the simulated states grow without bound, the sensitivities explode and
Gauss-Newton either diverges or settles on a wrong, stable model (Jategaonkar, *Flight Vehicle
System Identification*, ch. 9; FVSysID's test cases 6-10). The remedies here are written for any
:class:`~aeroderiv_jax.oem.OemModel` whose states are also measured outputs; each returns a new
model (and, where the data change, new data) for the same :func:`~aeroderiv_jax.oem.oem`:

* :func:`measured_states_as_inputs` (a regression start, FVSysID's TC06): the state equations
  and the outputs other than the states themselves are evaluated on the measured states,
  xdot = f(z_x, u); the outputs that are states are the integrated ones. Nothing is fed back:
  for a linear model the problem is linear in the parameters and cannot diverge.
* :func:`decoupled` (equation decoupling, TC07): in the equation of state i chosen other states
  x_j are replaced by their measurements z_j (by default every other state); the outputs keep
  the integrated states. Cutting the coupling that makes the system unstable leaves stable
  first-order equations (or a stable cascade) driven by measured signals.
* :func:`stabilized` (output error with artificial stabilisation, TC09): at each sample, after
  its output, the state is pulled towards its measurement, x_k <- x_k + K (z_k - x_k),
  K = diag(gains), before the integration step (a fixed-gain filter; TC09 uses K = 0.05 on w;
  this order - y_k from the uncorrected state - is the one that reproduces TC09).
* :func:`eigen_shifted` with :func:`eigen_shift_data` (eigenvalue transformation): data and
  model multiplied by exp(-lambda t); for a linear, homogeneous model (no constant terms)
  x~ = x exp(-lambda t) obeys x~dot = (A - lambda I) x~ + B u~, y~ = C x~ + D u~, every
  eigenvalue moves by -lambda and the same parameters are estimated on stable dynamics.

The measured states travel as extra input columns named ``<state>_meas`` (appended by
:func:`with_measured_states`), so they are interpolated over an integration step like every
input. The stabilised variant needs the measurement at the end of the step, which the step's
linearly interpolated inputs carry (u(s = 1) = u_{k+1}).
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from .._errors import AeroderivError
from ._model import OemData, OemModel

__all__ = ["with_measured_states", "measured_states_as_inputs", "decoupled", "stabilized",
           "eigen_shifted", "eigen_shift_data"]


def _measured_columns(model: OemModel) -> list[int]:
    cols = []
    for s in model.states:
        if s not in model.outputs:
            raise AeroderivError(f"{model.name}: state {s!r} is not a measured output; the "
                                 "transformation needs every state measured")
        cols.append(model.outputs.index(s))
    return cols


def with_measured_states(model: OemModel, data: OemData) -> OemData:
    """``data`` with the measured states (the output columns named like ``model``'s states)
    appended to the inputs, in state order: u -> [u, z_states]."""
    cols = _measured_columns(model)
    us = tuple(np.column_stack([u, z[:, cols]]) for z, u in zip(data.z, data.u))
    return data._replace(u=us)


def _split(model: OemModel, u):
    nu = len(model.inputs)
    return u[:nu], u[nu:nu + len(model.states)]


def _meas_inputs(model: OemModel) -> tuple:
    return model.inputs + tuple(f"{s}_meas" for s in model.states)


def measured_states_as_inputs(model: OemModel) -> OemModel:
    """The state equations and the outputs that are not states evaluated on the measured
    states: xdot = f(z_x, u), y = g(z_x, u) except the state outputs, which are the integrated
    x. Data: :func:`with_measured_states`."""
    cols = _measured_columns(model)

    def state(x, u, th):
        uu, xm = _split(model, u)
        return model.state(xm, uu, th)

    def output(x, u, th):
        uu, xm = _split(model, u)
        y = jnp.asarray(model.output(xm, uu, th)).reshape(-1)
        y_int = jnp.asarray(model.output(x, uu, th)).reshape(-1)
        return y.at[jnp.asarray(cols)].set(y_int[jnp.asarray(cols)])

    return model.replace(name=f"{model.name}/regression", inputs=_meas_inputs(model),
                         state=state, output=output, base=model.base or model)


def decoupled(model: OemModel, couplings: dict | None = None) -> OemModel:
    """Equation decoupling: the equation of state i sees the measured x_j for the states j
    named in ``couplings[i]`` (a dict state -> states; default: every other state in every
    equation) and the model's states otherwise; the outputs keep the integrated states.
    Data: :func:`with_measured_states`."""
    _measured_columns(model)
    states = model.states
    if couplings is None:
        couplings = {s: tuple(o for o in states if o != s) for s in states}
    for eq, used in couplings.items():
        bad = sorted({eq, *used} - set(states)) or sorted({eq} & set(used))
        if bad:
            raise AeroderivError(f"{model.name}: decoupling {eq!r}: {bad} not other states of "
                                 f"{states}")
    swap = [np.array([s in couplings.get(eq, ()) for s in states]) for eq in states]

    def state(x, u, th):
        uu, xm = _split(model, u)
        rows = []
        for i, mask in enumerate(swap):
            xi = jnp.where(jnp.asarray(mask), xm, x)
            rows.append(jnp.asarray(model.state(xi, uu, th)).reshape(-1)[i])
        return jnp.stack(rows)

    def output(x, u, th):
        return model.output(x, _split(model, u)[0], th)

    return model.replace(name=f"{model.name}/decoupled", inputs=_meas_inputs(model),
                         state=state, output=output, base=model.base or model)


def stabilized(model: OemModel, gains) -> OemModel:
    """Output error with artificial stabilisation: at each sample, after its output,
    x_k <- x_k + K (z_k - x_k) with K = diag(``gains``) (a dict state -> gain, missing states 0,
    or a sequence in state order), then the integration step.

    Returned as a model with a ``correct(x, u, theta)`` hook that the simulation applies
    (:mod:`._simulate`). Data: :func:`with_measured_states`.
    """
    _measured_columns(model)
    if isinstance(gains, dict):
        unknown = sorted(set(gains) - set(model.states))
        if unknown:
            raise AeroderivError(f"{model.name}: stabilisation gains for unknown states {unknown}")
        k = [float(gains.get(s, 0.0)) for s in model.states]
    else:
        k = [float(g) for g in gains]
        if len(k) != len(model.states):
            raise AeroderivError(f"{model.name}: {len(k)} stabilisation gains for states "
                                 f"{model.states}")
    K = np.asarray(k)

    def state(x, u, th):
        return model.state(x, _split(model, u)[0], th)

    def output(x, u, th):
        return model.output(x, _split(model, u)[0], th)

    def correct(x, u, th):
        xm = _split(model, u)[1]
        return x + jnp.asarray(K, x.dtype) * (xm - x)

    return model.replace(name=f"{model.name}/stabilized", inputs=_meas_inputs(model),
                         state=state, output=output, correct=correct,
                         base=model.base or model)


def eigen_shifted(model: OemModel, lam: float) -> OemModel:
    """The eigenvalue transformation's model: x~dot = f(x~, u~) - lambda x~, y~ = g(x~, u~).

    Exact for a linear model without constant terms (f, g linear in x and u); the estimates are
    those of the original model. Data: :func:`eigen_shift_data` with the same lambda.
    """
    lam = float(lam)

    def state(x, u, th):
        return jnp.asarray(model.state(x, u, th)).reshape(-1) - lam * x

    return model.replace(name=f"{model.name}/eigen_shift", state=state,
                         base=model.base or model)


def eigen_shift_data(data: OemData, lam: float) -> OemData:
    """Outputs, inputs and initial states multiplied by exp(-lambda t), t = k dt from each
    segment's first sample (the initial state at t = 0 is unchanged)."""
    lam = float(lam)
    zs, us = [], []
    for z, u in zip(data.z, data.u):
        w = np.exp(-lam * data.dt * np.arange(z.shape[0]))[:, None]
        zs.append(z * w)
        us.append(u * w)
    return data._replace(z=tuple(zs), u=tuple(us))
