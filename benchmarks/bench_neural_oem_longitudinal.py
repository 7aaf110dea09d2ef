"""Neural output error in the HFB-320 longitudinal equations (FVSysID TC04) beside the parametric
output-error method.

**Record** (hfb320_1_10.asc, 601 samples at 0.1 s): the OEM (``hfb320_longitudinal`` by ``oem``,
FVSysID's start values and settings) with its Cramer-Rao bounds, and the neural OE
(:func:`aeroderiv_jax.neural_oem.fit_hfb320_output_error`): the network (vhat, alpha, qhat, de)
-> (CD, CL, Cm) fitted on the record's coefficients (the output equations inverted at the
measured samples, ``--iterations`` SCG iterations, ``--arch``), then trained by output error
(``--oe-method``, ``--oe-iterations``, initial states ``--x0``), its PDM over the record's samples
with Eq. 25's RSTD. Per TC04 derivative: both estimates and the neural OE's difference from the
OEM in % of the OEM's.

**Twin**: the truth is the OEM's estimates on the record; the twin is ``hfb320_longitudinal`` at
the truth with the record's measured de and thrust and TC04's x0, its seven outputs plus white
noise at the OEM's residual standard deviations on the record (sqrt of diag R), ``--draws``
draws (seeds 0 .. K-1). On each draw the OEM (from FVSysID's start values) and the neural OE as
on the record (the start fitted on that draw's coefficients). Per derivative: the bias of each
method's mean over the draws in % of the truth (+- its standard error), the scatter (std over
the draws, ddof 1, %), the start network's (chain PDM) bias, and the OEM's mean CRB in %.

    python -m benchmarks.bench_neural_oem_longitudinal [--quick] [--part record|twin|both]
        [--draws K] [--arch paper] [--iterations N] [--oe-method gauss-newton]
        [--oe-iterations M] [--oe-tol 1e-6] [--x0 data] [--attas DIR] [--out DIR]

Writes ``result.json`` (every number, the machine, the command) and ``result.md`` (the tables)
to ``--out`` (default ``benchmarks/results/neural_oem_longitudinal``) and prints the Markdown.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402

from aeroderiv_jax import oem as O  # noqa: E402
from aeroderiv_jax.fitting import FitConfig  # noqa: E402
from aeroderiv_jax.neural_oem import (NEURAL_OEM_METHODS, NeuralOemConfig,  # noqa: E402
                                      fit_hfb320_output_error)

from ._common import attas_dir, data_label, log, machine_info  # noqa: E402

RECORD = "hfb320_1_10.asc"
KEYS = O.hfb320_longitudinal().params  # TC04's eleven derivatives
DEFAULT_OUT = "benchmarks/results/neural_oem_longitudinal"


def _neural(data, fc: FitConfig, oc: NeuralOemConfig) -> dict:
    t0 = time.perf_counter()
    fit = fit_hfb320_output_error(data, fit_config=fc, config=oc)
    r, t = fit.result, fit.tables
    return {
        "estimates": {k: t["PDM"][k]["avg"] for k in KEYS},
        "rstd_pct": {k: t["PDM"][k]["rstd_pct"] for k in KEYS},
        "start": {k: t["PDM_start"][k]["avg"] for k in KEYS},
        "other_derivatives": {k: v["avg"] for k, v in t["PDM"].items() if k not in KEYS},
        "status": r.status.tolist(), "iterations": r.iterations.tolist(),
        "start_cost": r.start_cost.tolist(), "cost": r.cost.tolist(),
        "residual_std": np.sqrt(np.diagonal(r.R, axis1=1, axis2=2)).tolist(),
        "compile_seconds": r.compile_seconds, "run_seconds": r.run_seconds,
        "seconds": time.perf_counter() - t0,
    }


def _oem(data) -> dict:
    t0 = time.perf_counter()
    res = O.oem(O.hfb320_longitudinal(), data)
    return {"estimates": {k: float(res.estimates[k]) for k in KEYS},
            "crb": {k: float(res.crb[k]) for k in KEYS},
            "residual_std": np.sqrt(np.diag(res.R)).tolist(), "cost": float(0.5 * np.log(res.det_R)),
            "status": res.status.name, "iterations": int(res.iterations),
            "seconds": time.perf_counter() - t0}


def run_record(data, fc: FitConfig, oc: NeuralOemConfig) -> dict:
    oem, neural = _oem(data), _neural(data, fc, oc)
    diff = {k: 100 * (neural["estimates"][k] / oem["estimates"][k] - 1) for k in KEYS}
    return {"oem": oem, "neural": neural, "diff_pct": diff}


def run_twin(data, oem_record: dict, draws: int, fc: FitConfig, oc: NeuralOemConfig) -> dict:
    truth = oem_record["estimates"]
    sigma = np.asarray(oem_record["residual_std"])
    clean = O.simulate_outputs(O.hfb320_longitudinal(), data, truth)
    rows = []
    t0 = time.perf_counter()
    for seed in range(draws):
        z = clean + sigma * np.random.default_rng(seed).standard_normal(clean.shape)
        d = O.oem_data(z, data.u[0], data.dt, data.x0[0])
        rows.append({"oem": _oem(d), "neural": _neural(d, fc, oc)})
        n = rows[-1]["neural"]
        log(f"  twin draw {seed + 1}/{draws} ({time.perf_counter() - t0:.0f} s; neural OE status "
            f"{n['status']}, {n['iterations']} iterations)")
    T = np.array([truth[k] for k in KEYS])
    crb = np.mean([[r["oem"]["crb"][k] for k in KEYS] for r in rows], axis=0)

    def summary(E):
        E = np.asarray(E, float)
        sd = E.std(0, ddof=1)
        return {"mean": E.mean(0).tolist(), "bias_pct": (100 * (E.mean(0) / T - 1)).tolist(),
                "bias_se_pct": (100 * sd / np.sqrt(len(E)) / np.abs(T)).tolist(),
                "scatter_pct": (100 * sd / np.abs(T)).tolist(),
                "scatter_over_oem_crb": (sd / crb).tolist()}

    est = {m: [[r[m]["estimates"][k] for k in KEYS] for r in rows] for m in ("oem", "neural")}
    est["start"] = [[r["neural"]["start"][k] for k in KEYS] for r in rows]
    return {"truth": truth, "noise_std": sigma.tolist(), "draws": draws,
            "summary": {m: summary(E) for m, E in est.items()},
            "oem_crb_pct": (100 * crb / np.abs(T)).tolist(), "draw_estimates": est,
            "neural_status": [r["neural"]["status"] for r in rows],
            "neural_iterations": [r["neural"]["iterations"] for r in rows],
            "oem_status": [r["oem"]["status"] for r in rows], "seconds": time.perf_counter() - t0}


def _f(x, fmt=".4g"):
    return "-" if x is None else format(x, fmt)


def markdown(res: dict) -> str:
    s = res["settings"]
    lines = [f"Command: `{res['command']}` ({res['seconds']:.0f} s, load average at the end "
             f"{res['load_average_at_end'][0]:.1f}). Network {s['arch']}, {s['seeds']} seed(s), "
             f"{s['iterations']} SCG iterations on the coefficients, then at most "
             f"{s['oe_iterations']} {s['oe_method']} iterations of output error (x0 {s['x0']})."]
    if "record" in res:
        r = res["record"]
        o, n = r["oem"], r["neural"]
        lines += ["", f"**{RECORD}**: OEM {o['status']} in {o['iterations']} iterations, J = "
                  f"(1/2) log det R = {o['cost']:.3f}; neural OE status {n['status']}, "
                  f"{n['iterations']} iterations, J {n['start_cost'][0]:.3f} -> {n['cost'][0]:.3f} "
                  f"({n['seconds']:.0f} s).", "",
                  "| derivative | OEM | OEM CRB | neural OE (PDM) | PDM RSTD % | neural - OEM % "
                  "| start network |",
                  "|---|---:|---:|---:|---:|---:|---:|"]
        for k in KEYS:
            lines.append(f"| {k} | {o['estimates'][k]:.4g} | {o['crb'][k]:.3g} | "
                         f"{n['estimates'][k]:.4g} | {_f(n['rstd_pct'][k], '.2f')} | "
                         f"{r['diff_pct'][k]:+.1f} | {n['start'][k]:.4g} |")
        lines += ["", "Derivatives of the network that TC04's linear model has not: " + ", ".join(
            f"{k} = {v:.4g}" for k, v in n["other_derivatives"].items()) + "."]
    if "twin" in res:
        tw = res["twin"]
        S = tw["summary"]
        lines += ["", f"**Twin**: truth = the OEM's estimates on {RECORD}, noise at its residual "
                  f"std, {tw['draws']} draws ({tw['seconds']:.0f} s; neural OE status "
                  f"{sum(tw['neural_status'], [])}, OEM {tw['oem_status']}). Bias: mean over "
                  "the draws against the truth +- its standard error; scatter: std over the draws; "
                  "% of the truth.", "",
                  "| derivative | truth | OEM bias % | OEM scatter % | neural OE bias % | "
                  "neural OE scatter % | start bias % | OEM CRB % |",
                  "|---|---:|---:|---:|---:|---:|---:|---:|"]
        for i, k in enumerate(KEYS):
            cells = [k, f"{tw['truth'][k]:.4g}"]
            for m in ("oem", "neural"):
                cells += [f"{S[m]['bias_pct'][i]:+.2f} +- {S[m]['bias_se_pct'][i]:.2f}",
                          f"{S[m]['scatter_pct'][i]:.2f}"]
            cells += [f"{S['start']['bias_pct'][i]:+.2f}", f"{tw['oem_crb_pct'][i]:.2f}"]
            lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true",
                    help="small sizes: 2 draws, 300 coefficient and 10 output-error iterations")
    ap.add_argument("--part", default="both", choices=("record", "twin", "both"))
    ap.add_argument("--draws", type=int, default=None, help="twin noise draws (default 8; 2 --quick)")
    ap.add_argument("--arch", default="paper", help="network architecture (fitting's arch; default paper)")
    ap.add_argument("--seeds", type=int, default=1, help="network seeds (default 1)")
    ap.add_argument("--iterations", type=int, default=None,
                    help="SCG iterations on the coefficients (default 1000; 300 --quick)")
    ap.add_argument("--oe-method", default="gauss-newton", choices=NEURAL_OEM_METHODS)
    ap.add_argument("--oe-iterations", type=int, default=None,
                    help="output-error iterations (default 30; 10 --quick)")
    ap.add_argument("--oe-tol", type=float, default=1e-6,
                    help="gauss-newton: the convergence test's relative change of det R (default "
                    "1e-6, smaller than NeuralOemConfig's 1e-4: the network runs on)")
    ap.add_argument("--x0", default="data", choices=("data", "estimate"),
                    help="initial states: TC04's fixed x0 (data, default) or estimated")
    ap.add_argument("--attas", default=None, help="folder holding hfb320_1_10.asc")
    ap.add_argument("--out", default=DEFAULT_OUT, help=f"output folder (default {DEFAULT_OUT})")
    a = ap.parse_args(argv)
    draws = a.draws if a.draws is not None else (2 if a.quick else 8)
    iters = a.iterations if a.iterations is not None else (300 if a.quick else 1000)
    oe_iters = a.oe_iterations if a.oe_iterations is not None else (10 if a.quick else 30)
    if draws < 2 or iters < 1 or oe_iters < 0 or a.seeds < 1:
        print("bench_neural_oem_longitudinal: --draws >= 2, --iterations and --seeds >= 1, "
              "--oe-iterations >= 0", file=sys.stderr)
        return 2
    d = Path(a.attas) if a.attas else attas_dir()
    if d is None or not (d / RECORD).is_file():
        print(f"bench_neural_oem_longitudinal: {RECORD} not found (--attas DIR or "
              "AERODERIV_ATTAS_DIR)", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    data = O.tc04_data(d / RECORD)
    fc = FitConfig(iterations=iters, seeds=a.seeds, arch=a.arch)
    oc = NeuralOemConfig(method=a.oe_method, iterations=oe_iters, x0=a.x0, tol=a.oe_tol)
    res = {"command": "python -m benchmarks.bench_neural_oem_longitudinal "
                      + " ".join(argv if argv is not None else sys.argv[1:]),
           "data": data_label(d / RECORD),
           "settings": {"arch": a.arch, "seeds": a.seeds, "iterations": iters,
                        "oe_method": a.oe_method, "oe_iterations": oe_iters, "oe_tol": oc.tol, "x0": a.x0,
                        "draws": draws}}
    res["command"] = res["command"].strip()
    if a.part in ("record", "both"):
        log("record ...")
        res["record"] = run_record(data, fc, oc)
    if a.part in ("twin", "both"):
        log("twin ...")
        oem_record = res["record"]["oem"] if "record" in res else _oem(data)
        res["twin"] = run_twin(data, oem_record, draws, fc, oc)
    res["seconds"] = time.perf_counter() - t0
    res["load_average_at_end"] = list(os.getloadavg())
    md = markdown(res)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    from aeroderiv_jax._io import atomic_write_json, provenance

    atomic_write_json(out / "result.json", {"provenance": provenance(), "machine": machine_info(),
                                            "result": res})
    (out / "result.md").write_text(md + "\n")
    print(md)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
