"""Reader for flight records in SIDPAC's ``.mat`` layout (E. A. Morelli's System IDentification
Programs for AirCraft, NASA Langley), e.g. the NASA Twin Otter record
``totter_lon_020213f1_018.mat``.

Layout: a MATLAB file with ``fdata`` (samples x 90 channels, English units, angles in degrees)
and ``varlab`` (the 90 channel labels, e.g. ``"* alpha      (deg)"``); the columns used here (1-based,
as SIDPAC's ``compfc``/``compmc`` use them) are listed in :data:`SIDPAC_CHANNELS`. Every column
read is checked against its label (name and unit), so another layout is refused by name rather
than read wrong; an unlabelled column is a missing channel.

Output: a :class:`FlightData` in the project's vocabulary, SI units (rad, rad/s, m/s, m/s^2, Pa):
``alpha beta V p q r phi theta de qbar qstar ax ay az qdot`` and the coefficients, computed in
the record's own units (g = 32.174 ft/s^2, az in g, rates in rad/s):

    CZ = g m az / (qbar S),
    Cm = [Iyy qdot + Ixz (p^2 - r^2) + (Ixx - Izz) p r] / (qbar S cbar),

with ``qbar`` used as stored (it is not 0.5 rho V^2) and ``qstar`` = q cbar / (2V) as stored
(column 72, ``qhat``). ``meta``: ``aircraft`` (mass: the record's mean, inertia, S, span, cbar;
SI), ``regressor_origin`` (the smoothed initial value of each state and control channel,
:func:`smoothed_first_value` at 1 Hz: SIDPAC's trim values, which its equation-error examples
remove from the regressors), ``sources``.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np

from .._errors import AeroderivError
from .._io import sha256_file
from ._record import FlightData, segments_from_time

__all__ = ["SIDPAC_CHANNELS", "read_sidpac", "smoothed_first_value"]

_DEG = math.pi / 180.0
_FT = 0.3048
G_FT = 32.174  # ft/s^2, SIDPAC's g
_LBF_FT2 = 4.4482216152605 / _FT**2  # lbf/ft^2 -> Pa
_SLUG = 14.59390293720636  # slug -> kg
_SLUGFT2 = _SLUG * _FT**2  # slug ft^2 -> kg m^2

# (1-based column, label name, label unit, project name or None (only used for the coefficients),
# factor to SI)
SIDPAC_CHANNELS: tuple[tuple[int, str, str, str | None, float], ...] = (
    (1, "time", "sec", "t", 1.0),
    (2, "airspeed", "ft/sec", "V", _FT),
    (3, "beta", "deg", "beta", _DEG),
    (4, "alpha", "deg", "alpha", _DEG),
    (5, "p", "deg/sec", "p", _DEG),
    (6, "q", "deg/sec", "q", _DEG),
    (7, "r", "deg/sec", "r", _DEG),
    (8, "phi", "deg", "phi", _DEG),
    (9, "theta", "deg", "theta", _DEG),
    (11, "ax", "g", "ax", G_FT * _FT),
    (12, "ay", "g", "ay", G_FT * _FT),
    (13, "az", "g", "az", G_FT * _FT),
    (14, "elevator", "deg", "de", _DEG),
    (27, "qbar", "lbf/ft2", "qbar", _LBF_FT2),
    (43, "qdot", "deg/sec2", "qdot", _DEG),
    (48, "mass", "slug", None, _SLUG),
    (49, "Ixx", "slug-ft2", None, _SLUGFT2),
    (50, "Iyy", "slug-ft2", None, _SLUGFT2),
    (51, "Izz", "slug-ft2", None, _SLUGFT2),
    (52, "Ixz", "slug-ft2", None, _SLUGFT2),
    (72, "qhat", "", "qstar", 1.0),
    (77, "sarea", "ft2", None, _FT**2),
    (78, "bspan", "ft", None, _FT),
    (79, "cbar", "ft", None, _FT),
)

# channels whose smoothed initial value goes to meta["regressor_origin"]
ORIGIN_CHANNELS = ("alpha", "beta", "V", "p", "q", "r", "phi", "theta", "de", "qstar")
ORIGIN_CUTOFF_HZ = 1.0
ORIGIN_METHOD = (
    "initial value smoothed at 1 Hz (SIDPAC's xsmep: low-pass kernel on samples 2-4, "
    "extrapolated to the first)"
)


def smoothed_first_value(x, dt: float, cutoff_hz: float = 1.0, n_points: int = 3):
    """The initial value of ``x`` (N,) or (N, k), smoothed: SIDPAC's ``xsmep`` estimate.

    A low-pass filter of cutoff f = ``cutoff_hz``, flat to f and rolled off by a cosine to
    f_t = f + pi / (m dt) (m = round(N/2 - 0.1) taps each side), has the impulse response

        h(tau) = (pi / (2 tau)) [sin(w_t tau) + sin(w tau)] / [pi^2 - ((w_t - w) tau)^2],
        h(0) = f + f_t,   (w = 2 pi f, w_t = 2 pi f_t), normalised to h(0) + 2 sum h(k dt) = 1.

    The first sample has no past, so the filter is applied one-sided (future samples, doubled
    weights) at samples 2 .. 1 + ``n_points`` and a straight line fitted to those smoothed values
    (least squares in time) gives the estimate at the first sample; the first sample itself,
    often the noisiest, is not used.
    """
    x = np.asarray(x, dtype=float)
    n = x.shape[0]
    m = int(np.floor(n / 2.0 - 0.1 + 0.5))
    if n < 2 * n_points + 2 or m < 1:
        raise AeroderivError(f"smoothed_first_value: {n} samples are too few")
    if not (cutoff_hz > 0 and dt > 0):
        raise AeroderivError("smoothed_first_value: cutoff and dt must be positive")
    f = float(cutoff_hz)
    ft = f + math.pi / (m * dt)
    w, wt = 2 * math.pi * f, 2 * math.pi * ft
    tau = dt * np.arange(1, m + 1)
    h = (math.pi / (2 * tau)) * (np.sin(wt * tau) + np.sin(w * tau)) / (math.pi**2 - ((wt - w) * tau) ** 2)
    h0 = f + ft
    norm = h0 + 2.0 * h.sum()
    h0, h = h0 / norm, h / norm
    rows = np.arange(1, n_points + 1)  # samples 2 .. 1 + n_points (0-based 1 .. n_points)
    # one-sided smoothing: h0 x_i + 2 sum_k h_k x_(i+k); past the record's end, no weight
    idx = rows[:, None] + np.arange(1, m + 1)[None, :]
    valid = idx < n
    xs = np.where(valid.reshape(valid.shape + (1,) * (x.ndim - 1)), x[np.minimum(idx, n - 1)], 0.0)
    ys = h0 * x[rows] + 2.0 * np.einsum("ik,ik...->i...", h[None, :] * valid, xs)
    A = np.column_stack([np.ones(n_points), dt * rows])
    coef = np.linalg.lstsq(A, ys.reshape(n_points, -1), rcond=None)[0]
    first = coef[0]
    return float(first[0]) if x.ndim == 1 else first


def _label(s) -> tuple[str, str]:
    """'* alpha      (deg)     ' -> ('alpha', 'deg'); '* qhat' -> ('qhat', '')."""
    s = str(s).strip().lstrip("*").strip()
    unit = ""
    if "(" in s and s.endswith(")"):
        s, unit = s[: s.rindex("(")].strip(), s[s.rindex("(") + 1 : -1].strip()
    return s, unit


def read_sidpac(path) -> FlightData:
    """Read a SIDPAC ``.mat`` flight record (``fdata`` + ``varlab``) into a :class:`FlightData`.

    See the module docstring for the channels and the coefficients. Bad input (no such file, not
    a MATLAB file, no ``fdata``/``varlab``, too few columns, a column whose label is not the
    expected channel, a missing (unlabelled) channel, a value that is not finite) raises
    :class:`AeroderivError` naming the file and the channel.
    """
    label = os.fspath(path)
    path = Path(path)
    if path.is_dir():
        raise AeroderivError(f"{label}: is a directory (expected a SIDPAC .mat record)")
    if not path.is_file():
        raise AeroderivError(f"{label}: file not found")
    if path.suffix.lower() != ".mat":
        raise AeroderivError(f"{label}: expected a SIDPAC .mat record (MATLAB file with fdata, varlab)")
    from scipy.io import loadmat

    try:
        d = loadmat(str(path))
    except Exception as e:  # scipy raises several types for a corrupt file
        raise AeroderivError(f"{label}: cannot read as a MATLAB file ({e})") from None
    if "fdata" not in d:
        names = ", ".join(k for k in d if not k.startswith("__")) or "none"
        raise AeroderivError(f"{label}: not a SIDPAC record: no 'fdata' matrix (has {names})")
    fdata = np.asarray(d["fdata"])
    if fdata.ndim != 2 or fdata.shape[0] < 8 or not np.issubdtype(fdata.dtype, np.number):
        raise AeroderivError(f"{label}: 'fdata' must be a numeric samples x channels matrix, got shape {fdata.shape}")
    fdata = fdata.astype(float)
    if "varlab" not in d:
        raise AeroderivError(f"{label}: no 'varlab' (channel labels); cannot check the SIDPAC layout")
    varlab = [str(v) for v in np.ravel(d["varlab"])]
    need = max(col for col, *_ in SIDPAC_CHANNELS)
    if fdata.shape[1] < need or len(varlab) < need:
        raise AeroderivError(
            f"{label}: 'fdata' has {fdata.shape[1]} channels and 'varlab' {len(varlab)} labels; the "
            f"SIDPAC layout needs {need}"
        )
    raw = {}
    for col, name, unit, proj, factor in SIDPAC_CHANNELS:
        got_name, got_unit = _label(varlab[col - 1])
        what = f"{proj or name} (column {col}, {name}" + (f" in {unit})" if unit else ")")
        if not got_name:
            raise AeroderivError(f"{label}: missing channel {what}: the column has no label")
        if got_name.lower() != name.lower() or got_unit != unit:
            raise AeroderivError(
                f"{label}: column {col} is labelled {varlab[col - 1].strip()!r}, expected {name}"
                + (f" ({unit})" if unit else "") + " - not the SIDPAC layout"
            )
        x = fdata[:, col - 1]
        if not np.all(np.isfinite(x)):
            i = int(np.flatnonzero(~np.isfinite(x))[0])
            raise AeroderivError(f"{label}: channel {what} is not finite at row {i + 1}")
        raw[name] = x
    # coefficients in the record's own units (module docstring)
    qbS = raw["qbar"] * raw["sarea"]
    if not np.all(qbS > 0):
        i = int(np.flatnonzero(~(qbS > 0))[0])
        raise AeroderivError(f"{label}: qbar S is not positive at row {i + 1} (channel qbar, column 27)")
    p, r = raw["p"] * _DEG, raw["r"] * _DEG
    CZ = G_FT * raw["mass"] * raw["az"] / qbS
    Cm = (raw["Iyy"] * raw["qdot"] * _DEG + raw["Ixz"] * (p**2 - r**2)
          + (raw["Ixx"] - raw["Izz"]) * p * r) / (qbS * raw["cbar"])
    ch = {proj: raw[name] * factor for _, name, _, proj, factor in SIDPAC_CHANNELS if proj not in (None, "t")}
    ch["CZ"], ch["Cm"] = CZ, Cm
    t = raw["time"]
    if not np.all(np.diff(t) > 0):
        i = int(np.flatnonzero(~(np.diff(t) > 0))[0])
        raise AeroderivError(f"{label}: time (column 1) does not increase at row {i + 2}")
    dt = float(np.median(np.diff(t)))
    facts = {name: raw[name] * factor for _, name, _, proj, factor in SIDPAC_CHANNELS if proj is None}
    aircraft = {
        "name": str(path.stem),
        "mass": float(np.mean(facts["mass"])),
        "S": float(np.mean(facts["sarea"])),
        "span": float(np.mean(facts["bspan"])),
        "cbar": float(np.mean(facts["cbar"])),
        "Ixx": float(np.mean(facts["Ixx"])),
        "Iyy": float(np.mean(facts["Iyy"])),
        "Izz": float(np.mean(facts["Izz"])),
        "Ixz": float(np.mean(facts["Ixz"])),
    }
    for k in ("mass", "S", "span", "cbar", "Ixx", "Iyy", "Izz"):
        if not aircraft[k] > 0:
            raise AeroderivError(f"{label}: {k} is not positive (the SIDPAC layout's geometry and mass columns)")
    aircraft["moment_ref_length"] = aircraft["span"]
    origin = {c: smoothed_first_value(ch[c], dt, ORIGIN_CUTOFF_HZ) for c in ORIGIN_CHANNELS}
    meta = {
        "aircraft_name": str(path.stem),
        "kind": "corrected",
        "biases": None,
        "flow_at": "cg",
        "aircraft": aircraft,
        "mass_range_kg": [float(facts["mass"].min()), float(facts["mass"].max())],
        "regressor_origin": origin,
        "regressor_origin_method": ORIGIN_METHOD,
        "coefficients": "CZ = g m az / (qbar S), Cm = [Iyy qdot + Ixz (p^2 - r^2) + (Ixx - Izz) p r] "
                        "/ (qbar S cbar), per sample, qbar as stored; qstar as stored (qhat)",
        "sources": [{"path": label, "sha256": sha256_file(path), "rows": int(fdata.shape[0]),
                     "layout": "SIDPAC fdata/varlab"}],
    }
    return FlightData(t, ch, tuple(segments_from_time(t)), meta, name=path.stem)
