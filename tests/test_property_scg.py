"""Property-based tests (hypothesis) of SCG (Sec. II.C) on random small networks and data, and
of the hand-coded chain rule (Eqs. 16-24) against autodiff on random architectures.

SCG invariants, pass by pass:

* a successful pass (step 7, Delta_k >= 0) never raises the cost. SCG accepts a trial point
  when Delta_k = 2 delta_k (E(w_k) - E(w_k + alpha_k p_k)) / mu_k^2 >= 0 with delta_k > 0 (step 4
  makes it so), i.e. exactly when the computed trial cost is not above the computed current one:
  the recorded costs are those very numbers, so E_{k+1} <= E_k holds without any tolerance. Only
  an underflow of delta_k (E_k - E_{k+1}) below the smallest normal number could let a larger
  trial cost through; the random problems here stay far from that.
* re-evaluated independently (NumPy, float64) the cost can still not rise by more than rounding:
  each evaluation of Eq. 15 lies within B of the exact value, B the forward-error bound of
  :func:`cost_with_bound` (built from eps and the sizes of the weights, activations and
  residuals, i.e. the cost scale), so E_np(w_{k+1}) <= E_np(w_k) + 2 B_k + 2 B_{k+1}.
* a failed pass leaves the weights and the cost exactly as they were;
* lambda_k stays positive and finite (steps 4, 7 and 8 only double, quarter or add a positive
  amount; quartering from 1e-6 would need some 500 consecutive quarterings to underflow), and
  the scaled curvature delta_k stays positive.
"""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from aeroderiv_jax.derivs import check_chain_rule
from aeroderiv_jax.nn import Model, fit_scaling
from aeroderiv_jax.train import ScgConfig, Status, cost, scg_init, scg_step

EPS = np.finfo(np.float64).eps
U = EPS / 2
ETA = np.finfo(np.float64).smallest_normal  # XLA on CPU flushes subnormals to zero
TANH_ULP = 8  # tanh accurate to 8 ulp (checked by tests/test_property_nn.py::test_tanh_accuracy)
W_MAX = 2.0
PASSES = 25

