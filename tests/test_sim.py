"""The flight simulator against analytic answers, a NumPy/scipy reference and known truths."""

import dataclasses
import json
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.integrate import solve_ivp

import aeroderiv_jax.sim as sim
from aeroderiv_jax.sim import _aero, _eom, _manoeuvres, _noise, _terms
from aeroderiv_jax import ATTAS, AeroderivError
from aeroderiv_jax.cli import main
from aeroderiv_jax.flight import (
    accel_to_cg,
    coefficients_from_raw,
    flow_to_cg,
    read_csv,
    read_sidecar,
    rigid_body_moments,
)
from aeroderiv_jax.sim import (
    ATTAS_DERIVATIVES,
    NoiseSpec,
    attas_aero,
    linear_model,
    simulate,
    simulate_flight,
    trim,
)

EPS = float(np.finfo(np.float64).eps)
G = 9.80665
LAT_VARS = ("0", "beta", "p", "r", "da", "dr")
_CHANNEL_OF = {"0": None, "beta": "beta", "p": "pstar", "r": "rstar", "da": "da", "dr": "dr",
               "alpha": "alpha", "q": "qstar", "de": "de"}


# ---------------------------------------------------------------- NumPy reference of the model
def np_coefficients(d, x):
    """The linear model of ``d`` (derivative keys) on channel dict ``x``, written out in NumPy:
    stability-axis CD, CL -> body CX, CZ."""
    def lin(c, vs):
        out = d.get(f"{c}_0", 0.0) * np.ones_like(x["alpha"])
        for v in vs:
            out = out + d.get(f"{c}_{v}", 0.0) * x[_CHANNEL_OF[v]]
        return out

    allv = ("alpha", "beta", "p", "q", "r", "da", "de", "dr")
    C = {c: lin(c, allv) for c in ("CD", "CL", "CY", "Cl", "Cm", "Cn")}
    a = x["alpha"]
    C["CX"] = -C["CD"] * np.cos(a) + C["CL"] * np.sin(a)
    C["CZ"] = -C["CD"] * np.sin(a) - C["CL"] * np.cos(a)
    return C


def np_eom(ac, d, rho, g=G):
    """dx/dt in NumPy with Stevens & Lewis' inertia coefficients (an independent transcription)."""
    Ixx, Iyy, Izz, Ixz = ac.Ixx, ac.Iyy, ac.Izz, ac.Ixz
    Gam = Ixx * Izz - Ixz**2
    c1 = ((Iyy - Izz) * Izz - Ixz**2) / Gam
    c2 = (Ixx - Iyy + Izz) * Ixz / Gam
    c3, c4 = Izz / Gam, Ixz / Gam
    c5, c6, c7 = (Izz - Ixx) / Iyy, Ixz / Iyy, 1 / Iyy
    c8 = (Ixx * (Ixx - Iyy) + Ixz**2) / Gam
    c9 = Ixx / Gam
    rx, ry, rz = ac.aero_ref_point
    lref = ac.lateral_ref_length

    def f(x, ctl, thr):
        u, v, w, p, q, r, phi, th, psi = x[:9]
        V = math.sqrt(u * u + v * v + w * w)
        al, be = math.atan2(w, u), math.asin(v / V)
        ch = dict(alpha=al, beta=be, pstar=p * ac.span / (2 * V), qstar=q * ac.cbar / (2 * V),
                  rstar=r * ac.span / (2 * V), da=ctl[0], de=ctl[1], dr=ctl[2])
        C = np_coefficients(d, {k: np.float64(v) for k, v in ch.items()})
        qs = 0.5 * rho * V * V * ac.S
        X, Y, Z = qs * C["CX"], qs * C["CY"], qs * C["CZ"]
        T = thr[0] + thr[1]
        L = qs * lref * C["Cl"] + (ry * Z - rz * Y)
        M = qs * ac.cbar * C["Cm"] + (rz * X - rx * Z) + ac.engine_z * T
        N = qs * lref * C["Cn"] + (rx * Y - ry * X) + ac.engine_y * (thr[0] - thr[1])
        m = ac.mass
        ud = r * v - q * w - g * math.sin(th) + (X + T) / m
        vd = p * w - r * u + g * math.cos(th) * math.sin(phi) + Y / m
        wd = q * u - p * v + g * math.cos(th) * math.cos(phi) + Z / m
        pd = (c1 * r + c2 * p) * q + c3 * L + c4 * N
        qd = c5 * p * r - c6 * (p * p - r * r) + c7 * M
        rd = (c8 * p - c2 * r) * q + c4 * L + c9 * N
        phid = p + math.tan(th) * (q * math.sin(phi) + r * math.cos(phi))
        thd = q * math.cos(phi) - r * math.sin(phi)
        psid = (q * math.sin(phi) + r * math.cos(phi)) / math.cos(th)
        # body -> NED velocity
        cph, sph, cth, sth, cps, sps = (math.cos(phi), math.sin(phi), math.cos(th), math.sin(th),
                                        math.cos(psi), math.sin(psi))
        xn = cth * cps * u + (sph * sth * cps - cph * sps) * v + (cph * sth * cps + sph * sps) * w
        yn = cth * sps * u + (sph * sth * sps + cph * cps) * v + (cph * sth * sps - sph * cps) * w
        zn = -sth * u + sph * cth * v + cph * cth * w
        return np.array([ud, vd, wd, pd, qd, rd, phid, thd, psid, xn, yn, zn])

    return f


