"""The hidden-effect suite: simulated flights with one hidden aerodynamic term, and a clean one.

Each flight is the ATTAS twin (:func:`aeroderiv_jax.sim.simulate_flight`, noise-free CG
channels) flying manoeuvres chosen so that the effect can be seen at all:

* a power or a break of a control needs that control at more than one amplitude (at a single
  amplitude da^3 is, plateau by plateau, a multiple of da): bank-to-bank inputs at 11 and 5.5
  deg;
* a cross term needs both channels to vary together: rudder doublets and aileron inputs flown
  while an elevator step holds the angle of attack about 3 deg above and 2 deg below trim;
* a power of sideslip needs large sideslip: a rudder doublet of 7 deg.

Measurement noise is added to the coefficients afterwards (:func:`aeroderiv_jax.sim.
add_coefficient_noise`): a fraction of each coefficient's standard deviation, white or
first-order low-pass (time constant tau). The clean control flies the same manoeuvres with the
same (static) term at value 0, so it reuses the compiled simulation.

The effect values were chosen so that each term's part orthogonal to the baseline regressors
is 10-21% of the coefficient's standard deviation on these manoeuvres (the break: the aileron
effectiveness falls by 52% beyond 5 deg).
"""

from __future__ import annotations

import math

import numpy as np

from .._errors import AeroderivError

__all__ = ["EFFECTS", "suite_manoeuvres", "suite_flight", "add_noise", "NOISE_CONDITIONS",
           "FORM_EFFECTS", "FORM_NOISE", "form_manoeuvres", "form_flight"]

_D = math.pi / 180

#: name -> the hidden term (simulator format) and what the workflow must name
EFFECTS = {
    "Cl_beta_alpha": {"coefficient": "Cl", "kind": "term", "factors": {"beta": 1, "alpha": 1},
                      "value": -2.0, "what": "a derivative that varies with angle of attack"},
    "Cn_beta^3": {"coefficient": "Cn", "kind": "term", "factors": {"beta": 3}, "value": 10.0,
                  "what": "a power of sideslip"},
    "Cl_da_break": {"coefficient": "Cl", "kind": "break", "factors": {"da": 1},
                    "knot": {"da": 5.0 * _D}, "value": 0.1,
                    "what": "a control effectiveness that falls beyond a deflection"},
    "Cn_p_alpha": {"coefficient": "Cn", "kind": "term", "factors": {"pstar": 1, "alpha": 1},
                   "value": -10.0, "what": "a coupling through a rate"},
    "CL_alpha^2": {"coefficient": "CL", "kind": "term", "factors": {"alpha": 2}, "value": -20.0,
                   "what": "a lift curve that bends (longitudinal)"},
}

#: (fraction of each coefficient's std, low-pass time constant s)
NOISE_CONDITIONS = ((0.02, 0.0), (0.05, 0.0), (0.02, 0.5), (0.05, 0.5))


def _segment(name, t0, duration, dt, inputs):
    from ..sim._manoeuvres import Manoeuvre, step_sequence

    n = int(round(duration / dt)) + 1
    t = t0 + dt * np.arange(n)
    tau = t - t0
    controls = np.zeros((n, 3))
    for ch, (switches, levels, rise) in inputs.items():
        controls[:, {"da": 0, "de": 1, "dr": 2}[ch]] += step_sequence(tau, switches, levels, rise)
    return Manoeuvre(name, t, controls, np.zeros((n, 2)))


def suite_manoeuvres(size: str = "full", dt: float = 0.04) -> tuple:
    """The suite's segments (module docstring). ``size="small"``: the two combined segments
    and the two-amplitude aileron input only (for the test suite)."""
    from ..sim import bank_to_bank, multistep_3211, rudder_doublet

    if size not in ("full", "small"):
        raise AeroderivError(f"suite size {size!r}: expected 'full' or 'small'")
    ail2 = {"da": ([3.0, 4.15, 6.45, 7.6, 12.0, 13.15, 15.45, 16.6],
                   [11 * _D, -11 * _D, 11 * _D, 0.0, 5.5 * _D, -5.5 * _D, 5.5 * _D, 0.0], 0.2)}

    def combined(d_de, name, t0):
        return _segment(name, t0, 20.0, dt, {
            "de": ([2.0, 14.0], [d_de, 0.0], 1.0),
            "dr": ([4.0, 5.0, 5.5, 6.5], [-5 * _D, 0.0, 5 * _D, 0.0], 0.4),
            "da": ([8.5, 9.65, 11.95, 13.1], [8 * _D, -8 * _D, 8 * _D, 0.0], 0.2),
        })

    segs = []
    t0 = 0.0

    def add(m):
        nonlocal t0
        segs.append(m)
        t0 = float(m.t[-1]) + 10.0

    if size == "full":
        add(multistep_3211(dt=dt, t0=t0, duration=20.0))
        add(bank_to_bank(dt=dt, t0=t0, duration=20.0))
    add(_segment("ail2", t0, 22.0, dt, ail2))
    if size == "full":
        add(rudder_doublet(dt=dt, t0=t0, duration=20.0, amplitude=-7 * _D))
    add(combined(-2.0 * _D, "up", t0))
    add(combined(1.5 * _D, "down", t0))
    return tuple(segs)


