"""train(): Eq. 15, the paper's SCG-vs-gradient-descent claim, vmapped batches against loops,
chunking, interruption, snapshots, dtypes and input errors."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import aeroderiv_jax.train as T
from _bounds import network_cost_bound
from aeroderiv_jax import AeroderivError
from aeroderiv_jax.nn import init_network, init_stack
from aeroderiv_jax.train import Status, TrainResult, cost, residuals, status_message, train

EPS = np.finfo(np.float64).eps
N_ITERS = 40
SHORT = 12  # the batch-vs-loop comparisons (see BATCH_RTOL)


def numpy_forward(params, A, lam=1.0):
    """Eq. 14 over the rows of A, with Eq. 8 as printed."""
    f = lambda s: (1 - np.exp(-lam * s)) / (1 + np.exp(-lam * s))  # noqa: E731
    x = np.asarray(A, float)
    ones = -np.ones((x.shape[0], 1))
    for w in params[:-1]:
        x = f(np.hstack([ones, x]) @ np.asarray(w))
    return np.hstack([ones, x]) @ np.asarray(params[-1])


def numpy_cost(params, X, Y, lam=1.0):
    """Eq. 15: 1/(2P) sum_j sum_i (d - z)^2."""
    return 0.5 * np.sum((np.asarray(Y) - numpy_forward(params, X, lam)) ** 2) / X.shape[0]


def assert_is_eq15(E, params, X, Y, lam=1.0):
    """XLA's cost E is Eq. 15 of params: it and the NumPy transcription are each within
    network_cost_bound of the exact value (tests/_bounds.py: the forward pass layer by layer,
    then the N-term sum, gamma(N), in any summation order), so within twice it of each other."""
    ref = numpy_cost(params, X, Y, lam)
    bound = 2 * network_cost_bound([np.asarray(w) for w in params], X, Y, lam)
    assert abs(float(E) - ref) <= bound, (float(E), ref, bound)


@pytest.fixture(scope="module")
def data():
    rng = np.random.default_rng(0)
    X = rng.uniform(-0.9, 0.9, (200, 5))
    Y = np.hstack(
        [
            0.5 * np.sin(2 * X[:, :1]) + 0.3 * X[:, 1:2] * X[:, 2:3] - 0.2 * X[:, 3:4] ** 2,
            0.4 * np.tanh(X[:, :1] - X[:, 4:5]),
            0.3 * X[:, 1:2] + 0.2 * X[:, 2:3] * X[:, 0:1],
        ]
    )
    return X, Y


def test_methods_and_their_configs():
    """The methods train() knows, in order, each with a frozen (hashable, so static) config."""
    assert T.METHODS == ("scg", "gd", "bfgs", "lm", "lbfgs", "ncg")
    for m in T.METHODS:
        cfg = T.method_config(m)
        assert dataclasses.is_dataclass(cfg) and cfg == T.method_config(m)
        assert hash(cfg) == hash(T.method_config(m))
        with pytest.raises(dataclasses.FrozenInstanceError):
            setattr(cfg, next(iter(cfg.__dataclass_fields__)), None)


def _quadratic(x, data):
    """0.5 |A x - b|^2 with the data as the run's argument; counts its traces."""
    _TRACES[0] += 1
    A, b = data
    return 0.5 * jnp.sum((A @ x - b) ** 2)


def _linear_residual(x, data):
    _TRACES[0] += 1
    A, b = data
    return A @ x - b


_TRACES = [0]
_RUNS = [
    (T.scg_run, T.ScgConfig(), _quadratic),
    (T.gd_run, T.GdConfig(learning_rate=0.45), _quadratic),
    (T.bfgs_run, T.BfgsConfig(), _quadratic),
    (T.lm_run, T.LmConfig(), _linear_residual),
    (T.lbfgs_run, T.LbfgsConfig(), _quadratic),
    (T.ncg_run, T.NcgConfig(), _quadratic),
]