def zero_aero(flow, controls):
    z = jnp.zeros_like(flow["alpha"])
    return {"CX": z, "CY": z, "CZ": z, "Cl": z, "Cm": z, "Cn": z}


# ---------------------------------------------------------------- public API
def test_public_api():
    names = {"simulate", "simulate_many", "simulate_flight", "trim", "TrimResult", "linear_model",
             "attas_aero", "ATTAS_DERIVATIVES", "ExtraTerm", "extra_term", "parse_extra_terms",
             "with_extra_terms", "multistep_3211", "bank_to_bank", "rudder_doublet",
             "paper_sequence", "Manoeuvre", "NoiseSpec", "ATTAS_NOISE", "coloured_noise",
             "add_coefficient_noise", "coefficient_noise", "sample_outputs", "state_derivative",
             "rk4_step", "body_coefficients"}
    missing = sorted(n for n in names if not hasattr(sim, n))
    assert not missing
    assert set(ATTAS_DERIVATIVES) >= {f"{c}_{v}" for c in ("CY", "Cl", "Cn") for v in LAT_VARS}


# ---------------------------------------------------------------- equations of motion
def test_free_fall_without_aero_or_thrust():
    """No aerodynamics, no thrust: w = g t, z = g t^2 / 2, u constant, exact for RK4 (cubic)."""
    n, dt, u0 = 51, 0.04, 100.0
    x0 = np.zeros(12)
    x0[0] = u0
    xs = np.asarray(simulate(ATTAS, zero_aero, np.zeros((n, 3)), np.zeros((n, 2)), x0, dt=dt,
                             substeps=1))
    t = dt * np.arange(n)
    # RK4 integrates polynomials of degree <= 4 exactly: only rounding, ~eps per step
    tol = 4 * n * EPS
    np.testing.assert_allclose(xs[:, 2], G * t, rtol=tol, atol=tol * G * t[-1])
    np.testing.assert_allclose(xs[:, 11], 0.5 * G * t**2, rtol=tol, atol=tol * G * t[-1] ** 2)
    np.testing.assert_allclose(xs[:, 9], u0 * t, rtol=tol, atol=tol * u0 * t[-1])
    np.testing.assert_array_equal(xs[:, 0], u0)
    np.testing.assert_array_equal(xs[:, [1, 3, 4, 5, 6, 7, 8, 10]], 0.0)


@pytest.mark.slow
@pytest.mark.parametrize("substeps", [1, 4])
def test_pure_roll_decays_with_the_analytic_time_constant(substeps):
    """Only Cl_p, no gravity, Ixz = 0: dp/dt = lambda p with lambda = rho V S l b Cl_p / (4 Ixx)."""
    ac = dataclasses.replace(ATTAS, Ixz=0.0, aero_ref_point=(0.0, 0.0, 0.0))
    V, rho, p0, dt, n = 130.0, 0.73, 0.3, 0.04, 51
    aero = linear_model({"Cl_p": ATTAS_DERIVATIVES["Cl_p"]})
    x0 = np.zeros(12)
    x0[0], x0[3] = V, p0
    xs = np.asarray(simulate(ac, aero, np.zeros((n, 3)), np.zeros((n, 2)), x0, dt=dt, rho=rho,
                             substeps=substeps, g=0.0))
    lref, Clp = ac.lateral_ref_length, ATTAS_DERIVATIVES["Cl_p"]
    lam = rho * V * ac.S * lref * ac.span * Clp / (4 * ac.Ixx)
    t = dt * np.arange(n)
    # RK4 on the linear system (p, phi)' = A (p, phi) is x_(k+1) = R(hA) x_k exactly
    h = dt / substeps
    A = np.array([[lam, 0.0], [1.0, 0.0]])
    hA = h * A
    R = np.eye(2) + hA + hA @ hA / 2 + hA @ hA @ hA / 6 + hA @ hA @ hA @ hA / 24
    Rk = np.linalg.matrix_power(R, substeps)
    ref = [np.array([p0, 0.0])]
    for _ in range(n - 1):
        ref.append(Rk @ ref[-1])
    ref = np.array(ref)
    tol = 8 * n * substeps * EPS
    np.testing.assert_allclose(xs[:, 3], ref[:, 0], rtol=tol, atol=tol * p0)
    np.testing.assert_allclose(xs[:, 6], ref[:, 1], rtol=tol, atol=tol * p0 / abs(lam))
    # and the analytic solution within RK4's own error |R(z)^k - e^(kz)|
    z = h * lam
    Rz = 1 + z + z**2 / 2 + z**3 / 6 + z**4 / 24
    k = np.arange(n) * substeps
    bound = np.abs(Rz**k - np.exp(k * z)) * p0 + tol * p0
    assert np.all(np.abs(xs[:, 3] - p0 * np.exp(lam * t)) <= 1.01 * bound)
    # untouched: V, alpha, beta, q, r
    np.testing.assert_allclose(xs[:, 0], V, rtol=tol)
    np.testing.assert_allclose(xs[:, [1, 2, 4, 5]], 0.0, atol=tol * V)


