"""The result files of a fit: derivatives.json, derivatives.md, train.json and model.npz.

:func:`fit_results` assembles the records (PDM and delta tables of the fitted seeds, the
equation-error method on the same regressors, the simulator's truth where the flight carries
it, the training record); :func:`write_fit_results` writes them, atomically, with the model.
``aeroderiv fit`` is these two calls after training, so a notebook gets the same files.

derivatives.json: ``PDM``, ``delta``, ``EEM`` (and ``truth``) tables keyed by derivative name
(``Cl_beta``: ``{"avg", "rstd_pct", ...}``), ``R2_EEM``, ``moment_ref_length_m`` (the reference
length of Cl and Cn from the flight's aircraft sidecar, or null), ``fit_quality`` (RMS error
and R^2 of the pooled network on the training flight, per output: what ``aeroderiv derive``
compares a new flight with), ``interrupted`` and ``provenance``.

``interrupted`` is true in every record (derivatives.json, train.json, the training record in
model.npz), and the first line of derivatives.md says so, when the training was cut short by
Ctrl-C: the results are those of the last completed chunk, not of the full run.

train.json: ``method``, ``arch``, ``layout``, ``sizes``, per-member ``iterations``, ``status``,
``final_cost``, ``cost_history``, ``n_fun``, ``n_grad``, the status ``message``, compile and run
seconds and ``provenance``. model.npz carries the same training record less the history.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["moment_ref_length", "fit_provenance", "fit_results", "write_fit_results",
           "was_interrupted", "interrupted_note", "prediction_quality"]


def was_interrupted(status) -> bool:
    """True when any member of a training ended INTERRUPTED (Ctrl-C between chunks)."""
    from ..train import Status

    return bool((np.asarray(status) == int(Status.INTERRUPTED)).any())


def interrupted_note(iterations, max_iters: int) -> str:
    """The first line of a Markdown result of a cut-short training."""
    k = int(np.max(np.asarray(iterations)))
    return (f"**Interrupted: the training was cut short by Ctrl-C after {k} of {max_iters} "
            "iterations; these results are those of the last completed chunk.**\n\n")


def prediction_quality(model, X, Y) -> dict:
    """How well ``model`` (all its seeds pooled: the mean prediction) predicts the coefficients
    ``Y`` from the regressors ``X``: per output ``{"rms": ..., "r2": ...}`` (R^2 = 1 - SSE/SST)."""
    import jax
    import jax.numpy as jnp

    from ..nn import predict_batch

    Xj = jnp.asarray(X)
    single = 3 if model.layout == "per_output" else 2
    if np.ndim(model.params[0]) > single:  # a seed axis: the pooled model is the seeds' mean
        per_seed = jax.vmap(lambda p: predict_batch(model.replace(params=p), Xj))(model.params)
        pred = np.asarray(per_seed).mean(axis=0)
    else:
        pred = np.asarray(predict_batch(model, Xj))
    Y = np.asarray(Y)
    out = {}
    for i, name in enumerate(model.outputs):
        r = Y[:, i] - pred[:, i]
        sst = float(np.sum((Y[:, i] - Y[:, i].mean()) ** 2))
        out[name] = {"rms": float(np.sqrt(np.mean(r ** 2))),
                     "r2": float(1.0 - np.sum(r ** 2) / sst) if sst > 0 else None}
    return out


def moment_ref_length(flight) -> float | None:
    """Reference length (m) of Cl and Cn from the flight's aircraft record (its sidecar), or
    None when the flight carries none. A partial aircraft record (not a full
    :class:`~aeroderiv_jax.Aircraft`) still gives its ``moment_ref_length`` if it has one."""
    from .._errors import AeroderivError
    from ..aircraft import Aircraft

    ac = flight.meta.get("aircraft")
    if not isinstance(ac, dict):
        return None
    source = str(flight.meta.get("sidecar") or flight.meta.get("source") or "aircraft")
    try:
        return Aircraft.from_dict(ac, source=source).lateral_ref_length
    except AeroderivError:
        return ac.get("moment_ref_length")


def fit_provenance(fit, source: str | os.PathLike | None = None) -> dict:
    """The provenance record of a fit: its configuration, the seeds and, given the flight file
    ``source``, its path and checksum."""
    from .._io import provenance

    return provenance(config=fit.config.to_dict(), inputs=[source] if source else [],
                      seeds=list(range(fit.config.seeds)))


def _train_record(fit, prov: dict) -> dict:
    tr = fit.train
    return {
        "interrupted": was_interrupted(tr.status),
        "method": fit.config.method, "arch": fit.config.arch, "layout": fit.layout,
        "sizes": list(fit.sizes),
        "iterations": np.asarray(tr.iterations).tolist(), "status": np.asarray(tr.status).tolist(),
        "message": tr.message, "final_cost": np.asarray(tr.cost).tolist(),
        "cost_history": np.asarray(tr.history).tolist(),
        "compile_seconds": tr.compile_seconds, "run_seconds": tr.run_seconds,
        "n_fun": np.asarray(tr.n_fun).tolist(), "n_grad": np.asarray(tr.n_grad).tolist(),
        "provenance": prov,
    }


def fit_results(fit, flight, *, source: str | os.PathLike | None = None,
                provenance: dict | None = None) -> dict[str, Any]:
    """The records of a fit's result files, keyed by file name.

    ``fit``: a :class:`~aeroderiv_jax.fitting.FitResult` of ``flight`` (the flight it was trained
    on: the EEM runs on its regressors). ``source``: the file the flight was read from (its name
    titles derivatives.md, else the flight's name does). ``provenance`` (default
    :func:`fit_provenance` of ``source``) goes into every record.

    Returns ``{"derivatives.json": dict, "derivatives.md": str, "train.json": dict}``; the tables
    in derivatives.json are those of Table 2 (``PDM``, ``delta``, ``EEM``, ``truth``).
    """
    from ..derivs import method_tables, truth_table
    from ..eem import eem, eem_table
    from ._tables import table2_markdown

    prov = fit_provenance(fit, source) if provenance is None else provenance
    inputs, outputs = fit.config.inputs, fit.config.outputs
    tabs = method_tables(fit.model, fit.X, fit.Y, methods=("PDM", "delta"))
    e = eem_table(eem(flight, outputs, inputs))
    results = {"PDM": tabs["PDM"], "delta": tabs["delta"], "EEM": e["EEM"]}
    truth = flight.meta.get("truth")
    if truth:
        results["truth"] = truth_table({k: v for k, v in truth.items() if k in results["PDM"]})
    lref = moment_ref_length(flight)
    name = Path(source).name if source else flight.name
    head = f"# Derivatives of {name}\n\n"
    if lref:
        head += f"Cl and Cn referred to {lref} m.\n\n"
    md = head + table2_markdown(results, keys=list(tabs["PDM"])) + "\n"
    interrupted = was_interrupted(fit.train.status)
    if interrupted:
        md = interrupted_note(fit.train.iterations, fit.config.iterations) + md
    return {
        "derivatives.json": {"interrupted": interrupted} | results | {
            "R2_EEM": e["R2"], "fit_quality": prediction_quality(fit.model, fit.X, fit.Y),
            "moment_ref_length_m": lref, "provenance": prov},
        "derivatives.md": md,
        "train.json": _train_record(fit, prov),
    }


def write_fit_results(fit, flight, out_dir: str | os.PathLike, *,
                      source: str | os.PathLike | None = None, provenance: dict | None = None,
                      records: dict | None = None) -> list[Path]:
    """Write derivatives.json, derivatives.md, train.json and model.npz into ``out_dir``.

    ``records``: what :func:`fit_results` returned, if the caller already has it (else it is
    computed here with ``source`` and ``provenance``). Each file is written atomically; an
    existing file of the same name is replaced. Returns the paths, in that order.
    """
    from .._io import atomic_write_json, atomic_write_text
    from .._store import save_model

    if records is None:
        records = fit_results(fit, flight, source=source, provenance=provenance)
    out = Path(out_dir)
    paths = [atomic_write_json(out / "derivatives.json", records["derivatives.json"]),
             atomic_write_text(out / "derivatives.md", records["derivatives.md"]),
             atomic_write_json(out / "train.json", records["train.json"])]
    train = records["train.json"]
    paths.append(save_model(out / "model.npz", fit.model,
                            training={k: v for k, v in train.items() if k != "cost_history"},
                            extra={"provenance": train["provenance"],
                                   "fit_quality": records["derivatives.json"].get("fit_quality"),
                                   "training_flight": records["derivatives.json"]["provenance"].get("inputs")}))
    return paths
