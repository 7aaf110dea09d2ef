"""``aeroderiv fit``: the everyday command - train, derive, compare with the EEM, keep the model.

The files are assembled and written by :func:`aeroderiv_jax.report.fit_results` and
:func:`aeroderiv_jax.report.write_fit_results`; this module parses, trains, prints.

``--by output-error`` (:mod:`aeroderiv_jax.neural_oem`, run by :mod:`._fit_oe`): the networks fitted on the coefficients
as above are then trained inside the lateral equations of motion on the flight's CG channels
(beta, p, r, phi measured and ay at the CG, or ay_acc at the accelerometer with ``--ay sensor``;
``--oe-iterations``, ``--oe-method``, ``--x0``, ``--segments``); with ``--outputs CD,CL,Cm``
the network (vhat, alpha, qhat, de) -> (CD, CL, Cm) is fitted on the coefficients inverted from
the measured ax, az, qdot (:func:`~aeroderiv_jax.neural_oem.hfb320_coefficients`) and trained
inside the HFB-320 longitudinal equations (FVSysID's TC04, the HFB-320's constants) on the
measured V, alpha, theta, q, qdot, ax, az of ``aeroderiv data hfb320``'s CSV,
and the derivatives are read off the trained networks. The same files (derivatives.json with
``PDM`` the output-error network's, ``PDM_coefficients`` the start's, ``EEM``; train.json with
both trainings; model.npz the trained networks) and a measured-against-simulated figure per
segment (``segment_<i>.png``).
"""

from __future__ import annotations

import time


#: --inputs' default (the paper's regressors)
DEFAULT_INPUTS = "beta,pstar,rstar,da,dr"


def _names(s: str, what: str):
    from .._errors import AeroderivError

    names = tuple(n.strip() for n in s.split(",") if n.strip())
    if not names:
        raise AeroderivError(f"--{what}: give at least one channel name")
    if len(set(names)) != len(names):
        raise AeroderivError(f"--{what} {s!r}: a channel is named twice")
    return names


def register(sub):
    from ..train import METHODS

    p = sub.add_parser(
        "fit",
        help="train networks on a flight CSV and write PDM, delta and EEM derivatives",
        description="Train networks (SCG by default) on FLIGHT.csv, read the derivatives off them "
        "(PDM: autodiff Jacobians at every sample; delta: Eq. 26), run the equation-error method "
        "on the same regressors, and write OUT/derivatives.json, OUT/derivatives.md, OUT/train.json "
        "and OUT/model.npz.",
    )
    p.add_argument("flight", metavar="FLIGHT.csv", help="flight in the project's CSV format")
    p.add_argument("--inputs", default=DEFAULT_INPUTS, help=f"regressors (default {DEFAULT_INPUTS})")
    p.add_argument("--outputs", default="CY,Cl,Cn", help="coefficients (default CY,Cl,Cn)")
    p.add_argument("--method", default="scg", choices=METHODS, help="training method (default scg)")
    p.add_argument("--iterations", type=int, default=3000, help="training iterations (default 3000)")
    p.add_argument("--hvp", choices=("fd", "exact", "rop"), default="fd",
                   help="SCG's step-2 curvature: 'fd' (the paper's finite difference, default), "
                   "'exact' (autodiff Hessian-vector product) or 'rop' (exact R-operator from the "
                   "kept layer outputs: one tanh pass per iteration; faster in train(), not yet in fit and study: see benchmarks/README.md)")
    p.add_argument("--seeds", type=int, default=5, help="initialisations trained together (default 5)")
    p.add_argument("--seed", type=int, default=0, help="base random seed (default 0)")
    p.add_argument("--arch", default="paper",
                   help="'paper' (one 5-1-13-1 network per output), 'joint' (one n-13-m network), "
                   "'per_output:H1,H2,...' or 'joint:H1,H2,...' (default paper; general networks "
                   "for higher-order work: the paper's makes every Hessian rank one)")
    p.add_argument("--float32", action="store_true", help="train in float32 (default float64)")
    p.add_argument("--by", choices=("coefficients", "output-error"), default="coefficients",
                   help="'coefficients' (the paper: networks fitted to CY, Cl, Cn; default) or "
                   "'output-error' (those networks then trained inside the lateral equations of "
                   "motion on the measured beta, p, r, phi, ay; needs the CG channels of "
                   "'aeroderiv data attas' or 'aeroderiv simulate'; with --outputs CD,CL,Cm "
                   "the HFB-320 longitudinal equations instead, on the measured V, alpha, theta, "
                   "q, qdot, ax, az of 'aeroderiv data hfb320')")
    p.add_argument("--oe-iterations", type=int, default=3000,
                   help="--by output-error: output-error iterations (default 3000)")
    p.add_argument("--oe-method", choices=("scg", "bfgs", "gauss-newton"), default="scg",
                   help="--by output-error: optimiser (default scg; gauss-newton: the output-error "
                   "method's relaxation with Levenberg-Marquardt damping, exact sensitivities)")
    p.add_argument("--oe-tol", type=float, default=None,
                   help="--by output-error --oe-method gauss-newton: stop when det R changes by less "
                   "than this, relatively (default 1e-4)")
    p.add_argument("--ay", choices=("cg", "sensor"), default="cg",
                   help="--by output-error: the lateral specific force fitted at the CG (channel ay, "
                   "default) or where the accelerometer sits (channel ay_acc, with the network's "
                   "own pdot, rdot in the lever-arm term: no differentiated rate in the data)")
    p.add_argument("--x0", choices=("estimate", "data"), default="estimate",
                   help="--by output-error: each segment's initial state estimated (default) or "
                   "held at its first measured sample")
    p.add_argument("--segments", default=None,
                   help="--by output-error: indices of the flight's segments to fit, e.g. 1,2 "
                   "(default all)")
    p.add_argument("-o", "--output", metavar="OUT", required=True, help="output directory")
    p.add_argument("--force", action="store_true", help="write into an existing, non-empty OUT")
    p.set_defaults(func=run)


