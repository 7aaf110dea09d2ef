"""Output error on FVSysID's simulated unstable aircraft (TC06-10): every method against
FVSysID's own results, plain output error flagged as not a success, and the transformations
checked against known truths (noise-free simulations of the same model)."""

import numpy as np
import pytest

from aeroderiv_jax import AeroderivError
from aeroderiv_jax import oem as O
from aeroderiv_jax.oem import _quality
from aeroderiv_jax.oem._unstable import truth_eigenvalues
from aeroderiv_jax.train import Status

# FVSysID's results (Z_q fixed at -1.4768): method -> (iterations, {name: (estimate, CRB)})
FVSYSID = {
    "regression": (4, {"Z_w": (-1.42490, None), "Z_de": (-6.26320, None), "M_w": (0.216338, None),
                       "M_q": (-3.71215, None), "M_de": (-12.7687, None)}),
    "decoupled": (7, {"Z_w": (-1.42766, 1.3e-4), "Z_de": (-6.16806, 6.2e-4),
                      "M_w": (0.216158, 1.4e-5), "M_q": (-3.70855, 1.8e-4),
                      "M_de": (-12.7733, 1.1e-3)}),
    "plain": (8, {"Z_w": (-1.30856, 3.3e-2), "Z_de": (-9.94773, 0.867), "M_w": (0.0521601, 3.0e-3),
                  "M_q": (-1.92771, 7.8e-2), "M_de": (-7.72145, 0.145)}),
    "stabilized": (7, {"Z_w": (-1.42684, 1.3e-4), "Z_de": (-6.17113, 1.0e-3),
                       "M_w": (0.217019, 1.4e-5), "M_q": (-3.72013, 2.6e-4),
                       "M_de": (-12.8148, 1.1e-3)}),
    "eigen_shift": (8, {"Z_w": (-1.42936, 1.0e-4), "Z_de": (-6.12825, 4.5e-4),
                        "M_w": (0.217761, 1.1e-5), "M_q": (-3.72645, 1.9e-4),
                        "M_de": (-12.8262, 8.8e-4)}),
}


@pytest.fixture(scope="module")
def record(attas_path):
    p = attas_path / "unStabAC_sim.asc"
    if not p.is_file():
        pytest.skip(f"{p} not found")
    return p


_FITS = {}


def _fit(record, method):
    if method not in _FITS:
        _FITS[method] = O.oem(O.unstable_short_period(method), O.unstable_data(record, method))
    return _FITS[method]


def _within_crb(res, ref, k):
    for name, (value, crb) in ref.items():
        assert abs(res.estimates[name] - value) <= k * crb, (name, res.estimates[name], value, crb)
        assert res.crb[name] == pytest.approx(crb, rel=0.2), (name, res.crb[name], crb)


@pytest.mark.slow
@pytest.mark.real_data
@pytest.mark.parametrize("method", ["plain", "stabilized", "eigen_shift"])
def test_methods_match_fvsysid_within_2_crb(record, method):
    """TC08, TC09, TC10: estimates within 2 CRB of FVSysID's, bounds within 20%, its iterations."""
    res = _fit(record, method)
    iterations, ref = FVSYSID[method]
    assert res.status == Status.CONVERGED and res.iterations == iterations
    assert res.estimates["Z_q"] == -1.4768 and "Z_q" not in res.names
    _within_crb(res, ref, 2.0)


@pytest.mark.slow
@pytest.mark.real_data
def test_regression_start_matches_fvsysid(record):
    """TC06 (no bounds quoted; the record is noise-free, so the fit is exact): FVSysID's six
    printed digits. FVSysID stops after 4 iterations (finite-difference sensitivities), this
    after 6: det R falls to rounding level and keeps changing relatively."""
    res = _fit(record, "regression")
    assert res.status == Status.CONVERGED and res.success and res.det_R < 1e-25
    for name, (value, _) in FVSYSID["regression"][1].items():
        assert res.estimates[name] == pytest.approx(value, rel=5e-6), name
    assert res.estimates["Z_w"] == pytest.approx(O.UNSTABLE_TRUTH["Z_w"], rel=1e-6)


@pytest.mark.slow
@pytest.mark.real_data
def test_decoupled_is_near_fvsysid_tc07(record):
    """Equation decoupling (measured w in the q equation): FVSysID's TC07 bounds within 20%,
    Z_w, Z_de, M_w, M_de within 2.5 CRB; M_q is 3.3 CRB away (next test). The textbook variant
    (measured q in the w equation too) is far off and has bounds up to 5 times larger."""
    res = _fit(record, "decoupled")
    ref = FVSYSID["decoupled"][1]
    assert res.status == Status.CONVERGED and res.success and res.stable is False
    _within_crb(res, {k: v for k, v in ref.items() if k != "M_q"}, 2.5)
    assert res.crb["M_q"] == pytest.approx(ref["M_q"][1], rel=0.2)
    full = _fit(record, "decoupled_full")
    assert full.status == Status.CONVERGED and full.stable is False
    assert abs(full.estimates["Z_w"] - ref["Z_w"][0]) > 10 * ref["Z_w"][1]
    assert full.crb["M_w"] > 4 * ref["M_w"][1]


@pytest.mark.slow
@pytest.mark.real_data
@pytest.mark.xfail(strict=True, reason="TC07 not reproduced to 3 CRB: M_q -3.70914 against "
                   "FVSysID's -3.70855 (CRB 1.8e-4); its exact decoupled equations are not known")
