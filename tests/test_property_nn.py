"""Property-based tests (hypothesis) of the Eq. 13 scaling and the network of Eqs. 4-14 on
arbitrary finite inputs.

Tolerances are rounding-error bounds derived below in the standard model of floating-point
arithmetic, fl(a op b) = (a op b)(1 + d) + e with |d| <= u = eps / 2 and |e| <= ETA, the smallest
normal number (XLA on CPU flushes subnormals to zero); where the finite-output property
stops holding (an input so large that the scaled input or a pre-activation overflows), a strict
xfail test records it.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from aeroderiv_jax import AeroderivError
from aeroderiv_jax.nn import (
    Model,
    Scaling,
    fit_scaling,
    forward,
    forward_batch,
    predict,
    predict_batch,
    scale,
    unscale,
)

EPS = np.finfo(np.float64).eps
U = EPS / 2
FMAX = np.finfo(np.float64).max
# XLA on CPU flushes subnormal results to zero: every operation may also err by this much
ETA = np.finfo(np.float64).smallest_normal
# XLA's float64 tanh is accurate to 6.5 ulp (measured against long-double tanh); the bounds
# allow TANH_ULP ulp, and test_tanh_accuracy checks that assumption.
TANH_ULP = 8
W_MAX = 4.0  # weights drawn from [-W_MAX, W_MAX]
BATCH = 6

SETTINGS = settings(
    max_examples=50, deadline=None, database=None, derandomize=True,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
JOINT = [(3, 4, 2), (5, 1, 13, 1), (4, 6, 5, 3)]
TARGETS = [(-0.9, 0.9), (-1.0, 1.0), (0.0, 1.0)]  # hi - lo exact in binary

finite = dict(allow_nan=False, allow_infinity=False)

_forward = jax.jit(forward)
_forward_batch = jax.jit(forward_batch)
_predict = jax.jit(predict)
_predict_batch = jax.jit(predict_batch)
_jacobian = jax.jit(jax.jacfwd(predict, argnums=1))


def safe_input_bound(n_in: int) -> float:
    """|a_j| <= this keeps every first-layer pre-activation below FMAX / 2 (|w| <= W_MAX)."""
    return FMAX / (2 * W_MAX * (n_in + 1))


def sech2(x):
    """1 - tanh(x)^2 without overflow."""
    e = np.exp(-2 * np.abs(x))
    return 4 * e / (1 + e) ** 2


def gamma(n: int) -> float:
    """Error constant of an n-term dot product in any summation order (Higham, Sec. 3.1)."""
    return n * U / (1 - n * U)


def forward_with_bound(params, a, gain, e_in=0.0):
    """NumPy transcription of Eq. 14 and a bound on the rounding error of any evaluation of it.

    For a layer s = W^T [-1, x]: |fl(s) - s| <= gamma(n+1) |W|^T [1, |x| + e_x] + |W|^T [0, e_x].
    The activation tanh(gain s / 2) adds one rounding of its argument and TANH_ULP ulp, and
    passes the argument's error on times the largest slope sech^2 between the computed and the
    exact argument (mean-value theorem), so saturated neurons pass on (almost) nothing.
    Returns (z, bound), both per output.
    """
    h = 0.5 * gain
    x = np.asarray(a, np.float64)
    ex = np.broadcast_to(np.asarray(e_in, np.float64), x.shape)
    for k, w in enumerate(params):
        w = np.asarray(w, np.float64)
        c = np.concatenate([[-1.0], x])
        ec = np.concatenate([[0.0], ex])
        s = w.T @ c
        es = gamma(c.size) * (np.abs(w).T @ (np.abs(c) + ec)) + np.abs(w).T @ ec + 2 * c.size * ETA
        if k == len(params) - 1:
            return s, es
        arg_err = h * es + U * h * np.abs(s) + ETA
        x = np.tanh(h * s)
        # the exact and the numpy argument both lie within arg_err of each evaluation's argument
        slope = sech2(np.maximum(h * np.abs(s) - 2 * arg_err, 0.0))
        ex = arg_err * slope + TANH_ULP * EPS * np.abs(x) + ETA


def predict_with_bound(model: Model, x):
    """NumPy transcription of predict (Eq. 13, network, inverse Eq. 13) and its error bound.

    scale: t = (x - lo) f, f = 1.8 / (hi - lo): three roundings of t and one of f, then one
    in -0.9 + t. unscale: d = z + 0.9 (one rounding), g = (hi - lo) / 1.8 (two), d g (one),
    lo + d g (one).
    """
    xs, ys = model.x_scaling, model.y_scaling
    f = (np.asarray(xs.norm_hi) - np.asarray(xs.norm_lo)) / (np.asarray(xs.hi) - np.asarray(xs.lo))
    t = (np.asarray(x) - np.asarray(xs.lo)) * f
    xn = np.asarray(xs.norm_lo) + t
    e0 = 4 * U * np.abs(t) + U * np.abs(xn) + 4 * ETA * (1 + f)
    if model.layout == "joint":
        zn, ez = forward_with_bound(model.params, xn, model.gain, e0)
    else:
        outs = [
            forward_with_bound([np.asarray(w)[k] for w in model.params], xn, model.gain, e0)
            for k in range(len(model.outputs))
        ]
        zn, ez = (np.array([o[i][0] for o in outs]) for i in (0, 1))
    g = (np.asarray(ys.hi) - np.asarray(ys.lo)) / (np.asarray(ys.norm_hi) - np.asarray(ys.norm_lo))
    d = zn - np.asarray(ys.norm_lo)
    y = np.asarray(ys.lo) + d * g
    return y, g * ez + 4 * U * np.abs(d) * g + U * np.abs(y) + 4 * ETA * (1 + g)


@st.composite
def networks(draw, archs=JOINT):
    sizes = draw(st.sampled_from(archs))
    params = tuple(
        draw(hnp.arrays(np.float64, (n_in + 1, n_out), elements=st.floats(-W_MAX, W_MAX, **finite)))
        for n_in, n_out in zip(sizes[:-1], sizes[1:])
    )
    return sizes, params


@st.composite
def scalings(draw, n):
    lo = draw(hnp.arrays(np.float64, n, elements=st.floats(-100, 100, **finite)))
    span = draw(hnp.arrays(np.float64, n, elements=st.floats(1e-6, 1e6, **finite)))
    return Scaling(jnp.asarray(lo), jnp.asarray(lo + span), jnp.asarray(-0.9), jnp.asarray(0.9))


@st.composite
def models(draw):
    layout = draw(st.sampled_from(["joint", "per_output"]))
    if layout == "joint":
        sizes, params = draw(networks())
        n_in, n_out = sizes[0], sizes[-1]
    else:
        n_in, n_out = 5, 3  # the paper's 5 -> 1 -> 13 -> 1 per coefficient
        params = tuple(
            draw(hnp.arrays(np.float64, (n_out, a + 1, b), elements=st.floats(-W_MAX, W_MAX, **finite)))
            for a, b in ((5, 1), (1, 13), (13, 1))
        )
    params = tuple(jnp.asarray(w) for w in params)
    gain = draw(st.sampled_from([1.0, 2.5]))  # gain is static in Model: few compilations
    names_in = tuple(f"x{i}" for i in range(n_in))
    names_out = tuple(f"y{i}" for i in range(n_out))
    return Model(params, draw(scalings(n_in)), draw(scalings(n_out)), names_in, names_out, gain, layout)


def safe_physical_bound(model: Model) -> float:
    """|x_j| <= this keeps the scaled inputs within safe_input_bound."""
    xs = model.x_scaling
    f = np.asarray((xs.norm_hi - xs.norm_lo) / (xs.hi - xs.lo))
    with np.errstate(over="ignore"):
        bound = 0.5 * safe_input_bound(len(model.inputs)) / float(np.max(f))
    return min(FMAX / 4, bound)  # and x - lo stays finite


def data_arrays(max_abs):
    shape = st.tuples(st.integers(2, 12), st.integers(1, 4))
    return hnp.arrays(np.float64, shape, elements=st.floats(-max_abs, max_abs, **finite))


# --------------------------------------------------------------------------------------------
# Eq. 13 scaling


@SETTINGS
@given(data_arrays(FMAX / 8), st.sampled_from(TARGETS))
@pytest.mark.slow
def test_scaling_round_trip_and_range(X, target):
    """Any finite data with |x| <= FMAX/8, so that the range R = hi - lo is finite and the scale
    factor 1.8/R a normal number (test_scaling_range_overflow_is_an_error covers larger ranges):
    either a named refusal of a channel that barely varies, or a scaling that maps the data onto
    the target range and back.

    Round trip (Eq. 13 then its inverse), to first order in u: the scaled value carries
    4u|t| + u|z_norm| <= 8.1u (t = (z - lo) f <= 1.8, |z_norm| <= 0.9); unscaling multiplies that
    and its own 1.8u by g = R/1.8, adds 3u|d g| <= 3u R and u|z|: 8.5u R + u|z| in all, plus a
    few ETA (times g, in scaled units) where an intermediate is flushed to zero.
    """
    lo, hi = X.min(0), X.max(0)
    try:
        s = fit_scaling(X, target=target)
    except AeroderivError as e:
        j = int(str(e).split("'column ")[1].split("'")[0])
        assert "constant" in str(e)
        assert hi[j] - lo[j] <= 1e-9 * max(1.0, abs(lo[j]), abs(hi[j]))  # only near-constant channels
        return
    Xn = np.asarray(scale(s, jnp.asarray(X)))
    assert np.isfinite(Xn).all()
    t0, t1 = target
    cols = range(X.shape[1])
    np.testing.assert_array_equal(Xn[X.argmin(0), cols], t0)  # the minimum exactly
    # the maximum: t = fl(R) f with f = fl((t1 - t0) / fl(R)) has two roundings, eps (t1 - t0),
    # and t0 + t one more, u |t1|
    tol = ((t1 - t0) + 0.5 * max(abs(t0), abs(t1))) * EPS
    assert (np.abs(Xn[X.argmax(0), cols] - t1) <= tol).all()
    assert (Xn >= t0).all() and (Xn <= t1 + tol).all()
    back = np.asarray(unscale(s, jnp.asarray(Xn)))
    R = hi - lo
    assert (np.abs(back - X) <= (8.5 * U) * R + U * np.abs(X) + 4 * ETA * (1 + R)).all()


@SETTINGS
@given(
    data_arrays(1e6),
    st.integers(0, 3),
    st.one_of(st.floats(**finite), st.sampled_from([0.0, -0.0, 5e-324, FMAX, -FMAX])),
)
def test_constant_channel_is_an_error_not_nan(X, j, value):
    j = j % X.shape[1]
    X = X.copy()
    X[:, j] = value
    names = [f"ch{i}" for i in range(X.shape[1])]
    with pytest.raises(AeroderivError, match="constant") as e:
        fit_scaling(X, names=names)
    # the message names a constant channel (the first, if others happen to be constant too)
    k = names.index(str(e.value).split("'")[1])
    assert k <= j and np.ptp(X[:, k]) <= 1e-12 * max(1.0, np.abs(X[:, k]).max())


@pytest.mark.parametrize("X", [[[-1e308], [1e308]], [[-4.5e307], [3.6e307]]], ids=["inf", "subnormal"])
def test_scaling_range_overflow_is_an_error(X):
    with pytest.raises(AeroderivError, match="column 0"):
        fit_scaling(np.array(X))


# --------------------------------------------------------------------------------------------
# the network


def test_tanh_accuracy():
    """The TANH_ULP assumption of the bounds, against tanh in extended precision."""
    if np.finfo(np.longdouble).eps >= EPS:
        pytest.skip("no extended-precision long double on this platform")
    x = np.concatenate([np.linspace(-30, 30, 20001), np.geomspace(1e-300, 30, 2000)])
    x = np.concatenate([x, -x])
    got = np.asarray(jax.jit(jnp.tanh)(x)).astype(np.longdouble)
    ref = np.tanh(x.astype(np.longdouble))
    ulp = np.spacing(np.abs(ref).astype(np.float64)).astype(np.longdouble)
    assert (np.abs(got - ref) <= TANH_ULP * ulp).all()


@SETTINGS
@given(st.data(), networks(), st.floats(0.1, 3.0, **finite))
@pytest.mark.slow
def test_forward_finite_and_batch_equals_loop(data, net, gain):
    """For every finite input that cannot overflow a pre-activation (up to ~1e306 here): finite
    outputs (tanh bounds every hidden unit), and batch, loop and a NumPy transcription agree within
    the rounding-error bound of :func:`forward_with_bound` (each within the bound of the exact
    value, so within twice it of each other)."""
    sizes, params = net
    n_in = sizes[0]
    M = safe_input_bound(n_in)
    A = data.draw(hnp.arrays(np.float64, (BATCH, n_in), elements=st.floats(-M, M, **finite)))
    pj = tuple(jnp.asarray(w) for w in params)
    batch = np.asarray(_forward_batch(pj, jnp.asarray(A), gain))
    loop = np.stack([np.asarray(_forward(pj, jnp.asarray(a), gain)) for a in A])
    assert batch.shape == (BATCH, sizes[-1]) and np.isfinite(batch).all() and np.isfinite(loop).all()
    ref, bound = zip(*(forward_with_bound(params, a, gain) for a in A))
    ref, bound = np.stack(ref), np.stack(bound)
    assert np.isfinite(bound).all()
    assert (np.abs(batch - loop) <= 2 * bound).all()
    assert (np.abs(batch - ref) <= 2 * bound).all()


@SETTINGS
@given(st.data(), models())
@pytest.mark.slow
def test_predict_finite_batch_equals_loop_and_jacobian_finite(data, model):
    """Physical in, physical out (Eq. 13, network, inverse Eq. 13) for physical inputs up to the
    size whose scaled value cannot overflow a pre-activation; jax.jacfwd of predict is finite."""
    X_MAX = safe_physical_bound(model)
    elements = st.floats(-X_MAX, X_MAX, **finite)
    X = data.draw(hnp.arrays(np.float64, (BATCH, len(model.inputs)), elements=elements))
    batch = np.asarray(_predict_batch(model, jnp.asarray(X)))
    loop = np.stack([np.asarray(_predict(model, jnp.asarray(x))) for x in X])
    assert batch.shape == (BATCH, len(model.outputs))
    assert np.isfinite(batch).all() and np.isfinite(loop).all()
    ref, bound = zip(*(predict_with_bound(model, x) for x in X))
    ref, bound = np.stack(ref), np.stack(bound)
    assert (np.abs(batch - loop) <= 2 * bound).all()
    assert (np.abs(batch - ref) <= 2 * bound).all()
    for x in X[:2]:
        J = np.asarray(_jacobian(model, jnp.asarray(x)))
        assert J.shape == (len(model.outputs), len(model.inputs)) and np.isfinite(J).all()


@pytest.mark.slow
@pytest.mark.xfail(
    strict=True,
    raises=AssertionError,
    reason="nn.predict: a finite input far outside the training range scales to inf, and inf * w "
    "with weights of both signs gives inf - inf = NaN in the first layer (documented limit)",
)
def test_predict_finite_for_every_finite_input():
    w0 = jnp.array([[0.1, 0.2], [0.5, -0.3], [-0.4, 0.3]])  # weights of both signs
    params = (w0, jnp.array([[0.0], [1.0], [1.0]]))
    xs = Scaling(jnp.zeros(2), jnp.full(2, 1e-3), jnp.asarray(-0.9), jnp.asarray(0.9))
    ys = Scaling(jnp.zeros(1), jnp.ones(1), jnp.asarray(-0.9), jnp.asarray(0.9))
    model = Model(params, xs, ys, ("beta", "dr"), ("Cn",))
    assert np.isfinite(np.asarray(predict(model, jnp.array([1e307, 1e307])))).all()
