"""Throughput of a multi-seed study (32 seeds) against 32 sequential runs.

The benchmarks' ATTAS problem (the paper's records where present, else the simulated twin):
inputs beta, p*, r*, da, dr -> CY, Cl, Cn, one 5 -> 1 -> 13 -> 1 network per output, 32 seeds
drawn as ``aeroderiv fit --seeds 32`` draws them, SCG with gtol = 0 (every network does every
iteration). Contenders, interleaved round-robin, medians of repeats, compilation excluded:

* ``sequential_per_seed``: 32 calls of ``train(params_s, Xn, Yn, batch="outputs")``, what a
  user runs one seed at a time; ``sequential_per_network``: 96 calls of ``train(..., batch=None)``
  (a lone network keeps SCG's ``lax.cond``). The faster of the two is the baseline.
* ``study_vmap_autodiff``: ``study`` with every seed in one vmapped block on one device and the
  autodiff cost (``train.cost``): the "quick vmap" a user would write first;
* ``study_vmap_fused``: the same with the fused kernel (:func:`aeroderiv_jax.study.fused_cost`);
* ``study_blocked_1dev``: fused kernel, cache-sized seed blocks (the CPU default), one device;
* ``study_default``: what ``study`` does by default here: fused kernel, default block, the seed
  axis sharded over every device (on this CPU: 2 host devices, i.e. both cores);
* ``study_default_float32``: the same in float32.

Throughput = seeds x iterations / seconds (``StudyResult.run_seconds`` for the studies, the wall
time of the calls for the sequential runs). CPU seconds (all threads) are recorded beside: on a
shared machine they show the work each contender does whatever the load. A ``jax.profiler``
trace of the default study gives the share of each kind of operation (what bounds it).

Run: ``python -m benchmarks.bench_study [--quick] [--json OUT] [--host-devices N]`` (or
``python benchmarks/bench_study.py ...``). On a CPU it measures in a child process started
with ``XLA_FLAGS=--xla_force_host_platform_device_count=N`` (default 2), which has to be set
before JAX starts; on a GPU the devices are the GPUs.
"""

from __future__ import annotations

import argparse
import collections
import glob
import gzip
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

try:
    from ._common import REPO, log, machine_info, med, paper_problem, ratio, setup_jax, table
except ImportError:  # run as a script: python benchmarks/bench_study.py
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    from benchmarks._common import REPO, log, machine_info, med, paper_problem, ratio, setup_jax, table

NAME = "study"
SEEDS = 32
AIM = 1.5


def _contenders(prob, iterations, S):
    """name -> callable returning (seconds, result) for one timed call."""
    import numpy as np

    from aeroderiv_jax.fitting import prepare_arrays
    from aeroderiv_jax.study import StudyConfig, seed_keys, study
    from aeroderiv_jax.train import train

    flight = prob["flight"]
    X, Y = prepare_arrays(flight, ("beta", "pstar", "rstar", "da", "dr"), ("CY", "Cl", "Cn"))
    keys = seed_keys(0, S)
    Xn, Yn = prob["Xn"], prob["Yn"]
    P = prob["params"]
    per_seed = [tuple(w[s] for w in P) for s in range(S)]
    nets = [(tuple(w[s, o] for w in P), o) for s in range(S) for o in range(3)]
    opts = dict(method="scg", max_iters=iterations, chunk=iterations, gtol=0.0)
    cfg = StudyConfig(iterations=iterations, chunk=iterations, method_options=(("gtol", 0.0),))

    def seq_per_seed():
        t0 = time.perf_counter()
        out = [train(p, Xn, Yn, batch="outputs", **opts) for p in per_seed]
        return time.perf_counter() - t0, out[-1]

    def seq_per_network():
        t0 = time.perf_counter()
        out = [train(p, Xn, Yn[:, o:o + 1], **opts) for p, o in nets]
        return time.perf_counter() - t0, out[-1]

    def st(c, mesh="auto"):
        def f():
            r = study(keys, (X, Y), c, mesh=mesh, statistics=False)
            return r.run_seconds, r
        return f

    return {
        "sequential_per_seed": seq_per_seed,
        "sequential_per_network": seq_per_network,
        "study_vmap_autodiff": st(cfg.replace(kernel="autodiff", block=S), None),
        "study_vmap_fused": st(cfg.replace(block=S), None),
        "study_blocked_1dev": st(cfg, None),
        "study_default": st(cfg),
        "study_default_float32": st(cfg.replace(dtype="float32")),
    }, (X, Y, keys, cfg), np