def suite_flight(effect: str | None, *, size: str = "full", structure: str | None = None):
    """A noise-free simulated flight with the hidden ``effect`` (a key of :data:`EFFECTS`, or
    None for the clean control). ``structure``: for the clean control, the effect whose term is
    added at value 0 (same compiled simulation); default the first effect."""
    from ..sim import simulate_flight

    if effect is not None and effect not in EFFECTS:
        raise AeroderivError(f"unknown effect {effect!r} (choose from {', '.join(EFFECTS)})")
    key = effect or structure or next(iter(EFFECTS))
    spec = {k: v for k, v in EFFECTS[key].items() if k != "what"}
    if effect is None:
        spec["value"] = 0.0
    f = simulate_flight(noise=None, manoeuvres=suite_manoeuvres(size), extra_terms=[spec],
                        name=f"suite-{effect or 'clean'}")
    f.meta["hidden_effect"] = effect
    return f


def add_noise(flight, fraction: float, tau: float, seed: int = 0,
              names=("CY", "Cl", "Cn", "CL", "Cm")):
    """The flight with coefficient noise (fraction of each std, low-pass ``tau`` s)."""
    from ..sim import add_coefficient_noise

    return add_coefficient_noise(flight, fraction, seed=seed, tau=tau, names=names)


# --- the form grid: power or break of a control flown at three amplitudes -------------------

_CL_DA = -0.1928  # the twin's aileron effectiveness Cl_da (Table 2, EEM)


def _break(knot_deg, change):
    """Cl_da changes by ``change`` (a fraction of its magnitude) beyond |da| = knot_deg."""
    return {"coefficient": "Cl", "kind": "break", "factors": {"da": 1},
            "knot": {"da": knot_deg * _D}, "value": _CL_DA * change,
            "what": f"aileron effectiveness {100 * change:+.0f}% beyond {knot_deg:g} deg"}


#: name -> hidden term of the form grid; every one is a term of da in Cl, flown at |da| = 4, 7
#: and 10 deg from trim (trim da = 0.27 deg) by :func:`form_manoeuvres`
FORM_EFFECTS = {
    "break 2.5 deg -50%": _break(2.5, -0.5),   # below the smallest amplitude
    "break 4.5 deg -80%": _break(4.5, -0.8),   # near the smallest amplitude
    "break 5.7 deg -60%": _break(5.7, -0.6),   # between amplitudes (the reported case)
    "break 5.7 deg -30%": _break(5.7, -0.3),
    "break 5.0 deg +40%": _break(5.0, 0.4),    # an increase
    "break 6.8 deg -80%": _break(6.8, -0.8),   # near an amplitude
    "break 8.5 deg -60%": _break(8.5, -0.6),   # beyond the largest but one
    "break 8.5 deg -30%": _break(8.5, -0.3),
    "cube -1.5": {"coefficient": "Cl", "kind": "term", "factors": {"da": 3}, "value": -1.5,
                  "what": "a smooth fall of the aileron effectiveness"},
    "cube +3": {"coefficient": "Cl", "kind": "term", "factors": {"da": 3}, "value": 3.0,
                "what": "a smooth rise of the aileron effectiveness"},
    "square +0.1": {"coefficient": "Cl", "kind": "term", "factors": {"da": 2}, "value": 0.1,
                    "what": "an asymmetric aileron"},
    "square -0.3": {"coefficient": "Cl", "kind": "term", "factors": {"da": 2}, "value": -0.3,
                    "what": "an asymmetric aileron"},
}

#: (fraction of each coefficient's std, low-pass time constant s) of the form grid
FORM_NOISE = ((0.05, 0.0), (0.05, 0.5))


def form_manoeuvres(dt: float = 0.04) -> tuple:
    """The form grid's flight (and the reported case's): elevator 3-2-1-1s and rudder doublets
    throughout (three of each, 25 s), and in the middle one bank-to-bank series at 4, 7 and
    10 deg (:func:`aeroderiv_jax.sim._manoeuvres.bank_to_bank_series`): 4627 samples, 7
    segments, |da| >= 5.7 deg on 4% of them (so the 95% quantile of |da| is 4.3 deg)."""
    from ..sim import multistep_3211, rudder_doublet
    from ..sim._manoeuvres import bank_to_bank_series

    segs = []
    t0 = 0.0
    for k, (de, dr) in enumerate(((-2.3, -3.5), (2.0, 5.0), (-1.5, -4.0))):
        segs.append(multistep_3211(dt=dt, t0=t0, duration=25.0, amplitude=de * _D))
        t0 = float(segs[-1].t[-1]) + 10.0
        if k == 1:
            segs.append(bank_to_bank_series((4 * _D, 7 * _D, 10 * _D), dt=dt, t0=t0))
            t0 = float(segs[-1].t[-1]) + 10.0
        segs.append(rudder_doublet(dt=dt, t0=t0, duration=25.0, amplitude=dr * _D))
        t0 = float(segs[-1].t[-1]) + 10.0
    return tuple(segs)


def form_flight(effect: str | None, *, structure: str | None = None):
    """A noise-free flight of :func:`form_manoeuvres` with the hidden ``effect`` (a key of
    :data:`FORM_EFFECTS`, or None for the clean control: the term of ``structure``, default
    the first, at value 0)."""
    from ..sim import simulate_flight

    if effect is not None and effect not in FORM_EFFECTS:
        raise AeroderivError(f"unknown form effect {effect!r} (choose from {', '.join(FORM_EFFECTS)})")
    key = effect or structure or next(iter(FORM_EFFECTS))
    spec = {k: v for k, v in FORM_EFFECTS[key].items() if k != "what"}
    if effect is None:
        spec["value"] = 0.0
    f = simulate_flight(noise=None, manoeuvres=form_manoeuvres(), extra_terms=[spec],
                        name=f"form-{(effect or 'clean').replace(' ', '_')}")
    f.meta["hidden_effect"] = effect
    return f
