"""Gradient descent with momentum against a NumPy transcription and linear algebra; divergence."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from _bounds import quadratic_cost_bound
from aeroderiv_jax import AeroderivError
from aeroderiv_jax.train import GdConfig, Status, gd_init, gd_run, gd_step

EPS = np.finfo(np.float64).eps


def spd(n=5, cond=10.0, seed=0):
    rng = np.random.default_rng(seed)
    Q, _ = np.linalg.qr(rng.normal(size=(n, n)))
    A = Q @ np.diag(np.linspace(1.0, cond, n)) @ Q.T
    return 0.5 * (A + A.T), rng.normal(size=n)


def quadratic(A, b):
    Aj, bj = jnp.asarray(A), jnp.asarray(b)
    return lambda x: 0.5 * x @ Aj @ x - bj @ x


def numpy_gd(A, b, x0, lr, momentum, n_iter):
    """v <- m v - eta (A x - b);  x <- x + v."""
    x = np.array(x0, dtype=np.float64)
    v = np.zeros_like(x)
    xs = [x.copy()]
    for _ in range(n_iter):
        v = momentum * v - lr * (A @ x - b)
        x = x + v
        xs.append(x.copy())
    return np.array(xs)


@pytest.mark.slow
@pytest.mark.parametrize("momentum", [0.0, 0.6])
def test_iterates_match_numpy(momentum):
    A, b = spd()
    lr = 1.0 / np.linalg.eigvalsh(A).max()
    x0 = np.random.default_rng(1).normal(size=5)
    n_iter = 30
    ref = numpy_gd(A, b, x0, lr, momentum, n_iter)
    cfg = GdConfig(learning_rate=lr, momentum=momentum, gtol=0.0)
    fun = quadratic(A, b)
    init = jax.jit(lambda x: gd_init(fun, x, cfg))
    step = jax.jit(lambda s: gd_step(fun, s, cfg))
    s = init(jnp.asarray(x0))
    got = [np.asarray(s.params)]
    for _ in range(n_iter):
        s = step(s)
        got.append(np.asarray(s.params))
    # a stable iteration (spectral radius < 1) does not amplify rounding: each step adds a few
    # eps of |x| + lr |A x - b|, so the difference stays below n_iter times that
    scale = np.abs(ref).max() * (1 + lr * np.linalg.norm(A, 2))
    np.testing.assert_allclose(np.array(got), ref, rtol=0, atol=n_iter * 4 * EPS * scale)


def test_converges_to_linear_solution():
    A, b = spd()
    lam = np.linalg.eigvalsh(A)
    out = gd_run(quadratic(A, b), jnp.zeros(5), GdConfig(learning_rate=1.0 / lam.max()), 1000)
    assert int(out.status) == Status.CONVERGED
    # error <= |A^-1| |g| <= gtol_abs / lambda_min
    err = np.linalg.norm(np.asarray(out.params) - np.linalg.solve(A, b))
    assert err <= float(out.state.gtol_abs) / lam.min()
    # plain gradient descent on a quadratic decreases the cost monotonically for lr <= 1/L, in
    # exact arithmetic; the recorded costs are rounded evaluations of E (nothing compares them,
    # unlike SCG's Delta >= 0), each within e(x_k) of the exact cost (quadratic_cost_bound:
    # gamma(2n) |x|^T |A| |x| / 2 + gamma(n) |b|^T |x| + u |E|), so a step can show a rise of at
    # most e(x_k) + e(x_k+1) - at the cost floor it does (+5.6e-17 seen on another processor)
    k = int(out.iterations)
    xs = numpy_gd(A, b, np.zeros(5), 1.0 / lam.max(), 0.0, k)  # the iterates, to rounding
    e = np.array([quadratic_cost_bound(A, b, x) for x in xs])
    assert np.all(np.diff(out.history[: k + 1]) <= e[:-1] + e[1:])
    assert int(out.n_fun) == int(out.n_grad) == k + 1


@pytest.mark.slow
def test_momentum_converges_faster():
    A, b = spd(cond=100.0)
    lam = np.linalg.eigvalsh(A)
    # heavy ball with its optimal parameters for a quadratic (Polyak)
    L, mu = lam.max(), lam.min()
    lr = 4.0 / (np.sqrt(L) + np.sqrt(mu)) ** 2
    m = ((np.sqrt(L) - np.sqrt(mu)) / (np.sqrt(L) + np.sqrt(mu))) ** 2
    plain = gd_run(quadratic(A, b), jnp.zeros(5), GdConfig(learning_rate=1.0 / L), 5000)
    heavy = gd_run(quadratic(A, b), jnp.zeros(5), GdConfig(learning_rate=lr, momentum=m), 5000)
    assert int(plain.status) == int(heavy.status) == Status.CONVERGED
    assert int(heavy.iterations) < int(plain.iterations) / 3


def test_divergent_learning_rate_is_diverged():
    A, b = spd()
    L = np.linalg.eigvalsh(A).max()
    fun = quadratic(A, b)
    x0 = jnp.ones(5)
    out = gd_run(fun, x0, GdConfig(learning_rate=2.5 / L), 1000)  # beyond the 2/L limit
    assert int(out.status) == Status.DIVERGED
    E0 = float(fun(x0))
    # the kept params are those before the step that crossed the threshold
    assert np.all(np.isfinite(np.asarray(out.params)))
    assert float(out.cost) <= E0 + 1e6 * abs(E0)
    # the kept cost is E of the kept params: fun run op by op here against the jitted loop's
    # evaluation (another XLA program: fusion, FMA contraction), each within quadratic_cost_bound
    x = np.asarray(out.params)
    assert abs(float(fun(out.params)) - float(out.cost)) <= 2 * quadratic_cost_bound(A, b, x)
    # |1 - 2.5 lambda/L| = 1.5 per step on the top eigenvector: ~log(1e6)/log(1.5^2) steps
    assert int(out.iterations) < 60


def test_divergence_without_threshold_ends_nonfinite():
    A, b = spd()
    L = np.linalg.eigvalsh(A).max()
    cfg = GdConfig(learning_rate=2.5 / L, diverge_factor=None)
    out = gd_run(quadratic(A, b), jnp.ones(5), cfg, 5000)
    assert int(out.status) == Status.NONFINITE
    assert np.all(np.isfinite(np.asarray(out.params))) and np.isfinite(float(out.cost))
    k = int(out.iterations)
    assert np.all(np.isfinite(out.history[: k + 1])) and np.all(np.isnan(out.history[k + 1 :]))


def test_huge_learning_rate_overflows_to_nonfinite_at_once():
    x0 = jnp.array([1.0, -2.0])
    out = gd_run(lambda x: jnp.sum(x**4), x0, GdConfig(learning_rate=1e100), 10)
    assert int(out.status) == Status.NONFINITE
    assert int(out.iterations) == 0
    np.testing.assert_array_equal(np.asarray(out.params), np.asarray(x0))


def test_zero_gradient_and_nan_start():
    c = jnp.array([1.0, 2.0])
    out = gd_run(lambda x: jnp.sum((x - c) ** 2), c, GdConfig(), 10)
    assert int(out.status) == Status.CONVERGED and int(out.iterations) == 0
    bad = gd_run(lambda x: jnp.sum((x - jnp.nan) ** 2), c, GdConfig(), 10)
    assert int(bad.status) == Status.NONFINITE and int(bad.iterations) == 0


@pytest.mark.parametrize(
    "kwargs",
    [dict(learning_rate=0.0), dict(learning_rate=-1.0), dict(momentum=1.0), dict(momentum=-0.1),
     dict(diverge_factor=0.0), dict(gtol=2.0)],
)
def test_config_rejects_out_of_range(kwargs):
    with pytest.raises(AeroderivError):
        GdConfig(**kwargs)
