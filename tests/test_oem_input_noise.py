"""Output-error bounds with noisy inputs (oem(..., input_noise=...), oem/_input_noise.py).

Checked against (1) the same covariance written out in NumPy with J = dy/du by central
differences of the simulation, and (2) a Monte Carlo of the short-period model whose elevator is
measured with noise: the scatter of the estimates over the draws is what the bound says (and
not what the white-residual Cramer-Rao bound says).
"""

import numpy as np
import pytest

from aeroderiv_jax import AeroderivError
from aeroderiv_jax import oem as O

TRUTH = dict(Z_0=0.0, Z_alpha=-0.8, Z_q=-0.05, Z_de=-0.12, M_0=0.0, M_alpha=-4.0, M_q=-1.4,
             M_de=-5.0)
DT = 0.05


def _elevator(n: int) -> np.ndarray:
    t = np.arange(n) * DT
    de = np.zeros(n)
    for t0, a in ((1.0, 0.03), (2.0, -0.03), (4.0, 0.02), (4.5, -0.02), (7.0, -0.025), (8.5, 0.025)):
        de[t >= t0] += a
    return de + 0.005 * np.sin(1.3 * t)


def _model():
    return O.short_period().replace(start=TRUTH)


def _clean(n: int):
    de = _elevator(n)[:, None]
    m = _model()
    y = O.simulate_outputs(m, O.oem_data(np.zeros((n, 2)), de, DT, np.zeros(2)))
    return de, y


def test_bounds_equal_the_covariance_written_out_with_differenced_input_sensitivities():
    n = 60
    de, y = _clean(n)
    rng = np.random.default_rng(0)
    z = y + rng.normal(size=y.shape) * [2e-4, 5e-4]
    data = O.oem_data(z, de + rng.normal(size=de.shape) * 1e-3, DT, z[0])
    sigma = 7e-4
    r = O.oem(_model(), data, input_noise={"de": sigma})
    assert r.input_noise == {"de": sigma}
    est = {k: r.estimates[k] for k in _model().start}
    y0, S, names = O.output_sensitivities(_model(), data, est)
    assert names == r.names
    Rinv = np.linalg.inv(r.R)
    F = np.einsum("kip,ij,kjq->pq", S, Rinv, S)
    # J[k, i, m] = d y_k,i / d de_m, by central differences of the simulation
    h = 1e-6
    J = np.zeros((n, 2, n))
    for m in range(n):
        up, dn = data.u[0].copy(), data.u[0].copy()
        up[m, 0] += h
        dn[m, 0] -= h
        J[:, :, m] = (O.simulate_outputs(_model(), data._replace(u=(up,)), est)
                      - O.simulate_outputs(_model(), data._replace(u=(dn,)), est)) / (2 * h)
    W = np.einsum("kip,ij,kjm->pm", S, Rinv, J)
    Fi = np.linalg.inv(F)
    cov = Fi + Fi @ (sigma**2 * W @ W.T) @ Fi
    want = np.sqrt(np.diag(cov))
    got = np.array([r.crb_input_noise[k] for k in names])
    np.testing.assert_allclose(got, want, rtol=1e-6)
    white = np.array([r.crb[k] for k in names])
    assert np.all(got > white)  # the inputs' noise only adds


@pytest.mark.slow
def test_scatter_over_draws_is_what_the_input_noise_bound_says():
    """300 draws, output noise and a noisy elevator: scatter / bound within 0.85-1.15 for every
    derivative with the input-noise bound (the sample std of 300 draws has a relative standard
    error of 4%: the band is 3.5 of them), while the white bound is exceeded by 1.5x or more for
    the pitching-moment derivatives, which the elevator noise drives (M_de = -5)."""
    n, draws, sig_de = 400, 300, 2e-3
    de, y = _clean(n)
    rng = np.random.default_rng(1)
    est, crb, crb_in = [], [], []
    for _ in range(draws):
        z = y + rng.normal(size=y.shape) * [1e-3, 2e-3]
        data = O.oem_data(z, de + rng.normal(size=de.shape) * sig_de, DT, z[0])
        r = O.oem(_model(), data, input_noise={"de": sig_de})
        assert r.status.name == "CONVERGED"
        keys = [k for k in r.names if k not in ("Z_0", "M_0")]
        est.append([r.estimates[k] for k in keys])
        crb.append([r.crb[k] for k in keys])
        crb_in.append([r.crb_input_noise[k] for k in keys])
    sd = np.std(est, axis=0, ddof=1)
    ratio_in = sd / np.mean(crb_in, axis=0)
    ratio_white = sd / np.mean(crb, axis=0)
    assert np.all((ratio_in > 0.85) & (ratio_in < 1.15)), dict(zip(keys, ratio_in.round(3)))
    driven = [keys.index(k) for k in ("M_alpha", "M_q", "M_de")]
    assert np.all(ratio_white[driven] > 1.5), dict(zip(keys, ratio_white.round(3)))


def test_input_noise_errors_name_the_channel():
    de, y = _clean(20)
    data = O.oem_data(y, de, DT, y[0])
    with pytest.raises(AeroderivError, match="input_noise names 'da'.*short_period"):
        O.oem(_model(), data, input_noise={"da": 1e-3})
    for bad in (-1.0, float("nan"), "1e-3", True):
        with pytest.raises(AeroderivError, match=r"input_noise\['de'\] must be a finite number"):
            O.oem(_model(), data, input_noise={"de": bad})
    with pytest.raises(AeroderivError, match="input_noise must be a mapping"):
        O.oem(_model(), data, input_noise=[1e-3])
    r = O.oem(_model(), data)
    assert r.crb_input_noise is None and r.input_noise is None


def test_estimated_input_noise_is_the_known_level():
    """input_noise="estimate": each input's white-noise level from its own samples, within 5% of
    the std the noise was drawn with (a smooth elevator plus steps; 2 segments of 1500 samples),
    and 0 for the noise-free step input; oem(..., "estimate") uses exactly those levels."""
    n = 1500
    de = _elevator(n)[:, None]
    rng = np.random.default_rng(4)
    us = [de + rng.normal(size=de.shape) * 1e-3, de + rng.normal(size=de.shape) * 1e-3]
    m = _model()
    y = O.simulate_outputs(m, O.oem_data([np.zeros((n, 2))] * 2, us, DT, [np.zeros(2)] * 2))
    z = y + rng.normal(size=y.shape) * [1e-3, 2e-3]
    data = O.oem_data(np.split(z, 2), us, DT, [np.zeros(2)] * 2)
    est = O.estimate_input_noise(m, data)
    assert set(est) == {"de"} and abs(est["de"] / 1e-3 - 1) < 0.05, est
    # noise-free: the smooth part's own curvature reads as 1% of that level (0.005 sin(1.3 t):
    # second differences of 2.1e-5 at most), steps alone read 0
    clean = O.oem_data(np.split(y, 2), [de, de], DT, [np.zeros(2)] * 2)
    assert O.estimate_input_noise(m, clean)["de"] < 0.01e-3
    steps = de - 0.005 * np.sin(1.3 * np.arange(n) * DT)[:, None]
    assert O.estimate_input_noise(m, clean._replace(u=(steps, steps)))["de"] < 1e-12
    r = O.oem(m, data, input_noise="estimate", max_iter=2)
    assert r.input_noise == est and r.crb_input_noise is not None
    with pytest.raises(AeroderivError, match="input_noise must be a mapping"):
        O.oem(m, data, input_noise="guess")
