"""Manoeuvre generators: control deflections (from trim) of the paper's flight-test inputs.

A :class:`Manoeuvre` holds absolute sample times and the control deflections relative to the trim
values, da, de, dr (rad), plus an optional thrust change per engine (N, relative to the trim
thrust). Each input is a sequence of plateaus joined by linear ramps of duration ``rise``
centred on the switching times (``rise=0``: ideal steps); a plateau of duration d lasts from one
switching time to the next.

Defaults were measured on the ATTAS records the paper uses (the fAttas* files of the ATTAS data
set, ``$AERODERIV_ATTAS_DIR``):

* fAttasElv1: elevator multistep starting at 5.7 s, steps of about 2.3 deg (first step nose-up,
  negative de) lasting 2, 2, 1, 1 s, ramps of about 0.25 s. The generator gives the 3-2-1-1
  form of the paper's input (unit 1 s, 7 s in all);
* fAttasAil1: bank-to-bank aileron input at 5.7 s, +11 deg for 1.15 s, -11 deg for 2.3 s, +11 deg
  for 1.15 s (measured 10.5, -12.0, 11.3 deg and 1.2, 2.3, 1.0 s), ramps of about 0.2 s;
* fAttasRud1: rudder doublet at 6.1 s, -3.5 deg for 0.95 s, 0.5 s at trim, +3.5 deg for 0.95 s
  (measured -3.65 / +3.3 deg), rudder rate limited to ramps of about 0.4 s.

:func:`paper_sequence` strings the three together as the paper's 85 s record: Elv 25 s, Ail 30 s,
Rud 30 s, starting at 0, 50.08 and 110.16 s like the records (time jumps between segments).
:func:`stall_approach` is a quasi-steady stall approach (slow elevator pull beyond the stall and
back, elevator doublets at several angles of attack on both strokes), for a hidden flow
separation (:mod:`._separation`).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from .._errors import AeroderivError

__all__ = [
    "Manoeuvre",
    "step_sequence",
    "multistep",
    "multistep_3211",
    "bank_to_bank",
    "bank_to_bank_series",
    "rudder_doublet",
    "paper_sequence",
    "stall_approach",
    "MANOEUVRES",
    "manoeuvres_by_name",
]

_CONTROL_INDEX = {"da": 0, "de": 1, "dr": 2}


class Manoeuvre(NamedTuple):
    """One segment: ``t`` (n,) absolute times, s; ``controls`` (n, 3) da, de, dr from trim, rad;
    ``thrust`` (n, 2) left/right engine thrust change from trim, N."""

    name: str
    t: np.ndarray
    controls: np.ndarray
    thrust: np.ndarray

    @property
    def n_samples(self) -> int:
        return int(self.t.shape[0])


def _time(duration: float, dt: float, t0: float) -> np.ndarray:
    if not (np.isfinite(duration) and duration > 0):
        raise AeroderivError(f"manoeuvre duration must be positive, got {duration!r}")
    if not (np.isfinite(dt) and dt > 0):
        raise AeroderivError(f"manoeuvre dt must be positive, got {dt!r}")
    n = int(round(duration / dt)) + 1
    return t0 + dt * np.arange(n)


def step_sequence(tau, switch_times: Sequence[float], levels: Sequence[float], rise: float = 0.0):
    """Piecewise-linear signal of local time ``tau``: 0 before ``switch_times[0]``, then
    ``levels[i]`` after ``switch_times[i]``, each change a linear ramp of duration ``rise``
    centred on its switching time (an ideal step at ``tau >= switch`` when ``rise`` is 0)."""
    tau = np.asarray(tau, float)
    if len(switch_times) != len(levels):
        raise AeroderivError("step_sequence: one level per switching time")
    if rise < 0:
        raise AeroderivError(f"rise time must be >= 0, got {rise!r}")
    out = np.zeros_like(tau)
    prev = 0.0
    for s, lv in zip(switch_times, levels):
        if rise > 0:
            w = np.clip((tau - s) / rise + 0.5, 0.0, 1.0)
        else:
            w = (tau >= s).astype(float)
        out = out + (lv - prev) * w
        prev = lv
    return out


def multistep(widths: Sequence[float], *, channel: str = "de", amplitude: float = np.deg2rad(-2.3),
              unit: float = 1.0, start: float = 5.7, rise: float = 0.25, duration: float = 25.0,
              dt: float = 0.04, t0: float = 0.0, name: str | None = None) -> Manoeuvre:
    """Alternating plateaus +A, -A, +A ... of durations ``widths`` * ``unit`` from ``start``."""
    if channel not in _CONTROL_INDEX:
        raise AeroderivError(f"manoeuvre channel {channel!r} must be one of da, de, dr")
    t = _time(duration, dt, t0)
    switches = [start]
    levels = []
    sign = 1.0
    for w in widths:
        if not w > 0:
            raise AeroderivError(f"multistep widths must be positive, got {tuple(widths)}")
        levels.append(sign * amplitude)
        switches.append(switches[-1] + w * unit)
        sign = -sign
    levels.append(0.0)
    controls = np.zeros((t.size, 3))
    controls[:, _CONTROL_INDEX[channel]] = step_sequence(t - t0, switches, levels, rise)
    label = name or "-".join(f"{w:g}" for w in widths) + f" {channel}"
    return Manoeuvre(label, t, controls, np.zeros((t.size, 2)))


def multistep_3211(*, amplitude: float = np.deg2rad(-2.3), unit: float = 1.0, start: float = 5.7,
                   rise: float = 0.25, duration: float = 25.0, dt: float = 0.04, t0: float = 0.0,
                   channel: str = "de") -> Manoeuvre:
    """Elevator 3-2-1-1 multistep: +A for 3 units, -A for 2, +A for 1, -A for 1 (A may be < 0)."""
    return multistep((3, 2, 1, 1), channel=channel, amplitude=amplitude, unit=unit, start=start,
                     rise=rise, duration=duration, dt=dt, t0=t0, name="elv")


def bank_to_bank(*, amplitude: float = np.deg2rad(11.0), unit: float = 1.15, start: float = 5.7,
                 rise: float = 0.2, duration: float = 30.0, dt: float = 0.04, t0: float = 0.0
                 ) -> Manoeuvre:
    """Aileron bank-to-bank: +A for one unit, -A for two, +A for one (rolls to one side, through
    to the other and back)."""
    return multistep((1, 2, 1), channel="da", amplitude=amplitude, unit=unit, start=start,
                     rise=rise, duration=duration, dt=dt, t0=t0, name="ail")


def bank_to_bank_series(amplitudes: Sequence[float] = tuple(np.deg2rad((4.0, 7.0, 10.0))), *,
                        unit: float = 1.15, start: float = 3.0, pause: float = 6.0,
                        rise: float = 0.2, duration: float | None = None, dt: float = 0.04,
                        t0: float = 0.0, channel: str = "da", name: str = "ail_series"
                        ) -> Manoeuvre:
    """Bank-to-bank inputs at several amplitudes in one segment: for each amplitude A in turn,
    +A for one unit, -A for two, +A for one, then ``pause`` s at trim before the next.

    A power or a slope break of a control can only be told from its linear term where the
    control is held at several amplitudes (at one amplitude da^3 is, plateau by plateau, a
    multiple of da); each amplitude here gives plateaus of 4 units in all (2 at +A, 2 at -A).
    ``duration`` defaults to the inputs plus one more ``pause``.
    """
    if channel not in _CONTROL_INDEX:
        raise AeroderivError(f"manoeuvre channel {channel!r} must be one of da, de, dr")
    amps = [float(a) for a in amplitudes]
    if not amps or not all(np.isfinite(a) and a != 0 for a in amps):
        raise AeroderivError(f"bank_to_bank_series: amplitudes must be finite and non-zero, "
                             f"got {tuple(amplitudes)!r}")
    if not (unit > 0 and pause >= 0 and start >= 0):
        raise AeroderivError(f"bank_to_bank_series: unit must be > 0, pause and start >= 0, got "
                             f"{unit!r}, {pause!r}, {start!r}")
    switches, levels = [], []
    s = start
    for a in amps:
        switches += [s, s + unit, s + 3 * unit, s + 4 * unit]
        levels += [a, -a, a, 0.0]
        s += 4 * unit + pause
    if duration is None:
        duration = s
    t = _time(duration, dt, t0)
    controls = np.zeros((t.size, 3))
    controls[:, _CONTROL_INDEX[channel]] = step_sequence(t - t0, switches, levels, rise)
    return Manoeuvre(name, t, controls, np.zeros((t.size, 2)))


def rudder_doublet(*, amplitude: float = np.deg2rad(-3.5), width: float = 0.95, gap: float = 0.5,
                   start: float = 6.1, rise: float = 0.4, duration: float = 30.0, dt: float = 0.04,
                   t0: float = 0.0) -> Manoeuvre:
    """Rudder doublet: +A for ``width``, trim for ``gap``, -A for ``width`` (A may be < 0)."""
    if width <= 0 or gap < 0:
        raise AeroderivError(f"rudder doublet: width must be > 0 and gap >= 0, got {width}, {gap}")
    t = _time(duration, dt, t0)
    switches = [start, start + width, start + width + gap, start + 2 * width + gap]
    levels = [amplitude, 0.0, -amplitude, 0.0]
    if gap == 0:
        switches, levels = [start, start + width, start + 2 * width], [amplitude, -amplitude, 0.0]
    controls = np.zeros((t.size, 3))
    controls[:, 2] = step_sequence(t - t0, switches, levels, rise)
    return Manoeuvre("rud", t, controls, np.zeros((t.size, 2)))


def stall_approach(*, peak: float = np.deg2rad(-10.0), levels: Sequence[float] = (0.45, 0.75,
                   1.0), rate: float = np.deg2rad(0.55), pause: float = 4.0,
                   doublet: float = np.deg2rad(1.0), width: float = 0.8, hold: float = 0.0,
                   thrust: float = -8000.0, start: float = 3.0, tail: float = 6.0,
                   rise: float = 0.2, dt: float = 0.04, t0: float = 0.0, name: str = "stall"
                   ) -> Manoeuvre:
    """A quasi-steady stall approach: the elevator pulled slowly to ``peak`` (from trim, rad;
    negative = nose-up) and released at the same ``rate`` (rad/s), so that alpha sweeps slowly
    to beyond the stall and back; at each fraction of ``levels`` of the peak, on the way up
    and again on the way down, the ramp pauses for ``pause`` s while an elevator doublet
    (``doublet`` rad, ``width`` s each way, nose-up first) is flown; ``hold`` s at the peak.

    ``thrust`` (N per engine, from trim) is set while the elevator is pulled and removed as it
    is released (each change a ramp as long as the pull to the first level, 1-10 s), so that
    the airspeed bleeds off on the up-stroke as in a stall approach. Fly it from a trim at low
    speed: the ATTAS twin at V = 90 m/s trims at alpha 7.4 deg, and the defaults (65 s) take
    alpha to about 19.5 deg and back to 7 deg (with a Kirchhoff separation at 16 deg: the
    tests' hidden stall). ``tail`` s at trim elevator end the segment; ``rise``: the doublets'
    ramps.
    """
    lv = [float(f) for f in levels]
    if not lv or any(not (0 < f <= 1) for f in lv) or lv != sorted(lv):
        raise AeroderivError(f"stall_approach: levels must increase in (0, 1], got {tuple(levels)}")
    if not (np.isfinite(peak) and peak != 0 and rate > 0 and pause >= 0 and hold >= 0
            and width > 0 and start >= 0 and tail >= 0):
        raise AeroderivError("stall_approach: peak must be non-zero, rate and width > 0, pause, "
                             "hold, start and tail >= 0")
    if lv[-1] != 1.0:
        lv.append(1.0)
    # knots (time, elevator) of the slow ramp with its plateaus, and the doublet starts
    t, level = start, 0.0
    knots, doublets = [(0.0, 0.0), (t, 0.0)], []

    def go(to):
        nonlocal t, level
        t += abs(to - level) * abs(peak) / rate
        level = to
        knots.append((t, level * peak))

    def plateau(duration, with_doublet):
        nonlocal t
        if with_doublet:
            doublets.append(t + 0.5 * (duration - 2 * width))
        t += duration
        knots.append((t, level * peak))

    for f in lv:  # up-stroke
        go(f)
        plateau(pause if f < 1.0 else pause + hold, True)
    t_top = t
    for f in reversed(lv[:-1]):  # down-stroke
        go(f)
        plateau(pause, True)
    go(0.0)
    t_end = t + tail
    tt = _time(t_end, dt, t0)
    tau = tt - t0
    kt, kv = zip(*knots)
    de = np.interp(tau, kt, kv)
    sw, lvls = [], []
    sign = np.sign(peak)
    for d0 in doublets:
        sw += [d0, d0 + width, d0 + 2 * width]
        lvls += [sign * doublet, -sign * doublet, 0.0]
    de = de + step_sequence(tau, sw, lvls, rise)
    controls = np.zeros((tt.size, 3))
    controls[:, 1] = de
    # thrust set while pulling, removed while releasing
    t_up = knots[2][0] if len(knots) > 2 else start
    ramp = float(np.clip(t_up - start, 1.0, 10.0))
    th = step_sequence(tau, [start + 0.5 * ramp, t_top + 0.5 * ramp], [thrust, 0.0], ramp)
    return Manoeuvre(name, tt, controls, np.column_stack([th, th]))


# the paper's record: Elv1 0-25 s, Ail1 50.08-80.08 s, Rud1 110.16-140.16 s
_PAPER_T0 = {"elv": 0.0, "ail": 50.08, "rud": 110.16}
_GAP = 25.08  # s between segments when not at the paper's times
MANOEUVRES = {"elv": multistep_3211, "ail": bank_to_bank, "rud": rudder_doublet,
              "stall": stall_approach}


def manoeuvres_by_name(names: Sequence[str], *, dt: float = 0.04) -> tuple[Manoeuvre, ...]:
    """Default manoeuvres by short name (elv, ail, rud, stall: :func:`stall_approach`).

    Names in the paper's order (a subsequence of elv, ail, rud) start at the records' times
    (0, 50.08, 110.16 s); any other order starts each one 25.08 s after the previous one ends.
    """
    names = list(names)
    if not names:
        raise AeroderivError("no manoeuvres given (choose from elv, ail, rud)")
    for n in names:
        if n not in MANOEUVRES:
            raise AeroderivError(f"unknown manoeuvre {n!r} (choose from {', '.join(MANOEUVRES)})")
    order = list(MANOEUVRES)
    idx = [order.index(n) for n in names]
    paper_order = (all(n in _PAPER_T0 for n in names)
                   and all(a < b for a, b in zip(idx[:-1], idx[1:])))
    out = []
    t0 = 0.0
    for n in names:
        m = MANOEUVRES[n](dt=dt, t0=_PAPER_T0[n] if paper_order else t0)
        out.append(m)
        t0 = float(m.t[-1]) + _GAP
    return tuple(out)


def paper_sequence(*, dt: float = 0.04) -> tuple[Manoeuvre, ...]:
    """Elevator 3-2-1-1 (25 s), bank-to-bank (30 s), rudder doublet (30 s): 2128 samples at
    dt = 0.04 s, each segment flown from trim."""
    return manoeuvres_by_name(("elv", "ail", "rud"), dt=dt)
