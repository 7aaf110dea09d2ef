"""Statistics that stay honest when flight-data residuals are coloured.

Least squares of a coefficient on a set of terms (the equation-error method) gives unbiased
estimates when the regressors are measured well, but with autocorrelated residuals (turbulence,
unmodelled dynamics, low-passed sensor noise) its white-noise standard errors are too small by
the square root of the residuals' correlation time in samples, and a partial F or t test then
passes spurious terms by the dozen. Three tools here:

* **Prewhitened least squares** (feasible GLS, iterated Cochrane-Orcutt): an AR(p) model of the
  residuals, v_k = sum_i a_i v_(k-i) + e_k, is fitted within each manoeuvre segment by
  Yule-Walker (order p by BIC, p <= ``max_order``); the coefficient and every regressor are
  filtered by 1 - sum_i a_i z^-i (restarting at each segment, its first p samples dropped) and
  least squares is repeated on the filtered data. Two passes (the AR model re-estimated on the
  GLS residuals). For an AR(p) noise this is the GLS estimate and its white-noise covariance on
  the filtered data is correct.
* **A HAC covariance on the prewhitened residuals** (Andrews & Monahan 1992): whatever colour
  the AR model missed is covered by a Newey-West (Bartlett) covariance of the filtered problem,
  lag from Andrews' AR(1) plug-in rule, computed within segments (:func:`hac_covariance`, the
  estimator of :func:`aeroderiv_jax.eem.colored_covariance`). The t statistic of a term is its estimate over
  this standard error.
* **hv-block cross-validation**: contiguous blocks of ``block`` samples within each segment are
  predicted by a fit that has not seen the block nor ``gap`` samples on either side, so that the
  residuals' correlation does not leak from the fit into the check.

And the window statistic that says where a residual is larger than the noise explains
(:func:`excess_windows`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import scipy.linalg
import scipy.stats

from .._errors import AeroderivError

__all__ = [
    "segment_bounds",
    "ols",
    "MAX_CONDITION",
    "gram_condition",
    "autocovariance",
    "ar_fit",
    "ar_filter",
    "andrews_lag",
    "hac_covariance",
    "prewhitened_fit",
    "ar_regression_bic",
    "term_test",
    "hv_block_cv",
    "windowed_mean",
    "excess_windows",
    "diff_noise_std",
]


def segment_bounds(n: int, segments: Sequence[int] | None) -> list[tuple[int, int]]:
    """``[(start, stop), ...]`` of the segments of an n-sample record."""
    starts = sorted({0, *(int(s) for s in (segments or (0,)) if 0 <= int(s) < n)})
    return list(zip(starts, starts[1:] + [n]))


def ols(A: np.ndarray, y: np.ndarray):
    """Least squares ``y ~ A theta``. Returns (theta, residuals, (A^T A)^-1).

    Solved through the normal equations of the column-scaled design (each column divided by
    its norm, so the Gram matrix has a unit diagonal and condition number cond(A_scaled)^2),
    by a Cholesky factorisation of the small p x p matrix: for the tall, narrow designs here
    this costs a matrix product instead of a tall QR (which a multi-threaded BLAS on a busy
    machine makes a hundred times slower).
    """
    A = np.asarray(A, float)
    y = np.asarray(y, float)
    d = np.linalg.norm(A, axis=0)
    if not np.all(d > 0):
        raise AeroderivError("least squares: a regressor column is identically zero")
    As = A / d
    G = As.T @ As
    try:
        c = scipy.linalg.cho_factor(G)
        Ginv = scipy.linalg.cho_solve(c, np.eye(G.shape[0]))
    except np.linalg.LinAlgError:
        raise AeroderivError("least squares: the regressors are collinear") from None
    theta = (Ginv @ (As.T @ y)) / d
    xtx_inv = Ginv / np.outer(d, d)
    return theta, y - A @ theta, xtx_inv


#: designs whose column-scaled condition number exceeds this are treated as collinear
#: (cond^2 * eps = 1e-6: six digits of the Gram matrix left)
MAX_CONDITION = 1e5


def gram_condition(A: np.ndarray) -> float:
    """Condition number of the column-scaled design, sqrt(cond) of its Gram matrix."""
    A = np.asarray(A, float)
    d = np.linalg.norm(A, axis=0)
    if not np.all(d > 0):
        return np.inf
    w = np.linalg.eigvalsh((A / d).T @ (A / d))
    return float(np.sqrt(w[-1] / w[0])) if w[0] > 0 else np.inf


def autocovariance(v: np.ndarray, segments, max_lag: int) -> np.ndarray:
    """Biased autocovariance gamma(0..max_lag) of ``v`` pooled over segments (pairs never span
    two segments): gamma(k) = sum_segments sum_i v_i v_(i+k) / N. ``v`` is not demeaned (a
    residual of a fit with a constant has zero mean)."""
    v = np.asarray(v, float)
    n = v.shape[0]
    g = np.zeros(max_lag + 1)
    for a, b in segment_bounds(n, segments):
        s = v[a:b]
        m = s.shape[0]
        L = 1 << int(2 * m - 1).bit_length()
        f = np.fft.rfft(s, L)
        r = np.fft.irfft(f * np.conj(f), L)[: min(m, max_lag + 1)]
        g[: r.shape[0]] += r
    return g / n


def ar_fit(v: np.ndarray, segments=None, max_order: int = 8) -> np.ndarray:
    """Yule-Walker AR coefficients a_1..a_p of ``v`` (segments pooled), p chosen by BIC.

    BIC(p) = N ln(sigma_p^2) + p ln N with sigma_p^2 the Levinson innovation variance. Returns a
    (p,) array (empty for white residuals).
    """
    v = np.asarray(v, float)
    n = v.shape[0]
    if max_order < 0:
        raise AeroderivError(f"AR order must be >= 0, got {max_order}")
    g = autocovariance(v, segments, max_order)
    if not g[0] > 0:
        return np.zeros(0)
    best, best_bic = np.zeros(0), n * math.log(g[0])
    for p in range(1, max_order + 1):
        a = scipy.linalg.solve_toeplitz(g[:p], g[1 : p + 1])
        s2 = g[0] - a @ g[1 : p + 1]
        if not s2 > 0:
            break
        bic = n * math.log(s2) + p * math.log(n)
        if bic < best_bic:
            best, best_bic = a, bic
    return best


def ar_filter(X: np.ndarray, a: np.ndarray, segments=None) -> tuple[np.ndarray, np.ndarray]:
    """Rows of (1 - sum_i a_i z^-i) X within each segment, the first p rows of every segment
    dropped. Returns (filtered rows, indices of the rows kept)."""
    X = np.asarray(X, float)
    p = len(a)
    n = X.shape[0]
    out, keep = [], []
    for s0, s1 in segment_bounds(n, segments):
        if s1 - s0 <= p:
            continue
        Y = X[s0 + p : s1].copy()
        for i, ai in enumerate(a, start=1):
            Y -= ai * X[s0 + p - i : s1 - i]
        out.append(Y)
        keep.append(np.arange(s0 + p, s1))
    if not out:
        raise AeroderivError("prewhitening: every segment is shorter than the AR order")
    return np.concatenate(out), np.concatenate(keep)


def andrews_lag(e: np.ndarray, segments=None) -> int:
    """Newey-West lag from Andrews' (1991) AR(1) plug-in rule for the Bartlett kernel:
    L = 1.1447 (alpha N)^(1/3), alpha = 4 rho^2 / ((1 - rho)^2 (1 + rho)^2), rho the lag-one
    autocorrelation of ``e`` (clipped to [0, 0.97])."""
    g = autocovariance(e, segments, 1)
    n = len(e)
    rho = float(np.clip(g[1] / g[0], 0.0, 0.97)) if g[0] > 0 else 0.0
    alpha = 4 * rho**2 / ((1 - rho) ** 2 * (1 + rho) ** 2)
    return int(min(math.ceil(1.1447 * (alpha * n) ** (1 / 3)), n // 4))


def hac_covariance(X: np.ndarray, e: np.ndarray, xtx_inv: np.ndarray, segments=None,
                   lag: int = 0) -> np.ndarray:
    """Coloured-residual covariance (A^T A)^-1 S (A^T A)^-1 with
    S = sum over segments of sum_(|k| <= lag) w_k R_s(k) sum_i x_i x_(i+k)^T,
    R_s(k) = (1/N_s) sum_i e_i e_(i+k) the residual autocovariance of segment s and w_k the
    Bartlett weights 1 - |k|/(lag+1): Morelli & Klein's estimator with Newey & West's window,
    the estimator of :func:`aeroderiv_jax.eem.colored_covariance` (written here in NumPy lag by
    lag, which is cheaper for the short lags of prewhitened residuals)."""
    X = np.asarray(X, float)
    e = np.asarray(e, float)
    lag = int(lag)
    S = np.zeros((X.shape[1], X.shape[1]))
    for a, b in segment_bounds(X.shape[0], segments):
        Xs, es = X[a:b], e[a:b]
        m = b - a
        S += (es @ es / m) * (Xs.T @ Xs)
        for k in range(1, min(lag, m - 1) + 1):
            w = 1.0 - k / (lag + 1.0)
            R = float(es[:-k] @ es[k:]) / m
            C = Xs[:-k].T @ Xs[k:]
            S += w * R * (C + C.T)
    cov = xtx_inv @ S @ xtx_inv
    return 0.5 * (cov + cov.T)


def prewhitened_fit(A: np.ndarray, y: np.ndarray, segments=None, *, max_order: int = 8,
                    passes: int = 2, hac: bool = True) -> dict:
    """Feasible GLS with AR(p) prewhitening and a HAC covariance (module docstring).

    Returns theta (GLS estimates), cov (their covariance), std_error, ar (the AR coefficients
    of the last pass), lag (Newey-West lag on the filtered residuals), sse_white (sum of
    squared filtered residuals), n (filtered samples), residuals (y - A theta, all samples).
    """
    A = np.asarray(A, float)
    y = np.asarray(y, float)
    theta, v, _ = ols(A, y)
    a = np.zeros(0)
    for _ in range(max(1, passes)):
        a = ar_fit(v, segments, max_order)
        Z, _keep = ar_filter(np.column_stack([y, A]), a, segments)
        yf, Af = Z[:, 0], Z[:, 1:]
        theta, e, xtx_inv = ols(Af, yf)
        v = y - A @ theta
    nf, k = Af.shape
    sse = float(e @ e)
    fsegs = _filtered_segments(A.shape[0], segments, len(a))
    lag = andrews_lag(e, fsegs) if hac else 0
    if hac and lag > 0:
        cov = hac_covariance(Af, e, xtx_inv, fsegs, lag) * nf / (nf - k)
    else:
        cov = xtx_inv * sse / (nf - k)
    return {"theta": theta, "cov": cov, "std_error": np.sqrt(np.diag(cov)), "ar": a, "lag": lag,
            "sse_white": sse, "n": nf, "residuals": v}


def ar_regression_bic(A: np.ndarray, y: np.ndarray, segments=None, *, max_order: int = 8,
                      extra_parameters: int = 0) -> dict:
    """BIC of the regression ``y ~ A`` with AR(p) errors: the Gaussian log-likelihood of the
    innovations, conditional on the first ``max_order`` samples of every segment.

    The regression and its AR(p) error model are those of :func:`prewhitened_fit` (p by BIC,
    p <= ``max_order``); the innovations e = (1 - sum_i a_i z^-i)(y - A theta) are counted on
    the same samples for every design (the first ``max_order`` of each segment dropped, whatever
    p), so that the BIC of designs with different columns, or different AR orders, compare on
    equal footing: BIC = n_w ln(SSE_w / n_w) + k ln n_w with n_w the samples counted and
    k = columns of A + p + ``extra_parameters`` (e.g. 1 for a knot found by profiling). The
    innovations of a correct AR model are independent, so n_w is the sample size the penalty
    needs; with coloured residuals, the plain n (or an effective n from a residual that still
    holds the missing effect) is not. Returns bic, sse_w, n_w, k, ar, theta.
    """
    fit = prewhitened_fit(A, y, segments, max_order=max_order, hac=False)
    a = np.concatenate([fit["ar"], np.zeros(max(0, max_order - len(fit["ar"])))])
    Z, _ = ar_filter(np.column_stack([y, A]), a, segments)
    e = Z[:, 0] - Z[:, 1:] @ fit["theta"]
    n_w = e.shape[0]
    sse = float(e @ e)
    k = A.shape[1] + len(fit["ar"]) + int(extra_parameters)
    bic = n_w * math.log(max(sse / n_w, 1e-300)) + k * math.log(n_w)
    return {"bic": bic, "sse_w": sse, "n_w": n_w, "k": k, "ar": fit["ar"], "theta": fit["theta"]}


def _filtered_segments(n, segments, p):
    starts, pos = [], 0
    for a, b in segment_bounds(n, segments):
        if b - a > p:
            starts.append(pos)
            pos += b - a - p
    return tuple(starts)


def term_test(A: np.ndarray, c: np.ndarray, y: np.ndarray, segments=None, *, max_order: int = 8
              ) -> dict:
    """Test of one candidate column ``c`` added to the design ``A``: prewhitened GLS with a HAC
    covariance (:func:`prewhitened_fit`). Returns estimate, std_error, t, ar_order, lag,
    sse_white (of the augmented filtered fit) and the fit itself."""
    fit = prewhitened_fit(np.column_stack([A, c]), y, segments, max_order=max_order)
    est, se = float(fit["theta"][-1]), float(fit["std_error"][-1])
    return {"estimate": est, "std_error": se, "t": est / se if se > 0 else math.inf,
            "ar_order": int(len(fit["ar"])), "lag": int(fit["lag"]),
            "sse_white": fit["sse_white"], "fit": fit}


def hv_block_cv(A: np.ndarray, y: np.ndarray, segments=None, *, block: int = 125, gap: int = 25
                ) -> float:
    """Out-of-block sum of squared prediction errors of ``y ~ A`` (hv-block cross-validation).

    Each segment is cut into contiguous blocks of ``block`` samples (the last one takes the
    remainder); each block is predicted by least squares on the samples outside the block and
    outside ``gap`` samples either side of it (within the same segment). Blocks whose fit is
    rank-deficient use the minimum-norm solution (``lstsq``).
    """
    A = np.asarray(A, float)
    y = np.asarray(y, float)
    n, k = A.shape
    G = A.T @ A
    b_all = A.T @ y
    sse = 0.0
    for s0, s1 in segment_bounds(n, segments):
        m = s1 - s0
        nb = max(1, m // block)
        edges = [s0 + (i * m) // nb for i in range(nb)] + [s1]
        for b0, b1 in zip(edges[:-1], edges[1:]):
            x0, x1 = max(s0, b0 - gap), min(s1, b1 + gap)
            Ae, ye = A[x0:x1], y[x0:x1]
            theta = np.linalg.lstsq(G - Ae.T @ Ae, b_all - Ae.T @ ye, rcond=None)[0]
            r = y[b0:b1] - A[b0:b1] @ theta
            sse += float(r @ r)
    return sse


def windowed_mean(x: np.ndarray, window: int, segments=None, edge: int = 0
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Means of ``x`` over every run of ``window`` consecutive samples inside one segment,
    leaving out the first and last ``edge`` samples of every segment (samples that the
    preprocessing chain computed with its end formulas, :func:`._checks.chain_margin`).
    Returns (start indices, means)."""
    x = np.asarray(x, float)
    edge = max(0, int(edge))
    starts, vals = [], []
    for a, b in segment_bounds(x.shape[0], segments):
        a, b = a + edge, b - edge
        if b - a < window:
            continue
        c = np.concatenate([[0.0], np.cumsum(x[a:b])])
        vals.append((c[window:] - c[:-window]) / window)
        starts.append(np.arange(a, b - window + 1))
    if not vals:
        return np.zeros(0, int), np.zeros(0)
    return np.concatenate(starts), np.concatenate(vals)


