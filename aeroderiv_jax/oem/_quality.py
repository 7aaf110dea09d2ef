"""How good an output-error result is, beyond "the iteration stopped by its own rule".

Gauss-Newton can converge (det R no longer changes) on a model that misses most of the signal:
FVSysID's TC08 (plain output error on an unstable aircraft) ends at a stable model with residual
variances 1e4 times those of the methods built for unstable systems. Two facts go into every
result:

* **fit**: per output, the residual variance against the measurement-noise level estimated from
  the measured signal itself, sigma_n^2 ~ mean((Delta^3 z)^2) / 20 (the third difference of white
  noise has variance 20 sigma^2; that of a signal sampled fast enough is small), pooled over the
  segments. A good model leaves residuals near that level: 1-1000 times it on the records of
  FVSysID's test cases TC01, TC04, TC11 (median over the outputs 26-40; on a noise-free
  simulation 0.3-8), while TC08's wrong model leaves 1.4e4-5.3e4 times it in every output.
  The fit is called **poor** when the median ratio over the outputs exceeds
  :data:`POOR_FIT_RATIO` (1000): the model leaves deterministic signal in the residuals. It is a
  diagnostic of the result, not a statistical test.
* **stability**: the eigenvalues of the identified model's state matrix, A = df/dx at the first
  segment's initial state and first input sample (exact for a linear model, a linearisation
  otherwise), of the physical model when the fitted one is a transformation of it
  (:attr:`OemModel.base`: decoupled, stabilised, eigenvalue-shifted).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

__all__ = ["POOR_FIT_RATIO", "noise_floor", "fit_ratios", "eigenvalues"]

#: median residual-to-noise variance ratio above which a fit is called poor
POOR_FIT_RATIO = 1000.0


def noise_floor(zs) -> np.ndarray:
    """Per-output measurement-noise variance estimated from third differences, pooled over the
    segments (a segment shorter than 4 samples contributes nothing)."""
    num, den = 0.0, 0
    for z in zs:
        z = np.asarray(z, float)
        if z.shape[0] < 4:
            continue
        d = np.diff(z, 3, axis=0)
        num = num + (d**2).sum(axis=0)
        den += d.shape[0]
    if den == 0:
        return np.full(np.shape(zs[0])[1], np.nan)
    return num / den / 20.0


def fit_ratios(residuals, zs) -> np.ndarray:
    """Residual variance / noise floor, per output (inf where the floor is 0, nan if unknown)."""
    v = np.concatenate([np.asarray(r, float) for r in residuals], axis=0)
    with np.errstate(over="ignore", invalid="ignore"):  # a diverged simulation: inf is the answer
        var = (v**2).mean(axis=0)
    floor = noise_floor(zs)
    with np.errstate(divide="ignore", invalid="ignore"):
        r = var / floor
    return np.where((floor == 0) & (var == 0), 0.0, r)


def fit_quality(ratios: np.ndarray) -> str:
    """'good', 'poor' (median ratio above :data:`POOR_FIT_RATIO`) or 'unknown' (no estimate)."""
    r = np.asarray(ratios, float)
    r = r[~np.isnan(r)]
    if r.size == 0:
        return "unknown"
    return "poor" if float(np.median(r)) > POOR_FIT_RATIO else "good"


def eigenvalues(model, theta: dict, x, u) -> np.ndarray:
    """Eigenvalues of A = df/dx of ``model`` at (x, u) with parameters ``theta`` (name -> value);
    an empty array for a model without states."""
    nx = len(model.states)
    if nx == 0:
        return np.zeros(0, complex)
    th = {k: jnp.asarray(v, float) for k, v in theta.items()}
    x = jnp.asarray(np.asarray(x, float)[:nx])
    u = jnp.asarray(np.asarray(u, float)[:len(model.inputs)])
    A = jax.jacfwd(lambda xx: jnp.asarray(model.state(xx, u, th)).reshape(-1))(x)
    A = np.asarray(A)
    if not np.all(np.isfinite(A)):
        return np.full(nx, np.nan + 0j)
    ev = np.linalg.eigvals(A)
    return ev[np.lexsort((ev.imag, -ev.real))]