def check_channels(flight, inputs, outputs) -> None:
    """Every --inputs / --outputs channel is in the flight, finite, before any work: one line
    naming the option, the file and the channel."""
    from .._errors import AeroderivError
    from ..fitting import prepare_arrays

    for what, names in (("inputs", inputs), ("outputs", outputs)):
        try:
            prepare_arrays(flight, names, names)
        except AeroderivError as e:
            raise AeroderivError(f"--{what}: {e}") from None


def check_counts(args, *names) -> None:
    from .._errors import AeroderivError

    for name in names:
        v = getattr(args, name)
        if v < 1:
            raise AeroderivError(f"--{name.replace('_', '-')} {v}: must be at least 1")


def run(args) -> int:
    import jax.numpy as jnp
    import numpy as np

    from .._io import prepare_output_dir, provenance
    from ..fitting import FitConfig, fit_flight, parse_arch
    from ..flight import read_csv
    from ..report import fit_results, table2_markdown, write_fit_results
    from ..report._fit_files import was_interrupted

    t0 = time.perf_counter()
    if getattr(args, "by", "coefficients") == "output-error":
        from ._fit_oe import run_output_error

        return run_output_error(args)
    check_counts(args, "seeds", "iterations")
    inputs, outputs = _names(args.inputs, "inputs"), _names(args.outputs, "outputs")
    parse_arch(args.arch, len(inputs), len(outputs))  # fail early on a bad --arch
    flight = read_csv(args.flight)
    check_channels(flight, inputs, outputs)
    config = FitConfig(inputs=inputs, outputs=outputs, arch=args.arch, method=args.method,
                       iterations=args.iterations, seeds=args.seeds, seed=args.seed, hvp=args.hvp)
    out = prepare_output_dir(args.output, force=args.force)
    print(f"{args.flight}: {flight.n_samples} samples; training {args.seeds} seed(s) of "
          f"{args.arch} with {args.method} for {args.iterations} iterations", flush=True)
    fit = fit_flight(flight, config, progress=True, dtype=jnp.float32 if args.float32 else None)
    prov = provenance(config=config.to_dict(), inputs=[args.flight], seeds=list(range(args.seeds)))
    records = fit_results(fit, flight, source=args.flight, provenance=prov)
    paths = write_fit_results(fit, flight, out, records=records)
    doc = records["derivatives.json"]
    tables = {k: doc[k] for k in ("PDM", "delta", "EEM", "truth") if k in doc}
    print(table2_markdown(tables, keys=list(doc["PDM"])))
    tr = fit.train
    print(f"training: {tr.message}; compile {tr.compile_seconds:.1f} s, run {tr.run_seconds:.1f} s")
    print("fit on the training flight: " + ", ".join(
        f"{k} RMS {v['rms']:.3g}, R^2 {v['r2']:.4f}" if v["r2"] is not None else f"{k} RMS {v['rms']:.3g}"
        for k, v in doc["fit_quality"].items()))
    print(f"wrote {', '.join(p.name for p in paths)} to {out}/ "
          f"in {time.perf_counter() - t0:.1f} s", flush=True)
    if was_interrupted(tr.status):
        import sys

        k = int(np.max(records["train.json"]["iterations"]))
        print(f"aeroderiv fit: interrupted after {k} of {args.iterations} iterations; the results "
              f"of the cut-short run are in {out}/, marked \"interrupted\": true", file=sys.stderr)
        return 130
    return 0
