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

    python benchmarks/discover_suite.py --grid forms [--iterations N] [--seeds S]
        [--effects a,b] [--noise-seeds K] [-o benchmarks/results/discover_forms.json]

runs the form grid instead (:data:`aeroderiv_jax.discover.FORM_EFFECTS`: slope breaks of the
aileron effectiveness at several knots and slope changes, cubes and squares of da, on
:func:`aeroderiv_jax.discover.form_manoeuvres`: bank-to-bank at 4, 7 and 10 deg among elevator
3-2-1-1s and rudder doublets; 5% noise white and tau = 0.5 s; plus the clean control), the
workflow on the coefficients only (no aircraft: the form choice does not use the simulation).
A run passes when it names the hidden term in its form and nothing else, and for a break when
the true knot lies in the interval the report gives (between the flown levels that bracket it).

    python benchmarks/discover_suite.py --grid stall [--iterations N] [--seeds S]
        [--noise-seeds K] [--states] [-o benchmarks/results/discover_stall.json]

runs the hidden stall instead: the quasi-steady stall approach
(:func:`aeroderiv_jax.sim._manoeuvres.stall_approach`, from 90 m/s) with a Kirchhoff flow
separation on CL, Cm and CD (alpha* = 16 deg, a1 = 26 /rad, tau2 = 0.9 s, tau1 = 0) and the
clean control (the same manoeuvre, no separation), 5% coefficient noise white and tau = 0.5 s,
the workflow on CL and Cm (no aircraft). A run passes when it names flow separation with alpha*
within 0.5 deg and tau2 within 25%, no other term in CL or Cm, and the CL and Cm gaps shrink by
at least 60% (the clean control: nothing named). With ``--states`` the workflow also gets the
ATTAS aircraft and the flight white sensor noise on alpha, q, theta at the twin's levels
(``ATTAS_NOISE``), alpha then Spencer-smoothed as the coefficient chain smooths it: the states
are simulated with the measured controls (the separation at the simulated alpha) and the
output-error refit estimates the separation's shape with the other
parameters; the table gives the state gaps (baseline, named effects, refit) and that shape.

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
import math  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402

from aeroderiv_jax._io import atomic_write_json, provenance  # noqa: E402
from aeroderiv_jax.aircraft import ATTAS  # noqa: E402
from aeroderiv_jax.discover import (EFFECTS, FORM_EFFECTS, FORM_NOISE, NOISE_CONDITIONS,  # noqa: E402
                                    DiscoverConfig, add_noise, discover, form_flight,
                                    suite_flight, term, term_name)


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


def form_truth_name(effect):
    spec = FORM_EFFECTS[effect]
    return term_name(spec["coefficient"], term(spec["factors"], spec["kind"], spec.get("knot")))


def run_form(flight, effect, frac, tau, seed, cfg):
    """One run of the form grid (module docstring)."""
    noisy = add_noise(flight, frac, tau, seed=seed)
    t0 = time.perf_counter()
    res = discover(noisy, None, config=cfg)
    wall = time.perf_counter() - t0
    names = [e["name"] for e in res.refit.effects]
    expected = [form_truth_name(effect)] if effect else []
    row = {"effect": effect or "clean", "fraction": frac, "tau": tau, "seed": seed,
           "named": names, "expected": expected, "correct": sorted(names) == sorted(expected),
           "wall_s": round(wall, 1), "threshold": res.naming.threshold,
           "max_abs_t_rejected": max([abs(c["t"]) for c in res.naming.candidates
                                      if not c["accepted"]], default=0.0)}
    row["pass"] = row["correct"]
    if effect:
        spec = FORM_EFFECTS[effect]
        found = [e for e in res.refit.effects if e["name"] == expected[0]]
        row["truth"] = spec["value"]
        if found:
            e = found[0]
            row["estimate"], row["std_error"] = e["estimate"], e["std_error"]
            form = e.get("form") or {}
            row["form_scores"] = form.get("scores")
            row["runner_up"], row["delta_bic"] = form.get("runner_up"), form.get("delta_bic")
            row["decided"] = form.get("decided")
            row["sentence"] = e["sentence"]
            if spec["kind"] == "break":
                k = spec["knot"]["da"]
                ki = e["knot_interval"]
                lo, hi = ki["between"]
                row["knot_truth_deg"] = math.degrees(k)
                row["knot_deg"] = math.degrees(e["knot"]["da"])
                row["knot_between_deg"] = [None if v is None else math.degrees(v) for v in (lo, hi)]
                row["knot_profile_deg"] = [math.degrees(v) for v in ki["profile"]]
                row["knot_in_interval"] = bool((lo is None or lo <= k) and (hi is None or k <= hi))
                row["pass"] = row["pass"] and row["knot_in_interval"]
    return row


