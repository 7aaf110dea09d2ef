"""The output-error method against FVSysID's published test cases (TC01, TC04) and known truths."""

import numpy as np
import pytest

from aeroderiv_jax import AeroderivError
from aeroderiv_jax import oem as O
from aeroderiv_jax.train import Status

# FVSysID's results: name -> (estimate, Cramer-Rao bound)
TC01 = {
    "L_p": (-2.04864, 4.80e-3), "L_r": (1.07864, 1.22e-2), "L_da": (-6.28589, 1.16e-2),
    "L_dr": (1.17042, 3.06e-2), "L_beta": (-3.75435, 2.01e-2), "N_p": (-0.174317, 1.77e-3),
    "N_r": (-0.467205, 4.59e-3), "N_da": (-0.367443, 4.27e-3), "N_dr": (-1.69576, 1.13e-2),
    "N_beta": (2.99233, 8.06e-3), "Y_p": (0.716966, 1.98e-2), "Y_r": (3.89076, 5.47e-2),
    "Y_da": (1.45341, 4.49e-2), "Y_dr": (5.77370, 1.36e-1), "Y_beta": (-27.0840, 8.77e-2),
}
TC04 = {
    "CD_0": (0.117758, 3.23e-3), "CD_V": (-0.0517459, 2.80e-3), "CD_alpha": (0.234846, 6.39e-3),
    "CL_0": (-0.204711, 1.96e-2), "CL_V": (0.363549, 1.73e-2), "CL_alpha": (3.21232, 3.94e-2),
    "Cm_0": (0.134413, 5.12e-3), "Cm_V": (-0.0139045, 4.73e-3), "Cm_alpha": (-1.00241, 8.67e-3),
    "Cm_q": (-27.0570, 0.681), "Cm_de": (-1.43707, 1.74e-2),
}


def _compare(res, ref):
    for name, (value, crb) in ref.items():
        tol = max(2e-3 * abs(value), 0.1 * crb)
        assert abs(res.estimates[name] - value) <= tol, (name, res.estimates[name], value)
        assert abs(res.crb[name] / crb - 1.0) <= 0.05, (name, res.crb[name], crb)


@pytest.mark.slow
def test_tc01_lateral_matches_fvsysid(attas_path):
    res = O.oem(O.lateral(), O.tc01_data(attas_path / "fAttasAilRud1.asc"))
    assert res.status == Status.CONVERGED and res.iterations == 6
    assert res.det_R == pytest.approx(9.1702e-20, rel=1e-4)
    _compare(res, TC01)
    assert res.estimates["bx_p"] == pytest.approx(-6.718e-3, rel=2e-3)
    assert res.estimates["bx_r"] == pytest.approx(3.109e-2, rel=2e-3)
    assert np.allclose(res.R, np.diag(np.diag(res.R)))  # FVSysID's diagonal R
    assert res.cost_history[-1] == pytest.approx(res.det_R)
    assert all(b <= a * (1 + 1e-12) for a, b in zip(res.cost_history, res.cost_history[1:]))


@pytest.mark.slow
def test_tc04_hfb320_matches_fvsysid(attas_path):
    res = O.oem(O.hfb320_longitudinal(), O.tc04_data(attas_path / "hfb320_1_10.asc"),
                colored=True)
    assert res.status == Status.CONVERGED and res.iterations == 5
    assert res.det_R == pytest.approx(3.0161e-24, rel=1e-4)
    _compare(res, TC04)
    pairs = {frozenset(p[:2]): p[2] for p in res.high_correlations}
    assert set(pairs) == {frozenset(p) for p in
                          (("CD_V", "CD_0"), ("CL_V", "CL_0"), ("Cm_V", "Cm_0"))}
    # FVSysID lists |r| 0.98, 0.98, 0.99; the sign is negative (CX_0 + CX_V V/V0, V/V0 ~ 1)
    for (a, b), r in zip((("CD_V", "CD_0"), ("CL_V", "CL_0"), ("Cm_V", "Cm_0")),
                         (0.98, 0.98, 0.99)):
        assert abs(pairs[frozenset((a, b))]) == pytest.approx(r, abs=0.006)
    # coloured residuals: bounds grow (the residuals of real flight data are not white)
    col = np.array([res.crb_colored[n] for n in res.names])
    white = np.array([res.crb[n] for n in res.names])
    assert np.all(np.isfinite(col)) and np.median(col / white) > 1.0
    assert res.rstd["Cm_q"] == pytest.approx(100 * res.crb["Cm_q"] / abs(res.estimates["Cm_q"]))
    assert res.colored_method == "morelli" and res.max_lag is None
    # the EEM's estimator with a Bartlett window cut at lag 0 keeps R_vv(0) alone: with R
    # estimated in full (not diagonal) R_vv(0) = R at the estimates, the middle matrix is the
    # information matrix itself, and the bounds are the white ones
    data = O.tc04_data(attas_path / "hfb320_1_10.asc")
    full = O.oem(O.hfb320_longitudinal(), data, diagonal_R=False, colored="newey-west", max_lag=0)
    assert full.colored_method == "newey-west" and full.max_lag == 0
    for n in full.names:
        assert full.crb_colored[n] == pytest.approx(full.crb[n], rel=1e-6), n
    with pytest.raises(AeroderivError, match="max_lag"):
        O.oem(O.hfb320_longitudinal(), O.tc04_data(attas_path / "hfb320_1_10.asc"),
              colored="newey-west")


@pytest.mark.slow
def test_input_hold_is_not_fvsysids_convention(attas_path):
    """Holding u_k over the step fits TC04 differently: FVSysID interpolates the input."""
    res = O.oem(O.hfb320_longitudinal(), O.tc04_data(attas_path / "hfb320_1_10.asc"),
                inputs="hold")
    assert res.status == Status.CONVERGED
    assert abs(res.det_R / 3.0161e-24 - 1) > 0.02
    assert abs(res.estimates["Cm_q"] / TC04["Cm_q"][0] - 1) > 0.05


def test_bad_input_names_the_culprit():
    m = O.short_period()
    d = O.oem_data(np.zeros((10, 3)), np.zeros((10, 1)), 0.04, np.zeros(2))
    with pytest.raises(AeroderivError, match="z has 3 columns"):
        O.oem(m, d)
    with pytest.raises(AeroderivError, match="unknown parameters"):
        m.replace(start={"Z_nope": 1.0})
    with pytest.raises(AeroderivError, match="inputs="):
        O.oem(m, O.oem_data(np.zeros((10, 2)), np.zeros((10, 1)), 0.04, np.zeros(2)),
              inputs="spline")
    with pytest.raises(AeroderivError, match="file not found"):
        O.tc01_data("no_such_record.asc")


@pytest.mark.slow
def test_tc03_two_segments_from_mat_records(attas_path):
    """Two manoeuvres (aileron, rudder) in one fit, each from its first measured p, r."""
    d = O.tc03_data([attas_path / "fAttasAil1.mat", attas_path / "fAttasRud1.mat"])
    assert len(d.z) == 2 and np.allclose(d.x0[1], d.z[1][0])
    res = O.oem(O.lateral_pr(), d)
    assert res.status == Status.CONVERGED and len(res.residuals) == 2
    # the same airframe as TC01: roll damping and the rudder's yaw moment agree within 5 CRB
    for name in ("L_p", "N_dr", "N_beta"):
        assert abs(res.estimates[name] - TC01[name][0]) < 0.05 * abs(TC01[name][0]), name
