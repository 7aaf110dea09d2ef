"""``aeroderiv derive``: derivatives of a saved model on another flight."""

from __future__ import annotations

import time


def register(sub):
    p = sub.add_parser(
        "derive",
        help="PDM and delta derivatives of a saved model on another flight",
        description="Load a model saved by `aeroderiv fit` or `aeroderiv reproduce` (model.npz), "
        "read the derivatives off it at every sample of FLIGHT.csv (PDM and delta), and write "
        "OUT/derivatives.json and OUT/derivatives.md. Every sample whose inputs lie outside the "
        "training range is counted and listed: the network extrapolates there.",
    )
    p.add_argument("model", metavar="MODEL", help="saved model (.npz)")
    p.add_argument("flight", metavar="FLIGHT.csv", help="flight in the project's CSV format")
    p.add_argument("-o", "--output", metavar="OUT", required=True, help="output directory")
    p.add_argument("--force", action="store_true", help="write into an existing, non-empty OUT")
    p.set_defaults(func=run)


def outside_training_range(model, X):
    """Per sample and input: True where X lies outside the model's training range (Eq. 13's lo/hi)."""
    import numpy as np

    lo = np.asarray(model.x_scaling.lo)
    hi = np.asarray(model.x_scaling.hi)
    return (X < lo) | (X > hi)


def run(args) -> int:
    import numpy as np

    from .._io import atomic_write_json, atomic_write_text, prepare_output_dir, provenance
    from .._store import load_model
    from ..derivs import method_tables
    from ..fitting import prepare_arrays
    from ..flight import read_csv
    from ..nn._model import Model  # noqa: F401  (type of saved.model)
    from ..report import table2_markdown

    t0 = time.perf_counter()
    saved = load_model(args.model)
    model = saved.model
    flight = read_csv(args.flight)
    from .._errors import AeroderivError
    from ..report._fit_files import prediction_quality

    try:
        X, Y = prepare_arrays(flight, model.inputs, model.outputs)
    except AeroderivError as e:
        raise AeroderivError(f"{e} (the model {args.model} needs {', '.join(model.inputs)} "
                             f"and {', '.join(model.outputs)})") from None
    out = prepare_output_dir(args.output, force=args.force)
    tabs = method_tables(model, X, Y, methods=("PDM", "delta"))
    quality = prediction_quality(model, X, Y)
    trained = saved.extra.get("fit_quality") if isinstance(saved.extra, dict) else None
    outside = outside_training_range(model, X)
    rows = np.flatnonzero(outside.any(axis=1))
    per_channel = {name: int(outside[:, i].sum()) for i, name in enumerate(model.inputs)}
    if rows.size:
        print(f"warning: {rows.size} of {X.shape[0]} samples lie outside the training range "
              f"(the network extrapolates there): "
              + ", ".join(f"{k} {v}" for k, v in per_channel.items() if v))
    prov = provenance(config={"model": args.model}, inputs=[args.model, args.flight])
    result = {
        "PDM": tabs["PDM"], "delta": tabs["delta"],
        "outside_training_range": {
            "count": int(rows.size), "per_channel": per_channel,
            "samples": rows.tolist(), "t": np.asarray(flight.t)[rows].tolist(),
        },
        "prediction": {
            "flight": quality,
            "training_flight": trained,
            "note": "RMS error and R^2 = 1 - SSE/SST of the model's prediction (seeds pooled) of "
                    "each measured coefficient; training_flight: the same on the flight it was "
                    "trained on (null when the model does not record it)",
        },
        "model": {"inputs": list(model.inputs), "outputs": list(model.outputs), "layout": model.layout,
                  "package_version": saved.package_version},
        "provenance": prov,
    }
    atomic_write_json(out / "derivatives.json", result)
    md = table2_markdown({"PDM": tabs["PDM"], "delta": tabs["delta"]}, keys=list(tabs["PDM"]))
    qrows = ["| output | RMS error | R^2 | RMS error, training flight | R^2, training flight |",
             "|---|---:|---:|---:|---:|"]
    fmt = lambda v, f: "—" if v is None else format(v, f)  # noqa: E731
    for name, q in quality.items():
        t = (trained or {}).get(name) or {}
        qrows.append(f"| {name} | {q['rms']:.4g} | {fmt(q['r2'], '.4f')} | "
                     f"{fmt(t.get('rms'), '.4g')} | {fmt(t.get('r2'), '.4f')} |")
    qtable = "\n".join(qrows)
    note = (f"\n\n{rows.size} of {X.shape[0]} samples lie outside the training range.\n"
            if rows.size else "\n\nEvery sample lies inside the training range.\n")
    atomic_write_text(out / "derivatives.md", f"# Derivatives of {args.model} on {args.flight}\n\n"
                      + "How well the model predicts this flight's measured coefficients:\n\n"
                      + qtable + "\n\n" + md + note)
    print("prediction of this flight's measured coefficients:")
    print(qtable)
    print()
    print(md)
    print(f"wrote derivatives.json, derivatives.md to {out}/ in {time.perf_counter() - t0:.1f} s")
    return 0
