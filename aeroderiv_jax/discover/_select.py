"""Naming the missing effect: candidate terms from the network's scores, forward selection.

Each channel pair the network's PDM Hessians rank high becomes candidate terms
(:func:`candidate_forms`: a product x_i x_j; for i = j the powers x_i^2, x_i^3 and a slope
break whose knot is found by profile least squares, :func:`_profile_knot`); the form of a pair
is chosen by BIC with the residuals' effective sample size. Channels absent from the baseline
are proposed as linear terms by the first derivatives. Forward selection per coefficient
(:func:`select_terms`): the candidate with the largest prewhitened-GLS/HAC t statistic
(:func:`._stats.term_test`) is added when |t| passes the threshold, its least-squares and GLS
estimates agree in sign (both are consistent when the term is right; opposite signs mark a
proxy fitted to the residuals' slow part) AND the term lowers the hv-block cross-validation
error (:func:`._stats.hv_block_cv`); repeat. A named term whose part orthogonal to the model
correlates with another candidate's by |r| >= :data:`ALIAS_CORRELATION` is reported with that
alias (the flight cannot tell them apart).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np
from jaxtyping import Float

from .._errors import AeroderivError
from ..sim._terms import Term, evaluate_term, term
from ._records import DiscoverConfig, Found, Proposal
from ._stats import autocovariance, gram_condition, hv_block_cv, ols, term_test
from ._terms import design_matrix, term_name

__all__ = ["MAX_CONDITION", "ALIAS_CORRELATION", "check_rank", "candidate_forms", "proposals",
           "select_terms"]

#: designs whose column-scaled condition number exceeds this are treated as collinear
#: (cond^2 * eps = 1e-6: six digits of the Gram matrix left)
MAX_CONDITION = 1e5

#: a candidate whose part orthogonal to the model correlates this much with the named term's
#: explains the data almost as well: the flight cannot tell the two apart
ALIAS_CORRELATION = 0.9


def check_rank(A: Float[np.ndarray, "samples terms"], c: str, terms: Sequence[Term]) -> None:
    if gram_condition(A) > MAX_CONDITION:
        raise AeroderivError(f"{c}: the model's terms are collinear on this flight "
                             f"({', '.join(term_name(c, t) for t in terms)}); drop one")


def _profile_knot(A, x, y, n_knots):
    """The knot k of the hinge sign(x) max(|x| - k, 0) that minimises the least-squares SSE of
    y on [A, hinge], over a grid between the 20% and 95% quantiles of |x|, then refined."""
    ax = np.abs(x)
    lo, hi = np.quantile(ax, 0.2), np.quantile(ax, 0.95)
    if not hi > lo:
        return None, np.inf
    _, yr, xtx_inv = ols(A, y)

    def sse(k):
        h = np.sign(x) * np.maximum(ax - k, 0.0)
        h = h - A @ (xtx_inv @ (A.T @ h))
        hh = h @ h
        if hh <= 1e-12 * max(1.0, float(np.sum(x * x))):
            return np.inf
        return float(yr @ yr - (h @ yr) ** 2 / hh)

    grid = np.linspace(lo, hi, n_knots)
    vals = np.array([sse(k) for k in grid])
    i = int(np.argmin(vals))
    a, b = grid[max(i - 1, 0)], grid[min(i + 1, n_knots - 1)]
    fine = np.linspace(a, b, 21)
    fv = np.array([sse(k) for k in fine])
    j = int(np.argmin(fv))
    return float(fine[j]), float(fv[j])


def candidate_forms(ci: str, cj: str) -> list[Term]:
    """Candidate terms of a channel pair: x_i x_j, or for i = j: x^2, x^3 and a slope break
    (its knot still to be found: ``knot = {ch: nan}``)."""
    if ci != cj:
        return [term({ci: 1, cj: 1})]
    return [term({ci: 2}), term({ci: 3}), Term(((ci, 1.0),), "break", ((ci, float("nan")),))]


def proposals(k: int, model_c: Sequence[Term], channels: Sequence[str],
              scores2: Float[np.ndarray, "outputs inputs inputs"],
              scores1: Float[np.ndarray, "outputs inputs"], cfg: DiscoverConfig
              ) -> list[Proposal]:
    """The proposals for output ``k``: the ``max_pairs`` best-scored channel pairs and the
    ``max_linear`` best-scored channels without a linear term in ``model_c``."""
    props = []
    n = len(channels)
    pairs = [(scores2[k, i, j], i, j) for i in range(n) for j in range(i, n)]
    pairs.sort(key=lambda z: -z[0])
    for s, i, j in pairs[: cfg.max_pairs]:
        props.append(Proposal((channels[i], channels[j]), float(s),
                              tuple(candidate_forms(channels[i], channels[j]))))
    in_model = {t.channels[0] for t in model_c if t.is_linear}
    lin = [(scores1[k, j], j) for j in range(n) if channels[j] not in in_model]
    lin.sort(key=lambda z: -z[0])
    for s, j in lin[: cfg.max_linear]:
        props.append(Proposal((channels[j],), float(s), (term({channels[j]: 1}),)))
    return props


def _effective_n(r, segments):
    g = autocovariance(r, segments, 1)
    rho = float(np.clip(g[1] / g[0], 0.0, 0.999)) if g[0] > 0 else 0.0
    return max(10.0, len(r) * (1 - rho) / (1 + rho))


def _materialise(t: Term, A, data, y, n_knots):
    """(term with its knot, column, ols sse) for a candidate form."""
    if t.kind == "break":
        ch = t.factors[0][0]
        k, sse = _profile_knot(A, data[ch], y, n_knots)
        if k is None:
            return None
        t = term({ch: 1}, "break", {ch: k})
        col = evaluate_term(t, data)
        if gram_condition(np.column_stack([A, col])) > MAX_CONDITION:
            return None
        return t, col, sse
    col = evaluate_term(t, data)
    aug = np.column_stack([A, col])
    if gram_condition(aug) > MAX_CONDITION:
        return None
    th, r, _ = ols(aug, y)
    return t, col, float(r @ r)


def _test_proposal(c, prop, terms, A, data, y, segments, n_eff, cfg, allforms):
    """The proposal's best form by BIC, tested; None when no form is usable."""
    forms = []
    for f in prop.forms:
        if f in terms:
            continue
        m = _materialise(f, A, data, y, cfg.n_knots)
        if m is None or not np.all(np.isfinite(m[1])) or np.ptp(m[1]) == 0:
            continue
        k_extra = 2 if m[0].kind == "break" else 1
        bic = n_eff * math.log(max(m[2], 1e-300)) + k_extra * math.log(n_eff)
        forms.append((bic, m))
        allforms.append(m)
    if not forms:
        return None
    forms.sort(key=lambda z: z[0])
    tt, col, _ = forms[0][1]
    aug = np.column_stack([A, col])
    if gram_condition(aug) > MAX_CONDITION:
        return None
    res = term_test(A, col, y, segments, max_order=cfg.ar_order)
    th_w, r_w, xi = ols(aug, y)
    se_w = math.sqrt(float(r_w @ r_w) / (len(y) - aug.shape[1]) * xi[-1, -1])
    return {"prop": prop, "term": tt, "col": col, "test": res,
            "t_white": float(th_w[-1] / se_w) if se_w > 0 else math.inf,
            "ols_estimate": float(th_w[-1]), "forms": [term_name(c, f[1][0]) for f in forms]}


