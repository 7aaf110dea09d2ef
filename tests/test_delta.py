"""Delta (Eq. 26), zero and modified delta methods: their definitions transcribed in NumPy, their
error against the Taylor expansion (exact PDM derivatives), and an analytic one-neuron network."""

import jax.numpy as jnp
import numpy as np
import pytest

from aeroderiv_jax import AeroderivError
from aeroderiv_jax.derivs import (
    DEFAULT_REL_STEP,
    default_steps,
    delta_method,
    differential_data,
    modified_delta_method,
    pdm,
    pdm_hessian,
    pdm_third,
    zero_constants,
    zero_method,
)
from aeroderiv_jax.nn import Model, Scaling, fit_scaling

EPS = np.finfo(np.float64).eps
INPUTS = ("beta", "pstar", "rstar", "da", "dr")
OUTPUTS = ("CY", "Cl", "Cn")


def np_predict(model, x):
    """Eq. 13 scaling, Eqs. 4-14 network, inverse scaling, written out in NumPy."""
    xs, ys = model.x_scaling, model.y_scaling
    a = np.asarray(xs.norm_lo) + (x - np.asarray(xs.lo)) * (np.asarray(xs.norm_hi) - np.asarray(xs.norm_lo)) / (
        np.asarray(xs.hi) - np.asarray(xs.lo)
    )
    p = [np.asarray(w) for w in model.params]
    nets = [p] if model.layout == "joint" else [[w[k] for w in p] for k in range(p[0].shape[0])]
    z = []
    for net in nets:
        h = a
        for w in net[:-1]:
            h = np.tanh(model.gain * (np.concatenate([[-1.0], h]) @ w) / 2)
        z.append(np.concatenate([[-1.0], h]) @ net[-1])
    zn = np.concatenate(z)
    return np.asarray(ys.lo) + (zn - np.asarray(ys.norm_lo)) * (np.asarray(ys.hi) - np.asarray(ys.lo)) / (
        np.asarray(ys.norm_hi) - np.asarray(ys.norm_lo)
    )


@pytest.fixture(scope="module", params=["joint", "per_output"])
def model_and_data(request):
    rng = np.random.default_rng(4)
    X = rng.uniform(-1, 1, (30, 5)) * [0.1, 0.05, 0.02, 0.05, 0.05]
    Y = rng.normal(size=(30, 3)) * [0.05, 0.01, 0.01]
    sizes, lead = ((5, 6, 4, 3), ()) if request.param == "joint" else ((5, 3, 4, 1), (3,))
    params = tuple(jnp.asarray(0.8 * rng.normal(size=lead + (a + 1, b))) for a, b in zip(sizes[:-1], sizes[1:]))
    return Model(params, fit_scaling(X), fit_scaling(Y), INPUTS, OUTPUTS, 1.3, request.param), X


def np_quotients(model, bases, h, scheme):
    """(n_out, n_in) difference quotients about bases[i] along input i."""
    cols = []
    for i, b in enumerate(bases):
        e = np.eye(b.size)[i] * h[i]
        if scheme == "central":
            cols.append((np_predict(model, b + e) - np_predict(model, b - e)) / (2 * h[i]))
        elif scheme == "forward":
            cols.append((np_predict(model, b + e) - np_predict(model, b)) / h[i])
        else:
            cols.append((np_predict(model, b) - np_predict(model, b - e)) / h[i])
    return np.stack(cols, axis=1)


def rounding_tol(model, X, h):
    """A quotient of two outputs each within ~64 eps |N| of exact: 64 eps max|N| / h per input."""
    nmax = max(np.abs(np_predict(model, x)).max() for x in X)
    return 64 * EPS * nmax / h


@pytest.mark.slow
@pytest.mark.parametrize("scheme", ["central", "forward", "backward"])
def test_delta_method_is_its_definition(model_and_data, scheme):
    model, X = model_and_data
    h = np.asarray(default_steps(model))
    got = np.asarray(delta_method(model, X, scheme=scheme))
    want = np.stack([np_quotients(model, [x] * 5, h, scheme) for x in X])
    assert got.shape == (30, 3, 5)
    assert np.all(np.abs(got - want) <= rounding_tol(model, X, h)[None, None, :])


@pytest.mark.slow
def test_zero_and_modified_delta_are_their_definitions(model_and_data):
    model, X = model_and_data
    h = np.asarray(default_steps(model))
    tol = rounding_tol(model, np.zeros((1, 5)), h) + rounding_tol(model, X, h)
    zero = np.asarray(zero_method(model, X))
    want = np.stack([np_quotients(model, list(np.diag(x)), h, "central") for x in X])  # others at zero
    assert np.all(np.abs(zero - want) <= tol[None, None, :])
    mod = np.asarray(modified_delta_method(model, X))
    want = np.stack([np_quotients(model, [x] * 5, h, "forward") for x in X])  # against N(x) itself
    assert np.all(np.abs(mod - want) <= tol[None, None, :])
    np.testing.assert_array_equal(mod, np.asarray(delta_method(model, X, scheme="forward")))
    np.testing.assert_allclose(zero_constants(model), np_predict(model, np.zeros(5)), rtol=1e3 * EPS)
    # the zero method is the delta method at the points where every other input is zero
    for k in (0, 7):
        base = np.diag(X[k])
        d = np.asarray(delta_method(model, base))
        np.testing.assert_allclose(zero[k], np.stack([d[i, :, i] for i in range(5)], axis=1), rtol=0, atol=tol.max())


