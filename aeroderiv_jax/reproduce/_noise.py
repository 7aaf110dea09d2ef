"""The scatter that the twin's sensor noise alone causes in the estimates
(:func:`twin_noise_floor`), and the bound in sigmas that the twin's checks read each error
against (:func:`noise_sigmas`)."""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from .._errors import AeroderivError
from .._keys import lateral_keys
from ..eem import eem, eem_table
from ._config import CHAINS, MIN_NOISE_DRAWS

__all__ = ["NOISE_FAMILY_ALPHA", "noise_sigmas", "twin_noise_floor"]

#: The twin's noise-aware check: 13 derivatives are read at once against the scatter that the
#: sensor noise causes, sigma, estimated from K other noise draws. Under "the estimate is unbiased
#: and scatters like the EEM", a new draw's error over sigma follows Student's t with K - 1
#: degrees of freedom times sqrt(1 + 1/K); the bound is its two-sided quantile with a
#: Bonferroni share of NOISE_FAMILY_ALPHA per derivative, so that an unbiased estimator fails any
#: of the 13 in at most 5% of flights (16 draws: 3.52 sigma; at a plain 2 sigma it would fail
#: about half of them).
NOISE_FAMILY_ALPHA = 0.05


def noise_sigmas(draws: int, n_checks: int = 13, alpha: float = NOISE_FAMILY_ALPHA) -> float:
    """The bound, in sigmas, of the twin's noise-aware check (see :data:`NOISE_FAMILY_ALPHA`)."""
    from scipy.stats import t as student_t

    return float(student_t.ppf(1 - alpha / (2 * n_checks), draws - 1) * np.sqrt(1 + 1 / draws))


def twin_noise_floor(draws: int = 16, *, first_seed: int = 1, log: Callable[[str], None] | None = None) -> dict:
    """The scatter that the twin's sensor noise alone causes in the estimates.

    Flies the twin with noise seeds ``first_seed`` .. ``first_seed + draws - 1`` (other draws of
    the same noise levels), runs both preprocessing chains and the EEM (linear least squares, the
    twin's aerodynamics being linear) on each, and returns per chain and derivative (|truth| >=
    0.04) the mean and standard deviation over the draws of the error against the truth, in %.
    The benchmark ``python -m benchmarks.twin_noise`` does the same with the PDM as well.
    """
    from ..aircraft import ATTAS
    from ..flight import coefficients_from_raw
    from ..sim import simulate_flight

    if draws < MIN_NOISE_DRAWS:
        raise AeroderivError(f"twin_noise_floor: need at least {MIN_NOISE_DRAWS} noise draws, got {draws}")
    t0 = time.perf_counter()
    errs = {c: [] for c in CHAINS}
    keys = None
    for s in range(first_seed, first_seed + draws):
        raw = simulate_flight(ATTAS, seed=s)
        truth = raw.meta["truth"]
        keys = keys or [k for k in lateral_keys() if k in truth and abs(truth[k]) >= 0.04]
        for c in CHAINS:
            t = eem_table(eem(coefficients_from_raw(raw, ATTAS, chain=c)))["EEM"]
            errs[c].append([100.0 * (t[k]["avg"] / truth[k] - 1.0) for k in keys])
        if log:
            log(f"  noise draw {s - first_seed + 1}/{draws}")
    out = {"draws": draws, "noise_seeds": list(range(first_seed, first_seed + draws)), "method": "EEM",
           "seconds": time.perf_counter() - t0}
    for c in CHAINS:
        e = np.asarray(errs[c])
        out[c] = {k: {"mean_pct": float(e[:, i].mean()), "std_pct": float(e[:, i].std(ddof=1))}
                  for i, k in enumerate(keys)}
    return out
