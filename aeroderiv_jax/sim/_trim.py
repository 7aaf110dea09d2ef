"""Trim: the steady straight flight that the manoeuvres start from.

For a given airspeed V, density rho and flight-path angle gamma (0: level), Newton's method (JAX
Jacobian) solves the seven equations

    du/dt = dv/dt = dw/dt = dp/dt = dq/dt = dr/dt = 0,   dz/dt = -V sin(gamma)

with p = q = r = 0 for seven unknowns: alpha, theta, de, the total thrust T (split equally
between the two engines) and the lateral trim da, dr plus either the bank angle phi (``lateral=
"bank"``, beta held at ``beta``, default 0: straight flight without sideslip, a small bank
balancing the side force of CY_0) or the sideslip beta (``lateral="sideslip"``, phi held at
``phi``, default 0: wings level, a small sideslip balancing it). With the ATTAS constants
(CY_0, Cl_0, Cn_0 nonzero) either way needs da, dr and a fraction of a degree of bank or
sideslip.
"""

from __future__ import annotations

from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .._errors import AeroderivError
from ._aero import _as_pytree, aero_state_count, aero_steady_states
from ._eom import G0, aircraft_params, state_derivative

__all__ = ["TrimResult", "trim", "LATERAL_TRIMS"]

LATERAL_TRIMS = ("bank", "sideslip")


class TrimResult(NamedTuple):
    """A trimmed flight condition; ``state`` (12,), ``controls`` (da, de, dr), ``thrust`` (l, r)."""

    V: float
    rho: float
    gamma: float
    alpha: float
    beta: float
    theta: float
    phi: float
    da: float
    de: float
    dr: float
    thrust_total: float
    state: np.ndarray
    controls: np.ndarray
    thrust: np.ndarray
    residual: np.ndarray  # the seven trim equations at the solution
    iterations: int

    def to_dict(self) -> dict:
        d = self._asdict()
        for k in ("state", "controls", "thrust", "residual"):
            d[k] = [float(v) for v in np.asarray(d[k])]
        return d


def _unpack(z, V, beta_fixed, phi_fixed, psi, lateral):
    alpha, theta, de, T, da, dr, lat = (z[i] for i in range(7))
    if lateral == "bank":
        beta, phi = beta_fixed, lat
    else:
        beta, phi = lat, phi_fixed
    zero = jnp.zeros_like(alpha)
    state = jnp.stack([
        V * jnp.cos(alpha) * jnp.cos(beta), V * jnp.sin(beta) + zero,
        V * jnp.sin(alpha) * jnp.cos(beta), zero, zero, zero, phi + zero, theta, psi + zero,
        zero, zero, zero,
    ])
    controls = jnp.stack([da, de, dr])
    thrust = jnp.stack([T / 2, T / 2])
    return state, controls, thrust, beta, phi


@partial(jax.jit, static_argnames=("lateral",))
def _residual_and_jacobian(acp, aero, z, V, rho, gamma, beta, phi, psi, g, lateral):
    def residual(z):
        state, controls, thrust, _, _ = _unpack(z, V, beta, phi, psi, lateral)
        if aero_state_count(aero):  # a lagging separation: its steady point at the trim alpha
            state = jnp.concatenate([state, aero_steady_states(aero, z[0])])
        # steady flight: the separation (if any) reads alphadot = 0
        xdot = state_derivative(acp, aero, state, controls, thrust, rho, g, alphadot=0.0)
        return jnp.concatenate([xdot[:6], (xdot[11] + V * jnp.sin(gamma))[None]])

    return residual(z), jax.jacfwd(residual)(z)


def _newton(acp, aero, z, args, lateral):
    r, J = (np.asarray(a) for a in _residual_and_jacobian(acp, aero, z, *args, lateral=lateral))
    try:
        return z - np.linalg.solve(J, r), r
    except np.linalg.LinAlgError:
        return np.full_like(z, np.nan), r


def trim(aircraft, aero, V: float = 130.5, rho: float = 0.730, *, gamma: float = 0.0,
         lateral: str = "bank", beta: float = 0.0, phi: float = 0.0, psi: float = 0.0,
         g: float = G0, max_iter: int = 50) -> TrimResult:
    """Steady straight flight at airspeed ``V`` (m/s) and density ``rho`` (kg/m^3).

    ``gamma`` is the flight-path angle (rad, 0: level); ``lateral`` picks the free lateral
    variable ("bank": solve phi at the given beta; "sideslip": solve beta at the given phi).
    Raises :class:`AeroderivError` when Newton's method does not converge.
    """
    if lateral not in LATERAL_TRIMS:
        raise AeroderivError(f"trim: lateral={lateral!r} must be one of {', '.join(LATERAL_TRIMS)}")
    for name, val in (("V", V), ("rho", rho)):
        if not (np.isfinite(val) and val > 0):
            raise AeroderivError(f"trim: {name} must be a positive number, got {val!r}")
    acp = aircraft_params(aircraft)
    aero = _as_pytree(aero)
    mg = float(acp.mass) * g
    dtype = jnp.asarray(0.0, dtype=float).dtype  # float64 when x64 is on, else float32
    z = np.asarray([0.05, 0.05 + gamma, 0.0, 0.1 * mg, 0.0, 0.0, 0.0], dtype=dtype)
    eps = float(np.finfo(dtype).eps)
    args = (float(V), float(rho), float(gamma), float(beta), float(phi), float(psi), float(g))
    it = 0
    converged = False
    for it in range(1, max_iter + 1):
        z_new, _ = _newton(acp, aero, z, args, lateral)
        if not np.all(np.isfinite(z_new)):
            break
        step = np.abs(z_new - z)
        z = z_new.astype(dtype)
        # converged when the Newton step is at rounding level (relative, thrust in N)
        if np.all(step <= 64 * eps * np.maximum(np.abs(z), 1.0)):
            converged = True
            break
    res = np.asarray(_residual_and_jacobian(acp, aero, z, *args, lateral=lateral)[0])
    if not converged or not np.all(np.isfinite(res)):
        raise AeroderivError(
            f"trim: no steady flight found at V={V} m/s, rho={rho} kg/m^3 after {it} Newton steps"
        )
    state, controls, thrust, b, ph = _unpack(jnp.asarray(z), float(V), float(beta), float(phi),
                                             float(psi), lateral)
    zf = [float(v) for v in np.asarray(z)]
    return TrimResult(
        V=float(V), rho=float(rho), gamma=float(gamma), alpha=zf[0], beta=float(b),
        theta=zf[1], phi=float(ph), da=zf[4], de=zf[2], dr=zf[5], thrust_total=zf[3],
        state=np.asarray(state), controls=np.asarray(controls), thrust=np.asarray(thrust),
        residual=res, iterations=it,
    )
