"""Models of the discovery workflow: coefficients as sums of :class:`~aeroderiv_jax.sim.Term`.

A coefficient model is ``C = sum_k theta_k phi_k(x)`` over a list of terms, the simulator's one
Term type (:mod:`aeroderiv_jax.sim._terms`: products of powers of channels and slope breaks;
here with positive powers). A *model* is a dict ``{coefficient: [Term, ...]}``; its JSON form
(``model.json``, the ``terms`` file of :func:`aeroderiv_jax.discover.read_model`) is
``{"coefficients": {"Cl": {"terms": [{"kind": "term", "factors": {"beta": 1}, "estimate":
-0.11, "std_error": 0.001}, ...]}}}``; estimates are optional in a starting model (every term
is refitted). A flow separation (:class:`SeparationRegressor`, found by the workflow's step 1b)
is a row ``{"kind": "separation", "factors": {"alpha": 1}, "knot": {"alpha": alpha_star},
"parameters": {"alpha_star", "a1", "tau1", "tau2"}, "estimate": amplitude}``: read back, its
shape (the parameters) is held fixed and its amplitude refitted like every other term's (the
output-error refit of the states estimates the shape too: :mod:`._refit`). This
module names terms (``Cl_beta_alpha``), says them in a sentence, builds the
linear baseline and the design matrix.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence

import numpy as np
from jaxtyping import Array, Float

from .._errors import AeroderivError
from .._keys import short_channel
from ..sim._terms import Term, _num, evaluate_term, term

#: a coefficient model: {coefficient: [Term, ...]}
Model = dict[str, list[Term]]

__all__ = [
    "design_matrix",
    "term_name",
    "term_sentence",
    "break_change_phrase",
    "linear_baseline",
    "LATERAL_BASELINE",
    "LONGITUDINAL_BASELINE",
    "CANDIDATE_CHANNELS",
    "model_to_json",
    "model_from_json",
    "model_channels",
    "SeparationRegressor",
    "separation_regressor",
    "separation_channels",
    "with_separation_channels",
    "SEPARATION_PREFIX",
]

#: channels the workflow may build candidate terms from (those present and varying are used)
CANDIDATE_CHANNELS = ("alpha", "beta", "pstar", "qstar", "rstar", "da", "de", "dr")

#: the paper's Eqs. 1-3: CY, Cl, Cn linear in beta, p*, r*, da, dr
LATERAL_BASELINE = {c: ("beta", "pstar", "rstar", "da", "dr") for c in ("CY", "Cl", "Cn")}
#: the longitudinal baseline: CL linear in alpha; Cm linear in alpha, q*, de
LONGITUDINAL_BASELINE = {"CL": ("alpha",), "Cm": ("alpha", "qstar", "de")}

# order in which the factors of a product appear in its name: the variable of the derivative
# first (lateral variables, rates, controls), then what it changes with
_NAME_ORDER = ("beta", "pstar", "rstar", "qstar", "da", "dr", "de", "alpha", "V")

_WHAT = {
    "alpha": "angle of attack", "beta": "sideslip", "pstar": "roll rate p*", "qstar": "pitch rate q*",
    "rstar": "yaw rate r*", "da": "aileron deflection", "de": "elevator deflection",
    "dr": "rudder deflection", "V": "airspeed",
}
_DERIVATIVE = {
    "Cl_beta": "the dihedral effect", "Cn_beta": "the weathercock (directional) stability",
    "CY_beta": "the side force due to sideslip", "Cl_p": "the roll damping",
    "Cn_p": "the yawing moment due to roll rate", "CY_p": "the side force due to roll rate",
    "Cl_r": "the rolling moment due to yaw rate", "Cn_r": "the yaw damping",
    "CY_r": "the side force due to yaw rate", "Cl_da": "the aileron effectiveness",
    "Cn_da": "the adverse yaw of the ailerons", "CY_da": "the side force due to aileron",
    "Cl_dr": "the rolling moment due to rudder", "Cn_dr": "the rudder effectiveness",
    "CY_dr": "the side force due to rudder", "CL_alpha": "the lift-curve slope",
    "Cm_alpha": "the static longitudinal stability", "Cm_q": "the pitch damping",
    "Cm_de": "the elevator effectiveness", "CL_de": "the lift due to elevator",
    "CL_q": "the lift due to pitch rate", "CD_alpha": "the drag due to angle of attack",
}


#: the prefix of the channel that holds a separation's fixed-shape regressor (computed from
#: alpha and its rate by :func:`separation_channels`; never a candidate channel)
SEPARATION_PREFIX = "separation_"
_SEPARATION_COEFFICIENTS = ("CL", "Cm", "CD")
_SEPARATION_PARAMETERS = ("alpha_star", "a1", "tau1", "tau2")


@dataclasses.dataclass(frozen=True)
class SeparationRegressor(Term):
    """Kirchhoff flow separation as a term of a coefficient model: a *fixed-shape* regressor
    whose amplitude is the term's estimate. The shape (alpha_star in rad, a1 in 1/rad, tau1 and
    tau2 in s) is held fixed; the regressor is CL: alpha [((1 + sqrt X)/2)^2 - 1], Cm, CD:
    (1 - X), with X = 1/2 [1 - tanh(a1 (a - alpha_star))], a = alpha - tau2 alphadot on the
    down-stroke (and with tau1 > 0 the first-order lag tau1 Xdot + X = X0) (:mod:`._separation`).
    Its one factor is the channel ``separation_<coefficient>`` that
    :func:`with_separation_channels` computes from the flight's alpha (alphadot: the 8-point
    derivative per segment; the simulation of the states evaluates a quasi-steady one at the
    simulated alpha instead, :mod:`._simulate`); in JSON it is ``{"kind": "separation",
    "factors": {"alpha": 1}, "knot": {"alpha": alpha_star}, "parameters": {alpha_star, a1,
    tau1, tau2}}``."""

    coefficient: str = "CL"
    parameters: tuple[tuple[str, float], ...] = ()

    @property
    def parameter_dict(self) -> dict[str, float]:
        return dict(self.parameters)

    @property
    def is_linear(self) -> bool:
        return False

    def to_dict(self) -> dict:
        p = self.parameter_dict
        return {"kind": "separation", "factors": {"alpha": 1}, "knot": {"alpha": p["alpha_star"]},
                "parameters": {k: float(p[k]) for k in _SEPARATION_PARAMETERS}}


def separation_regressor(coefficient: str, parameters: Mapping, *, source: str = "separation"
                         ) -> SeparationRegressor:
    """The validated :class:`SeparationRegressor` of ``coefficient`` (CL, Cm or CD) with
    ``parameters`` {alpha_star, a1, tau2[, tau1 = 0]}."""
    if coefficient not in _SEPARATION_COEFFICIENTS:
        raise AeroderivError(f"{source}: a separation acts on CL, Cm, CD, not {coefficient!r}")
    if not isinstance(parameters, Mapping):
        raise AeroderivError(f"{source}: parameters must be an object {{alpha_star, a1, tau2, "
                             "tau1}}")
    unknown = sorted(set(parameters) - set(_SEPARATION_PARAMETERS))
    if unknown:
        raise AeroderivError(f"{source}: unknown separation parameter(s) {', '.join(unknown)}")
    p = {"tau1": 0.0, **parameters}
    for k in _SEPARATION_PARAMETERS:
        v = p.get(k)
        if v is None or isinstance(v, bool) or not isinstance(v, (int, float)) \
                or not math.isfinite(v):
            raise AeroderivError(f"{source}: separation parameter {k} must be a finite number, "
                                 f"got {v!r}")
    if p["a1"] <= 0:
        raise AeroderivError(f"{source}: a1 must be > 0, got {p['a1']!r}")
    if p["tau1"] < 0 or p["tau2"] < 0:
        raise AeroderivError(f"{source}: tau1 and tau2 must be >= 0")
    return SeparationRegressor(((SEPARATION_PREFIX + coefficient, 1.0),), "separation", (),
                               coefficient,
                               tuple((k, float(p[k])) for k in sorted(_SEPARATION_PARAMETERS)))


def separation_channels(flight, terms: Sequence[Term]) -> dict[str, np.ndarray]:
    """{channel: regressor} of every :class:`SeparationRegressor` among ``terms``, from the
    flight's alpha (rad) and its 8-point derivative per segment."""
    from ..flight import differentiate
    from ..sim._separation import kirchhoff_point, separation_argument, separation_increment

    seps = [t for t in terms if isinstance(t, SeparationRegressor)]
    if not seps:
        return {}
    if "alpha" not in flight:
        raise AeroderivError(f"{flight.name}: a flow separation term needs channel 'alpha'")
    alpha = np.asarray(flight["alpha"], float)
    alphadot = differentiate(alpha, flight.t, flight.segments)
    out = {}
    for t in seps:
        p = t.parameter_dict
        X, sqrtX = kirchhoff_point(separation_argument(alpha, alphadot, p["tau2"], np),
                                   p["alpha_star"], p["a1"], np)
        if p["tau1"] > 0:  # the lag, exact for X0 held over each step, from X0 at each start
            X0, X = X, np.empty_like(X)
            starts = set(int(k) for k in flight.segments) | {0}
            for k in range(alpha.shape[0]):
                if k in starts:
                    X[k] = X0[k]
                else:
                    w = 1.0 - math.exp(-(flight.t[k] - flight.t[k - 1]) / p["tau1"])
                    X[k] = X[k - 1] + w * (X0[k - 1] - X[k - 1])
            sqrtX = np.sqrt(np.clip(X, 0.0, 1.0))
        out[t.channels[0]] = np.asarray(separation_increment(t.coefficient, 1.0, X, sqrtX, alpha),
                                        float)
    return out


