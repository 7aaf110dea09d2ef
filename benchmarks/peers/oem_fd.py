"""The output-error method as a port of FVSysID or SIDPAC does it: NumPy, finite differences.

* model: FVSysID TC01 (ATTAS lateral-directional, :func:`aeroderiv_jax.oem.lateral`) written
  in NumPy, states p, r, inputs da, dr, beta, outputs pdot, rdot, ay, p, r;
* integration: classical RK4 over each sample interval, a Python loop over the samples, inputs
  interpolated linearly (u_k, the mean of u_k and u_{k+1} at mid-step, u_{k+1} at the end);
* sensitivities: forward differences, dy/dtheta_j = (y(theta + h_j e_j) - y(theta)) / h_j with
  h_j = 1e-6 theta_j (1e-6 where theta_j = 0): n_p + 1 simulations per iteration;
* Gauss-Newton with relaxation on det R (diagonal R re-estimated each iteration), a step that
  raises det R halved (at most 10 times), converged when |det R_new - det R_old| / det R_new
  < 1e-4, at most 50 iterations.

Nothing here imports JAX: it is the reference the project's jacfwd version is timed against.
"""

from __future__ import annotations

import time
from typing import NamedTuple

import numpy as np

__all__ = ["TC01_NAMES", "TC01_START", "tc01_state", "tc01_output", "simulate", "oem_fd",
           "FdResult"]

TC01_NAMES = ("L_p", "L_r", "L_da", "L_dr", "L_beta", "N_p", "N_r", "N_da", "N_dr", "N_beta",
              "Y_p", "Y_r", "Y_da", "Y_dr", "Y_beta",
              "bx_p", "bx_r", "by_pdot", "by_rdot", "by_ay", "by_p", "by_r")
TC01_START = np.array([-3.53744, 0.475534, -4.93279, 0.73334, -4.34076, -0.086939, -0.169526,
                       -0.192049, -0.74855, 1.55155, 0.0364, 2.130, 0.740, 2.279, -5.193]
                      + [0.02] * 7)


def _lin(c, p, r, u):
    return c[0] * p + c[1] * r + c[2] * u[0] + c[3] * u[1] + c[4] * u[2]


def tc01_state(x, u, th):
    p, r = x
    return np.array([_lin(th[0:5], p, r, u) + th[15], _lin(th[5:10], p, r, u) + th[16]])


def tc01_output(x, u, th):
    p, r = x
    return np.array([_lin(th[0:5], p, r, u) + th[17], _lin(th[5:10], p, r, u) + th[18],
                     _lin(th[10:15], p, r, u) + th[19], p + th[20], r + th[21]])


def simulate(th, x0, u, dt, state=tc01_state, output=tc01_output):
    """Outputs (N, ny): y_k = g(x_k, u_k), x_{k+1} = RK4 over [t_k, t_k+1], inputs linear."""
    n = u.shape[0]
    x = np.array(x0, float)
    ys = []
    for k in range(n):
        uk = u[k]
        ys.append(output(x, uk, th))
        if k == n - 1:
            break
        un = u[k + 1]
        um = 0.5 * (uk + un)
        k1 = state(x, uk, th)
        k2 = state(x + 0.5 * dt * k1, um, th)
        k3 = state(x + 0.5 * dt * k2, um, th)
        k4 = state(x + dt * k3, un, th)
        x = x + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    return np.array(ys)


class FdResult(NamedTuple):
    theta: np.ndarray
    crb: np.ndarray
    det_R: float
    iterations: int
    cost_history: list
    converged: bool
    seconds_per_iteration: float
    seconds: float


def _simulate_all(th, data, state, output):
    return np.concatenate([simulate(th, x0, u, data.dt, state, output)
                           for x0, u in zip(data.x0, data.u)])


def oem_fd(data, theta0=TC01_START, *, state=tc01_state, output=tc01_output, max_iter=50,
           tol=1e-4, max_halvings=10, rel_step=1e-6) -> FdResult:
    """Gauss-Newton on det R with forward-difference sensitivities (module docstring).

    ``data``: an object with z, u, x0 (sequences per segment) and dt, like OemData.
    """
    t0 = time.perf_counter()
    z = np.concatenate(data.z)
    N = z.shape[0]
    th = np.array(theta0, float)

    def covariance(v):
        return np.diag(np.diag(v.T @ v / N))

    def linearise(th):
        y = _simulate_all(th, data, state, output)
        S = np.empty(y.shape + (th.size,))
        for j in range(th.size):
            h = rel_step * th[j] if th[j] != 0 else rel_step
            tp = th.copy()
            tp[j] += h
            S[:, :, j] = (_simulate_all(tp, data, state, output) - y) / h
        return y, S

    y, S = linearise(th)
    R = covariance(z - y)
    J = float(np.linalg.det(R))
    history, it, converged = [J], 0, False
    while it < max_iter:
        v = z - y
        Rinv = np.diag(1.0 / np.diag(R))
        F = np.einsum("kip,ij,kjq->pq", S, Rinv, S)
        G = np.einsum("kip,ij,kj->p", S, Rinv, v)
        delta = np.linalg.solve(F, G)
        for _ in range(max_halvings + 1):
            trial = th + delta
            Jt = float(np.linalg.det(covariance(z - _simulate_all(trial, data, state, output))))
            if np.isfinite(Jt) and Jt <= J:
                break
            delta = 0.5 * delta
        else:
            break
        it += 1
        th = trial
        y, S = linearise(th)
        R = covariance(z - y)
        rel = abs(Jt - J) / Jt
        J = float(np.linalg.det(R))
        history.append(J)
        if rel < tol:
            converged = True
            break
    Rinv = np.diag(1.0 / np.diag(R))
    F = np.einsum("kip,ij,kjq->pq", S, Rinv, S)
    crb = np.sqrt(np.diag(np.linalg.inv(F)))
    seconds = time.perf_counter() - t0
    return FdResult(th, crb, J, it, history, converged, seconds / max(it, 1), seconds)