def markdown_forms(rows) -> str:
    lines = ["| hidden effect | noise | named | estimate (truth) | runner-up (BIC higher by) | "
             "knot: flown levels bracketing it, deg (truth) | pass |",
             "|---|---|---|---|---|---|---|"]
    for r in rows:
        noise = f"{100 * r['fraction']:.0f}% " + ("white" if r["tau"] == 0 else f"tau {r['tau']} s")
        named = ", ".join(r["named"]) or "nothing"
        est = f"{r['estimate']:.4g} ({r['truth']:.4g})" if "estimate" in r else ""
        ru = ""
        if r.get("runner_up"):
            ru = f"{r['runner_up']} ({r['delta_bic']:.1f})" + ("" if r["decided"] else ", undecided")
        kn = ""
        if "knot_between_deg" in r:
            lo, hi = r["knot_between_deg"]
            kn = (f"{'-' if lo is None else f'{lo:.2f}'} to {'-' if hi is None else f'{hi:.2f}'} "
                  f"({r['knot_truth_deg']:.2f}); best {r['knot_deg']:.2f}")
        lines.append(f"| {r['effect']} | {noise} | {named} | {est} | {ru} | {kn} | "
                     f"{'yes' if r['pass'] else 'NO'} |")
    eff = [r for r in rows if r["effect"] != "clean"]
    right = sum(r["correct"] for r in eff)
    lines.append("")
    lines.append(f"Right form and nothing else: {right}/{len(eff)} effect flights "
                 f"({100 * right / max(len(eff), 1):.0f}%); knot within the reported interval: "
                 f"{sum(r.get('knot_in_interval', False) for r in eff)}/"
                 f"{sum('knot_truth_deg' in r for r in eff)} breaks named; clean control: "
                 f"{sum(r['pass'] for r in rows if r['effect'] == 'clean')}/"
                 f"{sum(r['effect'] == 'clean' for r in rows)} name nothing.")
    return "\n".join(lines)


def main_forms(args):
    args.output = args.output or "benchmarks/results/discover_forms.json"
    cfg = DiscoverConfig(iterations=args.iterations, seeds=args.seeds)
    effects = [e for e in (args.effects or ",".join(FORM_EFFECTS)).split(",") if e]
    rows = []
    t_start = time.perf_counter()
    for effect in effects + [None]:
        flight = form_flight(effect)
        for seed in range(1, args.noise_seeds + 1):
            for frac, tau in FORM_NOISE:
                row = run_form(flight, effect, frac, tau, seed, cfg)
                rows.append(row)
                print(f"{row['effect']:>20} {100 * frac:.0f}% tau={tau:.1f} seed={seed}: named "
                      f"{row['named']} runner-up {row.get('runner_up')} "
                      f"({row.get('delta_bic') or float('nan'):.1f}) knot "
                      f"{row.get('knot_between_deg')} pass={row['pass']} ({row['wall_s']} s)",
                      flush=True)
    total = time.perf_counter() - t_start
    out = {"rows": rows, "grid": "forms", "config": cfg.to_dict(), "total_s": total,
           "provenance": provenance(config={"grid": "forms", "effects": effects},
                                    seeds={"noise": f"1..{args.noise_seeds}"})}
    atomic_write_json(Path(args.output), out)
    print()
    print(markdown_forms(rows))
    eff = [r for r in rows if r["effect"] != "clean"]
    ok = (sum(r["pass"] for r in eff) >= 0.95 * len(eff)
          and all(r["pass"] for r in rows if r["effect"] == "clean"))
    print(f"\nall {sum(r['pass'] for r in rows)}/{len(rows)} runs pass; {total:.0f} s")
    return 0 if ok else 1


STALL_TRUTH = {"alpha_star": math.radians(16.0), "a1": 26.0, "tau2": 0.9, "tau1": 0.0}
STALL_AMPLITUDES = {"CL": 5.226, "Cm": -0.04, "CD": 0.1}