def with_separation_channels(flight, model: Mapping):
    """``flight`` with the channels of the model's separation terms added (the flight itself
    when it has none)."""
    new = separation_channels(flight, [t for terms in model.values() for t in terms])
    return flight.with_channels(**new) if new else flight


def _order_key(ch: str):
    return (_NAME_ORDER.index(ch) if ch in _NAME_ORDER else len(_NAME_ORDER), ch)


def design_matrix(terms: Sequence[Term], channels: Mapping[str, Float[Array, " samples"]]
                  ) -> Float[np.ndarray, "samples terms"]:
    """Samples x len(terms) matrix of the terms' phi(x) (numpy)."""
    if not terms:
        n = len(next(iter(channels.values())))
        return np.zeros((n, 0))
    return np.stack([np.asarray(evaluate_term(t, channels), float) for t in terms], axis=1)


def term_name(coefficient: str, t: Term) -> str:
    """Aerodynamic name: ``Cl_0``, ``Cl_beta``, ``Cl_beta_alpha``, ``Cn_beta^3``, ``Cl_da_break``."""
    if t.is_constant:
        return f"{coefficient}_0"
    if isinstance(t, SeparationRegressor):
        return f"{coefficient}_separation"
    parts = []
    for ch, n in sorted(t.factors, key=lambda f: _order_key(f[0])):
        s = short_channel(ch)
        parts.append(s if n == 1.0 else f"{s}^{_num(n)}")
    name = f"{coefficient}_" + "_".join(parts)
    return name + "_break" if t.kind == "break" else name


