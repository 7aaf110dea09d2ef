"""Naming the missing effect: candidate terms from the network's scores, forward selection.

Each channel pair the network's PDM Hessians rank high becomes candidate terms
(:func:`candidate_forms`: a product x_i x_j; for i = j the powers x_i^2, x_i^3 and a slope
break whose knot is found by profile least squares, :func:`_profile_knot`); the form of a pair
is chosen on equal footing by the BIC of a regression with AR(p) errors, the knot counted as a
parameter (:func:`compare_forms`), with the runner-up and its margin reported, the knot's
interval between the flown amplitudes (:func:`knot_interval`), and where power and break cannot
be told apart, the amplitude that would separate them. Channels absent from the baseline
are proposed as linear terms by the first derivatives. Forward selection per coefficient
(:func:`select_terms`): the candidate with the largest prewhitened-GLS/HAC t statistic
(:func:`._stats.term_test`) is added when |t| passes the threshold, its least-squares and GLS
estimates agree in sign (both are consistent when the term is right; opposite signs mark a
proxy fitted to the residuals' slow part) AND the term lowers the hv-block cross-validation
error (:func:`._stats.hv_block_cv`) AND it lowers the coefficient's RMS gap by at least
:data:`._checks.MIN_GAP_REDUCTION`; repeat. Then every term found is checked again in the
final model (:func:`final_statistics`: its prewhitened-GLS t among all the terms, and the gap
it closes when dropped from them); one that no longer passes is dropped, and the check is
repeated. A named term whose part orthogonal to the model
correlates with another candidate's by |r| >= :data:`ALIAS_CORRELATION` is reported with that
alias (the flight cannot tell them apart).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np
import scipy.stats
from jaxtyping import Float

from .._errors import AeroderivError
from ..sim._terms import Term, evaluate_term, term
from ._checks import MIN_GAP_REDUCTION
from ._records import DiscoverConfig, Found, Proposal
from ._stats import (ar_filter, ar_regression_bic, diff_noise_std, gram_condition, hv_block_cv, ols,
                     prewhitened_fit, segment_bounds, term_test)
from ._terms import design_matrix, term_name

__all__ = ["MAX_CONDITION", "ALIAS_CORRELATION", "FORM_DECISIVE", "check_rank", "candidate_forms",
           "proposals", "compare_forms", "flown_levels", "knot_interval", "select_terms",
           "gap_reduction", "covariance_name", "final_statistics"]

#: designs whose column-scaled condition number exceeds this are treated as collinear
#: (cond^2 * eps = 1e-6: six digits of the Gram matrix left)
MAX_CONDITION = 1e5

#: the share of the samples a knot needs on either side of it (and at least 10)
KNOT_SUPPORT = 0.01

#: a control held this long (s) at one value is a flown level (plateau)
HOLD_S = 0.5

#: BIC difference between the best form of a pair and the runner-up at which the flight
#: decides between them (Kass & Raftery 1995: above 10, "very strong"; a Bayes factor above
#: e^5 = 148); below it the report says the two cannot be told apart at the flown amplitudes
FORM_DECISIVE = 10.0

#: a candidate whose part orthogonal to the model correlates this much with the named term's
#: explains the data almost as well: the flight cannot tell the two apart
ALIAS_CORRELATION = 0.9


def check_rank(A: Float[np.ndarray, "samples terms"], c: str, terms: Sequence[Term]) -> None:
    if gram_condition(A) > MAX_CONDITION:
        raise AeroderivError(f"{c}: the model's terms are collinear on this flight "
                             f"({', '.join(term_name(c, t) for t in terms)}); drop one")


def _knot_range(x):
    """(lo, hi) of the knots a hinge of ``x`` may have: at least :data:`KNOT_SUPPORT` of the
    samples (and 10) on either side of the knot in |x|, so that both slopes are seen."""
    ax = np.sort(np.abs(np.asarray(x, float)))
    m = max(10, int(math.ceil(KNOT_SUPPORT * ax.size)))
    if ax.size <= 2 * m:
        return None
    return float(ax[m - 1]), float(ax[-m - 1])


def _profile_knot(A, x, y, n_knots):
    """The knot k of the hinge sign(x) max(|x| - k, 0) that minimises the least-squares SSE of
    y on [A, hinge], over a grid of ``n_knots`` between the ends of :func:`_knot_range` (every
    knot with enough samples on both sides; not quantiles of |x|, which on a flight that mostly
    flies other manoeuvres stop short of the larger amplitudes), then refined."""
    rng = _knot_range(x)
    if rng is None or not rng[1] > rng[0]:
        return None, np.inf
    lo, hi = rng
    ax = np.abs(x)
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


def flown_levels(x, segments, dt: float, hold_s: float = HOLD_S) -> list[float]:
    """The values of |x| at which ``x`` was held (plateaus of a control input): runs of at
    least ``hold_s`` seconds whose sample-to-sample changes stay within the signal's noise
    (4 sqrt(2) times :func:`._stats.diff_noise_std`, at least 1e-9 of max |x|); each run's median
    |x|, runs closer than 0.5% of max |x| merged. Empty for a channel that is never held."""
    x = np.asarray(x, float)
    top = float(np.max(np.abs(x))) if x.size else 0.0
    if not top > 0:
        return []
    tol = max(4 * math.sqrt(2) * diff_noise_std(x, segments), 1e-9 * top)
    w = max(3, int(round(hold_s / dt)))
    levels = []
    for a, b in segment_bounds(len(x), segments):
        held = np.abs(np.diff(x[a:b])) <= tol
        i = 0
        while i < held.size:
            if not held[i]:
                i += 1
                continue
            j = i
            while j < held.size and held[j]:
                j += 1
            if j - i + 1 >= w:
                levels.append(float(np.median(np.abs(x[a + i:a + j + 1]))))
            i = j
    levels.sort()
    merged = []
    for v in levels:
        if merged and v - merged[-1][-1] <= 0.005 * top:
            merged[-1].append(v)
        else:
            merged.append([v])
    return [float(np.median(g)) for g in merged]


def knot_interval(A, x, y, segments, ar, levels, n_grid: int = 200, level: float = 0.95) -> dict:
    """What the flight says about the knot of a break in ``x`` (added to the design ``A``).

    The profile likelihood of the knot under the AR(p) error model ``ar`` (the break's own,
    from :func:`._stats.ar_regression_bic`): y, A and the hinge at every knot of a grid over
    :func:`_knot_range` (and at every flown level) filtered by 1 - sum a_i z^-i, SSE_w(k) of
    the filtered least squares; the ``level`` interval is every k with
    SSE_w(k) <= SSE_min (1 + chi2_1(level) / (n_w - p)) (its hull). Flown amplitudes only
    bracket a knot: between two held levels the hinge changes only on the ramps, so the
    interval is widened to the flown levels (``levels``, :func:`flown_levels`) on either side.
    Returns {"best", "profile": [lo, hi], "between": [lower level, upper level] (None ends:
    below the lowest or above the highest flown level), "level"}."""
    rng = _knot_range(x)
    ax = np.abs(np.asarray(x, float))
    grid = np.unique(np.concatenate([np.linspace(rng[0], rng[1], n_grid),
                                     [v for v in levels if rng[0] < v < rng[1]]]))
    H = np.sign(x)[:, None] * np.maximum(ax[:, None] - grid[None, :], 0.0)
    Z, _ = ar_filter(np.column_stack([y, A, H]), np.asarray(ar, float), segments)
    yf, Af, Hf = Z[:, 0], Z[:, 1:1 + A.shape[1]], Z[:, 1 + A.shape[1]:]
    _, r, xi = ols(Af, yf)
    Hr = Hf - Af @ (xi @ (Af.T @ Hf))
    hh = np.einsum("ij,ij->j", Hr, Hr)
    ok = hh > 1e-12 * max(1.0, float(np.sum(np.asarray(x) ** 2)))
    sse = np.full(grid.size, np.inf)
    sse[ok] = float(r @ r) - (Hr[:, ok].T @ r) ** 2 / hh[ok]
    i = int(np.argmin(sse))
    dof = Z.shape[0] - A.shape[1] - 1
    cut = sse[i] * (1.0 + float(scipy.stats.chi2.ppf(level, 1)) / dof)
    inside = grid[sse <= cut]
    lo, hi = float(inside.min()), float(inside.max())
    tol = 1e-9 * max(1.0, float(ax.max()))
    below = [v for v in levels if v <= lo + tol]
    above = [v for v in levels if v >= hi - tol]
    return {"best": float(grid[i]), "profile": [lo, hi],
            "between": [below[-1] if below else None, above[0] if above else None],
            "level": level}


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


def _materialise(t: Term, A, data, y, n_knots):
    """(term with its knot, column) for a candidate form; None when unusable."""
    if t.kind == "break":
        ch = t.factors[0][0]
        k, _ = _profile_knot(A, data[ch], y, n_knots)
        if k is None:
            return None
        t = term({ch: 1}, "break", {ch: k})
    col = np.asarray(evaluate_term(t, data), float)
    if not np.all(np.isfinite(col)) or np.ptp(col) == 0:
        return None
    if gram_condition(np.column_stack([A, col])) > MAX_CONDITION:
        return None
    return t, col


def _channel_part(terms, theta, ch, u):
    """The model's part in channel ``ch`` alone at values ``u``: the constant and every term
    whose only channel is ``ch``."""
    out = np.zeros_like(u)
    for t, v in zip(terms, theta):
        if t.is_constant:
            out = out + v
        elif set(t.channels) == {ch}:
            out = out + v * evaluate_term(t, {ch: u})
    return out


def _separating_amplitude(terms, A, y, best, other, ch, data, levels):
    """Where the best form and the runner-up of a pair (x, x), each fitted with the model by
    least squares, differ most within the flown range of x: {"amplitude": |x|, "difference":
    in the coefficient, "noise_sd": residual sd of the best fit}. At the flown levels the two
    agree (that is why the flight cannot tell them apart); the amplitude returned is what to
    fly."""
    x = np.asarray(data[ch], float)
    top = float(np.max(np.abs(x)))
    u = np.linspace(-top, top, 801)
    parts, sd = [], None
    for f in (best, other):
        th, r, _ = ols(np.column_stack([A, f["col"]]), y)
        parts.append(_channel_part(list(terms) + [f["term"]], th, ch, u))
        sd = sd if sd is not None else float(np.sqrt(np.mean(r**2)))
    d = parts[0] - parts[1]
    # the fits share the flown levels: measure the difference against its mean there
    if levels:
        at = np.concatenate([np.interp(np.array(levels), u, d), np.interp(-np.array(levels), u, d)])
        d = d - np.mean(at)
    i = int(np.argmax(np.abs(d)))
    return {"amplitude": float(abs(u[i])), "difference": float(abs(d[i])), "noise_sd": sd}


def compare_forms(c, forms, terms, A, data, y, segments, dt, cfg) -> dict | None:
    """The form of a proposal chosen among its candidate terms (a product, or for a channel
    pair (x, x) the powers x^2, x^3 and a slope break) on equal footing: each form is fitted
    with the model as a regression with AR(p) errors (p by BIC), and its BIC counts every
    parameter, the knot of a break included, on the innovations of the same samples
    (:func:`._stats.ar_regression_bic`). The lowest BIC wins; the report keeps every form's
    score, the runner-up and the margin, and whether the margin decides (>=
    :data:`FORM_DECISIVE`). For a break: the knot's interval (:func:`knot_interval`). Where the
    margin does not decide between a power and a break: the amplitude that would separate
    them (:func:`_separating_amplitude`). None when no form is usable."""
    scored = []
    for f in forms:
        if f in terms:
            continue
        m = _materialise(f, A, data, y, cfg.n_knots)
        if m is None:
            continue
        t, col = m
        crit = ar_regression_bic(np.column_stack([A, col]), y, segments, max_order=cfg.ar_order,
                                 extra_parameters=1 if t.kind == "break" else 0)
        scored.append({"term": t, "col": col, "crit": crit})
    if not scored:
        return None
    scored.sort(key=lambda z: z["crit"]["bic"])
    best = scored[0]
    b0 = best["crit"]["bic"]
    scores = [{"name": term_name(c, z["term"]), "bic": z["crit"]["bic"],
               "delta_bic": z["crit"]["bic"] - b0, "ar_order": int(len(z["crit"]["ar"])),
               "parameters": z["crit"]["k"],
               **({"knot": z["term"].knot_dict} if z["term"].kind == "break" else {})}
              for z in scored]
    form = {"criterion": FORM_CRITERION, "scores": scores, "runner_up": None,
            "delta_bic": None, "decided": True}
    if len(scored) > 1:
        form["runner_up"] = scores[1]["name"]
        form["delta_bic"] = scores[1]["delta_bic"]
        form["decided"] = bool(scores[1]["delta_bic"] >= FORM_DECISIVE)
    chans = set(best["term"].channels)
    if len(chans) == 1:
        ch = next(iter(chans))
        levels = flown_levels(data[ch], segments, dt)
        form["levels"] = levels
        if best["term"].kind == "break":
            ki = knot_interval(A, data[ch], y, segments, best["crit"]["ar"], levels)
            form["knot"] = ki
            # the knot named is the best of the likelihood profile (the least-squares profile
            # only seeded the AR model): the term, its column and score follow it
            t = term({ch: 1}, "break", {ch: ki["best"]})
            col = np.asarray(evaluate_term(t, data), float)
            if gram_condition(np.column_stack([A, col])) <= MAX_CONDITION:
                best["term"], best["col"] = t, col
                scores[0]["knot"] = t.knot_dict
        if not form["decided"]:
            form["separate_at"] = _separating_amplitude(terms, A, y, best, scored[1], ch, data,
                                                        levels)
    return {"best": best, "others": scored[1:], "form": form}


#: how the form of a pair is chosen (recorded in the report)
FORM_CRITERION = ("BIC of the model with the form as a regression with AR(p) errors (p by BIC), "
                  "every parameter counted (the knot of a break too), on the innovations of the "
                  "same samples for every form; decided when the runner-up's BIC is higher by "
                  f">= {FORM_DECISIVE:g}")


def _test_proposal(c, prop, terms, A, data, y, segments, cfg, dt, allforms):
    """The proposal's best form (:func:`compare_forms`), tested; None when no form is usable."""
    cmp = compare_forms(c, prop.forms, terms, A, data, y, segments, dt, cfg)
    if cmp is None:
        return None
    for z in [cmp["best"]] + cmp["others"]:
        allforms.append((z["term"], z["col"], z["crit"]["bic"]))
    tt, col = cmp["best"]["term"], cmp["best"]["col"]
    aug = np.column_stack([A, col])
    res = term_test(A, col, y, segments, max_order=cfg.ar_order)
    th_w, r_w, xi = ols(aug, y)
    se_w = math.sqrt(float(r_w @ r_w) / (len(y) - aug.shape[1]) * xi[-1, -1])
    return {"prop": prop, "term": tt, "col": col, "test": res,
            "t_white": float(th_w[-1] / se_w) if se_w > 0 else math.inf,
            "ols_estimate": float(th_w[-1]), "form": cmp["form"],
            "form_terms": {z["term"] for z in cmp["others"]},
            "forms": [s["name"] for s in cmp["form"]["scores"]]}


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
        allforms = []
        tested = [z for z in (_test_proposal(c, p, terms, A, data, y, segments, cfg, dt,
                                             allforms) for p in remaining) if z is not None]
        if not tested:
            break
        tested.sort(key=lambda z: -abs(z["test"]["t"]))
        chosen = None
        cv0 = hv_block_cv(A, y, segments, block=block, gap=gap)
        for cand in tested:
            row = {"coefficient": c, "name": term_name(c, cand["term"]),
                   "pair": list(cand["prop"].pair), "score": cand["prop"].score,
                   "forms_compared": cand["forms"],
                   "form_scores": cand["form"]["scores"], "t": cand["test"]["t"],
                   "t_white": cand["t_white"], "ar_order": cand["test"]["ar_order"],
                   "hac_lag": cand["test"]["lag"], "threshold": threshold, "accepted": False}
            # least squares and prewhitened GLS are both consistent when the term is right:
            # estimates of opposite sign mean a proxy fitted to the residuals' slow part
            agree = np.sign(cand["ols_estimate"]) == np.sign(cand["test"]["estimate"])
            row["ols_gls_agree"] = bool(agree)
            red = gap_reduction(A, cand["col"], y)
            row["gap_reduction"] = red
            if (chosen is None and abs(cand["test"]["t"]) >= threshold and agree
                    and red >= MIN_GAP_REDUCTION):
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
                           _aliases(c, A, chosen, [f for f in allforms
                                                   if f[0] not in chosen["form_terms"]]),
                           chosen["form"]))
        remaining = [p for p in remaining if p is not chosen["prop"]]
    while found:
        fin = final_statistics(c, terms, [f.term for f in found], data, y, segments, cfg)
        bad = [f for f in found if abs(fin[f.term]["t"]) < threshold
               or fin[f.term]["gap_reduction"] < MIN_GAP_REDUCTION]
        if not bad:
            found = [f._replace(final=fin[f.term]) for f in found]
            break
        worst = min(bad, key=lambda f: min(abs(fin[f.term]["t"]) / threshold,
                                           fin[f.term]["gap_reduction"] / MIN_GAP_REDUCTION))
        terms.remove(worst.term)
        found.remove(worst)
        name = term_name(c, worst.term)
        for row in rows:
            if row["accepted"] and row["name"] == name:
                row["accepted"] = False
                row["dropped"] = (f"in the final model t = {fin[worst.term]['t']:.2f} and the gap "
                                  f"falls by {100 * fin[worst.term]['gap_reduction']:.1f}% "
                                  f"(needed: |t| >= {threshold:.2f} and >= "
                                  f"{100 * MIN_GAP_REDUCTION:g}%)")
    return terms, found, rows


