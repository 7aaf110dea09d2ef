"""The test cases' data, built straight from the record files.

Channels as recorded (1-based numbers of the data's README), degrees converted to radians where
the record is in degrees; no bias removal, no transfer to the CG, no smoothing (the models'
biases absorb the offsets). Each record file is one segment.
"""

from __future__ import annotations

import os
from collections.abc import Sequence

import numpy as np

from .._errors import AeroderivError
from ..flight import read_matrix
from ._model import OemData, check_finite_channels, oem_data, segments_data
from ._models import HFB320_INPUTS as _HFB320_INPUTS
from ._models import HFB320_OUTPUTS as _HFB320_OUTPUTS

__all__ = ["tc01_data", "tc03_data", "tc11_data", "tc04_data", "hfb320_data", "HFB320_X0"]

_D2R = np.pi / 180.0
#: the HFB-320 case's fixed initial state (V, alpha, theta, q)
HFB320_X0 = (106.023, 0.111685, 0.104887, -3.32659e-3)


def _matrix(path, min_channels: int) -> np.ndarray:
    m = read_matrix(path)
    if m.shape[1] < min_channels:
        raise AeroderivError(
            f"{os.fspath(path)}: {m.shape[1]} channels, the case needs at least {min_channels}"
        )
    if m.shape[0] < 2:
        raise AeroderivError(f"{os.fspath(path)}: fewer than two samples")
    return m


def _dt(m: np.ndarray, path) -> float:
    dt = float(np.median(np.diff(m[:, 0])))
    if not dt > 0:
        raise AeroderivError(f"{os.fspath(path)}: time column (channel 1) does not increase")
    return dt


def _paths(paths) -> list:
    return [paths] if isinstance(paths, (str, os.PathLike)) else list(paths)


def _ch(m, k):
    return m[:, k - 1]


def _lateral_io(m):
    u = np.column_stack([(_ch(m, 29) - _ch(m, 28)) * 0.5 * _D2R, _ch(m, 30) * _D2R,
                         _ch(m, 14) * _D2R])
    return u


def _segments(paths, build, x0):
    zs, us, x0s, ts, dts = [], [], [], [], []
    for path in _paths(paths):
        m = _matrix(path, 30)
        z, u = build(m)
        zs.append(z)
        us.append(u)
        x0s.append(x0(z))
        ts.append(m[:, 0])
        dts.append(_dt(m, path))
    if not zs:
        raise AeroderivError("no record files given")
    if max(dts) - min(dts) > 1e-6 * max(dts):
        raise AeroderivError(f"records have different sample times {sorted(set(dts))}")
    return oem_data(zs, us, dts[0], x0s, ts)


def tc01_data(paths: str | os.PathLike | Sequence) -> OemData:
    """:func:`~aeroderiv_jax.oem.lateral`'s data (TC01) from ATTAS records, e.g. fAttasAilRud1.asc.

    Outputs pdot = ch17, rdot = ch19 (deg/s^2 -> rad/s^2), ay = ch3 (m/s^2), p = ch7, r = ch9
    (deg/s -> rad/s); inputs da = (ch29 - ch28)/2, dr = ch30, beta = ch14 (deg -> rad).
    x0 = 0 in every segment.
    """
    def build(m):
        z = np.column_stack([_ch(m, 17) * _D2R, _ch(m, 19) * _D2R, _ch(m, 3),
                             _ch(m, 7) * _D2R, _ch(m, 9) * _D2R])
        return z, _lateral_io(m)

    return _segments(paths, build, lambda z: np.zeros(2))


def tc03_data(paths: str | os.PathLike | Sequence) -> OemData:
    """:func:`~aeroderiv_jax.oem.lateral_pr`'s data (TC03): outputs p = ch7, r = ch9 (rad/s),
    inputs as :func:`tc01_data`; x0 = each segment's first measured p, r."""
    def build(m):
        return np.column_stack([_ch(m, 7) * _D2R, _ch(m, 9) * _D2R]), _lateral_io(m)

    return _segments(paths, build, lambda z: z[0, :2].copy())


def tc11_data(paths: str | os.PathLike | Sequence) -> OemData:
    """:func:`~aeroderiv_jax.oem.short_period`'s data (TC11): outputs alpha = ch13 (noseboom),
    q = ch8; input de = ch22 (deg -> rad); x0 = each segment's own first measured sample."""
    def build(m):
        z = np.column_stack([_ch(m, 13) * _D2R, _ch(m, 8) * _D2R])
        return z, (_ch(m, 22) * _D2R)[:, None]

    return _segments(paths, build, lambda z: z[0, :2].copy())


def tc04_data(path: str | os.PathLike) -> OemData:
    """:func:`~aeroderiv_jax.oem.hfb320_longitudinal`'s data (TC04) from hfb320_1_10.asc (SI).

    Outputs V, alpha, theta, q, qdot, ax, az = columns 5-11; inputs de = column 2, thrust =
    column 4; x0 = :data:`HFB320_X0` (fixed).
    """
    m = _matrix(path, 11)
    z = m[:, 4:11].copy()
    u = np.column_stack([_ch(m, 2), _ch(m, 4)])
    return oem_data(z, u, _dt(m, path), np.asarray(HFB320_X0), [m[:, 0]])


def hfb320_data(flight, *, segments=None) -> OemData:
    """:func:`tc04_data`'s layout from a :class:`~aeroderiv_jax.flight.FlightData` with the
    HFB-320's longitudinal channels in SI units (``aeroderiv data hfb320``'s CSV, read by
    :func:`~aeroderiv_jax.flight.read_csv`): outputs V, alpha, theta, q, qdot, ax, az; inputs
    de, thrust. One segment per manoeuvre of the flight (``segments``: their indices, default
    all); x0 = each segment's first measured V, alpha, theta, q (:func:`tc04_data` holds
    FVSysID's fixed start :data:`HFB320_X0` instead)."""
    name = getattr(flight, "name", "flight")
    missing = [c for c in _HFB320_OUTPUTS + _HFB320_INPUTS if c not in flight]
    if missing:
        raise AeroderivError(f"{name}: the HFB-320 longitudinal equations need channel(s) "
                             f"{', '.join(missing)} (aeroderiv data hfb320 writes them)")
    ch = {c: np.asarray(flight[c], float) for c in _HFB320_OUTPUTS + _HFB320_INPUTS}
    check_finite_channels(ch, name)
    return segments_data(flight, ch, _HFB320_OUTPUTS, _HFB320_INPUTS, 4, segments, name)
