"""PDM (jacfwd / hessian / third, vmapped) against NumPy transcriptions, finite differences and
known truths (linear and nonlinear aerodynamic models fitted by a small trained network)."""

import itertools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.flatten_util import ravel_pytree

from aeroderiv_jax import AeroderivError
from aeroderiv_jax.derivs import (
    constants,
    delta_method,
    pdm,
    pdm_hessian,
    pdm_seeds,
    pdm_third,
)
from aeroderiv_jax.nn import Model, fit_scaling, forward_batch, init_network, predict_batch, scale

EPS = np.finfo(np.float64).eps
INPUTS = ("beta", "pstar", "rstar", "da", "dr")
OUTPUTS = ("CY", "Cl", "Cn")
# physical half-ranges of the lateral motion and control variables (rad, -, -, rad, rad)
HALF = np.array([0.1, 0.05, 0.02, 0.05, 0.05])
# Table 2's EEM values as a known linear truth: rows CY, Cl, Cn; columns beta, p, r, da, dr
TRUTH = np.array(
    [
        [-1.0483, 0.2058, 0.6157, 0.0083, 0.1909],
        [-0.1127, -0.7557, 0.2866, -0.1928, 0.0439],
        [0.2572, -0.0921, -0.1265, -0.0119, -0.1430],
    ]
)
TRUTH0 = np.array([-0.0071, -0.0002, 0.0029])
# Rounding of the NumPy reference against JAX: sums of <= 15 products of <= 8 factors, each within
# a few eps; 1e3 eps relative to the largest entry leaves room for a tenfold cancellation.
RTOL = 1e3 * EPS


# --------------------------------------------------------------------------- NumPy references
def np_factors(model):
    xs, ys = model.x_scaling, model.y_scaling
    sf = (np.asarray(xs.norm_hi) - np.asarray(xs.norm_lo)) / (np.asarray(xs.hi) - np.asarray(xs.lo))
    uf = (np.asarray(ys.hi) - np.asarray(ys.lo)) / (np.asarray(ys.norm_hi) - np.asarray(ys.norm_lo))
    return sf, uf


def np_scaled(model, x):
    xs = model.x_scaling
    sf, _ = np_factors(model)
    return np.asarray(xs.norm_lo) + (np.asarray(x) - np.asarray(xs.lo)) * sf


def np_networks(model):
    """One tuple of NumPy weight matrices per output network (a joint model has one)."""
    p = [np.asarray(w) for w in model.params]
    if model.layout == "joint":
        return [p]
    return [[w[k] for w in p] for k in range(p[0].shape[0])]


def np_jacobian(model, x):
    """Forward-mode Jacobian, propagated layer by layer in NumPy: (n_out, n_in), physical."""
    sf, uf = np_factors(model)
    lam = model.gain
    rows = []
    for net in np_networks(model):
        h = np_scaled(model, x)
        J = np.diag(sf)
        for w in net[:-1]:
            s = w[0] * -1.0 + h @ w[1:]
            h = np.tanh(lam * s / 2)
            J = (lam / 2 * (1 - h**2))[:, None] * (w[1:].T @ J)
        rows.append(net[-1][1:].T @ J)
    return uf[:, None] * np.concatenate(rows, axis=0)


def np_one_hidden_derivatives(model, x):
    """Exact first, second, third derivatives of one-hidden-layer networks (analytic, NumPy).

    z_j = uf_j (sum_m W[1+m, j] f(s_m) - W[0, j]), s = U[1:]^T a - U[0], a = sf (x - lo) + norm_lo
    and f = tanh(lam s / 2): f' = lam/2 (1 - f^2), f'' = -lam f f', f''' = -lam (f'^2 + f f'').
    """
    sf, uf = np_factors(model)
    lam = model.gain
    a = np_scaled(model, x)
    J, H, T = [], [], []
    for net in np_networks(model):
        U, W = net
        t = np.tanh(lam * (a @ U[1:] - U[0]) / 2)
        f1 = lam / 2 * (1 - t**2)
        f2 = -lam * t * f1
        f3 = -lam * (f1**2 + t * f2)
        G = U[1:] * sf[:, None]  # d s_m / d x_i
        J.append(np.einsum("mj,m,im->ji", W[1:], f1, G))
        H.append(np.einsum("mj,m,im,km->jik", W[1:], f2, G, G))
        T.append(np.einsum("mj,m,im,km,lm->jikl", W[1:], f3, G, G, G))
    c = uf[:, None]
    return (
        c * np.concatenate(J),
        c[:, :, None] * np.concatenate(H),
        c[:, :, None, None] * np.concatenate(T),
    )


