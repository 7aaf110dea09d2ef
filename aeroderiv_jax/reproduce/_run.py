"""The reproduction's computation: train the paper's networks, read the derivatives off them,
compare with the EEM, and Table 1's SCG against gradient descent (:func:`run_reproduction`)."""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np

from .._keys import lateral_keys
from ..derivs import (
    constants,
    derivative_history,
    method_tables,
    pdm_seeds,
    reconstruct_from_table,
    results_table,
    truth_table,
)
from ..eem import eem, eem_table
from ..fitting import FitConfig, fit_flight, init_seed_params
from ..flight import FlightData
from ..nn import predict_batch, scale, seed_slice
from ._config import TABLE1_CHECKPOINTS, Reproduction, ReproduceConfig, check_chain, other_chain

__all__ = ["run_reproduction"]


def _table1_runs(Xn, Yn, config: ReproduceConfig, sizes, log):
    from ..train import train

    cfg = FitConfig(seeds=1, seed=config.seed)
    _, _, p0 = init_seed_params(cfg, Xn.shape[1], Yn.shape[1])
    p0 = jax.tree_util.tree_map(lambda w: w[0], p0)  # seed 0: (outputs, ...)
    n = config.table1_iterations
    out, hist = {}, {}
    for name, kw in (
        ("GD", dict(method="gd", learning_rate=config.gd_learning_rate, momentum=config.gd_momentum)),
        ("SCG", dict(method="scg")),
    ):
        log(f"Table 1: {name}, {n} iterations, 3 output networks of seed {config.seed}")
        r = train(p0, Xn, Yn, max_iters=n, batch="outputs", progress=True, **kw)
        h = _hold_last(np.asarray(r.history))  # (outputs, n+1)
        total = np.sum(h, axis=0)
        hist[name] = total
        out[name] = {str(c): (float(total[c]) if c <= n and np.isfinite(total[c]) else None)
                     for c in TABLE1_CHECKPOINTS}
        out[name + "_status"] = r.message
    return out, hist


def _hold_last(h: np.ndarray) -> np.ndarray:
    """Cost histories (..., iterations+1) with the NaN after a run's end (converged early)
    replaced by its final cost: a network that stopped keeps that cost at later checkpoints."""
    h = np.array(h, float)
    flat = h.reshape(-1, h.shape[-1])
    for row in flat:
        ok = np.flatnonzero(np.isfinite(row))
        if ok.size and ok[-1] < row.size - 1:
            row[ok[-1] + 1:] = row[ok[-1]]
    return flat.reshape(h.shape)


