"""The hand-coded chain rule of Eqs. 16-24 against autodiff (jacfwd) and a NumPy transcription."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from aeroderiv_jax import AeroderivError
from aeroderiv_jax.derivs import chain_rule_jacobian, chain_rule_scaled, check_chain_rule, pdm
from aeroderiv_jax.derivs import _chain_rule as chain_module
from aeroderiv_jax.nn import Model, fit_scaling, forward

INPUTS = ("beta", "pstar", "rstar", "da", "dr")
OUTPUTS = ("CY", "Cl", "Cn")


def make_model(sizes, layout, gain, seed, seeds=None):
    rng = np.random.default_rng(seed)
    X = rng.uniform(-1, 1, (64, 5)) * [0.1, 0.05, 0.02, 0.05, 0.05]
    Y = rng.normal(size=(64, 3)) * [0.05, 0.01, 0.01]
    lead = (() if seeds is None else (seeds,)) + (() if layout == "joint" else (3,))
    params = tuple(jnp.asarray(rng.normal(size=lead + (a + 1, b))) for a, b in zip(sizes[:-1], sizes[1:]))
    return Model(params, fit_scaling(X), fit_scaling(Y), INPUTS, OUTPUTS, gain, layout), X


def rel_error(got, want):
    """max over samples and outputs of max_i |got - want| / max_i |want| (norm-wise, per gradient)."""
    got, want = np.asarray(got), np.asarray(want)
    return float((np.abs(got - want).max(-1) / np.abs(want).max(-1)).max())


CASES = [
    ("joint", (5, 13, 3), 1.0),  # one hidden layer
    ("joint", (5, 9, 7, 3), 2.7),  # two, the paper's U, V, W
    ("joint", (5, 6, 8, 5, 3), 1.3),  # three
    ("per_output", (5, 1, 13, 1), 1.0),  # the paper's stack, one network per output
    ("per_output", (5, 4, 3, 6, 1), 2.2),  # a stack with three hidden layers
]


@pytest.mark.parametrize("layout,sizes,gain", CASES)
@pytest.mark.slow
def test_chain_rule_equals_autodiff(layout, sizes, gain):
    model, X = make_model(sizes, layout, gain, seed=len(sizes))
    jc = chain_rule_jacobian(model, X)
    ja = pdm(model, X)
    assert jc.shape == ja.shape == (64, 3, 5)
    assert rel_error(jc, ja) <= 1e-12  # float64: ~ 4500 eps of room for products of <= 9 factors
    report = check_chain_rule(model, X)
    assert report["ok"] and report["max_bound_ratio"] <= 1.0
    assert report["max_rel_error"] == pytest.approx(rel_error(jc, ja), rel=1e-12, abs=1e-300)


def test_eq24_transcribed_literally_in_numpy():
    """Eq. 24 for the paper's two hidden layers with the conforming (l+1) x l factor [0; diag(f')].

    dz/dchi = diag(dz/dz_norm) W^T [0; diag(f')] V^T [0; diag(g')] U^T [0; I] diag(dchi_norm/dchi)
    """
    model, X = make_model((5, 9, 7, 3), "joint", 1.6, seed=9)
    U, V, W = (np.asarray(w) for w in model.params)
    lam = model.gain
    xs, ys = model.x_scaling, model.y_scaling
    sf = (np.asarray(xs.norm_hi) - np.asarray(xs.norm_lo)) / (np.asarray(xs.hi) - np.asarray(xs.lo))
    uf = (np.asarray(ys.hi) - np.asarray(ys.lo)) / (np.asarray(ys.norm_hi) - np.asarray(ys.norm_lo))
    f = lambda s: (1 - np.exp(-lam * s)) / (1 + np.exp(-lam * s))  # noqa: E731  Eq. 8 as printed
    pad = lambda d: np.vstack([np.zeros((1, d.size)), np.diag(d)])  # noqa: E731
    want = []
    for x in X:
        chi = np.concatenate([[-1.0], np.asarray(xs.norm_lo) + (x - np.asarray(xs.lo)) * sf])
        g = f(U.T @ chi)
        xh = np.concatenate([[-1.0], g])
        fy = f(V.T @ xh)
        gp, fp = lam / 2 * (1 - g**2), lam / 2 * (1 - fy**2)
        want.append(np.diag(uf) @ W.T @ pad(fp) @ V.T @ pad(gp) @ U.T @ pad(np.ones(5)) @ np.diag(sf))
    assert pad(np.ones(7)).shape == (8, 7)  # (l+1) x l, not the printed (l+1) x (l+1)
    assert rel_error(chain_rule_jacobian(model, X), np.stack(want)) <= 1e-12


def test_bias_row_drops_out():
    """W^T [0; diag(f')] = W[1:]^T diag(f'): the bias entry of y is reached by no input."""
    W = np.random.default_rng(2).normal(size=(5, 3))  # weights of a layer with 4 inputs, 3 neurons
    d = np.array([0.3, -0.2, 0.7, 0.1])
    padded = np.asarray(chain_module._bias_padded(jnp.asarray(d)))
    assert padded.shape == (5, 4)
    np.testing.assert_array_equal(W.T @ padded, W[1:].T @ np.diag(d))


def test_chain_rule_scaled_has_the_scaled_jacobian():
    rng = np.random.default_rng(4)
    params = (jnp.asarray(rng.normal(size=(4, 5))), jnp.asarray(rng.normal(size=(6, 2))))
    a = jnp.array([0.2, -0.5, 0.7])

    want = jax.jit(jax.jacfwd(lambda v: forward(params, v, 1.3)))(a)
    got = jax.jit(chain_rule_scaled, static_argnums=2)(params, a, 1.3)
    assert rel_error(got[None], want[None]) <= 1e-12


@pytest.mark.slow
def test_check_on_a_stack_of_seeds():
    model, X = make_model((5, 1, 13, 1), "per_output", 1.0, seed=1, seeds=3)
    report = check_chain_rule(model, X)
    assert report["ok"] and report["max_rel_error"] <= 1e-12 and report["samples"] == 64
    with pytest.raises(AeroderivError, match="seed"):
        chain_rule_jacobian(model, X)


def test_check_detects_a_wrong_jacobian(monkeypatch):
    """The check is not vacuous: a Jacobian off by 1e-9 relative fails it."""
    model, X = make_model((5, 7, 3), "joint", 1.0, seed=2)
    assert check_chain_rule(model, X)["ok"]
    monkeypatch.setattr(chain_module, "pdm", lambda m, x: pdm(m, x) * (1 + 1e-9))
    report = check_chain_rule(model, X)
    assert not report["ok"] and report["max_bound_ratio"] > 1
    assert check_chain_rule(model, X, rtol=1e-8)["ok"]
    assert not check_chain_rule(model, X, rtol=1e-10)["ok"]


@pytest.mark.slow
def test_float32_model_checks_against_float32_eps():
    model, X = make_model((5, 6, 3), "joint", 1.0, seed=3)
    m32 = model.replace(
        params=tuple(w.astype(jnp.float32) for w in model.params),
        x_scaling=type(model.x_scaling)(*(jnp.asarray(v, jnp.float32) for v in model.x_scaling)),
        y_scaling=type(model.y_scaling)(*(jnp.asarray(v, jnp.float32) for v in model.y_scaling)),
    )
    report = check_chain_rule(m32, X)
    assert report["dtype"] == "float32" and report["ok"]
    assert report["max_rel_error"] < 1e3 * np.finfo(np.float32).eps
