"""Neural output error in the HFB-320 longitudinal equations (FVSysID TC04's model).

Against independent references: a plain-NumPy transcription of TC04's equations (the project's
references, HFB-320 section) for the shared equations, the linear model and the hybrid one, and
for the coefficient inversion that starts the network; a twin with known truth (the linear TC04
model at FVSysID's estimates on hfb320_1_10, the record's measured inputs, noise-free) for the
training. Small sizes: a network of 3 neurons per output, few iterations; the training test is
the slow one (two programs to compile).
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from aeroderiv_jax import AeroderivError
from aeroderiv_jax import neural_oem as N
from aeroderiv_jax import oem as O
from aeroderiv_jax.fitting import FitConfig, fit_flight
from aeroderiv_jax.nn import Model, fit_scaling, predict, seed_slice

# FVSysID's TC04 estimates on hfb320_1_10 (its published run): the twin's truth
TRUTH = {"CD_0": 0.117758, "CD_V": -0.0517459, "CD_alpha": 0.234846, "CL_0": -0.204711,
         "CL_V": 0.363549, "CL_alpha": 3.21232, "Cm_0": 0.134413, "Cm_V": -0.0139045,
         "Cm_alpha": -1.00241, "Cm_q": -27.0570, "Cm_de": -1.43707}
ARCH = "per_output:3"

# the HFB-320 constants and equations, transcribed from the references (not from the package)
RHO, S_M, SC_IY, F_M, V0, MASS, SIG, CBAR, G = (0.792, 4.0280e-3, 8.0027e-4, -7.0153e-6, 104.67,
                                               7472.0, 0.0524, 1.215, 9.80665)


def np_equations(x, u, CD, CL, Cm):
    V, a, th, q = x
    de, F = u
    qbar = 0.5 * RHO * V**2
    xdot = [-S_M * qbar * CD + F * np.cos(a + SIG) / MASS + G * np.sin(a - th),
            -S_M * qbar * CL / V - F * np.sin(a + SIG) / (MASS * V) + q + G * np.cos(a - th) / V,
            q, SC_IY * qbar * Cm + F_M * F]
    CX = CL * np.sin(a) - CD * np.cos(a)
    CZ = -CL * np.cos(a) - CD * np.sin(a)
    y = [V, a, th, q, xdot[3], qbar * S_M * CX + F * np.cos(SIG) / MASS,
         qbar * S_M * CZ - F * np.sin(SIG) / MASS]
    return np.array(xdot), np.array(y)


def np_linear(x, u, t):
    V, a, q, de = x[0], x[1], x[3], u[0]
    return (t["CD_0"] + t["CD_V"] * V / V0 + t["CD_alpha"] * a,
            t["CL_0"] + t["CL_V"] * V / V0 + t["CL_alpha"] * a,
            t["Cm_0"] + t["Cm_V"] * V / V0 + t["Cm_alpha"] * a + t["Cm_q"] * q * CBAR / V0
            + t["Cm_de"] * de)


def _untrained(X, Y, inputs, outputs, seed=0):
    """A network of ARCH (one seed axis) with weights drawn from U(-0.5, 0.5) by NumPy (no program
    to compile) and the Eq. 13 scalings of X, Y."""
    rng = np.random.default_rng(seed)
    n_out = len(outputs)
    params = (jnp.asarray(rng.uniform(-0.5, 0.5, (1, n_out, len(inputs) + 1, 3))),
              jnp.asarray(rng.uniform(-0.5, 0.5, (1, n_out, 4, 1))))
    return Model(params, fit_scaling(X, inputs), fit_scaling(Y, outputs), tuple(inputs),
                 tuple(outputs), 1.0, "per_output")


@pytest.fixture(scope="module")
def record(attas_path):
    return O.tc04_data(attas_path / "hfb320_1_10.asc")


@pytest.fixture(scope="module")
def twin(record):
    """TC04's linear model at TRUTH on the record's measured de and thrust, x0 TC04's, noise-free."""
    y = O.simulate_outputs(O.hfb320_longitudinal(), record, TRUTH)
    return O.oem_data(y, record.u[0], record.dt, record.x0[0])


def _one_line(excinfo):
    msg = str(excinfo.value)
    assert "\n" not in msg, msg
    return msg


