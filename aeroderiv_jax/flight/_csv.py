"""The project's own flight-data CSV format, and its optional JSON sidecar.

Format: one header row of channel names, then one sample a row, comma-separated, SI units
(rad, rad/s, m/s, m/s^2, Pa, kg/m^3, N). A ``t`` column (time, s) is required. Names come from
the channel vocabulary of :mod:`aeroderiv_jax.flight._record` (t, alpha, beta, p, q, r, phi,
theta, psi, V, qbar, rho, da, de, dr, pstar, qstar, rstar, ax, ay, az, CX, CY, CZ, CD, CL, Cl, Cm,
Cn, and the raw sensor names alpha_nb, beta_nb, V_nb, ax_acc, ...); other columns are kept under
their own names. Values are written with 17 significant digits, so a write/read round trip is
exact.

Sidecar: ``flight.csv`` may have a ``flight.json`` beside it (same stem) holding what the rows
cannot: the manoeuvre segments (start indices; a join without a jump in time is only known from
here), the aircraft description with its reference lengths, and the source files with their
checksums. :func:`read_csv` merges it when present.
"""

from __future__ import annotations

import json
import math
import os
import warnings
from pathlib import Path

import numpy as np

from .._errors import AeroderivError
from .._io import atomic_write_json, atomic_write_text, to_jsonable
from ._record import ANGLE_CHANNELS, VOCABULARY, FlightData, segments_from_time

__all__ = ["read_csv", "write_csv", "sidecar_path", "read_sidecar", "write_sidecar"]

SIDECAR_FORMAT = "aeroderiv_jax flight sidecar 1"


def sidecar_path(path) -> Path:
    """``flight.csv`` -> ``flight.json`` (same directory, same stem)."""
    return Path(path).with_suffix(".json")


def _column_order(flight: FlightData) -> list[str]:
    vocab = [n for n in VOCABULARY if n != "t" and n in flight.channels]
    rest = [n for n in flight.channels if n not in vocab]
    return ["t", *vocab, *rest]


def write_csv(path, flight: FlightData, *, sidecar: bool = False, columns=None) -> Path:
    """Write ``flight`` as the project's CSV (atomically); columns: t, vocabulary, the rest.

    ``columns``: the channels to write, in this order (``t`` is always first). With
    ``sidecar=True`` also write ``<stem>.json`` (segments, meta) beside it, see
    :func:`write_sidecar`.
    """
    path = Path(path)
    if columns is None:
        names = _column_order(flight)
    else:
        names = ["t", *(c for c in columns if c != "t")]
        for c in names:
            _ = flight[c]  # a clear error for a missing channel
    for n in names:
        if "," in n or not n or n != n.strip():
            raise AeroderivError(f"{path}: channel name {n!r} cannot be a CSV column")
    data = flight.matrix(names)
    lines = [",".join(names)]
    lines.extend(",".join(repr(float(v)) for v in row) for row in data)
    atomic_write_text(path, "\n".join(lines) + "\n")
    if sidecar:
        write_sidecar(path, flight)
    return path


def write_sidecar(csv_path, flight: FlightData, extra: dict | None = None) -> Path:
    """Write ``<stem>.json`` beside ``csv_path``: format tag, name, samples, segments, meta."""
    doc = {
        "format": SIDECAR_FORMAT,
        "name": flight.name,
        "n_samples": flight.n_samples,
        "segments": list(flight.segments),
        "segment_times": [float(flight.t[s]) for s in flight.segments],
    }
    doc.update(to_jsonable(flight.meta))
    if extra:
        doc.update(to_jsonable(extra))
    return atomic_write_json(sidecar_path(csv_path), doc)


def read_sidecar(csv_path) -> dict | None:
    """The sidecar of ``csv_path`` as a dict, or None when there is none."""
    p = sidecar_path(csv_path)
    if not p.is_file():
        return None
    try:
        doc = json.loads(p.read_text())
    except json.JSONDecodeError as e:
        raise AeroderivError(f"{p}: sidecar is not valid JSON ({e.msg}, line {e.lineno})") from None
    if not isinstance(doc, dict):
        raise AeroderivError(f"{p}: sidecar must be a JSON object")
    return doc


def check_angles(flight: FlightData, source: str, on_degrees: str = "error") -> None:
    """Flag angle channels whose magnitude exceeds pi: the sign of degrees where rad belong.

    ``on_degrees``: "error" raises :class:`AeroderivError`, "warn" issues a UserWarning, "ignore"
    does nothing. ``psi`` (heading, may run over several turns) is not checked.
    """
    if on_degrees not in ("error", "warn", "ignore"):
        raise AeroderivError(f"on_degrees must be 'error', 'warn' or 'ignore', got {on_degrees!r}")
    if on_degrees == "ignore":
        return
    for name in ANGLE_CHANNELS:
        if name in flight.channels:
            peak = float(np.max(np.abs(flight.channels[name]))) if flight.n_samples else 0.0
            if peak > math.pi:
                msg = (
                    f"{source}: channel {name!r} reaches {peak:.4g}, more than pi: looks like "
                    "degrees, the format expects rad"
                )
                if on_degrees == "error":
                    raise AeroderivError(msg)
                warnings.warn(msg, UserWarning, stacklevel=3)


