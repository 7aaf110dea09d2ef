"""The output-error engine on problems with a known answer: sensitivities, recovery, divergence."""

import jax.numpy as jnp
import numpy as np
import pytest

from aeroderiv_jax import oem as O
from aeroderiv_jax._colored import colored_middle
from aeroderiv_jax.oem._crb import colored_middle_direct
from aeroderiv_jax.train import Status


def _inputs(rng, n, k, dt):
    """Multistep-like inputs: random levels held 0.5-1 s, plus a little noise."""
    u = np.zeros((n, k))
    i = 0
    while i < n:
        w = int(rng.integers(int(0.5 / dt), int(1.0 / dt)))
        u[i:i + w] = rng.normal(size=k)
        i += w
    return u + 0.01 * rng.normal(size=(n, k))


def _case(name, rng, n=80):
    """(model, data) with synthetic inputs: every model on a short record, no flight data."""
    if name == "lateral":
        m, dt = O.lateral(), 0.04
        u = 0.02 * _inputs(rng, n, 3, dt)
        x0 = np.array([0.01, -0.02])
    elif name == "lateral_pr":
        m, dt = O.lateral_pr(), 0.04
        u = 0.02 * _inputs(rng, n, 3, dt)
        x0 = np.array([0.01, -0.02])
    elif name == "short_period":
        m, dt = O.short_period(), 0.04
        u = 0.02 * _inputs(rng, n, 1, dt)
        x0 = np.array([0.05, 0.0])
    else:
        m, dt = O.hfb320_longitudinal(), 0.1
        u = np.column_stack([-0.01 + 0.02 * _inputs(rng, n, 1, dt)[:, 0],
                             11500.0 + 50 * _inputs(rng, n, 1, dt)[:, 0]])
        x0 = np.asarray(O.HFB320_X0)
    z = np.zeros((n, len(m.outputs)))
    return m, O.oem_data(z, u, dt, x0)


@pytest.mark.parametrize("name", ["lateral", "lateral_pr", "short_period", "hfb320_longitudinal"])
@pytest.mark.slow
def test_sensitivities_equal_central_differences(name):
    """jacfwd through the RK4 recursion equals central differences of the simulation.

    Step h_j = eps^(1/3) max(|theta_j|, 1) (~6e-6 relative): it balances the truncation error
    O(h^2 y''') against rounding O(eps |y| / h), both ~eps^(2/3) ~ 4e-11 relative, far below the
    1e-6 checked. Each column is compared relative to its largest entry (entries cross zero).
    """
    m, d = _case(name, np.random.default_rng(1))
    y, S, names = O.output_sensitivities(m, d)
    assert S.shape == (y.shape[0], y.shape[1], len(names)) and np.all(np.isfinite(S))
    eps = np.finfo(float).eps
    for j, n in enumerate(names):
        h = eps ** (1 / 3) * max(abs(m.start[n]), 1.0)
        plus = O.simulate_outputs(m, d, {n: m.start[n] + h})
        minus = O.simulate_outputs(m, d, {n: m.start[n] - h})
        fd = (plus - minus) / (2 * h)
        scale = np.max(np.abs(S[:, :, j]))
        assert scale > 0, n
        assert np.max(np.abs(fd - S[:, :, j])) <= 1e-6 * scale, n


def _scalar_model():
    return O.OemModel("scalar", states=("x",), inputs=("u",), outputs=("x",),
                      start={"a": -1.0, "b": 1.0},
                      state=lambda x, u, th: jnp.stack([th["a"] * x[0] + th["b"] * u[0]]),
                      output=lambda x, u, th: x)


