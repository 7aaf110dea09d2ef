"""Parameter covariance for coloured (autocorrelated) residuals: one estimator for the EEM and OEM.

Least squares (equation error) and output error both end in a covariance of the sandwich form

    Cov = A^-1 M A^-1,      M = sum_i sum_j T_i^T W(i - j) R_vv(i - j) T_j,

where v_k (ny,) are the residuals of one manoeuvre segment (N samples), T_k (ny, n_p) the
per-sample sensitivities (the regressors x_k^T for the EEM, so M = sum_i sum_j x_i r_ij x_j^T;
R^-1 S_k for the OEM with S_k = dy_k/dtheta and R the noise covariance), A the information
matrix (X^T X, resp. sum_k S_k^T R^-1 S_k), and

    R_vv(m) = (1/N) sum_k v_k v_(k+m)^T    (m >= 0),     R_vv(-m) = R_vv(m)^T,

the biased estimate of the residual autocorrelation. Two estimators, by the lag window W:

* ``"morelli"``: W = 1, every lag 0..N-1, no taper (Morelli & Klein, *Aircraft System
  Identification: Theory and Practice*, ch. 5 for the EEM, ch. 6 for the OEM; SIDPAC's
  ``r_colores`` / ``m_colores``). The matrix M is not guaranteed positive semi-definite, and
  the all-lag sum is noisy (each lag beyond a few correlation times adds estimation noise).
* ``"newey-west"``: W(k) = 1 - |k| / (L + 1) for |k| <= L, 0 beyond (Bartlett window, Newey &
  West 1987), with L = ``max_lag`` samples given by the user; M is positive semi-definite.

Both are biased low when a record holds few correlation times. Segments: the double sum runs
within each segment (pairs never span two) and the segment matrices are added.

Evaluation: the weighted autocorrelation is a Toeplitz matrix, applied to T by FFT convolution
(zero padding to L >= 2N - 1), so the cost is O(N log N) in time and O(N) in memory, never the
N x N matrix. Pure JAX (jit-able; NumPy arrays are accepted).
"""

from __future__ import annotations

import jax.numpy as jnp

from ._errors import AeroderivError

__all__ = ["COLORED_METHODS", "resolve_colored", "lag_window", "colored_middle",
           "colored_middle_segments"]

COLORED_METHODS = ("morelli", "newey-west")


def resolve_colored(colored, max_lag=None) -> tuple[str | None, int | None]:
    """The estimator asked for -> (method or None for white bounds, max_lag).

    ``colored``: False/None (white bounds), ``"morelli"``, ``"newey-west"`` or True (kept for
    backward compatibility: ``"morelli"`` without ``max_lag``, ``"newey-west"`` with it, as
    ``colored=True, max_lag=L`` always meant). ``"newey-west"`` needs ``max_lag`` (no default:
    the right window depends on the residuals' correlation time in samples); ``"morelli"``
    takes every lag and refuses a ``max_lag``.
    """
    if max_lag is not None and (isinstance(max_lag, bool) or int(max_lag) != max_lag or max_lag < 0):
        raise AeroderivError(f"max_lag must be a non-negative integer, got {max_lag!r}")
    max_lag = None if max_lag is None else int(max_lag)
    if colored is None or colored is False:
        if max_lag is not None:
            raise AeroderivError("max_lag is for coloured-residual bounds; ask for colored too")
        return None, None
    if colored is True:
        return ("morelli", None) if max_lag is None else ("newey-west", max_lag)
    if colored not in COLORED_METHODS:
        raise AeroderivError(
            f"colored: unknown estimator {colored!r} (one of {', '.join(COLORED_METHODS)})"
        )
    if colored == "morelli" and max_lag is not None:
        raise AeroderivError(
            "colored 'morelli' sums every lag without a window; max_lag is for 'newey-west'"
        )
    if colored == "newey-west" and max_lag is None:
        raise AeroderivError(
            "colored 'newey-west' needs max_lag, the Bartlett window's last lag in samples "
            "(no default: it depends on the residuals' correlation time)"
        )
    return colored, max_lag


