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


@pytest.mark.slow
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
    # the entries of the report, one per coefficient, the same parameters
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
    # inside the workflow (step 1b on the step-1 baseline): not named, the reason recorded
    from aeroderiv_jax.discover import DiscoverConfig, linear_baseline
    from aeroderiv_jax.discover._workflow import find_separation, fit_baseline

    outs = ("CL", "Cm")
    base = fit_baseline(fd, linear_baseline(outs, ("alpha", "qstar", "de")), outs, None,
                        DiscoverConfig())
    rec, eff = find_separation(fd, base, outs, DiscoverConfig())
    assert eff is None and rec["run"] and not rec["named"] and not rec["evidence"]["fires"]


# ---------------------------------------------------------------- inside discover()
def _discover_cfg(**kw):
    from aeroderiv_jax.discover import DiscoverConfig

    return DiscoverConfig(**{"iterations": 300, "seeds": 1, "arch": "per_output:8,8", **kw})


_RESULTS = {}


def _discovered(on: float, tau: float, aircraft=None):
    from aeroderiv_jax.discover import discover

    key = (on, tau, aircraft is not None)
    if key not in _RESULTS:
        _RESULTS[key] = discover(_noisy(on, tau), aircraft, config=_discover_cfg())
    return _RESULTS[key]


@pytest.mark.slow
@pytest.mark.parametrize("tau", [0.0, 0.5], ids=["white", "coloured"])
def test_discover_names_hidden_stall(tau):
    """discover() on the hidden stall (5% noise, white and coloured): flow separation named with
    alpha* within 0.5 deg and tau2 within 25%, no other term in CL or Cm, the CL and Cm gaps
    down by at least 60%; the entries (coefficient, alpha*, a1, tau2) in report.json, report.md."""
    from aeroderiv_jax.discover import report_markdown

    res = _discovered(1.0, tau)
    assert {"CL", "Cm"} <= set(res.outputs)
    eff = res.refit.effects
    lon = [e for e in eff if e["coefficient"] in ("CL", "Cm")]
    assert [e["name"] for e in lon] == ["CL_separation", "Cm_separation"], [e["name"] for e in eff]
    assert all(e["kind"] == "separation" for e in lon)
    p = lon[0]["parameters"]
    assert abs(p["alpha_star"] - TRUTH["alpha_star"]) < 0.5 * D
    assert abs(p["tau2"] - TRUTH["tau2"]) < 0.25 * TRUTH["tau2"]
    for c in ("CL", "Cm"):
        g = res.refit.gap[c]
        assert g["after"] <= 0.4 * g["before"], (c, g)
    rep = json.loads(json.dumps(res.report(), default=float))
    assert rep["separation"]["named"] and rep["separation"]["evidence"]["fires"]
    for r in rep["effects"][:2]:
        assert set(r) >= {"coefficient", "kind", "factors", "knot", "parameters", "std_errors",
                          "name", "sentence", "statistic"}
        assert r["factors"] == {"alpha": 1} and r["knot"] == {"alpha": p["alpha_star"]}
        assert set(r["parameters"]) == {"alpha_star", "a1", "tau1", "tau2"}
        assert r["parameters"] == p and r["statistic"]["t"] == pytest.approx(
            r["estimate"] / r["std_error"])
        assert r["sentence"].startswith("flow separation: the lift curve breaks at alpha* = ")
        assert r["gap_reduction"] >= 0.05
    assert "the separation lags alpha by tau2 = " in lon[0]["sentence"]
    md = report_markdown(res)
    assert "| CL_separation |" in md and "flow separation: the lift curve breaks" in md
    # no stand-in among the candidates accepted on top of the separation
    assert not [c for c in res.naming.candidates
                if c["accepted"] and c["coefficient"] in ("CL", "Cm")]


@pytest.mark.slow
def test_discover_clean_control_names_nothing():
    """The same manoeuvre without separation (5% white noise): nothing is named, the evidence
    is recorded with why it does not fire."""
    res = _discovered(0.0, 0.0)
    assert res.refit.effects == [], [e["name"] for e in res.refit.effects]
    sep = res.separation
    assert sep["run"] and not sep["named"] and not sep["evidence"]["fires"]
    assert sep["reason"].startswith("the evidence does not point to flow separation")


