"""Higher-order exploration: second and third derivative maps against finite differences, jet
against the contracted tensors, the rank-one warning (and the rank one itself) for the paper's
architecture, term bookkeeping and envelopes against NumPy on injected derivatives, surfaces
against the PDM at the grid points, and a trained network that finds known second-order terms."""

import io
import json
import math
import warnings

import jax
import numpy as np
import pytest

from aeroderiv_jax import AeroderivError
from aeroderiv_jax.explore import (
    RankOneHessianWarning,
    bottleneck_width,
    derivative_envelope,
    derivative_maps,
    derivative_surface,
    fig_envelope,
    fig_surface,
    fig_terms,
    hessian_maps,
    monomial_collinearity,
    taylor_along,
    term_consistency,
    term_index,
    term_key,
    terms_table,
    third_maps,
    with_seed_axis,
)
from aeroderiv_jax.nn import Model, fit_scaling, init_network, predict
from aeroderiv_jax.study import StudyConfig, seed_keys, study

INPUTS = ("beta", "rstar", "dr")
OUTPUTS = ("CY", "Cn")


def _model(sizes=(3, 6, 5, 2), seeds=2, layout="joint", key=0):
    """A random multi-seed model with physical scalings (weights large enough to curve)."""
    rng = np.random.default_rng(key)
    X = np.column_stack([rng.uniform(-0.1, 0.1, 50), rng.uniform(-0.01, 0.01, 50), rng.uniform(-0.05, 0.05, 50)])
    Y = rng.uniform(-0.05, 0.05, (50, 2))
    keys = jax.random.split(jax.random.PRNGKey(key), seeds)
    if layout == "joint":
        params = jax.vmap(lambda k: init_network(k, sizes, scale=1.5))(keys)
    else:
        params = jax.vmap(lambda k: jax.vmap(lambda kk: init_network(kk, sizes, scale=1.5))(
            jax.random.split(k, 2)))(keys)
    m = Model(tuple(params), fit_scaling(X, INPUTS), fit_scaling(Y, OUTPUTS), INPUTS, OUTPUTS, 1.0, layout)
    return m, X


def _f(m, s):
    one = m.replace(params=tuple(w[s] for w in m.params))
    return lambda x: np.asarray(predict(one, x))


@pytest.mark.slow
def test_hessian_and_third_maps_against_finite_differences():
    m, X = _model()
    X = X[:4]
    H = hessian_maps(m, X)
    T = third_maps(m, X)
    assert H.shape == (2, 4, 2, 3, 3) and T.shape == (2, 4, 2, 3, 3, 3)
    np.testing.assert_allclose(H, np.swapaxes(H, -1, -2), rtol=0, atol=1e-12 * np.abs(H).max())
    h = 1e-3 * (X.max(0) - X.min(0))  # central differences: error O(h^2), rounding O(eps/h^2)
    for s in range(2):
        f = _f(m, s)
        for k in range(4):
            for a in range(3):
                for b in range(3):
                    ea, eb = np.eye(3)[a] * h[a], np.eye(3)[b] * h[b]
                    x = X[k]
                    fd = (f(x + ea + eb) - f(x + ea - eb) - f(x - ea + eb) + f(x - ea - eb)) / (4 * h[a] * h[b])
                    np.testing.assert_allclose(H[s, k, :, a, b], fd, rtol=1e-4, atol=1e-6 * np.abs(H[s]).max())
    # third derivatives: central difference of the (checked) Hessian along each input
    for c in range(3):
        e = np.eye(3)[c] * h[c]
        fd = (hessian_maps(m, X + e) - hessian_maps(m, X - e)) / (2 * h[c])
        np.testing.assert_allclose(T[..., c], fd, rtol=1e-4, atol=1e-6 * np.abs(T).max())