def _merge(t, starts, flags, stat, window, dt, segment_of):
    """Flagged windows merged into time intervals; two windows are merged only when they
    overlap or touch and lie in the same segment, so that no interval spans a join between
    manoeuvres (whose time may run on without a jump)."""
    out = []
    cur = None
    for s, f, v in zip(starts, flags, stat):
        if not f:
            continue
        t0, t1 = float(t[s]), float(t[min(s + window - 1, len(t) - 1)])
        seg = int(segment_of[s])
        if (cur is not None and seg == cur["_seg"] and t0 <= cur["t_end"] + 1.5 * dt
                and s < cur["_stop"] + window):
            cur["t_end"] = max(cur["t_end"], t1)
            cur["peak"] = max(cur["peak"], float(v))
            cur["_stop"] = s + window
        else:
            if cur is not None:
                out.append(cur)
            cur = {"t_start": t0, "t_end": t1, "peak": float(v), "_stop": s + window, "_seg": seg}
    if cur is not None:
        out.append(cur)
    for w in out:
        w.pop("_stop")
        w.pop("_seg")
    return out


def excess_windows(t: np.ndarray, residual: np.ndarray, segments=None, *, noise: np.ndarray
                   | None = None, sd: np.ndarray | float | None = None, window: int = 25,
                   alpha: float = 0.01, edge: int = 0) -> dict:
    """Time windows where a residual is larger than the noise explains.

    Statistic: the mean of z^2 over a sliding window of ``window`` samples (within segments),
    z = residual / scale. Two kinds of noise reference:

    * ``noise``: a noise record with the residual's colour (for a coefficient, the residual of
      the model with the named effects). Its autocovariance gamma(k) gives, for Gaussian noise, E[MS] =
      gamma(0) and Var[MS] = (2/W^2) sum_(i,j<W) gamma(i - j)^2; MS is taken as g chi^2_nu
      (Satterthwaite: g nu = E, 2 g^2 nu = Var).
    * ``sd``: the standard deviation the residual may have at each sample (for a simulated
      state: parameter uncertainty and sensor noise); nu = 1, the fully correlated case, which
      bounds every nu >= 1 from above.

    Windows lie within one segment and never span a join between manoeuvres; ``edge``: the
    first and last ``edge`` samples of every segment are in no window (samples the
    preprocessing chain computed with its end formulas, :func:`._checks.chain_margin`; they are
    never counted as a discrepancy).

    Threshold: the chi^2 quantile at 1 - alpha / (number of disjoint windows), a Bonferroni
    bound on the family-wise rate of a false window. Returns {"windows": [{t_start, t_end,
    peak}], "statistic": "...", "threshold": value of mean z^2, "nu", "alpha", "window_s"}.
    """
    r = np.asarray(residual, float)
    n = r.shape[0]
    if (noise is None) == (sd is None):
        raise AeroderivError("excess_windows: give exactly one of noise and sd")
    n_win = max(1.0, n / window)
    q = 1.0 - alpha / n_win
    if noise is not None:
        g = autocovariance(noise, segments, window - 1)
        if not g[0] > 0:
            raise AeroderivError("excess_windows: the noise reference has no variance")
        k = np.arange(window)
        var = 2.0 / window**2 * (window * g[0] ** 2 + 2 * np.sum((window - k[1:]) * g[1:] ** 2))
        nu = 2 * g[0] ** 2 / var
        gscale = var / (2 * g[0])
        thr = gscale * scipy.stats.chi2.ppf(q, nu) / g[0]
        z2 = r**2 / g[0]
        stat_name = (f"mean of (residual/sigma)^2 over {window} samples, sigma^2 and the colour "
                     f"from the noise reference; chi^2 (Satterthwaite nu = {nu:.2f})")
    else:
        s = np.broadcast_to(np.asarray(sd, float), r.shape)
        if not np.all(s > 0):
            raise AeroderivError("excess_windows: sd must be positive")
        nu = 1.0
        thr = scipy.stats.chi2.ppf(q, 1.0)
        z2 = (r / s) ** 2
        stat_name = (f"mean of (error/sd)^2 over {window} samples, sd from parameter uncertainty "
                     f"and sensor noise; chi^2_1 bound")
    starts, ms = windowed_mean(z2, window, segments, edge)
    dt = float(np.median(np.diff(t))) if n > 1 else 1.0
    segment_of = np.zeros(n, int)
    for i, (a, _b) in enumerate(segment_bounds(n, segments)):
        segment_of[a:] = i
    wins = _merge(np.asarray(t, float), starts, ms > thr, ms, window, dt, segment_of)
    return {"windows": wins, "statistic": stat_name, "threshold": float(thr), "nu": float(nu),
            "alpha": float(alpha), "window_s": float(window * dt), "edge": int(edge),
            "max": float(ms.max()) if ms.size else 0.0}


def diff_noise_std(x: np.ndarray, segments=None) -> float:
    """White-noise level of a smooth signal from its second differences within segments:
    1.4826 MAD(d2) / sqrt(6) (d2 of white noise has variance 6 sigma^2; MAD for robustness
    against the signal's own curvature at manoeuvre steps)."""
    x = np.asarray(x, float)
    d = np.concatenate([np.diff(x[a:b], 2) for a, b in segment_bounds(len(x), segments) if b - a > 2])
    if d.size == 0:
        return 0.0
    return float(1.4826 * np.median(np.abs(d - np.median(d))) / math.sqrt(6.0))