def _rk4_case(n=51):
    tr = trim(ATTAS, attas_aero())
    m = _manoeuvres.multistep((1, 1), channel="da", amplitude=np.deg2rad(8.0), unit=0.8, start=0.3,
                      rise=0.2, duration=(n - 1) * 0.04)
    e = _manoeuvres.multistep((1, 1), channel="de", amplitude=np.deg2rad(-2.0), unit=0.6, start=0.5,
                      rise=0.2, duration=(n - 1) * 0.04)
    r = sim.rudder_doublet(amplitude=np.deg2rad(3.0), width=0.6, gap=0.1, start=0.4,
                           duration=(n - 1) * 0.04)
    controls = tr.controls + m.controls + e.controls + r.controls
    thrust = np.repeat(tr.thrust[None], n, axis=0) + np.linspace(0, 300, n)[:, None] * [1, -1]
    return tr, controls, thrust


@pytest.mark.slow
def test_rk4_against_solve_ivp_reference():
    """RK4 (lax.scan) against DOP853 on an independent NumPy transcription: fourth order."""
    n, dt = 51, 0.04
    tr, controls, thrust = _rk4_case(n)
    f = np_eom(ATTAS, dict(ATTAS_DERIVATIVES), tr.rho)
    ref = [tr.state]
    for k in range(n - 1):
        def rhs(t, x, k=k):
            s = t / dt
            return f(x, controls[k] + s * (controls[k + 1] - controls[k]),
                     thrust[k] + s * (thrust[k + 1] - thrust[k]))

        sol = solve_ivp(rhs, (0.0, dt), ref[-1], method="DOP853", rtol=1e-13, atol=1e-13)
        ref.append(sol.y[:, -1])
    ref = np.array(ref)
    scale = np.array([130.0, 130.0, 130.0, 1, 1, 1, 1, 1, 1, 1e3, 1e3, 1e3])
    errs = []
    for sub in (1, 2, 4):
        xs = np.asarray(simulate(ATTAS, attas_aero(), controls, thrust, tr.state, dt=dt,
                                 rho=tr.rho, substeps=sub))
        errs.append(np.max(np.abs(xs - ref) / scale))
    order = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    # classical RK4: the error falls by 2^4 per halving of the step (within +-0.5 of 4)
    assert np.all(np.abs(order - 4) < 0.5), (errs, order)
    assert errs[-1] > 100 * 1e-13  # the reference is far more accurate than the finest RK4


@pytest.mark.slow
def test_state_derivative_matches_numpy_transcription():
    tr, controls, thrust = _rk4_case()
    f = np_eom(ATTAS, dict(ATTAS_DERIVATIVES), tr.rho)
    xs = np.asarray(simulate(ATTAS, attas_aero(), controls, thrust, tr.state, dt=0.04,
                             rho=tr.rho, substeps=2))
    acp = _eom.aircraft_params(ATTAS)
    for k in (10, 30, 45):
        got = np.asarray(sim.state_derivative(acp, attas_aero(), jnp.asarray(xs[k]),
                                              jnp.asarray(controls[k]), jnp.asarray(thrust[k]),
                                              tr.rho))
        want = f(xs[k], controls[k], thrust[k])
        # two formulations of the same equations: they differ by rounding only
        np.testing.assert_allclose(got, want, rtol=0, atol=64 * EPS * np.abs(want).max())


# ---------------------------------------------------------------- trim
@pytest.mark.parametrize("lateral", ["bank", "sideslip"])
@pytest.mark.slow
def test_trim_is_steady(lateral):
    aero = attas_aero()
    tr = trim(ATTAS, aero, 130.5, 0.730, lateral=lateral)
    f = np_eom(ATTAS, dict(ATTAS_DERIVATIVES), 0.730)
    xdot = f(tr.state, tr.controls, tr.thrust)
    # every term is O(g) or smaller; Newton stops at rounding level
    assert np.all(np.abs(xdot[:6]) <= 64 * EPS * G)
    assert abs(xdot[11]) <= 64 * EPS * tr.V  # level flight
    assert np.all(np.abs(tr.residual) <= 64 * EPS * tr.V)
    assert np.rad2deg(tr.alpha) == pytest.approx(2.17, abs=0.01)  # the records' ~2.2 deg
    assert tr.thrust[0] == tr.thrust[1] > 0
    if lateral == "bank":
        assert tr.beta == 0 and abs(np.rad2deg(tr.phi)) < 1
    else:
        assert tr.phi == 0 and abs(np.rad2deg(tr.beta)) < 1
    # held: 10 s without input stays at trim (at most a rounding unit of V per RK4 step)
    n, substeps = 251, 2
    xs = np.asarray(simulate(ATTAS, aero, np.repeat(tr.controls[None], n, 0),
                             np.repeat(tr.thrust[None], n, 0), tr.state, dt=0.04, rho=tr.rho,
                             substeps=substeps))
    dev = np.abs(xs[:, :8] - tr.state[:8])
    assert dev.max() <= (n - 1) * substeps * EPS * tr.V