def _derivative_phrase(coefficient: str, ch: str) -> str:
    key = f"{coefficient}_{short_channel(ch)}"
    what = _DERIVATIVE.get(key)
    return f"{what} {key}" if what else f"the derivative {key}"


def _knot_phrase(ch: str, k: float, interval: Mapping | None, angle: bool) -> str:
    """``|da| = 5.70 deg``, or with an interval (:func:`._forms.knot_interval`) where the
    flown levels bracket the knot: ``a knot between |da| = 4.27 and 6.73 deg (...)``."""
    def v(x):
        return f"{math.degrees(x):.2f}" if angle else f"{x:.4g}"

    unit = " deg" if angle else ""
    if not interval:
        return f"|{ch}| = {v(k)}{unit}"
    lo, hi = interval["between"]
    plo, phi = interval["profile"]
    if lo is not None and hi is not None:
        where = f"a knot between the flown levels |{ch}| = {v(lo)} and {v(hi)}{unit}"
    elif lo is not None:
        where = f"a knot above the largest flown level |{ch}| = {v(lo)}{unit}"
    elif hi is not None:
        where = f"a knot below the smallest flown level |{ch}| = {v(hi)}{unit}"
    else:
        where = f"a knot between |{ch}| = {v(plo)} and {v(phi)}{unit}"
    pct = round(100 * interval.get("level", 0.95))
    return (f"{where} (best fit {v(k)}{unit}; profile-likelihood {pct}% interval "
            f"{v(plo)}-{v(phi)}{unit})")


