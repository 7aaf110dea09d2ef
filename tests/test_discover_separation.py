"""Flow separation as a discovery candidate: the simulator's Kirchhoff separation against a NumPy
transcription, the hidden-stall test (white and coloured noise, the clean control silent) and the
real stall approach qst01."""

import json
import math

import numpy as np
import pytest

from aeroderiv_jax import ATTAS, AeroderivError
from aeroderiv_jax.discover._separation import (SeparationConfig, separation_effect,
                                                separation_evidence)
from aeroderiv_jax.sim import add_coefficient_noise, simulate_flight
from aeroderiv_jax.sim._manoeuvres import stall_approach

D = math.pi / 180
TRUTH = {"alpha_star": 16.0 * D, "a1": 26.0, "tau2": 0.9, "tau1": 0.0}
AMPLITUDES = {"CL": 5.226, "Cm": -0.04, "CD": 0.1}  # CL: the twin's CL_alpha (pure Kirchhoff)
_FLIGHTS = {}


def _terms(on: float, params=TRUTH):
    return [{"coefficient": c, "kind": "separation", "value": on * v, "parameters": dict(params)}
            for c, v in AMPLITUDES.items()]


def _flight(on: float):
    """The quasi-steady stall approach from a trim at 90 m/s; the clean control is the same
    model with every amplitude 0 (the same compiled simulation)."""
    if on not in _FLIGHTS:
        _FLIGHTS[on] = simulate_flight(noise=None, manoeuvres=[stall_approach()],
                                       extra_terms=_terms(on), V=90.0,
                                       name="stall" if on else "stall-clean")
    return _FLIGHTS[on]


def _noisy(on: float, tau: float):
    return add_coefficient_noise(_flight(on), 0.05, seed=3, tau=tau, names=("CL", "Cm", "CD"))


# ---------------------------------------------------------------- the simulator's separation
def np_kirchhoff(alpha, alphadot, p, amps):
    """Kirchhoff's quasi-steady separation written out in NumPy (tau1 = 0)."""
    a = np.where(alphadot < 0, alpha - p["tau2"] * alphadot, alpha)
    X = 0.5 * (1.0 - np.tanh(p["a1"] * (a - p["alpha_star"])))
    return X, {"CL": amps["CL"] * alpha * (((1.0 + np.sqrt(X)) / 2.0) ** 2 - 1.0),
               "Cm": amps["Cm"] * (1.0 - X), "CD": amps["CD"] * (1.0 - X)}


def test_simulator_separation_against_numpy():
    """The flight's CL, Cm, CD minus the clean twin's at the same states equal the NumPy
    formulas at the simulator's alphadot; that alphadot is the rate of its alpha; the JSON
    round trip of the sidecar's terms."""
    from aeroderiv_jax.flight import differentiate
    from aeroderiv_jax.sim import attas_aero

    f = _flight(1.0)
    alpha, alphadot = f["alpha"], f["alphadot"]
    assert np.degrees(alpha.max()) > TRUTH["alpha_star"] / D + 2  # beyond the stall and back
    assert np.degrees(alpha[-1]) < 10 and f["X_separation"].min() < 0.05
    assert np.max(np.abs(differentiate(alpha, f.t, f.segments) - alphadot)) < 1e-3
    X, inc = np_kirchhoff(alpha, alphadot, TRUTH, AMPLITUDES)
    np.testing.assert_allclose(f["X_separation"], X, rtol=0, atol=1e-12)
    base = attas_aero()
    flow = {k: f[k] for k in ("alpha", "beta", "V", "pstar", "qstar", "rstar")}
    flow.update(p=f["p_true"], q=f["q_true"], r=f["r_true"])
    clean = base(flow, {"da": f["da_true"], "de": f["de_true"], "dr": f["dr_true"]})
    for c in ("CL", "Cm", "CD"):
        np.testing.assert_allclose(f[c] - np.asarray(clean[c]), inc[c], rtol=0, atol=1e-11)
    entries = f.meta["extra_terms"]
    assert [e["coefficient"] for e in entries] == ["CL", "Cm", "CD"]
    assert entries[0]["knot"] == {"alpha": TRUTH["alpha_star"]}
    from aeroderiv_jax.sim import parse_extra_terms
    again = parse_extra_terms(json.loads(json.dumps(entries)))
    assert [t.to_dict() for t in again] == entries