def normal_params(rng, sizes, lead=(), scale=0.9):
    """Weights N(0, scale^2) drawn in NumPy (no per-test JAX compilation), leading axes ``lead``."""
    return tuple(jnp.asarray(scale * rng.normal(size=lead + (a + 1, b))) for a, b in zip(sizes[:-1], sizes[1:]))


def random_model(sizes, layout="joint", gain=1.0, seed=0, n_out=3):
    rng = np.random.default_rng(seed)
    X = rng.uniform(-1, 1, (40, 5)) * HALF
    Y = rng.normal(size=(40, n_out)) * [0.05, 0.01, 0.01][:n_out]
    params = normal_params(rng, sizes, () if layout == "joint" else (n_out,))
    return Model(params, fit_scaling(X), fit_scaling(Y), INPUTS, OUTPUTS[:n_out], gain, layout), X


def assert_close_normwise(got, want, rtol):
    got, want = np.asarray(got), np.asarray(want)
    assert got.shape == want.shape
    np.testing.assert_allclose(got, want, rtol=0, atol=rtol * np.abs(want).max())


# --------------------------------------------------------------------------- exactness
@pytest.mark.parametrize("layout,sizes", [("joint", (5, 7, 3)), ("per_output", (5, 6, 1))])
@pytest.mark.parametrize("gain", [1.0, 2.3])
@pytest.mark.slow
def test_one_hidden_layer_against_analytic(layout, sizes, gain):
    model, X = random_model(sizes, layout, gain)
    J, H, T = pdm(model, X), pdm_hessian(model, X), pdm_third(model, X)
    ref = [np_one_hidden_derivatives(model, x) for x in X]
    assert J.shape == (40, 3, 5) and H.shape == (40, 3, 5, 5) and T.shape == (40, 3, 5, 5, 5)
    assert_close_normwise(J, np.stack([r[0] for r in ref]), RTOL)
    assert_close_normwise(H, np.stack([r[1] for r in ref]), RTOL)
    assert_close_normwise(T, np.stack([r[2] for r in ref]), RTOL)
    np.testing.assert_allclose(H, np.swapaxes(H, -1, -2), rtol=0, atol=RTOL * np.abs(H).max())


@pytest.mark.parametrize(
    "layout,sizes",
    [
        ("joint", (5, 6, 4, 3)),
        ("joint", (5, 4, 6, 5, 3)),
        ("per_output", (5, 1, 13, 1)),
        ("per_output", (5, 3, 4, 2, 1)),
    ],
)
@pytest.mark.slow
def test_jacobian_deep_networks_against_numpy_forward_mode(layout, sizes):
    model, X = random_model(sizes, layout, gain=1.4, seed=3)
    assert_close_normwise(pdm(model, X), np.stack([np_jacobian(model, x) for x in X]), RTOL)


def _fd(fun, x, h):
    """Central differences of ``fun`` (-> array) along every input: (..., n_in)."""
    cols = [(fun(x + h[i] * e) - fun(x - h[i] * e)) / (2 * h[i]) for i, e in enumerate(np.eye(x.size))]
    return np.stack(cols, axis=-1)


