"""The ATTAS twin's derivatives against the equation-error method, in the project's normalisation.

p* = p b/(2V), q* = q cbar/(2V), r* = r b/(2V) (b the full span), Cl, Cn on the lateral reference
length, Cm on cbar: the twin's model (sim) and the regressors computed from flight data (flight)
must use the same definitions, and the twin's numbers must be what the project's EEM finds on the
paper's records.
"""

import numpy as np
import pytest

from aeroderiv_jax import ATTAS
from aeroderiv_jax.eem import eem, eem_longitudinal, eem_table
from aeroderiv_jax.flight import coefficients_from_raw
from aeroderiv_jax.sim import ATTAS_DERIVATIVES, attas_aero, simulate_flight, trim

EPS = float(np.finfo(np.float64).eps)


def _half_unit(value: float) -> float:
    """Half a unit of the last digit the twin's value is written with (-1.0483 -> 5e-5)."""
    text = repr(float(value))
    assert "e" not in text, text
    decimals = len(text.partition(".")[2])
    return 0.5 * 10.0 ** (-decimals)


@pytest.fixture(scope="module")
def paper_eem(attas_path):
    from aeroderiv_jax.flight import load_paper_flight

    f = load_paper_flight(attas_path)
    return eem_table([eem(f)] + eem_longitudinal(f))["EEM"]


def test_every_twin_derivative_is_the_eem_fit_on_the_papers_records(paper_eem):
    """Each twin derivative lies within 3 standard errors (white bound) of the project's EEM fit on
    the paper's records, plus half a unit of the digit it is written to (the lateral values are
    Table 2's four-decimal print). A normalisation slip (q cbar/V for q* = q cbar/(2V)) moves
    Cm_q by a factor of 2, seven standard errors."""
    assert set(ATTAS_DERIVATIVES) == set(paper_eem)
    off = {}
    for key, value in ATTAS_DERIVATIVES.items():
        fit = paper_eem[key]
        tol = 3.0 * fit["std"] + _half_unit(value)
        if not abs(value - fit["avg"]) <= tol:
            off[key] = (value, fit["avg"], fit["std"])
    assert not off, f"twin value, EEM fit, standard error: {off}"
    # the pitch damping in particular, referred to q* = q cbar/(2V)
    assert paper_eem["Cm_q"]["avg"] == pytest.approx(-11.67, abs=0.01)
    assert ATTAS_DERIVATIVES["Cm_q"] == pytest.approx(paper_eem["Cm_q"]["avg"], abs=0.01)


@pytest.fixture(scope="module")
def clean_twin():
    return simulate_flight(ATTAS, seed=0, noise=None)


def test_twin_rates_follow_the_projects_normalisation(clean_twin):
    """The twin's nondimensional rates are p b/(2V), q cbar/(2V), r b/(2V) of its true rates."""
    fd = clean_twin
    V = fd["V"]
    for ch, rate, length in (("pstar", "p_true", ATTAS.span), ("qstar", "q_true", ATTAS.cbar),
                             ("rstar", "r_true", ATTAS.span)):
        ref = fd[rate] * length / (2.0 * V)
        np.testing.assert_allclose(fd[ch], ref, rtol=0, atol=4 * EPS * np.abs(ref).max(), err_msg=ch)


@pytest.mark.slow
def test_eem_on_the_exact_twin_recovers_its_own_coefficients(clean_twin):
    """The project's EEM on the noise-free twin's exact CG channels, with q* recomputed from the
    true rate as q cbar/(2V) (aircraft.py's definition, not the simulator's channel), returns the
    twin's coefficients to rounding: lateral fits on the aileron and rudder segments, the
    longitudinal ones on the elevator segment."""
    fd = clean_twin
    fd = fd.with_channels(**{
        "pstar": fd["p_true"] * ATTAS.span / (2 * fd["V"]),
        "qstar": fd["q_true"] * ATTAS.cbar / (2 * fd["V"]),
        "rstar": fd["r_true"] * ATTAS.span / (2 * fd["V"]),
        "da": fd["da_true"], "de": fd["de_true"], "dr": fd["dr_true"],
    })
    lat, lon = fd.select(slice(fd.segments[1], None)), fd.select(slice(0, fd.segments[1]))
    tab = eem_table([eem(lat)] + eem_longitudinal(lon))["EEM"]
    for key, value in ATTAS_DERIVATIVES.items():
        # exact data: rounding of a least-squares solve with condition numbers below ~1e3
        assert abs(tab[key]["avg"] - value) <= 1e5 * EPS * max(1.0, abs(value)), (key, tab[key]["avg"], value)


@pytest.mark.slow
def test_raw_sensor_chain_on_the_twin_recovers_its_coefficients(clean_twin):
    """The twin's raw sensors through the matched coefficient chain (flight/: its own p*, q*, r*),
    then the EEM: every derivative of |value| >= 0.04, lateral and longitudinal, within 0.5% of the
    twin's. A factor-2 mismatch between the model's rates and the chain's would show as 100%."""
    c = coefficients_from_raw(clean_twin, ATTAS, chain="matched")
    tab = eem_table([eem(c)] + eem_longitudinal(c))["EEM"]
    keys = [k for k, v in ATTAS_DERIVATIVES.items() if abs(v) >= 0.04]
    assert "Cm_q" in keys and len(keys) == 20
    err = {k: 100 * (tab[k]["avg"] / ATTAS_DERIVATIVES[k] - 1) for k in keys}
    assert max(abs(v) for v in err.values()) < 0.5, err


def test_twin_trim():
    """Trim at 130.5 m/s, 0.730 kg/m^3: the records' ~2.2 deg angle of attack; the pitch damping
    does not enter (q = 0), the lateral constants are balanced by da, dr and a small bank."""
    tr = trim(ATTAS, attas_aero())
    assert np.rad2deg(tr.alpha) == pytest.approx(2.168, abs=1e-3)
    assert np.rad2deg(tr.de) == pytest.approx(2.032, abs=1e-3)
    assert abs(np.rad2deg(tr.phi)) < 1 and abs(np.rad2deg(tr.da)) < 1 and abs(np.rad2deg(tr.dr)) < 2
