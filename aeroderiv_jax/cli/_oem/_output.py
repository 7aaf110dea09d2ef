"""What ``aeroderiv oem`` prints and writes: the estimates table, the methods table of
``--method all``, the fit-quality entries, the JSON document, the Markdown and the
measured-against-simulated figure of a segment.
"""

from __future__ import annotations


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


def _table(res, colored: bool, input_noise: bool = False) -> list[str]:
    head = f"{'parameter':<14}{'estimate':>14}{'CRB':>12}{'RSTD %':>9}"
    lines = [head + (f"{'CRB col.':>12}" if colored else "")
             + (f"{'w. input n.':>12}" if input_noise else "")]
    for n in res.names:
        row = f"{n:<14}{res.estimates[n]:>14.6g}{res.crb[n]:>12.3g}{res.rstd[n]:>9.2f}"
        if colored and res.crb_colored:
            row += f"{res.crb_colored[n]:>12.3g}"
        if input_noise and res.crb_input_noise:
            row += f"{res.crb_input_noise[n]:>12.3g}"
        lines.append(row)
    fixed = [n for n in res.estimates if n not in res.names]
    if fixed:
        lines.append("fixed: " + ", ".join(f"{n}={res.estimates[n]:g}" for n in fixed))
    return lines


def document(res, model, data, paths, args) -> dict:
    from ..._io import provenance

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
    if res.input_noise is not None:
        doc["input_noise"] = dict(res.input_noise)
        doc["std_errors_input_noise"] = (dict(res.crb_input_noise)
                                         if res.crb_input_noise is not None else None)
    return doc


def _markdown(doc: dict) -> str:
    colored = "std_errors_colored" in doc
    noisy = bool(doc.get("std_errors_input_noise"))
    lines = [f"# Output error: {doc['model']}", "",
             f"status {doc['status']}, {doc['iterations']} iterations, det R = {doc['det_R']:.5g}",
             "", f"**{doc['verdict']}**", "", "| parameter | estimate | CRB | RSTD % |"
             + (" CRB coloured |" if colored else "") + (" bound with input noise |" if noisy else ""),
             "|---|---:|---:|---:|" + ("---:|" if colored else "") + ("---:|" if noisy else "")]
    for n in doc["free"]:
        row = (f"| {n} | {doc['estimates'][n]:.6g} | {doc['std_errors'][n]:.3g} | "
               f"{doc['rstd_pct'][n]:.2f} |")
        if colored:
            row += f" {doc['std_errors_colored'][n]:.3g} |"
        if noisy:
            row += f" {doc['std_errors_input_noise'][n]:.3g} |"
        lines.append(row)
    if doc["correlations_above_0.9"]:
        lines += ["", "Correlations above 0.9: " + ", ".join(
            f"{a}/{b} {r:+.3f}" for a, b, r in doc["correlations_above_0.9"])]
    if "neural_oe" in doc:  # --neural-oe: the network's PDM beside these estimates
        from ._neural import neural_lines

        lines += ["", "## Neural output error", ""]
        lines += neural_lines(doc["neural_oe"], doc["estimates"], doc["std_errors"])
    return "\n".join(lines) + "\n"


def _figure(res, model, data, i, neural=None):
    """Measured against simulated outputs of segment ``i``; ``neural``: the neural output
    error's simulated outputs per segment ((N_i, ny) each), drawn as a third line."""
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
        if neural is not None:
            ax.plot(t, neural[i][:, k], lw=0.9, ls=":", label="neural OE")
        ax.set_ylabel(model.outputs[k])
    axes[0].legend(loc="upper right", fontsize=8)
    axes[0].set_title(f"{model.name}: segment {i}")
    axes[-1].set_xlabel("t, s")
    fig.tight_layout()
    return fig
