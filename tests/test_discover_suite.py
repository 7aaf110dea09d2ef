"""A small part of the hidden-effect suite and the ``aeroderiv discover`` CLI.

One effect (the dihedral effect changing with angle of attack, Cl_beta_alpha) and the clean
control, on the suite's reduced manoeuvres, with 5% coloured noise (tau = 0.5 s); the whole
suite runs as ``python benchmarks/discover_suite.py``. The truth is the simulator's hidden term.
"""

import json
import math

import numpy as np
import pytest

from aeroderiv_jax import ATTAS
from aeroderiv_jax.cli import main
from aeroderiv_jax.discover import (EFFECTS, DiscoverConfig, add_noise, discover, read_model,
                                    simulate_model, state_sensitivity, suite_flight, term_name)
from aeroderiv_jax.flight import write_csv

EFFECT = "Cl_beta_alpha"
# the test runs a smaller network than the default (the threshold does not depend on it)
CFG = DiscoverConfig(iterations=400, seeds=2)


@pytest.fixture(scope="module")
def flights():
    effect = suite_flight(EFFECT, size="small")
    clean = suite_flight(None, size="small", structure=EFFECT)  # same compiled simulation
    return effect, clean


@pytest.mark.slow
def test_cli_names_the_hidden_effect_and_the_gap_halves(flights, tmp_path):
    flight = add_noise(flights[0], 0.05, 0.5, seed=3)
    csv = write_csv(tmp_path / "flight.csv", flight, sidecar=True)
    ac = tmp_path / "attas.json"
    ATTAS.save(ac)
    out = tmp_path / "out"
    rc = main(["discover", str(csv), "--aircraft", str(ac), "-o", str(out),
               "--iterations", str(CFG.iterations), "--seeds", str(CFG.seeds)])
    assert rc == 0
    for f in ("report.json", "report.md", "model.json", "residuals.png", "derivative_map.png",
              "simulation.png"):
        assert (out / f).is_file(), f
    rep = json.loads((out / "report.json").read_text())
    assert [e["name"] for e in rep["effects"]] == [EFFECT]
    e = rep["effects"][0]
    assert e["coefficient"] == "Cl" and e["kind"] == "term" and e["factors"] == {"beta": 1, "alpha": 1}
    truth = EFFECTS[EFFECT]["value"]
    assert abs(e["estimate"] - truth) < 4 * e["std_error"], (e["estimate"], e["std_error"])
    assert abs(e["statistic"]["t"]) >= e["statistic"]["threshold"]
    assert "dihedral effect" in e["sentence"]
    g = rep["gap"]["Cl"]
    assert g["after"] <= 0.5 * g["before"]
    # the simulated states: the roll rate follows the measurement better with the effect
    assert rep["gap"]["p"]["after"] < rep["gap"]["p"]["before"]
    assert {"channel", "t_start", "t_end"} <= set(rep["windows"][0])
    assert any(w["channel"] == "Cl" for w in rep["windows"])
    # model.json is readable by --terms and holds the baseline plus the effect
    model = read_model(out / "model.json")
    assert [term_name("Cl", t) for t in model["Cl"]][-1] == EFFECT
    assert len(model["Cl"]) == 7 and set(model) == {"CY", "Cl", "Cn", "CL", "Cm"}
    # refusing to overwrite, and a missing file, end in exit code 2
    assert main(["discover", str(csv), "-o", str(out)]) == 2
    assert main(["discover", str(tmp_path / "nope.csv"), "-o", str(tmp_path / "o2")]) == 2


@pytest.mark.slow
def test_clean_control_reports_nothing(flights):
    flight = add_noise(flights[1], 0.05, 0.5, seed=4)
    res = discover(flight, None, config=CFG)
    assert res.refit.effects == []
    assert all(abs(c["t"]) < res.naming.threshold or not c["accepted"] for c in res.naming.candidates)
    for c, g in res.refit.gap.items():
        assert g["after"] == g["before"]
    # the white-noise t statistic would have passed spurious terms on this coloured record
    assert max(abs(c["t_white"]) for c in res.naming.candidates) > max(abs(c["t"]) for c in res.naming.candidates)


@pytest.mark.slow
def test_simulation_matches_the_project_simulator_and_converges(flights):
    """The reduced equations of motion (measured V, rho as inputs) against the 6-DOF simulator
    on the noise-free clean flight with the true derivatives: the error comes from the linear
    interpolation of the measured inputs between samples, O(h^2), so doubling the sample
    interval (every second sample) multiplies it by about 4."""
    from aeroderiv_jax.discover import linear_baseline
    from aeroderiv_jax.sim import ATTAS_DERIVATIVES

    fine = flights[1]
    coarse = fine.select(slice(None, None, 2))
    model = linear_baseline(["CY", "Cl", "Cn", "CL", "Cm"],
                            ["alpha", "beta", "pstar", "rstar", "qstar", "da", "de", "dr"])
    key = {"pstar": "p", "rstar": "r", "qstar": "q"}
    theta = {c: np.array([ATTAS_DERIVATIVES.get(
        f"{c}_{key.get(t.channels[0], t.channels[0]) if t.channels else '0'}", 0.0)
        for t in ts]) for c, ts in model.items()}
    errs = []
    for f in (coarse, fine):
        sim = simulate_model(f, model, theta, ATTAS)
        assert sim["simulated"] == ("alpha", "q", "theta", "beta", "p", "r", "phi")
        errs.append({s: np.max(np.abs(sim[s] - f[s])) / np.std(f[s]) for s in sim["simulated"]})
    for s in errs[0]:
        # second order: 4 expected; > 3 leaves room for the O(h^4) RK4 part
        assert errs[0][s] / errs[1][s] > 3.0, (s, errs[0][s], errs[1][s])
    # sensitivities by forward-mode autodiff against central differences
    J, cols = state_sensitivity(coarse, model, theta, ATTAS)
    k = cols.index(("Cl", 2))  # Cl_p
    h = 1e-5
    tp = {c: v.copy() for c, v in theta.items()}
    tm = {c: v.copy() for c, v in theta.items()}
    tp["Cl"][2] += h
    tm["Cl"][2] -= h
    sp, sm = simulate_model(coarse, model, tp, ATTAS), simulate_model(coarse, model, tm, ATTAS)
    fd = (sp["p"] - sm["p"]) / (2 * h)
    # central differences: truncation O(h^2 d3x/dtheta3) and rounding eps |p| / h
    np.testing.assert_allclose(J[:, 4, k], fd, rtol=0, atol=1e-6 * np.abs(fd).max())
    assert math.isfinite(float(np.abs(J).max()))
