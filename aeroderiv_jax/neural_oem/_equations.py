"""Which equations of motion a network is the aerodynamic model of.

Two sets, told apart by the network's outputs (and checked on its inputs):

* ``"lateral_6dof"``: (beta, pstar, rstar, da, dr) -> (CY, Cl, Cn) in
  :func:`~aeroderiv_jax.neural_oem.neural_lateral_6dof` (data:
  :func:`aeroderiv_jax.oem.lateral_6dof_data`);
* ``"hfb320_longitudinal"``: (vhat, alpha, qhat, de) -> (CD, CL, Cm) in
  :func:`~aeroderiv_jax.neural_oem.neural_hfb320_longitudinal` (data:
  :func:`aeroderiv_jax.oem.tc04_data`).

:func:`equations_of` returns the :class:`Equations` record that training, the derivative
tables and the start fit read: the network's channels, the names the derivative keys give them,
how the hybrid model is built and where the network is differentiated.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import numpy as np

from .._errors import AeroderivError
from ..nn import Model
from ..oem._lateral6 import rate_regressors
from ._longitudinal import (LONGITUDINAL_INPUTS, LONGITUDINAL_KEYS, LONGITUDINAL_OUTPUTS,
                            hfb320_segment_regressors, neural_hfb320_longitudinal)
from ._model import NETWORK_INPUTS, NETWORK_OUTPUTS, neural_lateral_6dof

__all__ = ["Equations", "EQUATIONS", "NEURAL_OEM_EQUATIONS", "equations_of", "check_network"]


class Equations(NamedTuple):
    """name (``train_output_error``'s ``equations=``), label (in messages), the network's inputs
    and outputs, keys (the inputs as the derivative keys name them), model(aircraft, g,
    checkpoint, ay) -> the hybrid OemModel, regressors(data, aircraft) -> (N, inputs) where the
    network is differentiated (the measured samples of the data)."""

    name: str
    label: str
    inputs: tuple
    outputs: tuple
    keys: tuple
    model: Callable
    regressors: Callable


def _lateral_regressors(data, aircraft):
    z = np.concatenate(data.z, axis=0)
    u = np.concatenate(data.u, axis=0)
    return np.column_stack(rate_regressors(z.T, u.T, aircraft.span))


EQUATIONS = {
    "lateral_6dof": Equations(
        "lateral_6dof", "the lateral equations", NETWORK_INPUTS, NETWORK_OUTPUTS, NETWORK_INPUTS,
        lambda ac, g, ck, ay: neural_lateral_6dof(ac, g=g, checkpoint=ck, ay=ay),
        _lateral_regressors),
    "hfb320_longitudinal": Equations(
        "hfb320_longitudinal", "the HFB-320 longitudinal equations", LONGITUDINAL_INPUTS,
        LONGITUDINAL_OUTPUTS, LONGITUDINAL_KEYS,
        lambda ac, g, ck, ay: neural_hfb320_longitudinal(checkpoint=ck),
        lambda data, ac: hfb320_segment_regressors(data)),
}
#: The names of the equation sets a network can be trained in.
NEURAL_OEM_EQUATIONS = tuple(EQUATIONS)


def _maps(net: Model) -> str:
    return f"{', '.join(net.inputs) or '?'} -> {', '.join(net.outputs) or '?'}"


def _needs(eq: Equations) -> str:
    return f"{eq.label} need {', '.join(eq.inputs)} -> {', '.join(eq.outputs)}"


def _differs(net: Model, eq: Equations) -> str:
    what = [w for w, a, b in (("inputs", net.inputs, eq.inputs), ("outputs", net.outputs, eq.outputs))
            if tuple(a) != tuple(b)]
    return " and ".join(what)


def equations_of(net: Model, equations: str | None = None) -> Equations:
    """The :class:`Equations` of ``net``: those named ``equations`` (one of
    :data:`NEURAL_OEM_EQUATIONS`), or with None those whose outputs the network has. A network
    that does not map exactly their inputs to their outputs is one line naming what differs."""
    if not isinstance(net, Model):
        raise AeroderivError(f"neural_oem: expected an nn.Model, got {type(net).__name__}")
    if equations is not None and equations not in EQUATIONS:
        raise AeroderivError(f"neural_oem: equations={equations!r}: expected one of "
                             f"{', '.join(NEURAL_OEM_EQUATIONS)}")
    if equations is None:
        found = [e for e in EQUATIONS.values() if tuple(net.outputs) == e.outputs]
        if not found:
            raise AeroderivError(
                f"neural_oem: the network maps {_maps(net)}; "
                + "; ".join(_needs(e) for e in EQUATIONS.values()))
        eq = found[0]
    else:
        eq = EQUATIONS[equations]
    if tuple(net.inputs) != eq.inputs or tuple(net.outputs) != eq.outputs:
        raise AeroderivError(f"neural_oem: the network maps {_maps(net)}; {_needs(eq)} "
                             f"({_differs(net, eq)} differ)")
    return eq


def check_network(net: Model, equations: str | None = None) -> None:
    """:func:`equations_of` for its error alone."""
    equations_of(net, equations)


def key_names(net: Model) -> tuple:
    """The network's inputs as the derivative keys name them: the equations' keys where the
    network is one of theirs, else its own input names."""
    for e in EQUATIONS.values():
        if tuple(net.inputs) == e.inputs and tuple(net.outputs) == e.outputs:
            return e.keys
    return tuple(net.inputs)
