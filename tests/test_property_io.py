"""Property-based tests (hypothesis) of the CSV reader and the derivative code.

The CSV reader on arbitrary text and on malformed variants of a good file ends either in a
correct FlightData or in an AeroderivError naming the file - never another exception and never a
NaN that travels on. The PDM of a random network on arbitrary finite in-range inputs is finite and
equals the hand-coded chain rule (Eqs. 16-24) and central differences of the network.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from aeroderiv_jax import AeroderivError
from aeroderiv_jax.derivs import chain_rule_jacobian, pdm
from aeroderiv_jax.flight import FlightData, read_csv, write_csv
from aeroderiv_jax.nn import Model, fit_scaling, init_network, predict

SETTINGS = settings(max_examples=60, deadline=None, database=None, derandomize=True,
                    suppress_health_check=[HealthCheck.function_scoped_fixture])

CELLS = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.sampled_from(["", " ", "x", "1e", "--1", "nan", "inf", "0x10", "1,2", '"3"']),
    st.integers(-10, 10).map(str),
)
NAMES = st.sampled_from(["t", "beta", "pstar", "CY", "Cl", "t", "foo", "", "beta"])


def _read(path):
    try:
        fl = read_csv(path)
    except AeroderivError as e:
        assert str(path.name) in str(e)
        assert "\n" not in str(e)
        return None
    assert isinstance(fl, FlightData)
    assert np.isfinite(fl.t).all()
    for v in fl.channels.values():
        assert np.isfinite(v).all()
    return fl


@SETTINGS
@given(st.text(max_size=300))
@pytest.mark.slow
def test_reader_on_arbitrary_text(tmp_path, text):
    p = tmp_path / "arbitrary.csv"
    p.write_text(text)
    _read(p)


@SETTINGS
@given(st.lists(NAMES, min_size=1, max_size=5),
       st.lists(st.lists(CELLS, min_size=0, max_size=6), min_size=0, max_size=6))
def test_reader_on_ragged_and_odd_tables(tmp_path, header, rows):
    p = tmp_path / "table.csv"
    p.write_text(",".join(header) + "\n" + "\n".join(",".join(r) for r in rows) + "\n")
    _read(p)


@SETTINGS
@given(st.integers(3, 30), st.integers(0, 10_000), st.sampled_from(
    ["none", "drop_cell", "nan_cell", "text_cell", "dup_header", "time_back", "header_only"]))
def test_reader_on_damaged_good_files(tmp_path, n, seed, damage):
    rng = np.random.default_rng(seed)
    t = np.arange(n) * 0.04
    fl = FlightData(t, {"beta": rng.normal(0, 0.05, n), "CY": rng.normal(0, 0.01, n)})
    p = tmp_path / "good.csv"
    write_csv(p, fl)
    lines = p.read_text().splitlines()
    k = 1 + int(rng.integers(0, n))
    if damage == "drop_cell":
        lines[k] = lines[k].rsplit(",", 1)[0]
    elif damage == "nan_cell":
        lines[k] = lines[k].rsplit(",", 1)[0] + ",nan"
    elif damage == "text_cell":
        lines[k] = lines[k].rsplit(",", 1)[0] + ",abc"
    elif damage == "dup_header":
        lines[0] = lines[0].replace("CY", "beta")
    elif damage == "time_back" and n > 3:
        cells = lines[k].split(",")
        cells[0] = "-5.0"
        lines[k] = ",".join(cells)
    elif damage == "header_only":
        lines = lines[:1]
    p.write_text("\n".join(lines) + "\n")
    got = _read(p)
    if damage == "none":
        assert got is not None
        np.testing.assert_array_equal(got["beta"], fl["beta"])
        np.testing.assert_array_equal(got.t, t)
    if damage in ("drop_cell", "nan_cell", "text_cell", "dup_header", "header_only"):
        assert got is None


def _model(params, xs, ys, gain):
    n_in, n_out = xs.lo.shape[0], ys.lo.shape[0]
    return Model(params, xs, ys, tuple(f"x{i}" for i in range(n_in)),
                 tuple(f"y{j}" for j in range(n_out)), gain, "joint")


# Model.gain is a static field, so jax.jit(pdm)(m, X) would compile again for every drawn gain;
# these take the gain (and the step) as traced arguments and build the same Model inside (pdm,
# the chain rule and predict have no Python branch on the gain): one compile per architecture.
@jax.jit
def _pdm_and_chain(params, xs, ys, gain, Xq):
    m = _model(params, xs, ys, gain)
    return pdm(m, Xq), chain_rule_jacobian(m, Xq)


@jax.jit
def _central_difference(params, xs, ys, gain, Xq, e, h):
    m = _model(params, xs, ys, gain)
    return jax.vmap(lambda x: (predict(m, x + e) - predict(m, x - e)) / (2 * h))(Xq)


@SETTINGS
@given(st.integers(0, 2**31 - 1), st.sampled_from([(3, 4, 2), (5, 1, 13, 1), (2, 3, 3, 1)]),
       st.floats(0.3, 3.0))
@pytest.mark.slow
def test_pdm_finite_and_equal_to_chain_rule_and_differences(seed, sizes, gain):
    rng = np.random.default_rng(seed)
    n_in, n_out = sizes[0], sizes[-1]
    X = rng.normal(size=(40, n_in)) * rng.uniform(0.01, 100, n_in)
    Y = rng.normal(size=(40, n_out)) * rng.uniform(0.01, 100, n_out)
    params = init_network(jax.random.PRNGKey(seed % 1000), sizes, init="normal", scale=1.0)
    xs, ys = fit_scaling(X), fit_scaling(Y)
    Xq = jnp.asarray(X[:8])
    D, C = _pdm_and_chain(params, xs, ys, gain, Xq)
    D = np.asarray(D)
    assert np.isfinite(D).all()
    C = np.asarray(C)
    scale = np.max(np.abs(D)) + np.finfo(float).tiny
    np.testing.assert_allclose(C, D, rtol=0, atol=1e-12 * scale)
    # central differences of the physical map: truncation O(h^2 f''') plus rounding O(eps f / h)
    span = np.ptp(X, axis=0)
    for i in range(n_in):
        h = 1e-5 * span[i]
        e = jnp.zeros(n_in).at[i].set(h)
        fd = np.asarray(_central_difference(params, xs, ys, gain, Xq, e, h))
        ymag = np.max(np.abs(Y)) + np.ptp(Y)
        tol = 1e-6 * scale + 1e-9 * ymag / h
        assert np.max(np.abs(fd - D[:, :, i])) <= tol
