"""``aeroderiv fit --by output-error``: the networks fitted on the coefficients, then trained
by output error inside the lateral equations (the default channels) or the HFB-320 longitudinal
ones (``--outputs CD,CL,Cm``); the module docstring of :mod:`._fit` says what is written."""

from __future__ import annotations

import time

from ._fit import DEFAULT_INPUTS, _names, check_channels, check_counts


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


#: the figures' axis labels of the longitudinal equations' outputs (HFB320_OUTPUTS' order)
_LONGITUDINAL_LABELS = ("V, m/s", "alpha, rad", "theta, rad", "q, rad/s", "qdot, rad/s^2",
                        "ax, m/s^2", "az, m/s^2")


def _output_labels(res, longitudinal: bool):
    if longitudinal:
        return _LONGITUDINAL_LABELS
    return ("beta, rad", "p, rad/s", "r, rad/s", "phi, rad",
            "ay_acc (accelerometer), m/s^2" if res.config.ay == "sensor" else "ay, m/s^2")


def _segment_figure(res, i, name, longitudinal: bool = False):
    import numpy as np
    from matplotlib.figure import Figure

    z, y = res.z[i], res.y[i]
    ok = np.flatnonzero(res.ok)
    ys = y[ok] if ok.size else y
    t = res.data.t[i] if res.data.t else res.data.dt * np.arange(z.shape[0])
    labels = _output_labels(res, longitudinal)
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


def _oe_record(res, longitudinal: bool = False) -> dict:
    import numpy as np

    from ..oem._lateral6 import lateral_6dof_outputs
    from ..oem._models import HFB320_OUTPUTS

    return {
        "method": res.config.method, "config": res.config.to_dict(),
        "iterations": res.iterations.tolist(), "status": res.status.tolist(),
        "message": res.message, "start_cost": res.start_cost.tolist(),
        "final_cost": res.cost.tolist(), "cost_history": np.asarray(res.history).tolist(),
        "cost": "J = 0.5 log det R (R: residual covariance, diagonal), per sample",
        "R_diagonal": [np.diag(R).tolist() for R in res.R],
        "x0": res.x0.tolist(),
        "outputs": list(HFB320_OUTPUTS if longitudinal else lateral_6dof_outputs(res.config.ay)),
        "compile_seconds": res.compile_seconds, "run_seconds": res.run_seconds,
        "seconds_per_iteration": res.seconds_per_iteration, "program_memory_bytes": res.memory,
        "n_fun": res.n_fun.tolist(), "n_grad": res.n_grad.tolist(),
    }


def _equations(inputs, outputs, default_inputs):
    """The equations the network goes into, chosen by --outputs: CD,CL,Cm the HFB-320
    longitudinal ones (--inputs at its default, or vhat,alpha,qhat,de), else the lateral ones."""
    from .._errors import AeroderivError
    from ..neural_oem._equations import EQUATIONS

    lat, lon = EQUATIONS["lateral_6dof"], EQUATIONS["hfb320_longitudinal"]
    if outputs == lon.outputs:
        if inputs not in (default_inputs, lon.inputs):
            raise AeroderivError(f"--inputs {','.join(inputs)}: with --outputs {','.join(lon.outputs)} "
                                 "the network of the HFB-320 longitudinal equations maps "
                                 f"{','.join(lon.inputs)}; leave --inputs at its default or give "
                                 "exactly these")
        return lon
    if inputs != lat.inputs or outputs != lat.outputs:
        raise AeroderivError(f"--inputs {','.join(inputs)} --outputs {','.join(outputs)}: with --by "
                             f"output-error the network of the lateral equations maps "
                             f"{','.join(lat.inputs)} -> {','.join(lat.outputs)}, that of the "
                             f"HFB-320 longitudinal ones {','.join(lon.inputs)} -> "
                             f"{','.join(lon.outputs)}; leave --inputs and --outputs at their "
                             "defaults or give --outputs CD,CL,Cm")
    return lat


def _check_hfb320(flight, path) -> None:
    """The longitudinal equations carry the HFB-320's constants: a flight whose sidecar names
    another aircraft (or carries its own data) is refused."""
    from .._errors import AeroderivError

    name = flight.meta.get("aircraft_name")
    if isinstance(flight.meta.get("aircraft"), dict) or (name and name != "HFB-320"):
        raise AeroderivError(f"{path}: --outputs CD,CL,Cm trains in the HFB-320's longitudinal "
                             f"equations (its mass, inertia and geometry), but the flight is of "
                             f"{name or 'another aircraft (its sidecar gives one)'}")


def _longitudinal_eem(coef, eq):
    """The EEM on the coefficients the start was fitted to, keyed as the PDM is (TC04's keys)."""
    from ..eem import eem, eem_table

    rename = dict(zip(eq.inputs, eq.keys))
    # no excitation check: its reference levels are the ATTAS records'
    table = eem_table(eem(coef, eq.outputs, eq.inputs, excitation_reference=None))["EEM"]
    out = {}
    for k, v in table.items():
        c, _, i = k.partition("_")
        out[f"{c}_{rename.get(i, i)}"] = v
    return out


