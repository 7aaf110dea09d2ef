"""The PDM through the stall and on an unstable aircraft (aeroderiv_jax.nonlinear): Kirchhoff's
analytic slope against finite differences, the per-bin table against a NumPy transcription, the
PDM on a Kirchhoff twin of the stall record (known slope), the unstable-aircraft PDM, EEM and
table against the simulation's truth."""

import json

import numpy as np
import pytest

from aeroderiv_jax import AeroderivError
from aeroderiv_jax import nonlinear as NL
from aeroderiv_jax import oem as O

# FVSysID's TC27 estimates on fAttas_qst01 (tests/test_oem_stall.py)
TC27 = {"CD_0": 0.0444644, "e": 0.852055, "CL_0": 0.177237, "CL_alpha": 3.26002, "CL_Ma": 8.68789,
        "Cm_0": 0.0415664, "Cm_alpha": -0.121734, "Cm_q": -5.25557, "Cm_de": -0.286710,
        "a1": 25.8644, "alpha_star": 0.302020, "tau2": 19.7919, "CD_X": 0.104779, "Cm_X": -0.142092}


def _synthetic_stall_data(n=400, seed=0):
    """Inputs spanning attached and separated flow, both strokes (alpha 2-22 deg)."""
    rng = np.random.default_rng(seed)
    alpha = np.radians(rng.uniform(2.0, 22.0, n))
    alphadot = np.radians(rng.uniform(-6.0, 2.0, n))
    q = np.radians(rng.uniform(-8.0, 3.0, n))
    V = rng.uniform(60.0, 100.0, n)
    de = np.radians(rng.uniform(-5.0, 4.0, n))
    mach = V / 330.0
    u = np.column_stack([alpha, alphadot, q, V, de, mach])
    return O.oem_data(np.zeros((n, 3)), u, 0.04, np.zeros(0), [0.04 * np.arange(n)])


@pytest.mark.slow
def test_kirchhoff_slopes_match_central_differences():
    """jax.grad of the model's output in alpha against a central difference of the model's own
    outputs (O.simulate_outputs), step h = 1e-6 rad: truncation O(h^2 f''') plus rounding
    ~ eps |C| / h; the bound is 1e-6 of the largest slope plus that rounding."""
    data = _synthetic_stall_data()
    model = O.stall_kirchhoff()
    K = NL.kirchhoff_slopes(model, TC27, data)
    assert K.shape == (400, 3)
    h = 1e-6
    shift = lambda d: data._replace(u=(data.u[0] + np.array([d, 0, 0, 0, 0, 0]),))  # noqa: E731
    yp = np.asarray(O.simulate_outputs(model, shift(h), TC27)).reshape(400, 3)
    ym = np.asarray(O.simulate_outputs(model, shift(-h), TC27)).reshape(400, 3)
    fd = (yp - ym) / (2 * h)
    rounding = 10 * np.finfo(float).eps * np.max(np.abs(yp)) / h
    for j, c in enumerate(model.outputs):
        assert np.max(np.abs(K[:, j] - fd[:, j])) <= 1e-6 * np.max(np.abs(fd[:, j])) + rounding, c
    # and against the closed form in NumPy: with sqrt(X) = sigmoid(-2 s)^(1/2), s = a1 (alpha_eff
    # - alpha_star), d sqrt(X)/dalpha = -a1 sqrt(X) (1 - X), so
    # dCL/dalpha = CL_alpha + CL_Ma Mach + CL_alpha [((1 + sqrtX)/2)^2 - 1]
    #              - CL_alpha alpha a1 (1 + sqrtX)/2 sqrtX (1 - X)
    alpha, alphadot, _, V, _, mach = data.u[0].T
    th = TC27
    a_eff = alpha - np.where(alphadot < 0, th["tau2"] * 3.159 / V, 0.0) * alphadot
    X = 1.0 / (1.0 + np.exp(2.0 * th["a1"] * (a_eff - th["alpha_star"])))
    r = np.sqrt(X)
    closed = (th["CL_alpha"] + th["CL_Ma"] * mach + th["CL_alpha"] * (((1 + r) / 2) ** 2 - 1)
              - th["CL_alpha"] * alpha * th["a1"] * (1 + r) / 2 * r * (1 - X))
    np.testing.assert_allclose(K[:, 1], closed, rtol=1e-10, atol=1e-12)
    # attached flow (alpha_eff well below alpha_star): CL_alpha + CL_Ma Mach
    att = a_eff < np.radians(8)
    assert att.sum() > 50
    assert np.allclose(K[att, 1], th["CL_alpha"] + th["CL_Ma"] * mach[att], rtol=0.01)


