"""An output-error model and the data it is fitted to.

A model is two pure functions over the same arguments,

    state(x, u, theta)  -> xdot   (nx,)      the state equations  dx/dt = f(x, u, theta)
    output(x, u, theta) -> y      (ny,)      the observation equations y = g(x, u, theta)

with ``x`` the state vector (nx,), ``u`` the input vector of one sample (nu,) and ``theta`` a dict
name -> scalar of every parameter (free and fixed alike). Biases are ordinary parameters: a state
bias is a constant added in ``state``, an output bias one added in ``output``. A model without
states (an algebraic, regression model) has ``states=()`` and a ``state`` that returns
``jnp.zeros(0)``.

Writing a model of one's own::

    def state(x, u, th):
        alpha, q = x
        return jnp.stack([th["Z_alpha"] * alpha + q + th["Z_de"] * u[0],
                          th["M_alpha"] * alpha + th["M_q"] * q + th["M_de"] * u[0]])

    def output(x, u, th):
        return x

    model = OemModel("mine", states=("alpha", "q"), inputs=("de",), outputs=("alpha", "q"),
                     start={"Z_alpha": -1.0, "Z_de": -0.1, "M_alpha": -3.0, "M_q": -1.0,
                            "M_de": -3.0},
                     state=state, output=output)

The parameter names and their order are those of ``start`` (a dict keeps its order);
``fixed`` names the parameters held at their start values.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
from jaxtyping import Array, Float

from .._errors import AeroderivError

__all__ = ["OemModel", "OemData", "oem_data"]


@dataclass(frozen=True, eq=False)
class OemModel:
    """A state-space model for the output-error method (see the module docstring).

    name: a label. states, inputs, outputs: names, in the order of ``x``, ``u`` and ``y``.
    start: parameter name -> start value (its order is the parameter order). state, output:
    the model's two functions. fixed: names held at their start values. x0: how each segment's
    initial state is obtained - ``"data"`` (the values in :attr:`OemData.x0`, fixed: given
    numbers or the segment's first measured sample, as the data builder chose) or
    ``"estimate"`` (one free parameter ``x0_<state>_<segment>`` per state and segment, started
    from :attr:`OemData.x0`). correct: None, or ``correct(x, u, theta) -> x``, applied to the
    state at each sample after its output and before the integration step (u: that sample's
    inputs); the artificial stabilisation of :func:`~aeroderiv_jax.oem.stabilized` uses it.
    base: the physical model this one transforms (decoupled, stabilised, eigenvalue-shifted:
    :mod:`._transforms`), whose stability a result reports; None for a model of its own.
    """

    name: str
    states: tuple[str, ...]
    inputs: tuple[str, ...]
    outputs: tuple[str, ...]
    start: Mapping[str, float]
    state: Callable = field(repr=False)
    output: Callable = field(repr=False)
    fixed: frozenset = frozenset()
    x0: str = "data"
    doc: str = field(default="", repr=False)
    correct: Callable | None = field(default=None, repr=False)
    base: "OemModel | None" = field(default=None, repr=False)

    def __post_init__(self):
        for attr in ("states", "inputs", "outputs"):
            object.__setattr__(self, attr, tuple(getattr(self, attr)))
        object.__setattr__(self, "start", {k: float(v) for k, v in dict(self.start).items()})
        object.__setattr__(self, "fixed", frozenset(self.fixed))
        unknown = sorted(self.fixed - set(self.start))
        if unknown:
            raise AeroderivError(f"OemModel {self.name}: fixed names unknown parameters {unknown}")
        if self.x0 not in ("data", "estimate"):
            raise AeroderivError(f"OemModel {self.name}: x0={self.x0!r}: expected 'data' or 'estimate'")

    @property
    def params(self) -> tuple[str, ...]:
        """The parameter names, in order."""
        return tuple(self.start)

    @property
    def free(self) -> tuple[str, ...]:
        """The names of the free (estimated) model parameters, in order."""
        return tuple(n for n in self.start if n not in self.fixed)

    def replace(self, **changes) -> "OemModel":
        """A copy with fields changed; ``start`` may be a partial dict (updates the values)."""
        if "start" in changes:
            s = dict(self.start)
            extra = sorted(set(changes["start"]) - set(s))
            if extra:
                raise AeroderivError(f"OemModel {self.name}: start names unknown parameters {extra}")
            s.update(changes["start"])
            changes["start"] = s
        return dataclasses.replace(self, **changes)


class OemData(NamedTuple):
    """Measured outputs and inputs of one or more segments (manoeuvres), one sample time.

    z[i]: (samples_i, outputs) measured outputs of segment i; u[i]: (samples_i, inputs) measured
    inputs; x0[i]: (states,) the initial state (or its start value when estimated); dt: the
    sample time in seconds; t[i]: the time column (for plots; not used by the fit).
    """

    z: tuple
    u: tuple
    x0: tuple
    dt: float
    t: tuple = ()


def oem_data(
    z: Float[Array, "samples outputs"] | Sequence,
    u: Float[Array, "samples inputs"] | Sequence,
    dt: float,
    x0: Float[Array, " states"] | Sequence | None = None,
    t: Sequence | None = None,
) -> OemData:
    """An :class:`OemData` from one segment's arrays or from sequences of segments.

    ``x0`` is one initial state (every segment), one per segment, or None (zeros of width 0,
    for a model without states: give it explicitly otherwise).
    """
    one = isinstance(z, np.ndarray) or hasattr(z, "shape")
    zs = [np.asarray(z, float)] if one else [np.asarray(a, float) for a in z]
    us = [np.asarray(u, float)] if one else [np.asarray(a, float) for a in u]
    if len(zs) != len(us):
        raise AeroderivError(f"oem_data: {len(zs)} output segments but {len(us)} input segments")
    for i, (a, b) in enumerate(zip(zs, us)):
        if a.ndim != 2 or b.ndim != 2 or a.shape[0] != b.shape[0]:
            raise AeroderivError(
                f"oem_data: segment {i}: z {a.shape} and u {b.shape} must be 2-D with equal rows"
            )
    if x0 is None:
        x0s = [np.zeros(0) for _ in zs]
    else:
        a = np.asarray(x0, float)
        x0s = [a] * len(zs) if a.ndim == 1 else [np.asarray(r, float) for r in a]
    if len(x0s) != len(zs):
        raise AeroderivError(f"oem_data: {len(x0s)} initial states for {len(zs)} segments")
    if not float(dt) > 0:
        raise AeroderivError(f"oem_data: dt={dt!r}: expected a positive sample time")
    ts = tuple(np.asarray(a, float) for a in t) if t is not None else ()
    return OemData(tuple(zs), tuple(us), tuple(x0s), float(dt), ts)


def check_finite_channels(channels: Mapping, name: str) -> None:
    """One line naming ``name`` (the flight), the channel and the first sample that is not finite."""
    for c, v in channels.items():
        if not np.all(np.isfinite(v)):
            i = int(np.flatnonzero(~np.isfinite(v))[0])
            raise AeroderivError(f"{name}: channel {c!r} is not finite at sample {i}")


def selected_segments(flight, segments, name: str):
    """(index, slice) of each chosen segment of ``flight`` (all of them when ``segments`` is
    None), checked one by one in the order given; an index outside the record, or no segment at
    all, is a one-line error naming ``name``."""
    slices = flight.segment_slices()
    idx = range(len(slices)) if segments is None else list(segments)
    n = 0
    for i in idx:
        if not 0 <= int(i) < len(slices):
            raise AeroderivError(f"{name}: segment {i}: the record has {len(slices)} segment(s)")
        n += 1
        yield i, slices[int(i)]
    if not n:
        raise AeroderivError(f"{name}: no segments selected")


def segments_data(flight, ch: dict, outputs, inputs, n_states: int, segments, name: str) -> OemData:
    """An :class:`OemData` with one segment per chosen manoeuvre of ``flight``
    (:func:`selected_segments`): z the channels ``outputs`` of ``ch`` (name -> array over the
    whole flight), u the channels ``inputs``, x0 each segment's first ``n_states`` outputs."""
    zs, us, x0s, ts = [], [], [], []
    for i, s in selected_segments(flight, segments, name):
        if s.stop - s.start < 2:
            raise AeroderivError(f"{name}: segment {i} has fewer than two samples")
        z = np.column_stack([ch[c][s] for c in outputs])
        zs.append(z)
        us.append(np.column_stack([ch[c][s] for c in inputs]))
        x0s.append(z[0, :n_states].copy())
        ts.append(flight.t[s])
    return oem_data(zs, us, flight.dt, x0s, ts)


def check_data(model: OemModel, data: OemData) -> None:
    """One clear line naming what does not fit between a model and its data."""
    ny, nu, nx = len(model.outputs), len(model.inputs), len(model.states)
    for i, (z, u, x0) in enumerate(zip(data.z, data.u, data.x0)):
        if z.shape[1] != ny:
            raise AeroderivError(
                f"{model.name}: segment {i}: z has {z.shape[1]} columns, model outputs {model.outputs}"
            )
        if u.shape[1] != nu:
            raise AeroderivError(
                f"{model.name}: segment {i}: u has {u.shape[1]} columns, model inputs {model.inputs}"
            )
        if np.shape(x0) != (nx,):
            raise AeroderivError(
                f"{model.name}: segment {i}: x0 has shape {np.shape(x0)}, model states {model.states}"
            )
        for name, a in (("z", z), ("u", u), ("x0", x0)):
            if not np.all(np.isfinite(a)):
                raise AeroderivError(f"{model.name}: segment {i}: {name} holds NaN or inf")