@pytest.mark.parametrize("layout,sizes", [("joint", (5, 6, 4, 3)), ("per_output", (5, 3, 4, 1))])
@pytest.mark.slow
def test_higher_orders_deep_networks_converge_like_h_squared(layout, sizes):
    """Hessian = limit of central differences of the NumPy Jacobian, third = that of the Hessian.

    A central difference errs by (h^2 / 6) f''' + O(h^4): each halving of h must cut the error by
    ~4, so the differences converge to what is tested, not to something a fixed offset away. Steps
    of 4e-3 ... 1e-3 of the range keep rounding (~ eps / h ~ 1e-13 relative) far below truncation.
    """
    model, X = random_model(sizes, layout, gain=1.2, seed=5)
    x = X[:4]
    rng_ = np.asarray(model.x_scaling.hi) - np.asarray(model.x_scaling.lo)
    H = np.asarray(pdm_hessian(model, x))
    T = np.asarray(pdm_third(model, x))
    for ref_fun, got in [
        (lambda xx: np_jacobian(model, xx), H),
        (lambda xx: np.asarray(pdm_hessian(model, xx[None]))[0], T),
    ]:
        errs = [np.abs(np.stack([_fd(ref_fun, xi, f * rng_) for xi in x]) - got).max() for f in (4e-3, 2e-3, 1e-3)]
        assert 0.2 < errs[1] / errs[0] < 0.3 and 0.2 < errs[2] / errs[1] < 0.3  # O(h^2): ratio 1/4


@pytest.mark.slow
def test_pdm_seeds_equals_loop_over_seeds():
    model, X = random_model((5, 1, 13, 1), "per_output", seed=7)
    stack = normal_params(np.random.default_rng(11), (5, 1, 13, 1), (4, 3))
    seeds = model.replace(params=stack)
    for order, single in [(1, pdm), (2, pdm_hessian)]:
        got = np.asarray(pdm_seeds(seeds, X, order=order))
        assert got.shape[:2] == (4, 40)
        for s in range(4):
            member = model.replace(params=jax.tree_util.tree_map(lambda w: w[s], stack))
            assert_close_normwise(got[s], single(member, X), RTOL)


def test_bad_inputs_are_reported():
    model, X = random_model((5, 4, 3))
    with pytest.raises(AeroderivError, match="beta, pstar"):
        pdm(model, X[:, :4])
    with pytest.raises(AeroderivError, match="no samples"):
        pdm(model, X[:0])
    seeds = model.replace(params=jax.tree_util.tree_map(lambda w: jnp.stack([w, w]), model.params))
    with pytest.raises(AeroderivError, match="seed"):
        pdm(seeds, X)
    with pytest.raises(AeroderivError, match="order"):
        pdm_seeds(seeds, X, order=4)
    with pytest.raises(AeroderivError, match="exactly one leading seed axis"):
        pdm_seeds(model, X)


# --------------------------------------------------------------------------- known truths
def fit_lm(sizes, X, Y, steps, seed=0):
    """A small network trained to noise-free data: Levenberg-Marquardt on Eq. 15, as one lax.scan.

    (The test's own minimal LM - Marquardt's diagonal scaling, damping x0.3 on success, x10 on
    failure - so that the known-truth tests need no trainer and stay fast.)
    """
    xs, ys = fit_scaling(X), fit_scaling(Y)
    Xn, Yn = scale(xs, jnp.asarray(X)), scale(ys, jnp.asarray(Y))
    w0, unravel = ravel_pytree(init_network(jax.random.PRNGKey(seed), sizes, scale=0.3))

    def res(w):
        return (forward_batch(unravel(w), Xn, 1.0) - Yn).ravel()

    def step(carry, _):
        w, mu = carry
        r, J = res(w), jax.jacfwd(res)(w)
        A = J.T @ J
        w_new = w - jnp.linalg.solve(A + mu * jnp.diag(jnp.diag(A)), J.T @ r)
        ok = jnp.sum(res(w_new) ** 2) < jnp.sum(r**2)
        return (jnp.where(ok, w_new, w), jnp.where(ok, 0.3 * mu, 10.0 * mu)), None

    (w, _), _ = jax.jit(lambda w: jax.lax.scan(step, (w, 1e-3), None, length=steps))(w0)
    assert bool(jnp.all(jnp.isfinite(w)))
    names = (tuple(f"x{i}" for i in range(X.shape[1])), tuple(f"C{j}" for j in range(Y.shape[1])))
    return Model(unravel(w), xs, ys, *names)


