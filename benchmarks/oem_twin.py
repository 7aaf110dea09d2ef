"""Does the output-error method's Cramer-Rao bound predict its scatter on the ATTAS twin, and how
does that scatter compare with the EEM's and the PDM's?

The twin's sensor noise is the level measured on the ATTAS records (``ATTAS_NOISE``). For ``K``
noise draws (seeds 0 .. K-1; seed 0 is the draw of ``aeroderiv reproduce``'s default) the script
fits, on each draw:

* **OEM**: ``lateral_6dof`` on the twin's Ail and Rud manoeuvres as two segments, to the measured
  states, initial states estimated, white and coloured (Morelli) bounds - exactly Table 2's OEM
  column (:func:`aeroderiv_jax.reproduce.fit_lateral_6dof` on
  :func:`aeroderiv_jax.reproduce.measured_states_flight`);
* **the bound with input noise**: the same fit's bounds with the inputs' measurement noise
  carried into the estimates (``oem(..., input_noise="estimate")``,
  :mod:`aeroderiv_jax.oem._input_noise`), each input's white-noise level estimated from its own
  samples (reported beside the twin's actual levels, measured minus noise-free inputs);
* **OEM, true inputs** (a diagnosis, not a method): the same fit with the inputs the model is
  driven by (da, dr, q, theta, alpha, V, qbar, thrust, ax, az) replaced by their noise-free values,
  the outputs still measured: the case the output-error bound is derived for (noise on the
  outputs only);
* **EEM** and **PDM** on the whole 85 s flight through both coefficient chains, as
  ``benchmarks/twin_noise.py`` does (``--seeds`` network seeds, ``--iterations`` SCG iterations;
  ``--no-pdm`` skips the networks).

Per derivative with |truth| >= 0.04: the truth, the OEM's mean over the draws, its bias in % of
the truth with the standard error of that mean, its scatter (standard deviation over the draws,
ddof 1, in % of the truth), the mean white and coloured CRB (%), scatter / CRB, the same ratio
with true inputs, and the EEM's and PDM's scatter beside; and the noise-free OEM error.

    python -m benchmarks.oem_twin [--draws K] [--seeds S] [--iterations N] [--no-pdm] [-o OUT.json]

Prints a Markdown table (pasted into benchmarks/README.md) and writes every number to OUT.json.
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
from aeroderiv_jax.fitting import FitConfig  # noqa: E402
from aeroderiv_jax.flight import coefficients_from_raw  # noqa: E402
from aeroderiv_jax.reproduce import fit_lateral_6dof, measured_states_flight  # noqa: E402
from aeroderiv_jax.sim import simulate_flight  # noqa: E402

CHAINS = ("paper", "matched")

#: The aims: mean within 0.3% of the truth, scatter within 30% of the
#: mean CRB.
BIAS_AIM_PCT = 0.3
SCATTER_AIM = 0.3


def true_inputs(oem_flight, raw):
    """``oem_flight`` with the model's inputs replaced by the twin's noise-free values (outputs
    beta, p, r, phi, ay still measured)."""
    new = {"da": raw["da_true"], "dr": raw["dr_true"], "q": raw["q_true"], "theta": raw["theta_true"],
           "alpha": raw["alpha"], "V": raw["V"], "qbar": raw["qbar"], "ax": raw["ax"], "az": raw["az"],
           "thrust_l": raw["thrust_l_true"], "thrust_r": raw["thrust_r_true"]}
    return oem_flight.with_channels(**new)


def _oem(flight, keys, input_noise=None):
    r, _ = fit_lateral_6dof(flight, ATTAS, input_noise=input_noise)
    out = {"estimates": [r.estimates[k] for k in keys], "crb": [r.crb[k] for k in keys],
           "crb_colored": [r.crb_colored[k] for k in keys], "status": r.status.name,
           "success": bool(r.success), "iterations": int(r.iterations)}
    if input_noise is not None:
        out["crb_input_noise"] = [r.crb_input_noise[k] for k in keys]
        out["input_noise"] = dict(r.input_noise)
    return out


def input_noise_levels(oem_flight, true_flight) -> dict:
    """{input channel: std} of ``lateral_6dof``'s inputs: the measured minus the noise-free
    values over the column's two segments (the noise a user would take from the sensors'
    specifications; here the twin's own)."""
    from aeroderiv_jax.oem import lateral_6dof, lateral_6dof_data
    from aeroderiv_jax.reproduce._oem import oem_segments

    segs = oem_segments(oem_flight)
    a, b = (lateral_6dof_data(f, ATTAS, segments=segs, ay="sensor") for f in (oem_flight, true_flight))
    d = np.concatenate([x - y for x, y in zip(a.u, b.u)], axis=0)
    return dict(zip(lateral_6dof(ATTAS).inputs, d.std(axis=0).tolist()))


