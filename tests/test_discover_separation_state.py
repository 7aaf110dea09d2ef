"""Flow separation inside discover's simulation of the states: the separation term reads the
simulated alpha (and the angle-of-attack rate of the equations), not the measured channel.
References: the project's 6-DOF simulator, which solves the same algebraic loop in body axes, on
the noise-free stall approach; a measured alpha made noisy, which must not move the simulation;
central differences for the sensitivities through the Newton solve."""

import math
from types import SimpleNamespace

import numpy as np
import pytest

from aeroderiv_jax import ATTAS
from aeroderiv_jax.discover import linear_baseline, simulate_model, state_sensitivity
from aeroderiv_jax.discover._terms import separation_regressor, with_separation_channels
from aeroderiv_jax.sim import ATTAS_DERIVATIVES, simulate_flight
from aeroderiv_jax.sim._manoeuvres import stall_approach

D = math.pi / 180
TRUTH = {"alpha_star": 16.0 * D, "a1": 26.0, "tau2": 0.9, "tau1": 0.0}
AMPLITUDES = {"CL": 5.226, "Cm": -0.04}
#: the flight's separation acts on CD too (the discovery suite's stall flight); V is measured in
#: the simulation of alpha, q, theta, so the model needs no drag
FLIGHT_AMPLITUDES = {**AMPLITUDES, "CD": 0.1}
_CACHE = {}


def _flight():
    """The noise-free quasi-steady stall approach (beyond alpha* and back) with the separation
    hidden in CL, Cm and CD."""
    if "f" not in _CACHE:
        terms = [{"coefficient": c, "kind": "separation", "value": v, "parameters": dict(TRUTH)}
                 for c, v in FLIGHT_AMPLITUDES.items()]
        _CACHE["f"] = simulate_flight(noise=None, manoeuvres=[stall_approach()],
                                      extra_terms=terms, V=90.0, name="stall")
    return _CACHE["f"]


def _true_model(params=TRUTH):
    """The simulator's longitudinal model: the linear terms with its derivatives, and the
    separation of the same form with the true shape and amplitudes."""
    base = linear_baseline(["CL", "Cm"], ["alpha", "pstar", "qstar", "rstar", "beta", "da",
                                          "de", "dr"])
    key = {"pstar": "p", "rstar": "r", "qstar": "q"}
    model, theta = {}, {}
    for c, ts in base.items():
        names = [key.get(t.channels[0], t.channels[0]) if t.channels else "0" for t in ts]
        vals = [ATTAS_DERIVATIVES.get(f"{c}_{n}", 0.0) for n in names]
        model[c] = list(ts) + [separation_regressor(c, params)]
        theta[c] = np.array(vals + [AMPLITUDES[c]])
    return model, theta


@pytest.mark.slow
def test_separation_state_matches_the_simulator_and_converges():
    """With the true model, alpha, q, theta integrated with the separation reading the simulated
    alpha match the 6-DOF simulator, with the O(h^2) error of the inputs' linear interpolation
    (every second sample: about 4 times the error)."""
    fine = _flight()
    assert np.degrees(fine["alpha"].max()) > 18.0  # through the stall
    coarse = fine.select(slice(None, None, 2))
    model, theta = _true_model()
    errs = []
    for f in (coarse, fine):
        sim = simulate_model(with_separation_channels(f, model), model, theta, ATTAS)
        assert sim["simulated"] == ("alpha", "q", "theta")
        errs.append({s: np.max(np.abs(sim[s] - f[s])) / np.std(f[s]) for s in sim["simulated"]})
    for s in errs[0]:
        assert errs[1][s] < 2e-3, (s, errs[1][s])
        assert errs[0][s] / errs[1][s] > 3.0, (s, errs[0][s], errs[1][s])


