"""Aerodynamic models of the simulator: a pluggable function of flow variables and controls.

An aerodynamic model is any pure JAX function ``aero(flow, controls) -> coefficients`` where

* ``flow`` is a dict of arrays named as in the channel vocabulary: ``alpha``, ``beta`` (rad, at
  the CG), ``V`` (m/s), ``p``, ``q``, ``r`` (rad/s) and the nondimensional rates ``pstar`` =
  p b/(2V), ``qstar`` = q cbar/(2V), ``rstar`` = r b/(2V) (b the full span);
* ``controls`` is a dict with ``da``, ``de``, ``dr`` (rad);
* the result is a dict holding ``CY``, ``Cl``, ``Cm``, ``Cn`` and either ``CD``, ``CL`` (stability
  axes: x along the projection of the airspeed on the body x-z plane, so rotated from the body
  axes by alpha only) or ``CX``, ``CZ`` (body axes). The moment coefficients are taken about the
  aerodynamic reference point (``Aircraft.aero_ref_point``); Cl and Cn are referred to
  ``Aircraft.lateral_ref_length``, Cm to cbar.

Body and stability axes are related by (see :func:`body_coefficients`)::

    CX = -CD cos(alpha) + CL sin(alpha)        CD = -CX cos(alpha) - CZ sin(alpha)
    CZ = -CD sin(alpha) - CL cos(alpha)        CL =  CX sin(alpha) - CZ cos(alpha)

:func:`linear_model` builds the linear model of the paper's Table 2 (lateral: CY, Cl, Cn linear in
beta, p*, r*, da, dr) together with a linear longitudinal part (CD, CL linear in alpha, Cm linear
in alpha, q*, de) from a dict of derivative keys (``"Cl_p"``, ``"CL_alpha"`` ...,
:mod:`aeroderiv_jax._keys`). Angle-of-attack terms use the ABSOLUTE alpha (CL = CL_0 +
CL_alpha alpha), not alpha relative to trim.

Extra terms (:class:`~aeroderiv_jax.sim._terms.ExtraTerm`: a :class:`~aeroderiv_jax.sim._terms.Term`
placed in one coefficient with a value) hide effects that the linear model lacks, for the
discovery workflow: a product of powers of channels, or a slope change beyond a knot
(:mod:`._terms`); and Kirchhoff flow separation (:mod:`._separation`), an effect with a state:
it reads the angle-of-attack rate ``flow["alphadot"]`` and, when it lags, its separation point
from ``flow["aero_states"]``, both supplied by the equations of motion (:mod:`._eom`).

The models are JAX pytrees whose numbers (derivatives, term values) are leaves, so a jitted
simulation is compiled once for all values, and they can be differentiated with respect to them.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from collections.abc import Callable, Mapping
from types import MappingProxyType

import jax
import jax.numpy as jnp
import numpy as np

from .._errors import AeroderivError
from .._keys import derivative_key, short_channel
from ._separation import SeparationTerm, group_separations
from ._terms import parse_extra_terms, term_value

__all__ = [
    "AeroModel",
    "ATTAS_DERIVATIVES",
    "AERO_CHANNELS",
    "COEFFICIENTS",
    "LINEAR_COEFS",
    "MATRIX_CHANNELS",
    "LinearAero",
    "AugmentedAero",
    "linear_model",
    "attas_aero",
    "with_extra_terms",
    "extra_term_dicts",
    "body_coefficients",
    "aero_state_count",
    "needs_alphadot",
    "alphadot_in_coefficients",
    "aero_state_rates",
    "aero_steady_states",
]

AeroModel = Callable[[dict, dict], dict]
"""``aero(flow, controls) -> coefficients`` (see the module docstring)."""

# channels an aerodynamic model (and an extra term) may use
FLOW_CHANNELS = ("alpha", "beta", "V", "p", "q", "r", "pstar", "qstar", "rstar")
CONTROL_CHANNELS = ("da", "de", "dr")
AERO_CHANNELS = FLOW_CHANNELS + CONTROL_CHANNELS

COEFFICIENTS = ("CX", "CY", "CZ", "CD", "CL", "Cl", "Cm", "Cn")
LINEAR_COEFS = ("CD", "CL", "CY", "Cl", "Cm", "Cn")
# the variable of a derivative key (after the underscore) -> the channel it multiplies
_KEY_VARS = {"0": None, "alpha": "alpha", "beta": "beta", "p": "pstar", "q": "qstar",
             "r": "rstar", "da": "da", "de": "de", "dr": "dr"}
MATRIX_CHANNELS = ("1", "alpha", "beta", "pstar", "qstar", "rstar", "da", "de", "dr")

# Table 2 (EEM column) of the paper for the lateral part (p, r mean p*, r* with the full span;
# Cl, Cn on the ATTAS lateral reference length 10.75 m), and the project's EEM fits on the same
# records (``eem_longitudinal(load_paper_flight())``) for the longitudinal part (CD, CL in
# stability axes, Cm about the aerodynamic reference point, q* = q cbar/(2V)). Every value agrees
# with the project's EEM on the paper's records within three standard errors plus half a unit of
# its last digit (tests/test_twin_derivatives.py), with one exception taken from the fit instead
# of the print: Cl_0, printed -0.0002 (7.18%) where the fit gives -0.000315 (6.21%), six standard
# errors away; the printed RSTD at the printed bound implies |Cl_0| = 0.00027, so the printed
# pair cannot come from one fit. Cm_q is referred to q* = q cbar/(2V) (the fit gives -11.67;
# -5.83, its value for q cbar/V, halved the twin's pitch damping).
ATTAS_DERIVATIVES: Mapping[str, float] = MappingProxyType({
    "CY_0": -0.0071, "CY_beta": -1.0483, "CY_p": 0.2058, "CY_r": 0.6157, "CY_da": 0.0083,
    "CY_dr": 0.1909,
    "Cl_0": -0.000315, "Cl_beta": -0.1127, "Cl_p": -0.7557, "Cl_r": 0.2866, "Cl_da": -0.1928,
    "Cl_dr": 0.0439,
    "Cn_0": 0.0029, "Cn_beta": 0.2572, "Cn_p": -0.0921, "Cn_r": -0.1265, "Cn_da": -0.0119,
    "Cn_dr": -0.1430,
    "CL_0": 0.2350, "CL_alpha": 5.226,
    "CD_0": 0.0398, "CD_alpha": 0.260,
    "Cm_0": 0.0799, "Cm_alpha": -0.878, "Cm_q": -11.67, "Cm_de": -0.985,
})


def _split_key(key: str) -> tuple[str, str | None]:
    coef, sep, var = key.partition("_")
    if not sep or coef not in LINEAR_COEFS:
        raise AeroderivError(
            f"derivative key {key!r}: expected <coef>_<var> with coef in {', '.join(LINEAR_COEFS)}"
        )
    var = short_channel(var)
    if var not in _KEY_VARS:
        raise AeroderivError(
            f"derivative key {key!r}: unknown variable {var!r} (use one of {', '.join(_KEY_VARS)})"
        )
    return coef, _KEY_VARS[var]


def body_coefficients(coefs: Mapping, alpha) -> dict:
    """All eight coefficients from a model's output: body CX, CZ from stability CD, CL or back.

    Returns ``CX, CY, CZ, CD, CL, Cl, Cm, Cn``. One of the pairs (CX, CZ) and (CD, CL) must be
    present; the other is computed (when both are, they are returned unchanged).
    """
    has_body = "CX" in coefs and "CZ" in coefs
    has_stab = "CD" in coefs and "CL" in coefs
    if not (has_body or has_stab):
        raise AeroderivError(
            "aerodynamic model output: give one of the pairs (CX, CZ) and (CD, CL)"
        )
    missing = [c for c in ("CY", "Cl", "Cm", "Cn") if c not in coefs]
    if missing:
        raise AeroderivError(f"aerodynamic model output: missing {', '.join(missing)}")
    ca, sa = jnp.cos(alpha), jnp.sin(alpha)
    out = {k: coefs[k] for k in ("CY", "Cl", "Cm", "Cn")}
    if has_body and has_stab:  # both given (e.g. by AugmentedAero): taken as they are
        return {k: coefs[k] for k in COEFFICIENTS}
    if has_stab:
        cd, cl = coefs["CD"], coefs["CL"]
        cx, cz = -cd * ca + cl * sa, -cd * sa - cl * ca
    else:
        cx, cz = coefs["CX"], coefs["CZ"]
        cd, cl = -cx * ca - cz * sa, cx * sa - cz * ca
    out.update(CX=cx, CZ=cz, CD=cd, CL=cl)
    return {k: out[k] for k in COEFFICIENTS}


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class LinearAero:
    """Coefficients linear in the channels: ``C = C_0 + sum_v C_v x_v`` for each key ``C_v``.

    ``matrix`` (the pytree leaf) is the (6, 9) array of derivatives: rows CD, CL, CY, Cl, Cm, Cn
    (``LINEAR_COEFS``), columns 1, alpha, beta, pstar, qstar, rstar, da, de, dr
    (``MATRIX_CHANNELS``); ``keys`` (static) names the derivatives the model was given, so every
    linear model has the same pytree structure and a jitted simulation compiles once for all.
    Build it with :func:`linear_model`; call it as ``model(flow, controls)``: it returns CD, CL
    (stability axes), CY, Cl, Cm, Cn.
    """

    matrix: jax.Array
    keys: tuple = dataclasses.field(default=(), metadata=dict(static=True))

    @property
    def derivs(self) -> dict:
        """The given derivatives as a dict of floats (table keys such as ``Cl_p``)."""
        m = np.asarray(self.matrix)
        return {k: float(m[_cell(k)]) for k in self.keys}

    def __call__(self, flow: Mapping, controls: Mapping) -> dict:
        x = {**flow, **controls}
        ref = jnp.asarray(x["alpha"])
        regs = jnp.stack([jnp.ones_like(ref)] + [jnp.asarray(x[ch]) * jnp.ones_like(ref)
                                                 for ch in MATRIX_CHANNELS[1:]], axis=-1)
        c = regs @ jnp.asarray(self.matrix).T
        return {name: c[..., i] for i, name in enumerate(LINEAR_COEFS)}


def _cell(key: str) -> tuple[int, int]:
    coef, ch = _split_key(key)
    return LINEAR_COEFS.index(coef), MATRIX_CHANNELS.index("1" if ch is None else ch)


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class AugmentedAero:
    """A base model plus extra terms and flow separations. Terms on CD/CL and on CX/CZ are both
    honoured: the base output is completed to all eight coefficients, CD/CL terms (and the
    separations' increments of CL, CD and Cm) are added and carried to CX/CZ, then CX/CZ terms
    are added and carried back to CD/CL.

    A separation (:class:`~aeroderiv_jax.sim._separation.Separation`) reads ``flow["alphadot"]``
    (0 when absent) and, when it lags, its state from ``flow["aero_states"]`` (the lagging
    separations in order): the equations of motion provide both (:mod:`._eom`)."""

    base: object
    terms: tuple
    separations: tuple = ()

    def separation_points(self, flow: Mapping) -> list:
        """(X, sqrt X) of every separation at ``flow``."""
        out, k = [], 0
        alphadot = flow.get("alphadot", jnp.zeros_like(flow["alpha"]))
        for sep in self.separations:
            if sep.lag:
                X = flow["aero_states"][k]
                k += 1
                out.append((X, jnp.sqrt(jnp.maximum(X, 0.0))))
            else:
                out.append(sep.point(sep.argument(flow["alpha"], alphadot)))
        return out

    def alphadot_lift(self, flow: Mapping):
        """The part of CL that depends on alphadot: the CL increments of the separations
        without lag (their X reads ``flow["alphadot"]``)."""
        out = jnp.zeros_like(flow["alpha"])
        for sep, (X, sqrtX) in zip(self.separations, self.separation_points(flow)):
            if not sep.lag and "CL" in sep.coefficients:
                out = out + sep.increments(X, sqrtX, flow["alpha"])["CL"]
        return out

    def __call__(self, flow: Mapping, controls: Mapping) -> dict:
        x = {**flow, **controls}
        alpha = flow["alpha"]
        c = body_coefficients(self.base(flow, controls), alpha)
        stab = {"CD": c["CD"], "CL": c["CL"]}
        rest = {k: c[k] for k in ("CY", "Cl", "Cm", "Cn")}
        for sep, (X, sqrtX) in zip(self.separations, self.separation_points(flow)):
            for name, inc in sep.increments(X, sqrtX, alpha).items():
                if name in stab:
                    stab[name] = stab[name] + inc
                else:
                    rest[name] = rest[name] + inc
        for t in self.terms:
            if t.coefficient in stab:
                stab[t.coefficient] = stab[t.coefficient] + term_value(t, x)
        c = body_coefficients({**stab, **rest}, alpha)
        body = {"CX": c["CX"], "CZ": c["CZ"]}
        for t in self.terms:
            if t.coefficient in body:
                body[t.coefficient] = body[t.coefficient] + term_value(t, x)
            elif t.coefficient in rest:
                rest[t.coefficient] = rest[t.coefficient] + term_value(t, x)
        return body_coefficients({**body, **rest}, alpha)


def _as_pytree(aero):
    if isinstance(aero, (LinearAero, AugmentedAero, jax.tree_util.Partial)):
        return aero
    if not callable(aero):
        raise AeroderivError(f"aerodynamic model {aero!r} is not callable")
    return jax.tree_util.Partial(aero)


def with_extra_terms(aero: AeroModel, terms) -> AeroModel:
    """``aero`` plus the extra terms (a list of dicts, :class:`ExtraTerm` or separation
    entries, :mod:`._separation`); unchanged if none."""
    parsed = parse_extra_terms(terms)
    if not parsed:
        return aero
    seps = [t for t in parsed if isinstance(t, SeparationTerm)]
    terms = tuple(t for t in parsed if not isinstance(t, SeparationTerm))
    if isinstance(aero, AugmentedAero):
        seps = [t for s in aero.separations for t in s.terms()] + seps
        return AugmentedAero(aero.base, aero.terms + terms, group_separations(seps))
    return AugmentedAero(_as_pytree(aero), terms, group_separations(seps))


def extra_term_dicts(aero) -> list[dict]:
    """The JSON form of a model's extra terms and separations (empty for a plain model)."""
    if not isinstance(aero, AugmentedAero):
        return []
    return [t.to_dict() for t in aero.terms] + [d for s in aero.separations for d in s.to_dicts()]


def aero_state_count(aero) -> int:
    """How many states the aerodynamic model adds to the equations of motion (the lagging
    separations); 0 for a model without."""
    if isinstance(aero, AugmentedAero):
        return sum(1 for s in aero.separations if s.lag)
    return 0


def needs_alphadot(aero) -> bool:
    """Whether the model reads alphadot (it has a separation)."""
    return isinstance(aero, AugmentedAero) and bool(aero.separations)


def alphadot_in_coefficients(aero) -> bool:
    """Whether the coefficients depend on alphadot (a separation without lag): the equations
    of motion then solve alphadot = f(coefficients(alphadot))."""
    return isinstance(aero, AugmentedAero) and any(not s.lag for s in aero.separations)


def aero_state_rates(aero, flow: Mapping):
    """d/dt of the model's states (:func:`aero_state_count` of them) at ``flow`` (with
    ``alphadot`` and ``aero_states``)."""
    lagging = [s for s in aero.separations if s.lag]
    return jnp.stack([s.rate(flow["aero_states"][k], flow["alpha"], flow["alphadot"])
                      for k, s in enumerate(lagging)])


def aero_steady_states(aero, alpha):
    """The model's states in steady flight at ``alpha`` (alphadot = 0): X = X0(alpha)."""
    return jnp.stack([s.point(alpha)[0] for s in aero.separations if s.lag])


def linear_model(derivs: Mapping[str, float], extra_terms=None) -> AeroModel:
    """The linear model of a dict of derivative keys (missing keys are zero), plus extra terms.

    ``CY = CY_0 + CY_beta beta + CY_p p* + CY_r r* + CY_da da + CY_dr dr`` (Table 2's form, p* and
    r* with the full span), the same for Cl, Cn; ``CL = CL_0 + CL_alpha alpha``, ``CD = CD_0 +
    CD_alpha alpha`` and ``Cm = Cm_0 + Cm_alpha alpha + Cm_q q* + Cm_de de`` (any variable may
    appear in any of the six coefficients).
    """
    if not isinstance(derivs, Mapping):
        raise AeroderivError("linear_model: derivatives must be a dict of keys like 'Cl_p'")
    m = np.zeros((len(LINEAR_COEFS), len(MATRIX_CHANNELS)))
    seen = {}
    for k, v in derivs.items():
        cell = _cell(k)
        if cell in seen:
            raise AeroderivError(f"derivative {k!r}: same derivative as {seen[cell]!r}")
        seen[cell] = k
        if isinstance(v, bool) or not isinstance(v, numbers.Real) or not math.isfinite(v):
            raise AeroderivError(f"derivative {k!r}: value must be a finite number, got {v!r}")
        m[cell] = float(v)
    keys = tuple(derivative_key(*k.split("_", 1)) for k in derivs)  # Cl_pstar -> Cl_p
    return with_extra_terms(LinearAero(jnp.asarray(m, dtype=float), keys), extra_terms)


def attas_aero(extra_terms=None) -> AeroModel:
    """The ATTAS twin: Table 2's EEM lateral derivatives, the EEM longitudinal fits
    (:data:`ATTAS_DERIVATIVES`)."""
    return linear_model(ATTAS_DERIVATIVES, extra_terms)
