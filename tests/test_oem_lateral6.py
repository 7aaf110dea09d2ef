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
@pytest.mark.parametrize("ay", ["cg", "sensor"])
def test_twin_lateral_derivatives_recovered(twin, ay):
    """From 30% off every start value: within 0.05% of the truth for |value| >= 0.04, within
    0.1% (of the value) for the smaller ones (CY_0, CY_da, Cl_0, Cn_0, Cn_da); ay fitted at the
    CG or where the simulator's accelerometer sits (its signal ay_acc)."""
    m = O.lateral_6dof(ay=ay)
    assert m.outputs[-1] == ("ay" if ay == "cg" else "ay_acc")
    truth = twin.meta["truth"]
    r = O.oem(m, O.lateral_6dof_data(twin, ay=ay), start={k: 1.3 * truth[k] for k in m.free})
    assert r.status == Status.CONVERGED, r.message
    for k in m.free:
        rel = abs(r.estimates[k] / truth[k] - 1)
        assert rel <= (5e-4 if abs(truth[k]) >= 0.04 else 1e-3), (k, r.estimates[k], truth[k])


def test_missing_channel_named(twin):
    bad = twin.select(slice(0, 50))
    del bad.channels["ay"]
    with pytest.raises(AeroderivError, match="lateral_6dof needs channel.*ay"):
        O.lateral_6dof_data(bad)


def test_ay_at_the_accelerometer_is_the_cg_value_carried_by_the_lever_arm():
    """ay_acc of lateral_6dof(ay="sensor") carried back to the CG by the coefficient chain's NumPy
    transfer (flight._coefficients.accel_to_cg, with the model's own pdot and rdot) is the CG
    model's ay, at random states and inputs."""
    from aeroderiv_jax.aircraft import ATTAS
    from aeroderiv_jax.flight._coefficients import accel_to_cg

    cg, sensor = O.lateral_6dof(ay="cg"), O.lateral_6dof(ay="sensor")
    th = {k: v * 1.2 for k, v in cg.start.items()}
    rng = np.random.default_rng(3)
    for _ in range(5):
        x = rng.normal(size=4) * [0.05, 0.3, 0.2, 0.3]
        u = np.array([0.02, -0.03, 100.0, 0.08, 0.05, 0.1, 6000.0, 0.5, -1.0, 3e4, 500.0])
        u[[0, 1, 3, 4, 5, 7, 8]] += rng.normal(size=7) * 0.05
        ay_cg = float(cg.output(x, u, th)[4])
        ay_s = float(sensor.output(x, u, th)[4])
        pdot, rdot = (float(v) for v in np.asarray(sensor.state(x, u, th))[1:3])
        omega = np.array([[x[1], u[5], x[2]]])
        omega_dot = np.array([[pdot, 0.7, rdot]])  # qdot does not enter the y component
        back = accel_to_cg(np.array([[0.3, ay_s, -1.0]]), omega, omega_dot, ATTAS.accelerometer)
        assert abs(ay_s - ay_cg) > 1e-4  # the lever arm matters at these rates
        np.testing.assert_allclose(back[0, 1], ay_cg, rtol=0, atol=1e-12 * max(1.0, abs(ay_cg)))
    for bad in ("CG", "acc"):
        with pytest.raises(AeroderivError, match="ay must be 'cg' or 'sensor'"):
            O.lateral_6dof(ay=bad)
        with pytest.raises(AeroderivError, match="ay must be 'cg' or 'sensor'"):
            O.lateral_6dof_data(twin_small(), ay=bad)


def twin_small():
    return simulate_flight(noise=None, manoeuvres=manoeuvres_by_name(["ail"])).select(slice(0, 40))


def test_missing_accelerometer_channel_named(twin):
    bad = twin.select(slice(0, 50))
    del bad.channels["ay_acc"]
    with pytest.raises(AeroderivError, match="lateral_6dof needs channel.*ay_acc"):
        O.lateral_6dof_data(bad, ay="sensor")
