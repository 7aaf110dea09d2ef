"""The equation-error method (EEM): ordinary least squares of the paper's Eqs. 1-3.

Each coefficient is regressed on a constant and the chosen channels, e.g. (Eqs. 1-3)

    CY = CY_0 + CY_beta beta + CY_p p* + CY_r r* + CY_da da + CY_dr dr    (and Cl, Cn alike),

all outputs in one least-squares solve (one QR factorisation of the regressor matrix X).
Reported per parameter: the estimate, its standard error from the residual variance
s^2 = |v|^2 / (N - n_p), i.e. the Cramer-Rao bound of this non-statistical method,
sqrt(s^2 [(X^T X)^-1]_jj), and RSTD = 100 sigma / |estimate| (Eq. 25, with the absolute value).
Per output: R^2 = 1 - |v|^2 / |z - mean(z)|^2 and the residual time history; for the regressors
their correlation matrix (collinearity shows as |r| near 1).

Real flight-data residuals are coloured (autocorrelated); the white-noise bound is then too
small. ``colored=...`` corrects it: Cov = (X^T X)^-1 [sum_i sum_j x_i W(i - j) R_vv(i - j)
x_j^T] (X^T X)^-1, with R_vv(k) = (1/N) sum_i v_i v_(i+k) the biased residual autocorrelation
within each manoeuvre segment (pairs never span two segments), by one of two named estimators
(:mod:`aeroderiv_jax._colored`, shared with the output-error method):

* ``colored="morelli"``: W = 1, every lag, no taper: the correction of Morelli & Klein
  (*Aircraft System Identification: Theory and Practice*, ch. 5; SIDPAC's ``r_colores``);
* ``colored="newey-west", max_lag=L``: lag k weighted by the Bartlett window 1 - k/(L+1), lags
  beyond L dropped (Newey & West), which keeps the matrix positive semi-definite.

``colored=True`` keeps its old meaning: "morelli", or "newey-west" when ``max_lag`` is given.
Both are biased low when a record holds few correlation times (the residuals' autocorrelation is
estimated from the same short record); the all-lag sum is worst for the constant term.
``origin={regressor: value}`` subtracts those values from the regressors first (SIDPAC removes
the smoothed trim values), which moves only the constant term and its bound.

Identifiability on the flight at hand. A least-squares fit always returns numbers; whether the
flight can determine them is another matter (an elevator-only flight says little about Cl_dr).
:func:`eem` flags, per parameter (``EemResult.flags``, ``eem_table(...)["EEM"][key]["flags"]``):

* ``"excitation"``: the regressor barely varies on this flight: its standard deviation is below
  ``EXCITATION_MIN`` (1/3) of its reference standard deviation, ``EXCITATION_REFERENCE``: that of
  the same channel on the paper's ATTAS records (fAttasElv1 + fAttasAil1 + fAttasRud1, 2128
  samples: an elevator 3-2-1-1, a bank-to-bank and a rudder doublet, flights designed to excite
  each axis). Channels without a reference (or ``excitation_reference=None``) are not checked;
  pass your own dict for another aircraft or manoeuvre design;
* ``"rstd"``: the bound is large against the estimate: RSTD > ``RSTD_MAX_PCT`` (50%), i.e. the
  estimate is less than two standard errors from zero (constants included);
* ``"correlation"``: the regressor is correlated with another one above ``CORRELATION_MAX`` (0.9
  in absolute value), so the fit cannot separate their effects.

The numerical core (:func:`eem_fit`) is a pure JAX function of arrays; :func:`eem` picks the
named channels of a :class:`FlightData` (or a mapping of arrays), checks them and calls it.
Precision follows JAX's configuration: enable float64 (the CLI does) for table-grade digits.
"""


from ._fit import LATERAL_OUTPUTS as LATERAL_OUTPUTS
from ._fit import LATERAL_REGRESSORS as LATERAL_REGRESSORS
from ._fit import LONGITUDINAL_MODELS as LONGITUDINAL_MODELS
from ._fit import EemResult as EemResult
from ._fit import colored_covariance as colored_covariance
from ._fit import eem as eem
from ._fit import eem_fit as eem_fit
from ._fit import eem_longitudinal as eem_longitudinal
from ._identifiability import CORRELATION_MAX as CORRELATION_MAX
from ._identifiability import EXCITATION_MIN as EXCITATION_MIN
from ._identifiability import EXCITATION_REFERENCE as EXCITATION_REFERENCE
from ._identifiability import FLAG_CODES as FLAG_CODES
from ._identifiability import RSTD_MAX_PCT as RSTD_MAX_PCT
from ._identifiability import flag_codes as flag_codes
from ._identifiability import identifiability as identifiability
from ._table import eem_table as eem_table

__all__ = [
    "EemResult", "eem", "eem_fit", "eem_table", "eem_longitudinal", "colored_covariance",
    "LATERAL_OUTPUTS", "LATERAL_REGRESSORS", "LONGITUDINAL_MODELS", "EXCITATION_REFERENCE",
    "EXCITATION_MIN", "RSTD_MAX_PCT", "CORRELATION_MAX", "FLAG_CODES", "identifiability", "flag_codes",
]