SETTINGS = settings(
    max_examples=8, deadline=None, database=None, derandomize=True,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
# few shapes, so that the jitted step compiles once per (architecture, samples)
ARCHS = [(2, 3, 1), (3, 4, 2), (2, 1, 5, 1)]
SAMPLES = [8, 16]

finite = dict(allow_nan=False, allow_infinity=False)


def gamma(n: int) -> float:
    """Error constant of an n-term sum or dot product in any order (Higham, Sec. 3.1)."""
    return n * U / (1 - n * U)


def cost_with_bound(params, X, Y, gain=1.0):
    """NumPy Eq. 15, E = 1/(2P) sum (d - z)^2, and a bound B on |fl(E) - E| for any evaluation.

    Layer by layer (as in tests/test_property_nn.py): s = W^T [-1, x] errs by at most
    gamma(n+1) |W|^T (|c| + e_c) + |W|^T e_c; tanh(gain s / 2) by (gain/2) e_s (slope <= 1), one
    rounding of its argument and TANH_ULP ulp. The residual r = d - z errs by e_z + u |r|; the sum
    of squares by 1/P sum (|r| + e_r) e_r + 1/(2P) sum e_r^2 + gamma(n + 2) 1/(2P) sum (|r| + 2 e_r)^2
    (n = P m terms, two more roundings for the scaling by 1/(2P)).
    """
    h = 0.5 * gain
    x = np.asarray(X, np.float64)
    ex = np.zeros_like(x)
    P = x.shape[0]
    ones = -np.ones((P, 1))
    for k, w in enumerate(params):
        w = np.asarray(w, np.float64)
        c = np.hstack([ones, x])
        ec = np.hstack([np.zeros((P, 1)), ex])
        s = c @ w
        es = gamma(c.shape[1]) * ((np.abs(c) + ec) @ np.abs(w)) + ec @ np.abs(w) + 2 * c.shape[1] * ETA
        if k == len(params) - 1:
            z, ez = s, es
            break
        x = np.tanh(h * s)
        ex = h * es + U * h * np.abs(s) + TANH_ULP * EPS * np.abs(x) + 2 * ETA
    r = np.asarray(Y, np.float64) - z
    er = ez + U * np.abs(r)
    E = 0.5 * np.sum(r**2) / P
    B = (np.sum((np.abs(r) + er) * er) + 0.5 * np.sum(er**2)
         + gamma(r.size + 2) * 0.5 * np.sum((np.abs(r) + 2 * er) ** 2)) / P + ETA
    return E, B


def _eq15(params, data):
    X, Y = data
    return cost(params, X, Y)


@jax.jit
def _init(params, data):
    return scg_init(functools.partial(_eq15, data=data), params, ScgConfig())


@jax.jit
def _step(state, data):
    return scg_step(functools.partial(_eq15, data=data), state, ScgConfig())


@st.composite
def problems(draw):
    sizes = draw(st.sampled_from(ARCHS))
    P = draw(st.sampled_from(SAMPLES))
    params = tuple(
        draw(hnp.arrays(np.float64, (a + 1, b), elements=st.floats(-W_MAX, W_MAX, **finite)))
        for a, b in zip(sizes[:-1], sizes[1:])
    )
    X = draw(hnp.arrays(np.float64, (P, sizes[0]), elements=st.floats(-1.0, 1.0, **finite)))
    Y = draw(hnp.arrays(np.float64, (P, sizes[-1]), elements=st.floats(-0.9, 0.9, **finite)))
    return params, X, Y


def _flat(params):
    return np.concatenate([np.asarray(w).ravel() for w in params])


@SETTINGS
@given(problems())
@pytest.mark.slow
def test_scg_never_raises_the_cost_and_lambda_stays_positive(problem):
    params, X, Y = problem
    data = (jnp.asarray(X), jnp.asarray(Y))
    state = _init(tuple(jnp.asarray(w) for w in params), data)
    E_np, B = cost_with_bound(state.params, X, Y)
    assert abs(float(state.cost) - E_np) <= 2 * B  # the bound holds for JAX's evaluation too
    for _ in range(PASSES):
        if int(state.status) != Status.RUNNING:
            break
        new = _step(state, data)
        lam, delta = float(new.lam), float(new.delta)
        assert np.isfinite(lam) and lam > 0, lam
        assert np.isfinite(float(new.lam_bar)) and float(new.lam_bar) >= 0
        assert int(new.status) in (Status.RUNNING, Status.CONVERGED, Status.STALLED)
        if int(new.status) == Status.STALLED:
            break
        assert np.isfinite(delta) and delta > 0, delta
        if bool(new.success):
            assert float(new.cost) <= float(state.cost)  # exactly: the numbers step 7 compared
            E_new, B_new = cost_with_bound(new.params, X, Y)
            assert abs(float(new.cost) - E_new) <= 2 * B_new
            assert E_new <= E_np + 2 * B + 2 * B_new
            E_np, B = E_new, B_new
        else:
            assert float(new.cost) == float(state.cost)
            np.testing.assert_array_equal(_flat(new.params), _flat(state.params))
        state = new


# --------------------------------------------------------------------------------------------
# the chain rule of Eqs. 16-24 against autodiff on random architectures


@st.composite
def chain_models(draw):
    layout = draw(st.sampled_from(["joint", "per_output"]))
    n_in = draw(st.integers(1, 4))
    n_out = draw(st.integers(1, 3))
    hidden = tuple(draw(st.lists(st.integers(1, 6), min_size=1, max_size=3)))
    gain = draw(st.sampled_from([1.0, 2.5]))
    sizes = (n_in, *hidden, n_out if layout == "joint" else 1)
    lead = () if layout == "joint" else (n_out,)
    params = tuple(
        jnp.asarray(draw(hnp.arrays(np.float64, lead + (a + 1, b),
                                    elements=st.floats(-W_MAX, W_MAX, **finite))))
        for a, b in zip(sizes[:-1], sizes[1:])
    )
    X = draw(hnp.arrays(np.float64, (6, n_in), elements=st.floats(-10.0, 10.0, **finite)))
    X[0], X[1] = -10.0, 10.0  # a range for the Eq. 13 scaling of every input
    Yr = np.vstack([np.full(n_out, -1.0), np.full(n_out, 2.0)])
    model = Model(params, fit_scaling(X), fit_scaling(Yr), tuple(f"x{i}" for i in range(n_in)),
                  tuple(f"y{j}" for j in range(n_out)), gain, layout)
    return model, X


@settings(max_examples=10, deadline=None, database=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(chain_models())
@pytest.mark.slow
def test_chain_rule_equals_autodiff_on_random_architectures(case):
    """Eqs. 16-24 by hand (any number of hidden layers, joint or one network per output) agree
    with jax.jacfwd within the forward-error bound that check_chain_rule derives from eps."""
    model, X = case
    report = check_chain_rule(model, X)
    assert report["ok"], report
    assert report["max_bound_ratio"] <= 1.0
