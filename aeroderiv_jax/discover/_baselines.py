"""The tools the discovery workflow is compared with (benchmark baselines).

* :func:`polynomial_library`: every monomial of the candidate channels up to a degree (the
  library an analyst hands to stepwise or sparse regression);
* :func:`stepwise_regression`: forward stepwise regression with the ordinary partial F test
  (SIDPAC's habit, F_in = 20): starting from forced terms, add the library term with the largest
  F = (SSE_p - SSE_(p+1)) / (SSE_(p+1) / (N - p - 1)) while F >= F_in. The F test assumes white
  residuals;
* :func:`stlsq`: sequentially thresholded least squares (SINDy's STLSQ; an own implementation,
  used when PySINDy is not installed): least squares on the column-normalised library, zero every
  coefficient below ``threshold``, refit on the rest, repeat until the support stops changing.
  Forced terms are never thresholded.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence

import numpy as np

from .._errors import AeroderivError
from ._terms import Term, term

__all__ = ["polynomial_library", "stepwise_regression", "stlsq"]


def polynomial_library(channels: Sequence[str], degree: int = 3, *, min_degree: int = 1) -> list[Term]:
    """Monomials prod x_i^n_i of ``channels`` with min_degree <= sum n_i <= degree."""
    if degree < 1 or min_degree < 1 or min_degree > degree:
        raise AeroderivError(f"polynomial library: need 1 <= min_degree <= degree, got "
                             f"{min_degree}, {degree}")
    out = []
    for d in range(min_degree, degree + 1):
        for combo in itertools.combinations_with_replacement(tuple(channels), d):
            f: dict = {}
            for ch in combo:
                f[ch] = f.get(ch, 0) + 1
            out.append(term(f))
    return out


def _orthonormal(A):
    Q, _ = np.linalg.qr(A)
    return Q


def stepwise_regression(forced: np.ndarray, library: np.ndarray, y: np.ndarray, *,
                        f_in: float = 20.0, max_steps: int = 40) -> dict:
    """Forward stepwise regression (module docstring). ``forced``: N x p0 columns always in the
    model (the baseline, with its constant); ``library``: N x K candidate columns.

    Returns {"selected": indices into the library in the order added, "F": their F values}.
    """
    A = np.asarray(forced, float)
    L = np.asarray(library, float)
    y = np.asarray(y, float)
    N = y.shape[0]
    norms = np.linalg.norm(L, axis=0)
    usable = norms > 0
    selected, fvals = [], []
    Q = _orthonormal(A)
    yr = y - Q @ (Q.T @ y)
    Lr = L - Q @ (Q.T @ L)
    for _ in range(max_steps):
        p = Q.shape[1]
        sse = float(yr @ yr)
        den = np.einsum("nk,nk->k", Lr, Lr)
        ok = usable & (den > 1e-10 * norms**2)
        ok[selected] = False
        if not ok.any():
            break
        red = np.where(ok, (Lr.T @ yr) ** 2 / np.where(ok, den, 1.0), -np.inf)
        k = int(np.argmax(red))
        sse_new = sse - red[k]
        F = red[k] / (sse_new / (N - p - 1))
        if not F >= f_in:
            break
        selected.append(k)
        fvals.append(float(F))
        q = Lr[:, k] / np.sqrt(den[k])
        q = q - Q @ (Q.T @ q)  # re-orthogonalise once
        q /= np.linalg.norm(q)
        Q = np.column_stack([Q, q])
        yr = yr - q * (q @ yr)
        Lr = Lr - np.outer(q, q @ Lr)
    return {"selected": selected, "F": fvals}


def stlsq(forced: np.ndarray, library: np.ndarray, y: np.ndarray, *, threshold: float,
          max_iter: int = 20) -> dict:
    """Sequentially thresholded least squares (module docstring) on [forced, library], columns
    normalised to unit RMS (the threshold is then in units of y per RMS of the column).

    Returns {"selected": library indices kept, "coef": coefficients of the library columns in
    physical units (zero where dropped), "coef_forced": those of the forced columns}.
    """
    A = np.asarray(forced, float)
    L = np.asarray(library, float)
    y = np.asarray(y, float)
    M = np.column_stack([A, L])
    s = np.sqrt(np.mean(M**2, axis=0))
    s[s == 0] = 1.0
    Ms = M / s
    p0 = A.shape[1]
    keep = np.ones(M.shape[1], bool)
    xi = np.zeros(M.shape[1])
    for _ in range(max_iter):
        xi = np.zeros(M.shape[1])
        xi[keep] = np.linalg.lstsq(Ms[:, keep], y, rcond=None)[0]
        new = keep & (np.abs(xi) >= threshold)
        new[:p0] = True
        if np.array_equal(new, keep):
            break
        keep = new
    xi[~keep] = 0.0
    coef = xi / s
    return {"selected": [int(i) for i in np.flatnonzero(keep[p0:])], "coef": coef[p0:],
            "coef_forced": coef[:p0]}
