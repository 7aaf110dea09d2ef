"""Benchmark: recall and false discoveries of the discovery workflow against
forward stepwise regression with an ordinary partial F test (F_in = 20) and sparse regression
(PySINDy's STLSQ; the own implementation :func:`aeroderiv_jax.discover._baselines.stlsq` when PySINDy is
not installed), on the hidden-effect suite's flights and noise conditions, white and coloured.

Both baselines get the same candidate library: every monomial of degree 1 to 3 of the candidate
channels (alpha, beta, p*, q*, r*, da, de, dr) that is not a baseline term, added to the forced
baseline (the paper's Eqs. 1-3; CL(alpha), Cm(alpha, q*, de)). STLSQ (PySINDy's default ridge
alpha = 0.05, columns normalised to unit RMS) has its threshold chosen per coefficient by 5-fold
contiguous-block cross-validation over a geometric grid with the one-standard-error rule, as a
user would tune it. A discovery is a library term selected (over all five coefficients);
recall counts the hidden term selected exactly (a slope break is in no polynomial library: its
polynomial stand-ins count as false discoveries). The workflow's own
results are read from the suite's JSON (benchmarks/discover_suite.py, same flights and seeds).

    python benchmarks/bench_discover_baselines.py [--size full|small]
        [--suite benchmarks/results/discover_suite.json] [-o benchmarks/results/discover_baselines.json]
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402
from pathlib import Path  # noqa: E402

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402

from aeroderiv_jax._io import atomic_write_json, provenance  # noqa: E402
from aeroderiv_jax.discover import (EFFECTS, NOISE_CONDITIONS, add_noise,  # noqa: E402
                                    linear_baseline, suite_flight, term_name)
from aeroderiv_jax.discover._baselines import (polynomial_library,  # noqa: E402
                                               stepwise_regression, stlsq)
from aeroderiv_jax.discover._terms import CANDIDATE_CHANNELS, design_matrix  # noqa: E402

OUTPUTS = ("CY", "Cl", "Cn", "CL", "Cm")

try:
    import pysindy as ps

    STLSQ_IMPL = f"PySINDy {ps.__version__} STLSQ"
except ImportError:  # pragma: no cover - depends on the bench extra
    ps = None
    STLSQ_IMPL = "own STLSQ (aeroderiv_jax.discover._baselines.stlsq; PySINDy not installed)"


def _stlsq_fit(F0, L, y, thr):
    if ps is None:
        return stlsq(F0, L, y, threshold=thr)["selected"]
    M = np.column_stack([F0, L])
    s = np.sqrt(np.mean(M**2, axis=0))
    s[s == 0] = 1.0
    opt = ps.STLSQ(threshold=thr, alpha=0.05, max_iter=20)  # PySINDy's default ridge
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        opt.fit(M / s, y[:, None])
    coef = opt.coef_[0]
    return [int(i) - F0.shape[1] for i in np.flatnonzero(coef != 0) if i >= F0.shape[1]]


def _cv_threshold(F0, L, y, grid, folds=5):
    """The largest threshold whose cross-validation error is within one standard error of the
    smallest (the one-standard-error rule of Hastie, Tibshirani & Friedman): 5 contiguous
    folds."""
    n = len(y)
    edges = np.linspace(0, n, folds + 1).astype(int)
    cv = []
    for thr in grid:
        errs = []
        for a, b in zip(edges[:-1], edges[1:]):
            tr = np.ones(n, bool)
            tr[a:b] = False
            sel = _stlsq_fit(F0[tr], L[tr], y[tr], thr)
            M = np.column_stack([F0, L[:, sel]])
            th = np.linalg.lstsq(M[tr], y[tr], rcond=None)[0]
            errs.append(float(np.sum((y[~tr] - M[~tr] @ th) ** 2)))
        cv.append((sum(errs), np.std(errs) * np.sqrt(folds)))
    i = int(np.argmin([c[0] for c in cv]))
    limit = cv[i][0] + cv[i][1]
    return max(thr for thr, c in zip(grid, cv) if c[0] <= limit)


def baselines_on(flight):
    chans = [c for c in CANDIDATE_CHANNELS if c in flight and np.ptp(flight[c]) > 0]
    base = linear_baseline(OUTPUTS, chans)
    lib_all = polynomial_library(chans, 3)
    out = {"stepwise": [], "stlsq": []}
    for c in OUTPUTS:
        lib = [t for t in lib_all if t not in base[c]]
        F0 = design_matrix(base[c], flight.channels)
        L = design_matrix(lib, flight.channels)
        y = flight[c]
        sw = stepwise_regression(F0, L, y, f_in=20.0)
        out["stepwise"] += [term_name(c, lib[k]) for k in sw["selected"]]
        grid = np.geomspace(1e-3, 1.0, 10) * np.std(y)
        thr = _cv_threshold(F0, L, y, grid)
        out["stlsq"] += [term_name(c, lib[k]) for k in _stlsq_fit(F0, L, y, thr)]
    return out


def _score(named, effect):
    return {"named": named, "recall": bool(effect in named) if effect else False,
            "false": len([n for n in named if n != effect])}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--size", choices=("full", "small"), default="full")
    ap.add_argument("--suite", default="benchmarks/results/discover_suite.json")
    ap.add_argument("-o", "--output", default="benchmarks/results/discover_baselines.json")
    args = ap.parse_args(argv)
    rows = []
    t0 = time.perf_counter()
    for effect in list(EFFECTS) + [None]:
        flight0 = suite_flight(effect, size=args.size)
        for frac, tau in NOISE_CONDITIONS:
            fl = add_noise(flight0, frac, tau, seed=1)
            row = {"effect": effect or "clean", "fraction": frac, "tau": tau}
            for m, named in baselines_on(fl).items():
                row[m] = _score(named, effect)
            rows.append(row)
            print(f"{row['effect']:>14} {100 * frac:.0f}% tau={tau}: " + "; ".join(
                f"{m}: recall={v['recall']} false={v['false']}" for m, v in row.items()
                if isinstance(v, dict)), flush=True)
    # the workflow's own results on the same flights and noise draws (suite JSON, seed 1)
    if Path(args.suite).is_file():
        ours = {(r["effect"], r["fraction"], r["tau"]): r["named"]
                for r in json.loads(Path(args.suite).read_text())["rows"] if r.get("seed", 1) == 1}
        for row in rows:
            key = (row["effect"], row["fraction"], row["tau"])
            if key in ours:
                row["discover"] = _score(ours[key], None if row["effect"] == "clean" else row["effect"])
    out = {"rows": rows, "stlsq": STLSQ_IMPL, "size": args.size,
           "total_s": time.perf_counter() - t0, "provenance": provenance(config=vars(args))}
    atomic_write_json(Path(args.output), out)
    print()
    print(markdown(rows))
    return 0


def markdown(rows) -> str:
    methods = [m for m in ("discover", "stepwise", "stlsq") if all(m in r for r in rows)]
    label = {"discover": "this workflow", "stepwise": "stepwise F (F_in = 20)",
             "stlsq": f"sparse regression ({STLSQ_IMPL})"}
    lines = ["| method | noise | recall (of 5 effects) | false discoveries, effect flights (mean) "
             "| false discoveries, clean flight |", "|---|---|---|---|---|"]
    for m in methods:
        for white in (True, False):
            for frac in sorted({r["fraction"] for r in rows}):
                rs = [r for r in rows if (r["tau"] == 0) == white and r["fraction"] == frac]
                eff = [r for r in rs if r["effect"] != "clean"]
                cl = [r for r in rs if r["effect"] == "clean"]
                noise = f"{100 * frac:.0f}% " + ("white" if white else "tau 0.5 s")
                lines.append(f"| {label[m]} | {noise} | {sum(r[m]['recall'] for r in eff)}/{len(eff)} | "
                             f"{np.mean([r[m]['false'] for r in eff]):.1f} | "
                             f"{', '.join(str(r[m]['false']) for r in cl)} |")
    return "\n".join(lines)


if __name__ == "__main__":
    sys.exit(main())
