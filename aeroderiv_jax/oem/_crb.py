"""Accuracy of output-error estimates: Cramer-Rao bounds, correlations, coloured residuals.

With the residuals v_k = z_k - y_k, the noise covariance R and the output sensitivities
S_k = dy_k/dtheta (ny x n_p), the information matrix is

    F = sum_k S_k^T R^-1 S_k                                   (white residuals)

and the Cramer-Rao bound of parameter j is sqrt([F^-1]_jj); RSTD = 100 CRB / |estimate| (%).
The correlation matrix is C_ij = [F^-1]_ij / sqrt([F^-1]_ii [F^-1]_jj).

Coloured residuals (Morelli & Klein, *Aircraft System Identification*, ch. 6): with the biased
residual autocorrelation R_vv(m) = (1/N) sum_k v_k v_{k+m}^T of each segment, every lag and no
taper,

    Cov = F^-1 [ sum_i sum_j S_i^T R^-1 R_vv(i - j) R^-1 S_j ] F^-1,

summed within each segment (pairs never span two). The middle matrix is computed by the
estimator the EEM shares (:func:`aeroderiv_jax._colored.colored_middle_segments`, "morelli" as
above or "newey-west" with a Bartlett window); :func:`colored_middle_direct` writes the double
sum out, for tests.
"""

from __future__ import annotations

import numpy as np

__all__ = ["information", "bounds", "correlation", "high_correlations"]


def information(S: np.ndarray, Rinv: np.ndarray) -> np.ndarray:
    """F = sum_k S_k^T R^-1 S_k for S (N, ny, n_p)."""
    return np.einsum("kip,ij,kjq->pq", S, Rinv, S)


def _inverse(F: np.ndarray) -> np.ndarray:
    d = np.sqrt(np.abs(np.diag(F)))
    d = np.where(d > 0, d, 1.0)
    return np.linalg.pinv(F / np.outer(d, d), hermitian=True) / np.outer(d, d)


def bounds(cov: np.ndarray) -> np.ndarray:
    return np.sqrt(np.maximum(np.diag(cov), 0.0))


def correlation(cov: np.ndarray) -> np.ndarray:
    s = bounds(cov)
    s = np.where(s > 0, s, 1.0)
    return cov / np.outer(s, s)


def high_correlations(C: np.ndarray, names, threshold: float = 0.9) -> tuple:
    """((name_i, name_j, r_ij), ...) for |r_ij| > threshold, i > j, largest first."""
    out = [(names[i], names[j], float(C[i, j]))
           for i in range(len(names)) for j in range(i) if abs(C[i, j]) > threshold]
    return tuple(sorted(out, key=lambda t: -abs(t[2])))


def colored_middle_direct(v: np.ndarray, S: np.ndarray, Rinv: np.ndarray) -> np.ndarray:
    """The same double sum written out (O(N^2); for tests on short records)."""
    N = v.shape[0]
    T = np.einsum("ij,kjp->kip", Rinv, S)
    M = np.zeros((S.shape[2], S.shape[2]))
    for i in range(N):
        for j in range(N):
            lag = i - j  # R_vv(lag) = (1/N) sum_k v_k v_{k+lag}^T
            if lag >= 0:
                Rm = v[: N - lag].T @ v[lag:] / N
            else:
                Rm = (v[: N + lag].T @ v[-lag:] / N).T
            M += T[i].T @ Rm @ T[j]
    return M