@pytest.mark.slow
def test_taylor_along_equals_the_contracted_derivative_tensors():
    m, X = _model(layout="per_output", sizes=(3, 5, 4, 1))
    v = np.array([0.02, -0.003, 0.01])
    J = taylor_along(m, X[:6], v, order=3)
    assert J.shape == (2, 6, 3, 2)
    D1, D2, D3 = (derivative_maps(m, X[:6], k) for k in (1, 2, 3))
    np.testing.assert_allclose(J[:, :, 0], np.einsum("skji,i->skj", D1, v), rtol=1e-11, atol=1e-15)
    np.testing.assert_allclose(J[:, :, 1], np.einsum("skjab,a,b->skj", D2, v, v), rtol=1e-10, atol=1e-15)
    np.testing.assert_allclose(J[:, :, 2], np.einsum("skjabc,a,b,c->skj", D3, v, v, v), rtol=1e-10, atol=1e-15)


@pytest.mark.slow
def test_paper_architecture_warns_and_is_rank_one():
    m, X = _model(sizes=(3, 1, 13, 1), layout="per_output")
    assert bottleneck_width(m) == 1
    with pytest.warns(RankOneHessianWarning, match="rank one"):
        H = hessian_maps(m, X)
    s = np.linalg.svd(H, compute_uv=False)  # (seeds, samples, outputs, 3)
    assert (s[..., 1] <= 1e-12 * s[..., 0]).all()  # what the warning says: g''(a) u u^T
    with pytest.warns(RankOneHessianWarning):
        term_consistency(m, X)
    general, _ = _model()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        H2 = hessian_maps(general, X)  # no warning for a general network
        derivative_maps(m, X, 1)  # nor for first derivatives
    s2 = np.linalg.svd(H2, compute_uv=False)
    assert (s2[..., 1] > 1e-6 * s2[..., 0]).any()


@pytest.mark.slow
def test_term_bookkeeping_against_numpy_on_injected_derivatives():
    m, X = _model()
    assert term_key("Cn", ("beta", "dr")) == "Cn_beta_dr" and term_key("Cl", ("pstar", "pstar")) == "Cl_p_p"
    terms = term_index(INPUTS, OUTPUTS, 2)
    assert len(terms) == 2 * math.comb(3 + 1, 2)
    assert [t[0] for t in terms[:3]] == ["CY_beta_beta", "CY_beta_r", "CY_beta_dr"]
    assert len(term_index(INPUTS, OUTPUTS, 3)) == 2 * math.comb(3 + 2, 3)
    rng = np.random.default_rng(5)
    S, N = 5, X.shape[0]
    D = rng.normal(size=(S, N, 2, 3, 3))
    D = D + np.swapaxes(D, -1, -2)
    Y = rng.normal(size=(N, 2))
    ts = term_consistency(m, X, Y, derivs=D, max_rstd_pct=300.0)
    Xc = X - X.mean(0)
    for t, (key, j, (a, b)) in enumerate(terms):
        vals = D[:, :, j, a, b].mean(axis=1)
        np.testing.assert_allclose(ts.seed_values[:, t], vals, rtol=1e-13)
        assert ts.mean[t] == pytest.approx(vals.mean(), rel=1e-12)
        assert ts.spread[t] == pytest.approx(vals.std(), rel=1e-12)
        assert ts.rstd_pct[t] == pytest.approx(100 * vals.std() / abs(vals.mean()), rel=1e-12)
        mult = 2.0 if a == b else 1.0  # the Taylor term of d2C/dxa dxb: H/2 xa^2 or H xa xb
        want = 100 * abs(vals.mean()) / mult * np.std(Xc[:, a] * Xc[:, b]) / np.std(Y[:, j])
        assert ts.contribution_pct[t] == pytest.approx(want, rel=1e-12)
        assert ts.consistent[t] == (ts.rstd_pct[t] <= 300.0)
    rows = terms_table(ts)
    assert [r["key"] for r in rows] == [ts.keys[i] for i in np.argsort(-ts.contribution_pct, kind="stable")]
    json.dumps(rows)


