"""The equation-error least squares: the fit, its Cramer-Rao bounds (white or coloured), and
:func:`eem` on the named channels of a flight (see the package docstring)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from types import MappingProxyType
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.scipy.linalg import solve_triangular

from .._colored import colored_middle_segments, resolve_colored
from .._errors import AeroderivError
from .._keys import derivative_key
from ..flight import FlightData
from ._identifiability import EXCITATION_REFERENCE, identifiability

__all__ = ["EemResult", "eem", "eem_fit", "eem_longitudinal", "colored_covariance",
           "LATERAL_OUTPUTS", "LATERAL_REGRESSORS", "LONGITUDINAL_MODELS"]

LATERAL_OUTPUTS = ("CY", "Cl", "Cn")
LATERAL_REGRESSORS = ("beta", "pstar", "rstar", "da", "dr")
# the longitudinal sanity check: CD, CL on (1, alpha); Cm on (1, alpha, q*, de)
LONGITUDINAL_MODELS = ((("CD", "CL"), ("alpha",)), (("Cm",), ("alpha", "qstar", "de")))


class EemResult(NamedTuple):
    """Result of :func:`eem`. Parameter axis: "0" (the constant) then the regressors.

    theta, std_error, rstd_pct: (outputs, params); std_error is the coloured-residual bound when
    the fit asked for it, else the white one (both are kept). covariance: (outputs, params,
    params). residuals, fitted: (samples, outputs). correlation: the regressors' correlation
    matrix (regressors x regressors, constant excluded).

    Identifiability (module docstring): regressor_std (regressors,) on this flight;
    reference_std (regressors,) its reference (NaN where none); excitation (regressors,) their
    ratio (NaN without a reference); flags: derivative
    key -> ((criterion, message), ...), one per criterion met ("excitation", "rstd",
    "correlation"; keys absent when none); correlated_pairs:
    ((a, b, r), ...) with |r| > CORRELATION_MAX.

    colored_method: "morelli", "newey-west" or None (white); max_lag: the Newey-West window;
    origin: regressor -> the value subtracted before the fit (the constant is the coefficient
    there).
    """

    outputs: tuple[str, ...]
    params: tuple[str, ...]
    theta: jnp.ndarray
    std_error: jnp.ndarray
    std_error_white: jnp.ndarray
    std_error_colored: jnp.ndarray | None
    rstd_pct: jnp.ndarray
    covariance: jnp.ndarray
    sigma2: jnp.ndarray
    r2: jnp.ndarray
    residuals: jnp.ndarray
    fitted: jnp.ndarray
    correlation: jnp.ndarray
    n_samples: int
    colored: bool
    regressor_std: np.ndarray | None = None
    reference_std: np.ndarray | None = None
    excitation: np.ndarray | None = None
    flags: Mapping | None = None
    correlated_pairs: tuple = ()
    colored_method: str | None = None
    max_lag: int | None = None
    origin: Mapping | None = None

    @property
    def regressors(self) -> tuple[str, ...]:
        return self.params[1:] if self.params and self.params[0] == "0" else self.params

    def estimate(self, coef: str, param: str) -> float:
        """The estimate of ``coef`` on ``param`` ("0", "beta", "pstar" or "p" ...)."""
        i, j = self._index(coef, param)
        return float(self.theta[i, j])

    def _index(self, coef: str, param: str) -> tuple[int, int]:
        if coef not in self.outputs:
            raise AeroderivError(f"EEM result has no output {coef!r} (has {', '.join(self.outputs)})")
        keys = [derivative_key(coef, p) for p in self.params]
        k = derivative_key(coef, param)
        if k not in keys:
            raise AeroderivError(f"EEM result has no parameter {param!r} for {coef}")
        return self.outputs.index(coef), keys.index(k)


def colored_covariance(X, residuals, xtx_inv, segments=None, max_lag=None, method=None):
    """Parameter covariance for coloured residuals, per output (package docstring):
    (X^T X)^-1 [sum_i sum_j x_i W(i - j) r(i - j) x_j^T] (X^T X)^-1 within each segment, r the
    biased autocorrelation of that output's residuals (:mod:`aeroderiv_jax._colored`).

    X: (N, n_p); residuals: (N, m); xtx_inv: (n_p, n_p). ``method``: "morelli" (every lag, no
    window) or "newey-west" (Bartlett window up to ``max_lag``); None: "morelli" without
    ``max_lag``, "newey-west" with it. Returns (m, n_p, n_p).
    """
    method, max_lag = resolve_colored(True if method is None else method, max_lag)
    X = jnp.asarray(X)
    v = jnp.asarray(residuals)
    segs = tuple(int(s) for s in (segments or ()))
    middle = jax.vmap(
        lambda vo: colored_middle_segments(vo, X, segs, method=method, max_lag=max_lag),
        in_axes=1,
    )(v)
    cov = xtx_inv[None] @ middle @ xtx_inv[None]
    return 0.5 * (cov + jnp.swapaxes(cov, 1, 2))


def eem_fit(X, Z, *, intercept: bool = True, colored: bool | str = False, segments=None, max_lag=None):
    """Least squares of every column of Z on X (one QR solve); pure function of arrays.

    X: (N, n_r) regressors; Z: (N, m) outputs. With ``intercept`` a column of ones is put
    first. ``colored``: False, "morelli", "newey-west" (with ``max_lag``) or True (see
    :func:`aeroderiv_jax._colored.resolve_colored`). Returns a dict: theta (m, n_p), cov_white
    (m, n_p, n_p), cov_colored (or None), sigma2 (m,), r2 (m,), residuals (N, m), fitted (N, m),
    correlation (n_r, n_r).
    """
    method, max_lag = resolve_colored(colored, max_lag)
    X = jnp.asarray(X)
    Z = jnp.asarray(Z)
    N = X.shape[0]
    A = jnp.concatenate([jnp.ones((N, 1), X.dtype), X], axis=1) if intercept else X
    n_p = A.shape[1]
    Q, R = jnp.linalg.qr(A)
    theta = solve_triangular(R, Q.T @ Z, lower=False).T  # (m, n_p)
    fitted = A @ theta.T
    res = Z - fitted
    sse = jnp.sum(res**2, axis=0)
    sigma2 = sse / (N - n_p)
    Rinv = solve_triangular(R, jnp.eye(n_p, dtype=R.dtype), lower=False)
    xtx_inv = Rinv @ Rinv.T
    cov_white = sigma2[:, None, None] * xtx_inv[None]
    sst = jnp.sum((Z - jnp.mean(Z, axis=0)) ** 2, axis=0)
    r2 = 1.0 - sse / sst
    Xc = X - jnp.mean(X, axis=0)
    cxx = Xc.T @ Xc
    d = jnp.sqrt(jnp.diag(cxx))
    corr = cxx / (d[:, None] * d[None, :])
    out = {
        "theta": theta,
        "cov_white": cov_white,
        "cov_colored": None if method is None else colored_covariance(A, res, xtx_inv, segments, max_lag, method),
        "sigma2": sigma2,
        "r2": r2,
        "residuals": res,
        "fitted": fitted,
        "correlation": corr,
    }
    return out


_eem_fit_jit = jax.jit(eem_fit, static_argnames=("intercept", "colored", "segments", "max_lag"))


def _columns(source, names: Sequence[str], what: str, n: int | None, label: str) -> np.ndarray:
    cols = []
    for c in names:
        if isinstance(source, FlightData):
            x = source[c]
        else:
            if c not in source:
                raise AeroderivError(f"{label}: no {what} channel {c!r} (has: {', '.join(source)})")
            x = np.asarray(source[c], dtype=float)
        x = np.asarray(x, dtype=float)
        if x.ndim != 1:
            raise AeroderivError(f"{label}: channel {c!r} must be 1-D, got shape {x.shape}")
        if n is not None and x.shape[0] != n:
            raise AeroderivError(f"{label}: channel {c!r} has {x.shape[0]} samples, expected {n}")
        n = x.shape[0]
        if not np.all(np.isfinite(x)):
            i = int(np.flatnonzero(~np.isfinite(x))[0])
            raise AeroderivError(f"{label}: channel {c!r} is not finite at sample {i}")
        cols.append(x)
    return np.stack(cols, axis=1)


def eem(
    flight_or_arrays,
    outputs: Sequence[str] = LATERAL_OUTPUTS,
    regressors: Sequence[str] = LATERAL_REGRESSORS,
    *,
    colored: bool | str = False,
    max_lag: int | None = None,
    segments: Sequence[int] | None = None,
    intercept: bool = True,
    excitation_reference: Mapping[str, float] | None = EXCITATION_REFERENCE,
    origin: Mapping[str, float] | None = None,
) -> EemResult:
    """Equation-error estimates of ``outputs`` on (1, ``regressors``) (Eqs. 1-3; module docstring).

    ``flight_or_arrays``: a :class:`FlightData` (its segments are used for the coloured
    correction), or a mapping channel -> 1-D array, or a pair (X, Z) of arrays whose columns are
    ``regressors`` and ``outputs``. A regressor without variance, NaN, mismatched lengths or
    too few samples raise :class:`AeroderivError` naming the channel.

    ``excitation_reference``: channel -> reference standard deviation for the excitation flag
    (default :data:`EXCITATION_REFERENCE`, the paper's ATTAS records; None: no excitation check).

    ``colored``: False (white bounds), "morelli" (every lag of the biased residual
    autocorrelation, no window; Morelli & Klein, SIDPAC's ``r_colores``), "newey-west" (Bartlett
    window up to ``max_lag`` samples), or True ("morelli", or "newey-west" when ``max_lag`` is
    given: the meaning it always had). See :mod:`aeroderiv_jax._colored`.

    ``origin``: regressor -> value subtracted from it before the fit (e.g. its trim value), so
    that the constant term is the coefficient at that point; the slopes and their bounds do not
    change. Names must be among ``regressors``.
    """
    method, max_lag = resolve_colored(colored, max_lag)
    outputs, regressors = tuple(outputs), tuple(regressors)
    if not outputs:
        raise AeroderivError("eem: no outputs given")
    if isinstance(flight_or_arrays, FlightData):
        label = flight_or_arrays.name
        src = flight_or_arrays
        segs = flight_or_arrays.segments if segments is None else segments
        n = flight_or_arrays.n_samples
    elif isinstance(flight_or_arrays, Mapping):
        label, src, segs, n = "eem", flight_or_arrays, segments, None
    elif isinstance(flight_or_arrays, (tuple, list)) and len(flight_or_arrays) == 2:
        Xa = np.asarray(flight_or_arrays[0], float)
        Za = np.asarray(flight_or_arrays[1], float)
        Xa = Xa[:, None] if Xa.ndim == 1 else Xa
        Za = Za[:, None] if Za.ndim == 1 else Za
        if Xa.shape[1] != len(regressors) or Za.shape[1] != len(outputs):
            raise AeroderivError(
                f"eem: X has {Xa.shape[1]} columns for {len(regressors)} regressors, "
                f"Z has {Za.shape[1]} for {len(outputs)} outputs"
            )
        if Xa.shape[0] != Za.shape[0]:
            raise AeroderivError(f"eem: X has {Xa.shape[0]} samples, Z has {Za.shape[0]}")
        src = {**dict(zip(regressors, Xa.T)), **dict(zip(outputs, Za.T))}
        label, segs, n = "eem", segments, Xa.shape[0]
    else:
        raise AeroderivError("eem: give a FlightData, a mapping of channels or a pair (X, Z)")
    if len(set(regressors)) != len(regressors) or len(set(outputs)) != len(outputs):
        raise AeroderivError("eem: duplicate channel names among regressors or outputs")
    X = _columns(src, regressors, "regressor", n, label) if regressors else None
    n = X.shape[0] if X is not None else n
    Z = _columns(src, outputs, "output", n, label)
    N = Z.shape[0]
    if X is None:
        X = np.zeros((N, 0))
    n_p = X.shape[1] + int(intercept)
    if N <= n_p:
        raise AeroderivError(f"{label}: {N} samples cannot determine {n_p} parameters")
    for j, c in enumerate(regressors):
        spread = np.ptp(X[:, j])
        if not spread > 1e3 * np.finfo(float).eps * max(1.0, float(np.max(np.abs(X[:, j])))):
            raise AeroderivError(f"{label}: regressor {c!r} has no variance; it cannot be estimated")
    for j, c in enumerate(outputs):
        if not np.ptp(Z[:, j]) > 0:
            raise AeroderivError(f"{label}: output {c!r} has no variance; R^2 is undefined")
    if X.shape[1] > 1:
        cr = np.corrcoef(X, rowvar=False)
        off = np.abs(cr - np.eye(X.shape[1]))
        i, j = np.unravel_index(np.argmax(off), off.shape)
        if off[i, j] > 1 - 1e-10:
            raise AeroderivError(
                f"{label}: regressors {regressors[i]!r} and {regressors[j]!r} are collinear "
                f"(correlation {cr[i, j]:.12f}); drop one"
            )
    origin = dict(origin or {})
    unknown = [c for c in origin if c not in regressors]
    if unknown:
        raise AeroderivError(f"eem: origin for {', '.join(map(repr, unknown))}, not among the regressors")
    for j, c in enumerate(regressors):
        if c in origin:
            x0 = float(origin[c])
            if not np.isfinite(x0):
                raise AeroderivError(f"eem: origin of {c!r} is not finite")
            X[:, j] = X[:, j] - x0
    segs = tuple(sorted({0, *(int(s) for s in (segs or (0,)))}))
    if segs[-1] >= N:
        raise AeroderivError(f"{label}: segment start {segs[-1]} beyond the {N} samples")
    colored = method is not None
    fit = _eem_fit_jit(X, Z, intercept=intercept, colored=method or False, segments=segs, max_lag=max_lag)
    se_w = jnp.sqrt(jnp.diagonal(fit["cov_white"], axis1=1, axis2=2))
    se_c = jnp.sqrt(jnp.diagonal(fit["cov_colored"], axis1=1, axis2=2)) if colored else None
    se = se_c if colored else se_w
    cov = fit["cov_colored"] if colored else fit["cov_white"]
    params = (("0",) if intercept else ()) + regressors
    rstd = 100.0 * se / jnp.abs(fit["theta"])
    std, ref_std, ratio, flags, pairs = identifiability(
        X, regressors, outputs, params, np.asarray(rstd), excitation_reference, label
    )
    return EemResult(
        outputs=outputs,
        params=params,
        theta=fit["theta"],
        std_error=se,
        std_error_white=se_w,
        std_error_colored=se_c,
        rstd_pct=rstd,
        covariance=cov,
        sigma2=fit["sigma2"],
        r2=fit["r2"],
        residuals=fit["residuals"],
        fitted=fit["fitted"],
        correlation=fit["correlation"],
        n_samples=int(N),
        colored=bool(colored),
        regressor_std=std,
        reference_std=ref_std,
        excitation=ratio,
        flags=MappingProxyType(flags),
        correlated_pairs=pairs,
        colored_method=method,
        max_lag=max_lag,
        origin=MappingProxyType({c: float(origin[c]) for c in regressors if c in origin}),
    )



def eem_longitudinal(flight: FlightData, *, colored: bool | str = False) -> list[EemResult]:
    """The longitudinal sanity check: CD, CL on (1, alpha) and Cm on (1, alpha, q*, de)."""
    return [eem(flight, outs, regs, colored=colored) for outs, regs in LONGITUDINAL_MODELS]


