"""Neural output error: the paper's network trained inside the equations of motion.

The partial differential method (PDM) reads the derivatives off a network fitted to aerodynamic
coefficients that a preprocessing chain computes from the sensors, differentiating smoothed
rates. Here the same network is the aerodynamic model of the lateral-directional equations of
motion (:func:`aeroderiv_jax.oem.lateral_6dof`'s, integrated by the project's one RK4) and is
trained by output error on the measured states: the derivatives are still a network's partial
derivatives, with no structure assumed, but no measured signal is differentiated to fit them.

* :func:`neural_lateral_6dof`: the hybrid model (an :class:`~aeroderiv_jax.oem.OemModel` whose
  theta is an :class:`~aeroderiv_jax.nn.Model` of beta, pstar, rstar, da, dr -> CY, Cl, Cn);
  :data:`NETWORK_INPUTS`, :data:`NETWORK_OUTPUTS`;
* :func:`output_error_cost`, :func:`simulate_all`: J = (1/2) log det R over all segments, R
  estimated from the residuals; the gradient by reverse mode through the integration;
* :func:`train_output_error`, :class:`NeuralOemConfig`, :class:`NeuralOemResult`,
  :data:`NEURAL_OEM_METHODS`: SCG (hand-written) or optimistix BFGS through the training
  package's one driver (chunks, progress, Ctrl-C, a status per seed; seeds vmapped), or
  ``"gauss-newton"``: the OEM's relaxation with exact forward-mode sensitivities and
  Levenberg-Marquardt damping, one seed after another (:mod:`._train`);
* :func:`fit_output_error`, :class:`NeuralOemFit`: the whole job on a flight - the network
  fitted the paper's way on the coefficients (one :func:`~aeroderiv_jax.fitting.fit_flight`
  call), then trained by output error, then its derivatives;
* :func:`neural_oem_tables`, :func:`neural_oem_hessians`, :func:`segment_regressors`: PDM and
  Hessians of the trained network with Eq. 25's statistics (:mod:`aeroderiv_jax.derivs`).

The longitudinal counterpart (CL, CD, Cm) is not built yet.
"""

from ._cost import output_error_cost as output_error_cost
from ._cost import simulate_all as simulate_all
from ._derivs import neural_oem_hessians as neural_oem_hessians
from ._derivs import neural_oem_tables as neural_oem_tables
from ._derivs import segment_regressors as segment_regressors
from ._fit import NeuralOemFit as NeuralOemFit
from ._fit import fit_output_error as fit_output_error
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
]
