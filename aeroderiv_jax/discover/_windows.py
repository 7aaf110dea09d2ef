"""Where a residual is larger than the noise explains: windowed statistics against a noise
reference (:func:`excess_windows`) and the white-noise level of a smooth signal
(:func:`diff_noise_std`).
"""

from __future__ import annotations

import numpy as np
import scipy.stats

from .._errors import AeroderivError
from .._noise_level import white_noise_std
from ._lsq import segment_bounds
from ._prewhiten import autocovariance

__all__ = ["windowed_mean", "excess_windows", "diff_noise_std"]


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
    return white_noise_std([x[a:b] for a, b in segment_bounds(len(x), segments)])