@pytest.mark.slow
def test_trim_with_extra_terms_and_bad_input():
    terms = [{"coefficient": "Cm", "kind": "term", "factors": {"alpha": 2}, "value": -3.0}]
    aero = attas_aero(terms)
    tr = trim(ATTAS, aero)
    xdot = np.asarray(sim.state_derivative(_eom.aircraft_params(ATTAS), aero,
                                           jnp.asarray(tr.state), jnp.asarray(tr.controls),
                                           jnp.asarray(tr.thrust), tr.rho))
    assert np.all(np.abs(xdot[:6]) <= 64 * EPS * G)
    # the extra nose-down moment needs more up elevator (de more negative) than the plain twin
    assert tr.de < trim(ATTAS, attas_aero()).de
    with pytest.raises(AeroderivError, match="lateral"):
        trim(ATTAS, aero, lateral="roll")
    with pytest.raises(AeroderivError, match="V must be"):
        trim(ATTAS, aero, V=-3.0)


# ---------------------------------------------------------------- simulated flights
@pytest.fixture(scope="module")
def clean_flight():
    return simulate_flight(noise=None)


@pytest.mark.slow
def test_paper_sequence_layout(clean_flight):
    fd = clean_flight
    assert fd.n_samples == 2128 and fd.segments == (0, 626, 1377)
    assert [fd.t[s] for s in fd.segments] == pytest.approx([0.0, 50.08, 110.16])
    assert fd.t[625] == pytest.approx(25.0) and fd.t[-1] == pytest.approx(140.16)
    for s in fd.segment_slices():  # every segment starts at trim
        np.testing.assert_allclose(fd["alpha"][s][0], fd.meta["trim"]["alpha"], rtol=1e-14)
        np.testing.assert_allclose(fd["p_true"][s][0], 0.0, atol=1e-300)
    from aeroderiv_jax.flight import VOCABULARY, RAW_CHANNELS
    for ch in [*VOCABULARY[1:], *RAW_CHANNELS, "p_true", "q_true", "r_true"]:
        assert ch in fd
    assert fd.meta["truth"] == dict(ATTAS_DERIVATIVES)
    assert fd.meta["biases"] == {} and fd.meta["lateral_ref_length"] == 10.75
    # noise-free: the measured channels are the truth
    for ch in _noise.MEASURED_CHANNELS:
        np.testing.assert_array_equal(fd[ch], fd[f"{ch}_true"])
    # amplitudes of the real records (measured there: |phi| ~30 deg, |beta| ~3.5-4 deg,
    # alpha -0.7 .. 5.2 deg): same order here
    ail, rud = fd.segment_slices()[1:]
    assert 20 < np.rad2deg(np.abs(fd["phi"][ail]).max()) < 40
    assert 2 < np.rad2deg(np.abs(fd["beta"][rud]).max()) < 6


@pytest.mark.slow
def test_eem_on_true_coefficients_recovers_the_truth(clean_flight):
    """Least squares (NumPy) on the noise-free TRUE coefficients returns the model exactly."""
    fd = clean_flight
    lat = slice(626, None)
    lon = slice(0, 626)
    cases = [(c, LAT_VARS, lat) for c in ("CY", "Cl", "Cn")]
    cases += [("CL", ("0", "alpha"), lon), ("CD", ("0", "alpha"), lon),
              ("Cm", ("0", "alpha", "q", "de"), lon)]
    for coef, vs, sl in cases:
        X = np.column_stack([np.ones(fd.n_samples) if v == "0" else fd[_CHANNEL_OF[v]]
                             for v in vs])[sl]
        theta = np.linalg.lstsq(X, fd[coef][sl], rcond=None)[0]
        truth = np.array([ATTAS_DERIVATIVES[f"{coef}_{v}"] for v in vs])
        # exact data: the error is rounding amplified by the condition number
        tol = 10 * np.linalg.cond(X) * EPS * np.abs(truth).max()
        np.testing.assert_allclose(theta, truth, rtol=0, atol=tol, err_msg=coef)


def test_outputs_consistent_with_equations_of_motion(clean_flight):
    """Coefficients, accelerations and sensors from the states in NumPy (independent)."""
    fd = clean_flight
    ac = ATTAS
    x = {k: fd[k] for k in ("alpha", "beta", "pstar", "qstar", "rstar")}
    x.update(da=fd["da_true"], de=fd["de_true"], dr=fd["dr_true"])
    C = np_coefficients(dict(ATTAS_DERIVATIVES), x)
    for c in _aero.COEFFICIENTS:
        np.testing.assert_allclose(fd[c], C[c], rtol=0, atol=16 * EPS * np.abs(C[c]).max(),
                                   err_msg=c)
    qs = 0.5 * fd["rho"] * fd["V"] ** 2 * ac.S
    T = fd["thrust_l_true"] + fd["thrust_r_true"]
    tol = 16 * EPS * G * 2
    np.testing.assert_allclose(fd["ax"], (qs * C["CX"] + T) / ac.mass, rtol=0, atol=tol)
    np.testing.assert_allclose(fd["ay"], qs * C["CY"] / ac.mass, rtol=0, atol=tol)
    np.testing.assert_allclose(fd["az"], qs * C["CZ"] / ac.mass, rtol=0, atol=tol)
    # noseboom: V_nb = V_cg + omega x r_nb
    V, a, b = fd["V"], fd["alpha"], fd["beta"]
    om = np.stack([fd["p_true"], fd["q_true"], fd["r_true"]], 1)
    uvw = np.stack([V * np.cos(a) * np.cos(b), V * np.sin(b), V * np.sin(a) * np.cos(b)], 1)
    nb = uvw + np.cross(om, ac.noseboom)
    Vnb = np.linalg.norm(nb, axis=1)
    np.testing.assert_allclose(fd["V_nb"], Vnb, rtol=8 * EPS)
    np.testing.assert_allclose(fd["alpha_nb"], np.arctan2(nb[:, 2], nb[:, 0]), rtol=0,
                               atol=64 * EPS)
    np.testing.assert_allclose(fd["beta_nb"], np.arcsin(nb[:, 1] / Vnb), rtol=0, atol=64 * EPS)
    # angular accelerations: central differences of the simulated rates (O(dt^2), away from
    # the kinks of the inputs), here checked on the quiet tail of each segment
    for s in fd.segment_slices():
        idx = np.arange(s.start, s.stop)[-200:-1]
        for w, wd in (("p_true", "pdot"), ("q_true", "qdot"), ("r_true", "rdot")):
            fdiff = (fd[w][idx + 1] - fd[w][idx - 1]) / (2 * 0.04)
            # error bound from the third derivative: dt^2 / 6 max|w'''| (w''' by differences)
            w3 = np.diff(fd[w][s], 3) / 0.04**3
            bound = 0.04**2 / 6 * np.abs(w3).max() + 4 * EPS * np.abs(fd[w]).max() / 0.04
            assert np.max(np.abs(fdiff - fd[wd][idx])) <= 1.5 * bound, w


