"""The white-noise level of a measured signal from its own samples (no model needed).

For a signal that is smooth at the sample rate plus white noise of standard deviation sigma, the
second difference x_{k+1} - 2 x_k + x_{k-1} is, up to the signal's curvature, noise of variance
6 sigma^2. The estimate is 1.4826 MAD(d2) / sqrt(6) over the second differences of all pieces
(segments) together: the median absolute deviation is robust against the few large differences
where a manoeuvre steps. Coloured (smoothed) noise reads low; a noise-free input made of steps
reads 0. Used by the discovery workflow's noise floor and by the output-error method's
``input_noise="estimate"``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

__all__ = ["white_noise_std"]


def white_noise_std(pieces: Sequence) -> float:
    """1.4826 MAD(d2) / sqrt(6) of the pieces' second differences (pieces of fewer than three
    samples contribute nothing; 0.0 when none is left)."""
    parts = [np.diff(np.asarray(x, float), 2) for x in pieces if len(x) > 2]
    if not parts:
        return 0.0
    d = np.concatenate(parts)
    if d.size == 0:
        return 0.0
    return float(1.4826 * np.median(np.abs(d - np.median(d))) / math.sqrt(6.0))