@pytest.mark.parametrize("run, config, fun", _RUNS, ids=[r[0].__name__ for r in _RUNS])
@pytest.mark.slow
def test_run_takes_the_data_as_arguments_without_recompiling(run, config, fun):
    """``*_run(fun, params, config, max_iters, args=data)`` calls ``fun(params, data)`` with the
    data traced: new data of the same shapes reuse the compiled program (fun is not traced
    again), and the result is the one of the closure ``fun(params)`` over the same data."""
    A = jnp.diag(jnp.array([2.0, 1.0, 0.5]))
    b1, b2 = jnp.array([1.0, -1.0, 0.5]), jnp.array([0.3, 0.2, -0.4])
    x0 = jnp.zeros(3)
    _TRACES[0] = 0
    out1 = run(fun, x0, config, 400, args=(A, b1))
    traced = _TRACES[0]
    assert traced > 0
    out2 = run(fun, x0, config, 400, args=(A, b2))
    assert _TRACES[0] == traced  # no new trace, hence no new compilation
    # the closure bakes the data in as constants (XLA may fold them: equal up to rounding);
    # both converge (|grad| <= sqrt(eps) |grad_0|) to the solution b / diag(A)
    for out, b in ((out1, b1), (out2, b2)):
        closed = run(lambda x, b=b: fun(x, (A, b)), x0, config, 400)
        assert int(out.status) == int(closed.status) == Status.CONVERGED
        solution = np.asarray(b / jnp.diag(A))
        np.testing.assert_allclose(np.asarray(out.params), solution, rtol=1e-6)
        np.testing.assert_allclose(np.asarray(closed.params), solution, rtol=1e-6)


@jax.jit
def _cost_and_residuals(p, X, Y, gain):
    return cost(p, X, Y, gain), residuals(p, X, Y, gain)


@pytest.mark.parametrize("gain", [1.0, 2.0])
@pytest.mark.slow
def test_cost_and_residuals_are_eq15(data, gain):
    X, Y = data
    p = init_network(jax.random.PRNGKey(3), (5, 4, 3, 3), init="normal", scale=0.7)
    E, r = _cost_and_residuals(p, jnp.asarray(X), jnp.asarray(Y), jnp.asarray(gain))
    assert_is_eq15(E, p, X, Y, gain)
    assert r.shape == (200 * 3,)
    assert_is_eq15(0.5 * float(r @ r), p, X, Y, gain)  # the bound covers the 1/sqrt(P) form


@pytest.fixture(scope="module")
def scg_single(data):
    X, Y = data
    p = init_network(jax.random.PRNGKey(0), (5, 6, 1))
    return p, train(p, X, Y[:, :1], method="scg", max_iters=N_ITERS)


@pytest.mark.slow
def test_result_record(data, scg_single):
    X, Y = data
    p, r = scg_single
    assert isinstance(r, TrainResult)
    assert r.method == "scg" and r.batch is None and r.config == T.ScgConfig()
    assert int(r.status) == Status.MAX_STEPS and int(r.iterations) == N_ITERS
    assert r.history.shape == (N_ITERS + 1,) and np.all(np.isfinite(r.history))
    # the history holds Eq. 15 of the initial and the returned params
    assert_is_eq15(r.history[0], p, X, Y[:, :1])
    assert r.history[-1] == float(r.cost)
    assert_is_eq15(float(r.cost), r.params, X, Y[:, :1])
    assert r.params[0].dtype == jnp.float64
    assert int(r.n_fun) >= N_ITERS + 1 and int(r.n_grad) > int(r.n_fun)
    assert r.compile_seconds >= 0 and r.run_seconds > 0
    assert r.wall_seconds >= r.compile_seconds + r.run_seconds
    assert r.snapshots is None and r.snapshot_iters is None
    assert bool(r.ok) and "iteration limit" in r.message


@pytest.mark.slow
def test_scg_beats_gradient_descent(data, scg_single):
    """Table 1: after the same number of iterations SCG is far below gradient descent."""
    X, Y = data
    p, scg = scg_single
    for options in (dict(learning_rate=0.5), dict(learning_rate=0.5, momentum=0.9)):
        gd = train(p, X, Y[:, :1], method="gd", max_iters=N_ITERS, **options)
        assert int(gd.status) == Status.MAX_STEPS
        assert_is_eq15(float(gd.cost), gd.params, X, Y[:, :1])
        assert float(scg.cost) < float(gd.cost)


# Members of a vmapped batch and single runs differ only by the rounding of batched matrix
# products (a few eps); SCG's step 2 divides gradient differences by sigma_k, so the iterates
# differ by ~eps/sigma = 2e-12 after one step. Training is chaotic: the difference grows, to
# ~1e-8 after 40 iterations on these problems, hence the comparisons after a short run of
# SHORT iterations, where it stays below 1e-10.
BATCH_RTOL = 1e-9