@pytest.mark.slow
def test_separation_lag_state_and_validation():
    """tau1 > 0 makes X a state: the simulated X obeys tau1 Xdot + X = X0(alpha - tau2
    alphadot^-) (a NumPy check of the state equation) and starts at the trim's X0(alpha)."""
    from aeroderiv_jax.flight import differentiate
    from aeroderiv_jax.sim import parse_extra_terms

    p = dict(TRUTH, tau1=0.3)
    m = stall_approach(levels=(1.0,), pause=0.0, peak=-9.0 * D)
    f = simulate_flight(noise=None, manoeuvres=[m], extra_terms=_terms(1.0, p)[:1], V=90.0)
    X = f["X_separation"]
    X0, _ = np_kirchhoff(f["alpha"], f["alphadot"], p, AMPLITUDES)
    Xdot = differentiate(X, f.t, f.segments)
    assert np.max(np.abs(p["tau1"] * Xdot + X - X0)) < 2e-3
    assert abs(X[0] - X0[0]) < 1e-12
    with pytest.raises(AeroderivError, match="a1 must be > 0"):
        parse_extra_terms([{"coefficient": "CL", "kind": "separation", "value": 1.0,
                            "parameters": {"alpha_star": 0.3, "a1": -1.0, "tau2": 0.5}}])
    with pytest.raises(AeroderivError, match="acts on CL, Cm, CD"):
        parse_extra_terms([{"coefficient": "Cl", "kind": "separation", "value": 1.0,
                            "parameters": {"alpha_star": 0.3, "a1": 20.0, "tau2": 0.5}}])
    with pytest.raises(AeroderivError, match="differs from alpha_star"):
        parse_extra_terms([{"coefficient": "CL", "kind": "separation", "value": 1.0,
                            "knot": {"alpha": 0.2},
                            "parameters": {"alpha_star": 0.3, "a1": 20.0, "tau2": 0.5}}])


# ---------------------------------------------------------------- the hidden-stall test
@pytest.mark.slow
@pytest.mark.parametrize("tau", [0.0, 0.5], ids=["white", "coloured"])
def test_hidden_stall_is_named(tau):
    g = _noisy(1.0, tau)
    eff = separation_effect(g)
    assert eff is not None and eff.evidence.fires
    p = eff.parameters
    assert abs(p["alpha_star"] - TRUTH["alpha_star"]) < 0.5 * D
    assert abs(p["tau2"] - TRUTH["tau2"]) < 0.25 * TRUTH["tau2"]
    assert set(eff.coefficients) >= {"CL", "Cm"}
    for c in ("CL", "Cm"):
        assert eff.gap[c]["after"] <= 0.4 * eff.gap[c]["before"], (c, eff.gap[c])
        assert eff.cv[c]["separation"] < eff.cv[c]["baseline"]
    # the entries in the form, one per coefficient, the same parameters
    rows = eff.entries()
    assert [r["coefficient"] for r in rows] == list(eff.coefficients)
    for r in rows:
        assert set(r) >= {"coefficient", "kind", "factors", "knot", "parameters", "std_errors",
                          "name", "sentence", "statistic"}
        assert r["kind"] == "separation" and r["factors"] == {"alpha": 1}
        assert r["knot"] == {"alpha": p["alpha_star"]} and r["parameters"] == rows[0]["parameters"]
        assert r["statistic"]["t"] == pytest.approx(r["estimate"] / r["std_error"])
        assert abs(r["statistic"]["t"]) >= r["statistic"]["threshold"]
        assert "flow separation: the lift curve breaks at alpha* = " in r["sentence"]
        assert f"tau2 = {p['tau2']:.2f} s" in r["sentence"]
        json.dumps(r)
    # the bounds are honest: the truth within a few coloured bounds of each estimate
    se = eff.std_errors
    assert abs(p["alpha_star"] - TRUTH["alpha_star"]) < 6 * se["alpha_star"] + 0.05 * D


@pytest.mark.slow
@pytest.mark.parametrize("tau", [0.0, 0.5], ids=["white", "coloured"])
def test_clean_control_is_silent(tau):
    g = _noisy(0.0, tau)
    ev = separation_evidence(g)
    assert not ev.fires, ev.reasons
    assert separation_effect(g, evidence=ev) is None


def test_evidence_needs_lift_and_alpha():
    from aeroderiv_jax.flight import FlightData

    t = 0.04 * np.arange(50)
    fl = FlightData(t, {"alpha": np.linspace(0.1, 0.2, 50), "Cm": np.zeros(50)}, (0,), {},
                    name="f.csv")
    with pytest.raises(AeroderivError, match="f.csv: flow separation needs channels alpha and CL"):
        separation_evidence(fl)
    with pytest.raises(AeroderivError, match="must include CL"):
        separation_evidence(fl.with_channels(CL=np.zeros(50)),
                            config=SeparationConfig(coefficients=("Cm",)))


# ---------------------------------------------------------------- the real stall approach
@pytest.mark.slow
@pytest.mark.real_data
def test_qst01_evidence(attas_path):
    """On the real stall approach the flown alpha (4.8-15.7 deg) ends below FVSysID's TC27
    alpha_star (0.302 rad, 17.3 deg): the lift-curve slope does not collapse within it and the
    baseline's CL residual shows no down-stroke rate response, so separation is not proposed
    (the numbers are in the report of this work; TC27 extrapolates its tanh beyond the data)."""
    from aeroderiv_jax.flight import coefficients_from_raw, read_attas

    p = attas_path / "fAttas_qst01.asc"
    if not p.is_file():
        pytest.skip(f"{p} not found")
    fd = coefficients_from_raw(read_attas([p], kind="corrected"), ATTAS)
    ev = separation_evidence(fd)
    assert np.degrees(fd["alpha"].max()) < 17.3
    assert ev.collapse is not None and ev.collapse["ratio"] > 0.5
    assert not ev.fires and len(ev.reasons) == 2
