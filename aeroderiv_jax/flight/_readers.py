"""Readers for the ATTAS (45 channels) and HFB-320 (20 channels) flight-test records.

The records are those of the flight-data supplement of R. V. Jategaonkar, *Flight Vehicle System
Identification: A Time-Domain Methodology*, AIAA (FVSysID): ``fAttasElv1.mat``,
``fAttasAil1.mat``, ``fAttasRud1.mat``, ``fAttasAilRud1.asc``, ``fAttas_qst01.asc``,
``hfb320_1_10.asc``. ``.mat`` files hold one matrix (variable named as the file), ``.asc`` files
one sample a row, whitespace-separated, no header.

Output: a :class:`FlightData` with the raw sensor channels in SI units (rad, rad/s, m/s, m/s^2,
Pa, N) named as in :mod:`aeroderiv_jax.flight._record`; the ATTAS rates, attitudes, flow angles
and surfaces arrive in degrees and are converted. ``meta`` records per-record facts:
``biases`` (the sensor biases still in the signals, or None when the record is already
corrected) and ``flow_at`` ("noseboom" or "cg": where alpha_nb, beta_nb, V_nb were measured /
referred to). The stall records ``fAttas_qst*`` are stored bias-corrected with the flow
variables already at the CG, so for them ``biases`` is None and ``flow_at`` is "cg".
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from .._errors import AeroderivError
from .._io import sha256_file
from ._record import FlightData, segments_from_time

__all__ = [
    "ATTAS_CHANNELS",
    "ATTAS_BIASES",
    "HFB320_CHANNELS",
    "PAPER_FILES",
    "read_attas",
    "read_hfb320",
    "read_matrix",
    "attas_dir",
]

_DEG = math.pi / 180.0
_FT = 0.3048

# (1-based column, name, factor to SI). Raw sensor names where the chain needs them.
ATTAS_CHANNELS: tuple[tuple[int, str, float], ...] = (
    (2, "ax_acc", 1.0),  # labelled "at CG" in the files; carried from the accelerometer
    (3, "ay_acc", 1.0),
    (4, "az_acc", 1.0),
    (5, "ay_cockpit", 1.0),
    (6, "az_cockpit", 1.0),
    (7, "p", _DEG),
    (8, "q", _DEG),
    (9, "r", _DEG),
    (10, "phi", _DEG),
    (11, "theta", _DEG),
    (12, "psi", _DEG),
    (13, "alpha_nb", _DEG),
    (14, "beta_nb", _DEG),
    (15, "V_nb", 1.0),
    (16, "h_pressure", _FT),
    (17, "pdot_meas", _DEG),
    (18, "qdot_meas", _DEG),
    (19, "rdot_meas", _DEG),
    (20, "h_radio", 1.0),
    (21, "V_cas", 1.0),
    (22, "de", _DEG),
    (23, "ih", _DEG),
    (24, "n1_l", 1.0),
    (25, "n1_r", 1.0),
    (26, "dlf_l", _DEG),
    (27, "dlf_r", _DEG),
    (28, "da_l", _DEG),
    (29, "da_r", _DEG),
    (30, "dr", _DEG),
    (31, "mach", 1.0),
    (32, "T_static", 1.0),
    (33, "p_static", 100.0),  # hPa -> Pa
    (34, "rho", 1.0),
    (35, "lat", _DEG),
    (36, "lon", _DEG),
    (37, "thrust_l", 1.0),
    (38, "thrust_r", 1.0),
    (39, "fuel_used", 1.0),
    (40, "betadot", _DEG),
    (41, "gear", 1.0),
    (42, "alphadot", _DEG),
    (43, "dfl", _DEG),
    (44, "dsp_l", _DEG),
    (45, "dsp_r", _DEG),
)

# Sensor biases of the Elv1/Ail1/Rud1 records (SI; rates after conversion to rad/s).
ATTAS_BIASES: dict[str, float] = {
    "ax_acc": 6.76242e-3,
    "ay_acc": -1.50664e-3,
    "az_acc": 8.39892e-2,
    "p": 1.02555e-3,
    "q": 3.40891e-3,
    "r": 9.96192e-4,
}

# HFB-320 (hfb320_1_10.asc): all SI already.
HFB320_CHANNELS: tuple[tuple[int, str], ...] = (
    (2, "de"),
    (3, "qbar"),
    (4, "thrust"),
    (5, "V"),
    (6, "alpha"),
    (7, "theta"),
    (8, "q"),
    (9, "qdot_meas"),
    (10, "ax"),
    (11, "az"),
    (12, "ay"),
    (13, "p"),
    (14, "r"),
    (15, "pdot_meas"),
    (16, "rdot_meas"),
    (17, "beta"),
    (18, "phi"),
    (19, "da"),
    (20, "dr"),
)

PAPER_FILES = ("fAttasElv1.mat", "fAttasAil1.mat", "fAttasRud1.mat")

_KINDS = {
    # kind: (biases in the signals, where the flow variables are)
    "raw": (ATTAS_BIASES, "noseboom"),
    "corrected": (None, "cg"),
}


def attas_dir(path=None) -> Path:
    """The ATTAS data directory: ``path`` if given, else $AERODERIV_ATTAS_DIR, else an error."""
    d = path if path is not None else os.environ.get("AERODERIV_ATTAS_DIR")
    if d is None:
        raise AeroderivError(
            "no ATTAS data directory: give one or set AERODERIV_ATTAS_DIR (the records come "
            "with the flight-data supplement of Jategaonkar's Flight Vehicle System Identification)"
        )
    label = os.fspath(d)
    d = Path(d)
    if d.exists() and not d.is_dir():
        raise AeroderivError(f"{label}: is a file, not a directory (expected the ATTAS data directory)")
    if not d.is_dir():
        raise AeroderivError(f"{label}: ATTAS data directory not found")
    return d


def read_matrix(path, n_channels: int | None = None) -> np.ndarray:
    """The samples x channels matrix of a ``.mat`` (one variable) or ``.asc`` record."""
    label = os.fspath(path)
    path = Path(path)
    if path.is_dir():
        raise AeroderivError(f"{label}: is a directory (expected a .mat or .asc record)")
    if not path.is_file():
        raise AeroderivError(f"{label}: file not found")
    suffix = path.suffix.lower()
    if suffix == ".mat":
        from scipy.io import loadmat

        try:
            d = loadmat(str(path))
        except Exception as e:  # scipy raises several types for a corrupt file
            raise AeroderivError(f"{label}: cannot read as a MATLAB file ({e})") from None
        arrays = {k: v for k, v in d.items() if not k.startswith("__") and isinstance(v, np.ndarray)}
        if path.stem in arrays:
            m = arrays[path.stem]
        elif len(arrays) == 1:
            m = next(iter(arrays.values()))
        else:
            raise AeroderivError(
                f"{label}: expected one matrix named {path.stem!r}, found {', '.join(arrays) or 'none'}"
            )
    elif suffix in (".asc", ".txt", ".dat"):
        try:
            m = np.loadtxt(path, dtype=float, ndmin=2)
        except ValueError as e:
            raise AeroderivError(f"{label}: not a whitespace-separated numeric table ({e})") from None
    else:
        raise AeroderivError(f"{label}: unknown record type {suffix!r} (expected .mat or .asc)")
    m = np.asarray(m, dtype=float)
    if m.ndim != 2 or m.shape[0] < 2:
        raise AeroderivError(f"{label}: expected a samples x channels matrix, got shape {m.shape}")
    if n_channels is not None and m.shape[1] != n_channels:
        raise AeroderivError(f"{label}: has {m.shape[1]} channels, expected {n_channels}")
    bad = ~np.isfinite(m)
    if bad.any():
        i, j = np.argwhere(bad)[0]
        raise AeroderivError(f"{label}: channel {j + 1} is not finite at row {i + 1}")
    return m


def _detect_kind(path: Path) -> str:
    return "corrected" if "_qst" in path.name.lower() else "raw"


def _as_paths(paths) -> list[Path]:
    if isinstance(paths, (str, Path)):
        return [Path(paths)]
    out = [Path(p) for p in paths]
    if not out:
        raise AeroderivError("read_attas: no files given")
    return out


def _row_starts(rows: Sequence[int] | None, n: int, what: str) -> set[int]:
    """1-based row numbers where a manoeuvre starts -> 0-based start indices."""
    out = set()
    for r in rows or ():
        if int(r) != r or not 1 <= int(r) <= n:
            raise AeroderivError(f"{what}: segment row {r} outside rows 1..{n}")
        out.add(int(r) - 1)
    return out


def read_attas(paths, *, segments: Sequence[int] | None = None, kind: str | None = None) -> FlightData:
    """Read one or several ATTAS records (45 channels) into one :class:`FlightData`.

    ``paths``: a file or a sequence, concatenated in the order given. ``segments``: 1-based row
    numbers (counted through the concatenated rows, as the data README counts them) where a
    new manoeuvre starts, for joins without a jump in time (``fAttasAilRud1.asc``: row 752).
    Segments also start at every file boundary and wherever time jumps by more than 1.5 dt.
    ``kind``: "raw" (biased, flow at the noseboom: Elv/Ail/Rud) or "corrected"
    (bias-corrected, flow at the CG: ``fAttas_qst*``); None detects it from the file name.
    All files of one call must be of one kind.

    Channels: see :data:`ATTAS_CHANNELS`; plus ``da`` = (right - left) / 2. Time is column 1.
    """
    files = _as_paths(paths)
    if kind is not None and kind not in _KINDS:
        raise AeroderivError(f"read_attas: kind must be 'raw' or 'corrected', got {kind!r}")
    kinds = [kind or _detect_kind(p) for p in files]
    if len(set(kinds)) > 1:
        raise AeroderivError(
            "read_attas: "
            + ", ".join(f"{p.name} is {k}" for p, k in zip(files, kinds))
            + "; read records of different kinds separately"
        )
    mats = [read_matrix(p, 45) for p in files]
    starts: set[int] = set()
    offset = 0
    for m in mats:
        starts |= {offset + s for s in segments_from_time(m[:, 0])}
        offset += m.shape[0]
    n = offset
    starts |= _row_starts(segments, n, ", ".join(p.name for p in files))
    data = np.concatenate(mats, axis=0)
    ch = {name: data[:, col - 1] * f for col, name, f in ATTAS_CHANNELS}
    ch["da"] = 0.5 * (ch["da_r"] - ch["da_l"])
    biases, flow_at = _KINDS[kinds[0]]
    meta = {
        "aircraft_name": "ATTAS",
        "kind": kinds[0],
        "biases": None if biases is None else dict(biases),
        "flow_at": flow_at,
        "sources": [
            {"path": str(p), "sha256": sha256_file(p), "rows": int(m.shape[0])}
            for p, m in zip(files, mats)
        ],
    }
    name = "+".join(p.stem for p in files)
    return FlightData(data[:, 0], ch, tuple(sorted(starts)), meta, name=name)


def read_hfb320(path, *, segments: Sequence[int] | None = None) -> FlightData:
    """Read an HFB-320 record (20 channels, SI already, dt = 0.1 s; see :data:`HFB320_CHANNELS`).

    Its flow variables are at the CG and its signals carry no known biases; ``ax, ay, az`` are
    the accelerations at the CG.
    """
    path = Path(path)
    m = read_matrix(path, 20)
    starts = set(segments_from_time(m[:, 0])) | _row_starts(segments, m.shape[0], path.name)
    ch = {name: m[:, col - 1] for col, name in HFB320_CHANNELS}
    meta = {
        "aircraft_name": "HFB-320",
        "kind": "corrected",
        "biases": None,
        "flow_at": "cg",
        "sources": [{"path": str(path), "sha256": sha256_file(path), "rows": int(m.shape[0])}],
    }
    return FlightData(m[:, 0], ch, tuple(sorted(starts)), meta, name=path.stem)
