"""train() as a Python loop over jitted chunks against one chunk.

A chunked run (progress bar, Ctrl-C between chunks) executes the same compiled
``lax.while_loop`` as a one-chunk run, continuing the same state, but returns to Python after
every chunk: a dispatch of the executable and a device-to-host copy of the status and the cost.
This measures what that costs on the ATTAS problem with the paper's networks (3 output networks
5 -> 1 -> 13 -> 1 trained together, ``batch="outputs"``, SCG, gtol = 0 so that every run does
all its iterations): ``TrainResult.run_seconds`` (compilation excluded; the executables are
shared by every chunk size, compiled by the warm-up), contenders interleaved, medians of the
repeats, throughput ratio chunked / one chunk. The iterates are checked to be identical.

Run alone: ``python -m benchmarks.bench_chunking [--quick]``.
"""

from __future__ import annotations

import math

import numpy as np

from ._common import interleaved, log, med, paper_problem, ratio, setup_jax, table

NAME = "chunking"


def run(quick: bool = False) -> dict:
    setup_jax()
    from aeroderiv_jax.train import train
    from aeroderiv_jax.train._train import _DEFAULT_CHUNKS, _MIN_CHUNK

    n = 300 if quick else 3000
    repeats = 3 if quick else 5
    prob = paper_problem(seeds=1)
    Xn, Yn, p0 = prob["Xn"], prob["Yn"], prob["params1"]
    default_chunk = max(_MIN_CHUNK, math.ceil(n / _DEFAULT_CHUNKS))
    chunks = {"one chunk": n, f"default ({default_chunk})": default_chunk, "100": 100, "20": 20}

    def runner(c):
        return lambda: train(p0, Xn, Yn, batch="outputs", method="scg", max_iters=n, chunk=c,
                             gtol=0.0)

    log(f"[chunking] {n} iterations x {repeats} repeats, chunks {list(chunks.values())}")
    last: dict = {}
    t = interleaved({k: runner(c) for k, c in chunks.items()}, repeats,
                    timer={k: (lambda r: r.run_seconds) for k in chunks}, results=last)
    ref = last["one chunk"]
    same = {k: bool(np.array_equal(np.asarray(r.history), np.asarray(ref.history), equal_nan=True))
            for k, r in last.items()}
    base = med(t["one chunk"])
    empty = _empty_chunk_seconds(p0, Xn, Yn, n)
    per_iter = base / n
    return {
        "empty_chunk_seconds": empty,
        "seconds_per_iteration": per_iter,
        "overhead_per_chunk_in_iterations": empty / per_iter,
        "overhead_fraction_default_chunk": empty / (default_chunk * per_iter),
        "problem": {"source": prob["source"], "samples": prob["samples"],
                    "sizes": list(prob["sizes"]), "networks": 3},
        "iterations": n,
        "repeats": repeats,
        "settings": {
            k: {
                "chunk": c,
                "chunks": math.ceil(n / c),
                "run_seconds": {"median": med(t[k]), "repeats": t[k]},
                "iterations_per_s": n / med(t[k]),
                "throughput_vs_one_chunk": ratio(base, med(t[k])),
                "same_iterates": same[k],
            }
            for k, c in chunks.items()
        },
    }


def _empty_chunk_seconds(p0, Xn, Yn, n: int, calls: int = 200) -> float:
    """What train() pays per chunk beyond the iterations: dispatch of the chunk executable and
    the host copy of status and cost, timed on chunks of zero iterations (median)."""
    import time

    import jax
    import jax.numpy as jnp

    from aeroderiv_jax.train import ScgConfig
    from aeroderiv_jax.train._train import _compiled

    dt = Xn.dtype
    Xj = jnp.asarray(Xn, dt)
    Yj = jnp.asarray(np.asarray(Yn).T[:, :, None], dt)
    gain = jnp.asarray(1.0, dt)
    params = tuple(jnp.asarray(w, dt) for w in p0)
    (start_c, advance_c), _ = _compiled("scg", ScgConfig(gtol=0.0), "outputs", n, None,
                                        params, Xj, Yj, gain)
    carry = jax.block_until_ready(start_c(params, Xj, Yj, gain))
    k0 = jnp.int32(0)
    times = []
    for _ in range(calls):
        t0 = time.perf_counter()
        new = jax.block_until_ready(advance_c(carry, k0, Xj, Yj, gain))
        np.asarray(new.state.status), np.asarray(new.state.cost)
        times.append(time.perf_counter() - t0)
    return med(times)


def markdown(r: dict) -> str:
    rows = [[k, d["chunk"], d["chunks"], d["run_seconds"]["median"], d["iterations_per_s"],
             d["throughput_vs_one_chunk"], d["same_iterates"]] for k, d in r["settings"].items()]
    return "\n".join([
        f"Problem: {r['problem']['source']}, 3 networks {r['problem']['sizes']} trained together "
        f"(batch=\"outputs\"), {r['iterations']} SCG iterations, run_seconds median of "
        f"{r['repeats']} interleaved repeats (compilation excluded). Throughput ratio 1.0 = no "
        "cost for returning to Python between chunks. A chunk of zero iterations (dispatch + "
        f"host copy of status and cost) takes {r['empty_chunk_seconds'] * 1e6:.0f} us = "
        f"{r['overhead_per_chunk_in_iterations']:.3f} iterations "
        f"({r['seconds_per_iteration'] * 1e3:.2f} ms each): "
        f"{100 * r['overhead_fraction_default_chunk']:.3f}% of the default chunk.",
        "",
        table(["setting", "chunk", "chunks", "run s", "iterations/s", "throughput / one chunk",
               "same iterates"], rows),
    ])


if __name__ == "__main__":
    from ._common import main_single

    main_single(run, markdown)