def summarise(estimates, crb, truth, crb_colored=None) -> dict:
    """Per derivative (columns of ``estimates`` (draws, keys), ``crb`` alike, ``truth`` (keys,)):
    mean, bias % (of the truth) and its standard error, scatter (std over the draws, ddof 1) %,
    mean CRB %, scatter / mean CRB, and the same for ``crb_colored``."""
    E, C, T = (np.asarray(a, float) for a in (estimates, crb, truth))
    n = E.shape[0]
    sd = E.std(0, ddof=1) if n > 1 else np.full(T.shape, np.nan)
    out = {"mean": E.mean(0), "bias_pct": 100 * (E.mean(0) / T - 1),
           "bias_se_pct": 100 * sd / np.sqrt(n) / np.abs(T), "scatter_pct": 100 * sd / np.abs(T),
           "crb_pct": 100 * C.mean(0) / np.abs(T), "scatter_over_crb": sd / C.mean(0)}
    if crb_colored is not None:
        Cc = np.asarray(crb_colored, float)
        out["crb_colored_pct"] = 100 * Cc.mean(0) / np.abs(T)
        out["scatter_over_crb_colored"] = sd / Cc.mean(0)
    return {k: v.tolist() for k, v in out.items()}


def run(draws: int = 12, seeds: int = 1, iterations: int = 3000, pdm: bool = True, log=print) -> dict:
    from benchmarks.twin_noise import _errors

    from aeroderiv_jax.eem import eem, eem_table

    t0 = time.perf_counter()
    clean = simulate_flight(ATTAS, seed=0, noise=None)
    truth = clean.meta["truth"]
    keys = [k for k in truth if k[:2] in ("CY", "Cl", "Cn") and abs(truth[k]) >= 0.04]
    T = [truth[k] for k in keys]
    nf = _oem(measured_states_flight(clean, coefficients_from_raw(clean, ATTAS, chain="paper"), ATTAS), keys)
    config = FitConfig(iterations=iterations, seeds=seeds)
    oem_m, oem_t, actual = [], [], []
    others = {f"{m} {c}": [] for c in CHAINS for m in (("EEM", "PDM") if pdm else ("EEM",))}
    for r in range(draws):
        raw = simulate_flight(ATTAS, seed=r)
        flights = {c: coefficients_from_raw(raw, ATTAS, chain=c) for c in CHAINS}
        of = measured_states_flight(raw, flights["paper"], ATTAS)
        tf = true_inputs(of, raw)
        oem_m.append(_oem(of, keys, input_noise="estimate"))
        actual.append(input_noise_levels(of, tf))
        oem_t.append(_oem(tf, keys))
        for c in CHAINS:
            if pdm:
                for m, v in _errors(flights[c], truth, keys, config).items():
                    others[f"{m} {c}"].append(v)
            else:
                t = eem_table(eem(flights[c]))["EEM"]
                others[f"EEM {c}"].append([100.0 * (t[k]["avg"] / truth[k] - 1.0) for k in keys])
        log(f"  draw {r + 1}/{draws} done ({time.perf_counter() - t0:.0f} s)")

    def stack(rows, f):
        return np.array([x[f] for x in rows])

    out = {
        "keys": keys, "truth": dict(zip(keys, T)), "draws": draws, "noise_seeds": list(range(draws)),
        "network_seeds": seeds if pdm else 0, "iterations": iterations if pdm else 0,
        "noise_free_oem_error_pct": [100 * (e / t - 1) for e, t in zip(nf["estimates"], T)],
        "oem": summarise(stack(oem_m, "estimates"), stack(oem_m, "crb"), T, stack(oem_m, "crb_colored")),
        "oem_true_inputs": summarise(stack(oem_t, "estimates"), stack(oem_t, "crb"), T,
                                     stack(oem_t, "crb_colored")),
        "oem_status": [x["status"] for x in oem_m], "oem_success": [x["success"] for x in oem_m],
        "oem_true_inputs_status": [x["status"] for x in oem_t],
        "oem_input_noise": summarise(stack(oem_m, "estimates"), stack(oem_m, "crb_input_noise"), T),
        # the estimated input-noise levels against the twin's actual ones (mean over the draws)
        "input_noise_estimated_over_actual": {
            c: float(np.mean([m["input_noise"].get(c, 0.0) / a[c] for m, a in zip(oem_m, actual)]))
            for c in actual[0] if actual[0][c] > 0},
        "oem_draws": [x["estimates"] for x in oem_m], "oem_crb_draws": [x["crb"] for x in oem_m],
        "others_scatter_pct": {m: (np.asarray(v).std(0, ddof=1).tolist() if draws > 1 else None)
                               for m, v in others.items()},
        "others_mean_error_pct": {m: np.asarray(v).mean(0).tolist() for m, v in others.items()},
    }
    s = out["oem"]
    out["aims"] = {
        "bias_within_0.3pct": [abs(b) <= BIAS_AIM_PCT for b in s["bias_pct"]],
        "scatter_within_30pct_of_crb": [abs(x - 1) <= SCATTER_AIM for x in s["scatter_over_crb"]],
        "scatter_within_30pct_of_input_noise_bound": [
            abs(x - 1) <= SCATTER_AIM for x in out["oem_input_noise"]["scatter_over_crb"]],
    }
    out["seconds"] = time.perf_counter() - t0
    return out