def markov_factor(degree: int, order: int) -> float:
    """V. A. Markov: max|p^(k)| <= T_n^(k)(1) max|p| / a^k on an interval of half-length a."""
    f = 1.0
    for j in range(order):
        f *= (degree**2 - j**2) / (2 * j + 1)
    return f


def box_points(lo, hi, n, seed):
    """Random points in the box plus all its corners (where a smooth fit error peaks)."""
    rng = np.random.default_rng(seed)
    corners = np.array(list(itertools.product(*zip(lo, hi))))
    return np.concatenate([rng.uniform(lo, hi, (n, lo.size)), corners])


# The network's error e = N - truth is smooth; along any coordinate line through the box we treat it
# as a polynomial of degree <= DEGREE (tanh's odd Taylor series to the quintic term), so Markov's
# inequality turns the measured max|e| into a bound on the derivative error: max|de/dx_i| <=
# DEGREE^2 max|e| / a_i with a_i the half-range of input i. max|e| is measured against the truth at
# dense points, corners included; under-estimating it only makes the test stricter.
DEGREE = 5
# Fitted to a *linear* truth the network works in tanh's nearly linear range: its error is the
# cubic term of tanh, the quintic one being smaller by the same factor (u.a)^2 (the fit error
# relative to the signal, ~1e-4 here). Degree 3 then.
DEGREE_LINEAR = 3


@pytest.fixture(scope="module")
def linear_case():
    rng = np.random.default_rng(0)
    X = rng.uniform(-1, 1, (200, 5)) * HALF
    Y = TRUTH0 + X @ TRUTH.T
    model = fit_lm((5, 3, 3), X, Y, steps=6000)
    lo, hi = X.min(0), X.max(0)
    Z = box_points(lo, hi, 20000, seed=1)
    err = np.abs(np.asarray(predict_batch(model, jnp.asarray(Z))) - (TRUTH0 + Z @ TRUTH.T)).max(0)  # per output
    tol = markov_factor(DEGREE_LINEAR, 1) * err[:, None] / ((hi - lo) / 2)[None, :]  # (n_out, n_in)
    return model, X, Y, tol


@pytest.mark.slow
def test_linear_truth_pdm_recovers_every_derivative_at_every_sample(linear_case):
    model, X, _, tol = linear_case
    D = np.asarray(pdm(model, X))
    assert np.all(np.abs(D - TRUTH[None]) <= tol[None])
    # the bound is tight enough to mean something: below 0.5 % of each output's largest derivative
    assert np.all(tol.max(1) < 5e-3 * np.abs(TRUTH).max(1))


@pytest.mark.slow
def test_linear_truth_pdm_and_delta_agree_to_four_decimals(linear_case):
    model, X, _, _ = linear_case
    D = np.asarray(pdm(model, X))
    for rel in (1e-3, 1e-4):
        assert np.abs(np.asarray(delta_method(model, X, rel_step=rel)) - D).max() < 0.5e-4