def _profile(X, Y, keys, cfg) -> dict:
    """Share of the op time of the default study by kind of operation (jax.profiler trace)."""
    import jax

    from aeroderiv_jax.study import study

    study(keys, (X, Y), cfg, statistics=False)
    with tempfile.TemporaryDirectory(prefix="study-trace-") as d:
        with jax.profiler.trace(d):
            study(keys, (X, Y), cfg, statistics=False)
        files = glob.glob(d + "/**/*.trace.json.gz", recursive=True)
        if not files:
            return {"error": "no trace written"}
        events = json.load(gzip.open(files[0]))["traceEvents"]
    tot = collections.Counter()
    calls = collections.Counter()
    for e in events:
        if e.get("ph") != "X":
            continue
        name = e["name"]
        if (name.startswith("$") or "Execute" in name or "Pjit" in name or name.startswith("while")
                or "Await" in name or name.startswith("end:") or "call" in name.lower()
                or name.startswith("ProcessSteps") or "Thunk" in name):
            continue
        tot[name] += e["dur"]
        calls[name] += 1
    total = sum(tot.values()) or 1.0
    groups = collections.Counter()
    for name, us in tot.items():
        n = name.lower()
        if "tanh" in n:
            g = "tanh (forward activations)"
        elif "dot" in n or "ynn" in n or "gemm" in n or "matmul" in n:
            g = "matrix products"
        elif "copy" in n or "transpose" in n:
            g = "copies / transposes"
        elif "reduce" in n:
            g = "reductions"
        else:
            g = "other element-wise (backward sweep, SCG vector updates)"
        groups[g] += us
    top = [{"op": k, "ms": v / 1e3, "calls": calls[k]} for k, v in tot.most_common(12)]
    n_it = cfg.iterations * len(keys)
    return {"share_pct": {g: 100.0 * v / total for g, v in groups.most_common()},
            "op_ms_total": total / 1e3, "op_calls_per_seed_iteration": sum(calls.values()) / n_it,
            "top_ops": top}


_BURN = "import time\nt=time.perf_counter()\ns=0\nfor i in range(6_000_000): s+=i\n"


def effective_cores(n: int = 2) -> float:
    """How many cores this machine gives us right now: the wall time of one CPU-bound process
    divided by that of ``n`` running at once, times ``n`` (n on an idle machine, ~1 when the
    other cores are busy with someone else's work)."""
    def wall(k):
        t0 = time.perf_counter()
        procs = [subprocess.Popen([sys.executable, "-c", _BURN]) for _ in range(k)]
        for p in procs:
            p.wait()
        return time.perf_counter() - t0

    one = min(wall(1) for _ in range(2))
    many = min(wall(n) for _ in range(2))
    return n * one / many


def measure(quick: bool) -> dict:
    jax = setup_jax()
    iterations = 50 if quick else 200
    repeats = 3 if quick else 5
    prob = paper_problem(seeds=SEEDS)
    fns, (X, Y, keys, cfg), np = _contenders(prob, iterations, SEEDS)
    log(f"bench_study: {SEEDS} seeds x 3 networks, {iterations} SCG iterations, {prob['samples']} samples, "
        f"{len(jax.devices())} {jax.devices()[0].platform} device(s); warm-up (compiles) ...")
    last = {}
    for name, f in fns.items():  # warm-up: every executable compiled before timing
        t0 = time.perf_counter()
        f()
        log(f"  warm-up {name}: {time.perf_counter() - t0:.1f} s")
    wall = {k: [] for k in fns}
    cpu = {k: [] for k in fns}
    for r in range(repeats):
        for name, f in fns.items():
            c0 = time.process_time()
            sec, res = f()
            cpu[name].append(time.process_time() - c0)
            wall[name].append(sec)
            last[name] = res
        log(f"  repeat {r + 1}/{repeats}: " + ", ".join(f"{k} {v[-1]:.2f} s" for k, v in wall.items()))
    cores = effective_cores(2)
    log(f"  effective cores available now: {cores:.2f} of 2")
    work = SEEDS * iterations
    rows = {}
    for name in fns:
        m = med(wall[name])
        rows[name] = {"median_s": m, "min_s": min(wall[name]), "times_s": wall[name],
                      "cpu_median_s": med(cpu[name]), "seed_iterations_per_s": work / m}
        if name.startswith("study"):
            rows[name]["block"] = last[name].block
            rows[name]["devices"] = last[name].n_devices
            rows[name]["ok_seeds"] = int(last[name].ok.sum())
    base_name = min(("sequential_per_seed", "sequential_per_network"), key=lambda k: rows[k]["median_s"])
    base = rows[base_name]["median_s"]
    for name in rows:
        rows[name]["throughput_ratio_vs_sequential"] = ratio(base, rows[name]["median_s"])
        rows[name]["cpu_ratio_vs_sequential"] = ratio(rows[base_name]["cpu_median_s"], rows[name]["cpu_median_s"])
    log("  profiling the default study ...")
    prof = _profile(X, Y, keys, cfg)
    head = rows["study_default"]["throughput_ratio_vs_sequential"]
    cmd = "python -m benchmarks.bench_study" + (" --quick" if quick else "")
    return {
        "command": cmd,
        "machine": machine_info(),
        "problem": {"source": prob["source"], "samples": prob["samples"], "seeds": SEEDS,
                    "networks_per_seed": 3, "sizes": list(prob["sizes"]), "iterations": iterations},
        "repeats": repeats,
        "effective_cores_available": cores,
        "baseline": base_name,
        "contenders": rows,
        "headline": {"study_default_vs_sequential": head, "aim": AIM,
                     "met": bool(head is not None and head >= AIM)},
        "profile_default_study": prof,
    }