def test_kirchhoff_slopes_refuse_the_lag_model():
    with pytest.raises(AeroderivError, match="static model only"):
        NL.kirchhoff_slopes(O.stall_kirchhoff_lag(), TC27 | {"tau1": 10.0}, _synthetic_stall_data(10))
    with pytest.raises(AeroderivError, match="no value for a1"):
        NL.kirchhoff_slopes(O.stall_kirchhoff(), {k: v for k, v in TC27.items() if k != "a1"},
                            _synthetic_stall_data(10))


def _bins_numpy(alpha_deg, up, P, K, edges, min_samples):
    """A plain transcription of SlopeBins' definition: loops over strokes and bins."""
    rows = {}
    for s, mask in enumerate((up, ~up, np.ones_like(up))):
        for b in range(len(edges) - 1):
            last = b == len(edges) - 2
            idx = [k for k in range(len(alpha_deg)) if mask[k] and edges[b] <= alpha_deg[k]
                   and (alpha_deg[k] < edges[b + 1] or (last and alpha_deg[k] <= edges[b + 1]))]
            if len(idx) < min_samples:
                rows[s, b] = (len(idx), None)
                continue
            per_seed = [sum(P[i][k] for k in idx) / len(idx) for i in range(len(P))]
            m = sum(per_seed) / len(per_seed)
            sd = (sum((x - m) ** 2 for x in per_seed) / (len(per_seed) - 1)) ** 0.5
            kk = sum(K[k] for k in idx) / len(idx)
            rows[s, b] = (len(idx), (kk, m, sd, min(per_seed), max(per_seed), m - kk, (m - kk) / abs(kk)))
    return rows


def test_slope_bins_against_a_numpy_transcription():
    rng = np.random.default_rng(3)
    n, seeds = 300, 4
    alpha = np.radians(rng.uniform(4.3, 15.7, n))
    alpha[:3] = np.radians([5.0, 6.0, 16.0])  # samples on edges (the top one closes the last bin)
    alphadot = rng.normal(size=n)
    pdm = rng.normal(5.0, 1.0, size=(seeds, n, 2))
    ok = np.array([True, True, False, True])
    pdm[2] = np.nan  # a failed seed must not enter the statistics
    kir = rng.normal(4.0, 1.0, size=(n, 2))
    sl = NL.StallSlopes(alpha, alphadot, alphadot >= 0, ("CL", "Cm"), pdm, ok, kir, np.array([4.3, -0.4]))
    b = NL.slope_bins(sl, "Cm", min_samples=7)
    assert np.allclose(b.edges_deg, np.arange(4.0, 17.0))
    ref = _bins_numpy(np.degrees(alpha), alphadot >= 0, pdm[ok][:, :, 1], kir[:, 1], b.edges_deg, 7)
    fields = ("kirchhoff", "pdm", "spread", "lo", "hi", "diff", "rel")
    for (s, k), (count, vals) in ref.items():
        assert b.n[s, k] == count
        if vals is None:
            assert all(np.isnan(getattr(b, f)[s, k]) for f in fields)
        else:
            np.testing.assert_allclose([getattr(b, f)[s, k] for f in fields], vals, rtol=1e-12, atol=1e-14)
    assert b.n[2].sum() == n and np.array_equal(b.n[0] + b.n[1], b.n[2])
    assert b.eem == -0.4 and len(b.rows()) == int(np.sum(b.n >= 7))
    assert "| up | 5-6 |" in b.markdown()
    with pytest.raises(AeroderivError, match="no slope of 'CD'"):
        NL.slope_bins(sl, "CD")


