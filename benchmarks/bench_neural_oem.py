"""Neural output error on the ATTAS twin (accuracy against the truth and the OEM's bound) and its
speed on the paper's records.

**Twin** (``python -m benchmarks.bench_neural_oem --draws K``): for noise draws 0 .. K-1 of the
twin (noise as measured on the records, ``ATTAS_NOISE``), on each draw

* the paper's coefficient fit (``fit_flight`` on the whole flight through the paper's chain,
  ``--seeds`` networks, ``--iterations`` SCG iterations): the **chain PDM** (its derivatives over
  the flight, as ``benchmarks/twin_noise.py``) and the start of the next step;
* **neural OE**: those networks trained by output error inside ``lateral_6dof``'s equations
  (:func:`aeroderiv_jax.neural_oem.train_output_error`, ``--oe-iterations`` SCG iterations,
  initial states estimated) on the Ail and Rud manoeuvres' measured states (the OEM column's
  data, :func:`aeroderiv_jax.reproduce.measured_states_flight`); its PDM over those samples;
* the **OEM** (``lateral_6dof``, Table 2's OEM column) with its Cramer-Rao bound, and the
  **EEM** through the paper's chain.

Per derivative with |truth| >= 0.04: the truth, each method's mean over the draws, its bias in %
of the truth with the standard error of that mean, its scatter (std over the draws, ddof 1, %),
and the neural OE's scatter over the OEM's mean CRB (the aims: mean within 0.3% of the
truth, scatter <= 1.3 CRB), and the neural OE's and the OEM's scatter over the OEM's mean bound
with the inputs' noise carried in (``oem(..., input_noise="estimate")``, the levels read off each
draw: the bound whose premise the twin's noisy inputs meet; benchmarks/README.md, "The
output-error method on the twin"). ``--jobs J`` runs the draws in J processes (each draw is a
function of its seed: the same numbers).

**Speed** (``--speed``): a training of ``--oe-iterations`` (3000) SCG iterations, ``--seeds``
networks, on the paper's Ail1 and Rud1 records (``--attas DIR``, default ``../shared/data/attas``)
from the coefficient fit on Elv1+Ail1+Rud1: compile seconds, seconds per iteration, the compiled
chunk program's memory (XLA's analysis) and the process's peak resident memory, with and without
``jax.checkpoint`` (``--no-checkpoint`` adds the run without), and the load average.

    python -m benchmarks.bench_neural_oem [--draws K] [--seeds S] [--iterations N]
        [--oe-iterations M] [--jobs J] [-o OUT.json]
    python -m benchmarks.bench_neural_oem --speed [--attas DIR] [--oe-iterations 3000]

The speed part is also ``python -m benchmarks --only neural_oem`` (``run(quick)``); the twin part
is not (an accuracy study of hours on 2 cores). Prints Markdown for benchmarks/README.md.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import resource  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402

from aeroderiv_jax.aircraft import ATTAS  # noqa: E402
from aeroderiv_jax.derivs import method_tables  # noqa: E402
from aeroderiv_jax.eem import eem, eem_table  # noqa: E402
from aeroderiv_jax.fitting import FitConfig, fit_flight  # noqa: E402
from aeroderiv_jax.flight import coefficients_from_raw  # noqa: E402
from aeroderiv_jax.neural_oem import NeuralOemConfig, neural_oem_tables, train_output_error  # noqa: E402
from aeroderiv_jax.oem import lateral_6dof_data  # noqa: E402
from aeroderiv_jax.reproduce import fit_lateral_6dof, measured_states_flight  # noqa: E402
from aeroderiv_jax.sim import simulate_flight  # noqa: E402

BIAS_AIM_PCT = 0.3
SCATTER_AIM = 1.3
METHODS = ("neural OE", "OEM", "chain PDM", "EEM")


def _summary(E, T, crb=None) -> dict:
    E, T = np.asarray(E, float), np.asarray(T, float)
    n = E.shape[0]
    sd = E.std(0, ddof=1) if n > 1 else np.full(T.shape, np.nan)
    out = {"mean": E.mean(0), "bias_pct": 100 * (E.mean(0) / T - 1),
           "bias_se_pct": 100 * sd / np.sqrt(n) / np.abs(T), "scatter_pct": 100 * sd / np.abs(T)}
    if crb is not None:
        out["scatter_over_oem_crb"] = sd / np.asarray(crb, float)
    return {k: v.tolist() for k, v in out.items()}


def one_draw(seed: int, keys, fit_config: FitConfig, oe_config: NeuralOemConfig, noise=True) -> dict:
    raw = simulate_flight(ATTAS, seed=seed, **({} if noise else {"noise": None}))
    coef = coefficients_from_raw(raw, ATTAS, chain="paper")
    of = measured_states_flight(raw, coef, ATTAS)
    oem_res, segs = fit_lateral_6dof(of, ATTAS, input_noise="estimate")
    e = eem_table(eem(coef))["EEM"]
    start = fit_flight(coef, fit_config)
    chain = method_tables(start.model, start.X, start.Y, methods=("PDM",))["PDM"]
    res = train_output_error(start.model, lateral_6dof_data(of, ATTAS, segments=segs, ay=oe_config.ay),
                             ATTAS, oe_config)
    neural = neural_oem_tables(res)["PDM"]
    return {
        "neural OE": [neural[k]["avg"] for k in keys], "OEM": [oem_res.estimates[k] for k in keys],
        "chain PDM": [chain[k]["avg"] for k in keys], "EEM": [e[k]["avg"] for k in keys],
        "oem_crb": [oem_res.crb[k] for k in keys],
        "oem_crb_input_noise": [oem_res.crb_input_noise[k] for k in keys],
        "oe_status": res.status.tolist(), "oe_cost": res.cost.tolist(),
        "oe_iterations": res.iterations.tolist(),
        "oe_start_cost": res.start_cost.tolist(), "oe_seconds_per_iteration": res.seconds_per_iteration,
        "oe_compile_seconds": res.compile_seconds, "oem_status": oem_res.status.name,
    }


def _draw_job(args):
    """One draw in a worker process (``--jobs``): the same function, the same numbers."""
    jax.config.update("jax_enable_x64", True)
    return one_draw(*args)


def run_twin(draws: int = 12, seeds: int = 1, iterations: int = 3000, oe_iterations: int = 300,
             log=print, oe_method: str = "scg", ay: str = "cg", oe_tol: float | None = None,
             jobs: int = 1) -> dict:
    t0 = time.perf_counter()
    truth = simulate_flight(ATTAS, seed=0, noise=None).meta["truth"]
    keys = [k for k in truth if k[:2] in ("CY", "Cl", "Cn") and abs(truth[k]) >= 0.04]
    T = [truth[k] for k in keys]
    fc = FitConfig(iterations=iterations, seeds=seeds)
    oc = NeuralOemConfig(iterations=oe_iterations, method=oe_method, ay=ay,
                         **({} if oe_tol is None else {"tol": oe_tol}))
    def done(r, row, n):
        log(f"  draw {r + 1} done, {n}/{draws} ({time.perf_counter() - t0:.0f} s; output error "
            f"{row['oe_seconds_per_iteration'] * 1e3:.0f} ms/iteration, status "
            f"{row['oe_status']}, iterations {row['oe_iterations']})")

    if jobs > 1:  # each draw is a function of its seed: the rows do not depend on the jobs
        import concurrent.futures as cf
        import multiprocessing as mp

        by_draw = {}
        with cf.ProcessPoolExecutor(jobs, mp_context=mp.get_context("spawn")) as ex:
            futs = {ex.submit(_draw_job, (r, keys, fc, oc)): r for r in range(draws)}
            for fut in cf.as_completed(futs):
                by_draw[futs[fut]] = fut.result()
                done(futs[fut], by_draw[futs[fut]], len(by_draw))
        rows = [by_draw[r] for r in range(draws)]
    else:
        rows = []
        for r in range(draws):
            rows.append(one_draw(r, keys, fc, oc))
            done(r, rows[-1], r + 1)
    crb = np.mean([x["oem_crb"] for x in rows], axis=0)
    crb_in = np.mean([x["oem_crb_input_noise"] for x in rows], axis=0)
    out = {"keys": keys, "truth": dict(zip(keys, T)), "draws": draws, "network_seeds": seeds,
           "iterations": iterations, "oe_iterations": oe_iterations, "oe_method": oe_method, "ay": ay,
           "oe_tol": oe_tol, "jobs": jobs,
           "oe_iterations_run": [x["oe_iterations"] for x in rows],
           "summary": {m: _summary([x[m] for x in rows], T, crb) for m in METHODS},
           "oem_crb_pct": (100 * crb / np.abs(T)).tolist(),
           "oem_crb_input_noise_pct": (100 * crb_in / np.abs(T)).tolist(),
           "oe_status": [x["oe_status"] for x in rows], "oem_status": [x["oem_status"] for x in rows],
           "oe_cost": [x["oe_cost"] for x in rows], "oe_start_cost": [x["oe_start_cost"] for x in rows],
           "draw_estimates": {m: [x[m] for x in rows] for m in METHODS},
           "oe_seconds_per_iteration": [x["oe_seconds_per_iteration"] for x in rows],
           "load_average_at_end": list(os.getloadavg())}
    s = out["summary"]["neural OE"]
    ratio_in = {m: np.asarray(out["summary"][m]["scatter_pct"]) / 100 * np.abs(T) / crb_in
                for m in ("neural OE", "OEM")}
    out["scatter_over_oem_crb_input_noise"] = {m: v.tolist() for m, v in ratio_in.items()}
    out["aims"] = {"bias_within_0.3pct": [abs(b) <= BIAS_AIM_PCT for b in s["bias_pct"]],
                   "scatter_within_1.3_crb": [x <= SCATTER_AIM for x in s["scatter_over_oem_crb"]],
                   "scatter_within_1.3_crb_input_noise": [bool(x <= SCATTER_AIM)
                                                          for x in ratio_in["neural OE"]]}
    out["seconds"] = time.perf_counter() - t0
    return out


def markdown_twin(r: dict) -> str:
    keys = r["keys"]
    meth = r.get("oe_method", "scg")
    cmd = (f"python -m benchmarks.bench_neural_oem --draws {r['draws']} --seeds {r['network_seeds']} "
           f"--iterations {r['iterations']} --oe-iterations {r['oe_iterations']}"
           + ("" if meth == "scg" else f" --oe-method {meth}")
           + (" --ay sensor" if r.get("ay") == "sensor" else "")
           + (f" --oe-tol {r['oe_tol']:g}" if r.get("oe_tol") is not None else "")
           + (f" --jobs {r['jobs']}" if r.get("jobs", 1) > 1 else ""))
    inb = r.get("oem_crb_input_noise_pct")
    what = ("SCG iterations of output error" if meth == "scg" else
            f"at most that many {meth} iterations of output error (run: "
            f"{', '.join(str(i) for x in r['oe_iterations_run'] for i in x)}; status "
            f"{', '.join(str(st) for x in r['oe_status'] for st in x)}, 0 converged, 1 the limit)")
    lines = [f"ATTAS twin, noise as measured on the records, {r['draws']} noise draws (seeds 0-"
             f"{r['draws'] - 1}); {r['network_seeds']} network seed(s), {r['iterations']} SCG iterations on "
             f"the coefficients, then {r['oe_iterations']} {what}"
             + ("; neural OE ay at the accelerometer" if r.get("ay") == "sensor" else "; neural OE ay at the CG")
             + ". bias: mean "
             "over the draws against the truth +- its standard error; scatter: std over the draws; "
             f"all % of the truth. Command: `{cmd}` ({r['seconds']:.0f} s, load average at the end "
             f"{r['load_average_at_end'][0]:.1f} on 2 cores).", "",
             "| derivative | truth | " + " | ".join(f"{m} bias % | {m} scatter %" for m in METHODS)
             + " | OEM CRB % | neural OE scatter / OEM CRB |"
             + (" OEM bound with input noise % | neural OE scatter / that bound | OEM scatter / "
                "that bound |" if inb else ""),
             "|---|---:|" + "---:|" * (2 * len(METHODS) + 2 + (3 if inb else 0))]
    for i, k in enumerate(keys):
        cells = [k, f"{r['truth'][k]:.4f}"]
        for m in METHODS:
            s = r["summary"][m]
            cells += [f"{s['bias_pct'][i]:+.2f} +- {s['bias_se_pct'][i]:.2f}", f"{s['scatter_pct'][i]:.2f}"]
        cells += [f"{r['oem_crb_pct'][i]:.3f}", f"{r['summary']['neural OE']['scatter_over_oem_crb'][i]:.2f}"]
        if inb:
            q = r["scatter_over_oem_crb_input_noise"]
            cells += [f"{inb[i]:.3f}", f"{q['neural OE'][i]:.2f}", f"{q['OEM'][i]:.2f}"]
        lines.append("| " + " | ".join(cells) + " |")
    a = r["aims"]
    lines += ["", f"Aims (neural OE): mean within {BIAS_AIM_PCT}% of the truth: "
              f"{sum(a['bias_within_0.3pct'])}/{len(keys)}; scatter <= {SCATTER_AIM} x the OEM's mean "
              f"CRB: {sum(a['scatter_within_1.3_crb'])}/{len(keys)}"
              + (f"; scatter <= {SCATTER_AIM} x the OEM's mean bound with input noise: "
                 f"{sum(a['scatter_within_1.3_crb_input_noise'])}/{len(keys)}" if inb else "")
              + "."]
    return "\n".join(lines)


def run_speed(attas: str, seeds: int = 1, iterations: int = 3000, oe_iterations: int = 3000,
              no_checkpoint: bool = False, log=print) -> dict:
    from aeroderiv_jax.flight import load_paper_flight
    from aeroderiv_jax.flight._readers import PAPER_FILES, attas_dir, read_attas
    from aeroderiv_jax.reproduce._oem import oem_segments

    d = attas_dir(attas)
    coef = load_paper_flight(d, chain="paper")
    of = measured_states_flight(read_attas([d / f for f in PAPER_FILES]), coef, ATTAS)
    data = lateral_6dof_data(of, ATTAS, segments=oem_segments(of))
    start = fit_flight(coef, FitConfig(iterations=iterations, seeds=seeds))
    out = {"records": "fAttasAil1 + fAttasRud1 (segments of the paper's three records)",
           "samples": int(sum(z.shape[0] for z in data.z)), "seeds": seeds, "oe_iterations": oe_iterations,
           "runs": {}}
    for ck in ([True, False] if no_checkpoint else [True]):
        load0 = list(os.getloadavg())
        res = train_output_error(start.model, data, ATTAS,
                                 NeuralOemConfig(iterations=oe_iterations, checkpoint=ck, gtol=0.0),
                                 progress=True)
        out["runs"]["checkpoint" if ck else "no checkpoint"] = {
            "compile_seconds": res.compile_seconds, "run_seconds": res.run_seconds,
            "seconds_per_iteration": res.seconds_per_iteration, "iterations": res.iterations.tolist(),
            "status": res.status.tolist(), "start_cost": res.start_cost.tolist(), "cost": res.cost.tolist(),
            "program_memory_bytes": res.memory, "load_average_before": load0,
            "load_average_after": list(os.getloadavg()),
            "peak_rss_mib_so_far": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}
        log(f"  checkpoint={ck}: {res.seconds_per_iteration * 1e3:.0f} ms/iteration")
    return out


def markdown_speed(r: dict) -> str:
    lines = [f"Neural output error on {r['records']}, {r['samples']} samples, {r['seeds']} network "
             f"seed(s), {r['oe_iterations']} SCG iterations (gtol 0: every iteration run). Command: "
             f"`python -m benchmarks.bench_neural_oem --speed --seeds {r['seeds']} --oe-iterations "
             f"{r['oe_iterations']}`.", "",
             "| variant | compile s | run s | ms / iteration | chunk program memory MiB (temp) | peak RSS MiB | load average before / after |",
             "|---|---:|---:|---:|---:|---:|---|"]
    for name, x in r["runs"].items():
        m = x["program_memory_bytes"]
        lines.append(f"| {name} | {x['compile_seconds']:.1f} | {x['run_seconds']:.1f} | "
                     f"{1e3 * x['seconds_per_iteration']:.1f} | {m.get('total', 0) / 2**20:.1f} "
                     f"({m.get('temp', 0) / 2**20:.1f}) | {x['peak_rss_mib_so_far']:.0f} | "
                     f"{x['load_average_before'][0]:.1f} / {x['load_average_after'][0]:.1f} |")
    return "\n".join(lines)


def run(quick: bool) -> dict:
    """``python -m benchmarks``'s entry: the speed measurement (200 iterations with ``--quick``,
    else 3000), skipped without the records."""
    from ._common import attas_dir

    d = attas_dir()
    if d is None:
        return {"skipped": "ATTAS records not found (set AERODERIV_ATTAS_DIR)"}
    return run_speed(str(d), 1, 3000, 200 if quick else 3000, log=lambda s: print(s, flush=True))


def markdown(result: dict) -> str:
    return result["skipped"] if "skipped" in result else markdown_speed(result)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--draws", type=int, default=12, help="noise draws (default 12)")
    ap.add_argument("--seeds", type=int, default=1, help="network seeds (default 1)")
    ap.add_argument("--iterations", type=int, default=3000, help="SCG iterations on the coefficients")
    ap.add_argument("--oe-iterations", type=int, default=None,
                    help="output-error SCG iterations (default 300 on the twin, 3000 with --speed)")
    ap.add_argument("--oe-method", default="scg", choices=("scg", "bfgs", "gauss-newton"),
                    help="output-error optimiser on the twin (default scg)")
    ap.add_argument("--oe-tol", type=float, default=None,
                    help="gauss-newton: the convergence test's relative change of det R (default "
                    "NeuralOemConfig's 1e-4; smaller runs on toward the limit)")
    ap.add_argument("--ay", default="cg", choices=("cg", "sensor"),
                    help="the neural OE's lateral specific force at the CG (default) or at the "
                    "accelerometer (the OEM column beside it fits the accelerometer's)")
    ap.add_argument("--speed", action="store_true", help="time a training on the paper's records")
    ap.add_argument("--attas", default=None, help="folder of the ATTAS records (--speed)")
    ap.add_argument("--no-checkpoint", action="store_true",
                    help="--speed: also time the run without jax.checkpoint")
    ap.add_argument("--jobs", type=int, default=1,
                    help="twin: noise draws run in this many processes at once (the same numbers)")
    ap.add_argument("-o", "--output", help="write every number to this JSON file")
    a = ap.parse_args(argv)
    err = lambda s: print(s, file=sys.stderr, flush=True)  # noqa: E731
    if a.speed:
        attas = a.attas or os.environ.get("AERODERIV_ATTAS_DIR") or os.path.join("..", "shared", "data", "attas")
        res = run_speed(attas, a.seeds, a.iterations, a.oe_iterations or 3000, a.no_checkpoint, log=err)
        md = markdown_speed(res)
    else:
        if a.draws < 2 or a.seeds < 1 or a.iterations < 1 or a.jobs < 1:
            print("bench_neural_oem: --draws must be at least 2, --seeds, --iterations, --jobs "
                  "positive", file=sys.stderr)
            return 2
        res = run_twin(a.draws, a.seeds, a.iterations, a.oe_iterations or 300, log=err,
                       oe_method=a.oe_method, ay=a.ay, oe_tol=a.oe_tol, jobs=a.jobs)
        md = markdown_twin(res)
    res["peak_rss_mib"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    if getattr(a, "jobs", 1) > 1:  # the largest worker (each draw runs in one)
        res["peak_rss_mib_workers"] = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
    if a.output:
        from aeroderiv_jax._io import atomic_write_json, provenance

        atomic_write_json(a.output, {"provenance": provenance(), "result": res})
    print(md)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