def assert_tree_close(a, b, rtol=BATCH_RTOL):
    for x, y in zip(jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b)):
        x, y = np.asarray(x), np.asarray(y)
        np.testing.assert_allclose(x, y, rtol=0, atol=rtol * np.abs(y).max())


@pytest.fixture(scope="module")
def seed_runs(data):
    X, Y = data
    stack = init_stack(jax.random.split(jax.random.PRNGKey(7), 4), (5, 6, 1))
    singles = [
        train(jax.tree_util.tree_map(lambda w: w[i], stack), X, Y[:, :1], max_iters=SHORT)
        for i in range(4)
    ]
    return stack, singles


@pytest.mark.slow
def test_vmapped_seeds_equal_python_loop(data, seed_runs):
    X, Y = data
    stack, singles = seed_runs
    batched = train(stack, X, Y[:, :1], batch="seeds", max_iters=SHORT)
    assert batched.status.shape == (4,) and batched.history.shape == (4, SHORT + 1)
    for i, s in enumerate(singles):
        assert int(batched.status[i]) == int(s.status)
        assert int(batched.iterations[i]) == int(s.iterations)
        assert_tree_close(jax.tree_util.tree_map(lambda w: w[i], batched.params), s.params)
        np.testing.assert_allclose(batched.history[i], s.history, rtol=BATCH_RTOL)
        assert int(batched.n_fun[i]) == int(s.n_fun)


@pytest.mark.slow
def test_nan_member_does_not_sink_the_batch(data, seed_runs):
    X, Y = data
    stack, singles = seed_runs
    bad = tuple(w.at[2].set(jnp.where(jnp.arange(w.shape[-1]) == 0, jnp.nan, w[2])) for w in stack)
    res = train(bad, X, Y[:, :1], batch="seeds", max_iters=SHORT)
    assert int(res.status[2]) == Status.NONFINITE and int(res.iterations[2]) == 0
    assert "1 x NONFINITE" in res.message and "3 x MAX_STEPS" in res.message
    assert list(res.ok) == [True, True, False, True]
    for i in (0, 1, 3):
        assert int(res.status[i]) == Status.MAX_STEPS
        assert_tree_close(jax.tree_util.tree_map(lambda w: w[i], res.params), singles[i].params)


@pytest.fixture(scope="module")
def output_runs(data):
    X, Y = data
    stack = init_stack(jax.random.split(jax.random.PRNGKey(11), 3), (5, 4, 1))
    singles = [
        train(jax.tree_util.tree_map(lambda w: w[k], stack), X, Y[:, k], max_iters=SHORT)
        for k in range(3)
    ]
    return stack, singles


@pytest.mark.slow
def test_outputs_batch_equals_each_output_alone(data, output_runs):
    X, Y = data
    stack, singles = output_runs
    res = train(stack, X, Y, batch="outputs", max_iters=SHORT)
    assert res.status.shape == (3,)
    for k, s in enumerate(singles):
        assert int(res.status[k]) == int(s.status)
        assert_tree_close(jax.tree_util.tree_map(lambda w: w[k], res.params), s.params)
        np.testing.assert_allclose(res.history[k], s.history, rtol=BATCH_RTOL)
        # member k fits column k: its cost is Eq. 15 on Y[:, k]
        member = [np.asarray(w[k]) for w in res.params]
        assert_is_eq15(res.cost[k], member, X, Y[:, k : k + 1])


@pytest.mark.slow
def test_seeds_outputs_batch(data, output_runs):
    X, Y = data
    stack, singles = output_runs
    # seed 0 = the output stack above, seed 1 = a second draw
    other = init_stack(jax.random.split(jax.random.PRNGKey(12), 3), (5, 4, 1))
    both = tuple(jnp.stack([a, b]) for a, b in zip(stack, other))
    res = train(both, X, Y, batch="seeds_outputs", max_iters=SHORT)
    assert res.status.shape == (2, 3) and res.history.shape == (2, 3, SHORT + 1)
    for k in range(3):
        assert_tree_close(jax.tree_util.tree_map(lambda w: w[0, k], res.params), singles[k].params)
        single = train(jax.tree_util.tree_map(lambda w: w[k], other), X, Y[:, k], max_iters=SHORT)
        assert_tree_close(jax.tree_util.tree_map(lambda w: w[1, k], res.params), single.params)


