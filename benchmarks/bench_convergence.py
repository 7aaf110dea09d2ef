"""Convergence on the real ATTAS problem with the paper's networks.

Inputs beta, p*, r*, da, dr -> CY, Cl, Cn (the paper's data, Eq. 13 scaling), one network per
output 5 -> 1 -> 13 -> 1, trained together (``batch="outputs"``) from the initial weights
``fit_flight`` draws for seed 0. The cost is Eq. 15 summed over the three output networks
(= Eq. 15 of the three outputs together). Methods: SCG (ours, Sec. II.C), gradient descent (the
paper's "gradient learning"; learning rate picked from a grid by a short run), optimistix BFGS
and Levenberg-Marquardt (on the residuals), jaxopt LBFGS and NonlinearCG, all through
``aeroderiv_jax.train.train`` with default options, the same iteration budget, one after the
other in one process, each ``repeats`` times (median).

Reported: cost against iterations (at the iterations of the paper's Table 1 too) and against
wall time (timestamps at chunk ends, i.e. measured, not extrapolated); iterations, gradient
evaluations and seconds to reach targets f_best (1 + x), x = 1, 0.1, 0.01, where f_best is the
lowest final cost any method reached. Gradient evaluations to a target are exact for SCG (one
per pass plus one after each successful pass, read off the cost history: a failed pass repeats
the cost) and for gradient descent (one per iteration); for the other methods they are
pro rata of the run's total count.

Run alone: ``python -m benchmarks.bench_convergence [--quick]``.
"""

from __future__ import annotations

import time

import numpy as np

from ._common import OUTPUTS, fmt, log, med, paper_problem, setup_jax, table

NAME = "convergence"
METHODS = ("scg", "gd", "bfgs", "lm", "lbfgs", "ncg")
TABLE1_ITERS = (1, 500, 5000, 15000)
TARGET_FACTORS = (1.0, 0.1, 0.01)
#: optimistix's Levenberg-Marquardt costs ~100x an SCG iteration here (a dense solve per trial
#: point); it converges in far fewer iterations, so its budget is capped to keep the run short
LM_BUDGET = 1000


def _filled(history: np.ndarray) -> np.ndarray:
    """Forward-fill the NaN tail of each member's cost history (a stopped member keeps its cost)."""
    h = np.array(history, dtype=float)
    for row in h.reshape(-1, h.shape[-1]):
        last = np.flatnonzero(np.isfinite(row))
        if last.size:
            row[last[-1] + 1 :] = row[last[-1]]
    return h


def _scg_grads(history_member: np.ndarray, k: int) -> int:
    """Gradients SCG needed for its first k passes: 1 (step 1), 1 per pass, 1 more per pass
    after a successful one (step 2); a pass succeeded iff the cost changed."""
    h = history_member[: k + 1]
    success = np.r_[True, h[1:k] != h[: k - 1]] if k > 0 else np.array([], bool)
    return int(1 + k + success.sum())


def _first_reach(total: np.ndarray, target: float) -> int | None:
    idx = np.flatnonzero(total <= target)
    return int(idx[0]) if idx.size else None


def _one_run(train, prob, method, max_iters, chunk, options):
    stamps = []

    def cb(info):
        stamps.append((info.iteration, time.perf_counter()))

    res = train(prob["params1"], prob["Xn"], prob["Yn"], method=method, batch="outputs",
                max_iters=max_iters, chunk=chunk, callback=cb, **options)
    t_end = time.perf_counter()
    t0 = t_end - res.run_seconds
    return res, [(int(k), t - t0) for k, t in stamps]


def _pick_learning_rate(train, prob, grid, iters):
    """Largest-gain learning rate of ``grid`` after ``iters`` iterations (lowest total cost)."""
    scores = {}
    for lr in grid:
        r = train(prob["params1"], prob["Xn"], prob["Yn"], method="gd", batch="outputs",
                  max_iters=iters, learning_rate=lr)
        total = float(np.sum(r.cost)) if bool(np.all(r.ok)) else float("inf")
        scores[lr] = total
    best = min(scores, key=lambda lr: scores[lr])
    return best, scores