def test_stall_flight_channels_and_twin():
    data = _synthetic_stall_data(50)
    fl = NL.stall_flight(data)
    u = data.u[0]
    assert np.allclose(fl["qstar"], u[:, 2] * 3.159 / (2 * u[:, 3]), rtol=1e-12)
    assert np.array_equal(fl["alphadot"], u[:, 1]) and fl.n_samples == 50
    twin0 = NL.kirchhoff_twin(O.stall_kirchhoff(), TC27, data, noise=0.0)
    y = np.asarray(O.simulate_outputs(O.stall_kirchhoff(), data, TC27)).reshape(50, 3)
    assert np.array_equal(twin0.z[0], y)
    twin = NL.kirchhoff_twin(O.stall_kirchhoff(), TC27, _synthetic_stall_data(4000), noise=[0.01, 0.02, 0.0])
    y4 = np.asarray(O.simulate_outputs(O.stall_kirchhoff(), _synthetic_stall_data(4000), TC27)).reshape(4000, 3)
    sd = (twin.z[0] - y4).std(axis=0)
    assert sd[0] == pytest.approx(0.01, rel=0.05) and sd[1] == pytest.approx(0.02, rel=0.05) and sd[2] == 0


@pytest.fixture(scope="module")
def qst01(attas_path):
    p = attas_path / "fAttas_qst01.asc"
    if not p.is_file():
        pytest.skip(f"{p} not found")
    return p


@pytest.fixture(scope="module")
def unstab(attas_path):
    p = attas_path / "unStabAC_sim.asc"
    if not p.is_file():
        pytest.skip(f"{p} not found")
    return p


@pytest.mark.real_data
@pytest.mark.slow
def test_pdm_follows_kirchhoff_on_a_noise_free_twin(qst01, tmp_path):
    """The twin: qst01's inputs (every 3rd sample), CL and Cm from the TC27 model without noise,
    so the truth is Kirchhoff's slope. Two seeds of per_output:8,8, 1000 SCG iterations. In every
    up-stroke bin from 5 to 15 deg with at least 20 samples the PDM's dCL/dalpha is within 15% of
    Kirchhoff's and dCm/dalpha within 12% (measured: at most 11% and 7%); the top bin (15-16 deg,
    the edge of the data) is excluded - the PDM is 50% off there. And it falls as Kirchhoff's
    does: the slope at 14-15 deg below 0.7 times that at 5-6 deg (Kirchhoff: 0.60)."""
    data = O.stall_data_from_record(qst01)
    sub = data._replace(z=(data.z[0][::3],), u=(data.u[0][::3],), t=(data.t[0][::3],), dt=3 * data.dt)
    twin = NL.kirchhoff_twin(O.stall_kirchhoff(), TC27, sub, noise=0.0)
    config = NL.STALL_CONFIG.replace(outputs=("CL", "Cm"), seeds=2, iterations=1000)
    st = NL.stall_study(twin, config, estimates=TC27)
    assert st.oem is None and st.slopes.ok.all() and st.residual_rms["kirchhoff"]["CL"] == 0.0
    for c, tol in (("CL", 0.15), ("Cm", 0.12)):
        b = NL.slope_bins(st.slopes, c)
        keep = (b.n[0] >= 20) & (b.edges_deg[:-1] >= 5) & (b.edges_deg[1:] <= 15)
        assert keep.sum() >= 8
        assert np.all(np.abs(b.rel[0, keep]) <= tol), (c, b.rel[0, keep])
    b = NL.slope_bins(st.slopes, "CL")
    i5, i14 = list(b.edges_deg).index(5.0), list(b.edges_deg).index(14.0)
    assert b.pdm[0, i14] < 0.7 * b.pdm[0, i5]
    paths = NL.write_stall_results(st, tmp_path, inputs=[qst01], label="twin")
    assert sorted(p.name for p in paths) == ["twin.json", "twin.md", "twin_slopes.png"]
    doc = json.loads((tmp_path / "twin.json").read_text())
    assert doc["bins"]["CL"] == json.loads(json.dumps(b.rows()))
    assert doc["provenance"]["inputs"][0]["sha256"]


