"""Neural output error: the paper's network trained inside the lateral equations of motion.

Small sizes: short pieces of the noise-free twin's aileron and rudder manoeuvres, few iterations.
The tests that train (a coefficient fit, then output error: two programs to compile, about a
minute on 2 cores) are marked slow and share one compiled training program (the same shapes and
configuration); the fast lane checks the gradient, the model and the errors on an untrained
network.
"""

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from aeroderiv_jax import AeroderivError
from aeroderiv_jax import neural_oem as N
from aeroderiv_jax.aircraft import ATTAS
from aeroderiv_jax.fitting import FitConfig, fit_flight
from aeroderiv_jax.oem import lateral_6dof_data
from aeroderiv_jax.sim import manoeuvres_by_name, simulate_flight
from aeroderiv_jax.train import Status

ITERS = 15
KEYS = ("CY_beta", "CY_p", "CY_r", "CY_dr", "Cl_beta", "Cl_p", "Cl_r", "Cl_da", "Cl_dr",
        "Cn_beta", "Cn_p", "Cn_r", "Cn_dr")


@pytest.fixture(scope="module")
def twin():
    """The noise-free twin, bank-to-bank and rudder doublet, 6 s of each (2 segments)."""
    f = simulate_flight(noise=None, manoeuvres=manoeuvres_by_name(["ail", "rud"]))
    return f.select(np.r_[140:290, 751 + 150:751 + 300])


@pytest.fixture(scope="module")
def start(twin):
    """The paper's networks fitted on the coefficients, briefly (a rough start), 2 seeds."""
    return fit_flight(twin, FitConfig(iterations=150, seeds=2))


@pytest.fixture(scope="module")
def untrained(twin):
    """The paper's networks (2 seeds) at their initial weights with the coefficient fit's Eq. 13
    scalings, no training: for the tests that need a network, not a fit (fast lane)."""
    from aeroderiv_jax.fitting import init_seed_params, prepare_arrays
    from aeroderiv_jax.nn import Model, fit_scaling

    cfg = FitConfig(seeds=2)
    X, Y = prepare_arrays(twin, cfg.inputs, cfg.outputs)
    layout, _, params = init_seed_params(cfg, X.shape[1], Y.shape[1])
    return Model(params, fit_scaling(X, cfg.inputs), fit_scaling(Y, cfg.outputs), cfg.inputs,
                 cfg.outputs, cfg.gain, layout)


@pytest.fixture(scope="module")
def trained(twin, start):
    data = lateral_6dof_data(twin)
    return N.train_output_error(start.model, data, ATTAS, N.NeuralOemConfig(iterations=ITERS))


def _problem(twin, net, x0="estimate"):
    from aeroderiv_jax.neural_oem import _train

    data = lateral_6dof_data(twin)
    cfg = N.NeuralOemConfig(x0=x0)
    model, template, params, args, _ = _train._problem(net, data, ATTAS, cfg, 9.80665)
    p = jax.tree_util.tree_map(lambda a: a[0], params)
    kw = dict(model=model, template=template, dt=data.dt)
    return p, args, kw


@pytest.mark.slow
def test_gradient_through_integration_equals_central_differences(twin, untrained):
    """Reverse mode through the RK4 recursion against central differences, float64, 1e-6
    relative: along random directions in all weights and initial states, and per weight of the
    output layer."""
    from _gradcheck import check_directional

    p, args, kw = _problem(twin, untrained)
    p = dict(p, dx0=p["dx0"] + 0.3)  # initial states off the data: their gradient is not ~0
    J, g, cost = check_directional(lambda q: N.output_error_cost(q, args, **kw), p, seed=0)
    eps = np.finfo(np.float64).eps
    last = p["w"][-1]  # (3 outputs, 14, 1): every weight of the output layers
    for idx in [(0, 0, 0), (1, 5, 0), (2, 13, 0)]:
        e = np.zeros(last.shape)
        e[idx] = 1.0
        h = eps ** (1 / 3) * max(1.0, abs(float(last[idx])))
        plus = dict(p, w=p["w"][:-1] + (last + h * e,))
        minus = dict(p, w=p["w"][:-1] + (last - h * e,))
        fd = (cost(plus) - cost(minus)) / (2 * h)
        ad = float(g["w"][-1][idx])
        assert abs(fd - ad) <= 1e-6 * max(abs(ad), float(jnp.max(jnp.abs(g["w"][-1])))), (idx, fd, ad)


