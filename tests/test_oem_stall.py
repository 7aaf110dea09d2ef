"""Kirchhoff's stall model by output error on the ATTAS quasi-steady stall (FVSysID TC27):
the algebraic model against FVSysID's estimates, its exact sensitivities against finite
differences, the lag model and the likelihood-ratio test."""

import numpy as np
import pytest

from aeroderiv_jax import AeroderivError
from aeroderiv_jax import oem as O
from aeroderiv_jax.train import Status

# FVSysID on fAttas_qst01 alone: name -> (estimate, CRB); 7 iterations, det R 1.113058e-11
TC27 = {
    "CD_0": (0.0444644, 5.22e-4), "e": (0.852055, 9.24e-3), "CL_0": (0.177237, 3.79e-3),
    "CL_alpha": (3.26002, 4.78e-2), "CL_Ma": (8.68789, 0.247), "Cm_0": (0.0415664, 2.14e-3),
    "Cm_alpha": (-0.121734, 1.37e-2), "Cm_q": (-5.25557, 0.375), "Cm_de": (-0.286710, 1.97e-2),
    "a1": (25.8644, 1.32), "alpha_star": (0.302020, 1.66e-3), "tau2": (19.7919, 0.422),
    "CD_X": (0.104779, 5.12e-3), "Cm_X": (-0.142092, 8.63e-3),
}

_CACHE = {}


@pytest.fixture(scope="module")
def qst01(attas_path):
    p = attas_path / "fAttas_qst01.asc"
    if not p.is_file():
        pytest.skip(f"{p} not found")
    return p


def _static(qst01):
    if "static" not in _CACHE:
        _CACHE["static"] = O.oem(O.stall_kirchhoff(), O.stall_data_from_record(qst01))
    return _CACHE["static"]


@pytest.mark.slow
@pytest.mark.real_data
def test_tc27_kirchhoff_matches_fvsysid(qst01):
    res = _static(qst01)
    assert res.status == Status.CONVERGED and res.iterations == 7 and res.success
    assert res.det_R == pytest.approx(1.113058e-11, rel=1e-4)
    for name, (value, crb) in TC27.items():
        assert abs(res.estimates[name] - value) <= 2 * crb, (name, res.estimates[name], value)
        assert res.crb[name] == pytest.approx(crb, rel=0.2), (name, res.crb[name], crb)
    pairs = {frozenset(p[:2]): p[2] for p in res.high_correlations}
    assert set(pairs) == {frozenset(p) for p in
                          (("e", "CD_0"), ("CL_Ma", "CL_alpha"), ("Cm_alpha", "Cm_0"))}
    for (a, b), r in (((("e", "CD_0")), 0.93), (("CL_Ma", "CL_alpha"), -0.94),
                      (("Cm_alpha", "Cm_0"), -0.99)):
        assert pairs[frozenset((a, b))] == pytest.approx(r, abs=0.006)
    assert res.eigenvalues == () and res.stable is None  # no states


@pytest.mark.slow
@pytest.mark.real_data
def test_algebraic_sensitivities_match_finite_differences(qst01):
    """The exact sensitivities of the state-free model against central differences (truncation
    1e-6 relative, plus the differences' rounding error)."""
    data = O.stall_data_from_record(qst01)
    model = O.stall_kirchhoff()
    values = {k: v for k, (v, _) in TC27.items()}
    y, S, names = O.output_sensitivities(model, data, values)
    for j, n in enumerate(names):
        h = 1e-6 * max(abs(values[n]), 1e-3)
        yp = O.simulate_outputs(model, data, values | {n: values[n] + h})
        ym = O.simulate_outputs(model, data, values | {n: values[n] - h})
        fd = (yp - ym) / (2 * h)
        rounding = 10 * np.finfo(float).eps * np.max(np.abs(y)) / h
        assert np.max(np.abs(S[:, :, j] - fd)) <= 1e-6 * np.max(np.abs(fd)) + rounding, n


@pytest.mark.slow
@pytest.mark.real_data
def test_lag_model_and_likelihood_ratio(qst01):
    """The lag of the separation point (a state, integrated) lowers det R; the LR statistic is
    N ln(det R_static / det R_lag) with one degree of freedom."""
    static = _static(qst01)
    start = {k: static.estimates[k] for k in static.names}
    lag = O.oem(O.stall_kirchhoff_lag(start=start), O.stall_data_from_record(qst01, states=1))
    assert lag.status == Status.CONVERGED and lag.success and lag.stable is True
    assert lag.det_R < 0.7 * static.det_R
    assert 0 < lag.estimates["tau1"] and lag.rstd["tau1"] < 10
    lr = O.likelihood_ratio(static, lag)
    assert lr["dof"] == 1 and lr["samples"] == 3001
    assert lr["statistic"] == pytest.approx(3001 * np.log(static.det_R / lag.det_R), rel=1e-12)
    assert lr["p_value"] < 1e-10
    with pytest.raises(AeroderivError, match="more free parameters"):
        O.likelihood_ratio(lag, static)


def test_stall_data_names_missing_channels():
    from aeroderiv_jax.flight import FlightData

    t = 0.04 * np.arange(20)
    fl = FlightData(t, {"alpha": np.full(20, 0.1), "V": np.full(20, 90.0), "q": np.zeros(20),
                        "de": np.zeros(20), "CD": np.zeros(20), "CL": np.zeros(20)}, (0,), {},
                    name="f.csv")
    with pytest.raises(AeroderivError, match="f.csv: stall_kirchhoff needs channel.*Cm.*mach"):
        O.stall_data(fl)
