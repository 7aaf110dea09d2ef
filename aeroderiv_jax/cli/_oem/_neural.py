"""``aeroderiv oem ... --model hfb320_longitudinal --neural-oe N``: the neural output error beside
the OEM on the same record.

After the OEM fit, the paper's network (vhat, alpha, qhat, de) -> (CD, CL, Cm) is fitted on the
record's coefficients (:func:`aeroderiv_jax.neural_oem.hfb320_coefficients`: the output equations
inverted at the measured samples; ``--neural-start-iterations`` SCG iterations, one seed) and
trained N iterations by output error inside the same equations
(:func:`aeroderiv_jax.neural_oem.fit_hfb320_output_error`, ``--neural-oe-method``, x0 as the
OEM's data). Its PDM (TC04's keys) is printed beside the OEM's estimates and bounds, and goes to
``oem.json`` / ``--json`` under ``neural_oe`` and to ``oem.md`` as a second table.
"""

from __future__ import annotations

import numpy as np

from ..._errors import AeroderivError

#: The models ``--neural-oe`` serves: the network inside their equations.
NEURAL_MODELS = ("hfb320_longitudinal",)


def check_neural_args(args) -> None:
    """One line for an option that does not fit, before anything is fitted."""
    n = getattr(args, "neural_oe", None)
    if n is None:
        for opt in ("neural_oe_method", "neural_start_iterations"):
            if getattr(args, opt, None) is not None:
                raise AeroderivError(f"--{opt.replace('_', '-')}: only with --neural-oe N")
        return
    if args.model not in NEURAL_MODELS:
        raise AeroderivError(f"--neural-oe: only for --model {', '.join(NEURAL_MODELS)}, not "
                             f"{args.model} (the lateral network: aeroderiv fit --by output-error)")
    if n < 1:
        raise AeroderivError(f"--neural-oe {n}: expected output-error iterations >= 1")
    k = getattr(args, "neural_start_iterations", None)
    if k is not None and k < 1:
        raise AeroderivError(f"--neural-start-iterations {k}: expected >= 1")
    if getattr(args, "colored_method", None) or getattr(args, "input_noise", None):
        raise AeroderivError("--neural-oe: not with --colored or --input-noise (those bound the "
                             "OEM's estimates only)")


def run_neural(args, res, data) -> tuple[dict, tuple]:
    """The neural OE on ``data`` (the OEM's), printed beside ``res``; returns its document and
    its simulated outputs per segment (the first seed's)."""
    from ...fitting import FitConfig
    from ...neural_oem import NeuralOemConfig, fit_hfb320_output_error

    method = args.neural_oe_method or "gauss-newton"
    fc = FitConfig(arch="paper", seeds=1, iterations=args.neural_start_iterations or 1000)
    # tol: Gauss-Newton's det R test, tighter than the default so that the network runs on (the
    # other methods do not read it)
    oc = NeuralOemConfig(method=method, iterations=int(args.neural_oe), x0="data", tol=1e-6)
    print(f"neural output error: the paper's network fitted on the record's coefficients "
          f"({fc.iterations} SCG iterations), then {oc.iterations} {method} iterations inside "
          f"the {res.model} equations")
    fit = fit_hfb320_output_error(data, fit_config=fc, config=oc, progress=True)
    r, pdm, start = fit.result, fit.tables["PDM"], fit.tables["PDM_start"]
    keys = [k for k in res.estimates if k in pdm]
    doc = {
        "method": method, "iterations": int(r.iterations[0]), "status": r.message,
        "ok": bool(r.ok[0]),
        "start_cost": float(r.start_cost[0]), "cost": float(r.cost[0]),
        "oem_cost": 0.5 * float(np.log(res.det_R)),
        "start_fit": {"arch": fc.arch, "iterations": fc.iterations, "seeds": fc.seeds},
        "estimates": {k: pdm[k]["avg"] for k in keys},
        "rstd_pct": {k: pdm[k]["rstd_pct"] for k in keys},
        "start_estimates": {k: start[k]["avg"] for k in keys},
        "minus_oem_pct": {k: 100.0 * (pdm[k]["avg"] / res.estimates[k] - 1.0) for k in keys},
        "other_derivatives": {k: v["avg"] for k, v in pdm.items() if k not in res.estimates},
        "compile_seconds": r.compile_seconds, "run_seconds": r.run_seconds,
    }
    for line in neural_lines(doc, res.estimates, res.crb):
        print(line)
    return doc, tuple(y[0] for y in r.y)


def neural_lines(doc: dict, estimates, crb) -> list[str]:
    """The Markdown table of ``doc`` (``run_neural``'s) beside the OEM's ``estimates`` and
    bounds ``crb``."""
    lines = [f"neural OE {doc['status']} after {doc['iterations']} {doc['method']} iterations: "
             f"J = (1/2) log det R {doc['start_cost']:.4f} -> {doc['cost']:.4f} (OEM "
             f"{doc['oem_cost']:.4f})", "",
             "| derivative | OEM | CRB | neural OE (PDM) | RSTD % | neural - OEM % | start network |",
             "|---|---:|---:|---:|---:|---:|---:|"]
    for k, v in doc["estimates"].items():
        rstd, bound = doc["rstd_pct"][k], crb.get(k)
        bound = "fixed" if bound is None else format(bound, ".3g")
        rstd = "-" if rstd is None else format(rstd, ".2f")
        lines.append(f"| {k} | {estimates[k]:.6g} | {bound} | {v:.6g} | {rstd} | "
                     f"{doc['minus_oem_pct'][k]:+.2f} | {doc['start_estimates'][k]:.6g} |")
    if doc["other_derivatives"]:
        lines += ["", "derivatives of the network that the OEM's model has not: " + ", ".join(
            f"{k} = {v:.4g}" for k, v in doc["other_derivatives"].items())]
    return lines