@pytest.mark.slow
def test_training_from_the_coefficient_fit_lowers_the_output_error_cost(trained):
    r = trained
    assert r.status.shape == (2,) and r.ok.all(), r.message
    assert np.all(r.cost < r.start_cost)
    h = r.history[:, : ITERS + 1]
    assert np.all(np.diff(h, axis=1) <= 0)  # SCG accepts only steps that lower J
    assert np.allclose(h[:, 0], r.start_cost)
    # the recorded cost is J of the returned weights and initial states (one program, again)
    v = np.concatenate(r.z)[None] - np.concatenate(r.y, axis=1)
    J = 0.5 * np.sum(np.log(np.mean(v * v, axis=1)), axis=1)
    np.testing.assert_allclose(J, r.cost, rtol=1e-10)
    assert r.x0.shape == (2, 2, 4) and r.memory.get("total", 1) > 0


@pytest.mark.slow
def test_derivatives_tables_and_hessians(trained, twin):
    t = N.neural_oem_tables(trained)
    assert set(KEYS) <= set(t["PDM"]) and set(KEYS) <= set(t["PDM_seeds"])
    assert all(np.isfinite(t["PDM"][k]["avg"]) for k in KEYS)
    X = N.segment_regressors(trained.data, ATTAS)
    assert X.shape == (sum(z.shape[0] for z in trained.z), 5)
    np.testing.assert_allclose(X[:, 1], np.concatenate([twin["pstar"][s] for s in twin.segment_slices()]),
                               rtol=1e-12)
    H = N.neural_oem_hessians(trained)
    assert set(H) == {"CY", "Cl", "Cn"} and len(H["Cl"]) == 15


@pytest.mark.slow
def test_a_diverging_start_is_a_status_not_an_exception(twin, start):
    huge = start.model.params[:-1] + (start.model.params[-1] * 1e300,)
    r = N.train_output_error(start.model.replace(params=huge), lateral_6dof_data(twin), ATTAS,
                             N.NeuralOemConfig(iterations=ITERS))
    assert np.all(r.status == int(Status.NONFINITE)) and not r.ok.any()
    assert np.all(r.iterations == 0)


@pytest.mark.slow
def test_gauss_newton_step_is_the_least_squares_solution_of_the_linearised_problem(twin, untrained):
    """The Gauss-Newton program's (J, F, G) and its damped step against NumPy: the outputs'
    Jacobian S (jax.jacfwd of simulate_all, traced here on its own), the residuals whitened by
    R^-1/2 (R the diagonal residual covariance), np.linalg.lstsq of the damped linearised problem
    min |b - A delta|^2 + lambda |D delta|^2 (D = sqrt(diag F)). Undamped (lambda = 0) the
    normal equations of this nearly singular F do not reproduce the least-squares fit (measured:
    entries of S delta off by 10-20%), hence the small default damping lm_lambda."""
    from jax.flatten_util import ravel_pytree

    from aeroderiv_jax.neural_oem import _gauss_newton

    p, args, kw = _problem(twin, untrained)
    cfg = N.NeuralOemConfig(method="gauss-newton")
    lin, _, _, unravel = _gauss_newton._gn_programs(kw["model"], kw["template"], kw["dt"], cfg, p, args)
    flat = ravel_pytree(p)[0]
    J, F, G = (np.asarray(a) for a in lin(flat, *args))
    np.testing.assert_allclose(J, float(N.output_error_cost(p, args, **kw)), rtol=1e-12)
    y = np.asarray(N.simulate_all(p, args, **kw))
    S = np.asarray(jax.jit(jax.jacfwd(lambda f: N.simulate_all(unravel(f), args, **kw)))(flat))
    v = np.asarray(args[-1]) - y
    w = 1.0 / np.sqrt(np.mean(v * v, axis=0))
    A = (S * w[None, :, None]).reshape(-1, flat.size)
    b = (v * w).ravel()
    np.testing.assert_allclose(F, A.T @ A, rtol=1e-9, atol=1e-9 * np.abs(F).max())
    np.testing.assert_allclose(G, A.T @ b, rtol=1e-9, atol=1e-9 * np.abs(G).max())
    D = np.sqrt(np.diag(F))
    for lam in (cfg.lm_lambda, 1e-4):
        aug = np.vstack([A, np.sqrt(lam) * np.diag(D)])
        x = np.linalg.lstsq(aug, np.concatenate([b, np.zeros(flat.size)]), rcond=None)[0]
        delta = _gauss_newton.damped_step(F, G, lam)
        np.testing.assert_allclose(A @ delta, A @ x, atol=1e-6 * np.linalg.norm(A @ x))
    # more damping, a worse fit of the linearised problem (towards scaled steepest descent)
    delta = _gauss_newton.damped_step(F, G, cfg.lm_lambda)
    d1, d2 = (_gauss_newton.damped_step(F, G, lam) for lam in (1e-2, 1e2))
    assert np.linalg.norm(b - A @ delta) <= np.linalg.norm(b - A @ d1) <= np.linalg.norm(b - A @ d2)