@pytest.mark.slow
def test_linear_truth_constants_recovered(linear_case):
    """C0(k) = Y(k) - D(k).x(k) = c0 - grad(e)(x).x for the fit error e: the derivative of
    phi(t) = e(t x) at t = 1. Markov's inequality on the segment of that ray inside the box
    (-t_minus <= t <= t_plus) bounds it by DEGREE_LINEAR^2 max|e| / ((t_plus + t_minus) / 2)."""
    model, X, Y, _ = linear_case
    C0 = np.asarray(constants(model, X, Y))
    lo, hi = X.min(0), X.max(0)
    Z = box_points(lo, hi, 20000, seed=1)
    err = np.abs(np.asarray(predict_batch(model, jnp.asarray(Z))) - (TRUTH0 + Z @ TRUTH.T)).max(0)
    with np.errstate(divide="ignore"):
        t_plus = np.where(X > 0, hi / X, np.where(X < 0, lo / X, np.inf)).min(1)
        t_minus = np.where(X > 0, -lo / X, np.where(X < 0, -hi / X, np.inf)).min(1)
    bound = markov_factor(DEGREE_LINEAR, 1) * err[None, :] / ((t_plus + t_minus) / 2)[:, None]
    assert np.all(np.abs(C0 - TRUTH0) <= bound)
    assert np.all(np.abs(C0.mean(0) - TRUTH0) <= bound.max(0))
    # meaningful: under 0.2 % of each coefficient's range over the record (Cl0 = -0.0002 itself is
    # smaller than that - in the paper too it is at noise level)
    assert np.all(bound.max(0) < 2e-3 * np.ptp(Y, axis=0))


A, B, C = 0.8, 3.0, -2.0  # C = a x1 + b x1 x2 + c x1^2


def nonlinear_truth(Z):
    return A * Z[:, 0] + B * Z[:, 0] * Z[:, 1] + C * Z[:, 0] ** 2


def nonlinear_gradient(Z):
    return np.stack([A + B * Z[:, 1] + 2 * C * Z[:, 0], B * Z[:, 0]], axis=1)


@pytest.fixture(scope="module")
def nonlinear_case():
    rng = np.random.default_rng(2)
    X = rng.uniform(-1, 1, (300, 2)) * [0.2, 0.1]
    model = fit_lm((2, 8, 1), X, nonlinear_truth(X)[:, None], steps=6000)
    return model, X


@pytest.mark.slow
def test_nonlinear_truth_pdm_follows_the_analytic_variation(nonlinear_case):
    model, X = nonlinear_case
    lo, hi = X.min(0), X.max(0)
    Z = box_points(lo, hi, 20000, seed=3)
    err = np.abs(np.asarray(predict_batch(model, jnp.asarray(Z)))[:, 0] - nonlinear_truth(Z)).max()
    tol = markov_factor(DEGREE, 1) * err / ((hi - lo) / 2)
    D = np.asarray(pdm(model, X))[:, 0, :]
    g = nonlinear_gradient(X)
    assert np.all(np.abs(D - g) <= tol)
    # dC/dx1 varies over the samples by far more than the tolerance: the PDM follows it
    assert np.all(tol < 0.02 * np.ptp(g, axis=0))
    assert np.corrcoef(D[:, 0], g[:, 0])[0, 1] > 0.9999


@pytest.mark.slow
def test_nonlinear_truth_hessian_recovers_b_and_2c(nonlinear_case):
    """d2C/dx1dx2 = b, d2C/dx1^2 = 2c, d2C/dx2^2 = 0, everywhere.

    The gradient error G = PDM - analytic gradient is measured at dense points; Markov's
    inequality for degree DEGREE - 1 along each coordinate line bounds its derivative - the
    Hessian error - by (DEGREE - 1)^2 max|G_i| / a_k.
    """
    model, X = nonlinear_case
    lo, hi = X.min(0), X.max(0)
    Z = box_points(lo, hi, 5000, seed=4)
    G = np.abs(np.asarray(pdm(model, Z))[:, 0, :] - nonlinear_gradient(Z)).max(0)  # (n_in,)
    tol = markov_factor(DEGREE - 1, 1) * G[:, None] / ((hi - lo) / 2)[None, :]  # [i, k] for d G_i / d x_k
    H = np.asarray(pdm_hessian(model, X))[:, 0]
    want = np.array([[2 * C, B], [B, 0.0]])
    for i, k in [(0, 0), (0, 1), (1, 0), (1, 1)]:
        assert np.all(np.abs(H[:, i, k] - want[i, k]) <= tol[i, k]), (i, k)
    assert tol[0, 0] < 0.05 * abs(2 * C) and max(tol[0, 1], tol[1, 0]) < 0.15 * abs(B)
    np.testing.assert_allclose(H.mean(0), want, rtol=0, atol=tol.max())