@pytest.mark.slow
@pytest.mark.real_data
def test_unstable_eem_on_az_is_exact_and_the_oem_table(unstab):
    """az = Z_w w + Z_q q + Z_de de holds exactly in the noise-free record: least squares of the
    measured az recovers Z_w, Z_q to the printed digits of the truth; plain output error is
    reported failed and stable, the regression start unstable with the true eigenvalues."""
    fl = NL.unstable_flight(unstab, differentiation="plain")
    e = NL.eem_unstable(fl, "az")
    assert e.estimates["Z_w"] == pytest.approx(O.UNSTABLE_TRUTH["Z_w"], abs=5e-5)
    assert e.estimates["Z_q"] == pytest.approx(O.UNSTABLE_TRUTH["Z_q"], abs=5e-5)
    rows = NL.oem_unstable(unstab, ["plain", "regression"])
    plain, reg = rows
    assert not plain.success and max(plain.eigenvalues) < 0 and plain.fixed == ("Z_q",)
    assert reg.success and "Z_q" not in reg.spread
    from aeroderiv_jax.oem._unstable import truth_eigenvalues

    np.testing.assert_allclose(NL.short_period_eigenvalues(O.UNSTABLE_TRUTH), truth_eigenvalues(), rtol=1e-12)
    # FVSysID's regression start has M_q -3.71215 (truth -3.7067, tests/test_oem_unstable.py):
    # its eigenvalues lie within 0.3% of the truth's
    np.testing.assert_allclose(reg.eigenvalues, truth_eigenvalues(), rtol=3e-3)
    table = NL.UnstableTable(NL.UNSTABLE_NAMES, dict(O.UNSTABLE_TRUTH),
                             NL.short_period_eigenvalues(O.UNSTABLE_TRUTH), (e, plain, reg))
    err = table.errors("OEM plain")
    assert err["M_w"] == pytest.approx((plain.estimates["M_w"] - 0.2163) / 0.2163)
    md = table.markdown()
    assert "| **truth** |" in md and "(fixed)" in md and md.count("\n") == 2 + 3


@pytest.mark.real_data
@pytest.mark.slow
def test_unstable_pdm_recovers_M_w_M_q(unstab):
    """Networks (w, q, de) -> (wdot, qdot), the state derivatives by the 8-point difference of
    the noise-free w, q; two seeds, 1500 SCG iterations. M_w and M_q within the error the
    differentiation leaves in the least-squares fit on the same targets (|EEM - truth|) plus 1%
    of the truth; the eigenvalue of the estimated model unstable like the truth's (+0.69)."""
    fl = NL.unstable_flight(unstab, differentiation="plain")
    config = NL.UNSTABLE_CONFIG.replace(seeds=2, iterations=1500)
    pdm, fit = NL.pdm_unstable(fl, "rates", config)
    eem = NL.eem_unstable(fl, "rates")
    assert fit.ok.all() and pdm.method == "PDM (rates)"
    for n in ("M_w", "M_q"):
        truth = O.UNSTABLE_TRUTH[n]
        assert abs(pdm.estimates[n] - truth) <= abs(eem.estimates[n] - truth) + 0.01 * abs(truth), \
            (n, pdm.estimates[n], eem.estimates[n], truth)
    assert 0.5 < pdm.eigenvalues[0] < 0.9 and pdm.eigenvalues[1] < 0
    assert set(pdm.spread) == set(NL.UNSTABLE_NAMES)


def test_unstable_flight_differentiation():
    t = 0.05 * np.arange(200)
    w, q = np.sin(1.3 * t), np.cos(0.7 * t)
    src = {"t": t, "w": w, "q": q, "de": 0.1 * np.sin(t), "az": np.zeros_like(t)}
    fl = NL.unstable_flight(src, differentiation="plain")
    inner = slice(8, -8)  # the 8-point formula away from the ends
    assert np.allclose(fl["wdot"][inner], 1.3 * np.cos(1.3 * t[inner]), atol=1e-8)
    assert np.allclose(fl["qdot"][inner], -0.7 * np.sin(0.7 * t[inner]), atol=1e-8)
    chain = NL.unstable_flight(src, differentiation="chain")
    from aeroderiv_jax.flight import differentiate, spencer_smooth

    assert np.array_equal(chain["wdot"], differentiate(spencer_smooth(w), t))
    with pytest.raises(AeroderivError, match="differentiation='x'"):
        NL.unstable_flight(src, differentiation="x")


