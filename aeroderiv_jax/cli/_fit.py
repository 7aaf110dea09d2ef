"""``aeroderiv fit``: the everyday command - train, derive, compare with the EEM, keep the model.

The files are assembled and written by :func:`aeroderiv_jax.report.fit_results` and
:func:`aeroderiv_jax.report.write_fit_results`; this module parses, trains, prints.

``--by output-error`` (:mod:`aeroderiv_jax.neural_oem`): the networks fitted on the coefficients
as above are then trained inside the lateral equations of motion on the flight's CG channels
(beta, p, r, phi measured and ay at the CG, or ay_acc at the accelerometer with ``--ay sensor``;
``--oe-iterations``, ``--oe-method``, ``--x0``, ``--segments``),
and the derivatives are read off the trained networks. The same files (derivatives.json with
``PDM`` the output-error network's, ``PDM_coefficients`` the start's, ``EEM``; train.json with
both trainings; model.npz the trained networks) and a measured-against-simulated figure per
segment (``segment_<i>.png``).
"""

from __future__ import annotations

import time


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
    p.add_argument("--inputs", default="beta,pstar,rstar,da,dr", help="regressors (default beta,pstar,rstar,da,dr)")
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
                   "'aeroderiv data attas' or 'aeroderiv simulate')")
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


# ----------------------------------------------------------------------------- --by output-error


def _segments(text):
    from .._errors import AeroderivError

    if text is None:
        return None
    try:
        idx = [int(t) for t in text.split(",") if t.strip()]
    except ValueError:
        raise AeroderivError(f"--segments {text!r}: expected comma-separated segment indices") from None
    if not idx:
        raise AeroderivError(f"--segments {text!r}: give at least one segment index")
    return idx


def _aircraft(flight, path):
    from ..aircraft import ATTAS, Aircraft

    ac = flight.meta.get("aircraft")
    return Aircraft.from_dict(dict(ac), source=str(path)) if isinstance(ac, dict) else ATTAS


def _segment_figure(res, i, name):
    import numpy as np
    from matplotlib.figure import Figure

    z, y = res.z[i], res.y[i]
    ok = np.flatnonzero(res.ok)
    ys = y[ok] if ok.size else y
    t = res.data.t[i] if res.data.t else res.data.dt * np.arange(z.shape[0])
    labels = ("beta, rad", "p, rad/s", "r, rad/s", "phi, rad",
              "ay_acc (accelerometer), m/s^2" if res.config.ay == "sensor" else "ay, m/s^2")
    fig = Figure(figsize=(8, 1.6 * z.shape[1] + 0.6))
    axes = fig.subplots(z.shape[1], 1, sharex=True, squeeze=False)[:, 0]
    for k, ax in enumerate(axes):
        ax.plot(t, z[:, k], lw=0.9, label="measured")
        for j, yj in enumerate(ys):
            ax.plot(t, yj[:, k], lw=0.9, ls="--", label="simulated (network)" if j == 0 else None)
        ax.set_ylabel(labels[k])
    axes[0].legend(loc="upper right", fontsize=8)
    axes[0].set_title(f"{name}: segment {i}, neural output error ({ys.shape[0]} seed(s))")
    axes[-1].set_xlabel("t, s")
    fig.tight_layout()
    return fig


def _oe_record(res) -> dict:
    import numpy as np

    from ..oem._lateral6 import lateral_6dof_outputs

    return {
        "method": res.config.method, "config": res.config.to_dict(),
        "iterations": res.iterations.tolist(), "status": res.status.tolist(),
        "message": res.message, "start_cost": res.start_cost.tolist(),
        "final_cost": res.cost.tolist(), "cost_history": np.asarray(res.history).tolist(),
        "cost": "J = 0.5 log det R (R: residual covariance, diagonal), per sample",
        "R_diagonal": [np.diag(R).tolist() for R in res.R],
        "x0": res.x0.tolist(), "outputs": list(lateral_6dof_outputs(res.config.ay)),
        "compile_seconds": res.compile_seconds, "run_seconds": res.run_seconds,
        "seconds_per_iteration": res.seconds_per_iteration, "program_memory_bytes": res.memory,
        "n_fun": res.n_fun.tolist(), "n_grad": res.n_grad.tolist(),
    }