def test_monomial_collinearity():
    rng = np.random.default_rng(4)
    n = 400
    u0, u1 = rng.uniform(-1, 1, n), rng.uniform(-1, 1, n)
    # a channel that is the product of two others: x0 x1 is a first-order monomial in disguise
    r2 = monomial_collinearity(np.column_stack([u0, u1, 3.0 * u0 * u1 - 1.0]), [(0, 1), (0, 0)])
    assert r2[0] == pytest.approx(1.0, abs=1e-10)
    # independent channels: no monomial is explained by lower orders beyond chance (~k/n)
    Xi = rng.uniform(-1, 1, (n, 3))
    r2i = monomial_collinearity(Xi, [(0, 1), (0, 2), (1, 1), (0, 1, 2)])
    assert (r2i < 0.1).all()
    # the definition, transcribed: standardise, regress on every lower-order monomial
    X = np.column_stack([u0, 0.7 * u0 + 0.3 * u1, rng.uniform(-1, 1, n)])
    Z = (X - X.mean(0)) / X.std(0)
    for idx in [(0, 1), (0, 1, 2)]:
        m = np.prod(Z[:, list(idx)], axis=1)
        cols = [np.ones(n)] + [Z[:, i] for i in range(3)]
        if len(idx) == 3:
            cols += [Z[:, a] * Z[:, b] for a in range(3) for b in range(a, 3)]
        L = np.stack(cols, 1)
        res = m - L @ np.linalg.lstsq(L, m, rcond=None)[0]
        assert monomial_collinearity(X, [idx])[0] == pytest.approx(1 - res.var() / m.var(), rel=1e-10)


@pytest.mark.slow
def test_derivative_envelope_against_numpy():
    m, X = _model()
    rng = np.random.default_rng(2)
    by = rng.uniform(0.0, 0.1, X.shape[0])  # e.g. alpha
    D = 0.1 * rng.normal(size=(3, X.shape[0], 2, 3)) + 5.0 * by[None, :, None, None]
    env = derivative_envelope(m, X, by, bins=4, name="alpha", derivs=D, percentiles=(10, 90))
    assert env.counts.sum() == X.shape[0] and env.edges[0] == by.min() and env.edges[-1] == by.max()
    np.testing.assert_allclose(env.edges, np.quantile(by, [0, 0.25, 0.5, 0.75, 1.0]))
    for b in range(4):
        lo, hi = env.edges[b], env.edges[b + 1]
        sel = (by >= lo) & ((by < hi) if b < 3 else (by <= hi))
        assert env.counts[b] == sel.sum()
        per_seed = D[:, sel].mean(axis=1)
        np.testing.assert_allclose(env.mean[b], per_seed.mean(axis=0), rtol=1e-12)
        np.testing.assert_allclose(env.spread[b], per_seed.std(axis=0), rtol=1e-12)
        np.testing.assert_allclose(env.bands[:, b], np.percentile(per_seed, (10, 90), axis=0), rtol=1e-12)
        assert env.centres[b] == pytest.approx(np.median(by[sel]))
    # the planted trend shows: every derivative grows with alpha across the bins
    assert (np.diff(env.mean, axis=0) > 0).all()


@pytest.mark.slow
def test_derivative_surface_against_finite_differences():
    m, X = _model()
    surf = derivative_surface(m, X, ("beta", "dr"), "Cn", ("dr",), n=5)
    assert surf.values.shape == (2, 5, 5) and surf.label == "dCn/ddr"
    ref = np.median(X, axis=0)
    np.testing.assert_allclose(surf.reference, ref)
    f = _f(m, 1)
    h = 1e-6 * np.ptp(X[:, 2])
    for ib in (0, 3):
        for ia in (1, 4):
            x = ref.copy()
            x[0], x[2] = surf.a[ia], surf.b[ib]
            fd = (f(x + [0, 0, h]) - f(x - [0, 0, h]))[1] / (2 * h)
            assert surf.values[1, ib, ia] == pytest.approx(fd, rel=1e-6)
    np.testing.assert_allclose(surf.mean, surf.values.mean(axis=0))
    s2 = derivative_surface(m, X, ("beta", "dr"), "Cn", ("beta", "dr"), n=4)
    H = hessian_maps(m, np.array([[s2.a[2], ref[1], s2.b[1]]]))
    assert s2.label == "d2Cn/dbeta ddr" and s2.values[0, 1, 2] == pytest.approx(H[0, 0, 1, 0, 2], rel=1e-12)
    with pytest.raises(AeroderivError, match="not a channel"):
        derivative_surface(m, X, ("beta", "alpha"), "Cn", ("dr",))
    with pytest.raises(AeroderivError, match="two different"):
        derivative_surface(m, X, ("beta", "beta"), "Cn", ("dr",))


