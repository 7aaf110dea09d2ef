"""The finite-difference NumPy port (benchmarks/peers/oem_fd.py) reaches the estimates of the
jacfwd output-error fit: the same cost, the same minimum."""

import numpy as np
import pytest

from aeroderiv_jax import oem as O
from benchmarks.peers.oem_fd import TC01_NAMES, oem_fd, simulate


@pytest.mark.slow
def test_peer_equals_ours_on_a_short_tc01_segment(attas_path):
    d = O.tc01_data(attas_path / "fAttasAilRud1.asc")
    d = O.oem_data([d.z[0][:120]], [d.u[0][:120]], d.dt, [d.x0[0]])
    m = O.lateral()
    th = np.array([m.start[n] for n in TC01_NAMES])
    ours_y = O.simulate_outputs(m, d)
    assert np.allclose(simulate(th, d.x0[0], d.u[0], d.dt), ours_y, rtol=1e-12, atol=1e-14)
    ours = O.oem(m, d, max_iter=4)
    peer = oem_fd(d, max_iter=4)
    assert peer.iterations == ours.iterations
    est = np.array([ours.estimates[n] for n in TC01_NAMES])
    crb = np.array([ours.crb[n] for n in TC01_NAMES])
    assert np.all(np.abs(peer.theta - est) <= 1e-3 * crb + 1e-6 * np.abs(est))
    assert abs(peer.det_R / ours.det_R - 1) < 1e-4