def break_change_phrase(slope: float, change: float, per: str = "per rad") -> str:
    """What a slope break does to the derivative, in numbers that agree with each other and
    with the estimate: ``from -0.1928 to -0.07712 per rad beyond the knot: -60% in
    magnitude`` (``to`` is ``slope + change``, the percentage is the change of magnitude
    between the two printed values), or where the derivative changes sign, ``from 4.489 to
    -3.606 per rad beyond the knot: it changes sign`` (a percentage of magnitude would hide
    that)."""
    new = slope + change
    a, b = f"{slope:.4g}", f"{new:.4g}"
    s = f"from {a} to {b} {per} beyond the knot: "
    if new == 0 or math.copysign(1.0, new) != math.copysign(1.0, slope):
        return s + "it changes sign"
    pa, pb = abs(float(a)), abs(float(b))
    return s + f"{100 * (pb - pa) / pa:+.0f}% in magnitude"


def term_sentence(coefficient: str, t: Term, estimate: float, base: Mapping | None = None,
                  knot_interval: Mapping | None = None) -> str:
    """A plain sentence for a term: what changes with what, and by how much.

    ``base`` maps the names of the model's other terms to their estimates (used to state a
    break as "from ... to ..."); ``knot_interval`` (a break's, from
    :func:`._forms.knot_interval`) states the knot as the interval the flight allows.
    """
    name = term_name(coefficient, t)
    base = dict(base or {})
    facs = sorted(t.factors, key=lambda f: _order_key(f[0]))
    if t.is_constant:
        return f"{name}: a constant offset of {estimate:+.4g} in {coefficient}."
    if t.kind == "break":
        ch = facs[0][0] if len(facs) == 1 else next(c for c, _ in facs if c in t.knot_dict)
        k = t.knot_dict[ch]
        lin = base.get(f"{coefficient}_{short_channel(ch)}")
        unit = "deg" if ch in ("alpha", "beta", "da", "de", "dr") else ""
        per = "per rad" if unit else "per unit"
        s = (f"{name}: {_derivative_phrase(coefficient, ch)} changes by {estimate:+.4g} {per} "
             f"beyond {_knot_phrase(ch, k, knot_interval, bool(unit))}")
        if lin is not None and lin != 0:
            s += " (" + break_change_phrase(lin, estimate, per) + ")"
        return s + "."
    if len(facs) == 1:
        ch, n = facs[0]
        if n == 1:
            return f"{name}: {_derivative_phrase(coefficient, ch)} = {estimate:.4g}."
        return (f"{name}: {_derivative_phrase(coefficient, ch)} changes with {_WHAT.get(ch, ch)} "
                f"(a term in {ch}^{_num(n)}: d{coefficient}/d{short_channel(ch)} changes by "
                f"{_num(n) * estimate:+.4g} {ch}^{_num(n - 1)}).")
    (c1, n1), rest = facs[0], facs[1:]
    others = " and ".join(_WHAT.get(c, c) for c, _ in rest)
    extra = "" if n1 == 1 else f" (and with {_WHAT.get(c1, c1)})"
    per = " ".join(f"{short_channel(c)}" + ("" if n == 1 else f"^{_num(n)}") for c, n in rest)
    return (f"{name}: {_derivative_phrase(coefficient, c1)} changes with {others}{extra}, "
            f"by {estimate:+.4g} per unit {per}.")