@pytest.mark.slow
def test_accelerometer_is_the_specific_force_at_its_position(clean_flight):
    """Independent route: a_acc = R^T (d^2 r_P / dt^2 - g) with r_P = r_cg + R r_acc (NED),
    second derivative by central differences of the simulated positions."""
    tr = trim(ATTAS, attas_aero())
    n, dt = 51, 0.01
    controls = np.repeat((tr.controls + np.deg2rad([3.0, -1.5, 1.0]))[None], n, 0)
    thrust = np.repeat(tr.thrust[None], n, 0)
    xs = np.asarray(simulate(ATTAS, attas_aero(), controls, thrust, tr.state, dt=dt,
                             rho=tr.rho, substeps=4))
    out = sim.sample_outputs(ATTAS, attas_aero(), xs, controls, thrust, rho=tr.rho)
    phi, th, psi = xs[:, 6], xs[:, 7], xs[:, 8]
    cph, sph, cth, sth = np.cos(phi), np.sin(phi), np.cos(th), np.sin(th)
    cps, sps = np.cos(psi), np.sin(psi)
    R = np.stack([
        np.stack([cth * cps, sph * sth * cps - cph * sps, cph * sth * cps + sph * sps], -1),
        np.stack([cth * sps, sph * sth * sps + cph * cps, cph * sth * sps - sph * cps], -1),
        np.stack([-sth, sph * cth, cph * cth], -1),
    ], 1)
    rP = xs[:, 9:12] + R @ np.asarray(ATTAS.accelerometer)
    k = np.arange(4, n - 4)

    def second_derivative(j):  # fourth-order central stencil with step j dt
        return (-rP[k + 2 * j] + 16 * rP[k + j] - 30 * rP[k] + 16 * rP[k - j] - rP[k - 2 * j]) / (
            12 * (j * dt) ** 2)

    spec = {j: np.einsum("nji,nj->ni", R[k], second_derivative(j) - [0.0, 0.0, G]) for j in (1, 2)}
    got = np.stack([np.asarray(out[c])[k] for c in ("ax_acc", "ay_acc", "az_acc")], 1)
    # truncation O(dt^4): Richardson, err(dt) ~ (spec(2 dt) - spec(dt)) / 15 (allow twice that);
    # rounding: the stencil's coefficients sum to 64 and the positions carry about n eps |r|
    # of accumulated RK4 rounding
    trunc = np.abs(spec[2] - spec[1]) / 15
    rounding = 64 * n * EPS * np.abs(rP).max() / (12 * dt**2)
    assert np.all(np.abs(spec[1] - got) <= 2 * trunc + rounding)


# ---------------------------------------------------------------- extra terms
TERMS = [
    {"coefficient": "Cl", "kind": "term", "factors": {"beta": 1, "alpha": 1}, "value": 0.5},
    {"coefficient": "Cn", "kind": "break", "factors": {"dr": 1}, "knot": {"dr": 0.03},
     "value": -0.1},
    {"coefficient": "CL", "kind": "term", "factors": {"alpha": 2}, "value": 2.0},
    {"coefficient": "CX", "kind": "term", "factors": {"qstar": 1}, "value": 0.3},
    {"coefficient": "CY", "kind": "term", "factors": {}, "value": 0.001},
]


