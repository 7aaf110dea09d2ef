"""Seeds trained together (vmap) against one run after another.

1, 8, 32 and 128 seeds (``--quick``: 1, 8, 32), the ATTAS problem with the paper's networks (3 output networks 5 -> 1 -> 13 -> 1 per seed),
initial weights as ``fit_flight`` draws them for S seeds. Contenders, side by side:

* ``vmap``: all S seeds x 3 outputs in one ``train(..., batch="seeds_outputs")`` call, as
  ``fit_flight`` runs a study;
* ``sequential``: one ``train`` call per network (S x 3 calls, ``batch=None``), the fastest
  way to run them one after another here (a single network keeps SCG's ``lax.cond``, which vmap
  turns into computing both branches);
* ``sequential_per_seed``: one ``train(..., batch="outputs")`` call per seed (S calls), what
  ``fit_flight`` with one seed at a time would do.

Throughput = network-iterations per second (S x 3 x iterations / wall seconds, compilation
excluded: every executable is compiled by a warm-up call first; the wall time includes what a
user pays per call). gtol = 0 so that every network does every iteration.

Run alone: ``python -m benchmarks.bench_seeds [--quick]``.
"""

from __future__ import annotations

import numpy as np

from ._common import interleaved, log, med, paper_problem, ratio, setup_jax, table

NAME = "seeds"
SEEDS = (1, 8, 32, 128)
QUICK_SEEDS = (1, 8, 32)


def run(quick: bool = False) -> dict:
    setup_jax()
    from aeroderiv_jax.train import train

    n = 20 if quick else 100
    repeats = 2 if quick else 3
    base = paper_problem(seeds=1)
    Xn, Yn = base["Xn"], base["Yn"]
    res: dict = {
        "problem": {"source": base["source"], "samples": base["samples"],
                    "sizes": list(base["sizes"]), "networks_per_seed": 3},
        "iterations": n,
        "repeats": repeats,
        "seeds": {},
    }
    opts = dict(method="scg", max_iters=n, chunk=n, gtol=0.0)
    for S in QUICK_SEEDS if quick else SEEDS:
        # the initial weights fit_flight(FitConfig(seeds=S)) would train
        prob = paper_problem(seeds=S, flight=base["flight"], source=base["source"])
        P = prob["params"]  # (S, 3, ...)
        nets = [tuple(w[s, o] for w in P) for s in range(S) for o in range(3)]
        per_seed = [tuple(w[s] for w in P) for s in range(S)]

        def vmapped(P=P):
            return train(P, Xn, Yn, batch="seeds_outputs", **opts)

        def sequential(nets=nets):
            return [train(p, Xn, Yn[:, i % 3 : i % 3 + 1], **opts) for i, p in enumerate(nets)]

        def sequential_per_seed(per_seed=per_seed):
            return [train(p, Xn, Yn, batch="outputs", **opts) for p in per_seed]

        log(f"[seeds] S={S}: {n} iterations x {repeats} repeats")
        last: dict = {}
        t = interleaved({"vmap": vmapped, "sequential": sequential,
                         "sequential_per_seed": sequential_per_seed}, repeats, results=last)
        work = S * 3 * n
        thr = {k: work / med(v) for k, v in t.items()}
        # same answer: vmapped equals sequential network by network
        cv = np.asarray(last["vmap"].cost).reshape(-1)
        cs = np.array([float(np.asarray(r.cost).reshape(-1)[0]) for r in last["sequential"]])
        rel = np.abs(cv - cs) / np.abs(cs)
        res["seeds"][str(S)] = {
            "seconds": {k: {"median": med(v), "repeats": v} for k, v in t.items()},
            "throughput_network_iters_per_s": thr,
            "vmap_over_sequential": ratio(thr["vmap"], thr["sequential"]),
            "vmap_over_sequential_per_seed": ratio(thr["vmap"], thr["sequential_per_seed"]),
            "rel_cost_difference_vmap_vs_sequential": {"max": float(rel.max()),
                                                       "median": float(np.median(rel))},
        }
    return res


def markdown(r: dict) -> str:
    rows = []
    for S, d in r["seeds"].items():
        th = d["throughput_network_iters_per_s"]
        rows.append([int(S), th["vmap"], th["sequential"], th["sequential_per_seed"],
                     d["vmap_over_sequential"], d["vmap_over_sequential_per_seed"],
                     d["rel_cost_difference_vmap_vs_sequential"]["median"],
                     d["rel_cost_difference_vmap_vs_sequential"]["max"]])
    return "\n".join([
        f"Problem: {r['problem']['source']}, 3 networks {r['problem']['sizes']} per seed, "
        f"{r['iterations']} SCG iterations, wall time median of {r['repeats']} interleaved "
        "repeats (compilation excluded). Throughput in network-iterations per second. Last "
        "columns: relative difference of the final costs, vmapped against sequential, network "
        "by network (the same arithmetic in another order; SCG amplifies rounding).",
        "",
        table(["seeds", "vmap", "sequential (per network)", "sequential (per seed)",
               "vmap / sequential", "vmap / per seed", "cost diff. median", "max"], rows),
    ])


if __name__ == "__main__":
    from ._common import main_single

    main_single(run, markdown)
