"""The hidden-effect suite of the discovery workflow.

For each hidden effect of :data:`aeroderiv_jax.discover.EFFECTS` and the clean control, one
noise-free simulated flight (the ATTAS twin on the suite's manoeuvres), then coefficient noise at
2% and 5% of each coefficient's standard deviation, white and low-passed (tau = 0.5 s), and
:func:`aeroderiv_jax.discover.discover` on each. A run passes when it names the hidden term and
no other (the clean control: nothing), and shrinks the RMS gap of the affected coefficient by
at least half. The clean control is run with several noise seeds (the calibration of the
threshold: the largest |t| of any candidate on a clean flight is reported).

    python benchmarks/discover_suite.py [--size full|small] [--effects a,b] [--clean-seeds N]
        [-o benchmarks/results/discover_suite.json]

Writes the JSON of every run and prints a Markdown table (pasted into benchmarks/README.md).

    python benchmarks/discover_suite.py --real ../shared/data/attas/fAttas_qst01.asc
        [-o benchmarks/results/qst01]

runs the workflow on the ATTAS quasi-steady stall approach instead (read with
``read_attas``: already bias-corrected and at the CG, so the coefficient chain runs with
flow_at="cg" and no biases; baseline CL(alpha), Cm(alpha, q*, de); ATTAS preset aircraft) and
writes its report into the output directory.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # tall least squares on a busy machine

import argparse  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402

from aeroderiv_jax._io import atomic_write_json, provenance  # noqa: E402
from aeroderiv_jax.aircraft import ATTAS  # noqa: E402
from aeroderiv_jax.discover import (EFFECTS, NOISE_CONDITIONS, DiscoverConfig, add_noise,  # noqa: E402
                                    discover, suite_flight)


def run_one(flight, effect, frac, tau, seed, cfg):
    noisy = add_noise(flight, frac, tau, seed=seed)
    t0 = time.perf_counter()
    res = discover(noisy, ATTAS, config=cfg)
    wall = time.perf_counter() - t0
    names = [e["name"] for e in res.refit.effects]
    expected = [effect] if effect else []
    correct = sorted(names) == sorted(expected)
    row = {"effect": effect or "clean", "fraction": frac, "tau": tau, "seed": seed,
           "named": names, "correct": correct, "wall_s": round(wall, 1),
           "effects": res.refit.effects, "gap": res.refit.gap,
           "max_abs_t_rejected": max([abs(c["t"]) for c in res.naming.candidates if not c["accepted"]],
                                     default=0.0),
           "top_rejected": max([c for c in res.naming.candidates if not c["accepted"]],
                               key=lambda c: abs(c["t"]), default={}).get("name"),
           "candidates": res.naming.candidates,
           "threshold": res.naming.threshold, "windows": len(res.disagreement.windows)}
    if effect:
        c = EFFECTS[effect]["coefficient"]
        g = res.refit.gap[c]
        row["shrink"] = 1.0 - g["after"] / g["before"]
        row["pass"] = correct and row["shrink"] >= 0.5
        spec = EFFECTS[effect]
        found = [e for e in res.refit.effects if e["name"] == effect]
        if found:
            row["estimate"] = found[0]["estimate"]
            row["truth"] = spec["value"]
            if spec["kind"] == "break":
                ch = next(iter(spec["knot"]))
                row["knot_deg"] = math.degrees(found[0]["knot"][ch])
                row["knot_truth_deg"] = math.degrees(spec["knot"][ch])
    else:
        row["pass"] = correct
    return row


def run_real(path, out, iterations):
    from aeroderiv_jax.discover import write_report
    from aeroderiv_jax.flight import coefficients_from_raw, read_attas

    raw = read_attas(path)
    flight = coefficients_from_raw(raw, ATTAS, flow_at="cg", biases=None)
    cfg = DiscoverConfig(iterations=iterations)
    res = discover(flight, ATTAS, outputs=("CL", "Cm"), config=cfg)
    write_report(res, out, force=True, provenance=provenance(config=cfg.to_dict(), inputs=[path]))
    print(f"{flight.name}: {flight.n_samples} samples, alpha "
          f"{np.degrees(flight['alpha'].min()):.1f}..{np.degrees(flight['alpha'].max()):.1f} deg")
    for e in res.refit.effects:
        print(f"- {e['sentence']} ({e['estimate']:.4g} +- {e['std_error']:.2g}, t = "
              f"{e['statistic']['t']:.1f}, white-noise t {e['statistic']['t_white']:.1f})")
    for k, g in res.refit.gap.items():
        print(f"  gap {k}: {g['before']} -> {g['after']}")
    for n in res.refit.notes:
        print(f"  note: {n}")
    print(f"wrote {out}")
    return 0


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--size", choices=("full", "small"), default="full")
    ap.add_argument("--effects", default=",".join(EFFECTS), help="comma-separated effects")
    ap.add_argument("--clean-seeds", type=int, default=3, help="noise seeds of the clean control")
    ap.add_argument("--iterations", type=int, default=DiscoverConfig().iterations)
    ap.add_argument("-o", "--output", default=None)
    ap.add_argument("--real", metavar="FILE.asc", help="run on a real ATTAS record instead")
    args = ap.parse_args(argv)
    if args.real:
        return run_real(args.real, args.output or "benchmarks/results/qst01", args.iterations)
    args.output = args.output or "benchmarks/results/discover_suite.json"
    cfg = DiscoverConfig(iterations=args.iterations)
    effects = [e for e in args.effects.split(",") if e]
    rows = []
    t_start = time.perf_counter()
    for effect in effects + [None]:
        flight = suite_flight(effect, size=args.size)
        seeds = range(1, args.clean_seeds + 1) if effect is None else (1,)
        for seed in seeds:
            for frac, tau in NOISE_CONDITIONS:
                row = run_one(flight, effect, frac, tau, seed, cfg)
                rows.append(row)
                print(f"{row['effect']:>14} {100 * frac:.0f}% tau={tau:.1f} seed={seed}: "
                      f"named {row['named']} pass={row['pass']} "
                      f"shrink={row.get('shrink', float('nan')):.2f} "
                      f"max|t| rejected={row['max_abs_t_rejected']:.2f} {row['top_rejected']} "
                      f"({row['wall_s']} s)",
                      flush=True)
    total = time.perf_counter() - t_start
    out = {"rows": rows, "size": args.size, "config": cfg.to_dict(), "total_s": total,
           "provenance": provenance(config={"size": args.size, "effects": effects},
                                    seeds={"noise": "1..clean_seeds"})}
    atomic_write_json(Path(args.output), out)
    print()
    print(markdown(rows))
    print(f"\nall {sum(r['pass'] for r in rows)}/{len(rows)} runs pass; {total:.0f} s")
    return 0 if all(r["pass"] for r in rows) else 1


def markdown(rows) -> str:
    lines = ["| hidden effect | noise | named | estimate (truth) | gap before -> after | pass |",
             "|---|---|---|---|---|---|"]
    for r in rows:
        noise = f"{100 * r['fraction']:.0f}% " + ("white" if r["tau"] == 0 else f"tau {r['tau']} s")
        if r["effect"] != "clean":
            noise += ""
        named = ", ".join(r["named"]) or "nothing"
        est = ""
        if "estimate" in r:
            est = f"{r['estimate']:.4g} ({r['truth']:.4g})"
            if "knot_deg" in r:
                est += f", knot {r['knot_deg']:.2f} deg ({r['knot_truth_deg']:.2f})"
        gap = ""
        if r["effect"] != "clean":
            c = EFFECTS[r["effect"]]["coefficient"]
            g = r["gap"][c]
            gap = f"{c}: {g['before']:.3g} -> {g['after']:.3g} ({100 * r['shrink']:.0f}% less)"
        seed = f" (seed {r['seed']})" if r["effect"] == "clean" else ""
        lines.append(f"| {r['effect']}{seed} | {noise} | {named} | {est} | {gap} | "
                     f"{'yes' if r['pass'] else 'NO'} |")
    clean = [r for r in rows if r["effect"] == "clean"]
    if clean:
        mt = max(r["max_abs_t_rejected"] for r in clean)
        lines.append("")
        lines.append(f"Largest |t| of any candidate on the clean flights: {mt:.2f} "
                     f"(threshold {clean[0]['threshold']:.2f}).")
    return "\n".join(lines)


if __name__ == "__main__":
    sys.exit(main())