def select_terms(c: str, model_c: Sequence[Term], data: Mapping[str, np.ndarray],
                 props: Sequence[Proposal], segments: Sequence[int], threshold: float,
                 cfg: DiscoverConfig, dt: float
                 ) -> tuple[list[Term], list[Found], list[dict]]:
    """Forward selection for coefficient ``c`` (module docstring). Returns the terms (the
    model's and those found), the :class:`Found` records and a report row per candidate
    tested."""
    y = data[c]
    terms = list(model_c)
    found, rows = [], []
    remaining = list(props)
    block = max(5, int(round(cfg.cv_block_s / dt)))
    gap = max(0, int(round(cfg.cv_gap_s / dt)))
    for _ in range(cfg.max_effects):
        if not remaining:
            break
        A = design_matrix(terms, data)
        _, r0, _ = ols(A, y)
        n_eff = _effective_n(r0, segments)
        allforms = []
        tested = [z for z in (_test_proposal(c, p, terms, A, data, y, segments, n_eff, cfg,
                                             allforms) for p in remaining) if z is not None]
        if not tested:
            break
        tested.sort(key=lambda z: -abs(z["test"]["t"]))
        chosen = None
        cv0 = hv_block_cv(A, y, segments, block=block, gap=gap)
        for cand in tested:
            row = {"coefficient": c, "name": term_name(c, cand["term"]),
                   "pair": list(cand["prop"].pair), "score": cand["prop"].score,
                   "forms_compared": cand["forms"], "t": cand["test"]["t"],
                   "t_white": cand["t_white"], "ar_order": cand["test"]["ar_order"],
                   "hac_lag": cand["test"]["lag"], "threshold": threshold, "accepted": False}
            # least squares and prewhitened GLS are both consistent when the term is right:
            # estimates of opposite sign mean a proxy fitted to the residuals' slow part
            agree = np.sign(cand["ols_estimate"]) == np.sign(cand["test"]["estimate"])
            row["ols_gls_agree"] = bool(agree)
            if chosen is None and abs(cand["test"]["t"]) >= threshold and agree:
                cv1 = hv_block_cv(np.column_stack([A, cand["col"]]), y, segments, block=block,
                                  gap=gap)
                row["cv_sse_before"], row["cv_sse_after"] = cv0, cv1
                if cv1 < cv0:
                    chosen = cand
                    row["accepted"] = True
            rows.append(row)
        if chosen is None:
            break
        terms.append(chosen["term"])
        found.append(Found(c, chosen["term"], chosen["prop"], chosen["test"], chosen["t_white"],
                           _aliases(c, A, chosen, allforms)))
        remaining = [p for p in remaining if p is not chosen["prop"]]
    return terms, found, rows


def _aliases(c, A, chosen, allforms):
    """Other candidate forms that the flight cannot tell apart from the chosen term
    (``chosen``: {"term", "col"}): [(name, correlation)] of their columns, both with the
    model's terms projected out."""
    _, rc, xi = ols(A, chosen["col"])
    out = []
    for t, col, _ in allforms:
        if t == chosen["term"]:
            continue
        _, r, _ = ols(A, col)
        den = math.sqrt(float(r @ r) * float(rc @ rc))
        if den > 0:
            rho = float(r @ rc) / den
            if abs(rho) >= ALIAS_CORRELATION:
                out.append({"name": term_name(c, t), "correlation": rho,
                            "channels": sorted(t.channels)})
    return out