def test_equations_against_a_numpy_transcription(record):
    """hfb320_longitudinal (TC04's coefficients) and the hybrid model (a network's) give the
    transcription's xdot and y at record samples; the hybrid's network sees vhat = V/V0, alpha,
    qhat = q cbar/V0, de."""
    coef = N.hfb320_coefficients(record)
    X = np.column_stack([coef[c] for c in N.LONGITUDINAL_INPUTS])
    Y = np.column_stack([coef[c] for c in N.LONGITUDINAL_OUTPUTS])
    net = seed_slice(_untrained(X, Y, N.LONGITUDINAL_INPUTS, N.LONGITUDINAL_OUTPUTS), 0)
    lin, hyb = O.hfb320_longitudinal(), N.neural_hfb320_longitudinal()
    assert hyb.states == lin.states and hyb.inputs == lin.inputs and hyb.outputs == lin.outputs
    ks = np.array([0, 137, 420, 600])
    xs, us = record.z[0][ks, :4], record.u[0][ks]
    # one compiled program for the four equations at the samples (eager dispatch is slow)
    chis = np.column_stack([xs[:, 0] / V0, xs[:, 1], xs[:, 3] * CBAR / V0, us[:, 0]])
    np.testing.assert_allclose(chis, X[ks], rtol=1e-15)
    both = jax.jit(jax.vmap(lambda x, u, chi: (
        lin.state(x, u, lin.start), lin.output(x, u, lin.start), hyb.state(x, u, net),
        hyb.output(x, u, net), predict(net, chi))))
    got = [np.asarray(a) for a in both(jnp.asarray(xs), jnp.asarray(us), jnp.asarray(chis))]
    for i, (x, u) in enumerate(zip(xs, us)):
        xd, y = np_equations(x, u, *np_linear(x, u, lin.start))
        np.testing.assert_allclose(got[0][i], xd, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(got[1][i], y, rtol=1e-12, atol=1e-15)
        xd, y = np_equations(x, u, *got[4][i])  # the network's coefficients at chi
        np.testing.assert_allclose(got[2][i], xd, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(got[3][i], y, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(N.segment_regressors(record, equations="hfb320_longitudinal"), X, rtol=0)


def test_coefficients_invert_the_output_equations(record):
    """At outputs of the transcribed linear model (the record's states, TRUTH), hfb320_coefficients
    gives back the linear model's CD, CL, Cm."""
    x, u = record.z[0][:, :4], record.u[0]
    y = np.stack([np_equations(a, b, *np_linear(a, b, TRUTH))[1] for a, b in zip(x, u)])
    coef = N.hfb320_coefficients(O.oem_data(y, u, record.dt, record.x0[0]))
    for name, want in zip(("CD", "CL", "Cm"), np_linear(x.T, u.T, TRUTH)):
        np.testing.assert_allclose(coef[name], want, rtol=1e-10, atol=1e-13)
    assert coef.n_samples == 601 and coef.segments == (0,)


@pytest.mark.slow
def test_twin_output_error_approaches_the_truth(twin):
    """The start network fitted on the twin's exact coefficients (300 SCG iterations: a rough
    start) simulates the twin closely; 10 Gauss-Newton iterations of output error lower the
    cost and bring the PDM (TC04's keys) closer to the truth. Measured on this machine: start
    errors up to 3.5% (Cm_V) and 0.8% (others), trained 1.2% (Cm_V) and 0.6% (others)."""
    start = fit_flight(N.hfb320_coefficients(twin),
                       FitConfig(inputs=N.LONGITUDINAL_INPUTS, outputs=N.LONGITUDINAL_OUTPUTS,
                                 iterations=300, seeds=1, arch=ARCH))
    res = N.train_output_error(start.model, twin, config=N.NeuralOemConfig(
        method="gauss-newton", iterations=10, x0="data"), equations="hfb320_longitudinal")
    assert res.ok.all() and np.all(res.cost < res.start_cost), res.message
    h = res.history[0, : int(res.iterations[0]) + 1]
    assert np.all(np.diff(h) <= 0)
    np.testing.assert_allclose(res.x0[0, 0], O.HFB320_X0)  # x0="data": TC04's fixed x0
    # the start network simulates the twin: every output within 2% of its own spread
    sim = jax.jit(lambda net: O.simulate_segment(N.neural_hfb320_longitudinal(), net,
                                                 jnp.asarray(twin.x0[0]), jnp.asarray(twin.u[0]),
                                                 twin.dt))
    z = twin.z[0]
    rms0 = np.sqrt(np.mean((z - np.asarray(sim(seed_slice(res.start, 0)))) ** 2, axis=0))
    rms1 = np.sqrt(np.mean((z - res.y[0][0]) ** 2, axis=0))
    assert np.all(rms0 <= 0.02 * z.std(axis=0)), rms0 / z.std(axis=0)
    assert np.sum(np.log(rms1)) < np.sum(np.log(rms0))
    t1, t0 = N.neural_oem_tables(res)["PDM"], N.neural_oem_tables(res, model=res.start)["PDM"]
    assert set(TRUTH) | {"CD_q", "CD_de", "CL_q", "CL_de"} == set(t1)
    e1 = {k: abs(t1[k]["avg"] / v - 1) for k, v in TRUTH.items()}
    e0 = {k: abs(t0[k]["avg"] / v - 1) for k, v in TRUTH.items()}
    for k in TRUTH:
        assert e1[k] <= (0.025 if k == "Cm_V" else 0.01), (k, e1[k], e0[k])
    assert sum(e1.values()) < 0.8 * sum(e0.values()), (e1, e0)


@pytest.mark.slow
def test_gradient_and_first_order_training_in_the_longitudinal_equations(twin, record):
    """What SCG and BFGS minimise: J's reverse-mode gradient through the HFB-320 integration
    (checkpointed) equals central differences along random directions in all weights and initial
    states (float64, 1e-6 relative), on the twin; on the record, from the start fitted to its
    coefficients, 5 SCG and 20 BFGS iterations each lower J without a rise, and the recorded cost
    is J of the weights returned. (On the noise-free twin J's gradient is so large that BFGS's
    first, unscaled step is halved more than 20 times before one is accepted: measured, 21
    function evaluations and 1 gradient in 20 iterations, J unchanged.)"""
    from _gradcheck import check_directional

    from aeroderiv_jax.neural_oem import _train

    start = fit_flight(N.hfb320_coefficients(twin),
                       FitConfig(inputs=N.LONGITUDINAL_INPUTS, outputs=N.LONGITUDINAL_OUTPUTS,
                                 iterations=300, seeds=1, arch=ARCH))
    cfg = N.NeuralOemConfig(x0="estimate")
    model, template, params, args, _ = _train._problem(start.model, twin, None, cfg, 9.80665,
                                                       equations="hfb320_longitudinal")
    p = jax.tree_util.tree_map(lambda a: a[0], params)
    p = dict(p, dx0=p["dx0"] + 0.2)  # initial states off the data: their gradient is not ~0
    kw = dict(model=model, template=template, dt=twin.dt)
    check_directional(lambda q: N.output_error_cost(q, args, **kw), p, seed=1)
    start = fit_flight(N.hfb320_coefficients(record),
                       FitConfig(inputs=N.LONGITUDINAL_INPUTS, outputs=N.LONGITUDINAL_OUTPUTS,
                                 iterations=300, seeds=1, arch=ARCH))
    for method, iters in (("scg", 5), ("bfgs", 20)):
        res = N.train_output_error(start.model, record, config=N.NeuralOemConfig(
            method=method, iterations=iters, x0="data"), equations="hfb320_longitudinal")
        assert res.ok.all() and np.all(res.cost < res.start_cost), (method, res.message)
        h = res.history[0, : int(res.iterations[0]) + 1]
        assert np.all(np.diff(h) <= 1e-12 * abs(h[0])), (method, h)
        v = record.z[0] - res.y[0][0]
        np.testing.assert_allclose(0.5 * np.sum(np.log(np.mean(v * v, axis=0))), res.cost[0],
                                   rtol=1e-10)


def test_bad_input_is_one_clear_error(record):
    rng = np.random.default_rng(0)
    lat_in, lat_out = N.NETWORK_INPUTS, N.NETWORK_OUTPUTS
    lateral = _untrained(rng.standard_normal((50, 5)), rng.standard_normal((50, 3)), lat_in, lat_out)
    lon = _untrained(rng.standard_normal((50, 4)), rng.standard_normal((50, 3)),
                     N.LONGITUDINAL_INPUTS, N.LONGITUDINAL_OUTPUTS)
    # a lateral network given to the longitudinal equations: by name, and inside the model
    with pytest.raises(AeroderivError, match="HFB-320 longitudinal equations need vhat, alpha, "
                       "qhat, de -> CD, CL, Cm") as e:
        N.train_output_error(lateral, record, equations="hfb320_longitudinal")
    assert "inputs and outputs differ" in _one_line(e)
    with pytest.raises(AeroderivError, match="vhat, alpha, qhat, de -> CD, CL, Cm") as e:
        N.neural_hfb320_longitudinal().state(jnp.asarray(record.z[0][0, :4]),
                                             jnp.asarray(record.u[0][0]), seed_slice(lateral, 0))
    _one_line(e)
    # the right outputs, a wrong input: what differs is named
    wrong = lon.replace(inputs=("V", "alpha", "qhat", "de"))
    with pytest.raises(AeroderivError,
                       match=r"maps V, alpha, qhat, de -> CD, CL, Cm; .*\(inputs differ\)") as e:
        N.train_output_error(wrong, record)
    _one_line(e)
    # outputs of neither equation set: both named
    two = lon.replace(outputs=("CD", "CL", "Cn"))
    with pytest.raises(AeroderivError, match="lateral equations need .* HFB-320 longitudinal") as e:
        N.train_output_error(two, record)
    _one_line(e)
    with pytest.raises(AeroderivError, match="equations='tc04'") as e:
        N.train_output_error(lon, record, equations="tc04")
    # the longitudinal network on data of the lateral layout (5 outputs, 11 inputs)
    lat_data = O.oem_data(np.zeros((20, 5)), np.ones((20, 11)), 0.04, np.zeros(4))
    with pytest.raises(AeroderivError, match="z has 5 columns") as e:
        N.train_output_error(lon, lat_data)
    _one_line(e)
    with pytest.raises(AeroderivError, match="tc04_data's layout") as e:
        N.hfb320_coefficients(lat_data)
    _one_line(e)
    with pytest.raises(AeroderivError, match="tc04_data's layout"):
        N.fit_hfb320_output_error(lat_data)
    with pytest.raises(AeroderivError, match="equations="):
        N.segment_regressors(record, equations="longitudinal")


# --- the command line: aeroderiv fit --by output-error --outputs CD,CL,Cm -------------------


@pytest.mark.slow
def test_cli_fit_by_output_error_in_the_longitudinal_equations(attas_path, tmp_path):
    """``aeroderiv data hfb320`` then ``aeroderiv fit --by output-error --outputs CD,CL,Cm``:
    hfb320_data reads the CSV into tc04_data's layout (the same numbers; x0 the first sample),
    the command writes fit's files with TC04's keys, and its PDM and cost are the library's
    fit_hfb320_output_error with the same settings; bad combinations are one line each."""
    import json

    from _cli import run_cli

    from aeroderiv_jax import load_model
    from aeroderiv_jax.flight import read_csv

    rec = attas_path / "hfb320_1_10.asc"
    csv = tmp_path / "h.csv"
    assert run_cli("data", "hfb320", rec, "-o", csv).returncode == 0
    data, ref = O.hfb320_data(read_csv(csv)), O.tc04_data(rec)
    assert len(data.z) == 1 and data.dt == pytest.approx(ref.dt, rel=1e-12)
    np.testing.assert_array_equal(np.asarray(data.z[0]), np.asarray(ref.z[0]))
    np.testing.assert_array_equal(np.asarray(data.u[0]), np.asarray(ref.u[0]))
    np.testing.assert_array_equal(np.asarray(data.x0[0]), np.asarray(ref.z[0])[0, :4])

    out = tmp_path / "oe"
    settings = ("--arch", "paper", "--seeds", 1, "--iterations", 60, "--oe-method", "gauss-newton",
                "--oe-iterations", 3, "--oe-tol", 1e-6, "--x0", "data")
    r = run_cli("fit", csv, "--by", "output-error", "--outputs", "CD,CL,Cm", *settings, "-o", out)
    assert r.returncode == 0, r.stderr
    assert "HFB-320 longitudinal equations" in r.stdout
    doc = json.loads((out / "derivatives.json").read_text())
    keys = {f"{c}_{k}" for c in N.LONGITUDINAL_OUTPUTS for k in ("0",) + N.LONGITUDINAL_KEYS}
    assert set(doc["PDM"]) == set(doc["PDM_coefficients"]) == set(doc["EEM"]) == keys
    lib = N.fit_hfb320_output_error(
        data, fit_config=FitConfig(arch="paper", seeds=1, iterations=60),
        config=N.NeuralOemConfig(method="gauss-newton", iterations=3, x0="data", tol=1e-6))
    for k in keys:
        assert doc["PDM"][k]["avg"] == pytest.approx(lib.tables["PDM"][k]["avg"], rel=1e-9, abs=1e-12), k
        assert doc["PDM_coefficients"][k]["avg"] == pytest.approx(lib.tables["PDM_start"][k]["avg"],
                                                                  rel=1e-9, abs=1e-12), k
    # the EEM column: least squares on the coefficients the start was fitted to (NumPy here)
    coef = N.hfb320_coefficients(data)
    A = np.column_stack([np.ones(coef.n_samples)] + [coef[c] for c in N.LONGITUDINAL_INPUTS])
    for c in N.LONGITUDINAL_OUTPUTS:
        th = np.linalg.lstsq(A, coef[c], rcond=None)[0]
        for k, v in zip(("0",) + N.LONGITUDINAL_KEYS, th):
            assert doc["EEM"][f"{c}_{k}"]["avg"] == pytest.approx(v, rel=1e-8, abs=1e-12), (c, k)
    oe = json.loads((out / "train.json").read_text())["output_error"]
    assert oe["outputs"] == list(O._models.HFB320_OUTPUTS)
    assert oe["final_cost"][0] == pytest.approx(float(lib.result.cost[0]), rel=1e-9)
    assert oe["final_cost"][0] < oe["start_cost"][0]
    assert (out / "segment_0.png").is_file() and (out / "derivatives.md").is_file()
    assert tuple(load_model(out / "model.npz").model.outputs) == N.LONGITUDINAL_OUTPUTS
    for args, words in ((("--inputs", "beta,pstar,rstar,da,dr,alpha"), ("--inputs beta", "vhat,alpha,qhat,de")),
                        (("--ay", "sensor"), ("--ay sensor", "lateral equations only")),
                        (("--oe-tol", 1e-6), ("--oe-tol", "gauss-newton"))):
        e = run_cli("fit", csv, "--by", "output-error", "--outputs", "CD,CL,Cm", *args,
                    "-o", tmp_path / "bad")
        _one_line_cli(e, words, tmp_path / "bad")
    e = run_cli("fit", csv, "--by", "output-error", "--outputs", "CD,CL", "-o", tmp_path / "bad")
    _one_line_cli(e, ("--outputs CD,CL:", "--outputs CD,CL,Cm"), tmp_path / "bad")
    # the lateral equations (the default channels) on this CSV: the missing channel, named
    e = run_cli("fit", csv, "--by", "output-error", "-o", tmp_path / "bad")
    _one_line_cli(e, ("no channel 'beta'", "h.csv"), tmp_path / "bad")
    # a flight of another aircraft (its sidecar says so) is refused: the equations are the HFB-320's
    side = json.loads(csv.with_suffix(".json").read_text())
    other = tmp_path / "other.csv"
    other.write_text(csv.read_text())
    other.with_suffix(".json").write_text(json.dumps(side | {"aircraft_name": "ATTAS"}))
    e = run_cli("fit", other, "--by", "output-error", "--outputs", "CD,CL,Cm", "-o", tmp_path / "bad")
    _one_line_cli(e, ("other.csv", "HFB-320", "ATTAS"), tmp_path / "bad")


def _one_line_cli(r, words, out):
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert all(w in r.stderr for w in words), (words, r.stderr)
    assert "Traceback" not in r.stderr and not out.exists()