def stall_flight(on: bool):
    from aeroderiv_jax.sim import simulate_flight
    from aeroderiv_jax.sim._manoeuvres import stall_approach

    terms = [{"coefficient": c, "kind": "separation", "value": v if on else 0.0,
              "parameters": dict(STALL_TRUTH)} for c, v in STALL_AMPLITUDES.items()]
    return simulate_flight(noise=None, manoeuvres=[stall_approach()], extra_terms=terms, V=90.0,
                           name="stall" if on else "stall-clean")


#: --states: white sensor noise on the simulated states, the twin's levels (ATTAS_NOISE)
STALL_STATE_NOISE = {"alpha": "alpha_nb", "q": "q", "theta": "theta"}


def run_stall(flight, on, frac, tau, seed, cfg, states=False):
    from aeroderiv_jax.sim import ATTAS_NOISE, add_coefficient_noise

    g = add_coefficient_noise(flight, frac, seed=seed, tau=tau, names=("CL", "Cm", "CD"))
    if states:  # the chain smooths alpha (Spencer) and reads the rates and attitudes raw
        from aeroderiv_jax.flight import smooth

        rng = np.random.default_rng(1000 + seed)
        noisy = {s: np.asarray(g[s]) + ATTAS_NOISE.std[k] * rng.standard_normal(g.n_samples)
                 for s, k in STALL_STATE_NOISE.items()}
        noisy["alpha"] = smooth(noisy["alpha"], g.segments)
        g = g.with_channels(**noisy)
    t0 = time.perf_counter()
    res = discover(g, ATTAS if states else None, outputs=("CL", "Cm"), config=cfg)
    wall = time.perf_counter() - t0
    named = [e["name"] for e in res.refit.effects]
    gap = {c: res.refit.gap[c] for c in ("CL", "Cm")}
    row = {"effect": "separation" if on else "clean", "fraction": frac, "tau": tau, "seed": seed,
           "named": named, "gap": gap, "wall_s": round(wall, 1),
           "separation": {k: v for k, v in (res.separation or {}).items()
                          if k in ("named", "reason", "parameters", "std_errors")}}
    if on:
        ok = named == ["CL_separation", "Cm_separation"]
        if res.separation and res.separation.get("named"):
            p = res.separation["parameters"]
            row["alpha_star_deg"] = math.degrees(p["alpha_star"])
            row["tau2"] = p["tau2"]
            ok = ok and (abs(p["alpha_star"] - STALL_TRUTH["alpha_star"]) < math.radians(0.5)
                         and abs(p["tau2"] - STALL_TRUTH["tau2"]) < 0.25 * STALL_TRUTH["tau2"])
        ok = ok and all(gap[c]["after"] <= 0.4 * gap[c]["before"] for c in gap)
    else:
        ok = named == []
    if states:
        row["state_gap"] = {s: res.refit.gap[s] for s in ("alpha", "q", "theta")}
        o = res.oem_report() or {}
        row["oem"] = {"status": o.get("status"), "success": o.get("success"),
                      "reason": o.get("reason"), "gap": {s: (o.get("gap") or {}).get(s)
                                                         for s in ("alpha", "q", "theta")},
                      "separation": {r["name"]: r["output_error"] for r in o.get("parameters", [])
                                     if r["coefficient"] == "separation"}}
    row["pass"] = bool(ok)
    return row