@pytest.mark.slow
def test_extra_terms_appear_exactly():
    fd = simulate_flight(noise=None, extra_terms=TERMS, manoeuvres=sim.manoeuvres_by_name(["rud"]))
    x = {k: fd[k] for k in ("alpha", "beta", "pstar", "qstar", "rstar")}
    x.update(da=fd["da_true"], de=fd["de_true"], dr=fd["dr_true"])
    C = np_coefficients(dict(ATTAS_DERIVATIVES), x)
    a = x["alpha"]
    hinge = np.sign(x["dr"]) * np.maximum(np.abs(x["dr"]) - 0.03, 0.0)
    assert np.abs(hinge).max() > 0.03  # the rudder input crosses the knot
    C["Cl"] = C["Cl"] + 0.5 * x["beta"] * a
    C["Cn"] = C["Cn"] - 0.1 * hinge
    C["CY"] = C["CY"] + 0.001
    CL = C["CL"] + 2.0 * a**2
    CX = -C["CD"] * np.cos(a) + CL * np.sin(a) + 0.3 * x["qstar"]
    CZ = -C["CD"] * np.sin(a) - CL * np.cos(a)
    C.update(CX=CX, CZ=CZ, CD=-CX * np.cos(a) - CZ * np.sin(a), CL=CX * np.sin(a) - CZ * np.cos(a))
    for c in _aero.COEFFICIENTS:
        np.testing.assert_allclose(fd[c], C[c], rtol=0, atol=16 * EPS * np.abs(C[c]).max(),
                                   err_msg=c)
    assert fd.meta["extra_terms"] == [
        {**t, "factors": {k: float(v) for k, v in t["factors"].items()},
         **({"knot": t["knot"]} if "knot" in t else {})} for t in TERMS]
    assert fd.meta["truth"] == dict(ATTAS_DERIVATIVES)  # the linear part


def test_extra_term_validation():
    with pytest.raises(AeroderivError, match="term 0: coefficient 'Cx'"):
        sim.parse_extra_terms([{"coefficient": "Cx", "value": 1.0}])
    with pytest.raises(AeroderivError, match="factor channel 'gamma'"):
        sim.parse_extra_terms([{"coefficient": "Cl", "factors": {"gamma": 1}, "value": 1.0}])
    with pytest.raises(AeroderivError, match="needs a knot"):
        sim.parse_extra_terms([{"coefficient": "Cl", "kind": "break", "factors": {"da": 1},
                                "value": 1.0}])
    with pytest.raises(AeroderivError, match="unknown field"):
        sim.parse_extra_terms([{"coefficient": "Cl", "value": 1.0, "knots": {}}])
    with pytest.raises(AeroderivError, match="derivative key 'Cl_gamma'"):
        linear_model({"Cl_gamma": 1.0})
    # a term is a pytree leaf: the model can be differentiated with respect to its value
    t = sim.extra_term("Cl", {"beta": 1}, 0.2)
    flow = {"alpha": jnp.asarray(0.05), "beta": jnp.asarray(0.03)}
    g = jax.grad(lambda tt: _terms.term_value(tt, flow))(t)
    assert float(g.value) == pytest.approx(0.03, rel=EPS)


# ---------------------------------------------------------------- manoeuvres
def test_3211_timing_and_shape():
    A, start, unit, dt = 0.03, 2.01, 0.5, 0.04  # no switching time on a sample
    m = sim.multistep_3211(amplitude=A, start=start, unit=unit, rise=0.0, duration=8.0, dt=dt)
    t = m.t
    want = np.zeros_like(t)
    edges = start + unit * np.cumsum([0, 3, 2, 1, 1])
    for lo, hi, lv in zip(edges[:-1], edges[1:], [A, -A, A, -A]):
        want[(t >= lo) & (t < hi)] = lv
    np.testing.assert_array_equal(m.controls[:, 1], want)
    np.testing.assert_array_equal(m.controls[:, [0, 2]], 0.0)
    assert m.t.shape == (201,) and m.name == "elv"
    # ramps centred on the switching times: half-way there, and steps outside the ramps
    rise = 0.2
    r = sim.multistep_3211(amplitude=A, start=start, unit=unit, rise=rise, duration=8.0, dt=dt)
    at = _manoeuvres.step_sequence(edges, list(edges), [A, -A, A, -A, 0.0], rise)
    np.testing.assert_allclose(at, [A / 2, 0.0, 0.0, 0.0, -A / 2], atol=1e-15)
    far = np.min(np.abs(t[:, None] - edges[None]), axis=1) > rise / 2
    np.testing.assert_array_equal(r.controls[far, 1], want[far])


def test_bank_to_bank_doublet_and_paper_sequence():
    b = sim.bank_to_bank(amplitude=0.2, unit=1.0, start=1.02, rise=0.0, duration=6.0)
    t = b.t
    on = lambda lo, hi: (t >= lo) & (t < hi)  # noqa: E731
    want = np.where(on(1.02, 2.02), 0.2, 0.0) + np.where(on(2.02, 4.02), -0.2, 0.0)
    want += np.where(on(4.02, 5.02), 0.2, 0.0)
    np.testing.assert_array_equal(b.controls[:, 0], want)
    d = sim.rudder_doublet(amplitude=-0.05, width=0.5, gap=0.3, start=1.02, rise=0.0, duration=4.0)
    t = d.t
    want = np.where(on(1.02, 1.52), -0.05, 0.0) + np.where(on(1.82, 2.32), 0.05, 0.0)
    np.testing.assert_array_equal(d.controls[:, 2], want)
    seq = sim.paper_sequence()
    assert [m.name for m in seq] == ["elv", "ail", "rud"]
    assert [m.n_samples for m in seq] == [626, 751, 751]
    assert [m.t[0] for m in seq] == pytest.approx([0.0, 50.08, 110.16])
    # measured on the records: the inputs start after ~5.7 s of steady flight
    for m in seq:
        quiet = m.t - m.t[0] < 5.5
        assert np.all(m.controls[quiet] == 0) and np.abs(m.controls).max() > np.deg2rad(2)
    other = sim.manoeuvres_by_name(["rud", "elv"])
    assert other[1].t[0] == pytest.approx(other[0].t[-1] + 25.08)
    with pytest.raises(AeroderivError, match="unknown manoeuvre 'pitch'"):
        sim.manoeuvres_by_name(["pitch"])