def gap_reduction(A: Float[np.ndarray, "samples terms"], col: Float[np.ndarray, " samples"],
                  y: Float[np.ndarray, " samples"]) -> float:
    """1 - RMS(y ~ [A, col]) / RMS(y ~ A): the fraction of the RMS gap (least squares) that the
    column closes."""
    _, r0, _ = ols(A, y)
    _, r1, _ = ols(np.column_stack([A, col]), y)
    s0 = float(r0 @ r0)
    return 1.0 - math.sqrt(float(r1 @ r1) / s0) if s0 > 0 else 0.0


def covariance_name(ar_order: int, lag: int) -> str:
    """How the standard error of a named term's estimate is computed (the one its t uses)."""
    return (f"prewhitened GLS (AR({ar_order}) errors), Newey-West HAC covariance (Bartlett, "
            f"lag {lag})")


def final_statistics(c: str, terms: Sequence[Term], found: Sequence[Term],
                     data: Mapping[str, np.ndarray], y: np.ndarray, segments, cfg) -> dict:
    """Each term of ``found`` in the final model ``terms``: {term: {estimate, std_error, t
    (= estimate / std_error), ar_order, lag, covariance (its name), base ({name: GLS estimate}
    of every term of the model), t_white (least squares with white-noise standard error),
    gap_reduction (the RMS gap the term closes when dropped from the model and the others
    refitted, :func:`gap_reduction`)}}. The estimates and their covariance are those of the
    test: least squares prewhitened by an AR(p) model of the residuals with a Newey-West
    covariance (:func:`._stats.prewhitened_fit`)."""
    A = design_matrix(terms, data)
    fit = prewhitened_fit(A, y, segments, max_order=cfg.ar_order)
    th_w, r_w, xi = ols(A, y)
    s2 = float(r_w @ r_w) / (len(y) - A.shape[1])
    p, lag = int(len(fit["ar"])), int(fit["lag"])
    base = {term_name(c, t): float(v) for t, v in zip(terms, fit["theta"])}
    out = {}
    for tt in found:
        k = list(terms).index(tt)
        est, se = float(fit["theta"][k]), float(fit["std_error"][k])
        se_w = math.sqrt(s2 * xi[k, k])
        others = [j for j in range(A.shape[1]) if j != k]
        out[tt] = {"estimate": est, "std_error": se, "t": est / se if se > 0 else math.inf,
                   "ar_order": p, "lag": lag, "covariance": covariance_name(p, lag),
                   "base": base, "t_white": float(th_w[k] / se_w) if se_w > 0 else math.inf,
                   "gap_reduction": gap_reduction(A[:, others], A[:, k], y)}
    return out


def _aliases(c, A, chosen, allforms):
    """Other candidate terms that the flight cannot tell apart from the chosen term
    (``chosen``: {"term", "col"}): [(name, correlation)] of their columns, both with the
    model's terms projected out. The other forms of the chosen term's own pair are not passed
    here: :func:`compare_forms` weighed them by likelihood, and reports a form it cannot tell
    apart (a correlation near 1 between a power and a break can still hide a difference of
    many noise standard deviations)."""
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