def test_closed_loop_twin_against_numpy():
    """The twin's noise-free channels against an independent NumPy integration of the closed
    loop (RK4 at 1/10 of the sample time, de = dplt + k_w w, the pilot command held linear in
    between), and the noise at the documented levels; a destabilising gain is refused."""
    from aeroderiv_jax.nonlinear._closed_loop import pilot_command

    ch, truth = NL.closed_loop_twin(seed=3, duration=8.0)
    t, u0, k = ch["t"], 44.5695, NL.CLOSED_LOOP_GAIN
    A = np.array([[truth["Z_w"], u0 + truth["Z_q"]], [truth["M_w"], truth["M_q"]]])
    B = np.array([truth["Z_de"], truth["M_de"]])
    dplt = pilot_command(t)
    x, xs, sub = np.zeros(2), [], 10
    h = (t[1] - t[0]) / sub
    for i in range(t.size):
        xs.append(x.copy())
        if i + 1 == t.size:
            break
        for j in range(sub):
            def f(s, xx):
                d = dplt[i] + (j + s) / sub * (dplt[i + 1] - dplt[i])
                return A @ xx + B * (d + k * xx[0])
            k1 = f(0, x); k2 = f(0.5, x + h / 2 * k1); k3 = f(0.5, x + h / 2 * k2); k4 = f(1, x + h * k3)
            x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    xs = np.array(xs)
    de = dplt + k * xs[:, 0]
    np.testing.assert_allclose(ch["w_true"], xs[:, 0], atol=1e-6 * np.ptp(xs[:, 0]))
    np.testing.assert_allclose(ch["q_true"], xs[:, 1], atol=1e-6 * np.ptp(xs[:, 1]))
    np.testing.assert_allclose(ch["de_true"], de, atol=k * 1e-6 * np.ptp(xs[:, 0]) + 1e-15)
    np.testing.assert_allclose(ch["az_true"], A[0, 0] * xs[:, 0] + truth["Z_q"] * xs[:, 1] + B[0] * de,
                               atol=1e-6 * np.ptp(ch["az_true"]))
    assert np.std(ch["q"] - ch["q_true"]) == pytest.approx(np.radians(0.05), rel=0.15)
    assert np.all(NL.closed_loop_eigenvalues().real < 0)
    assert np.max(NL.short_period_eigenvalues(truth)) > 0.69     # unstable without the loop
    with pytest.raises(AeroderivError, match="does not stabilise"):
        NL.closed_loop_twin(0, gain=0.0)


@pytest.mark.slow
def test_closed_loop_unstable_twin_pdm_and_stabilised_oem_within_one_percent():
    """The unstable aircraft in closed loop with ATTAS's sensor noise (one draw): the PDM
    (paper's networks, 3 seeds, 10000 SCG iterations) and the stabilised output error within 1%
    of the truth for every derivative (all |truth| >= 0.04; Z_q fixed in the OEM); the EEM on
    the same targets within three of its Cramer-Rao bounds; plain output error reports failure."""
    table, ch = NL.closed_loop_table(1)
    assert abs(np.corrcoef(ch["de"], ch["w"])[0, 1]) > 0.3       # the surface follows the state
    for method in ("PDM (az, plain)", "OEM stabilized"):
        err = table.errors(method)
        row = next(r for r in table.rows if r.method == method)
        assert row.success
        for n, e in err.items():
            if n not in row.fixed:
                assert abs(e) < 0.01, (method, n, e)
    eem = next(r for r in table.rows if r.method.startswith("EEM"))
    for n, t in table.truth.items():
        assert abs(eem.estimates[n] - t) < 3 * eem.spread[n], (n, eem.estimates[n], t)
    plain = next(r for r in table.rows if r.method == "OEM plain")
    assert not plain.success
