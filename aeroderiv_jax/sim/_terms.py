"""Aerodynamic terms: one type for an effect a coefficient model may hold, and its evaluator.

A :class:`Term` is the shape of an effect, without its coefficient or value:

* ``kind="term"``: ``phi(x) = prod_i x_i ** n_i`` for ``factors = {channel: n_i}``; no factors
  is the constant; ``{"beta": 1}`` is the linear term of the paper's Eqs. 1-3 (its value the
  derivative Cl_beta); ``{"beta": 1, "alpha": 1}`` is a cross term (the derivative Cl_beta
  changes with alpha);
* ``kind="break"``: for each channel named in ``knot``, the hinge ``h(x) = sign(x) max(|x| -
  knot, 0)`` replaces x (to the factor's power), the other factors enter as plain powers. With
  ``factors={"da": 1}, knot={"da": 0.05}`` the slope dC/d da changes by the term's value
  wherever |da| > 0.05 rad.

Channels are named as in the CSV vocabulary (alpha, beta, pstar, qstar, rstar, da, de, dr, ...);
angles in rad, alpha absolute (not relative to trim).

The simulator adds terms to its aerodynamic model as :class:`ExtraTerm`: a Term placed in a
coefficient with a value (the pytree leaf, so a simulation can be differentiated with respect
to it). Its JSON form (the ``--extra-terms`` file, the sidecar's ``extra_terms``) is
``{"coefficient": "Cl", "kind": "term", "factors": {"beta": 1, "alpha": 1}, "value": -2.0}``
(``"knot": {"da": 0.05}`` for a break). A third kind, ``"separation"`` (Kirchhoff flow
separation with a separation state, :mod:`._separation`), is not a Term: the parser returns it
as a :class:`~aeroderiv_jax.sim._separation.SeparationTerm`. The discovery workflow fits models made of Terms
(:mod:`aeroderiv_jax.discover`).
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from collections.abc import Collection, Mapping, Sequence

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from .._errors import AeroderivError

__all__ = ["Term", "term", "hinge", "evaluate_term", "ExtraTerm", "extra_term",
           "parse_extra_terms", "term_value", "TERM_KINDS"]

TERM_KINDS = ("term", "break")


def _num(n):
    return int(n) if float(n).is_integer() else float(n)


@dataclasses.dataclass(frozen=True)
class Term:
    """One aerodynamic term (module docstring). ``factors`` and ``knot`` are sorted tuples of
    (channel, number) so that equal terms compare and hash equal. Build it with :func:`term`."""

    factors: tuple[tuple[str, float], ...] = ()
    kind: str = "term"
    knot: tuple[tuple[str, float], ...] = ()

    @property
    def factor_dict(self) -> dict[str, float]:
        return dict(self.factors)

    @property
    def knot_dict(self) -> dict[str, float]:
        return dict(self.knot)

    @property
    def channels(self) -> tuple[str, ...]:
        return tuple(c for c, _ in self.factors)

    @property
    def degree(self) -> float:
        return float(sum(n for _, n in self.factors))

    @property
    def is_constant(self) -> bool:
        return not self.factors

    @property
    def is_linear(self) -> bool:
        return self.kind == "term" and len(self.factors) == 1 and self.factors[0][1] == 1

    def to_dict(self) -> dict:
        """``{"kind", "factors"[, "knot"]}`` (integral powers written as integers)."""
        d = {"kind": self.kind, "factors": {c: _num(n) for c, n in self.factors}}
        if self.kind == "break":
            d["knot"] = {c: float(k) for c, k in self.knot}
        return d


def _is_real(v) -> bool:
    return not isinstance(v, bool) and isinstance(v, numbers.Real)


def term(factors: Mapping[str, float] | None = None, kind: str = "term",
         knot: Mapping[str, float] | None = None, *, channels: Collection[str] | None = None,
         positive_powers: bool = True, finite_knot: bool = True, source: str = "term") -> Term:
    """The validated :class:`Term`.

    ``channels``: the channel names a factor may use (None: any name). ``positive_powers``: a
    power must be > 0 (a model's regressor); False admits any finite power (a simulator's hidden
    term). ``finite_knot``: a knot must be finite (False admits inf, a break that never acts).
    Errors name ``source``.
    """
    if kind not in TERM_KINDS:
        raise AeroderivError(f"{source}: kind {kind!r} must be 'term' or 'break'")
    if factors is not None and not isinstance(factors, Mapping):
        raise AeroderivError(f"{source}: factors must be an object {{channel: power}}")
    if knot is not None and not isinstance(knot, Mapping):
        raise AeroderivError(f"{source}: knot must be an object {{channel: number}}")
    factors = dict(factors or {})
    knot = dict(knot or {})
    for ch, n in factors.items():
        if not isinstance(ch, str) or not ch:
            raise AeroderivError(f"{source}: factor channel {ch!r} must be a channel name")
        if channels is not None and ch not in channels:
            raise AeroderivError(
                f"{source}: factor channel {ch!r} is not one of {', '.join(channels)}")
        if not (_is_real(n) and math.isfinite(n)) or (positive_powers and n <= 0):
            what = "a positive" if positive_powers else "a finite"
            raise AeroderivError(f"{source}: power of {ch!r} must be {what} number, got {n!r}")
    if kind == "break":
        if not knot:
            raise AeroderivError(f"{source}: a 'break' term needs a knot, e.g. {{\"da\": 0.05}}")
        for ch, k in knot.items():
            if ch not in factors:
                raise AeroderivError(f"{source}: knot channel {ch!r} is not among the factors")
            if not (_is_real(k) and k >= 0 and (math.isfinite(k) or not finite_knot)):
                raise AeroderivError(f"{source}: knot of {ch!r} must be a number >= 0, got {k!r}")
    elif knot:
        raise AeroderivError(f"{source}: a knot is only allowed for kind 'break'")
    return Term(tuple(sorted((str(c), float(n)) for c, n in factors.items())), kind,
                tuple(sorted((str(c), float(k)) for c, k in knot.items())))


def hinge(x, knot: float, xp=np):
    """``sign(x) max(|x| - knot, 0)``: the variable of a slope that changes beyond |x| = knot."""
    return xp.sign(x) * xp.maximum(xp.abs(x) - knot, 0.0)


def evaluate_term(t: Term, channels: Mapping[str, Float[Array, "*samples"]], xp=np
                  ) -> Float[Array, "*samples"]:
    """phi(x) of one term for channel arrays ``channels`` (numpy by default; ``xp=jax.numpy``
    inside traced code). The constant is an array of ones shaped like any channel."""
    knot = t.knot_dict
    out = None
    for ch, n in t.factors:
        if ch not in channels:
            raise AeroderivError(f"term {t.to_dict()}: no channel {ch!r} in the data")
        x = channels[ch]
        if ch in knot:
            x = hinge(x, knot[ch], xp)
        v = x if n == 1.0 else x**n
        out = v if out is None else out * v
    if out is None:
        return xp.ones_like(xp.asarray(next(iter(channels.values())), dtype=float))
    return out


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class ExtraTerm:
    """A :class:`Term` added with ``value`` (the pytree leaf) to the simulator's
    ``coefficient`` (static). Build it with :func:`extra_term` or :func:`parse_extra_terms`."""

    value: float
    coefficient: str = dataclasses.field(default="Cl", metadata=dict(static=True))
    term: Term = dataclasses.field(default=Term(), metadata=dict(static=True))

    def to_dict(self) -> dict:
        """The JSON form of the module docstring."""
        return {"coefficient": self.coefficient, **self.term.to_dict(), "value": float(self.value)}


def extra_term(coefficient: str, factors: Mapping[str, float] | None = None, value: float = 0.0,
               kind: str = "term", knot: Mapping[str, float] | None = None, *,
               source: str = "extra term") -> ExtraTerm:
    """The validated :class:`ExtraTerm`: any finite power of the simulator's flow and control
    channels, on one of its coefficients."""
    from ._aero import AERO_CHANNELS, COEFFICIENTS

    if coefficient not in COEFFICIENTS:
        raise AeroderivError(
            f"{source}: coefficient {coefficient!r} is not one of {', '.join(COEFFICIENTS)}"
        )
    t = term(factors, kind, knot, channels=AERO_CHANNELS, positive_powers=False,
             finite_knot=False, source=source)
    if not (_is_real(value) and math.isfinite(value)):
        raise AeroderivError(f"{source}: value must be a finite number, got {value!r}")
    return ExtraTerm(value=float(value), coefficient=coefficient, term=t)


def parse_extra_terms(terms, *, source: str = "extra terms") -> tuple:
    """Terms from JSON-like data: a list of dicts (or ``{"terms": [...]}``), or ExtraTerms.

    An entry of kind ``"separation"`` (Kirchhoff flow separation, :mod:`._separation`) gives a
    :class:`~aeroderiv_jax.sim._separation.SeparationTerm` instead of an ExtraTerm."""
    from ._separation import SeparationTerm, separation_term

    if terms is None:
        return ()
    if isinstance(terms, Mapping):
        if "terms" not in terms:
            raise AeroderivError(f"{source}: expected a list of terms or {{\"terms\": [...]}}")
        terms = terms["terms"]
    if isinstance(terms, (str, bytes)) or not isinstance(terms, Sequence):
        raise AeroderivError(f"{source}: expected a list of terms")
    out = []
    allowed = {"coefficient", "kind", "factors", "value", "knot"}
    for i, t in enumerate(terms):
        where = f"{source}: term {i}"
        if isinstance(t, (ExtraTerm, SeparationTerm)):
            out.append(t)
            continue
        if not isinstance(t, Mapping):
            raise AeroderivError(f"{where}: expected an object")
        if t.get("kind") == "separation":
            unknown = sorted(set(t) - (allowed | {"parameters"}))
            if unknown:
                raise AeroderivError(f"{where}: unknown field(s) {', '.join(unknown)}")
            for need in ("coefficient", "value"):
                if need not in t:
                    raise AeroderivError(f"{where}: missing field {need!r}")
            out.append(separation_term(t["coefficient"], t["value"], t.get("parameters"),
                                       knot=t.get("knot"), factors=t.get("factors"),
                                       source=where))
            continue
        unknown = sorted(set(t) - allowed)
        if unknown:
            raise AeroderivError(f"{where}: unknown field(s) {', '.join(unknown)}")
        for need in ("coefficient", "value"):
            if need not in t:
                raise AeroderivError(f"{where}: missing field {need!r}")
        out.append(extra_term(t["coefficient"], t.get("factors"), t["value"],
                              t.get("kind", "term"), t.get("knot"), source=where))
    return tuple(out)


def term_value(t: ExtraTerm, x: Mapping[str, Float[Array, "*samples"]]
               ) -> Float[Array, "*samples"]:
    """The increment one extra term adds to its coefficient, for channel values ``x`` (JAX),
    shaped like ``x["alpha"]``."""
    return t.value * evaluate_term(t.term, x, jnp) * jnp.ones_like(x["alpha"])
