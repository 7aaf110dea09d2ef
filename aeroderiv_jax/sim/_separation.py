"""Kirchhoff flow separation: a hidden dynamic effect of the simulator (a separation state).

The separation point X (1: attached flow, 0: fully separated) follows the angle of attack with
a hysteresis on the down-stroke and, optionally, a first-order lag:

    X0(a) = 1/2 [1 - tanh(a1 (a - alpha_star))]
    a = alpha - tau2 alphadot    when alphadot < 0 (down-stroke),   a = alpha otherwise
    X = X0(a)                                  (tau1 = 0: quasi-steady, no state)
    tau1 dX/dt + X = X0(a)                     (tau1 > 0: X is a state of the equations of motion)

``alpha_star`` (rad) is the stall angle, ``a1`` (1/rad) the steepness, ``tau2`` and ``tau1``
are times in seconds (FVSysID's stall model, :mod:`aeroderiv_jax.oem._stall`, writes them in
units of cbar/V; here seconds, the unit of the discovery report). The separation acts on the
coefficients it is given, each with its amplitude A:

    CL += A_CL alpha [((1 + sqrt X)/2)^2 - 1]     Kirchhoff's lift factor (A_CL = CL_alpha:
                                                  the attached-flow slope, pure Kirchhoff)
    Cm += A_Cm (1 - X)                            (FVSysID's Cm_X)
    CD += A_CD (1 - X)                            (FVSysID's CD_X)

alphadot is the true rate of the angle of attack, d/dt atan2(w, u), from the equations of motion
(:mod:`._eom`): with tau1 = 0 the lift depends on alphadot and alphadot on the lift, and the
simulator solves that scalar equation at every evaluation (it has one root: the lift loss grows
monotonically with the down-stroke rate).

JSON form (the ``--extra-terms`` file, the sidecar's ``extra_terms``), one entry per coefficient
with the same parameters (entries with equal parameters share one separation state)::

    {"coefficient": "CL", "kind": "separation", "value": 5.226,
     "parameters": {"alpha_star": 0.2793, "a1": 26.0, "tau2": 0.9, "tau1": 0.0}}

``"knot": {"alpha": alpha_star}`` and ``"factors": {"alpha": 1}`` (the discovery report's form)
are accepted too; ``alpha_star`` may be given in either place (equal when in both).
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from collections.abc import Mapping, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from .._errors import AeroderivError

__all__ = ["Separation", "SeparationTerm", "separation_term", "group_separations",
           "SEPARATION_COEFFICIENTS", "SEPARATION_PARAMETERS", "kirchhoff_point",
           "separation_argument", "separation_increment", "downstroke_rate"]

SEPARATION_COEFFICIENTS = ("CL", "Cm", "CD")
SEPARATION_PARAMETERS = ("alpha_star", "a1", "tau1", "tau2")


def separation_argument(alpha, alphadot, tau2, xp=jnp):
    """alpha - tau2 alphadot on the down-stroke (alphadot < 0), alpha on the up-stroke."""
    return alpha - xp.where(alphadot < 0, tau2 * alphadot, 0.0)


def kirchhoff_point(a, alpha_star, a1, xp=jnp):
    """X0(a) = 1/2 [1 - tanh(a1 (a - alpha_star))] and sqrt(X0), the latter finite where X0
    underflows (X0 = sigmoid(-2 s), sqrt X0 = exp(log_sigmoid(-2 s) / 2))."""
    s = a1 * (a - alpha_star)
    if xp is np:
        X = 0.5 * (1.0 - np.tanh(s))
        return X, np.sqrt(X)
    return jax.nn.sigmoid(-2.0 * s), jnp.exp(0.5 * jax.nn.log_sigmoid(-2.0 * s))


def separation_increment(coefficient: str, amplitude, X, sqrtX, alpha):
    """What a separation adds to ``coefficient`` (module docstring) at separation point X."""
    if coefficient == "CL":
        return amplitude * alpha * (((1.0 + sqrtX) / 2.0) ** 2 - 1.0)
    return amplitude * (1.0 - X)


#: Newton steps of :func:`downstroke_rate`
DOWNSTROKE_NEWTON_STEPS = 8


def downstroke_rate(y0, gain, lift, steps: int = DOWNSTROKE_NEWTON_STEPS):
    """The angle-of-attack rate of equations of motion whose lift reads that rate: the root y
    of y = y0 - gain (lift(y) - lift(0)), where ``y0`` is the rate with the lift's
    alphadot-dependent part ``lift`` taken at y = 0 and ``gain`` = qbar S / (m V cos beta).
    lift(y) is constant for y >= 0 (no hysteresis on the up-stroke), so y0 >= 0 is the root;
    otherwise the root is negative, where y - y0 + gain (lift(y) - lift(0)) increases with
    slope >= 1 (the lift loss grows with the down-stroke rate, for a positive lift amplitude):
    ``steps`` Newton steps from y0, kept <= 0 (pure jnp: differentiable, jit-able)."""
    zero = jnp.zeros_like(y0)
    cl0 = lift(zero)

    def newton(_, yy):
        r, dr = jax.jvp(lambda z: z - y0 + gain * (lift(z) - cl0), (yy,), (jnp.ones_like(yy),))
        return jnp.minimum(yy - r / dr, 0.0)

    return jnp.where(y0 >= 0, y0, jax.lax.fori_loop(0, steps, newton, jnp.minimum(y0, 0.0)))


def _real(v) -> bool:
    return not isinstance(v, bool) and isinstance(v, numbers.Real) and math.isfinite(v)


@dataclasses.dataclass(frozen=True)
class SeparationTerm:
    """One entry of the JSON form: the separation acting on one coefficient with amplitude
    ``value``. :func:`group_separations` joins entries with equal parameters into one
    :class:`Separation`."""

    coefficient: str
    value: float
    alpha_star: float
    a1: float
    tau2: float
    tau1: float = 0.0

    @property
    def parameters(self) -> dict:
        return {"alpha_star": self.alpha_star, "a1": self.a1, "tau1": self.tau1,
                "tau2": self.tau2}

    def to_dict(self) -> dict:
        return {"coefficient": self.coefficient, "kind": "separation", "factors": {"alpha": 1},
                "knot": {"alpha": float(self.alpha_star)},
                "parameters": {k: float(v) for k, v in self.parameters.items()},
                "value": float(self.value)}


def separation_term(coefficient: str, value: float, parameters: Mapping | None = None, *,
                    knot: Mapping | None = None, factors: Mapping | None = None,
                    source: str = "separation") -> SeparationTerm:
    """The validated :class:`SeparationTerm` (module docstring for the fields)."""
    if coefficient not in SEPARATION_COEFFICIENTS:
        raise AeroderivError(f"{source}: a separation acts on {', '.join(SEPARATION_COEFFICIENTS)}"
                             f", not {coefficient!r}")
    if not _real(value):
        raise AeroderivError(f"{source}: value must be a finite number, got {value!r}")
    if factors is not None and dict(factors) != {"alpha": 1}:
        raise AeroderivError(f"{source}: a separation's factors are {{\"alpha\": 1}}, got "
                             f"{dict(factors)!r}")
    if parameters is not None and not isinstance(parameters, Mapping):
        raise AeroderivError(f"{source}: parameters must be an object")
    p = dict(parameters or {})
    unknown = sorted(set(p) - set(SEPARATION_PARAMETERS))
    if unknown:
        raise AeroderivError(f"{source}: unknown separation parameter(s) {', '.join(unknown)} "
                             f"(expected {', '.join(SEPARATION_PARAMETERS)})")
    if knot is not None:
        if not isinstance(knot, Mapping) or set(knot) != {"alpha"}:
            raise AeroderivError(f"{source}: a separation's knot is {{\"alpha\": alpha_star}}")
        k = knot["alpha"]
        if "alpha_star" in p and _real(k) and _real(p["alpha_star"]) and \
                not math.isclose(float(k), float(p["alpha_star"]), rel_tol=1e-12, abs_tol=1e-15):
            raise AeroderivError(f"{source}: knot alpha {k!r} differs from alpha_star "
                                 f"{p['alpha_star']!r}")
        p.setdefault("alpha_star", k)
    p.setdefault("tau1", 0.0)
    for name in ("alpha_star", "a1", "tau2"):
        if name not in p:
            raise AeroderivError(f"{source}: missing separation parameter {name!r}")
    for name, v in p.items():
        if not _real(v):
            raise AeroderivError(f"{source}: {name} must be a finite number, got {v!r}")
    if not p["a1"] > 0:
        raise AeroderivError(f"{source}: a1 must be > 0 (1/rad), got {p['a1']!r}")
    for name in ("tau1", "tau2"):
        if p[name] < 0:
            raise AeroderivError(f"{source}: {name} must be >= 0 (s), got {p[name]!r}")
    return SeparationTerm(coefficient, float(value), float(p["alpha_star"]), float(p["a1"]),
                          float(p["tau2"]), float(p["tau1"]))


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Separation:
    """One separation state acting on several coefficients (module docstring). Numbers are
    pytree leaves (a jitted simulation compiles once for all values); which coefficients it
    acts on and whether it lags (tau1 > 0: a state of the equations of motion) are static."""

    alpha_star: jax.Array
    a1: jax.Array
    tau2: jax.Array
    tau1: jax.Array
    amplitudes: tuple
    coefficients: tuple = dataclasses.field(default=(), metadata=dict(static=True))
    lag: bool = dataclasses.field(default=False, metadata=dict(static=True))

    def point(self, a):
        """X0(a) and sqrt(X0(a))."""
        return kirchhoff_point(a, self.alpha_star, self.a1)

    def argument(self, alpha, alphadot):
        return separation_argument(alpha, alphadot, self.tau2)

    def rate(self, X, alpha, alphadot):
        """dX/dt of the lag, (X0(a) - X) / tau1."""
        return (self.point(self.argument(alpha, alphadot))[0] - X) / self.tau1

    def increments(self, X, sqrtX, alpha) -> dict:
        return {c: separation_increment(c, a, X, sqrtX, alpha)
                for c, a in zip(self.coefficients, self.amplitudes)}

    def terms(self) -> tuple[SeparationTerm, ...]:
        return tuple(SeparationTerm(c, float(a), float(self.alpha_star), float(self.a1),
                                    float(self.tau2), float(self.tau1))
                     for c, a in zip(self.coefficients, self.amplitudes))

    def to_dicts(self) -> list[dict]:
        return [t.to_dict() for t in self.terms()]


def group_separations(terms: Sequence[SeparationTerm]) -> tuple[Separation, ...]:
    """Entries with equal parameters as one :class:`Separation` each (first-seen order)."""
    groups: dict[tuple, list[SeparationTerm]] = {}
    for t in terms:
        key = (t.alpha_star, t.a1, t.tau2, t.tau1)
        g = groups.setdefault(key, [])
        if any(u.coefficient == t.coefficient for u in g):
            raise AeroderivError(f"separation: two entries on {t.coefficient} with the same "
                                 f"parameters {t.parameters}")
        g.append(t)
    out = []
    for (alpha_star, a1, tau2, tau1), g in groups.items():
        f = lambda v: jnp.asarray(v, dtype=float)  # noqa: E731
        out.append(Separation(f(alpha_star), f(a1), f(tau2), f(tau1),
                              tuple(f(t.value) for t in g), tuple(t.coefficient for t in g),
                              bool(tau1 > 0)))
    return tuple(out)
