"""Neural output error: the paper's network trained inside the equations of motion.

The partial differential method (PDM) reads the derivatives off a network fitted to aerodynamic
coefficients that a preprocessing chain computes from the sensors, differentiating smoothed
rates. Here the same network is the aerodynamic model of the equations of motion - the
lateral-directional ones (:func:`aeroderiv_jax.oem.lateral_6dof`'s) or the HFB-320's
longitudinal ones (:func:`aeroderiv_jax.oem.hfb320_longitudinal`'s, FVSysID TC04), integrated
by the project's one RK4 - and is trained by output error on the measured outputs: the
derivatives are still a network's partial derivatives, with no structure assumed, but no
measured signal is differentiated to fit them.

* :func:`neural_lateral_6dof`: the hybrid model (an :class:`~aeroderiv_jax.oem.OemModel` whose
  theta is an :class:`~aeroderiv_jax.nn.Model` of beta, pstar, rstar, da, dr -> CY, Cl, Cn);
  :data:`NETWORK_INPUTS`, :data:`NETWORK_OUTPUTS`;
* :func:`neural_hfb320_longitudinal`: the longitudinal hybrid model (theta an
  :class:`~aeroderiv_jax.nn.Model` of vhat = V/V0, alpha, qhat = q cbar/V0, de -> CD, CL, Cm:
  TC04's variables, so that its partial derivatives are TC04's derivatives, keyed as TC04
  names them, :data:`LONGITUDINAL_KEYS`); :data:`LONGITUDINAL_INPUTS`,
  :data:`LONGITUDINAL_OUTPUTS`; :func:`hfb320_coefficients`: CD, CL, Cm and the network's
  inputs from the record's measured channels (the output equations inverted), what the start
  network is fitted on; :data:`NEURAL_OEM_EQUATIONS`: the equation sets a network is trained in,
  chosen by its outputs (:mod:`._equations`);
* :func:`output_error_cost`, :func:`simulate_all`: J = (1/2) log det R over all segments, R
  estimated from the residuals; the gradient by reverse mode through the integration;
* :func:`train_output_error`, :class:`NeuralOemConfig`, :class:`NeuralOemResult`,
  :data:`NEURAL_OEM_METHODS`: SCG (hand-written) or optimistix BFGS through the training
  package's one driver (chunks, progress, Ctrl-C, a status per seed; seeds vmapped), or
  ``"gauss-newton"``: the OEM's relaxation with exact forward-mode sensitivities and
  Levenberg-Marquardt damping, one seed after another (:mod:`._train`);
* :func:`fit_output_error`, :class:`NeuralOemFit`: the whole job on a flight - the network
  fitted the paper's way on the coefficients (one :func:`~aeroderiv_jax.fitting.fit_flight`
  call), then trained by output error, then its derivatives; :func:`fit_hfb320_output_error`
  the same on the HFB-320 record;
* :func:`neural_oem_tables`, :func:`neural_oem_hessians`, :func:`segment_regressors`: PDM and
  Hessians of the trained network with Eq. 25's statistics (:mod:`aeroderiv_jax.derivs`).
"""

from ._cost import output_error_cost as output_error_cost
from ._cost import simulate_all as simulate_all
from ._derivs import neural_oem_hessians as neural_oem_hessians
from ._derivs import neural_oem_tables as neural_oem_tables
from ._derivs import segment_regressors as segment_regressors
from ._equations import NEURAL_OEM_EQUATIONS as NEURAL_OEM_EQUATIONS
from ._fit import NeuralOemFit as NeuralOemFit
from ._fit import fit_hfb320_output_error as fit_hfb320_output_error
from ._fit import fit_output_error as fit_output_error
from ._longitudinal import LONGITUDINAL_INPUTS as LONGITUDINAL_INPUTS
from ._longitudinal import LONGITUDINAL_KEYS as LONGITUDINAL_KEYS
from ._longitudinal import LONGITUDINAL_OUTPUTS as LONGITUDINAL_OUTPUTS
from ._longitudinal import hfb320_coefficients as hfb320_coefficients
from ._longitudinal import neural_hfb320_longitudinal as neural_hfb320_longitudinal
from ._model import NETWORK_INPUTS as NETWORK_INPUTS
from ._model import NETWORK_OUTPUTS as NETWORK_OUTPUTS
from ._model import neural_lateral_6dof as neural_lateral_6dof
from ._train import NEURAL_OEM_METHODS as NEURAL_OEM_METHODS
from ._train import NeuralOemConfig as NeuralOemConfig
from ._train import NeuralOemResult as NeuralOemResult
from ._train import train_output_error as train_output_error

__all__ = [
    "NETWORK_INPUTS", "NETWORK_OUTPUTS", "NEURAL_OEM_METHODS", "NeuralOemConfig", "NeuralOemFit",
    "NeuralOemResult", "fit_output_error", "neural_lateral_6dof", "neural_oem_hessians",
    "neural_oem_tables", "output_error_cost", "segment_regressors", "simulate_all",
    "train_output_error",
    "LONGITUDINAL_INPUTS", "LONGITUDINAL_KEYS", "LONGITUDINAL_OUTPUTS", "NEURAL_OEM_EQUATIONS",
    "fit_hfb320_output_error", "hfb320_coefficients", "neural_hfb320_longitudinal",
]