def main_stall(args):
    args.output = args.output or "benchmarks/results/discover_stall.json"
    cfg = DiscoverConfig(iterations=args.iterations, seeds=args.seeds)
    rows = []
    t_start = time.perf_counter()
    for on in (True, False):
        flight = stall_flight(on)
        for seed in range(1, args.noise_seeds + 1):
            for tau in (0.0, 0.5):
                row = run_stall(flight, on, 0.05, tau, seed, cfg, states=args.states)
                rows.append(row)
                print(f"{row['effect']:>11} 5% tau={tau:.1f} seed={seed}: named {row['named']} "
                      f"alpha*={row.get('alpha_star_deg', float('nan')):.2f} deg "
                      f"tau2={row.get('tau2', float('nan')):.3f} s gaps "
                      + ", ".join(f"{c} {g['before']:.3g}->{g['after']:.3g}"
                                  for c, g in row["gap"].items())
                      + f" pass={row['pass']} ({row['wall_s']} s)", flush=True)
    total = time.perf_counter() - t_start
    out = {"rows": rows, "grid": "stall", "truth": STALL_TRUTH, "amplitudes": STALL_AMPLITUDES,
           "config": cfg.to_dict(), "total_s": total,
           "provenance": provenance(config={"grid": "stall"},
                                    seeds={"noise": f"1..{args.noise_seeds}"})}
    atomic_write_json(Path(args.output), out)
    print()
    print("| flight | noise | named | alpha* (deg, truth 16) | tau2 (s, truth 0.9) | CL gap | "
          "Cm gap | pass |")
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        noise = "5% " + ("white" if r["tau"] == 0 else f"tau {r['tau']} s")
        gaps = [f"{g['before']:.3g} -> {g['after']:.3g} ({100 * (1 - g['after'] / g['before']):.0f}% less)"
                for g in r["gap"].values()]
        print(f"| {r['effect']} (seed {r['seed']}) | {noise} | {', '.join(r['named']) or 'nothing'} "
              f"| {r.get('alpha_star_deg', float('nan')):.2f} | {r.get('tau2', float('nan')):.3f} "
              f"| {gaps[0]} | {gaps[1]} | {'yes' if r['pass'] else 'NO'} |")
    if args.states:
        print(states_markdown(rows))
    print(f"\nall {sum(r['pass'] for r in rows)}/{len(rows)} runs pass; {total:.0f} s")
    return 0 if all(r["pass"] for r in rows) else 1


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
    ap.add_argument("--effects", default=None, help="comma-separated effects")
    ap.add_argument("--grid", choices=("suite", "forms", "stall"), default="suite",
                    help="the hidden-effect suite, the form grid (power or break), or the hidden "
                    "stall (flow separation)")
    ap.add_argument("--seeds", type=int, default=DiscoverConfig().seeds,
                    help="network seeds of the workflow")
    ap.add_argument("--noise-seeds", type=int, default=1, help="noise seeds per form-grid flight")
    ap.add_argument("--clean-seeds", type=int, default=3, help="noise seeds of the clean control")
    ap.add_argument("--iterations", type=int, default=DiscoverConfig().iterations)
    ap.add_argument("--states", action="store_true",
                    help="--grid stall: with the ATTAS aircraft, sensor noise on alpha, q, theta; "
                    "the states simulated and the output-error refit reported")
    ap.add_argument("-o", "--output", default=None)
    ap.add_argument("--real", metavar="FILE.asc", help="run on a real ATTAS record instead")
    args = ap.parse_args(argv)
    if args.real:
        return run_real(args.real, args.output or "benchmarks/results/qst01", args.iterations)
    if args.grid == "forms":
        return main_forms(args)
    if args.states and args.grid != "stall":
        print("discover_suite: --states goes with --grid stall", file=sys.stderr)
        return 2
    if args.grid == "stall":
        return main_stall(args)
    args.output = args.output or "benchmarks/results/discover_suite.json"
    cfg = DiscoverConfig(iterations=args.iterations, seeds=args.seeds)
    effects = [e for e in (args.effects or ",".join(EFFECTS)).split(",") if e]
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


def states_markdown(rows) -> str:
    """The --states table of the stall grid: state gaps and the refit's separation shape."""
    lines = ["", "States (alpha, q, theta with the twin's white sensor noise), simulated with the "
             "measured controls: RMS gap of the baseline, of the model with the named effects "
             "(equation error), and of the output-error refit; the refit's separation shape "
             "(estimate +- coloured CRB):", "",
             "| flight | noise | alpha gap (deg) | q gap (deg/s) | theta gap (deg) | refit | "
             "alpha* (deg) | a1 (1/rad) | tau2 (s) |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        noise = "5% " + ("white" if r["tau"] == 0 else f"tau {r['tau']} s")
        o = r["oem"]
        cells = []
        for st in ("alpha", "q", "theta"):
            g, og = r["state_gap"][st], o["gap"][st]
            cells.append(" -> ".join(f"{math.degrees(v):.3g}" if v is not None else "n/a"
                                     for v in (g["before"], g["after"], og)))
        sep = o["separation"]

        def pe(n, scale=1.0):
            v = sep.get(n)
            if v is None:
                return "-"
            return f"{scale * v['estimate']:.4g} +- {scale * v['crb_colored']:.2g}"

        lines.append(f"| {r['effect']} (seed {r['seed']}) | {noise} | " + " | ".join(cells)
                     + f" | {o['status']}{'' if o['success'] else ' (not a success)'} | "
                     f"{pe('separation_alpha_star', 180 / math.pi)} | {pe('separation_a1')} | "
                     f"{pe('separation_tau2')} |")
    return "\n".join(lines)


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