def run(quick: bool = False) -> dict:
    setup_jax()
    from aeroderiv_jax.train import Status, train

    max_iters = 100 if quick else 15000
    repeats = 1 if quick else 3  # the first run compiles; its run_seconds exclude that
    budget = {m: max_iters for m in METHODS}
    budget["lm"] = min(max_iters, LM_BUDGET)
    prob = paper_problem()
    grid = (1.0, 3.0) if quick else (0.1, 0.3, 1.0, 3.0, 10.0)
    log(f"[convergence] gradient descent learning rate from {grid}")
    lr, lr_scores = _pick_learning_rate(train, prob, grid, 50 if quick else 500)
    options = {m: {} for m in METHODS}
    options["gd"] = {"learning_rate": lr}

    out: dict = {
        "problem": {
            "source": prob["source"], "samples": prob["samples"], "outputs": list(OUTPUTS),
            "sizes": list(prob["sizes"]), "layout": prob["layout"], "init": "fit_flight seed 0",
        },
        "max_iters": max_iters,
        "budget": budget,
        "repeats": repeats,
        "gd_learning_rate": lr,
        "gd_learning_rate_scores": {str(k): v for k, v in lr_scores.items()},
        "methods": {},
    }
    for method in METHODS:
        n_it = budget[method]
        chunk = max(1, n_it // 50)
        log(f"[convergence] {method}: {n_it} iterations x {repeats}")
        runs = [_one_run(train, prob, method, n_it, chunk, options[method])
                for _ in range(repeats)]
        first = runs[0][0]
        res = runs[-1][0]
        hist = _filled(res.history)  # (3, max_iters + 1)
        total = hist.sum(axis=0)
        iters = np.asarray(res.iterations)
        k_run = int(iters.max())
        run_s = med([r.run_seconds for r, _ in runs])
        # chunk timestamps: median over repeats, per chunk end
        n_st = min(len(s) for _, s in runs)
        curve = []
        for j in range(n_st):
            k = runs[0][1][j][0]
            curve.append([k, med([s[j][1] for _, s in runs]), float(total[min(k, n_it)])])
        same = all(np.array_equal(np.asarray(r.history), np.asarray(res.history), equal_nan=True)
                   for r, _ in runs)
        out["methods"][method] = {
            "budget": n_it,
            "chunk": chunk,
            "options": options[method],
            "status": [Status(int(s)).name for s in np.asarray(res.status)],
            "iterations": iters.tolist(),
            "n_fun": np.asarray(res.n_fun).tolist(),
            "n_grad": np.asarray(res.n_grad).tolist(),
            "final_cost": np.asarray(res.cost).tolist(),
            "final_total": float(np.sum(res.cost)),
            "initial_total": float(total[0]),
            "compile_seconds": float(first.compile_seconds),
            "run_seconds": run_s,
            "run_seconds_repeats": [r.run_seconds for r, _ in runs],
            "seconds_per_iteration": run_s / max(k_run, 1),
            "repeats_identical": bool(same),
            "table1": {
                str(k): {"total": float(total[k]),
                         **{o: float(hist[i, k]) for i, o in enumerate(OUTPUTS)}}
                for k in TABLE1_ITERS if k <= n_it
            },
            "curve_iter_seconds_cost": curve,
            "cost_at_log_iters": {
                str(k): float(total[k])
                for k in sorted({0, 1, 2, 5, 10, 20, 50, 100, 200, 500, 1000, 2000, 5000, 10000,
                                 15000} | {n_it}) if k <= n_it
            },
            "_hist": hist,
        }

    best = min(m["final_total"] for m in out["methods"].values())
    out["best_final_total"] = best
    out["best_method"] = min(out["methods"], key=lambda m: out["methods"][m]["final_total"])
    targets = {f"{x:g}": best * (1.0 + x) for x in TARGET_FACTORS}
    out["targets"] = targets
    for method, m in out["methods"].items():
        hist = m.pop("_hist")
        total = hist.sum(axis=0)
        curve = np.array([[0, 0.0, total[0]]] + m["curve_iter_seconds_cost"], float)
        reach = {}
        for key, T in targets.items():
            k = _first_reach(total, T)
            if k is None:
                reach[key] = None
                continue
            done = [min(k, int(i)) for i in m["iterations"]]  # a stopped member adds nothing
            if method == "scg":
                grads = sum(_scg_grads(hist[i], d) for i, d in enumerate(done))
            elif method == "gd":
                grads = sum(1 + d for d in done)
            else:
                iters = np.maximum(np.asarray(m["iterations"]), 1)
                grads = float(np.sum(np.asarray(m["n_grad"]) * np.minimum(k / iters, 1.0)))
            seconds = float(np.interp(k, curve[:, 0], curve[:, 1]))
            reach[key] = {"iterations": k, "gradients": grads, "seconds": seconds}
        m["to_target"] = reach
    return out


def markdown(r: dict) -> str:
    tk = list(r["targets"])
    head = ["method", "final cost", "status", "iters", "ms/iter", "compile s"]
    head += [f"to {r['targets'][k]:.3g}: it / grads / s" for k in tk]
    rows = []
    for name, m in r["methods"].items():
        st = sorted(set(m["status"]))
        row = [name, m["final_total"], "/".join(st), max(m["iterations"]),
               m["seconds_per_iteration"] * 1e3, m["compile_seconds"]]
        for k in tk:
            t = m["to_target"][k]
            row.append("not reached" if t is None else
                       f"{t['iterations']} / {fmt(t['gradients'])} / {fmt(t['seconds'])}")
        rows.append(row)
    t1 = [k for k in map(str, TABLE1_ITERS) if k in r["methods"]["scg"]["table1"]]
    rows1 = []
    for name in ("gd", "scg"):
        m = r["methods"][name]
        for o in OUTPUTS:
            rows1.append([name, o] + [m["table1"][k][o] for k in t1])
    return "\n".join([
        f"Problem: {r['problem']['source']}, {r['problem']['samples']} samples, "
        f"{r['problem']['outputs']} one network each {r['problem']['sizes']}; budget "
        f"{r['max_iters']} iterations (lm {r['budget']['lm']}), run time median of "
        f"{r['repeats']} repeats; cost = Eq. 15 "
        f"summed over the 3 networks; targets f_best (1 + x), f_best = {r['best_final_total']:.4g} "
        f"({r['best_method']}); gradient descent learning rate {r['gd_learning_rate']:g} "
        "(best of a grid).",
        "",
        table(head, rows),
        "",
        "Cost per output network at the iterations of the paper's Table 1:",
        "",
        table(["method", "output"] + [f"iter {k}" for k in t1], rows1),
    ])


if __name__ == "__main__":
    from ._common import main_single

    main_single(run, markdown)