def run_reproduction(
    flight: FlightData,
    config: ReproduceConfig = ReproduceConfig(),
    *,
    truth: dict | None = None,
    exact_flight: FlightData | None = None,
    other_flight: FlightData | None = None,
    noise_floor: dict | None = None,
    oem_flight: FlightData | None = None,
    aircraft=None,
    log: Callable[[str], None] = print,
) -> Reproduction:
    """Train, derive and compare on ``flight`` (CG channels beta, pstar, rstar, da, dr, CY, Cl, Cn).

    ``other_flight``: the same records through the other preprocessing chain (fitted with
    ``config.compare_seeds`` seeds; tables ``PDM_<chain>_chain`` and ``EEM_<chain>_chain``);
    ``noise_floor``: :func:`twin_noise_floor` of the twin (kept as ``table2["noise_floor"]``);
    ``oem_flight``: the measured states of the same records (:func:`measured_states_flight`),
    for Table 2's OEM column when ``config.oem`` (``table2["OEM"]``, the fit's status and verdict
    in ``table2["OEM_fit"]``; ``aircraft`` default ATTAS), and for the neural output-error
    column when ``config.neural_oe_iterations`` (``table2["neural_OE"]``, ``["neural_OE_seeds"]``,
    ``["neural_OE_fit"]``; :func:`~aeroderiv_jax.reproduce._oem.neural_oe_column`).
    """
    t_start = time.perf_counter()
    timings = {}
    check_chain(flight, config.chain, "flight")
    fit_cfg = FitConfig(
        arch="paper", method="scg", iterations=config.iterations, seeds=config.seeds,
        seed=config.seed, keep_every=config.keep_every,
    )
    log(f"SCG: {config.seeds} seeds x 3 output networks (5-1-13-1), {config.iterations} iterations")
    t0 = time.perf_counter()
    fit = fit_flight(flight, fit_cfg, progress=True)
    timings["scg_seeds_seconds"] = time.perf_counter() - t0
    model, X, Y = fit.model, fit.X, fit.Y
    inputs, outputs = fit_cfg.inputs, fit_cfg.outputs

    # --- Table 2: PDM and delta (all seeds pooled), EEM, truth
    t0 = time.perf_counter()
    tabs = method_tables(model, X, Y, methods=("PDM", "delta"))
    eem_res = eem(flight, outputs, inputs)
    eem_tab = eem_table(eem_res)
    table2 = {"PDM": tabs["PDM"], "delta": tabs["delta"], "EEM": eem_tab["EEM"], "R2_EEM": eem_tab["R2"]}
    if truth:
        table2["truth"] = truth_table({k: v for k, v in truth.items() if k in set(lateral_keys())})
    D = np.asarray(pdm_seeds(model, X))  # (seeds, samples, n_out, n_in)
    per_seed = {}
    for s in range(config.seeds):
        Ds = D[s]
        per_seed[str(s)] = results_table(Ds, constants(Ds, X, Y), inputs, outputs)
    spread = {}
    keys = list(per_seed["0"])
    for k in keys:
        vals = np.array([per_seed[str(s)][k]["avg"] for s in range(config.seeds)], float)
        m = float(np.mean(vals))
        spread[k] = {
            "mean": m, "min": float(vals.min()), "max": float(vals.max()),
            "spread_pct": float(100 * (vals.max() - vals.min()) / abs(m)) if m else None,
        }
    timings["derivatives_seconds"] = time.perf_counter() - t0

    # --- figures' data: predictions, reconstructions, derivative histories
    Yhat = np.mean(np.stack([np.asarray(predict_batch(seed_slice(model, s), jnp.asarray(X)))
                             for s in range(config.seeds)]), axis=0)
    recon_pdm = np.asarray(reconstruct_from_table(table2["PDM"], X, inputs, outputs))
    recon_eem = np.asarray(reconstruct_from_table(table2["EEM"], X, inputs, outputs))
    snaps = fit.train.snapshots  # leaves (seeds, outputs, n_snap, ...)
    snaps = jax.tree_util.tree_map(lambda w: jnp.moveaxis(w, 2, 0), snaps)
    avg_hist, rms_hist = (np.asarray(a) for a in derivative_history(model, snaps, X))

    # --- the twin only: the same networks on the simulator's exact CG channels, which separates
    # the method's own error from that of the coefficient preprocessing
    if exact_flight is not None:
        n_exact = min(2, config.seeds)
        log(f"SCG: {n_exact} seeds on the twin's exact CG channels (no preprocessing)")
        t0 = time.perf_counter()
        efit = fit_flight(exact_flight, dataclasses.replace(fit_cfg, seeds=n_exact, keep_every=None))
        table2["PDM_exact_channels"] = method_tables(efit.model, efit.X, efit.Y, methods=("PDM",))["PDM"]
        timings["exact_channels_seconds"] = time.perf_counter() - t0

    # --- the same records through the other preprocessing chain
    if other_flight is not None:
        alt = other_chain(config.chain)
        check_chain(other_flight, alt, "other_flight")
        t0 = time.perf_counter()
        table2[f"EEM_{alt}_chain"] = eem_table(eem(other_flight, outputs, inputs))["EEM"]
        n_alt = min(config.compare_seeds, config.seeds)
        if n_alt > 0:
            log(f"SCG: {n_alt} seed(s) on the same records through the {alt!r} preprocessing chain")
            afit = fit_flight(other_flight, dataclasses.replace(fit_cfg, seeds=n_alt, keep_every=None))
            table2[f"PDM_{alt}_chain"] = method_tables(afit.model, afit.X, afit.Y, methods=("PDM",))["PDM"]
        timings[f"{alt}_chain_seconds"] = time.perf_counter() - t0
    # --- the output-error method on the aileron and rudder manoeuvres (no differentiated data)
    if config.oem and oem_flight is not None:
        from ..aircraft import ATTAS
        from ._oem import oem_column

        log("OEM: lateral_6dof on the Ail and Rud manoeuvres (measured states, initial states estimated)")
        t0 = time.perf_counter()
        table2["OEM"], table2["OEM_fit"], oem_times = oem_column(oem_flight, aircraft or ATTAS)
        timings["oem_seconds"] = time.perf_counter() - t0
        timings["oem_compile_seconds"] = oem_times["compile_seconds"]
        log(f"OEM: {table2['OEM_fit']['verdict']}")
    # --- the PDM networks trained by output error on the same manoeuvres (neural output error)
    if config.neural_oe_iterations and oem_flight is not None:
        from ..aircraft import ATTAS
        from ._oem import neural_oe_column

        log(f"neural output error: the PDM networks ({config.seeds} seeds), "
            f"{config.neural_oe_iterations} SCG iterations inside lateral_6dof on the Ail and Rud manoeuvres")
        t0 = time.perf_counter()
        (table2["neural_OE"], table2["neural_OE_seeds"], table2["neural_OE_fit"],
         noe_times) = neural_oe_column(model, oem_flight, aircraft or ATTAS,
                                       config.neural_oe_iterations, X)
        timings["neural_oe_seconds"] = time.perf_counter() - t0
        timings["neural_oe_compile_seconds"] = noe_times["compile_seconds"]
        log(f"neural output error: {table2['neural_OE_fit']['message']}")
    if noise_floor:
        table2["noise_floor"] = noise_floor
        if "seconds" in noise_floor:
            timings["noise_floor_seconds"] = noise_floor["seconds"]

    # --- joint network
    joint = None
    if config.joint:
        log(f"SCG: joint 5-13-3 network, {config.seeds} seeds, {config.iterations} iterations")
        t0 = time.perf_counter()
        jfit = fit_flight(flight, dataclasses.replace(fit_cfg, arch="joint", keep_every=None), progress=True)
        jt = method_tables(jfit.model, X, Y, methods=("PDM",))["PDM"]
        jD = np.asarray(pdm_seeds(jfit.model, X))
        joint = {
            "PDM": jt,
            "final_cost": np.asarray(jfit.train.cost).tolist(),
            "status": jfit.train.message,
            "rstd_pattern": _rstd_pattern(jt, inputs, outputs),
            "per_seed": {str(s): results_table(jD[s], constants(jD[s], X, Y), inputs, outputs)
                         for s in range(config.seeds)},
        }
        timings["joint_seconds"] = time.perf_counter() - t0

    # --- Table 1
    table1, hists = {}, {}
    if config.table1_iterations > 0:
        t0 = time.perf_counter()
        xs, ys = model.x_scaling, model.y_scaling
        Xn = scale(xs, jnp.asarray(X))
        Yn = scale(ys, jnp.asarray(Y))
        table1, hists = _table1_runs(Xn, Yn, config, fit.sizes, log)
        timings["table1_seconds"] = time.perf_counter() - t0

    timings["total_seconds"] = time.perf_counter() - t_start
    tr = fit.train
    train_info = {
        "method": "scg", "iterations": np.asarray(tr.iterations).tolist(),
        "final_cost": np.asarray(tr.cost).tolist(), "status": tr.message,
        "compile_seconds": tr.compile_seconds, "run_seconds": tr.run_seconds,
        "architecture": "per_output 5-1-13-1", "rstd_pattern": _rstd_pattern(table2["PDM"], inputs, outputs),
    }
    return Reproduction(
        config=config, flight_name=flight.name, t=np.asarray(flight.t), X=X, Y=Y,
        inputs=tuple(inputs), outputs=tuple(outputs), table1=table1, table1_histories=hists,
        table2=table2, per_seed=per_seed, joint=joint, seed_spread=spread, pdm_samples=D,
        predicted=Yhat, recon_pdm=recon_pdm, recon_eem=recon_eem,
        rms_iters=np.asarray(tr.snapshot_iters), rms_history=rms_hist, avg_history=avg_hist,
        train_info=train_info, timings=timings, model=model, truth=truth,
    )


def _rstd_pattern(table: dict, inputs, outputs) -> dict:
    """Per output: the RSTDs of its derivatives (equal within an output for the paper's net)."""
    from .._keys import derivative_key

    out = {}
    for o in outputs:
        r = [table[derivative_key(o, i)]["rstd_pct"] for i in inputs]
        r = [x for x in r if x is not None]
        out[o] = {"min": min(r), "max": max(r)}
    return out
