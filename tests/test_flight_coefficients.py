"""The coefficient chain against a known truth: CG states with rates and flow linear in time
(which the smoother keeps and the differentiator reproduces exactly), turned into sensor
signals by the forward relations (V_s = V_cg + w x r, a_s = a_cg + w' x r + w x (w x r)), then
recovered; moments from dH/dt = I w' + w x (I w) with the full inertia matrix."""

import dataclasses

import numpy as np
import pytest

from aeroderiv_jax import ATTAS, AeroderivError
from aeroderiv_jax.flight import ATTAS_BIASES, DIFF8_COEFFS, FlightData, coefficients_from_raw, read_attas

EPS = np.finfo(float).eps


def _truth(n=300, dt=0.04, seed=0, ac=ATTAS):
    rng = np.random.default_rng(seed)
    t = np.arange(n) * dt
    V = 100.0 + 0.4 * t
    alpha = 0.06 + 0.01 * t
    beta = -0.03 + 0.006 * t
    w1 = np.array([-0.02, 0.005, 0.01])
    omega = np.array([0.08, 0.02, -0.04]) + t[:, None] * w1
    omega_dot = np.broadcast_to(w1, omega.shape)
    a_cg = rng.normal(size=(n, 3)) * [0.5, 0.8, 1.0] + [0.3, 0.0, -9.5]
    tl, tr = 9000 + 500 * rng.normal(size=n), 8500 + 500 * rng.normal(size=n)
    rho = 0.8 + 0.01 * rng.normal(size=n)
    uvw = np.stack([V * np.cos(alpha) * np.cos(beta), V * np.sin(beta), V * np.sin(alpha) * np.cos(beta)], -1)
    nb = uvw + np.cross(omega, np.broadcast_to(ac.noseboom, uvw.shape))
    r_acc = np.broadcast_to(ac.accelerometer, uvw.shape)
    acc = a_cg + np.cross(omega_dot, r_acc) + np.cross(omega, np.cross(omega, r_acc))
    b = ATTAS_BIASES
    raw = {
        "alpha_nb": np.arctan2(nb[:, 2], nb[:, 0]),
        "beta_nb": np.arcsin(nb[:, 1] / np.linalg.norm(nb, axis=1)),
        "V_nb": np.linalg.norm(nb, axis=1),
        "ax_acc": acc[:, 0] + b["ax_acc"],
        "ay_acc": acc[:, 1] + b["ay_acc"],
        "az_acc": acc[:, 2] + b["az_acc"],
        "p": omega[:, 0] + b["p"],
        "q": omega[:, 1] + b["q"],
        "r": omega[:, 2] + b["r"],
        "phi": 0.1 * np.sin(t),
        "theta": 0.05 + 0 * t,
        "da_l": -0.02 * np.sin(2 * t),
        "da_r": 0.03 * np.sin(2 * t),
        "de": -0.05 + 0.01 * np.cos(t),
        "dr": 0.02 * np.cos(3 * t),
        "rho": rho,
        "thrust_l": tl,
        "thrust_r": tr,
    }
    # truth: forces, moments about the CG (angular momentum), thrust removed, to the ARP
    F = ac.mass * a_cg - np.stack([tl + tr, 0 * t, 0 * t], -1)
    I = np.array([[ac.Ixx, 0, -ac.Ixz], [0, ac.Iyy, 0], [-ac.Ixz, 0, ac.Izz]])
    M = omega_dot @ I.T + np.cross(omega, omega @ I.T)
    for T, y in ((tl, -ac.engine_y), (tr, ac.engine_y)):
        M -= np.cross(np.broadcast_to([0.0, y, ac.engine_z], F.shape), np.stack([T, 0 * t, 0 * t], -1))
    M -= np.cross(np.broadcast_to(ac.aero_ref_point, F.shape), F)
    qS = 0.5 * rho * V**2 * ac.S
    lref = ac.lateral_ref_length
    CX, CY, CZ = F.T / qS
    truth = {
        "V": V, "alpha": alpha, "beta": beta, "p": omega[:, 0], "q": omega[:, 1], "r": omega[:, 2],
        "ax": a_cg[:, 0], "ay": a_cg[:, 1], "az": a_cg[:, 2], "ay_acc": acc[:, 1],
        "CX": CX, "CY": CY, "CZ": CZ,
        "CL": CX * np.sin(alpha) - CZ * np.cos(alpha),
        "CD": -CX * np.cos(alpha) - CZ * np.sin(alpha),
        "Cl": M[:, 0] / (qS * lref), "Cm": M[:, 1] / (qS * ac.cbar), "Cn": M[:, 2] / (qS * lref),
        "pstar": omega[:, 0] * ac.span / (2 * V), "rstar": omega[:, 2] * ac.span / (2 * V),
        "qstar": omega[:, 1] * ac.cbar / (2 * V), "qbar": qS / ac.S,
        "da": 0.5 * (raw["da_r"] - raw["da_l"]), "pdot": omega_dot[:, 0],
    }
    return FlightData(t, raw, (0, n // 2), {}, name="truth"), truth


# Error budget: the flow and the accelerations pass through trig and cross products (a few eps
# relative, 256 eps allowed); the angular accelerations carry the printed differentiator
# coefficients' deviation from the exact ones (|2 sum_j j c_j - 1| |w'|) and the rounding of its
# 16-term sums (64 eps max|w| / dt); that error reaches the moments through the inertia and the
# forces through the accelerometer lever arm.
def _tol(truth, name, dt=0.04):
    j = np.arange(1, 9)
    w = np.abs(np.stack([truth[c] for c in "pqr"])).max()
    rate_err = 64 * EPS * w / dt + abs(2 * np.sum(j * DIFF8_COEFFS) - 1) * 0.02
    scale = np.abs(truth[name]).max()
    if name == "pdot":
        return rate_err
    if name in ("Cl", "Cm", "Cn", "ax", "ay", "az", "CX", "CY", "CZ", "CL", "CD"):
        qS = (truth["qbar"] * ATTAS.S).min()
        lever = np.linalg.norm(ATTAS.accelerometer)
        I_max = max(ATTAS.Ixx, ATTAS.Iyy, ATTAS.Izz) + ATTAS.Ixz
        l_min = min(ATTAS.lateral_ref_length, ATTAS.cbar)
        if name in ("ax", "ay", "az"):
            return 256 * EPS * scale + 2 * lever * rate_err
        moment = I_max * rate_err / (qS * l_min) if name in ("Cl", "Cm", "Cn") else 0.0
        return 256 * EPS * scale + moment + 2 * ATTAS.mass * lever * rate_err / qS
    return 64 * EPS * scale


@pytest.mark.parametrize("name", ["V", "alpha", "beta", "p", "q", "r", "ax", "ay", "az", "ay_acc", "CX", "CY", "CZ",
                                  "CL", "CD", "Cl", "Cm", "Cn", "pstar", "qstar", "rstar", "qbar", "da",
                                  "pdot"])
def test_chain_recovers_known_truth(name):
    raw, truth = _truth()
    out = coefficients_from_raw(raw, ATTAS)
    np.testing.assert_allclose(out[name], truth[name], rtol=0, atol=_tol(truth, name))


def test_chain_meta_and_reference_length():
    raw, truth = _truth()
    out = coefficients_from_raw(raw, ATTAS)
    assert out.segments == raw.segments
    assert out.meta["moment_ref_length"] == 10.75 == out.meta["aircraft"]["moment_ref_length"]
    assert out.meta["preprocessing"]["flow_at"] == "noseboom"
    span_ref = dataclasses.replace(ATTAS, moment_ref_length=None)
    out2 = coefficients_from_raw(raw, span_ref)
    np.testing.assert_allclose(out2["Cl"], out["Cl"] * 10.75 / 21.5, rtol=8 * EPS)
    np.testing.assert_array_equal(out2["CY"], out["CY"])


def test_flow_at_cg_and_no_biases():
    raw, truth = _truth()
    ch = dict(raw.channels)
    for c in ("p", "q", "r", "ax_acc", "ay_acc", "az_acc"):
        ch[c] = ch[c] - ATTAS_BIASES[c]
    ch["alpha_nb"], ch["beta_nb"], ch["V_nb"] = truth["alpha"], truth["beta"], truth["V"]
    rec = FlightData(raw.t, ch, raw.segments, {"biases": None, "flow_at": "cg"})
    out = coefficients_from_raw(rec, ATTAS)  # "auto" takes both facts from meta
    for name in ("alpha", "beta", "V", "Cl", "CY"):
        np.testing.assert_allclose(out[name], truth[name], rtol=0, atol=_tol(truth, name))


def test_savgol_option_close_to_truth():
    raw, truth = _truth()
    out = coefficients_from_raw(raw, ATTAS, smoother="savgol", savgol_window=11, savgol_order=3)
    # Savitzky-Golay of order 3 keeps lines exactly, up to rounding of its window sums
    np.testing.assert_allclose(out["pdot"], truth["pdot"], rtol=0, atol=64 * EPS * 0.1 / 0.04)
    assert out.meta["preprocessing"]["savgol_window"] == 11


def test_chain_bad_input():
    raw, _ = _truth()
    ch = dict(raw.channels)
    ch["rho"] = ch["rho"].copy()
    ch["rho"][5] = np.nan
    with pytest.raises(AeroderivError, match="'rho' is not finite at sample 5"):
        coefficients_from_raw(FlightData(raw.t, ch, raw.segments), ATTAS)
    ch = {k: v for k, v in raw.channels.items() if k != "V_nb"}
    with pytest.raises(AeroderivError, match="'V_nb'"):
        coefficients_from_raw(FlightData(raw.t, ch), ATTAS)
    with pytest.raises(AeroderivError, match="flow_at"):
        coefficients_from_raw(raw, ATTAS, flow_at="wing")
    with pytest.raises(AeroderivError, match="unknown channel"):
        coefficients_from_raw(raw, ATTAS, biases={"beta": 0.1})
    ch = {k: v for k, v in raw.channels.items() if not k.startswith("thrust")}
    with pytest.raises(AeroderivError, match="thrust"):
        coefficients_from_raw(FlightData(raw.t, ch), ATTAS)


def test_real_records_are_read_in_si(attas_path):
    from scipy.io import loadmat

    raw = read_attas([attas_path / f for f in ("fAttasElv1.mat", "fAttasAil1.mat", "fAttasRud1.mat")])
    assert raw.n_samples == 2128 and raw.segments == (0, 626, 1377)
    m = loadmat(str(attas_path / "fAttasAil1.mat"))["fAttasAil1"]
    sl = slice(626, 1377)
    np.testing.assert_array_equal(raw.t[sl], m[:, 0])
    np.testing.assert_allclose(raw["p"][sl], np.deg2rad(m[:, 6]), rtol=2 * EPS)
    np.testing.assert_allclose(raw["beta_nb"][sl], np.deg2rad(m[:, 13]), rtol=2 * EPS)
    np.testing.assert_allclose(raw["da"][sl], np.deg2rad(m[:, 28] - m[:, 27]) / 2, rtol=4 * EPS, atol=4 * EPS)
    np.testing.assert_array_equal(raw["thrust_r"][sl], m[:, 37])
    assert raw.meta["flow_at"] == "noseboom" and raw.meta["biases"] == ATTAS_BIASES
    assert [s["rows"] for s in raw.meta["sources"]] == [626, 751, 751]


def test_matched_chain_smooths_the_inputs_and_says_so():
    raw, truth = _truth()
    out = coefficients_from_raw(raw, ATTAS, chain="matched")
    assert out.meta["preprocessing"]["chain"] == "matched"
    assert coefficients_from_raw(raw, ATTAS).meta["preprocessing"]["chain"] == "paper"
    # rates and their derivatives are lines here, which the smoother keeps: exact
    for name in ("p", "q", "r", "pdot"):
        np.testing.assert_allclose(out[name], truth[name], rtol=0, atol=_tol(truth, name))
    # the controls are smoothed (the paper's chain passes them through)
    from aeroderiv_jax.flight import smooth

    np.testing.assert_allclose(out["dr"], smooth(raw["dr"], raw.segments), rtol=0, atol=1e-15)
    np.testing.assert_array_equal(coefficients_from_raw(raw, ATTAS)["dr"], raw["dr"])
    with pytest.raises(AeroderivError, match="chain must be 'paper' or 'matched'"):
        coefficients_from_raw(raw, ATTAS, chain="smoothed")


@pytest.mark.parametrize("smoother", ["spencer", "savgol"])
def test_matched_chain_is_the_chain_on_presmoothed_signals(monkeypatch, smoother):
    """Reference: smooth every raw channel first (the filters are tested on their own), then run
    the chain's arithmetic (tested against the known truth above) with smoothing switched off and
    the plain central difference: the matched chain must equal it channel by channel."""
    import aeroderiv_jax.flight._coefficients as C
    from aeroderiv_jax.flight import differentiate, smooth

    raw, _ = _truth()
    kw = {"savgol_window": 11, "savgol_order": 3} if smoother == "savgol" else {}
    fkw = {"window": 11, "order": 3} if smoother == "savgol" else {}
    out = coefficients_from_raw(raw, ATTAS, chain="matched", smoother=smoother, **kw)
    pre = raw.with_channels(**{c: smooth(raw[c], raw.segments, method=smoother, **fkw) for c in raw.channels})
    monkeypatch.setattr(C, "smooth", lambda x, segs, method="spencer", **k: np.asarray(x, float))
    monkeypatch.setattr(C, "derivative", lambda x, t, segs, method="spencer", **k: differentiate(x, t, segs))
    ref = C.coefficients_from_raw(pre, ATTAS, chain="paper", smoother=smoother, **kw)
    for name in ref.channels:
        scale = np.abs(ref[name]).max()
        np.testing.assert_allclose(out[name], ref[name], rtol=0, atol=1e-12 * scale + 1e-300, err_msg=name)


@pytest.fixture(scope="module")
def clean_twin():
    from aeroderiv_jax.sim import simulate_flight

    return simulate_flight(ATTAS, seed=0, noise=None)


@pytest.mark.slow
def test_matched_chain_removes_the_bias_of_the_papers_chain(clean_twin):
    """The noise-free ATTAS twin (a linear truth) through both chains, then the equation-error
    fit: the paper's chain (smoothed angular accelerations against unsmoothed rates and
    controls) misses Cl_p and Cl_da by more than 1%; the matched chain gives every derivative
    of |value| >= 0.04 within 0.3% of the truth."""
    from aeroderiv_jax.eem import eem, eem_table

    truth = clean_twin.meta["truth"]
    keys = [k for k in truth if k[:2] in ("CY", "Cl", "Cn") and abs(truth[k]) >= 0.04]
    assert len(keys) == 13
    err = {}
    for chain, smoother in (("paper", "spencer"), ("matched", "spencer"), ("matched", "savgol")):
        t = eem_table(eem(coefficients_from_raw(clean_twin, ATTAS, chain=chain, smoother=smoother)))["EEM"]
        err[chain, smoother] = {k: 100 * (t[k]["avg"] / truth[k] - 1) for k in keys}
    assert err["paper", "spencer"]["Cl_p"] < -1.0 and err["paper", "spencer"]["Cl_da"] < -1.0
    for smoother in ("spencer", "savgol"):
        assert max(abs(v) for v in err["matched", smoother].values()) < 0.3, (smoother, err["matched", smoother])