@pytest.mark.slow
def test_chunked_run_equals_one_chunk(data, scg_single):
    X, Y = data
    p, one = scg_single  # default chunk >= 50 > N_ITERS: one chunk
    chunked = train(p, X, Y[:, :1], max_iters=N_ITERS, chunk=7)
    np.testing.assert_array_equal(chunked.history, one.history)
    for a, b in zip(chunked.params, one.params):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    assert int(chunked.status) == int(one.status)
    assert chunked.compile_seconds == 0.0  # same problem: the executables are reused


@pytest.mark.slow
def test_interrupt_between_chunks_keeps_last_chunk(data):
    X, Y = data
    p = init_network(jax.random.PRNGKey(0), (5, 6, 1))
    full = train(p, X, Y[:, :1], max_iters=N_ITERS, chunk=10, keep_every=10)
    calls = []

    def callback(info):
        calls.append(info)
        if info.iteration == 20:
            raise KeyboardInterrupt

    res = train(p, X, Y[:, :1], max_iters=N_ITERS, chunk=10, keep_every=10, callback=callback)
    assert [c.iteration for c in calls] == [10, 20]
    assert int(res.status) == Status.INTERRUPTED and int(res.iterations) == 20
    assert "interrupted" in res.message
    # the state after the second chunk: the uninterrupted run's iterate 20
    for a, b in zip(res.params, full.snapshots):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b[2]))
    np.testing.assert_array_equal(res.history[:21], full.history[:21])
    assert np.all(np.isnan(res.history[21:]))
    assert_is_eq15(float(res.cost), res.params, X, Y[:, :1])


@pytest.mark.slow
def test_snapshots_follow_history(data):
    X, Y = data
    p = init_network(jax.random.PRNGKey(0), (5, 6, 1))
    res = train(p, X, Y[:, :1], max_iters=N_ITERS, chunk=10, keep_every=10)
    np.testing.assert_array_equal(res.snapshot_iters, [0, 10, 20, 30, 40])
    assert res.snapshots[0].shape == (5,) + p[0].shape
    for a, b in zip(p, res.snapshots):
        np.testing.assert_array_equal(np.asarray(b[0]), np.asarray(a))
    for a, b in zip(res.params, res.snapshots):
        np.testing.assert_array_equal(np.asarray(b[-1]), np.asarray(a))
    for j, it in enumerate(res.snapshot_iters):
        snap = [np.asarray(s[j]) for s in res.snapshots]
        assert_is_eq15(res.history[it], snap, X, Y[:, :1])


@pytest.mark.slow
def test_progress_bar(data, scg_single, capsys):
    X, Y = data
    p, ref = scg_single
    res = train(p, X, Y[:, :1], max_iters=N_ITERS, chunk=10, progress=True)
    np.testing.assert_array_equal(res.history, ref.history)
    err = capsys.readouterr().err
    assert "train scg" in err and f"{N_ITERS}/{N_ITERS}" in err


@pytest.mark.slow
def test_float32_warns_for_scg_only(data):
    X, Y = data
    p = init_network(jax.random.PRNGKey(0), (5, 6, 1), dtype=jnp.float32)
    with pytest.warns(UserWarning, match="float32"):
        res = train(p, X.astype(np.float32), Y[:, :1].astype(np.float32), max_iters=10)
    assert res.params[0].dtype == jnp.float32 and res.history.dtype == np.float32
    assert np.all(np.isfinite(res.history))
    # float32 cost agrees with the float64 Eq. 15 of the same float32 weights to float32 rounding:
    # network_cost_bound with float32's u and ulp, plus the float64 reference's own (tiny) bound
    w64 = [np.asarray(w, np.float64) for w in res.params]
    X32, Y32 = X.astype(np.float32), Y[:, :1].astype(np.float32)
    ref = numpy_cost(w64, X32, Y32)
    bound = network_cost_bound(w64, X32, Y32, dtype=np.float32) + network_cost_bound(w64, X32, Y32)
    assert abs(float(res.cost) - ref) <= bound
    # float64 inputs cast by dtype= (the same executable: the problem signature is the same)
    with pytest.warns(UserWarning, match="float32"):
        again = train(p, X, Y[:, :1], max_iters=10, dtype="float32")
    assert again.compile_seconds == 0.0
    np.testing.assert_array_equal(again.history, res.history)