@pytest.mark.slow
def test_known_truth_recovered_and_bound_matches_scatter():
    """Short period with known theta, two segments, estimated initial states; 24 noise
    realisations: estimates within 4 CRB of the truth, the CRB within 35% of the scatter."""
    truth = dict(O.short_period().start)
    truth.update(Z_alpha=-0.8, Z_q=-0.05, Z_de=-0.12, M_alpha=-3.0, M_q=-1.5, M_de=-3.5,
                 Z_0=0.01, M_0=0.02)
    rng = np.random.default_rng(7)
    m = O.short_period().replace(start=truth, x0="estimate")
    n, dt = 300, 0.04
    us = [0.02 * _inputs(rng, n, 1, dt) for _ in range(2)]
    x0s = [np.array([0.03, 0.0]), np.array([-0.02, 0.01])]
    clean = O.oem_data([np.zeros((n, 2))] * 2, us, dt, x0s)
    ys = O.simulate_outputs(m, clean)
    sigma = np.array([2e-3, 4e-3])
    start = {k: v * 1.2 for k, v in truth.items()}
    est, crb = [], []
    for _ in range(24):
        z = ys + sigma * rng.normal(size=ys.shape)
        d = O.oem_data([z[:n], z[n:]], us, dt, [x + 0.01 for x in x0s])
        r = O.oem(m, d, start=start)
        assert r.status == Status.CONVERGED, r.message
        est.append([r.estimates[k] for k in truth])
        crb.append([r.crb[k] for k in truth])
    est, crb = np.array(est), np.array(crb)
    assert np.all(np.abs(est - np.array(list(truth.values()))) <= 4 * crb)
    ratio = est.std(axis=0, ddof=1) / crb.mean(axis=0)
    assert np.all(np.abs(ratio - 1) < 0.35), ratio
    assert np.allclose(np.diag(r.R), sigma**2, rtol=0.15)
    assert {"x0_alpha_0", "x0_q_1"} <= set(r.names)


@pytest.mark.slow
def test_crb_equals_analytic_value_on_a_scalar_case():
    """x' = a x + b u, y = x, u = 1 from x0 = 0 (no noise in the bound's formula): the bound is
    sqrt([F^-1]) with F = sum_k s_k s_k^T / R and s_k the analytic sensitivities."""
    m = _scalar_model()
    n, dt = 200, 0.05
    u = np.ones((n, 1))
    t = dt * np.arange(n)
    a, b = -1.0, 1.0
    x = (b / -a) * (1 - np.exp(a * t))
    rng = np.random.default_rng(3)
    z = x + 1e-3 * rng.normal(size=n)
    r = O.oem(m, O.oem_data(z[:, None], u, dt, np.zeros(1)), start={"a": -0.9, "b": 1.1})
    assert r.status == Status.CONVERGED
    a, b = r.estimates["a"], r.estimates["b"]
    # x = (b/a)(e^{a t} - 1): dx/db = (e^{a t} - 1)/a, dx/da = -b/a^2 (e^{a t} - 1) + (b/a) t e^{a t}
    e = np.exp(a * t)
    s = np.column_stack([-b / a**2 * (e - 1) + (b / a) * t * e, (e - 1) / a])
    F = s.T @ s / r.R[0, 0]
    # RK4 at dt = 0.05 agrees with the exact solution to ~1e-7 relative
    assert np.allclose([r.crb["a"], r.crb["b"]], np.sqrt(np.diag(np.linalg.inv(F))), rtol=1e-4)


@pytest.mark.slow
def test_divergent_start_returns_diverged_with_finite_estimates():
    m = O.short_period()
    rng = np.random.default_rng(0)
    n = 400
    d = O.oem_data(0.01 * rng.normal(size=(n, 2)), 0.02 * _inputs(rng, n, 1, 0.04), 0.04,
                   np.array([0.05, 0.0]))
    r = O.oem(m, d, start={"M_alpha": 2000.0})  # e^(45 t): overflows within 16 s
    assert r.status == Status.DIVERGED and r.iterations == 0
    assert all(np.isfinite(v) for v in r.estimates.values())
    assert r.estimates["M_alpha"] == 2000.0 and r.message


@pytest.mark.slow
def test_colored_double_sum_fft_equals_direct():
    rng = np.random.default_rng(0)
    v = rng.normal(size=(41, 3))
    v[1:] += 0.8 * v[:-1]
    S = rng.normal(size=(41, 3, 4))
    A = rng.normal(size=(3, 3))
    Rinv = A @ A.T + np.eye(3)
    direct = colored_middle_direct(v, S, Rinv)
    assert np.allclose(colored_middle(v, S, Rinv), direct, rtol=1e-10,
                       atol=1e-10 * abs(direct).max())
