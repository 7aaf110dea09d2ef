"""The whole job on a flight: start from the paper's fit on the coefficients, train by output
error, read the derivatives off.

1. :func:`aeroderiv_jax.fitting.fit_flight` on the coefficient flight (CY, Cl, Cn against beta,
   pstar, rstar, da, dr: the paper's way, one call, ``fit_config.seeds`` seeds vmapped): the
   start, close enough to the data that the simulation does not diverge at the first step;
2. :func:`~aeroderiv_jax.neural_oem.train_output_error` of those networks, every seed, inside
   the lateral equations on the segments of the output-error flight
   (:func:`aeroderiv_jax.oem.lateral_6dof_data`: measured beta, p, r, phi and ay at the CG or
   at the accelerometer, ``config.ay``);
3. :func:`~aeroderiv_jax.neural_oem.neural_oem_tables` of the trained networks (PDM, Eq. 25),
   and of the start beside them.
"""

from __future__ import annotations

import dataclasses

from ..aircraft import ATTAS, Aircraft
from ..fitting import FitConfig, fit_flight
from ..oem._lateral6 import lateral_6dof_data
from ._derivs import neural_oem_tables
from ._model import NETWORK_INPUTS, NETWORK_OUTPUTS
from ._train import NeuralOemConfig, NeuralOemResult, train_output_error

__all__ = ["NeuralOemFit", "fit_output_error"]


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
    fc = fit_config or FitConfig()
    fc = fc.replace(inputs=NETWORK_INPUTS, outputs=NETWORK_OUTPUTS)
    flight = coefficients if flight is None else flight
    data = lateral_6dof_data(flight, aircraft, segments=segments, ay=config.ay)  # fails early on bad channels
    start = fit_flight(coefficients, fc, progress=progress)
    res = train_output_error(start.model, data, aircraft, config, progress=progress)
    tables = neural_oem_tables(res)
    tables["PDM_start"] = neural_oem_tables(res, model=res.start)["PDM"]
    return NeuralOemFit(start, res, tables, None if segments is None else list(segments))
