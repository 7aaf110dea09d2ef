"""``aeroderiv oem``: the output-error method on record files or a project CSV.

    aeroderiv oem FLIGHT [MORE ...] --model NAME [--x0 first|zero|estimate] [--colored]
                  [--fix NAME=VALUE,...] [--start NAME=VALUE,...] [--json OUT] [-o DIR] [--force]
    aeroderiv oem u.csv --model unstable_short_period [--method plain|regression|decoupled|...|all]
    aeroderiv oem q1.csv [q2.csv ...] --model stall_kirchhoff | stall_kirchhoff_lag

Models and their data: ``lateral`` (TC01), ``lateral_pr`` (TC03), ``short_period`` (TC11) read
ATTAS record files (.mat/.asc) through :func:`~aeroderiv_jax.oem.tc01_data` and the like,
``hfb320_longitudinal`` (TC04) the HFB-320 record; ``lateral_6dof`` reads a project CSV with CG
channels (``aeroderiv data attas``, ``aeroderiv simulate``). Several files are several segments
(each CSV contributes all of its manoeuvres). ``unstable_short_period`` (TC06-10) reads
``aeroderiv data unstable``'s CSV or unStabAC_sim.asc, fitted by ``--method`` (``all``: every
method in one table with the simulation's truth). ``stall_kirchhoff`` (TC27) reads the CSV of
``aeroderiv data attas fAttas_qst01.asc`` (Mach from the ISA speed of sound at the CSV's
density, the CSV has no Mach column) or the fAttas_qst records themselves (Mach = channel 31);
``stall_kirchhoff_lag`` fits the static model first, then the lag model from its estimates, and
prints the likelihood-ratio test between them. Every fit prints a verdict: its status, the fit
quality (residuals against the noise level of the data) and the identified model's eigenvalues;
a poor fit is not a success (exit code 1). Prints estimates, Cramer-Rao bounds, RSTD,
correlations above 0.9 and det R of every iteration; ``--json`` writes them, ``-o DIR`` writes
``oem.json``, ``oem.md`` and one measured-against-simulated figure per segment.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from .._errors import AeroderivError
from ._eem import add_colored_arguments, colored_from_args

_HELP = "output-error estimates (Gauss-Newton on det R, exact sensitivities, Cramer-Rao bounds)"


def _models():
    from .. import oem as O

    def csv6(paths):
        from ..aircraft import ATTAS, Aircraft
        from ..flight import read_csv

        zs, us, x0s, ts, dt = [], [], [], [], None
        for p in paths:
            fl = read_csv(p)
            ac = fl.meta.get("aircraft")
            ac = Aircraft.from_dict(dict(ac), source=str(p)) if isinstance(ac, dict) else ATTAS
            d = O.lateral_6dof_data(fl, ac)
            if dt is not None and abs(d.dt - dt) > 1e-6 * dt:
                raise AeroderivError(f"{p}: sample time {d.dt:g} s differs from {dt:g} s")
            dt = d.dt
            zs += d.z
            us += d.u
            x0s += d.x0
            ts += d.t
        return O.oem_data(zs, us, dt, x0s, ts), ac

    return {
        "lateral": (O.lateral, O.tc01_data),
        "lateral_pr": (O.lateral_pr, O.tc03_data),
        "short_period": (O.short_period, O.tc11_data),
        "hfb320_longitudinal": (O.hfb320_longitudinal, None),
        "lateral_6dof": (O.lateral_6dof, csv6),
        "stall_kirchhoff": (O.stall_kirchhoff, _stall_data),
        "stall_kirchhoff_lag": (O.stall_kirchhoff_lag, _stall_data),
        "unstable_short_period": (O.unstable_short_period, None),
    }


MODEL_NAMES = ("lateral", "lateral_pr", "short_period", "hfb320_longitudinal", "lateral_6dof",
               "stall_kirchhoff", "stall_kirchhoff_lag", "unstable_short_period")


def _stall_data(paths, states: int):
    """The stall models' data: project CSVs (ISA Mach unless the CSV has a mach column) or
    fAttas_qst records (the project's chain, Mach = channel 31); one segment per manoeuvre."""
    from .. import oem as O
    from ..flight import read_csv

    parts, notes = [], []
    for p in paths:
        if p.suffix.lower() == ".csv":
            fl = read_csv(p)
            parts.append(O.stall_data(fl, states=states))
            if "mach" not in fl:
                notes.append(f"{p}: Mach = V / a(ISA at the CSV's density) (no mach column)")
        else:
            parts.append(O.stall_data_from_record(p, states=states))
    dts = sorted({round(d.dt, 9) for d in parts})
    if len(dts) > 1:
        raise AeroderivError(f"flights have different sample times {dts}")
    data = O.oem_data([z for d in parts for z in d.z], [u for d in parts for u in d.u],
                      parts[0].dt, [x for d in parts for x in d.x0],
                      [t for d in parts for t in d.t])
    return data, notes


def register(subparsers) -> None:
    p = subparsers.add_parser("oem", help=_HELP, description=_HELP + ". " + (
        "Record files (.mat/.asc) for lateral, lateral_pr, short_period (ATTAS) and "
        "hfb320_longitudinal (HFB-320); a project CSV for lateral_6dof. Several files are "
        "several segments."))
    p.add_argument("flights", nargs="*", metavar="FLIGHT", help="record file(s) or CSV(s)")
    p.add_argument("--model", required=True, choices=MODEL_NAMES)
    p.add_argument("--x0", choices=("first", "zero", "estimate"),
                   help="initial states: each segment's first measured sample, zeros, or "
                   "estimated (from the model's choice); default: the model's choice")
    add_colored_arguments(p)
    p.add_argument("--fix", metavar="NAME=VALUE,...", help="parameters held at given values")
    p.add_argument("--start", metavar="NAME=VALUE,...", help="start values")
    p.add_argument("--max-iter", type=int, default=50)
    p.add_argument("--method", default=None, metavar="METHOD",
                   help="unstable_short_period only: plain (default), regression, decoupled, "
                   "decoupled_full, stabilized, eigen_shift, or all (one table)")
    p.add_argument("--json", metavar="OUT.json", help="write the result as JSON")
    p.add_argument("-o", "--output", metavar="DIR", help="write oem.json, oem.md and figures")
    p.add_argument("--force", action="store_true", help="overwrite existing outputs")
    p.set_defaults(func=run)


def _pairs(text: str | None, option: str, model) -> dict:
    out = {}
    if not text:
        return out
    for item in text.split(","):
        if not item.strip():
            continue
        name, sep, value = item.partition("=")
        name = name.strip()
        if not sep:
            raise AeroderivError(f"{option}: {item!r}: expected NAME=VALUE")
        if name not in model.start:
            raise AeroderivError(f"{option}: unknown parameter {name!r} of model {model.name} "
                                 f"(has: {', '.join(model.start)})")
        try:
            v = float(value)
        except ValueError:
            raise AeroderivError(f"{option}: {name}={value!r}: not a number") from None
        out[name] = v
    return out


def _x0(data, model, how: str):
    import numpy as np

    if how == "zero":
        return data._replace(x0=tuple(np.zeros(len(model.states)) for _ in data.z))
    cols = []
    for s in model.states:
        if s not in model.outputs:
            raise AeroderivError(f"--x0 first: state {s!r} of model {model.name} is not an output")
        cols.append(model.outputs.index(s))
    return data._replace(x0=tuple(z[0, cols].copy() for z in data.z))


def fit(args: argparse.Namespace):
    """(result, model, data, paths) of the command's fit (also used by tests)."""
    from .. import oem as O

    paths = [Path(f) for f in args.flights]
    for p in paths:
        if not p.is_file():
            raise AeroderivError(f"{p}: file not found")
    make, build = _models()[args.model]
    method = getattr(args, "method", None)
    if method is not None and args.model != "unstable_short_period":
        raise AeroderivError(f"--method: only for --model unstable_short_period, not {args.model}")
    notes = []
    if args.model == "unstable_short_period":
        method = method or "plain"
        if method not in O.UNSTABLE_METHODS:
            raise AeroderivError(f"--method {method!r}: unknown (one of "
                                 f"{', '.join(O.UNSTABLE_METHODS)}, all)")
        if len(paths) != 1:
            raise AeroderivError("unstable_short_period: one file (unStabAC_sim.asc or its CSV)")
        data, model = O.unstable_data(paths[0], method), make(method)
    elif args.model.startswith("stall_kirchhoff"):
        lag = args.model == "stall_kirchhoff_lag"
        data, notes = build(paths, 1 if lag else 0)
        model = make()
    elif args.model == "hfb320_longitudinal":
        if len(paths) != 1:
            raise AeroderivError("hfb320_longitudinal: one record file (hfb320_1_10.asc)")
        data, model = O.tc04_data(paths[0]), make()
    elif args.model == "lateral_6dof":
        data, ac = build(paths)
        model = make(ac)
    else:
        data, model = build(paths), make()
    fixed = _pairs(args.fix, "--fix", model)
    start = _pairs(args.start, "--start", model)
    both = sorted(set(fixed) & set(start))
    if both:
        raise AeroderivError(f"--fix and --start both name {', '.join(both)}")
    model = model.replace(start={**start, **fixed}, fixed=model.fixed | set(fixed))
    if args.x0 == "estimate":
        model = model.replace(x0="estimate")
    elif args.x0:
        data = _x0(data, model, args.x0)
    if int(args.max_iter) < 0:
        raise AeroderivError(f"--max-iter {args.max_iter}: expected >= 0")
    for n in notes:
        print("note: " + n)
    res = O.oem(model, data, colored=getattr(args, "colored_method", None) or False,
                max_lag=getattr(args, "max_lag", None),
                max_iter=args.max_iter)
    return res, model, data, paths


def _stall_lr(args, paths):
    """stall_kirchhoff_lag: the static fit, then the lag model from its estimates; the
    likelihood-ratio test between them."""
    from .. import oem as O

    fixed = _pairs(args.fix, "--fix", O.stall_kirchhoff_lag())
    static_fixed = {k: v for k, v in fixed.items() if k != "tau1"}
    d0, _ = _stall_data(paths, 0)
    m0 = O.stall_kirchhoff()
    m0 = m0.replace(start=static_fixed, fixed=set(static_fixed))
    r0 = O.oem(m0, d0, max_iter=args.max_iter)
    start = {k: r0.estimates[k] for k in r0.names}
    start.update(_pairs(args.start, "--start", O.stall_kirchhoff_lag()))
    args.start = ",".join(f"{k}={v!r}" for k, v in start.items() if k not in fixed)
    res, model, data, paths = fit(args)
    return r0, res, model, data, paths, O.likelihood_ratio(r0, res)


def _run_all_methods(args, paths) -> int:
    """--method all: every method on the unstable aircraft, one table with the truth."""
    from .. import oem as O
    from .._io import atomic_write_json, atomic_write_text
    from ..oem._unstable import truth_eigenvalues

    if len(paths) != 1:
        raise AeroderivError("unstable_short_period: one file (unStabAC_sim.asc or its CSV)")
    rows = {}
    for m in O.UNSTABLE_METHODS:
        res = O.oem(O.unstable_short_period(m), O.unstable_data(paths[0], m),
                    max_iter=args.max_iter)
        rows[m] = res
    text = _methods_table(rows, O.UNSTABLE_TRUTH, truth_eigenvalues())
    print(text, end="")
    doc = {"model": "unstable_short_period", "truth": dict(O.UNSTABLE_TRUTH),
           "truth_eigenvalues": [float(e) for e in truth_eigenvalues()],
           "methods": {m: _quality_doc(r) | {"iterations": r.iterations, "det_R": r.det_R,
                                             "estimates": dict(r.estimates),
                                             "std_errors": dict(r.crb)}
                       for m, r in rows.items()}}
    if args.json:
        atomic_write_json(args.json, doc)
        print(f"wrote {args.json}")
    if args.output:
        from .._io import prepare_output_dir

        out = prepare_output_dir(args.output, force=args.force)
        atomic_write_json(out / "oem.json", doc)
        atomic_write_text(out / "oem.md", text)
        print(f"wrote {out}")
    return 0


def _methods_table(rows: dict, truth: dict, truth_ev) -> str:
    names = ("Z_w", "Z_de", "M_w", "M_q", "M_de")
    lines = ["| method | status | fit | iterations | det R | " + " | ".join(names)
             + " | eigenvalues |", "|---|---|---|---:|---:|" + "---:|" * len(names) + "---|"]
    for m, r in rows.items():
        cells = [f"{r.estimates[n]:.6g} ({r.crb[n]:.2g})" for n in names]
        ev = ", ".join(f"{complex(e).real:.4g}" if abs(complex(e).imag) < 1e-12
                       else f"{complex(e).real:.4g}{complex(e).imag:+.4g}j" for e in r.eigenvalues)
        ok = "" if r.success else " NOT a success"
        lines.append(f"| {m} | {r.status.name.lower()}{ok} | {r.fit_quality} | {r.iterations} | "
                     f"{r.det_R:.4g} | " + " | ".join(cells) + f" | {ev} |")
    lines.append("| truth (simulation) | | | | | " + " | ".join(
        f"{truth[n]:g}" if n in truth else "-" for n in names) + " | "
        + ", ".join(f"{e:.5g}" for e in truth_ev) + " |")
    return "\n".join(lines) + "\n"


def _quality_doc(res) -> dict:
    return {
        "status": res.status.name.lower(),
        "success": res.success,
        "verdict": res.verdict,
        "fit_quality": res.fit_quality,
        "fit_ratios": dict(res.fit_ratios),
        "eigenvalues": [[complex(e).real, complex(e).imag] for e in res.eigenvalues],
        "stable": res.stable,
    }


def _table(res, colored: bool) -> list[str]:
    head = f"{'parameter':<14}{'estimate':>14}{'CRB':>12}{'RSTD %':>9}"
    lines = [head + (f"{'CRB col.':>12}" if colored else "")]
    for n in res.names:
        row = f"{n:<14}{res.estimates[n]:>14.6g}{res.crb[n]:>12.3g}{res.rstd[n]:>9.2f}"
        if colored and res.crb_colored:
            row += f"{res.crb_colored[n]:>12.3g}"
        lines.append(row)
    fixed = [n for n in res.estimates if n not in res.names]
    if fixed:
        lines.append("fixed: " + ", ".join(f"{n}={res.estimates[n]:g}" for n in fixed))
    return lines


def document(res, model, data, paths, args) -> dict:
    from .._io import provenance

    doc = {
        "model": res.model,
        "status": res.status.name.lower(),
        "message": res.message,
        "iterations": res.iterations,
        "det_R_history": list(res.cost_history),
        "estimates": {n: res.estimates[n] for n in res.estimates},
        "free": list(res.names),
        "std_errors": dict(res.crb),
        "rstd_pct": dict(res.rstd),
        "correlations_above_0.9": [[a, b, r] for a, b, r in res.high_correlations],
        "R": res.R.tolist(),
        "det_R": res.det_R,
        "outputs": list(model.outputs),
        "segments": [{"file": str(paths[i]) if len(paths) == len(data.z) else None,
                      "samples": int(z.shape[0]),
                      "x0": [float(v) for v in x0]}
                     for i, (z, x0) in enumerate(zip(data.z, data.x0))],
        "dt": data.dt,
        **{k: v for k, v in _quality_doc(res).items() if k != "status"},
        "compile_seconds": res.compile_seconds,
        "seconds_per_iteration": res.seconds_per_iteration,
        "provenance": provenance(config=vars(args) | {"func": None}, inputs=paths),
    }
    if res.crb_colored is not None:
        doc["std_errors_colored"] = dict(res.crb_colored)
        doc["colored"] = {"estimator": res.colored_method, "max_lag": res.max_lag}
    return doc


def _markdown(doc: dict) -> str:
    colored = "std_errors_colored" in doc
    lines = [f"# Output error: {doc['model']}", "",
             f"status {doc['status']}, {doc['iterations']} iterations, det R = {doc['det_R']:.5g}",
             "", f"**{doc['verdict']}**", "", "| parameter | estimate | CRB | RSTD % |" + (" CRB coloured |" if colored else ""),
             "|---|---:|---:|---:|" + ("---:|" if colored else "")]
    for n in doc["free"]:
        row = (f"| {n} | {doc['estimates'][n]:.6g} | {doc['std_errors'][n]:.3g} | "
               f"{doc['rstd_pct'][n]:.2f} |")
        if colored:
            row += f" {doc['std_errors_colored'][n]:.3g} |"
        lines.append(row)
    if doc["correlations_above_0.9"]:
        lines += ["", "Correlations above 0.9: " + ", ".join(
            f"{a}/{b} {r:+.3f}" for a, b, r in doc["correlations_above_0.9"])]
    return "\n".join(lines) + "\n"


def _figure(res, model, data, i):
    import numpy as np
    from matplotlib.figure import Figure

    z, y = data.z[i], res.y[i]
    t = data.t[i] if data.t else data.dt * np.arange(z.shape[0])
    ny = z.shape[1]
    fig = Figure(figsize=(8, 1.6 * ny + 0.6))
    axes = fig.subplots(ny, 1, sharex=True, squeeze=False)[:, 0]
    for k, ax in enumerate(axes):
        ax.plot(t, z[:, k], lw=0.9, label="measured")
        ax.plot(t, y[:, k], lw=0.9, ls="--", label="model")
        ax.set_ylabel(model.outputs[k])
    axes[0].legend(loc="upper right", fontsize=8)
    axes[0].set_title(f"{model.name}: segment {i}")
    axes[-1].set_xlabel("t, s")
    fig.tight_layout()
    return fig


def run(args: argparse.Namespace) -> int:
    from .._io import atomic_savefig, atomic_write_json, atomic_write_text, prepare_output_dir

    args.colored_method, args.max_lag = colored_from_args(
        args, "flights", "record file or CSV given (aeroderiv oem FLIGHT ... --model NAME)")
    if args.json and Path(args.json).exists() and not args.force:
        raise AeroderivError(f"{args.json}: exists (use --force to overwrite)")
    if args.output:
        out = Path(args.output)
        if out.exists() and (not out.is_dir() or any(out.iterdir())) and not args.force:
            raise AeroderivError(f"{out}: output directory exists and is not empty "
                                 "(use --force to overwrite)")
    paths = [Path(f) for f in args.flights]
    if args.model == "unstable_short_period" and getattr(args, "method", None) == "all":
        for p in paths:
            if not p.is_file():
                raise AeroderivError(f"{p}: file not found")
        return _run_all_methods(args, paths)
    lr = None
    if args.model == "stall_kirchhoff_lag":
        for p in paths:
            if not p.is_file():
                raise AeroderivError(f"{p}: file not found")
        r0, res, model, data, paths, lr = _stall_lr(args, paths)
    else:
        res, model, data, paths = fit(args)
    n = sum(z.shape[0] for z in data.z)
    print(f"OEM {model.name} on {', '.join(map(str, paths))}: {len(data.z)} segment(s), {n} "
          f"samples, dt {data.dt:g} s; {len(res.names)} free parameters")
    for k, J in enumerate(res.cost_history):
        print(f"  iteration {k:>2}: det R = {J:.6e}")
    print(f"status {res.status.name.lower()} after {res.iterations} iterations "
          f"(converged: relative change of det R below 1e-4)")
    for line in _table(res, res.crb_colored is not None):
        print(line)
    if res.high_correlations:
        print("correlations above 0.9:")
        for a, b, r in res.high_correlations:
            print(f"  {a} / {b}: {r:+.3f}")
    print(res.verdict)
    doc = document(res, model, data, paths, args)
    if lr is not None:
        print(f"likelihood-ratio test, stall_kirchhoff (det R {r0.det_R:.6e}, "
              f"{r0.iterations} iterations) against stall_kirchhoff_lag: LR = "
              f"{lr['statistic']:.4g}, {lr['dof']} degree(s) of freedom, p = {lr['p_value']:.3g}")
        doc["likelihood_ratio"] = lr | {"restricted": "stall_kirchhoff",
                                        "restricted_det_R": r0.det_R,
                                        "restricted_estimates": dict(r0.estimates)}
    if args.json:
        atomic_write_json(args.json, doc)
        print(f"wrote {args.json}")
    if args.output:
        out = prepare_output_dir(args.output, force=args.force)
        atomic_write_json(out / "oem.json", doc)
        atomic_write_text(out / "oem.md", _markdown(doc))
        for i in range(len(data.z)):
            atomic_savefig(_figure(res, model, data, i), out / f"segment_{i}.png")
        print(f"wrote {out}")
    return 1 if res.status.name in ("DIVERGED", "NONFINITE") or res.fit_quality == "poor" else 0
