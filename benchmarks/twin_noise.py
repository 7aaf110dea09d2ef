"""How close to the truth can any estimator come on the ATTAS twin?

The twin's sensor noise is the level measured on the ATTAS records (``ATTAS_NOISE``). One flight
is one draw of that noise; an estimate's error on it is bias (the preprocessing chain, the
method) plus the scatter the noise causes. This script separates the two: it flies the twin
once noise-free and then with ``K`` independent noise draws (noise seeds 0 .. K-1; seed 0 is the
draw of the embedded default), runs both coefficient chains of
:func:`aeroderiv_jax.flight.coefficients_from_raw` ("paper": the preprocessing of Table 2;
"matched": every signal smoothed alike) and on each the equation-error fit (EEM) and the PDM of
the paper's networks (``--seeds`` network initialisations pooled, ``--iterations`` SCG
iterations), and reports for every derivative with |value| >= 0.04 the error on the noise-free
flight, the mean and standard deviation of the error over the draws, and how often it lies
within 1% of the truth; and how often all of them do at once.

    python -m benchmarks.twin_noise [--realisations K] [--seeds S] [--iterations N] [-o OUT.json]

Prints a Markdown table (pasted into benchmarks/README.md) and writes every number to OUT.json.

    python -m benchmarks.twin_noise --by-sensor [--realisations K]

instead switches the noise on for one sensor group at a time (rate gyros, accelerometers,
noseboom flow, controls, thrust, attitudes) and prints the EEM's draw-to-draw standard deviation
through the matched chain for each: where the scatter comes from.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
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
from aeroderiv_jax.sim import simulate_flight  # noqa: E402

CHAINS = ("paper", "matched")
METHODS = ("EEM", "PDM")


def _errors(flight, truth, keys, config) -> dict:
    e = eem_table(eem(flight))["EEM"]
    fit = fit_flight(flight, config)
    p = method_tables(fit.model, fit.X, fit.Y, methods=("PDM",))["PDM"]
    return {m: [100.0 * (t[k]["avg"] / truth[k] - 1.0) for k in keys] for m, t in (("EEM", e), ("PDM", p))}


def run(realisations: int = 12, seeds: int = 2, iterations: int = 3000, log=print) -> dict:
    config = FitConfig(iterations=iterations, seeds=seeds)
    t0 = time.perf_counter()
    clean = simulate_flight(ATTAS, seed=0, noise=None)
    truth = clean.meta["truth"]
    keys = [k for k in truth if k[:2] in ("CY", "Cl", "Cn") and abs(truth[k]) >= 0.04]
    noise_free = {c: _errors(coefficients_from_raw(clean, ATTAS, chain=c), truth, keys, config) for c in CHAINS}
    draws = {c: {m: [] for m in METHODS} for c in CHAINS}
    for r in range(realisations):
        raw = simulate_flight(ATTAS, seed=r)
        for c in CHAINS:
            for m, v in _errors(coefficients_from_raw(raw, ATTAS, chain=c), truth, keys, config).items():
                draws[c][m].append(v)
        log(f"  draw {r + 1}/{realisations} done ({time.perf_counter() - t0:.0f} s)")
    out = {"keys": keys, "truth": {k: truth[k] for k in keys}, "realisations": realisations,
           "network_seeds": seeds, "iterations": iterations, "noise_free": noise_free, "draws": draws,
           "summary": {}}
    for c in CHAINS:
        for m in METHODS:
            e = np.asarray(draws[c][m])
            out["summary"][f"{m} {c}"] = {
                "noise_free_pct": dict(zip(keys, noise_free[c][m])),
                "mean_pct": dict(zip(keys, e.mean(0).tolist())),
                "std_pct": dict(zip(keys, (e.std(0, ddof=1) if len(e) > 1 else np.zeros(len(keys))).tolist())),
                "within_1pct": dict(zip(keys, np.mean(np.abs(e) <= 1.0, 0).tolist())),
                "all_within_1pct": float(np.mean(np.all(np.abs(e) <= 1.0, 1))),
            }
    out["seconds"] = time.perf_counter() - t0
    return out


SENSOR_GROUPS = {
    "rate gyros": ("p", "q", "r"),
    "accelerometers": ("ax_acc", "ay_acc", "az_acc"),
    "noseboom flow": ("alpha_nb", "beta_nb", "V_nb"),
    "controls": ("da", "de", "dr"),
    "thrust": ("thrust_l", "thrust_r"),
    "attitudes": ("phi", "theta", "psi"),
}


def by_sensor(realisations: int = 12, log=print) -> str:
    """EEM scatter (matched chain) with the noise of one sensor group at a time, as Markdown."""
    from aeroderiv_jax.sim import ATTAS_NOISE, NoiseSpec

    rows, keys = [], None
    for group, chans in SENSOR_GROUPS.items():
        spec = NoiseSpec(std={c: v for c, v in ATTAS_NOISE.std.items() if c in chans})
        errs = []
        for r in range(realisations):
            raw = simulate_flight(ATTAS, seed=r, noise=spec)
            truth = raw.meta["truth"]
            keys = keys or [k for k in truth if k[:2] in ("CY", "Cl", "Cn") and abs(truth[k]) >= 0.04]
            t = eem_table(eem(coefficients_from_raw(raw, ATTAS, chain="matched")))["EEM"]
            errs.append([100.0 * (t[k]["avg"] / truth[k] - 1.0) for k in keys])
        rows.append((group, np.asarray(errs).std(0, ddof=1)))
        log(f"  {group} done")
    lines = [f"EEM through the matched chain, noise on one sensor group at a time (levels of "
             f"ATTAS_NOISE): standard deviation of the error over {realisations} draws, %. Command: "
             f"`python -m benchmarks.twin_noise --by-sensor --realisations {realisations}`.", "",
             "| sensor group | " + " | ".join(keys) + " |", "|---|" + "---:|" * len(keys)]
    for group, sd in rows:
        lines.append(f"| {group} | " + " | ".join(f"{v:.2f}" for v in sd) + " |")
    return "\n".join(lines)


def markdown(r: dict) -> str:
    keys = r["keys"]
    cols = [f"{m} {c}" for c in CHAINS for m in METHODS]
    lines = [
        f"ATTAS twin, noise as measured on the records: error of each estimate against the truth, "
        f"% (noise-free flight | mean +- std over {r['realisations']} noise draws | share of draws "
        f"within 1%); PDM pools {r['network_seeds']} network seeds, {r['iterations']} SCG "
        f"iterations. Command: `python -m benchmarks.twin_noise --realisations {r['realisations']} "
        f"--seeds {r['network_seeds']} --iterations {r['iterations']}` ({r['seconds']:.0f} s).",
        "",
        "| derivative | truth | " + " | ".join(cols) + " |",
        "|---|---|" + "---|" * len(cols),
    ]
    for k in keys:
        cells = []
        for col in cols:
            s = r["summary"][col]
            cells.append(f"{s['noise_free_pct'][k]:+.2f} \\| {s['mean_pct'][k]:+.2f} +- "
                         f"{s['std_pct'][k]:.2f} \\| {100 * s['within_1pct'][k]:.0f}%")
        lines.append(f"| {k} | {r['truth'][k]:.4f} | " + " | ".join(cells) + " |")
    lines.append("| all within 1% | | " + " | ".join(
        f"{100 * r['summary'][c]['all_within_1pct']:.0f}% of draws" for c in cols) + " |")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--realisations", type=int, default=12, help="noise draws (default 12)")
    ap.add_argument("--seeds", type=int, default=2, help="network seeds per fit (default 2)")
    ap.add_argument("--iterations", type=int, default=3000, help="SCG iterations (default 3000)")
    ap.add_argument("-o", "--output", help="write every number to this JSON file")
    ap.add_argument("--by-sensor", action="store_true",
                    help="EEM scatter with the noise of one sensor group at a time instead")
    a = ap.parse_args(argv)
    if a.realisations < 1 or a.seeds < 1 or a.iterations < 1:
        print("twin_noise: --realisations, --seeds and --iterations must be positive", file=sys.stderr)
        return 2
    err = lambda s: print(s, file=sys.stderr, flush=True)  # noqa: E731
    if a.by_sensor:
        if a.realisations < 2:
            print("twin_noise: --by-sensor needs at least 2 --realisations", file=sys.stderr)
            return 2
        print(by_sensor(a.realisations, log=err))
        return 0
    res = run(a.realisations, a.seeds, a.iterations, log=err)
    if a.output:
        from aeroderiv_jax._io import atomic_write_json, provenance

        atomic_write_json(a.output, {"provenance": provenance(), "result": res})
    print(markdown(res))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