@pytest.mark.slow
def test_separation_reads_the_simulated_alpha_not_the_measured_one():
    """Noise on the measured alpha (its first sample kept) changes the measured channel the
    separation regressor is computed from on the flight, but not the simulated states: the
    simulation integrates alpha and evaluates the separation there. A lagged separation (tau1 >
    0) reads its measured channel, so the same noise moves its simulation."""
    f = _flight()
    model, theta = _true_model()
    rng = np.random.default_rng(0)
    a = np.asarray(f["alpha"], float).copy()
    a[1:] += 0.5 * D * rng.standard_normal(a.size - 1)
    noisy = f.with_channels(alpha=a)
    clean_in, noisy_in = with_separation_channels(f, model), with_separation_channels(noisy, model)
    ch = "separation_CL"
    assert np.max(np.abs(noisy_in[ch] - clean_in[ch])) > 1e-2 * np.max(np.abs(clean_in[ch]))
    s0 = simulate_model(clean_in, model, theta, ATTAS)
    s1 = simulate_model(noisy_in, model, theta, ATTAS)
    for s in s0["simulated"]:
        np.testing.assert_allclose(s1[s], s0[s], rtol=1e-12, atol=1e-12 * np.abs(s0[s]).max())
    lag, _ = _true_model(dict(TRUTH, tau1=0.3))
    l0 = simulate_model(with_separation_channels(f, lag), lag, theta, ATTAS)
    l1 = simulate_model(with_separation_channels(noisy, lag), lag, theta, ATTAS)
    assert np.max(np.abs(l1["alpha"] - l0["alpha"])) > 1e-6


@pytest.mark.slow
def test_separation_state_sensitivity_against_central_differences():
    """d alpha / d (CL separation amplitude) and d q / d (Cm separation amplitude) by forward
    mode through the RK4 and the Newton solve of the angle-of-attack rate, against central
    differences."""
    f = _flight().select(slice(0, 1200))
    model, theta = _true_model()
    fl = with_separation_channels(f, model)
    J, cols = state_sensitivity(fl, model, theta, ATTAS)
    for c, state in (("CL", 0), ("Cm", 1)):
        k = cols.index((c, len(model[c]) - 1))
        h = 1e-4 * abs(theta[c][-1])
        tp = {cc: v.copy() for cc, v in theta.items()}
        tm = {cc: v.copy() for cc, v in theta.items()}
        tp[c][-1] += h
        tm[c][-1] -= h
        sp, sm = simulate_model(fl, model, tp, ATTAS), simulate_model(fl, model, tm, ATTAS)
        name = ("alpha", "q")[state]
        fd = (sp[name] - sm[name]) / (2 * h)
        assert np.abs(fd).max() > 0
        np.testing.assert_allclose(J[:, state, k], fd, rtol=0, atol=1e-6 * np.abs(fd).max())


WRONG = {"alpha_star": TRUTH["alpha_star"] + 0.5 * D, "a1": 0.8 * TRUTH["a1"],
         "tau2": 0.8 * TRUTH["tau2"], "tau1": 0.0}


def _refit_case(sl=slice(None)):
    """The true model structure started from the WRONG shape (its equation-error fit) on the
    stall approach (rows ``sl``) with 5% white noise on CL, Cm and white sensor noise on alpha,
    q, theta: (flight with the separation channels, fit)."""
    from aeroderiv_jax.discover._workflow import fit_model
    from aeroderiv_jax.sim import add_coefficient_noise

    f = add_coefficient_noise(_flight(), 0.05, seed=3, names=("CL", "Cm"))
    rng = np.random.default_rng(5)
    f = f.with_channels(**{s: np.asarray(f[s]) + sd * rng.standard_normal(f.n_samples)
                           for s, sd in (("alpha", 0.05 * D), ("q", 0.1 * D),
                                         ("theta", 0.05 * D))}).select(sl)
    model, _ = _true_model(WRONG)
    fl = with_separation_channels(f, model)
    return fl, fit_model(model, fl.channels, ("CL", "Cm"), fl.segments)


def _windows(flight):
    from aeroderiv_jax.discover._windows import excess_windows

    def w(residual, sd):
        return excess_windows(flight.t, residual, flight.segments, window=25, alpha=0.01, sd=sd)
    return w