@pytest.mark.slow
def test_delta_error_is_the_taylor_remainder(model_and_data):
    """Central: delta - D = (h^2 / 6) d3N/dx_i^3 + O(h^4); forward: (h / 2) d2N/dx_i^2 + O(h^2).

    Steps are chosen where truncation dominates rounding (eps / h) by many orders, and where the
    neglected next term is below 2 % of the leading one (ratio ~ h^2 for central, ~ h for forward).
    """
    model, X = model_and_data
    D = np.asarray(pdm(model, X))
    ii = np.arange(5)
    H = np.asarray(pdm_hessian(model, X))[..., ii, ii]
    T = np.asarray(pdm_third(model, X))[..., ii, ii, ii]
    h = np.asarray(default_steps(model, 1e-2))
    lead = h**2 / 6 * T
    resid = np.asarray(delta_method(model, X, steps=h)) - D - lead
    assert np.abs(resid).max() <= 0.02 * np.abs(lead).max()
    h = np.asarray(default_steps(model, 1e-4))
    lead = h / 2 * H
    resid = np.asarray(delta_method(model, X, steps=h, scheme="forward")) - D - lead
    assert np.abs(resid).max() <= 0.02 * np.abs(lead).max()
    resid = np.asarray(delta_method(model, X, steps=h, scheme="backward")) - D + lead
    assert np.abs(resid).max() <= 0.02 * np.abs(lead).max()


def test_delta_on_a_one_neuron_network_against_its_closed_form():
    """z = w tanh(lam (u a - b) / 2) - c, a = s (x - lo) + n_lo: dz/dx = w (lam/2) u (1 - t^2) s k."""
    w, u, b, c, lam = 1.7, 2.1, 0.3, 0.2, 1.4
    params = (jnp.array([[b], [u]]), jnp.array([[c], [w]]))
    xs = Scaling(jnp.array([-0.3]), jnp.array([0.5]), jnp.array(-0.9), jnp.array(0.9))
    ys = Scaling(jnp.array([-2.0]), jnp.array([1.0]), jnp.array(-0.9), jnp.array(0.9))
    model = Model(params, xs, ys, ("beta",), ("CY",), lam)
    x = np.linspace(-0.3, 0.5, 17)[:, None]
    s, k = 1.8 / 0.8, 3.0 / 1.8
    t = np.tanh(lam * (u * (s * (x[:, 0] + 0.3) - 0.9) - b) / 2)
    exact = w * lam / 2 * u * (1 - t**2) * s * k
    got = np.asarray(delta_method(model, x, rel_step=1e-4))[:, 0, 0]
    # central error (h^2/6)|z'''|, h = 8e-5, |z'''| <= 2 k |w| (lam u s / 2)^3 ~ 200: ~2e-7, i.e.
    # 2e-8 of max|z'| ~ 9.4; rounding eps |z| / h ~ 1e-11
    np.testing.assert_allclose(got, exact, rtol=0, atol=1e-7 * np.abs(exact).max())
    np.testing.assert_allclose(np.asarray(pdm(model, x))[:, 0, 0], exact, rtol=1e3 * EPS)


def test_steps_and_schemes_are_checked(model_and_data):
    model, X = model_and_data
    rng_ = np.asarray(model.x_scaling.hi) - np.asarray(model.x_scaling.lo)
    np.testing.assert_allclose(default_steps(model), DEFAULT_REL_STEP * rng_, rtol=1e-15)
    h = np.full(5, 1e-4)
    np.testing.assert_array_equal(delta_method(model, X, steps=h), delta_method(model, X, steps=1e-4))
    with pytest.raises(AeroderivError, match="'rstar'"):
        delta_method(model, X, steps=[1e-3, 1e-3, 0.0, 1e-3, 1e-3])
    with pytest.raises(AeroderivError, match="one perturbation per input"):
        delta_method(model, X, steps=[1e-3, 1e-3])
    with pytest.raises(AeroderivError, match="rel_step"):
        zero_method(model, X, rel_step=-1.0)
    with pytest.raises(AeroderivError, match="scheme"):
        delta_method(model, X, scheme="complex")
    with pytest.raises(AeroderivError, match="expected \\(samples, 5\\)"):
        modified_delta_method(model, X[:, :3])


def test_differential_data_within_segments():
    rng = np.random.default_rng(0)
    X = rng.normal(size=(10, 2))
    coef, c0 = np.array([[0.5, -2.0]]), 0.3
    Y = c0 + X @ coef.T
    dX, dY = differential_data(X, Y, segments=(0, 4, 7))
    keep = [1, 2, 3, 5, 6, 8, 9]  # no difference across a boundary (rows 4 and 7 start segments)
    np.testing.assert_array_equal(dX, X[keep] - X[[k - 1 for k in keep]])
    np.testing.assert_array_equal(dY, Y[keep] - Y[[k - 1 for k in keep]])
    np.testing.assert_allclose(dY, dX @ coef.T, rtol=0, atol=16 * EPS * np.abs(Y).max())  # c0 drops out
    assert differential_data(X, Y)[0].shape == (9, 2)
    with pytest.raises(AeroderivError, match="segment"):
        differential_data(X, Y, segments=(0, 12))
    with pytest.raises(AeroderivError, match="equal samples"):
        differential_data(X, Y[:5])
