"""The output-error method's scatter on the ATTAS twin: ``benchmarks/oem_twin.py`` in small.

The benchmark (12 draws) measures the OEM's bias and its scatter against its Cramer-Rao bound,
beside the EEM's and the PDM's scatter. Here, with 3 draws: the machinery, and that the OEM's
mean lies within what 3 draws allow of the truth where the bound's assumption holds (the
noise on the outputs only: the model driven by the twin's true inputs). With the measured
inputs their noise drives the model too, a disturbance the output-error bound does not know
(the benchmark shows the scatter then exceeds the bound); the bound cannot give a tolerance
there, so that case is checked for the machinery only. The OEM fits the accelerometer's signal
where it sits (``lateral_6dof(ay="sensor")``); fitted at the CG, as the coefficient chain carries
it with rates differentiated from the gyros, CY_p's mean was +1.0% off the truth.
"""

import numpy as np
import pytest

from benchmarks.oem_twin import BIAS_AIM_PCT, summarise


def test_summary_statistics():
    """Mean, bias, its standard error, scatter (ddof 1) and scatter / mean CRB, per column."""
    truth = np.array([2.0, -0.5])
    est = np.array([[2.02, -0.49], [1.98, -0.52], [2.06, -0.50]])
    crb = np.array([[0.02, 0.01], [0.04, 0.01], [0.03, 0.01]])
    s = summarise(est, crb, truth, crb_colored=2 * crb)
    sd = est.std(0, ddof=1)
    np.testing.assert_allclose(s["mean"], [2.02, -0.5033333333333333], rtol=1e-14)
    np.testing.assert_allclose(s["bias_pct"], 100 * (est.mean(0) / truth - 1), rtol=1e-12)
    np.testing.assert_allclose(s["scatter_pct"], 100 * sd / np.abs(truth), rtol=1e-12)
    np.testing.assert_allclose(s["bias_se_pct"], 100 * sd / np.sqrt(3) / np.abs(truth), rtol=1e-12)
    np.testing.assert_allclose(s["scatter_over_crb"], sd / np.array([0.03, 0.01]), rtol=1e-12)
    np.testing.assert_allclose(s["scatter_over_crb_colored"], 0.5 * np.asarray(s["scatter_over_crb"]),
                               rtol=1e-12)


@pytest.fixture(scope="module")
def small_run():
    from benchmarks.oem_twin import run

    return run(draws=3, pdm=False, log=lambda s: None)


@pytest.mark.slow
def test_oem_twin_machinery(small_run):
    r = small_run
    keys = r["keys"]
    assert len(keys) == 13 and r["draws"] == 3
    assert r["oem_status"] == ["CONVERGED"] * 3 and all(r["oem_success"])
    assert r["oem_true_inputs_status"] == ["CONVERGED"] * 3
    for part in ("oem", "oem_true_inputs"):
        for f in ("mean", "bias_pct", "scatter_pct", "crb_pct", "scatter_over_crb", "crb_colored_pct"):
            v = np.asarray(r[part][f])
            assert v.shape == (13,) and np.all(np.isfinite(v)), (part, f)
        assert np.all(np.asarray(r[part]["scatter_pct"]) > 0)
        assert np.all(np.asarray(r[part]["crb_pct"]) > 0)
    si, so = r["oem_input_noise"], r["oem"]
    assert np.all(np.isfinite(si["crb_pct"])) and len(si["crb_pct"]) == 13
    assert np.all(np.asarray(si["crb_pct"]) > np.asarray(so["crb_pct"]))  # the inputs' noise adds
    assert si["scatter_pct"] == so["scatter_pct"]  # the same estimates
    assert set(r["others_scatter_pct"]) == {"EEM paper", "EEM matched"}
    assert all(len(v) == 13 and np.all(np.asarray(v) > 0) for v in r["others_scatter_pct"].values())
    # the noise-free flight: the OEM on the measured-states data within the benchmark's aim (0.3%)
    assert np.max(np.abs(r["noise_free_oem_error_pct"])) < BIAS_AIM_PCT, r["noise_free_oem_error_pct"]


def _mean_off_truth(r):
    """(key, bias %, tolerance %) of each derivative whose 3-draw mean (true inputs, measured
    outputs) lies outside z CRB / sqrt(3): if the bound holds the mean is unbiased with standard
    deviation CRB / sqrt(3); z is the two-sided normal quantile of a 1% family-wise Bonferroni
    share over the 13 at once."""
    from scipy.stats import norm

    s = r["oem_true_inputs"]
    z = norm.ppf(1 - 0.01 / (2 * len(r["keys"])))
    tol = z * np.asarray(s["crb_pct"]) / np.sqrt(r["draws"])
    return [(k, b, t) for k, b, t in zip(r["keys"], np.asarray(s["bias_pct"]), tol) if abs(b) > t]


@pytest.mark.slow
def test_oem_mean_within_what_three_draws_allow(small_run):
    """Every derivative within what 3 draws allow of the truth, CY_p included: ay is fitted at
    the accelerometer with the model's own angular accelerations (at the CG, with the chain's
    differentiated ones, CY_p was +1.23 +- 0.20% off over 12 draws)."""
    bad = _mean_off_truth(small_run)
    assert not bad, bad