@pytest.mark.slow
def test_oem_refit_estimates_the_separation_shape_against_the_states():
    """The output-error refit from a wrong separation shape (alpha* 0.5 deg high, a1 and tau2
    20% low, as the equation-error fit on noisy coefficients might give): the shape and the
    amplitudes come back within 4 coloured Cramer-Rao bounds of the truth, the simulated states
    with the refit are closer to the measured ones than with the start, and the right model
    stays within the band that noise and parameter bounds (the shape's included) explain."""
    from aeroderiv_jax.discover._refit import oem_refit

    fl, fit = _refit_case()
    r = oem_refit(fl, fit, ATTAS, windows=_windows(fl))
    assert r["success"], r.get("reason")
    assert r["separation_shape"] == "estimated"
    rows = {row["name"]: row for row in r["parameters"]}
    truth = {"separation_alpha_star": TRUTH["alpha_star"], "separation_a1": TRUTH["a1"],
             "separation_tau2": TRUTH["tau2"], "CL_separation": AMPLITUDES["CL"],
             "Cm_separation": AMPLITUDES["Cm"]}
    for n, v in truth.items():
        oe = rows[n]["output_error"]
        assert abs(oe["estimate"] - v) <= 4 * oe["crb_colored"], (n, oe, v)
    assert rows["separation_a1"]["coefficient"] == "separation"
    assert rows["separation_a1"]["equation_error"]["estimate"] == pytest.approx(WRONG["a1"])
    assert r["separation"] == {k: rows["separation_" + k]["output_error"]["estimate"]
                               for k in ("alpha_star", "a1", "tau2")}
    start = simulate_model(fl, fit.model, fit.theta, ATTAS)
    for s in ("alpha", "q", "theta"):
        g0 = float(np.sqrt(np.mean((fl[s] - start[s]) ** 2)))
        assert r["gap"][s] < 0.5 * g0, (s, r["gap"][s], g0)
    assert r["window_statistics"].keys() == {"alpha", "q", "theta"}
    assert r["windows"] == []


@pytest.mark.slow
def test_a_shape_the_flight_cannot_place_is_held(monkeypatch):
    """Below the stall (alpha under alpha*) the refit holds the separation's shape and says why;
    a refitted shape that cannot be used (here: forced) makes the refit run again with it held;
    a CD separation, outside the refit, keeps its shape."""
    from aeroderiv_jax.discover import _refit as R

    trouble = R._shape_trouble  # the real checks, before the monkeypatch below
    fl, fit = _refit_case()
    a = np.asarray(fl["alpha"])
    below = fl.select(slice(0, int(np.argmax(a > 14 * D))))  # the approach, up to 14 deg
    assert below.n_samples > 300
    from aeroderiv_jax.discover._workflow import fit_model

    fit_b = fit_model(fit.model, below.channels, ("CL", "Cm"), below.segments)
    r = R.oem_refit(below, fit_b, ATTAS)
    assert r["success"], r.get("reason")
    assert r["separation_shape"].startswith("held at the equation-error values: the flight has 0 "
                                            "samples beyond alpha*")
    assert not [row for row in r["parameters"] if row["coefficient"] == "separation"]
    assert "separation" not in r and {"alpha", "q", "theta"} <= set(r["gap"])
    # a shape estimate that cannot be used: the refit runs again with the shape held
    calls = []

    def forced(flight, res, shape):
        calls.append(dict(shape))
        return "is forced out for this test"

    monkeypatch.setattr(R, "_shape_trouble", forced)
    r2 = R.oem_refit(fl, fit, ATTAS)
    assert len(calls) == 1 and set(calls[0]) == {"alpha_star", "a1", "tau2"}
    assert r2["separation_shape"] == ("held at the equation-error values: its estimate is forced "
                                      "out for this test, so the refit was run again with the "
                                      "shape held")
    assert r2["success"] and "separation" not in r2
    assert not [row for row in r2["parameters"] if row["coefficient"] == "separation"]
    # _with_shape: CL and Cm take the refitted shape, CD (not in the refit) keeps its own
    from aeroderiv_jax.discover._terms import separation_regressor as sr

    m = {"CL": [sr("CL", WRONG)], "Cm": [sr("Cm", WRONG)], "CD": [sr("CD", WRONG)]}
    new = R._with_shape(m, {"alpha_star": 0.3, "a1": 20.0, "tau2": 0.5})
    assert new["CL"][0].parameter_dict["alpha_star"] == 0.3
    assert new["Cm"][0].parameter_dict["a1"] == 20.0
    assert new["CD"][0] == m["CD"][0]
    # the checks of a refitted shape
    ok = SimpleNamespace(success=True, verdict="converged")
    assert trouble(fl, ok, {"alpha_star": 0.28, "a1": 26.0, "tau2": 0.9}) is None
    assert "range" in trouble(fl, ok, {"alpha_star": 0.28, "a1": -1.0, "tau2": 0.9})
    assert "outside the flown" in trouble(
        fl, ok, {"alpha_star": float(a.max()) + 0.1, "a1": 26.0, "tau2": 0.9})
    assert "not a success" in trouble(
        fl, SimpleNamespace(success=False, verdict="diverged"),
        {"alpha_star": 0.28, "a1": 26.0, "tau2": 0.9})