def read_csv(path, *, sidecar: bool = True, on_degrees: str = "error") -> FlightData:
    """Read the project's CSV into a :class:`FlightData`.

    Segments: a new one wherever time jumps by more than 1.5 dt or runs backwards, plus those the
    sidecar lists (when ``sidecar`` and ``<stem>.json`` exists); the sidecar's other entries go to
    ``meta``. A time that repeats the previous row's also starts a segment, with a UserWarning
    naming the file and the line. Bad input (a directory, no ``t`` column, duplicate names, a row
    with the wrong number of fields, a value that is not a number, NaN or inf, angles in degrees)
    raises :class:`AeroderivError` naming the file (as given), line and channel. The record's
    ``name`` is the path as given, so later messages name the file the user typed.
    """
    label = os.fspath(path)  # the path as given: messages and the record's name use it
    path = Path(path)
    if path.is_dir():
        raise AeroderivError(f"{label}: is a directory (expected a flight CSV file)")
    if not path.is_file():
        raise AeroderivError(f"{label}: file not found")
    text = path.read_text()
    lines = text.splitlines()
    while lines and not lines[-1].strip():
        lines.pop()
    if not lines:
        raise AeroderivError(f"{label}: empty file (expected a header row of channel names)")
    names = [n.strip() for n in lines[0].split(",")]
    if any(not n for n in names):
        raise AeroderivError(f"{label}: empty column name in the header")
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise AeroderivError(f"{label}: duplicate column(s) {', '.join(dup)}")
    if "t" not in names:
        raise AeroderivError(f"{label}: no 't' (time) column in the header")
    try:
        float(names[0])
    except ValueError:
        pass
    else:
        raise AeroderivError(f"{label}: first row is numbers, expected a header row of channel names")
    rows = []
    for i, line in enumerate(lines[1:], start=2):
        fields = line.split(",")
        if len(fields) != len(names):
            raise AeroderivError(
                f"{label}: line {i} has {len(fields)} fields, the header has {len(names)}"
            )
        try:
            rows.append([float(f) for f in fields])
        except ValueError:
            bad = next(j for j, f in enumerate(fields) if not _is_float(f))
            raise AeroderivError(
                f"{label}: line {i}, channel {names[bad]!r}: {fields[bad].strip()!r} is not a number"
            ) from None
    if not rows:
        raise AeroderivError(f"{label}: header but no samples")
    data = np.asarray(rows, dtype=float)
    bad = ~np.isfinite(data)
    if bad.any():
        i, j = np.argwhere(bad)[0]
        raise AeroderivError(
            f"{label}: channel {names[j]!r} is not finite ({data[i, j]}) at line {i + 2}"
        )
    cols = {n: data[:, j] for j, n in enumerate(names)}
    t = cols.pop("t")
    dup_rows = np.flatnonzero(np.diff(t) == 0)
    if dup_rows.size:
        i = int(dup_rows[0])
        more = f" ({dup_rows.size} repeated times in all)" if dup_rows.size > 1 else ""
        warnings.warn(
            f"{label}: line {i + 3}: time {float(t[i + 1])!r} repeats the previous row's; a new segment "
            f"starts there{more}",
            UserWarning, stacklevel=2,
        )
    meta: dict = {"source": str(path)}
    segments = set(_time_segments(t))
    doc = read_sidecar(path) if sidecar else None
    if doc is not None:
        segs = doc.get("segments", [0])
        if not isinstance(segs, list) or not all(isinstance(s, int) for s in segs):
            raise AeroderivError(f"{sidecar_path(path)}: 'segments' must be a list of integers")
        if doc.get("n_samples", len(t)) != len(t):
            raise AeroderivError(
                f"{sidecar_path(path)}: sidecar is for {doc['n_samples']} samples, {label} has {len(t)}"
            )
        segments |= set(segs)
        meta.update({k: v for k, v in doc.items() if k not in ("segments", "n_samples")})
        meta["sidecar"] = str(sidecar_path(path))
    meta["path"] = str(path)  # the file read, also where the sidecar names another source
    flight = FlightData(t, cols, tuple(sorted(segments)), meta, name=label)
    check_angles(flight, label, on_degrees)
    return flight


def _time_segments(t: np.ndarray) -> tuple[int, ...]:
    starts = set(segments_from_time(t))
    starts |= {int(i) + 1 for i in np.flatnonzero(np.diff(t) <= 0)}
    return tuple(sorted(starts))


def _is_float(s: str) -> bool:
    try:
        float(s)
    except ValueError:
        return False
    return True