def test_decoupled_matches_fvsysid_within_3_crb(record):
    _within_crb(_fit(record, "decoupled"), FVSYSID["decoupled"][1], 3.0)


@pytest.mark.slow
@pytest.mark.real_data
def test_plain_output_error_is_not_a_success(record):
    """TC08 converges by det R's rule to a wrong, stable model: the result says so."""
    res = _fit(record, "plain")
    assert res.status == Status.CONVERGED
    assert not res.success and res.fit_quality == "poor" and res.stable is True
    ev = np.sort(np.real(res.eigenvalues))
    assert ev == pytest.approx([-3.149, -0.087], abs=1e-3)
    assert np.diag(res.R)[:2] == pytest.approx([0.31, 0.18], abs=0.005)
    assert min(res.fit_ratios.values()) > 1e4
    assert "NOT a success" in res.verdict and "poor" in res.verdict and "stable" in res.verdict
    good = _fit(record, "stabilized")
    assert good.success and good.fit_quality == "good" and good.stable is False
    assert max(np.diag(good.R)) < 1e-5
    assert "UNSTABLE" in good.verdict and "NOT" not in good.verdict
    # the identified unstable model's eigenvalues near the simulation's
    assert np.sort(np.real(good.eigenvalues)) == pytest.approx(
        np.sort(truth_eigenvalues()), abs=0.02)


def test_truth_eigenvalues_and_linearisation():
    """The eigenvalues of the truth (FVSysID: +0.69343, -5.82503); the linearisation by jacfwd
    gives the same as the matrix written out."""
    assert truth_eigenvalues() == pytest.approx([0.69343, -5.82503], abs=1e-5)
    th = dict(O.unstable_short_period().start) | O.UNSTABLE_TRUTH
    ev = _quality.eigenvalues(O.unstable_short_period(), th, np.zeros(2), np.zeros(1))
    assert np.real(ev) == pytest.approx(truth_eigenvalues(), abs=1e-12)


def _simulated(n=120, dt=0.05):
    """A noise-free simulation of the model at the truth (doublet input), as the data."""
    t = dt * np.arange(n)
    de = np.where((t > 0.5) & (t < 1.0), 0.02, 0.0) - np.where((t >= 1.0) & (t < 1.5), 0.02, 0.0)
    model = O.unstable_short_period()
    th = dict(model.start) | O.UNSTABLE_TRUTH | {"Z_de": -6.2, "M_de": -12.8}
    d0 = O.oem_data(np.zeros((n, 3)), de[:, None], dt, np.zeros(2), [t])
    y = O.simulate_outputs(model, d0, th)
    return {"t": t, "w": y[:, 1], "q": y[:, 2], "de": de, "az": y[:, 0]}, th, y


@pytest.mark.slow
def test_transformations_reproduce_a_simulation():
    """On the model's own noise-free simulation: stabilisation changes nothing (the measured
    state is the model's); decoupling (either variant) and the regression reproduce it up to
    the linear interpolation of the measured states over a step - second order: halving dt
    divides the error by about 4; the eigenvalue shift gives the data times exp(-0.7 t)."""
    ch, th, y = _simulated()
    ym = O.simulate_outputs(O.unstable_short_period("stabilized"),
                            O.unstable_data(ch, "stabilized"), th)
    assert np.max(np.abs(ym - y)) <= 1e-12 * np.max(np.abs(y))
    ch2, _, y2 = _simulated(n=240, dt=0.025)
    for method in ("regression", "decoupled", "decoupled_full"):
        m = O.unstable_short_period(method)
        err = np.max(np.abs(O.simulate_outputs(m, O.unstable_data(ch, method), th) - y))
        err2 = np.max(np.abs(O.simulate_outputs(m, O.unstable_data(ch2, method), th)[::2] - y2[::2]))
        assert err <= 1e-3 * np.max(np.abs(y)), method
        assert 3.0 < err / err2 < 5.0, (method, err, err2)
    # eigen_shift: also second order (exp(-0.7 t) de is not linear over a step)
    m = O.unstable_short_period("eigen_shift")
    errs = []
    for c, yy in ((ch, y), (ch2, y2)):
        ys = O.simulate_outputs(m, O.unstable_data(c, "eigen_shift"), th)
        errs.append(np.max(np.abs(ys - yy * np.exp(-0.7 * c["t"])[:, None])[::len(c["t"]) // 120]))
    assert errs[0] <= 1e-4 * np.max(np.abs(y)) and 3.0 < errs[0] / errs[1] < 5.0, errs


def test_bad_method_and_channels(tmp_path):
    with pytest.raises(AeroderivError, match="unknown method 'nope'"):
        O.unstable_short_period("nope")
    bad = tmp_path / "u.asc"
    bad.write_text("0 1 2 3\n0.05 1 2 3\n")
    with pytest.raises(AeroderivError, match="u.asc: 4 columns"):
        O.unstable_data(bad)
    csv = tmp_path / "u.csv"
    csv.write_text("t,w,q,de\n0,0,0,0\n0.05,0,0,0\n")
    with pytest.raises(AeroderivError, match="u.csv: missing channel.*az"):
        O.unstable_data(csv)
    with pytest.raises(AeroderivError, match="not a measured output"):
        O.decoupled(O.stall_kirchhoff_lag())