def test_bad_input():
    m, X = _model()
    with pytest.raises(AeroderivError, match="order"):
        term_consistency(m, X, order=4)
    with pytest.raises(AeroderivError, match="no seed"):
        hessian_maps(m, X, ok=[False, False])
    with pytest.raises(AeroderivError, match="bins"):
        derivative_envelope(m, X, X[:, 0], bins=0)
    with pytest.raises(AeroderivError, match="direction"):
        taylor_along(m, X, [1.0, 0.0])
    one = m.replace(params=tuple(w[0] for w in m.params))
    assert np.shape(with_seed_axis(one).params[0])[0] == 1


@pytest.fixture(scope="module")
def trained():
    """Known second-order terms: C = 0.5 beta - 0.3 da + b beta dr + c beta^2, b = 0.8, c = -0.6."""
    rng = np.random.default_rng(0)
    X = rng.uniform(-1, 1, (300, 3))
    Y = (0.5 * X[:, 0] - 0.3 * X[:, 2] + 0.8 * X[:, 0] * X[:, 1] - 0.6 * X[:, 0] ** 2)[:, None]
    Y = Y + 1e-4 * rng.standard_normal(Y.shape)
    cfg = StudyConfig(inputs=("beta", "dr", "da"), outputs=("Cn",), arch="joint:8", iterations=400)
    return study(seed_keys(0, 4), (X, Y), cfg), X, Y


@pytest.mark.slow
def test_exploration_finds_the_known_terms(trained):
    """A trained general network: the two planted terms come out on top, consistent across seeds,
    and the others are small and inconsistent. Their values approach the truth as the fit
    converges (sample-averaged d2C/dbeta ddr is 9 % low after 300 SCG iterations, 3 % after
    800 on this problem); after 400, within 10 %."""
    res, X, Y = trained
    assert res.ok.all()
    ts = term_consistency(res.model, X, Y, ok=res.ok)
    rows = terms_table(ts)
    assert [r["key"] for r in rows[:2]] == ["Cn_beta_dr", "Cn_beta_beta"]
    assert rows[0]["consistent"] and rows[1]["consistent"]
    assert rows[0]["mean"] == pytest.approx(0.8, rel=0.10)
    assert rows[1]["mean"] == pytest.approx(2 * -0.6, rel=0.10)
    assert all(r["contribution_pct"] < 0.05 * rows[1]["contribution_pct"] for r in rows[2:])
    # the surface of d2Cn/dbeta ddr over (beta, dr) is flat at the planted value where data are
    surf = derivative_surface(res.model, X, ("beta", "dr"), "Cn", ("beta", "dr"), n=7,
                              ranges=((-0.5, 0.5), (-0.5, 0.5)))
    assert np.abs(surf.mean - 0.8).max() < 0.2 * 0.8
    # first-order derivative over the envelope: dCn/dbeta = 0.5 + 0.8 dr - 1.2 beta follows beta
    env = derivative_envelope(res.model, X, X[:, 0], bins=5, name="beta")
    slope = np.polyfit(env.centres, env.mean[:, 0, 0], 1)[0]
    assert slope == pytest.approx(-1.2, rel=0.15)


@pytest.mark.slow
def test_figures(trained):
    res, X, Y = trained
    ts = term_consistency(res.model, X, Y)
    surf = derivative_surface(res.model, X, ("beta", "dr"), "Cn", ("beta",), n=6)
    env = derivative_envelope(res.model, X, X[:, 0], bins=4, name="beta")
    for fig in (fig_terms(ts, truth={"Cn_beta_dr": 0.8}), fig_surface(surf, X),
                fig_envelope(env, [("Cn_beta", 0, 0), ("Cn_dr", 0, 1)])):
        buf = io.BytesIO()
        fig.savefig(buf, format="png")
        assert buf.getvalue()[:4] == b"\x89PNG"