@pytest.mark.slow
def test_gauss_newton_from_the_coefficient_fit_lowers_the_output_error_cost(twin, start):
    """method="gauss-newton" (R held per step, Levenberg-Marquardt damping): the cost falls at
    every accepted step, the result's cost is J of its weights, and its reported gradient is the
    reverse-mode gradient of J there. The small noise-free case does not converge (the network
    keeps fitting the exact data: J falls without a floor), so no stationarity is asserted."""
    from jax.flatten_util import ravel_pytree

    data = lateral_6dof_data(twin)
    r = N.train_output_error(start.model, data, ATTAS,
                             N.NeuralOemConfig(method="gauss-newton", iterations=ITERS))
    assert r.ok.all() and np.all(r.cost < r.start_cost), r.message
    h = r.history[:, : ITERS + 1]
    assert np.all(np.diff(h, axis=1) <= 0) and np.allclose(h[:, 0], r.start_cost)
    v = np.concatenate(r.z)[None] - np.concatenate(r.y, axis=1)
    J = 0.5 * np.sum(np.log(np.mean(v * v, axis=1)), axis=1)
    np.testing.assert_allclose(J, r.cost, rtol=1e-10)
    p, args, kw = _problem(twin, r.model)
    p = dict(w=jax.tree_util.tree_map(lambda a: a[0], r.model.params),
             dx0=(jnp.asarray(r.x0[0]) - args[2]) / args[3])
    g = ravel_pytree(jax.grad(lambda q: N.output_error_cost(q, args, **kw))(p))[0]
    np.testing.assert_allclose(r.gradient[0], g, rtol=1e-6, atol=1e-6 * float(jnp.max(jnp.abs(g))))


@pytest.mark.slow
def test_gauss_newton_diverging_start_is_a_status(twin, start):
    huge = start.model.params[:-1] + (start.model.params[-1] * 1e300,)
    r = N.train_output_error(start.model.replace(params=huge), lateral_6dof_data(twin), ATTAS,
                             N.NeuralOemConfig(method="gauss-newton", iterations=ITERS))
    assert np.all(r.status == int(Status.NONFINITE)) and not r.ok.any()
    assert np.all(r.iterations == 0)


@pytest.mark.slow
def test_bad_input_is_one_clear_error(twin, untrained):
    with pytest.raises(AeroderivError, match="method"):
        N.NeuralOemConfig(method="adam")
    with pytest.raises(AeroderivError, match="lm_steps"):
        N.NeuralOemConfig(method="gauss-newton", lm_steps=0)
    with pytest.raises(AeroderivError, match="x0"):
        N.NeuralOemConfig(x0="zeros")
    wrong = untrained.replace(inputs=("alpha", "pstar", "rstar", "da", "dr"))
    with pytest.raises(AeroderivError, match="beta, pstar, rstar, da, dr"):
        N.train_output_error(wrong, lateral_6dof_data(twin), ATTAS)


@pytest.mark.slow
def test_the_hybrid_model_is_lateral_6dof_with_the_networks_coefficients(twin, untrained):
    """At any (x, u) the hybrid model's equations are lateral_6dof's with CY, Cl, Cn the
    network's prediction at (beta, p*, r*, da, dr): lateral_6dof with those as constants."""
    from aeroderiv_jax.nn import predict, seed_slice
    from aeroderiv_jax.oem import lateral_6dof

    lin, hyb = lateral_6dof(), N.neural_lateral_6dof(ATTAS)
    net = seed_slice(untrained, 1)
    data = lateral_6dof_data(twin)
    for k in (0, 77):
        x, u = jnp.asarray(data.z[1][k, :4]), jnp.asarray(data.u[1][k])
        b, V = ATTAS.span, u[2]
        c = predict(net, jnp.stack([x[0], x[1] * b / (2 * V), x[2] * b / (2 * V), u[0], u[1]]))
        th = {n: 0.0 for n in lin.start}
        th.update(CY_0=c[0], Cl_0=c[1], Cn_0=c[2])
        np.testing.assert_allclose(hyb.state(x, u, net), lin.state(x, u, th), rtol=1e-13, atol=1e-15)
        np.testing.assert_allclose(hyb.output(x, u, net), lin.output(x, u, th), rtol=1e-13, atol=1e-15)