@pytest.mark.slow
def test_discover_with_the_aircraft_refits_the_separation_against_the_states():
    """discover() with the aircraft on the hidden stall (5% white coefficient noise; the twin's
    sensor noise on alpha, Spencer-smoothed as the chain does, on q and theta raw): it names the
    separation, its simulation with the named effects closes most of the state gap, and the
    output-error refit's separation shape (rows "separation" in report.json and report.md) is
    within 4 coloured bounds of the truth with a smaller state gap still."""
    from aeroderiv_jax.discover import DiscoverConfig, discover, report_markdown
    from aeroderiv_jax.flight import smooth
    from aeroderiv_jax.sim import ATTAS_NOISE, add_coefficient_noise

    g = add_coefficient_noise(_flight(), 0.05, seed=1, names=("CL", "Cm", "CD"))
    rng = np.random.default_rng(1001)
    noisy = {s: np.asarray(g[s]) + ATTAS_NOISE.std[k] * rng.standard_normal(g.n_samples)
             for s, k in (("alpha", "alpha_nb"), ("q", "q"), ("theta", "theta"))}
    noisy["alpha"] = smooth(noisy["alpha"], g.segments)
    g = g.with_channels(**noisy)
    res = discover(g, ATTAS, outputs=("CL", "Cm"),
                   config=DiscoverConfig(iterations=300, seeds=1, arch="per_output:8,8"))
    assert [e["name"] for e in res.refit.effects] == ["CL_separation", "Cm_separation"]
    rep = res.report()
    o = rep["oem"]
    assert o["success"], o.get("reason")
    rows = {r["name"]: r for r in o["parameters"] if r["coefficient"] == "separation"}
    assert set(rows) == {"separation_alpha_star", "separation_a1", "separation_tau2"}
    for k in ("alpha_star", "a1", "tau2"):
        oe = rows["separation_" + k]["output_error"]
        assert abs(oe["estimate"] - TRUTH[k]) <= 4 * oe["crb_colored"], (k, oe)
        assert o["separation"][k] == oe["estimate"]
        # beside it, the shape the separation was named with and that fit's own bound
        ee = rows["separation_" + k]["equation_error"]
        assert ee["estimate"] == pytest.approx(res.separation["parameters"][k], rel=1e-12)
        assert ee["std_error"] == pytest.approx(res.separation["std_errors"][k], rel=1e-12)
        assert math.isfinite(rows["separation_" + k]["z"])
    for s in ("alpha", "q", "theta"):
        gap = rep["gap"][s]
        assert gap["after"] < 0.05 * gap["before"], (s, gap)
        assert o["gap"][s] < gap["after"], (s, o["gap"][s], gap)
    md = report_markdown(res)
    assert "| separation_alpha_star |" in md and "estimates the shape" in md
    assert "Flow separation's shape (alpha* in rad, a1 in 1/rad, tau2 in s): estimated." in md
    assert o["separation_shape"] == "estimated"
