"""optimistix (BFGS, Levenberg-Marquardt / Gauss-Newton) and jaxopt (LBFGS, NonlinearCG) behind
train(): the same minima as SCG and as scipy / numpy.linalg, cost records, the jaxopt fence."""

import subprocess
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.optimize
from jax.flatten_util import ravel_pytree

import aeroderiv_jax
from _bounds import U, gamma, network_cost_bound
from aeroderiv_jax.nn import forward_batch, init_network
from aeroderiv_jax.train import (
    BfgsConfig,
    LbfgsConfig,
    LmConfig,
    NcgConfig,
    ScgConfig,
    Status,
    bfgs_run,
    lbfgs_run,
    lm_run,
    ncg_run,
    scg_run,
    train,
)

EPS = np.finfo(np.float64).eps


# ------------------------------------------------- a small, well-posed network least squares


class NetworkProblem:
    """2 -> 2 -> 1 network (9 weights) fitted to a noisy teacher of the same shape, started
    near it. Residuals and Jacobian written out in NumPy (Eqs. 4-15) for scipy."""

    def __init__(self, P=100, seed=2):
        rng = np.random.default_rng(seed)
        self.P = P
        self.X = rng.uniform(-0.9, 0.9, (P, 2))
        teacher = init_network(jax.random.PRNGKey(seed), (2, 2, 1), init="normal", scale=2.0)
        clean = np.asarray(forward_batch(teacher, jnp.asarray(self.X)))
        self.Y = clean + 0.01 * rng.normal(size=(P, 1))
        w_t, self.unravel = ravel_pytree(teacher)
        self.w0 = np.asarray(w_t) + 0.05 * rng.normal(size=w_t.size)
        self.params0 = self.unravel(jnp.asarray(self.w0))

    def _layers(self, w):
        U, W = w[:6].reshape(3, 2), w[6:].reshape(3, 1)  # ravel_pytree order: U then W
        chi = np.hstack([-np.ones((self.P, 1)), self.X])
        h = np.tanh(0.5 * chi @ U)
        return U, W, chi, h, np.hstack([-np.ones((self.P, 1)), h])

    def residuals(self, w):
        _, W, _, _, y = self._layers(w)
        return ((self.Y - y @ W) / np.sqrt(self.P)).ravel()

    def jacobian(self, w):
        U, W, chi, h, y = self._layers(w)
        dU = (chi[:, :, None] * (W[1:, 0] * 0.5 * (1 - h**2))[:, None, :]).reshape(self.P, 6)
        return -np.hstack([dU, y]) / np.sqrt(self.P)

    def cost(self, w):
        r = self.residuals(w)
        return 0.5 * r @ r

    def gradient(self, w):
        return self.jacobian(w).T @ self.residuals(w)


@pytest.fixture(scope="module")
def network():
    prob = NetworkProblem()
    ref = scipy.optimize.least_squares(
        prob.residuals, prob.w0, jac=prob.jacobian, method="lm", xtol=1e-15, ftol=1e-15, gtol=1e-15
    )
    # smallest Hessian eigenvalue at the minimum, central differences of the NumPy gradient
    h = 1e-5
    g = prob.gradient
    H = np.array([(g(ref.x + h * e) - g(ref.x - h * e)) / (2 * h) for e in np.eye(9)])
    lmin = np.linalg.eigvalsh(0.5 * (H + H.T)).min()
    assert lmin > 0  # a strict local minimum: the comparison below is well posed
    return prob, ref.x, lmin


