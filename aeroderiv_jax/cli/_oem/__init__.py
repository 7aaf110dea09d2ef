"""``aeroderiv oem``: the output-error method on record files or a project CSV.

    aeroderiv oem FLIGHT [MORE ...] --model NAME [--x0 first|zero|estimate] [--colored]
                  [--fix NAME=VALUE,...] [--start NAME=VALUE,...] [--ay cg|sensor] [--input-noise INPUT=STD,...|estimate]
                  [--json OUT] [-o DIR] [--force]
    aeroderiv oem u.csv --model unstable_short_period [--method plain|regression|decoupled|...|all]
    aeroderiv oem q1.csv [q2.csv ...] --model stall_kirchhoff | stall_kirchhoff_lag
    aeroderiv oem hfb320_1_10.asc --model hfb320_longitudinal [--neural-oe N]
                  [--neural-oe-method gauss-newton|scg|bfgs] [--neural-start-iterations K]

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
``oem.json``, ``oem.md`` and one measured-against-simulated figure per segment. ``--neural-oe N``
(``hfb320_longitudinal``): the paper's network trained N iterations by output error inside the
same equations, its PDM beside the OEM's estimates and its simulated outputs in the figures
(:mod:`._neural`).

This module holds the parser and the run; the fits are :mod:`._fit` (models, their data, the
options' parameters, the likelihood-ratio test of the stall models), the tables, documents and
figures :mod:`._output`.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from ..._errors import AeroderivError
from .._eem import add_colored_arguments, colored_from_args
from ._fit import MODEL_NAMES, _stall_lr, fit
from ._neural import check_neural_args, run_neural
from ._output import _figure, _markdown, _methods_table, _quality_doc, _table, document

_HELP = "output-error estimates (Gauss-Newton on det R, exact sensitivities, Cramer-Rao bounds)"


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
    p.add_argument("--ay", choices=("cg", "sensor"), default=None,
                   help="lateral_6dof only: fit the lateral specific force at the CG (channel ay, "
                   "the default) or where the accelerometer sits (channel ay_acc, with the "
                   "model's own angular accelerations: nothing differentiated)")
    p.add_argument("--input-noise", metavar="INPUT=STD,...|estimate",
                   help="measurement-noise std of inputs (white, the channel's units), or "
                   "'estimate' (each input's from its own samples): also print the bounds with "
                   "that noise carried into the estimates (the Cramer-Rao bound takes the inputs "
                   "as exact)")
    p.add_argument("--max-iter", type=int, default=50)
    p.add_argument("--method", default=None, metavar="METHOD",
                   help="unstable_short_period only: plain (default), regression, decoupled, "
                   "decoupled_full, stabilized, eigen_shift, or all (one table)")
    p.add_argument("--neural-oe", type=int, default=None, metavar="N",
                   help="hfb320_longitudinal only: also train the paper's network inside the same "
                   "equations by N iterations of output error (started from its fit on the "
                   "record's coefficients) and print its PDM beside the OEM's estimates")
    p.add_argument("--neural-oe-method", default=None, choices=("gauss-newton", "scg", "bfgs"),
                   help="--neural-oe: the optimiser (default gauss-newton)")
    p.add_argument("--neural-start-iterations", type=int, default=None, metavar="K",
                   help="--neural-oe: SCG iterations of the start network's coefficient fit "
                   "(default 1000)")
    p.add_argument("--json", metavar="OUT.json", help="write the result as JSON")
    p.add_argument("-o", "--output", metavar="DIR", help="write oem.json, oem.md and figures")
    p.add_argument("--force", action="store_true", help="overwrite existing outputs")
    p.set_defaults(func=run)


def _run_all_methods(args, paths) -> int:
    """--method all: every method on the unstable aircraft, one table with the truth."""
    from ... import oem as O
    from ..._io import atomic_write_json, atomic_write_text
    from ...oem._unstable import truth_eigenvalues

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
        from ..._io import prepare_output_dir

        out = prepare_output_dir(args.output, force=args.force)
        atomic_write_json(out / "oem.json", doc)
        atomic_write_text(out / "oem.md", text)
        print(f"wrote {out}")
    return 0


def run(args: argparse.Namespace) -> int:
    from ..._io import atomic_savefig, atomic_write_json, atomic_write_text, prepare_output_dir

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
    if args.ay is not None and args.model != "lateral_6dof":
        raise AeroderivError(f"--ay: only for --model lateral_6dof, not {args.model}")
    if args.input_noise and (args.model == "stall_kirchhoff_lag" or getattr(args, "method", None) == "all"):
        raise AeroderivError("--input-noise: not with --model stall_kirchhoff_lag or --method all "
                             "(several fits in one table)")
    check_neural_args(args)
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
    for line in _table(res, res.crb_colored is not None, res.crb_input_noise is not None):
        print(line)
    if res.high_correlations:
        print("correlations above 0.9:")
        for a, b, r in res.high_correlations:
            print(f"  {a} / {b}: {r:+.3f}")
    print(res.verdict)
    doc = document(res, model, data, paths, args)
    neural_y = None
    if args.neural_oe is not None:
        doc["neural_oe"], neural_y = run_neural(args, res, data)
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
            atomic_savefig(_figure(res, model, data, i, neural_y), out / f"segment_{i}.png")
        print(f"wrote {out}")
    neural_failed = not doc.get("neural_oe", {}).get("ok", True)
    return 1 if (res.status.name in ("DIVERGED", "NONFINITE") or res.fit_quality == "poor"
                 or neural_failed) else 0