# ---------------------------------------------------------------- noise
@pytest.mark.slow
def test_coloured_noise_statistics():
    n, dt, tau, std = 200_000, 0.04, 0.2, 0.3
    a = math.exp(-dt / tau)
    x = np.asarray(sim.coloured_noise(jax.random.PRNGKey(4), n, std, tau, dt))
    # AR(1): var of the sample variance ~ 2 s^4 (1 + a^2) / ((1 - a^2) n); 5 standard errors
    se_var = math.sqrt(2 * (1 + a * a) / ((1 - a * a) * n)) * std**2
    assert abs(x.var() - std**2) < 5 * se_var
    r1 = np.corrcoef(x[:-1], x[1:])[0, 1]
    assert abs(r1 - a) < 5 * math.sqrt((1 - a * a) / n)  # Bartlett: var(r1) = (1 - a^2) / n
    w = np.asarray(sim.coloured_noise(jax.random.PRNGKey(4), n, std, 0.0, dt))
    assert abs(np.corrcoef(w[:-1], w[1:])[0, 1]) < 5 / math.sqrt(n)
    # restarted (stationary draw) at each segment start: there it is the white sample
    segs = (0, 1000, 5000)
    c = np.asarray(sim.coloured_noise(jax.random.PRNGKey(4), 6000, std, 1e3, dt, segs))
    np.testing.assert_allclose(c[list(segs)], w[list(segs)], rtol=1e-15)
    # nearly constant within a segment (tau >> dt): increments of std sqrt(1 - a^2) std
    a_slow = math.exp(-dt / 1e3)
    assert abs(c[999] - c[998]) < 5 * math.sqrt(1 - a_slow**2) * std


@pytest.mark.slow
def test_sensor_noise_biases_and_meta():
    spec = NoiseSpec(std={"alpha_nb": 0.002, "q": 0.001}, tau={"q": 0.5},
                     bias={"p": 0.01, "az_acc": -0.05}, bias_std={"r": 0.002})
    ms = sim.manoeuvres_by_name(["rud"])
    fd = simulate_flight(noise=spec, seed=7, manoeuvres=ms)
    def added(ch):  # (truth + bias) - truth: exact up to one rounding of the sum
        return fd[ch] - fd[f"{ch}_true"], 2 * EPS * np.abs(fd[ch]).max()

    d, tol = added("p")
    np.testing.assert_allclose(d, 0.01, rtol=0, atol=tol)
    d, tol = added("az_acc")
    np.testing.assert_allclose(d, -0.05, rtol=0, atol=tol)
    b_r = fd.meta["biases"]["r"]
    assert b_r != 0 and abs(b_r) < 5 * 0.002
    d, tol = added("r")
    np.testing.assert_allclose(d, b_r, rtol=0, atol=tol)
    e = fd["alpha_nb"] - fd["alpha_nb_true"]
    n = e.size
    assert abs(e.std() - 0.002) < 5 * 0.002 / math.sqrt(2 * n)
    assert set(fd.meta["biases"]) == {"p", "az_acc", "r"}
    np.testing.assert_array_equal(fd["beta_nb"], fd["beta_nb_true"])  # not named: exact
    # the truth is not touched by the noise
    clean = simulate_flight(noise=None, manoeuvres=ms)
    for ch in ("alpha", "Cl", "pstar", "p_true"):
        np.testing.assert_array_equal(fd[ch], clean[ch])
    # same seed, same noise; other seed, other noise
    again = simulate_flight(noise=spec, seed=7, manoeuvres=ms)
    np.testing.assert_array_equal(again["q"], fd["q"])
    other = simulate_flight(noise=spec, seed=8, manoeuvres=ms)
    assert not np.array_equal(other["q"], fd["q"])
    with pytest.raises(AeroderivError, match="unknown channel 'alpha'"):
        NoiseSpec(std={"alpha": 0.1})
    with pytest.raises(AeroderivError, match="must be >= 0"):
        NoiseSpec(std={"p": -0.1})


@pytest.mark.slow
def test_coefficient_noise(clean_flight):
    noisy = sim.add_coefficient_noise(clean_flight, 0.1, seed=2, tau=0.3)
    for c in ("CY", "Cl", "Cn"):
        e = noisy[c] - clean_flight[c]
        want = 0.1 * clean_flight[c].std()
        a = math.exp(-0.04 / 0.3)
        se = math.sqrt(2 * (1 + a * a) / ((1 - a * a) * e.size)) / 2  # relative se of the std
        assert abs(e.std() / want - 1) < 5 * se, c
        np.testing.assert_array_equal(noisy[f"{c}_true"], clean_flight[c])
    np.testing.assert_array_equal(noisy["Cm"], clean_flight["Cm"])
    assert noisy.meta["coefficient_noise"]["fraction"] == 0.1


