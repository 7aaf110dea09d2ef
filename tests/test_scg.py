"""SCG (Sec. II.C) against a plain NumPy transcription of the printed steps, linear algebra and
known minima; the readings of the printed text decided in aeroderiv_jax/train/_scg.py."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from _bounds import U, gamma, quadratic_cost_bound
from aeroderiv_jax import AeroderivError
from aeroderiv_jax.train import ScgConfig, Status, scg_init, scg_run, scg_step

EPS = np.finfo(np.float64).eps


# ---------------------------------------------------------------- problems, written against xp


def rosenbrock(x, xp):
    return (1 - x[0]) ** 2 + 100 * (x[1] - x[0] ** 2) ** 2


def rosenbrock_grad(x, xp):
    return xp.stack([-2 * (1 - x[0]) - 400 * x[0] * (x[1] - x[0] ** 2), 200 * (x[1] - x[0] ** 2)])


WAVY_C = np.array([0.7, -0.4, 1.1, 0.2])


def wavy(x, xp):
    """Non-convex: negative curvature near 0 (exercises step 4 and failed steps)."""
    coupling = 0.5 * (x[0] * x[1] + x[2] * x[3])
    return xp.sum(xp.cos(3 * x)) + 0.1 * xp.sum((x - WAVY_C) ** 2) + coupling


def wavy_grad(x, xp):
    swap = xp.stack([x[1], x[0], x[3], x[2]])
    return -3 * xp.sin(3 * x) + 0.2 * (x - WAVY_C) + 0.5 * swap


def rosenbrock_rounding(m):
    """Bound on the rounding of any evaluation of rosenbrock where |x| <= m: a = 1 - x0 errs by
    u (1 + m0), d = x1 - x0^2 by u (m1 + 2 m0^2); a^2 + 100 d^2 by 2|a| e_a + 200 |d| e_d plus
    three roundings (square, times 100, sum) of at most (1 + m0)^2 + 100 (m1 + m0^2)^2."""
    a, d = 1 + m[0], m[1] + m[0] ** 2
    return 2 * a * U * a + 200 * d * U * (m[1] + 2 * m[0] ** 2) + 3 * U * (a**2 + 100 * d**2)


def wavy_rounding(m):
    """The same for wavy: cos(3x) errs by u |3x| (argument, slope <= 1) plus 4 ulp (NumPy's and
    XLA's cos); the rest are sums and products of at most 12 terms (gamma(12) of their sizes)."""
    terms = 4 + 0.1 * np.sum((m + np.abs(WAVY_C)) ** 2) + 0.5 * (m[0] * m[1] + m[2] * m[3])
    return np.sum(3 * U * m + 4 * EPS) + gamma(12) * terms


ROUNDING = {rosenbrock: rosenbrock_rounding, wavy: wavy_rounding}


def as_jax(value, gradient):
    """The same problem for JAX, its gradient given by the same analytic formula."""

    @jax.custom_jvp
    def f(x):
        return value(x, jnp)

    @f.defjvp
    def f_jvp(primals, tangents):
        (x,), (t,) = primals, tangents
        return f(x), gradient(x, jnp) @ t

    return f


# ---------------------------------------------------------------- NumPy transcription


def numpy_scg(value, gradient, w0, n_iter, sigma=1e-4, lambda_1=1e-6, step8="old", restart=None):
    """Steps 1-9 of Sec. II.C, with the readings documented in _scg.py: the else of step 7
    belongs to Delta >= 0; step 8 divides by |p_k|^2 (step8="old") or |p_(k+1)|^2 ("new");
    every pass is an iteration; the restart counts successful steps."""
    np_value = lambda w: value(w, np)  # noqa: E731
    np_grad = lambda w: gradient(w, np)  # noqa: E731
    w = np.array(w0, dtype=np.float64)
    N = restart or w.size
    r = -np_grad(w)
    p = r.copy()
    lam, lam_bar, success, n_succ, delta = lambda_1, 0.0, True, 0, None
    E = np_value(w)
    iterates, costs, log = [w.copy()], [E], []
    for _ in range(n_iter):
        pp = p @ p
        if success:  # step 2
            sigma_k = sigma / np.sqrt(pp)
            s = (np_grad(w + sigma_k * p) - np_grad(w)) / sigma_k
            delta = p @ s
        delta = delta + (lam - lam_bar) * pp  # step 3
        step4 = bool(delta <= 0)
        if step4:  # step 4
            lam_bar = 2 * (lam - delta / pp)
            delta = -delta + lam * pp
            lam = lam_bar
        mu = p @ r  # step 5
        alpha = mu / delta
        E_trial = np_value(w + alpha * p)  # step 6
        Delta = 2 * delta * (E - E_trial) / mu**2
        dE = E - E_trial
        pp8 = pp
        if Delta >= 0:  # step 7
            w = w + alpha * p
            r_old, r = r, -np_grad(w)
            E = E_trial
            lam_bar = 0.0
            success = True
            n_succ += 1
            if n_succ % N == 0:
                p_new = r
            else:
                beta = (r @ r - r @ r_old) / mu
                p_new = r + beta * p
            if step8 == "new":
                pp8 = p_new @ p_new
            p = p_new
            if Delta >= 0.75:
                lam = lam / 4
        else:
            lam_bar = lam
            success = False
        if Delta < 0.25:  # step 8
            lam = lam + delta * (1 - Delta) / pp8
        iterates.append(w.copy())
        costs.append(E)
        log.append(dict(Delta=Delta, success=success, step4=step4, lam=lam, dE=dE))
    return np.array(iterates), np.array(costs), log


def jax_iterates(fun, w0, n_iter, config):
    init = jax.jit(lambda w: scg_init(fun, w, config))
    step = jax.jit(lambda s: scg_step(fun, s, config))
    state = init(jnp.asarray(w0, jnp.float64))
    states = [state]
    for _ in range(n_iter):
        state = step(state)
        states.append(state)
    return states


# Differences between the two transcriptions come from rounding only: XLA and NumPy order
# floating-point operations differently (relative differences of a few eps in every cost and
# gradient), and step 2's finite difference divides gradient differences by sigma_k = sigma/|p|,
# so the curvature agrees to about eps/sigma. A dozen iterations of this smooth, well-scaled
# map amplify that by less than 100.
ITERATE_RTOL = 100 * EPS / 1e-4


@pytest.mark.parametrize("step8", ["old", "new"])
@pytest.mark.parametrize(
    "problem, w0",
    [((rosenbrock, rosenbrock_grad), [-1.2, 1.0]), ((wavy, wavy_grad), [0.05, 0.05, 0.05, 0.05])],
    ids=["rosenbrock", "wavy"],
)
@pytest.mark.slow
def test_iterates_match_numpy_transcription(problem, w0, step8):
    value, gradient = problem
    n_iter = 12
    ref_w, ref_E, log = numpy_scg(value, gradient, w0, n_iter, step8=step8)
    states = jax_iterates(as_jax(value, gradient), w0, n_iter, ScgConfig(step8_norm=step8))
    got_w = np.array([s.params for s in states])
    got_E = np.array([s.cost for s in states])
    scale = np.abs(ref_w).max()
    np.testing.assert_allclose(got_w, ref_w, rtol=0, atol=ITERATE_RTOL * scale)
    np.testing.assert_allclose(got_E, ref_E, rtol=ITERATE_RTOL, atol=0)
    # step 7 decides on the sign of E - E_trial: NumPy and XLA (each E within b of exact, b the
    # problem's rounding bound at the largest |w|) agree on it wherever |E - E_trial| > 4 b. A
    # smaller margin is a tie at the cost floor (wavy's last step has E_trial == E, Delta = 0 in
    # NumPy) that another processor's rounding may decide either way: those steps are left out
    # of the comparison, and may come only at the floor
    b = ROUNDING[value](np.abs(ref_w).max(axis=0))
    tie = [abs(e["dE"]) <= 4 * b for e in log]
    assert [bool(s.success) for s, t in zip(states[1:], tie) if not t] == \
        [e["success"] for e, t in zip(log, tie) if not t]
    assert all(abs(E - ref_E[-1]) <= 4 * b for E, t in zip(ref_E[:-1], tie) if t)
    codes = [int(s.status) for s in states]
    assert set(codes) <= {int(Status.RUNNING), int(Status.CONVERGED)}
    # the comparison covers the branches the printed text leaves open
    assert any(e["step4"] for e in log), "step 4 (negative curvature) not exercised"
    if value is rosenbrock:
        assert any(not e["success"] for e in log), "no failed step exercised"
        assert any(0 <= e["Delta"] < 0.75 for e in log), "no step with 0 <= Delta < 0.75"


@pytest.mark.slow
def test_middle_delta_steps_are_accepted():
    """Moller's reading: some Rosenbrock steps have 0 <= Delta < 0.75 and must succeed."""
    _, _, log = numpy_scg(rosenbrock, rosenbrock_grad, [-1.2, 1.0], 40)
    mid = [i for i, e in enumerate(log) if 0 <= e["Delta"] < 0.75]
    assert mid, "no iteration with 0 <= Delta < 0.75 in 40 Rosenbrock steps"
    states = jax_iterates(as_jax(rosenbrock, rosenbrock_grad), [-1.2, 1.0], 40, ScgConfig())
    for i in mid:
        assert bool(states[i + 1].success)
        assert float(states[i + 1].cost) < float(states[i].cost)


def spd_problem(n=10, cond=100.0, seed=0):
    rng = np.random.default_rng(seed)
    Q, _ = np.linalg.qr(rng.normal(size=(n, n)))
    A = Q @ np.diag(np.logspace(0, np.log10(cond), n)) @ Q.T
    A = 0.5 * (A + A.T)
    b = rng.normal(size=n)
    return A, b


@pytest.mark.parametrize("cond", [10.0, 100.0])
@pytest.mark.slow
def test_quadratic_reaches_linear_solution_in_n_steps(cond):
    """With lambda_1 -> 0 SCG is conjugate gradients: n steps in exact arithmetic."""
    n = 10
    A, b = spd_problem(n, cond=cond)
    x_star = np.linalg.solve(A, b)
    fun = lambda x: 0.5 * x @ jnp.asarray(A) @ x - jnp.asarray(b) @ x  # noqa: E731
    out = scg_run(fun, jnp.zeros(n), ScgConfig(lambda_1=1e-15), max_iters=100)
    assert int(out.status) == Status.CONVERGED
    # rounding (also in plain CG: cond 100 needs n + 2 in NumPy) and step 2's finite difference
    # (curvature relative error ~ eps/sigma) cost a few more than n
    assert int(out.iterations) <= n + 3
    # |x - x*| = |A^-1 g| <= |A^-1|_2 |g| and the stop guarantees |g| <= gtol_abs
    bound = float(out.state.gtol_abs) / np.linalg.eigvalsh(A).min()
    assert np.linalg.norm(np.asarray(out.params) - x_star) <= bound
    k = int(out.iterations)
    assert int(out.n_fun) == 1 + k  # one trial per iteration
    # never up: a step is taken only if Delta >= 0, i.e. if its computed cost is not above the
    # previous computed cost, and the history records those very numbers (exact, any processor)
    h = out.history[: k + 1]
    assert np.all(np.diff(h) <= 0)
    # strictly down until the cost reaches its rounding floor: each recorded E is within e of
    # exact (quadratic_cost_bound at |x| <= |x*|: CG iterates from 0 grow in norm towards x*,
    # Steihaug 1983), and a CG step lowers E - E* by at least the steepest-descent share
    # lambda_min / L = 1 / cond of it, so from a cost above E* + 2 e (cond + 1) its decrease
    # exceeds 2 e and shows; the last step (1e-15 at cond 100) may tie
    e = quadratic_cost_bound(A, b, np.full(n, np.linalg.norm(x_star)))
    E_star = -0.5 * b @ x_star
    above = h[:-1] - E_star > 2 * e * (cond + 1)
    assert above[0] and np.all(np.diff(h)[above] < 0)
    assert np.all(np.isnan(out.history[k + 1 :]))
    # every step taken from above that floor succeeds: one trial and one curvature gradient each
    # (the run cut after those steps; a step from the floor is decided by rounding: measured, with
    # XLA held to SSE4_2 the 12th step at cond 100, from E - E* = 8.9e-16, is not a success)
    m = int(np.argmin(above)) if not above.all() else k
    cut = scg_run(fun, jnp.zeros(n), ScgConfig(lambda_1=1e-15), max_iters=m)
    assert int(cut.iterations) == m
    assert int(cut.n_fun) == 1 + m and int(cut.n_grad) == 1 + 2 * m


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.slow
def test_quadratic_default_lambda_reaches_solution_to_cost_precision(seed):
    """lambda_1 = 1e-6 perturbs the first cycle's step lengths by ~lambda_1/lambda_min, so the
    gradient after n steps is only ~1e-5 |g_0|; the restart after N = n successful steps starts
    a second cycle. The run ends CONVERGED, or STALLED when the cost can no longer resolve the
    remaining decrease (E - E* at the rounding level of E)."""
    n = 10
    A, b = spd_problem(n, cond=100.0, seed=seed)
    x_star = np.linalg.solve(A, b)
    E_star = -0.5 * b @ x_star
    fun = lambda x: 0.5 * x @ jnp.asarray(A) @ x - jnp.asarray(b) @ x  # noqa: E731
    out = scg_run(fun, jnp.zeros(n), ScgConfig(), max_iters=100)
    assert int(out.status) in (Status.CONVERGED, Status.STALLED)
    assert int(out.iterations) <= 3 * n
    lmin = np.linalg.eigvalsh(A).min()
    # gradient stop: |x - x*| <= gtol_abs / lambda_min; cost floor: E - E* <= (rounding of an
    # n-term sum, a few n eps |E*|) and E - E* >= lambda_min |x - x*|^2 / 2
    bound = max(float(out.state.gtol_abs) / lmin, np.sqrt(2 * 4 * n * EPS * abs(E_star) / lmin))
    assert np.linalg.norm(np.asarray(out.params) - x_star) <= bound


@pytest.mark.slow
def test_rosenbrock_reaches_minimum():
    fun = as_jax(rosenbrock, rosenbrock_grad)
    out = scg_run(fun, jnp.array([-1.2, 1.0]), ScgConfig(), max_iters=500)
    assert int(out.status) == Status.CONVERGED
    H = np.array([[802.0, -400.0], [-400.0, 200.0]])  # Hessian at (1, 1)
    # first order |x - x*| <= |H^-1| |g|; the factor 2 covers the second-order term this close
    bound = 2 * float(out.state.gtol_abs) / np.linalg.eigvalsh(H).min()
    assert np.linalg.norm(np.asarray(out.params) - 1.0) <= bound


@pytest.mark.slow
def test_exact_hvp_agrees_with_finite_difference_on_quadratic():
    n = 10
    A, b = spd_problem(n, seed=3)
    fun = lambda x: 0.5 * x @ jnp.asarray(A) @ x - jnp.asarray(b) @ x  # noqa: E731
    x0 = jnp.asarray(np.random.default_rng(1).normal(size=n))
    fd_cfg, ex_cfg = ScgConfig(hvp="fd"), ScgConfig(hvp="exact")
    states = jax_iterates(fun, x0, n, fd_cfg)
    step_fd = jax.jit(lambda s: scg_step(fun, s, fd_cfg))
    step_ex = jax.jit(lambda s: scg_step(fun, s, ex_cfg))
    lmin = np.linalg.eigvalsh(A).min()
    for s in states:
        if int(s.status) != Status.RUNNING:
            break
        a, e = step_fd(s), step_ex(s)
        # step 2 on a quadratic: (g(w + sigma_k p) - g(w)) / sigma_k = A p but for the rounding
        # of the two gradients, eps |A| |w| each, divided by sigma_k = sigma / |p|
        w_scale = np.abs(np.asarray(s.params)).max() + np.abs(np.linalg.solve(A, b)).max()
        err = 4 * EPS * np.linalg.norm(A, 2) * w_scale * np.linalg.norm(s.p) / 1e-4
        p = np.asarray(s.p)
        curvature = float(p @ A @ p)
        assert abs(float(a.delta) - float(e.delta)) <= np.linalg.norm(p) * err + 4 * EPS * curvature
        # the step alpha p then differs by the same relative amount of delta (delta >= lmin|p|^2)
        rel = np.linalg.norm(p) * err / (lmin * float(p @ p)) + 4 * EPS
        step_len = np.linalg.norm(np.asarray(e.params) - np.asarray(s.params))
        diff = np.linalg.norm(np.asarray(a.params) - np.asarray(e.params))
        assert diff <= rel * step_len + 4 * EPS * w_scale
    # and the exact option solves the problem (the finite-difference default: tests above)
    out = scg_run(fun, x0, ex_cfg, max_iters=50)
    x_star = np.linalg.solve(A, b)
    assert int(out.status) in (Status.CONVERGED, Status.STALLED)
    tol = max(float(out.state.gtol_abs) / lmin, np.sqrt(2 * 4 * n * EPS * abs(b @ x_star) / lmin))
    assert np.linalg.norm(np.asarray(out.params) - x_star) <= tol


@pytest.mark.slow
def test_zero_gradient_at_start_converges_at_iteration_zero():
    c = jnp.array([0.3, -1.0, 2.0])
    out = scg_run(lambda x: jnp.sum((x - c) ** 2), c, ScgConfig(), max_iters=20)
    assert int(out.status) == Status.CONVERGED
    assert int(out.iterations) == 0
    np.testing.assert_array_equal(np.asarray(out.params), np.asarray(c))
    assert out.history[0] == 0.0 and np.all(np.isnan(out.history[1:]))
    assert int(out.n_fun) == 1


@pytest.mark.slow
def test_nan_cost_at_start_is_nonfinite_not_converged():
    data = jnp.array([1.0, jnp.nan, 2.0])
    out = scg_run(lambda x: jnp.sum((x - data) ** 2), jnp.zeros(3), ScgConfig(), max_iters=20)
    assert int(out.status) == Status.NONFINITE
    assert int(out.iterations) == 0
    assert np.all(np.isfinite(np.asarray(out.params)))


@pytest.mark.slow
def test_nan_mid_run_keeps_last_finite_params():
    # minimum at x0 = 10 lies beyond the domain x0 < 4 of the sqrt: the long first step
    # leaves it, the cost turns NaN and SCG must stop there with the previous iterate
    def fun(x):
        return (x[0] - 10.0) ** 2 + x[1] ** 2 + jnp.sqrt(4.0 - x[0])

    out = scg_run(fun, jnp.array([0.0, 1.0]), ScgConfig(), max_iters=50)
    assert int(out.status) == Status.NONFINITE
    k = int(out.iterations)
    assert np.all(np.isfinite(np.asarray(out.params))) and float(out.params[0]) < 4.0
    assert np.all(np.isfinite(out.history[: k + 1])) and np.all(np.isnan(out.history[k + 1 :]))
    # fun op by op here against the jitted loop's evaluation (another XLA program): each within
    # 5u E of exact - (x0 - 10)^2 three roundings, x1^2 one, sqrt(4 - x0) one and a half, the two
    # sums one each, all terms >= 0 - so within 10u = 5 eps of each other
    assert float(out.cost) == pytest.approx(float(fun(out.params)), rel=5 * EPS)


@pytest.mark.slow
def test_cost_floor_stops_with_stalled_before_overflow():
    # inconsistent least squares with no gradient tolerance: the cost reaches its rounding
    # floor, after which the printed rules grow lambda without bound
    rng = np.random.default_rng(5)
    B = rng.normal(size=(30, 4))
    c = rng.normal(size=30)
    fun = lambda x: 0.5 * jnp.sum((jnp.asarray(B) @ x - jnp.asarray(c)) ** 2)  # noqa: E731
    out = scg_run(fun, jnp.zeros(4), ScgConfig(gtol=0.0), max_iters=2000)
    assert int(out.status) == Status.STALLED
    assert int(out.iterations) < 2000
    assert np.isfinite(float(out.state.lam)) and np.all(np.isfinite(np.asarray(out.params)))
    x_star = np.linalg.lstsq(B, c, rcond=None)[0]
    E_star = 0.5 * np.sum((B @ x_star - c) ** 2)
    # at the floor E - E* is rounding of E (a few eps E*); E - E* = 0.5 d^T B^T B d bounds d
    lmin = np.linalg.eigvalsh(B.T @ B).min()
    tol = np.sqrt(2 * 100 * EPS * E_star / lmin)
    assert np.linalg.norm(np.asarray(out.params) - x_star) <= tol


def running_prefix(states):
    out = []
    for s in states:
        out.append(s)
        if int(s.status) != Status.RUNNING:
            break
    return out


@pytest.mark.slow
def test_failed_pass_counts_as_iteration_and_repeats_cost():
    fun = as_jax(rosenbrock, rosenbrock_grad)
    x0 = [-1.2, 1.0]
    states = running_prefix(jax_iterates(fun, x0, 25, ScgConfig()))
    assert len(states) == 26
    failed = [i for i in range(1, len(states)) if not bool(states[i].success)]
    assert len(failed) >= 2
    for i in failed:
        assert int(states[i].k) == i
        np.testing.assert_array_equal(np.asarray(states[i].params),
                                      np.asarray(states[i - 1].params))
        assert float(states[i].cost) == float(states[i - 1].cost)
        # the pass after a failure skips step 2: one trial gradient, no curvature gradient
        if i + 1 < len(states):
            assert int(states[i + 1].n_grad) - int(states[i].n_grad) == 1
    n_ok = sum(bool(s.success) for s in states[1:])
    assert int(states[-1].n_success) == n_ok == 25 - len(failed)
    # the history of a run records the repeated cost at the failed passes (exactly: a copy
    # within one program); scg_run is one jitted loop, the states above come from separately
    # jitted steps (other XLA programs), so the two agree to the rounding SCG amplifies
    out = scg_run(fun, jnp.asarray(x0), ScgConfig(), max_iters=25)
    np.testing.assert_allclose(out.history, np.array([float(s.cost) for s in states]),
                               rtol=ITERATE_RTOL, atol=0)
    for i in failed:
        assert out.history[i] == out.history[i - 1]
    assert int(out.iterations) == 25 and int(out.status) == Status.MAX_STEPS


@pytest.mark.slow
def test_restart_after_every_n_successful_steps():
    n_restart = 3
    fun = as_jax(rosenbrock, rosenbrock_grad)
    states = running_prefix(jax_iterates(fun, [-1.2, 1.0], 30, ScgConfig(restart_every=n_restart)))
    restarts = 0
    for prev, s in zip(states[:-1], states[1:]):
        if not bool(s.success):
            np.testing.assert_array_equal(np.asarray(s.p), np.asarray(prev.p))
        elif int(s.n_success) % n_restart == 0:
            np.testing.assert_array_equal(np.asarray(s.p), np.asarray(s.r))
            restarts += 1
        else:
            assert not np.array_equal(np.asarray(s.p), np.asarray(s.r))
    assert restarts >= 3
    # a failed pass in between does not shift the cycle: restarts sit at n_success = 3, 6, 9...
    assert any(not bool(s.success) for s in states[1:])


@pytest.mark.parametrize(
    "kwargs",
    [dict(sigma=2e-4), dict(sigma=0.0), dict(lambda_1=1e-5), dict(lambda_1=-1.0), dict(hvp="bfgs"),
     dict(step8_norm="mid"), dict(restart_every=0), dict(gtol=1.5)],
)
def test_config_rejects_out_of_range(kwargs):
    with pytest.raises(AeroderivError):
        ScgConfig(**kwargs)


@pytest.mark.slow
def test_pytree_params_and_vmap_over_starts():
    """Pytree params are flattened with ravel_pytree; a vmapped run equals single runs."""
    A, b = spd_problem(4, cond=10.0, seed=2)
    Aj, bj = jnp.asarray(A), jnp.asarray(b)

    def fun(tree):
        x = jnp.concatenate([tree["a"], tree["b"].ravel()])
        return 0.5 * x @ Aj @ x - bj @ x

    starts = {"a": jnp.asarray(np.random.default_rng(0).normal(size=(3, 1))),
              "b": jnp.asarray(np.random.default_rng(1).normal(size=(3, 1, 3)))}
    batched = jax.vmap(lambda t: scg_run(fun, t, ScgConfig(), 30))(starts)
    for i in range(3):
        single = scg_run(fun, jax.tree_util.tree_map(lambda x: x[i], starts), ScgConfig(), 30)
        assert int(single.status) == int(batched.status[i]) == Status.CONVERGED
        for key in ("a", "b"):
            # vmapped and single runs differ by rounding only (batched reductions), amplified
            # through step 2 by 1/sigma as in ITERATE_RTOL
            scale = np.abs(np.asarray(single.params[key])).max()
            np.testing.assert_allclose(batched.params[key][i], single.params[key], rtol=0,
                                       atol=ITERATE_RTOL * scale)