def run_output_error(args) -> int:
    import sys

    import jax.numpy as jnp
    import numpy as np

    from .._errors import AeroderivError
    from .._io import atomic_savefig, atomic_write_json, atomic_write_text, prepare_output_dir, provenance
    from .._store import save_model
    from ..aircraft import ATTAS
    from ..derivs import truth_table
    from ..eem import eem, eem_table
    from ..fitting import FitConfig, parse_arch
    from ..flight import read_csv
    from ..neural_oem import NeuralOemConfig, hfb320_coefficients
    from ..neural_oem._fit import _fit_and_train
    from ..oem import hfb320_data, lateral_6dof_data
    from ..report import table2_markdown
    from ..report._fit_files import _train_record, interrupted_note, was_interrupted

    t0 = time.perf_counter()
    check_counts(args, "seeds", "iterations", "oe_iterations")
    inputs, outputs = _names(args.inputs, "inputs"), _names(args.outputs, "outputs")
    eq = _equations(inputs, outputs, _names(DEFAULT_INPUTS, "inputs"))
    longitudinal = eq.name == "hfb320_longitudinal"
    inputs, outputs = eq.inputs, eq.outputs
    if args.float32:
        raise AeroderivError("--by output-error: runs in float64 only (the integration's gradient)")
    if longitudinal and args.ay != "cg":
        raise AeroderivError(f"--ay {args.ay}: the lateral equations only (--outputs "
                             f"{','.join(outputs)} trains in the HFB-320 longitudinal ones)")
    parse_arch(args.arch, len(inputs), len(outputs))
    segments = _segments(args.segments)
    if args.oe_tol is not None and (args.oe_method != "gauss-newton" or not args.oe_tol > 0):
        raise AeroderivError(f"--oe-tol {args.oe_tol}: a positive number, with --oe-method gauss-newton")
    flight = read_csv(args.flight)
    if longitudinal:
        _check_hfb320(flight, args.flight)
        data = hfb320_data(flight, segments=segments)
        coef = hfb320_coefficients(data, name=f"{args.flight}: coefficients")
        aircraft, saved_aircraft = ATTAS, None  # the HFB-320's constants are in its equations
    else:
        check_channels(flight, inputs, outputs)
        aircraft = saved_aircraft = _aircraft(flight, args.flight)
        data = lateral_6dof_data(flight, aircraft, segments=segments, ay=args.ay)
        coef = flight
    config = FitConfig(inputs=inputs, outputs=outputs, arch=args.arch, method=args.method,
                       iterations=args.iterations, seeds=args.seeds, seed=args.seed, hvp=args.hvp)
    oe_config = NeuralOemConfig(method=args.oe_method, iterations=args.oe_iterations, x0=args.x0,
                                **({} if args.oe_tol is None else {"tol": args.oe_tol}),
                                ay=args.ay)
    out = prepare_output_dir(args.output, force=args.force)
    n = sum(z.shape[0] for z in data.z)
    print(f"{args.flight}: {flight.n_samples} samples; {args.seeds} seed(s) of {args.arch}: "
          f"{args.method} on the coefficients for {args.iterations} iterations, then output error "
          f"in {eq.label} ({args.oe_method}, {args.oe_iterations} iterations) on {len(data.z)} "
          f"segment(s), {n} samples", flush=True)
    # the library's steps (a Ctrl-C in the coefficient fit raises KeyboardInterrupt: nothing
    # is written)
    fitted = _fit_and_train(eq.name, coef, data, aircraft, config, oe_config, segments,
                            progress=True, dtype=jnp.float64)
    start, res, tables = fitted.start, fitted.result, fitted.tables
    results = {"PDM": tables["PDM"], "PDM_seeds": tables["PDM_seeds"],
               "PDM_coefficients": tables["PDM_start"],
               "EEM": (_longitudinal_eem(coef, eq) if longitudinal
                       else eem_table(eem(flight, outputs, inputs))["EEM"])}
    truth = flight.meta.get("truth")
    if truth:
        results["truth"] = truth_table({k: v for k, v in truth.items() if k in results["PDM"]})
    interrupted = was_interrupted(res.status)
    prov = provenance(config=config.to_dict() | {"by": "output-error", "output_error": oe_config.to_dict(),
                                                 "segments": segments, "equations": eq.name},
                      inputs=[args.flight], seeds=list(range(args.seeds)))
    shown = {k: results[k] for k in ("PDM", "PDM_coefficients", "EEM", "truth") if k in results}
    md = (f"# Derivatives of {args.flight} by neural output error\n\n"
          f"PDM: the networks trained by output error inside {eq.label} of motion; "
          "PDM_coefficients: the same networks fitted to the coefficients (the start)"
          + ("; EEM: least squares on those coefficients (from the measured ax, az, qdot)"
             if longitudinal else "") + ".\n\n"
          + table2_markdown(shown, keys=list(results["PDM"])) + "\n")
    if interrupted:
        md = interrupted_note(res.iterations, args.oe_iterations) + md
    train_rec = {"interrupted": interrupted, "by": "output-error",
                 "coefficient_fit": _train_record(start, prov), "output_error": _oe_record(res, longitudinal),
                 "provenance": prov}
    deriv_doc = {"interrupted": interrupted, "by": "output-error"} | results | {
        "output_error": {"status": res.status.tolist(), "message": res.message,
                         "start_cost": res.start_cost.tolist(), "final_cost": res.cost.tolist(),
                         "seeds_ok": res.ok.tolist()},
        "provenance": prov}
    paths = [atomic_write_json(out / "derivatives.json", deriv_doc),
             atomic_write_text(out / "derivatives.md", md),
             atomic_write_json(out / "train.json", train_rec),
             save_model(out / "model.npz", res.model, aircraft=saved_aircraft,
                        units={"vhat": "1", "qhat": "1"} if longitudinal else None,
                        training={k: v for k, v in train_rec["output_error"].items()
                                  if k != "cost_history"} | {"interrupted": interrupted,
                                                             "by": "output-error"},
                        extra={"provenance": prov, "training_flight": [str(args.flight)]})]
    for i in range(len(data.z)):
        paths.append(atomic_savefig(_segment_figure(res, i, flight.name, longitudinal),
                                    out / f"segment_{i}.png"))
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