def test_zero_gradient_start_converges_at_zero(data):
    X, _ = data
    p = tuple(jnp.zeros_like(w) for w in init_network(jax.random.PRNGKey(0), (5, 6, 1)))
    res = train(p, X, np.zeros((200, 1)), max_iters=N_ITERS)
    assert int(res.status) == Status.CONVERGED and int(res.iterations) == 0
    assert float(res.cost) == 0.0 and all(np.all(np.isfinite(np.asarray(w))) for w in res.params)
    assert "converged" in res.message


@pytest.mark.slow
def test_nonfinite_params_and_divergent_gd(data):
    X, Y = data
    p = init_network(jax.random.PRNGKey(0), (5, 6, 1))
    nan_p = (p[0].at[0, 0].set(jnp.inf),) + p[1:]
    res = train(nan_p, X, Y[:, :1], max_iters=N_ITERS)
    assert int(res.status) == Status.NONFINITE and not bool(res.ok)
    gd = train(p, X, Y[:, :1], method="gd", max_iters=N_ITERS, learning_rate=50.0)
    assert int(gd.status) in (Status.DIVERGED, Status.NONFINITE)
    assert all(np.all(np.isfinite(np.asarray(w))) for w in gd.params)
    k = int(gd.iterations)
    assert np.all(np.isfinite(gd.history[: k + 1])) and np.all(np.isnan(gd.history[k + 1 :]))


def test_nan_in_data_is_an_error(data):
    X, Y = data
    p = init_network(jax.random.PRNGKey(0), (5, 6, 1))
    Yb = Y[:, :1].copy()
    Yb[17, 0] = np.nan
    with pytest.raises(AeroderivError, match=r"Yn .*row 17"):
        train(p, X, Yb, max_iters=5)
    Xb = X.copy()
    Xb[3, 2] = np.inf
    with pytest.raises(AeroderivError, match=r"Xn .*row 3, column 2"):
        train(p, Xb, Y[:, :1], max_iters=5)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(method="adam"), "method"),
        (dict(batch="members"), "batch"),
        (dict(max_iters=-1), "max_iters"),
        (dict(chunk=0), "chunk"),
        (dict(keep_every=0), "keep_every"),
        (dict(gain=0.0), "gain"),
        (dict(learning_rate=0.1), "unknown option"),
        (dict(method="gd", sigma=1e-5), "unknown option"),
        (dict(sigma=1e-3), "sigma"),
        (dict(batch="seeds"), "leading axes"),
        (dict(dtype="int32"), "floating"),
    ],
)
def test_bad_arguments(data, kwargs, match):
    X, Y = data
    p = init_network(jax.random.PRNGKey(0), (5, 6, 1))
    with pytest.raises(AeroderivError, match=match):
        train(p, X, Y[:, :1], **{"max_iters": 5, **kwargs})


@pytest.mark.slow
def test_bad_shapes(data):
    X, Y = data
    p = init_network(jax.random.PRNGKey(0), (5, 6, 1))
    with pytest.raises(AeroderivError, match="inputs"):
        train(p, X[:, :4], Y[:, :1], max_iters=5)
    with pytest.raises(AeroderivError, match="outputs"):
        train(p, X, Y, max_iters=5)
    with pytest.raises(AeroderivError, match="samples"):
        train(p, X[:100], Y[:, :1], max_iters=5)
    stack = init_stack(jax.random.split(jax.random.PRNGKey(0), 2), (5, 6, 1))
    with pytest.raises(AeroderivError, match="one network per Yn column"):
        train(stack, X, Y, batch="outputs", max_iters=5)
    with pytest.raises(AeroderivError, match="rows"):
        train((p[0], p[0]), X, Y[:, :1], max_iters=5)


def test_status_messages():
    for s in Status:
        assert status_message(s) and status_message(int(s)) == status_message(s)
    assert status_message(np.array([0, 0, 2])) == "3 networks: 2 x CONVERGED, 1 x NONFINITE"
    assert "unknown" in status_message(99)