@pytest.mark.parametrize(
    "method, max_iters", [("scg", 600), ("bfgs", 300), ("lm", 100), ("lbfgs", 400)]
)
@pytest.mark.slow
def test_network_minimum_matches_scipy(network, method, max_iters):
    prob, w_ref, lmin = network
    res = train(prob.params0, prob.X, prob.Y, method=method, max_iters=max_iters, gtol=1e-10)
    assert int(res.status) in (Status.CONVERGED, Status.STALLED), res.message
    w = np.asarray(ravel_pytree(res.params)[0])
    tau, tau_ref = np.linalg.norm(prob.gradient(w)), np.linalg.norm(prob.gradient(w_ref))
    # reached the minimum: the gradient fell by 8 orders (the cost floor allows ~9)
    assert tau <= 1e-8 * np.linalg.norm(prob.gradient(prob.w0))
    # |w - w*| <= |g| / lambda_min to first order (factor 2: second-order term), for both
    assert np.linalg.norm(w - w_ref) <= 2 * (tau + tau_ref) / lmin
    # the recorded cost is Eq. 15 of the returned params: XLA and the NumPy transcription, each
    # within network_cost_bound of exact (any summation order)
    e0, e = (network_cost_bound(prob.unravel(v), prob.X, prob.Y) for v in (prob.w0, w))
    assert abs(float(res.cost) - prob.cost(w)) <= 2 * e
    k = int(res.iterations)
    assert abs(res.history[0] - prob.cost(prob.w0)) <= 2 * e0
    # and it never rose for the methods that only accept descent. SCG (Delta >= 0) and BFGS
    # (Armijo with a predicted reduction <= 0) accept a step only if its computed cost is not
    # above the previous computed cost, the numbers the history records: exact on any processor.
    # optimistix's trust-region test (lm) accepts f_new - f_old <= 0.01 x the predicted change
    # without checking that change's sign, which at the floor is rounding: a rise of at most
    # the rounding of two costs (the bound is largest at w0, where the residuals are)
    if method in ("scg", "bfgs"):
        assert np.all(np.diff(res.history[: k + 1]) <= 0)
    if method == "lm":
        assert np.all(np.diff(res.history[: k + 1]) <= 2 * max(e0, e))
    assert int(res.n_fun) >= k + 1


# ------------------------------------------------- quadratics against numpy.linalg


def spd(n=8, cond=50.0, seed=0):
    rng = np.random.default_rng(seed)
    Q, _ = np.linalg.qr(rng.normal(size=(n, n)))
    A = Q @ np.diag(np.logspace(0, np.log10(cond), n)) @ Q.T
    return 0.5 * (A + A.T), rng.normal(size=n)


QUAD_A, QUAD_B = spd()


def quadratic(x):
    """One function object for every quadratic test, so that jit reuses the executables."""
    return 0.5 * x @ jnp.asarray(QUAD_A) @ x - jnp.asarray(QUAD_B) @ x


@pytest.mark.parametrize(
    "run, config",
    [
        (scg_run, ScgConfig(lambda_1=1e-15)),
        (bfgs_run, BfgsConfig()),
        (lbfgs_run, LbfgsConfig()),
        (ncg_run, NcgConfig()),
    ],
)
@pytest.mark.slow
def test_quadratic_minimum(run, config):
    A, b = QUAD_A, QUAD_B
    out = run(quadratic, jnp.zeros(8), config, max_iters=300)
    x_star = np.linalg.solve(A, b)
    lam = np.linalg.eigvalsh(A)
    assert int(out.status) in (Status.CONVERGED, Status.STALLED)
    # gradient stop: |x - x*| <= gtol_abs / lambda_min; cost floor: 0.5 lmin |x - x*|^2 is at
    # most the rounding of the n-term cost (a few n eps |E*|)
    E_star = -0.5 * b @ x_star
    floor = np.sqrt(2 * 4 * 8 * EPS * abs(E_star) / lam.min())
    bound = max(float(out.state.gtol_abs) / lam.min(), floor)
    assert np.linalg.norm(np.asarray(out.params) - x_star) <= bound
    # the recorded cost is the cost of the returned params, to the rounding of an 8-term sum
    x = np.asarray(out.params)
    scale = 0.5 * np.linalg.norm(A, 2) * (x @ x) + np.abs(b) @ np.abs(x)
    assert abs(float(out.cost) - (0.5 * x @ A @ x - b @ x)) <= 4 * 8 * EPS * scale