def markdown(r: dict) -> str:
    keys, s, st, si = r["keys"], r["oem"], r["oem_true_inputs"], r["oem_input_noise"]
    oth = [m for m in r["others_scatter_pct"] if r["others_scatter_pct"][m] is not None]
    pdm_note = (f"PDM pools {r['network_seeds']} network seed(s), {r['iterations']} SCG iterations"
                if r["network_seeds"] else "PDM not run (--no-pdm)")
    cmd = (f"python -m benchmarks.oem_twin --draws {r['draws']}"
           + (f" --seeds {r['network_seeds']} --iterations {r['iterations']}" if r["network_seeds"] else " --no-pdm"))
    n_ok = sum(x == "CONVERGED" for x in r["oem_status"])
    lines = [
        f"ATTAS twin, noise as measured on the records, {r['draws']} noise draws (seeds 0-{r['draws'] - 1}). "
        f"OEM: `lateral_6dof` on the Ail and Rud manoeuvres, measured states, initial states estimated "
        f"({n_ok}/{r['draws']} converged, {sum(r['oem_success'])}/{r['draws']} a success). bias: mean over "
        "the draws against the truth, +- the standard error of that mean; scatter: standard deviation "
        "over the draws; CRB: mean over the draws of the white-residual bound (coloured: Morelli's; "
        "with input noise: the bound with the inputs' noise carried into the estimates, "
        "`oem(..., input_noise=\"estimate\")`, each input's white-noise level estimated from its own "
        "samples); "
        "all in % of the truth. EEM and PDM: the whole flight through each coefficient chain; "
        f"{pdm_note}. Command: `{cmd}` ({r['seconds']:.0f} s).",
        "",
        "| derivative | truth | OEM mean | bias % | noise-free % | scatter % | CRB % | scatter / CRB "
        "| CRB coloured % | scatter / CRB coloured | bound with input noise % | scatter / bound with input noise "
        "| true inputs: scatter / CRB | "
        + " | ".join(f"{m} scatter %" for m in oth) + " |",
        "|---|" + "---:|" * (12 + len(oth)),
    ]
    for i, k in enumerate(keys):
        cells = [k, f"{r['truth'][k]:.4f}", f"{s['mean'][i]:.4f}",
                 f"{s['bias_pct'][i]:+.2f} +- {s['bias_se_pct'][i]:.2f}",
                 f"{r['noise_free_oem_error_pct'][i]:+.3f}", f"{s['scatter_pct'][i]:.3f}",
                 f"{s['crb_pct'][i]:.3f}", f"{s['scatter_over_crb'][i]:.2f}",
                 f"{s['crb_colored_pct'][i]:.3f}", f"{s['scatter_over_crb_colored'][i]:.2f}",
                 f"{si['crb_pct'][i]:.3f}", f"{si['scatter_over_crb'][i]:.2f}",
                 f"{st['scatter_over_crb'][i]:.2f}"]
        cells += [f"{r['others_scatter_pct'][m][i]:.2f}" for m in oth]
        lines.append("| " + " | ".join(cells) + " |")
    a = r["aims"]
    ratio = r["input_noise_estimated_over_actual"]
    lines += ["", "Estimated input-noise level / the twin's actual one (mean over the draws): "
              + ", ".join(f"{c} {v:.2f}" for c, v in ratio.items()) + "."]
    lines += ["", f"Aims: OEM mean within {BIAS_AIM_PCT}% of the truth: {sum(a['bias_within_0.3pct'])}/"
              f"{len(keys)}; scatter within {100 * SCATTER_AIM:.0f}% of the mean (white) CRB: "
              f"{sum(a['scatter_within_30pct_of_crb'])}/{len(keys)}; scatter within "
              f"{100 * SCATTER_AIM:.0f}% of the mean bound with input noise: "
              f"{sum(a['scatter_within_30pct_of_input_noise_bound'])}/{len(keys)}."]
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--draws", type=int, default=12, help="noise draws (default 12)")
    ap.add_argument("--seeds", type=int, default=1, help="network seeds per PDM fit (default 1)")
    ap.add_argument("--iterations", type=int, default=3000, help="SCG iterations (default 3000)")
    ap.add_argument("--no-pdm", action="store_true", help="skip the PDM (EEM and OEM only)")
    ap.add_argument("-o", "--output", help="write every number to this JSON file")
    a = ap.parse_args(argv)
    if a.draws < 2 or a.seeds < 1 or a.iterations < 1:
        print("oem_twin: --draws must be at least 2, --seeds and --iterations positive", file=sys.stderr)
        return 2
    res = run(a.draws, a.seeds, a.iterations, pdm=not a.no_pdm,
              log=lambda s: print(s, file=sys.stderr, flush=True))
    if a.output:
        from aeroderiv_jax._io import atomic_write_json, provenance

        atomic_write_json(a.output, {"provenance": provenance(), "result": res})
    print(markdown(res))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
