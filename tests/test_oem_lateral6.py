"""lateral_6dof: Table 2's lateral derivatives recovered by output error from the simulated twin."""

import numpy as np
import pytest

from aeroderiv_jax import AeroderivError
from aeroderiv_jax import oem as O
from aeroderiv_jax.sim import manoeuvres_by_name, simulate_flight
from aeroderiv_jax.train import Status


@pytest.fixture(scope="module")
def twin():
    """The noise-free ATTAS twin, bank-to-bank and rudder doublet (2 segments, 30 s each)."""
    return simulate_flight(noise=None, manoeuvres=manoeuvres_by_name(["ail", "rud"]))


@pytest.mark.slow
def test_sensitivities_equal_central_differences(twin):
    m = O.lateral_6dof()
    short = twin.select(np.r_[140:220, 751 + 150:751 + 230])
    d = O.lateral_6dof_data(short)
    assert len(d.z) == 2
    values = {k: v * 1.1 for k, v in m.start.items() if k in m.free}
    y, S, names = O.output_sensitivities(m, d, values)
    assert names == m.free and np.all(np.isfinite(S))
    eps = np.finfo(float).eps
    for j, n in enumerate(names):
        h = eps ** (1 / 3) * max(abs(values[n]), 1.0)
        fd = (O.simulate_outputs(m, d, {**values, n: values[n] + h})
              - O.simulate_outputs(m, d, {**values, n: values[n] - h})) / (2 * h)
        scale = np.max(np.abs(S[:, :, j]))
        assert scale > 0, n
        assert np.max(np.abs(fd - S[:, :, j])) <= 1e-6 * scale, n


@pytest.mark.slow
def test_twin_lateral_derivatives_recovered(twin):
    """From 30% off every start value: within 0.05% of the truth for |value| >= 0.04, within
    0.1% (of the value) for the smaller ones (CY_0, CY_da, Cl_0, Cn_0, Cn_da)."""
    m = O.lateral_6dof()
    truth = twin.meta["truth"]
    r = O.oem(m, O.lateral_6dof_data(twin), start={k: 1.3 * truth[k] for k in m.free})
    assert r.status == Status.CONVERGED, r.message
    for k in m.free:
        rel = abs(r.estimates[k] / truth[k] - 1)
        assert rel <= (5e-4 if abs(truth[k]) >= 0.04 else 1e-3), (k, r.estimates[k], truth[k])


def test_missing_channel_named(twin):
    bad = twin.select(slice(0, 50))
    del bad.channels["ay"]
    with pytest.raises(AeroderivError, match="lateral_6dof needs channel.*ay"):
        O.lateral_6dof_data(bad)
