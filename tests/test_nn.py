"""Network (Eqs. 4-14) and scaling (Eq. 13) against plain NumPy transcriptions."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from _bounds import network_output_bound
from aeroderiv_jax import AeroderivError
from aeroderiv_jax.nn import (
    Model,
    activation,
    activation_derivative,
    fit_scaling,
    forward,
    forward_batch,
    init_network,
    init_stack,
    layer_sizes,
    num_weights,
    predict,
    predict_batch,
    scale,
    unscale,
)


def numpy_forward(params, a, lam):
    """Eq. 14 written out with the printed quotient of Eq. 8 (safe for moderate arguments)."""
    f = lambda s: (1 - np.exp(-lam * s)) / (1 + np.exp(-lam * s))  # noqa: E731
    x = np.asarray(a, float)
    for w in params[:-1]:
        x = f(np.asarray(w).T @ np.concatenate([[-1.0], x]))
    return np.asarray(params[-1]).T @ np.concatenate([[-1.0], x])


@pytest.mark.parametrize("sizes", [(5, 13, 3), (5, 1, 13, 1), (3, 4, 6, 5, 2)])
@pytest.mark.parametrize("gain", [1.0, 2.5])
@pytest.mark.slow
def test_forward_matches_numpy(sizes, gain):
    params = init_network(jax.random.PRNGKey(1), sizes, init="normal", scale=0.8)
    A = np.random.default_rng(0).uniform(-0.9, 0.9, (7, sizes[0]))
    got = np.asarray(forward_batch(params, jnp.asarray(A), gain))
    want = np.stack([numpy_forward(params, a, gain) for a in A])
    # each within network_output_bound of exact (tests/_bounds.py: gamma(n + 1) per layer, the
    # activation's 8 ulp for tanh, 2 eps absolute for the quotient), so within twice it
    _, bound = network_output_bound([np.asarray(w) for w in params], A, gain)
    assert np.all(np.abs(got - want) <= 2 * bound)


def test_activation_is_eq8_and_stable():
    a = np.linspace(-20, 20, 101)
    want = (1 - np.exp(-1.3 * a)) / (1 + np.exp(-1.3 * a))
    np.testing.assert_allclose(activation(jnp.asarray(a), 1.3), want, rtol=1e-12, atol=1e-15)
    # the printed quotient overflows for large negative arguments; ours does not
    assert float(activation(jnp.asarray(-1e4), 1.0)) == -1.0
    # derivative against central differences
    h = 1e-6
    fd = (activation(a + h, 1.3) - activation(a - h, 1.3)) / (2 * h)
    # central-difference error: O(h^2) truncation plus O(eps/h) ~ 2e-10 rounding
    np.testing.assert_allclose(activation_derivative(jnp.asarray(a), 1.3), fd, rtol=1e-7, atol=5e-10)


@pytest.mark.slow
def test_shapes_and_init_distributions():
    p = init_network(jax.random.PRNGKey(0), (5, 1, 13, 1))
    assert [w.shape for w in p] == [(6, 1), (2, 13), (14, 1)]
    assert layer_sizes(p) == (5, 1, 13, 1)
    assert num_weights(p) == 6 + 26 + 14
    assert all(float(jnp.max(jnp.abs(w))) <= 0.5 for w in p)
    g = init_network(jax.random.PRNGKey(0), (5, 13, 3), init="glorot", scale=1.0)
    assert float(jnp.max(jnp.abs(g[0]))) <= np.sqrt(6 / (6 + 13))
    with pytest.raises(AeroderivError, match="init"):
        init_network(jax.random.PRNGKey(0), (5, 3), init="bogus")
    with pytest.raises(AeroderivError, match="sizes"):
        init_network(jax.random.PRNGKey(0), (5,))


@pytest.mark.slow
def test_stack_equals_individual_networks():
    keys = jax.random.split(jax.random.PRNGKey(3), 4)
    stack = init_stack(keys, (5, 6, 2))
    x = jnp.linspace(-0.5, 0.5, 5)
    out = jax.vmap(forward, in_axes=(0, None))(stack, x)
    for i, k in enumerate(keys):
        single = init_network(k, (5, 6, 2))
        # the same weights bit for bit: threefry bits are integers, and U(-0.5, 0.5) maps them
        # to floats by exact operations (bits to [1, 2), minus 1, times 1.0, one rounding of -0.5)
        for a, b in zip(single, stack):
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b[i]))
        # the vmapped forward pass is another XLA program (a batched product, other fusions) than
        # the single one: each within network_output_bound (tests/_bounds.py) of exact
        _, bound = network_output_bound([np.asarray(w) for w in single], np.asarray(x)[None])
        assert np.all(np.abs(np.asarray(out[i]) - np.asarray(forward(single, x))) <= 2 * bound[0])


def test_scaling_round_trip_and_range():
    rng = np.random.default_rng(0)
    X = rng.normal(size=(50, 4)) * [1, 10, 0.01, 3] + [0, 5, -1, 2]
    s = fit_scaling(X)
    Xn = scale(s, jnp.asarray(X))
    np.testing.assert_allclose(Xn.min(0), -0.9, atol=1e-14)
    np.testing.assert_allclose(Xn.max(0), 0.9, atol=1e-14)
    np.testing.assert_allclose(unscale(s, Xn), X, rtol=1e-13, atol=1e-13)
    # Eq. 13 written out
    lo, hi = X.min(0), X.max(0)
    np.testing.assert_allclose(Xn, -0.9 + (X - lo) * 1.8 / (hi - lo), rtol=1e-13, atol=1e-14)


def test_constant_channel_is_named():
    X = np.c_[np.arange(5.0), np.ones(5)]
    with pytest.raises(AeroderivError, match="'dr'.*constant"):
        fit_scaling(X, names=["beta", "dr"])
    with pytest.raises(AeroderivError, match="'beta'.*non-finite"):
        fit_scaling(np.c_[[0.0, np.nan, 1.0]], names=["beta"])


@pytest.mark.parametrize("layout", ["joint", "per_output"])
@pytest.mark.slow
def test_model_predict_physical(layout):
    rng = np.random.default_rng(1)
    X = rng.normal(size=(20, 3))
    Y = rng.normal(size=(20, 2)) * [0.1, 5.0]
    xs, ys = fit_scaling(X), fit_scaling(Y)
    if layout == "joint":
        params = init_network(jax.random.PRNGKey(0), (3, 4, 2))
    else:
        params = init_stack(jax.random.split(jax.random.PRNGKey(0), 2), (3, 1, 4, 1))
    m = Model(params, xs, ys, ("a", "b", "c"), ("y1", "y2"), 1.0, layout)
    got = predict_batch(m, jnp.asarray(X))
    Xn = -0.9 + (X - X.min(0)) * 1.8 / (X.max(0) - X.min(0))
    if layout == "joint":
        Zn = np.stack([numpy_forward(params, a, 1.0) for a in Xn])
    else:
        Zn = np.stack(
            [[numpy_forward([w[k] for w in params], a, 1.0)[0] for k in range(2)] for a in Xn]
        )
    Z = Y.min(0) + (Zn + 0.9) * (Y.max(0) - Y.min(0)) / 1.8
    np.testing.assert_allclose(got, Z, rtol=1e-12)
    np.testing.assert_allclose(predict(m, jnp.asarray(X[0])), Z[0], rtol=1e-12)
    # the model is a pytree: it goes through jit
    np.testing.assert_allclose(jax.jit(predict_batch)(m, jnp.asarray(X)), Z, rtol=1e-12)