def test_the_hybrid_sensor_output_is_the_cg_value_carried_by_the_lever_arm(twin, untrained):
    """ay="sensor": the hybrid model's fifth output (ay_acc) carried back to the CG by the
    coefficient chain's NumPy transfer (flight._coefficients.accel_to_cg, with the model's own
    pdot and rdot) is the CG model's ay; the states and the other outputs are the CG model's;
    and it is lateral_6dof(ay="sensor") with the network's coefficients as constants."""
    from aeroderiv_jax.flight._coefficients import accel_to_cg
    from aeroderiv_jax.nn import predict, seed_slice
    from aeroderiv_jax.oem import lateral_6dof

    cg, sensor = N.neural_lateral_6dof(ATTAS), N.neural_lateral_6dof(ATTAS, ay="sensor")
    assert sensor.outputs[-1] == "ay_acc" and cg.outputs[-1] == "ay"
    lin = lateral_6dof(ay="sensor")
    net = seed_slice(untrained, 0)
    data = lateral_6dof_data(twin, ay="sensor")
    for k in (3, 120):
        x, u = jnp.asarray(data.z[0][k, :4]), jnp.asarray(data.u[0][k])
        y_cg, y_s = np.asarray(cg.output(x, u, net)), np.asarray(sensor.output(x, u, net))
        xdot = np.asarray(sensor.state(x, u, net))
        np.testing.assert_array_equal(xdot, np.asarray(cg.state(x, u, net)))
        np.testing.assert_array_equal(y_s[:4], y_cg[:4])
        omega = np.array([[float(x[1]), float(u[5]), float(x[2])]])
        omega_dot = np.array([[xdot[1], 0.3, xdot[2]]])  # qdot does not enter the y component
        back = accel_to_cg(np.array([[0.1, y_s[4], -9.0]]), omega, omega_dot, ATTAS.accelerometer)
        np.testing.assert_allclose(back[0, 1], y_cg[4], rtol=0, atol=1e-12 * max(1.0, abs(y_cg[4])))
        b, V = ATTAS.span, u[2]
        c = predict(net, jnp.stack([x[0], x[1] * b / (2 * V), x[2] * b / (2 * V), u[0], u[1]]))
        th = {n: 0.0 for n in lin.start}
        th.update(CY_0=c[0], Cl_0=c[1], Cn_0=c[2])
        np.testing.assert_allclose(y_s, lin.output(x, u, th), rtol=1e-13, atol=1e-15)
    with pytest.raises(AeroderivError, match="ay must be 'cg' or 'sensor'"):
        N.neural_lateral_6dof(ATTAS, ay="acc")
    with pytest.raises(AeroderivError, match="ay="):
        N.NeuralOemConfig(ay="CG")


@pytest.mark.slow
def test_twin_check_small(twin):
    """The twin, noise-free; the start is the paper's coefficient fit through the paper's chain
    (its bias is in the start), output error on 2 x 6 s of the exact CG channels, 40 iterations.
    Truth-based: the derivatives the short manoeuvres determine well (CY_beta, Cl_beta, Cl_p,
    Cl_da, Cn_beta, Cn_dr) are within 5% of the truth after training, and the output-error cost
    fell. A sanity check that the training keeps the network physical, not an accuracy claim:
    on this machine 40 iterations move the derivatives by tenths of a percent (the twin
    benchmark, benchmarks/README.md)."""
    full = simulate_flight(noise=None, manoeuvres=manoeuvres_by_name(["ail", "rud"]))
    truth = full.meta["truth"]
    from aeroderiv_jax.flight import coefficients_from_raw

    coef = coefficients_from_raw(full, ATTAS, chain="paper")
    fit = N.fit_output_error(coef, twin, ATTAS, fit_config=FitConfig(iterations=3000, seeds=1),
                             config=N.NeuralOemConfig(iterations=40))
    r = fit.result
    assert r.ok.all() and np.all(r.cost < r.start_cost)
    for k in ("CY_beta", "Cl_beta", "Cl_p", "Cl_da", "Cn_beta", "Cn_dr"):
        assert abs(fit.tables["PDM"][k]["avg"] / truth[k] - 1) <= 0.05, (k, fit.tables["PDM"][k], truth[k])


