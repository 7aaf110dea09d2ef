"""``aeroderiv oem``: the output-error method on record files or a project CSV.

    aeroderiv oem FLIGHT [MORE ...] --model NAME [--x0 first|zero|estimate] [--colored]
                  [--fix NAME=VALUE,...] [--start NAME=VALUE,...] [--json OUT] [-o DIR] [--force]

Models and their data: ``lateral`` (TC01), ``lateral_pr`` (TC03), ``short_period`` (TC11) read
ATTAS record files (.mat/.asc) through :func:`~aeroderiv_jax.oem.tc01_data` and the like,
``hfb320_longitudinal`` (TC04) the HFB-320 record; ``lateral_6dof`` reads a project CSV with CG
channels (``aeroderiv data attas``, ``aeroderiv simulate``). Several files are several segments
(each CSV contributes all of its manoeuvres). Prints estimates, Cramer-Rao bounds, RSTD,
correlations above 0.9 and det R of every iteration; ``--json`` writes them, ``-o DIR`` writes
``oem.json``, ``oem.md`` and one measured-against-simulated figure per segment.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from .._errors import AeroderivError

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
    }


MODEL_NAMES = ("lateral", "lateral_pr", "short_period", "hfb320_longitudinal", "lateral_6dof")


def register(subparsers) -> None:
    p = subparsers.add_parser("oem", help=_HELP, description=_HELP + ". " + (
        "Record files (.mat/.asc) for lateral, lateral_pr, short_period (ATTAS) and "
        "hfb320_longitudinal (HFB-320); a project CSV for lateral_6dof. Several files are "
        "several segments."))
    p.add_argument("flights", nargs="+", metavar="FLIGHT", help="record file(s) or CSV(s)")
    p.add_argument("--model", required=True, choices=MODEL_NAMES)
    p.add_argument("--x0", choices=("first", "zero", "estimate"),
                   help="initial states: each segment's first measured sample, zeros, or "
                   "estimated (from the model's choice); default: the model's choice")
    p.add_argument("--colored", action="store_true",
                   help="also the bounds corrected for coloured residuals")
    p.add_argument("--fix", metavar="NAME=VALUE,...", help="parameters held at given values")
    p.add_argument("--start", metavar="NAME=VALUE,...", help="start values")
    p.add_argument("--max-iter", type=int, default=50)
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
    if args.model == "hfb320_longitudinal":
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
    res = O.oem(model, data, colored=args.colored, max_iter=args.max_iter)
    return res, model, data, paths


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
        "compile_seconds": res.compile_seconds,
        "seconds_per_iteration": res.seconds_per_iteration,
        "provenance": provenance(config=vars(args) | {"func": None}, inputs=paths),
    }
    if res.crb_colored is not None:
        doc["std_errors_colored"] = dict(res.crb_colored)
    return doc


def _markdown(doc: dict) -> str:
    colored = "std_errors_colored" in doc
    lines = [f"# Output error: {doc['model']}", "",
             f"status {doc['status']}, {doc['iterations']} iterations, det R = {doc['det_R']:.5g}",
             "", "| parameter | estimate | CRB | RSTD % |" + (" CRB coloured |" if colored else ""),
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

    if args.json and Path(args.json).exists() and not args.force:
        raise AeroderivError(f"{args.json}: exists (use --force to overwrite)")
    if args.output:
        out = Path(args.output)
        if out.exists() and (not out.is_dir() or any(out.iterdir())) and not args.force:
            raise AeroderivError(f"{out}: output directory exists and is not empty "
                                 "(use --force to overwrite)")
    res, model, data, paths = fit(args)
    n = sum(z.shape[0] for z in data.z)
    print(f"OEM {model.name} on {', '.join(map(str, paths))}: {len(data.z)} segment(s), {n} "
          f"samples, dt {data.dt:g} s; {len(res.names)} free parameters")
    for k, J in enumerate(res.cost_history):
        print(f"  iteration {k:>2}: det R = {J:.6e}")
    print(f"status {res.status.name.lower()} after {res.iterations} iterations "
          f"(converged: relative change of det R below 1e-4)")
    for line in _table(res, args.colored):
        print(line)
    if res.high_correlations:
        print("correlations above 0.9:")
        for a, b, r in res.high_correlations:
            print(f"  {a} / {b}: {r:+.3f}")
    doc = document(res, model, data, paths, args)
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
    return 1 if res.status.name in ("DIVERGED", "NONFINITE") else 0
