"""The paper's flight record: Elv1 + Ail1 + Rud1 (2128 samples) through the default chain."""

from __future__ import annotations

from .._errors import AeroderivError
from ..aircraft import ATTAS, Aircraft
from ._coefficients import coefficients_from_raw
from ._readers import PAPER_FILES, attas_dir, read_attas
from ._record import FlightData

__all__ = ["load_paper_flight"]


def load_paper_flight(attas_path=None, *, aircraft: Aircraft = ATTAS, smoother: str = "spencer",
                      chain: str = "paper") -> FlightData:
    """Read fAttasElv1.mat, fAttasAil1.mat, fAttasRud1.mat (in that order, 85 s, dt = 0.04 s,
    3 segments) from ``attas_path`` (default: $AERODERIV_ATTAS_DIR) and compute the CG
    channels and coefficients with :func:`coefficients_from_raw` (Spencer smoothing, ATTAS
    biases, noseboom transfer): the data of the paper's Table 2. ``chain="matched"`` smooths
    every signal alike (see :func:`coefficients_from_raw`).
    """
    d = attas_dir(attas_path)
    raw = read_attas([d / f for f in PAPER_FILES])
    if raw.n_samples != 2128:
        raise AeroderivError(
            f"{d}: the paper's records hold 2128 samples, these {raw.n_samples}: not the FVSysID files?"
        )
    return coefficients_from_raw(raw, aircraft, smoother=smoother, chain=chain)