def lag_window(n: int, method: str = "morelli", max_lag: int | None = None, dtype=float, *, xp=jnp):
    """W(k) for lags k = 0..n-1: ones ("morelli"), Bartlett 1 - k/(L+1) cut at L ("newey-west")."""
    k = xp.arange(n, dtype=dtype)
    if method == "morelli":
        return xp.ones(n, dtype)
    if method == "newey-west":
        if max_lag is None:
            raise AeroderivError("colored 'newey-west' needs max_lag")
        return xp.clip(1.0 - k / (max_lag + 1.0), 0.0, None)
    raise AeroderivError(f"colored: unknown estimator {method!r} (one of {', '.join(COLORED_METHODS)})")


def colored_middle(v, S, Rinv=None, *, method: str = "morelli", max_lag: int | None = None, xp=jnp):
    """M = sum_i sum_j T_i^T W(i - j) R_vv(i - j) T_j for one segment (module docstring).

    v: (N, ny) residuals (or (N,) for one output); S: (N, ny, n_p) sensitivities (or (N, n_p)
    regressors for one output); Rinv: optional (ny, ny) weighting, T_k = Rinv S_k (the OEM's
    R^-1; None: T = S, the EEM). Returns the symmetric (n_p, n_p) matrix. ``xp``: the array
    module, ``jax.numpy`` (default; jit-able, precision as JAX is configured) or ``numpy``
    (float64 whatever JAX's configuration).
    """
    v = xp.asarray(v)
    S = xp.asarray(S)
    if v.ndim == 1:
        v = v[:, None]
    if S.ndim == 2:
        S = S[:, None, :]
    T = S if Rinv is None else xp.einsum("ab,kbp->kap", xp.asarray(Rinv), S)
    N, ny = v.shape
    L = 1 << int(2 * N - 1).bit_length()  # >= 2N - 1: the circular convolution is linear
    Vf = xp.fft.rfft(v, n=L, axis=0)  # (F, ny)
    # R_ab(m) = (1/N) sum_k v_a,k v_b,k+m for m = 0..N-1
    R = xp.fft.irfft(xp.conj(Vf)[:, :, None] * Vf[:, None, :], n=L, axis=0)[:N] / N  # (N, ny, ny)
    R = R * lag_window(N, method, max_lag, R.dtype, xp=xp)[:, None, None]
    # kernel K(d) = W R_vv(d) for d = -(N-1)..N-1, laid out circularly: K[0..N-1] = R(0..N-1),
    # zeros, then K[L - m] = R(-m) = R(m)^T for m = N-1..1
    ker = xp.concatenate([R, xp.zeros((L - 2 * N + 1, ny, ny), R.dtype),
                          xp.swapaxes(R[1:], 1, 2)[::-1]], axis=0)
    Kf = xp.fft.rfft(ker, axis=0)  # (F, ny, ny)
    Tf = xp.fft.rfft(T, n=L, axis=0)  # (F, ny, n_p)
    KT = xp.fft.irfft(xp.einsum("fab,fbp->fap", Kf, Tf), n=L, axis=0)[:N]  # (N, ny, n_p)
    M = xp.einsum("kap,kaq->pq", T, KT)
    return 0.5 * (M + M.T)


def colored_middle_segments(v, S, segments, Rinv=None, *, method: str = "morelli",
                            max_lag: int | None = None, xp=jnp):
    """:func:`colored_middle` summed over segments: ``segments`` holds the start indices (0 is
    added); pairs never span two segments. Shapes and ``xp`` as :func:`colored_middle`."""
    v = xp.asarray(v)
    S = xp.asarray(S)
    n = v.shape[0]
    starts = sorted({0, *(int(s) for s in (segments or ()))})
    bounds = list(zip(starts, starts[1:] + [n]))
    return sum(colored_middle(v[a:b], S[a:b], Rinv, method=method, max_lag=max_lag, xp=xp)
               for a, b in bounds)