def run_output_error(args) -> int:
    import sys

    import jax.numpy as jnp
    import numpy as np

    from .._errors import AeroderivError
    from .._io import atomic_savefig, atomic_write_json, atomic_write_text, prepare_output_dir, provenance
    from .._store import save_model
    from ..derivs import truth_table
    from ..eem import eem, eem_table
    from ..fitting import FitConfig, fit_flight, parse_arch
    from ..flight import read_csv
    from ..neural_oem import NETWORK_INPUTS, NETWORK_OUTPUTS, NeuralOemConfig, neural_oem_tables
    from ..neural_oem import train_output_error
    from ..oem import lateral_6dof_data
    from ..report import table2_markdown
    from ..report._fit_files import _train_record, interrupted_note, was_interrupted

    t0 = time.perf_counter()
    check_counts(args, "seeds", "iterations", "oe_iterations")
    inputs, outputs = _names(args.inputs, "inputs"), _names(args.outputs, "outputs")
    if inputs != NETWORK_INPUTS or outputs != NETWORK_OUTPUTS:
        raise AeroderivError(f"--by output-error: the network of the lateral equations maps "
                             f"{','.join(NETWORK_INPUTS)} -> {','.join(NETWORK_OUTPUTS)}; "
                             "leave --inputs and --outputs at their defaults")
    if args.float32:
        raise AeroderivError("--by output-error: runs in float64 only (the integration's gradient)")
    parse_arch(args.arch, len(inputs), len(outputs))
    segments = _segments(args.segments)
    flight = read_csv(args.flight)
    check_channels(flight, inputs, outputs)
    aircraft = _aircraft(flight, args.flight)
    data = lateral_6dof_data(flight, aircraft, segments=segments, ay=args.ay)
    config = FitConfig(inputs=inputs, outputs=outputs, arch=args.arch, method=args.method,
                       iterations=args.iterations, seeds=args.seeds, seed=args.seed, hvp=args.hvp)
    if args.oe_tol is not None and (args.oe_method != "gauss-newton" or not args.oe_tol > 0):
        raise AeroderivError(f"--oe-tol {args.oe_tol}: a positive number, with --oe-method gauss-newton")
    oe_config = NeuralOemConfig(method=args.oe_method, iterations=args.oe_iterations, x0=args.x0,
                                **({} if args.oe_tol is None else {"tol": args.oe_tol}),
                                ay=args.ay)
    out = prepare_output_dir(args.output, force=args.force)
    n = sum(z.shape[0] for z in data.z)
    print(f"{args.flight}: {flight.n_samples} samples; {args.seeds} seed(s) of {args.arch}: "
          f"{args.method} on the coefficients for {args.iterations} iterations, then output error "
          f"({args.oe_method}, {args.oe_iterations} iterations) on {len(data.z)} segment(s), "
          f"{n} samples", flush=True)
    start = fit_flight(flight, config, progress=True, dtype=jnp.float64)
    if was_interrupted(start.train.status):
        raise KeyboardInterrupt  # before any output-error result: nothing is written
    res = train_output_error(start.model, data, aircraft, oe_config, progress=True)
    tables = neural_oem_tables(res)
    start_tables = neural_oem_tables(res, model=res.start)
    results = {"PDM": tables["PDM"], "PDM_seeds": tables["PDM_seeds"],
               "PDM_coefficients": start_tables["PDM"], "EEM": eem_table(eem(flight, outputs, inputs))["EEM"]}
    truth = flight.meta.get("truth")
    if truth:
        results["truth"] = truth_table({k: v for k, v in truth.items() if k in results["PDM"]})
    interrupted = was_interrupted(res.status)
    prov = provenance(config=config.to_dict() | {"by": "output-error", "output_error": oe_config.to_dict(),
                                                 "segments": segments},
                      inputs=[args.flight], seeds=list(range(args.seeds)))
    shown = {k: results[k] for k in ("PDM", "PDM_coefficients", "EEM", "truth") if k in results}
    md = (f"# Derivatives of {args.flight} by neural output error\n\n"
          "PDM: the networks trained by output error inside the lateral equations of motion; "
          "PDM_coefficients: the same networks fitted to the coefficients (the start).\n\n"
          + table2_markdown(shown, keys=list(results["PDM"])) + "\n")
    if interrupted:
        md = interrupted_note(res.iterations, args.oe_iterations) + md
    train_rec = {"interrupted": interrupted, "by": "output-error",
                 "coefficient_fit": _train_record(start, prov), "output_error": _oe_record(res),
                 "provenance": prov}
    deriv_doc = {"interrupted": interrupted, "by": "output-error"} | results | {
        "output_error": {"status": res.status.tolist(), "message": res.message,
                         "start_cost": res.start_cost.tolist(), "final_cost": res.cost.tolist(),
                         "seeds_ok": res.ok.tolist()},
        "provenance": prov}
    paths = [atomic_write_json(out / "derivatives.json", deriv_doc),
             atomic_write_text(out / "derivatives.md", md),
             atomic_write_json(out / "train.json", train_rec),
             save_model(out / "model.npz", res.model, aircraft=aircraft,
                        training={k: v for k, v in train_rec["output_error"].items()
                                  if k != "cost_history"} | {"interrupted": interrupted,
                                                             "by": "output-error"},
                        extra={"provenance": prov, "training_flight": [str(args.flight)]})]
    for i in range(len(data.z)):
        paths.append(atomic_savefig(_segment_figure(res, i, flight.name), out / f"segment_{i}.png"))
    print(table2_markdown(shown, keys=list(results["PDM"])))
    print(f"output error: {res.message}; J {np.round(res.start_cost, 4).tolist()} -> "
          f"{np.round(res.cost, 4).tolist()}; compile {res.compile_seconds:.1f} s, run "
          f"{res.run_seconds:.1f} s ({1e3 * res.seconds_per_iteration:.0f} ms per iteration)")
    print(f"wrote {', '.join(p.name for p in paths)} to {out}/ in {time.perf_counter() - t0:.1f} s",
          flush=True)
    if interrupted:
        k = int(np.max(res.iterations))
        print(f"aeroderiv fit: interrupted after {k} of {args.oe_iterations} output-error "
              f"iterations; the results of the cut-short run are in {out}/, marked "
              "\"interrupted\": true", file=sys.stderr)
        return 130
    if not res.ok.any():
        print(f"aeroderiv fit: output error failed for every seed ({res.message})", file=sys.stderr)
        return 1
    return 0