def markdown(res: dict) -> str:
    rows = []
    for name, r in res["contenders"].items():
        rows.append([name, r.get("devices", 1), r.get("block", "-"), r["median_s"], r["min_s"],
                     r["seed_iterations_per_s"], r["throughput_ratio_vs_sequential"], r["cpu_median_s"]])
    h = res["headline"]
    m = res["machine"]
    lines = [
        f"Multi-seed study, {res['problem']['seeds']} seeds x 3 networks (5-1-13-1), "
        f"{res['problem']['iterations']} SCG iterations, {res['problem']['samples']} samples "
        f"({res['problem']['source']}); {m.get('cpu')}, {m.get('usable_cores')} cores, "
        f"load {m.get('load_average_1_5_15')}, effective cores free for this run "
        f"{res.get('effective_cores_available', float('nan')):.2f}, backend {m.get('jax_backend')} x {m.get('jax_devices')}. "
        f"Command: `{res['command']}`.",
        "",
        table(["contender", "devices", "block", "median s", "min s", "seed-it/s", "x sequential", "CPU s"], rows),
        "",
        f"Default study against the faster sequential form ({res['baseline']}): "
        f"**{h['study_default_vs_sequential']:.2f}x** (aim {h['aim']}x: {'met' if h['met'] else 'missed'}).",
    ]
    prof = res.get("profile_default_study", {})
    if "share_pct" in prof:
        lines += ["", "Op time of the default study by kind: " + "; ".join(
            f"{k} {v:.0f} %" for k, v in prof["share_pct"].items())
            + f" ({prof['op_calls_per_seed_iteration']:.0f} op calls per seed-iteration)."]
    return "\n".join(lines)


def run(quick: bool = False, host_devices: int = 2) -> dict:
    """Measure in a child process whose XLA_FLAGS give ``host_devices`` CPU devices."""
    with tempfile.TemporaryDirectory(prefix="bench-study-") as tmp:
        out = os.path.join(tmp, "study.json")
        env = dict(os.environ)
        flags = env.get("XLA_FLAGS", "")
        if "xla_force_host_platform_device_count" not in flags:
            env["XLA_FLAGS"] = (flags + f" --xla_force_host_platform_device_count={host_devices}").strip()
        cmd = [sys.executable, "-m", "benchmarks.bench_study", "--child", "--json", out]
        if quick:
            cmd.append("--quick")
        proc = subprocess.run(cmd, cwd=REPO, env=env)
        if proc.returncode != 0 or not os.path.exists(out):
            raise RuntimeError(f"bench_study child failed with exit code {proc.returncode}")
        with open(out) as f:
            res = json.load(f)
    res["command"] = "python -m benchmarks.bench_study" + (" --quick" if quick else "")
    return res


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="50 iterations, 3 repeats (a few minutes)")
    ap.add_argument("--json", metavar="OUT", help="write the result to OUT")
    ap.add_argument("--host-devices", type=int, default=2,
                    help="CPU host devices for the sharded study (default 2: both cores here)")
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        res = measure(args.quick)
    else:
        res = run(args.quick, args.host_devices)
    print(markdown(res))
    if args.json:
        Path(args.json).write_text(json.dumps(res, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