@pytest.mark.parametrize(
    "config",
    [LmConfig(), LmConfig(solver="gauss_newton", linear_solver="qr"), LmConfig(jac="bwd")],
)
@pytest.mark.slow
def test_least_squares_on_linear_residuals(config):
    rng = np.random.default_rng(3)
    B, c = rng.normal(size=(20, 5)), rng.normal(size=20)
    Bj, cj = jnp.asarray(B), jnp.asarray(c)
    out = lm_run(lambda x: Bj @ x - cj, jnp.zeros(5), config, max_iters=100)
    x_star = np.linalg.lstsq(B, c, rcond=None)[0]
    assert int(out.status) == Status.CONVERGED
    lmin = np.linalg.eigvalsh(B.T @ B).min()
    # gradient stop, or the cost floor (0.5 lmin |x - x*|^2 <= rounding of the 20-term cost)
    E_star = 0.5 * np.sum((B @ x_star - c) ** 2)
    bound = max(float(out.state.gtol_abs) / lmin, np.sqrt(2 * 4 * 20 * EPS * E_star / lmin))
    assert np.linalg.norm(np.asarray(out.params) - x_star) <= bound
    # the recorded cost is 0.5 |r|^2: each residual (a 5-term dot product and a difference)
    # within e_r = gamma(6) (|B| |x| + |c|), the 20-term sum within gamma(20) of its terms, both
    # evaluations (XLA, NumPy) within that bound of exact
    x = np.asarray(out.params)
    r = B @ x - c
    e_r = gamma(6) * (np.abs(B) @ np.abs(x) + np.abs(c))
    bound = np.sum((np.abs(r) + e_r) * e_r) + (gamma(20) + U) * 0.5 * np.sum((np.abs(r) + e_r) ** 2)
    assert abs(float(out.cost) - 0.5 * r @ r) <= 2 * bound


@pytest.mark.parametrize("method, max_iters", [("bfgs", 300), ("lm", 100), ("lbfgs", 400)])
@pytest.mark.slow
def test_nonfinite_start(network, method, max_iters):
    prob, _, _ = network
    bad = (prob.params0[0].at[0, 0].set(jnp.nan),) + tuple(prob.params0[1:])
    # the same problem signature a second time: the compiled executables are reused (the first
    # call compiles unless an earlier test of this signature already did)
    train(bad, prob.X, prob.Y, method=method, max_iters=max_iters, gtol=1e-10)
    res = train(bad, prob.X, prob.Y, method=method, max_iters=max_iters, gtol=1e-10)
    assert res.compile_seconds == 0.0
    assert int(res.status) == Status.NONFINITE and int(res.iterations) == 0
    assert not bool(res.ok) and np.all(np.isnan(res.history[1:]))


@pytest.mark.slow
def test_nonfinite_start_jaxopt_ncg():
    x0 = jnp.zeros(8).at[3].set(jnp.nan)
    out = ncg_run(quadratic, x0, NcgConfig(), max_iters=300)
    assert int(out.status) == Status.NONFINITE and int(out.iterations) == 0


def test_jaxopt_is_imported_only_by_its_adapter():
    root = Path(aeroderiv_jax.__file__).parent
    starts = ("import jaxopt", "from jaxopt")

    def imports_jaxopt(path):
        return any(ln.strip().startswith(starts) for ln in path.read_text().splitlines())

    users = sorted(str(p.relative_to(root)) for p in root.rglob("*.py") if imports_jaxopt(p))
    assert users == ["train/_jaxopt_adapter.py"]


@pytest.mark.slow
def test_import_emits_no_deprecation_warning():
    code = "import aeroderiv_jax.train"
    proc = subprocess.run(
        [sys.executable, "-W", "error::DeprecationWarning", "-c", code],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 0, proc.stderr