@pytest.mark.slow
def test_cli_fit_by_output_error(tmp_path, twin):
    from _cli import run_cli

    from aeroderiv_jax.flight import write_csv

    path = tmp_path / "flight.csv"
    write_csv(path, twin, sidecar=True)
    out = tmp_path / "oe"
    # the accelerometer's ay (the default, at the CG, is what the library tests above train)
    r = run_cli("fit", path, "--by", "output-error", "--iterations", 60, "--seeds", 2,
                "--oe-iterations", ITERS, "--ay", "sensor", "-o", out)
    assert r.returncode == 0, r.stderr
    doc = json.loads((out / "derivatives.json").read_text())
    assert doc["by"] == "output-error" and {"PDM", "PDM_coefficients", "EEM", "truth"} <= set(doc)
    train = json.loads((out / "train.json").read_text())
    oe = train["output_error"]
    assert oe["outputs"] == ["beta", "p", "r", "phi", "ay_acc"] and oe["config"]["ay"] == "sensor"
    assert len(oe["final_cost"]) == 2 and all(c <= s for c, s in zip(oe["final_cost"], oe["start_cost"]))
    assert (out / "model.npz").is_file()
    assert (out / "segment_0.png").is_file() and (out / "segment_1.png").is_file()
    from aeroderiv_jax import load_model

    assert load_model(out / "model.npz").model.params[0].shape[0] == 2


@pytest.mark.slow
def test_cli_names_the_missing_channels(tmp_path, twin):
    from _cli import run_cli

    from aeroderiv_jax.flight import write_csv

    bad = twin.select(slice(0, 300))
    del bad.channels["phi"]
    del bad.channels["ay"]
    path = tmp_path / "bad.csv"
    write_csv(path, bad)
    r = run_cli("fit", path, "--by", "output-error", "-o", tmp_path / "o")
    assert r.returncode == 2 and "Traceback" not in r.stderr
    lines = [ln for ln in r.stderr.strip().splitlines() if ln.strip()]
    assert len(lines) == 1 and "phi" in lines[0] and "ay" in lines[0], r.stderr
    assert not (tmp_path / "o").exists()


def test_cli_oe_tol_only_with_gauss_newton(tmp_path, twin, capsys):
    """--oe-tol is the Gauss-Newton convergence test's: with another method, or not positive, one
    line naming the option, exit 2, before any training or output."""
    from aeroderiv_jax.cli import main
    from aeroderiv_jax.flight import write_csv

    path = tmp_path / "flight.csv"
    write_csv(path, twin, sidecar=True)
    for extra in (["--oe-tol", "1e-6"], ["--oe-method", "gauss-newton", "--oe-tol", "-1"]):
        assert main(["fit", str(path), "--by", "output-error", *extra, "-o", str(tmp_path / "o")]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "--oe-tol" in err[0] and "gauss-newton" in err[0], err
        assert not (tmp_path / "o").exists()


def test_an_interrupted_coefficient_fit_stops_before_the_output_error_training(monkeypatch):
    """A Ctrl-C during the coefficient fit (a member ending INTERRUPTED) raises
    KeyboardInterrupt in the library's steps (which `aeroderiv fit --by output-error` runs), so
    no output-error training starts from a cut-short start; a start that ran to its end goes
    on."""
    from types import SimpleNamespace

    from aeroderiv_jax.neural_oem import _fit as F
    from aeroderiv_jax.train import Status

    calls = []

    def start(status):
        return lambda *a, **k: SimpleNamespace(train=SimpleNamespace(status=np.array(status)),
                                               model=None)

    monkeypatch.setattr(F, "train_output_error", lambda *a, **k: calls.append("oe") or 0 / 0)
    monkeypatch.setattr(F, "fit_flight", start([[int(Status.MAX_STEPS), int(Status.INTERRUPTED)]]))
    with pytest.raises(KeyboardInterrupt, match="coefficient fit was interrupted"):
        F._fit_and_train("lateral_6dof", None, None, None, None, F.NeuralOemConfig(), None, False)
    assert calls == []
    monkeypatch.setattr(F, "fit_flight", start([[int(Status.MAX_STEPS), int(Status.CONVERGED)]]))
    with pytest.raises(ZeroDivisionError):  # it went on to the (stubbed) output-error training
        F._fit_and_train("lateral_6dof", None, None, None, None, F.NeuralOemConfig(), None, False)
    assert calls == ["oe"]
