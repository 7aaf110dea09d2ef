"""The whole job on a flight: start from the paper's fit on the coefficients, train by output
error, read the derivatives off (the lateral equations: :func:`fit_output_error`; the HFB-320
longitudinal ones, steps 1-3 alike on the record's coefficients of
:func:`~aeroderiv_jax.neural_oem.hfb320_coefficients`: :func:`fit_hfb320_output_error`).

1. :func:`aeroderiv_jax.fitting.fit_flight` on the coefficient flight (CY, Cl, Cn against beta,
   pstar, rstar, da, dr: the paper's way, one call, ``fit_config.seeds`` seeds vmapped): the
   start, close enough to the data that the simulation does not diverge at the first step;
2. :func:`~aeroderiv_jax.neural_oem.train_output_error` of those networks, every seed, inside
   the lateral equations on the segments of the output-error flight
   (:func:`aeroderiv_jax.oem.lateral_6dof_data`: measured beta, p, r, phi and ay at the CG or
   at the accelerometer, ``config.ay``);
3. :func:`~aeroderiv_jax.neural_oem.neural_oem_tables` of the trained networks (PDM, Eq. 25),
   and of the start beside them.

A Ctrl-C during step 1 raises KeyboardInterrupt (no training starts from a cut-short start);
during step 2 it ends the training with the INTERRUPTED status, as every training does.
"""

from __future__ import annotations

import dataclasses

from ..aircraft import ATTAS, Aircraft
from ..fitting import FitConfig, fit_flight
from ..oem._lateral6 import lateral_6dof_data
from ..oem._model import OemData
from ._derivs import neural_oem_tables
from ._equations import EQUATIONS
from ._longitudinal import _check_layout, hfb320_coefficients
from ._train import NeuralOemConfig, NeuralOemResult, train_output_error

__all__ = ["NeuralOemFit", "fit_output_error", "fit_hfb320_output_error"]


@dataclasses.dataclass
class NeuralOemFit:
    """start: the coefficient fit (:class:`~aeroderiv_jax.fitting.FitResult`); result: the
    output-error training (:class:`~aeroderiv_jax.neural_oem.NeuralOemResult`); tables: ``PDM``
    and ``PDM_seeds`` of the trained networks, ``PDM_start`` of the start at the same samples;
    segments: the indices of the output-error flight's segments used."""

    start: object
    result: NeuralOemResult
    tables: dict
    segments: list | None


def fit_output_error(coefficients, flight=None, aircraft: Aircraft = ATTAS, *,
                     fit_config: FitConfig | None = None,
                     config: NeuralOemConfig = NeuralOemConfig(), segments=None,
                     progress: bool = False) -> NeuralOemFit:
    """Coefficient fit on ``coefficients`` (a FlightData with beta, pstar, rstar, da, dr, CY, Cl,
    Cn), then output-error training on the CG channels of ``flight`` (default: the same
    flight) restricted to ``segments`` (indices; None: all); the module docstring's steps.
    ``fit_config`` (default :class:`~aeroderiv_jax.fitting.FitConfig` with the paper's
    channels) is the start's; its ``inputs``/``outputs`` must be the network's."""
    flight = coefficients if flight is None else flight
    data = lateral_6dof_data(flight, aircraft, segments=segments, ay=config.ay)  # fails early on bad channels
    return _fit_and_train("lateral_6dof", coefficients, data, aircraft, fit_config, config,
                          segments, progress)


def _fit_and_train(equations: str, coefficients, data, aircraft, fit_config, config, segments,
                   progress, dtype=None) -> NeuralOemFit:
    """Steps 1-3 of the module docstring in ``equations`` (checked data in hand; ``dtype`` as
    :func:`~aeroderiv_jax.fitting.fit_flight`'s). A coefficient fit stopped by Ctrl-C raises
    KeyboardInterrupt: no output-error training starts from a cut-short start (a Ctrl-C during
    the output-error training ends it with the INTERRUPTED status, as every training does)."""
    from ..report._fit_files import was_interrupted

    eq = EQUATIONS[equations]
    fc = (fit_config or FitConfig()).replace(inputs=eq.inputs, outputs=eq.outputs)
    start = fit_flight(coefficients, fc, progress=progress, dtype=dtype)
    if was_interrupted(start.train.status):
        raise KeyboardInterrupt("the coefficient fit was interrupted: no output-error training")
    res = train_output_error(start.model, data, aircraft, config, progress=progress,
                             equations=equations)
    tables = neural_oem_tables(res)
    tables["PDM_start"] = neural_oem_tables(res, model=res.start)["PDM"]
    return NeuralOemFit(start, res, tables, None if segments is None else list(segments))


def fit_hfb320_output_error(data: OemData, *, coefficients=None,
                            fit_config: FitConfig | None = None,
                            config: NeuralOemConfig = NeuralOemConfig(),
                            progress: bool = False) -> NeuralOemFit:
    """The module docstring's steps in the HFB-320 longitudinal equations: the network (vhat,
    alpha, qhat, de) -> (CD, CL, Cm) fitted on ``coefficients`` (default
    :func:`~aeroderiv_jax.neural_oem.hfb320_coefficients` of ``data``: the paper's way, from
    the measured channels), then trained by output error on ``data``
    (:func:`aeroderiv_jax.oem.tc04_data`'s layout; x0 per ``config.x0``), then its derivatives
    with TC04's keys. ``fit_config``'s ``inputs``/``outputs`` are replaced by the network's."""
    _check_layout(data, "fit_hfb320_output_error")
    coef = hfb320_coefficients(data) if coefficients is None else coefficients
    return _fit_and_train("hfb320_longitudinal", coef, data, ATTAS, fit_config, config, None,
                          progress)