@pytest.mark.slow
def test_separation_model_json_round_trip(tmp_path):
    """model.json holds the separation (kind "separation", its parameters, the amplitude);
    --terms reads it back as a fixed-shape term whose amplitude is refitted: the same
    amplitude on the same flight, the evidence not rerun, nothing else named; the CLI prints
    the sentence and writes the files."""
    from aeroderiv_jax.discover import discover, read_model, write_report
    from aeroderiv_jax.discover._terms import SeparationRegressor

    res = _discovered(1.0, 0.0)
    write_report(res, tmp_path / "out")
    mj = json.loads((tmp_path / "out" / "model.json").read_text())
    row = next(r for r in mj["coefficients"]["CL"]["terms"] if r["kind"] == "separation")
    assert row["name"] == "CL_separation" and row["found"] is True
    assert row["parameters"] == res.refit.effects[0]["parameters"]
    model = read_model(tmp_path / "out" / "model.json")
    seps = [t for t in model["CL"] if isinstance(t, SeparationRegressor)]
    assert len(seps) == 1 and seps[0].parameter_dict == row["parameters"]
    again = discover(_noisy(1.0, 0.0), terms=model, outputs=tuple(model),
                     config=_discover_cfg())
    assert again.separation["run"] is False and "already" in again.separation["reason"]
    assert [e["name"] for e in again.refit.effects] == []
    k = model["CL"].index(seps[0])
    assert again.baseline.fit.theta["CL"][k] == pytest.approx(row["estimate"], rel=1e-9)
    assert again.baseline.fit.rms("CL") == pytest.approx(res.refit.gap["CL"]["after"], rel=1e-9)


def test_separation_term_json_validation():
    """A separation row of model.json: validated with one line naming the field."""
    from aeroderiv_jax.discover import model_from_json, model_to_json

    p = {"alpha_star": 0.28, "a1": 26.0, "tau1": 0.0, "tau2": 0.9}
    row = {"kind": "separation", "factors": {"alpha": 1}, "knot": {"alpha": 0.28},
           "parameters": p, "estimate": 5.0}
    m = model_from_json({"CL": [{"kind": "term", "factors": {}}, row]})
    assert model_from_json(model_to_json(m)) == m
    assert model_to_json(m)["coefficients"]["CL"]["terms"][1]["name"] == "CL_separation"
    for bad, msg in ((dict(row, parameters=dict(p, a1=-1.0)), "a1 must be > 0"),
                     (dict(row, knot={"alpha": 0.2}), "knot must be"),
                     (dict(row, parameters={"a1": 2.0, "tau2": 0.1}), "alpha_star must be"),
                     (dict(row, parameters=dict(p, tau3=1.0)), "unknown separation parameter")):
        with pytest.raises(AeroderivError, match=msg):
            model_from_json({"CL": [bad]})
    with pytest.raises(AeroderivError, match="acts on CL, Cm, CD"):
        model_from_json({"Cl": [row]})
    with pytest.raises(AeroderivError, match="parameters are only allowed"):
        model_from_json({"CL": [{"kind": "term", "factors": {"alpha": 1}, "parameters": p}]})
    from aeroderiv_jax.discover._checks import check_config

    with pytest.raises(AeroderivError, match="separation 1: must be True or False"):
        check_config(_discover_cfg(separation=1))


def test_discover_separation_switch_off():
    """separation=False: the evidence is not run (and recorded so); a cheap synthetic flight
    (step 1b on the step-1 baseline, as discover() runs it); with it on, the evidence runs and
    does not fire on a linear lift curve."""
    from aeroderiv_jax.discover._workflow import fit_baseline, find_separation
    from aeroderiv_jax.flight import FlightData

    rng = np.random.default_rng(0)
    t = 0.04 * np.arange(600)
    alpha = 0.1 + 0.05 * np.sin(0.5 * t)
    de = 0.02 * np.sign(np.sin(1.3 * t))
    q = 0.01 * np.cos(0.9 * t)
    ch = {"alpha": alpha, "de": de, "qstar": q, "CL": 0.2 + 5 * alpha + 0.01 * rng.standard_normal(600),
          "Cm": 0.05 - 1.0 * alpha - 1.5 * de - 10 * q + 0.001 * rng.standard_normal(600)}
    f = FlightData(t, ch, (0,), {}, name="synthetic")
    from aeroderiv_jax.discover import linear_baseline

    outs = ("CL", "Cm")
    model = linear_baseline(outs, ("alpha", "qstar", "de"))
    base = fit_baseline(f, model, outs, None, _discover_cfg())
    rec, eff = find_separation(f, base, outs, _discover_cfg(separation=False))
    assert eff is None and rec == {"run": False, "named": False,
                                   "reason": "turned off (separation = False)"}
    rec, eff = find_separation(f, base, outs, _discover_cfg())
    assert eff is None and rec["run"] and not rec["evidence"]["fires"]
    assert find_separation(f, base, ("Cm",), _discover_cfg()) == (None, None)