# ---------------------------------------------------------------- the raw-sensor path
def test_raw_sensor_conventions_match_the_preprocessing(clean_flight):
    """The preprocessing's own transfer functions, fed the true angular accelerations, give the
    simulator's CG flow, accelerations and coefficients to rounding: same conventions."""
    fd, ac = clean_flight, ATTAS
    om = fd.matrix(["p", "q", "r"])
    omd = fd.matrix(["pdot", "qdot", "rdot"])
    V, a, b = flow_to_cg(fd["V_nb"], fd["alpha_nb"], fd["beta_nb"], om, ac.noseboom)
    np.testing.assert_allclose(V, fd["V"], rtol=16 * EPS)
    np.testing.assert_allclose(a, fd["alpha"], rtol=0, atol=64 * EPS)
    np.testing.assert_allclose(b, fd["beta"], rtol=0, atol=64 * EPS)
    acg = accel_to_cg(fd.matrix(["ax_acc", "ay_acc", "az_acc"]), om, omd, ac.accelerometer)
    np.testing.assert_allclose(acg, fd.matrix(["ax", "ay", "az"]), rtol=0, atol=64 * EPS * G)
    M = rigid_body_moments(om, omd, ac)
    F = ac.mass * acg
    tl, tr = fd["thrust_l"], fd["thrust_r"]
    F[:, 0] -= tl + tr
    M[:, 1] -= ac.engine_z * (tl + tr)
    M[:, 2] -= ac.engine_y * (tl - tr)
    M -= np.cross(np.broadcast_to(ac.aero_ref_point, F.shape), F)
    qs = fd["qbar"] * ac.S
    lref = ac.lateral_ref_length
    got = {"CX": F[:, 0] / qs, "CY": F[:, 1] / qs, "CZ": F[:, 2] / qs, "Cl": M[:, 0] / (qs * lref),
           "Cm": M[:, 1] / (qs * ac.cbar), "Cn": M[:, 2] / (qs * lref)}
    for c, v in got.items():
        # rounding of m a (~2e5 N) relative to qbar S (~4e5 N), times a few operations
        np.testing.assert_allclose(v, fd[c], rtol=0, atol=256 * EPS, err_msg=c)


@pytest.mark.slow
def test_coefficients_from_raw_on_the_simulated_flight():
    """The full preprocessing chain on simulated raw signals: the unsmoothed rates come through
    exactly, the biases recorded in meta are removed exactly."""
    spec = NoiseSpec(bias={"p": 0.004, "q": -0.002, "ay_acc": 0.03})
    fd = simulate_flight(noise=spec, manoeuvres=sim.manoeuvres_by_name(["rud"]))
    c = coefficients_from_raw(fd, ATTAS)  # biases "auto": fd.meta["biases"]
    for w in ("p", "q", "r"):
        np.testing.assert_allclose(c[w], fd[f"{w}_true"], rtol=0, atol=4 * EPS)
    # p* = p b / (2V) with the preprocessing's smoothed V: relative error that of V
    v_rel = np.max(np.abs(c["V"] - fd["V"]) / fd["V"])
    for w in ("pstar", "qstar", "rstar"):
        np.testing.assert_allclose(c[w], fd[w], rtol=v_rel * (1 + 1e-3) + 8 * EPS,
                                   atol=8 * EPS * np.abs(fd[w]).max())
    for ch in ("da", "de", "dr", "phi", "theta", "rho"):
        np.testing.assert_array_equal(c[ch], fd[ch])


# ---------------------------------------------------------------- CLI
@pytest.mark.slow
def test_cli_simulate(tmp_path, capsys):
    terms = tmp_path / "terms.json"
    terms.write_text(json.dumps(TERMS))
    out = tmp_path / "flight.csv"
    rc = main(["simulate", "-o", str(out), "--seed", "3", "--manoeuvres", "rud",
               "--extra-terms", str(terms)])
    assert rc == 0 and "flight.csv" in capsys.readouterr().out
    fd = read_csv(out)
    ref = simulate_flight(seed=3, extra_terms=TERMS, manoeuvres=sim.manoeuvres_by_name(["rud"]))
    for ch in ("beta", "p", "p_true", "Cn", "alpha_nb", "ax_acc"):
        np.testing.assert_array_equal(fd[ch], ref[ch])  # 17-digit CSV: exact round trip
    doc = read_sidecar(out)
    assert doc["truth"] == dict(ATTAS_DERIVATIVES)
    assert doc["segments"] == [0] and len(doc["extra_terms"]) == len(TERMS)
    assert doc["provenance"]["seeds"] == [3]
    assert doc["provenance"]["inputs"][0]["path"] == str(terms)
    assert doc["aircraft"]["moment_ref_length"] == 10.75
    # refuses to overwrite; --force does
    assert main(["simulate", "-o", str(out), "--manoeuvres", "rud"]) == 2
    assert "exists" in capsys.readouterr().err
    assert main(["simulate", "-o", str(out), "--manoeuvres", "rud", "--noise", "none",
                 "--force"]) == 0
    fd2 = read_csv(out)
    np.testing.assert_array_equal(fd2["p"], fd2["p_true"])
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps([{"coefficient": "Cl", "factors": {"gamma": 1}, "value": 1}]))
    assert main(["simulate", "-o", str(tmp_path / "x.csv"), "--extra-terms", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "bad.json" in err and "gamma" in err and len(err.strip().splitlines()) == 1
    assert main(["simulate", "-o", str(tmp_path / "y.csv"), "--manoeuvres", "loop"]) == 2
    assert "unknown manoeuvre" in capsys.readouterr().err