def linear_baseline(outputs: Sequence[str], available: Sequence[str]) -> Model:
    """The default model: Eqs. 1-3 for CY, Cl, Cn and CL(alpha), Cm(alpha, q*, de), each with a
    constant, restricted to the channels ``available``; other outputs get a constant and the
    lateral regressors."""
    avail = set(available)
    model = {}
    for c in outputs:
        regs = {**LATERAL_BASELINE, **LONGITUDINAL_BASELINE}.get(c, LATERAL_BASELINE["CY"])
        model[c] = [term()] + [term({r: 1}) for r in regs if r in avail]
    return model


def model_channels(model: Mapping) -> set[str]:
    """The measured channels a model needs (a separation term: alpha, from which its own
    channel is computed)."""
    return {ch for terms in model.values() for t in terms
            for ch in (("alpha",) if isinstance(t, SeparationRegressor) else t.channels)}


def model_to_json(model: Mapping, estimates: Mapping | None = None,
                  std_errors: Mapping | None = None, names_found: Sequence[str] = ()) -> dict:
    """JSON form of a model (module docstring); ``estimates`` / ``std_errors`` map term names."""
    est = dict(estimates or {})
    se = dict(std_errors or {})
    out = {}
    for c, terms in model.items():
        rows = []
        for t in terms:
            d = t.to_dict()
            n = term_name(c, t)
            d["name"] = n
            if n in est:
                d["estimate"] = float(est[n])
            if n in se:
                d["std_error"] = float(se[n])
            if n in names_found:
                d["found"] = True
            rows.append(d)
        out[c] = {"terms": rows}
    return {"coefficients": out}


def _separation_from_json(c: str, r: Mapping, where: str) -> SeparationRegressor:
    if r.get("factors", {"alpha": 1}) != {"alpha": 1}:
        raise AeroderivError(f"{where}: a separation's factors are {{\"alpha\": 1}}")
    p = r.get("parameters")
    if not isinstance(p, Mapping):
        raise AeroderivError(f"{where}: a separation needs parameters {{alpha_star, a1, tau2, "
                             "tau1}")
    t = separation_regressor(c, p, source=where)
    k = r.get("knot")
    if k is not None and (not isinstance(k, Mapping) or set(k) != {"alpha"}
                          or not isinstance(k["alpha"], (int, float))
                          or abs(k["alpha"] - t.parameter_dict["alpha_star"]) > 1e-12):
        raise AeroderivError(f"{where}: the knot must be {{\"alpha\": alpha_star}}")
    return t


def model_from_json(d, *, source: str = "terms") -> Model:
    """A model from its JSON form (``{"coefficients": {C: {"terms": [...]}}}``, or the shorter
    ``{C: [term, ...]}``)."""
    if not isinstance(d, Mapping):
        raise AeroderivError(f"{source}: expected a JSON object {{\"coefficients\": {{...}}}}")
    coefs = d.get("coefficients", d)
    if not isinstance(coefs, Mapping) or not coefs:
        raise AeroderivError(f"{source}: no coefficients given")
    model = {}
    for c, spec in coefs.items():
        rows = spec.get("terms") if isinstance(spec, Mapping) else spec
        if isinstance(rows, (str, bytes)) or not isinstance(rows, Sequence):
            raise AeroderivError(f"{source}: {c}: expected a list of terms")
        terms = []
        for i, r in enumerate(rows):
            where = f"{source}: {c} term {i}"
            if not isinstance(r, Mapping):
                raise AeroderivError(f"{where}: expected an object")
            unknown = sorted(set(r) - {"kind", "factors", "knot", "estimate", "std_error",
                                        "name", "found", "coefficient", "value", "parameters",
                                        "std_errors"})
            if unknown:
                raise AeroderivError(f"{where}: unknown field(s) {', '.join(unknown)}")
            if r.get("kind") == "separation":
                t = _separation_from_json(str(c), r, where)
            else:
                if "parameters" in r:
                    raise AeroderivError(f"{where}: parameters are only allowed for kind "
                                         "'separation'")
                t = term(r.get("factors"), r.get("kind", "term"), r.get("knot"), source=where)
            if t in terms:
                raise AeroderivError(f"{where}: term {term_name(c, t)} listed twice")
            terms.append(t)
        model[str(c)] = terms
    return model
