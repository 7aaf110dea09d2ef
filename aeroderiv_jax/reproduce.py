"""The paper end to end: Table 1, Table 2 and Figs. 2-13 from a flight (real ATTAS or its twin).

:func:`run_reproduction` is pure computation (arrays in, a result record out);
:func:`write_reproduction` turns the record into files. The ``aeroderiv reproduce`` command
chains them. The choices, with the evidence behind each, are in the README:

* architecture: one network per output, inputs -> 1 -> 13 -> 1 (``arch="paper"``), three
  networks trained together by vmap; a joint 5 -> 13 -> 3 network is run beside it;
* SCG for ``iterations`` (default 3000) from ``seeds`` initialisations (default 5, U(-0.5, 0.5));
  the derivatives are read at that iteration. Fig. 4-5's derivative histories are taken from
  snapshots kept during the same run;
* Table 1: one more pair of runs (seed 0, the three output networks) of SCG and of gradient
  descent for ``table1_iterations`` (default 15000), the cost (Eq. 15, summed over the three
  networks) read at iterations 1, 500, 5000 and 15000;
* preprocessing: the coefficients come through the paper's chain (``chain="paper"``); the same
  records through the other chain (``"matched"``: every signal smoothed alike, see
  :func:`aeroderiv_jax.flight.coefficients_from_raw`) are fitted beside it with fewer seeds
  (``compare_seeds``), so the report shows what the choice of preprocessing moves;
* on the twin, the scatter that the sensor noise alone causes: the EEM on ``noise_draws`` more
  noise draws of the same flight (:func:`twin_noise_floor`), against which each PDM error is
  read.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np

from ._errors import AeroderivError
from ._keys import lateral_keys
from .derivs import (
    constants,
    derivative_rms_history,
    method_tables,
    pdm_seeds,
    reconstruct_from_table,
    results_table,
    truth_table,
)
from .eem import eem, eem_table
from .fitting import FitConfig, fit_flight, init_seed_params
from .flight import FlightData
from .nn import predict_batch, scale, seed_slice
from .paper import TABLE2_DELTA, TABLE2_EEM, TABLE2_PDM

__all__ = ["ReproduceConfig", "Reproduction", "run_reproduction", "acceptance", "TABLE1_CHECKPOINTS",
           "simulated_twin", "twin_flights", "twin_noise_floor", "other_chain", "noise_sigmas"]

CHAINS = ("paper", "matched")


def other_chain(chain: str) -> str:
    """The preprocessing chain that is not ``chain``."""
    if chain not in CHAINS:
        raise AeroderivError(f"unknown preprocessing chain {chain!r} (one of {', '.join(CHAINS)})")
    return CHAINS[1 - CHAINS.index(chain)]


def _check_chain(flight: FlightData, chain: str, what: str) -> None:
    """A flight that says which chain made it must say ``chain`` (a record from elsewhere may not say)."""
    said = flight.meta.get("preprocessing", {}).get("chain") if isinstance(flight.meta, dict) else None
    if said is not None and said != chain:
        raise AeroderivError(f"{what} ({flight.name}) went through the {said!r} chain, but the "
                             f"reproduction expects {chain!r} there")

TABLE1_CHECKPOINTS = (1, 500, 5000, 15000)

#: The twin's noise-aware check: 13 derivatives are read at once against the scatter that the
#: sensor noise causes, sigma, estimated from K other noise draws. Under "the estimate is unbiased
#: and scatters like the EEM", a new draw's error over sigma follows Student's t with K - 1
#: degrees of freedom times sqrt(1 + 1/K); the bound is its two-sided quantile with a
#: Bonferroni share of NOISE_FAMILY_ALPHA per derivative, so that an unbiased estimator fails any
#: of the 13 in at most 5% of flights (16 draws: 3.52 sigma; at a plain 2 sigma it would fail
#: about half of them).
NOISE_FAMILY_ALPHA = 0.05
MIN_NOISE_DRAWS = 8


def noise_sigmas(draws: int, n_checks: int = 13, alpha: float = NOISE_FAMILY_ALPHA) -> float:
    """The bound, in sigmas, of the twin's noise-aware check (see :data:`NOISE_FAMILY_ALPHA`)."""
    from scipy.stats import t as student_t

    return float(student_t.ppf(1 - alpha / (2 * n_checks), draws - 1) * np.sqrt(1 + 1 / draws))


@dataclasses.dataclass(frozen=True)
class ReproduceConfig:
    seeds: int = 5
    seed: int = 0
    iterations: int = 3000
    table1_iterations: int = 15000
    gd_learning_rate: float = 0.1
    gd_momentum: float = 0.9
    keep_every: int = 25
    joint: bool = True
    chain: str = "paper"
    compare_seeds: int = 2
    noise_draws: int = 16

    def __post_init__(self):
        if self.chain not in CHAINS:
            raise AeroderivError(f"ReproduceConfig: chain must be one of {', '.join(CHAINS)}, got {self.chain!r}")
        if self.compare_seeds < 0:
            raise AeroderivError(f"ReproduceConfig: compare_seeds must be >= 0, got {self.compare_seeds}")
        if self.noise_draws != 0 and self.noise_draws < MIN_NOISE_DRAWS:
            raise AeroderivError(f"ReproduceConfig: noise_draws must be 0 or at least {MIN_NOISE_DRAWS}, "
                                 f"got {self.noise_draws}")

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


@dataclasses.dataclass
class Reproduction:
    """Everything the reproduction computed (arrays stay NumPy; tables are JSON-ready dicts)."""

    config: ReproduceConfig
    flight_name: str
    t: np.ndarray
    X: np.ndarray
    Y: np.ndarray
    inputs: tuple
    outputs: tuple
    table1: dict
    table1_histories: dict
    table2: dict
    per_seed: dict
    joint: dict | None
    seed_spread: dict
    pdm_samples: np.ndarray  # (seeds, samples, n_out, n_in)
    predicted: np.ndarray  # (samples, n_out), seed-mean network output
    recon_pdm: np.ndarray
    recon_eem: np.ndarray
    rms_iters: np.ndarray
    rms_history: np.ndarray  # (iterations, seeds, n_out, n_in)
    avg_history: np.ndarray
    train_info: dict
    timings: dict
    model: object
    truth: dict | None = None

    @property
    def t_plot(self) -> np.ndarray:
        """Sample time of the joined records (dt times the sample index), for the figures."""
        dt = float(np.median(np.diff(self.t))) if self.t.size > 1 else 1.0
        return np.arange(self.t.size) * dt


def _table1_runs(Xn, Yn, config: ReproduceConfig, sizes, log):
    from .train import train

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
    log: Callable[[str], None] = print,
) -> Reproduction:
    """Train, derive and compare on ``flight`` (CG channels beta, pstar, rstar, da, dr, CY, Cl, Cn).

    ``other_flight``: the same records through the other preprocessing chain (fitted with
    ``config.compare_seeds`` seeds; tables ``PDM_<chain>_chain`` and ``EEM_<chain>_chain``);
    ``noise_floor``: :func:`twin_noise_floor` of the twin (kept as ``table2["noise_floor"]``).
    """
    t_start = time.perf_counter()
    timings = {}
    _check_chain(flight, config.chain, "flight")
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
    rms_hist = np.asarray(derivative_rms_history(model, snaps, X))
    avg_hist = np.asarray(jax.vmap(lambda p: jax.vmap(
        lambda q: jnp.mean(_pdm_one(model, q, X), axis=0))(p))(snaps))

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
        _check_chain(other_flight, alt, "other_flight")
        t0 = time.perf_counter()
        table2[f"EEM_{alt}_chain"] = eem_table(eem(other_flight, outputs, inputs))["EEM"]
        n_alt = min(config.compare_seeds, config.seeds)
        if n_alt > 0:
            log(f"SCG: {n_alt} seed(s) on the same records through the {alt!r} preprocessing chain")
            afit = fit_flight(other_flight, dataclasses.replace(fit_cfg, seeds=n_alt, keep_every=None))
            table2[f"PDM_{alt}_chain"] = method_tables(afit.model, afit.X, afit.Y, methods=("PDM",))["PDM"]
        timings[f"{alt}_chain_seconds"] = time.perf_counter() - t0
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


def _pdm_one(model, params, X):
    from .derivs import pdm

    return pdm(model.replace(params=params), X)


def _rstd_pattern(table: dict, inputs, outputs) -> dict:
    """Per output: the RSTDs of its derivatives (equal within an output for the paper's net)."""
    from ._keys import derivative_key

    out = {}
    for o in outputs:
        r = [table[derivative_key(o, i)]["rstd_pct"] for i in inputs]
        r = [x for x in r if x is not None]
        out[o] = {"min": min(r), "max": max(r)}
    return out


def acceptance(rep: Reproduction, *, real: bool) -> dict:
    """The issue's acceptance checks, evaluated (nothing asserted here: the report states them).

    Real data: PDM and delta AVG within 0.5% of the paper's PDM column for |value| >= 0.04, PDM
    RSTD within 0.1 point, every seed too; SCG below GD at every Table 1 checkpoint. Twin: PDM
    within 1% of the truth for |value| >= 0.04 (the issue's check, on each chain and on the exact
    channels) and, where the noise floor was measured, within the wider of 1% and
    :func:`noise_sigmas` standard deviations of the draw-to-draw scatter that the sensor noise
    causes in the EEM (:func:`twin_noise_floor`). A bias smaller than that bound cannot be told
    from noise on one flight.
    """
    checks = []
    # on the real records the printed values come from the paper's chain: say when ours do not
    pre = "(matched chain, not the paper's) " if real and rep.config.chain != "paper" else ""

    def add(name, ok, detail):
        checks.append({"check": pre + name, "ok": bool(ok), "detail": detail})

    t2 = rep.table2
    if real:
        for k, ref in TABLE2_PDM.items():
            if ref["rstd_pct"] is None or abs(ref["avg"]) < 0.04:
                continue
            for meth in ("PDM", "delta"):
                v = t2[meth][k]["avg"]
                rel = 100 * (v / ref["avg"] - 1)
                add(f"{meth} {k} within 0.5% of paper PDM", abs(rel) <= 0.5, f"{v:.4f} vs {ref['avg']:.4f} ({rel:+.2f}%)")
            r = t2["PDM"][k]["rstd_pct"]
            add(f"PDM {k} RSTD within 0.1 pt", abs(r - ref["rstd_pct"]) <= 0.1, f"{r:.2f}% vs {ref['rstd_pct']:.2f}%")
            for s, tab in rep.per_seed.items():
                v = tab[k]["avg"]
                rel = 100 * (v / ref["avg"] - 1)
                add(f"seed {s} PDM {k} within 0.5%", abs(rel) <= 0.5, f"{v:.4f} ({rel:+.2f}%)")
        for k, ref in TABLE2_EEM.items():
            v = t2["EEM"][k]["avg"]
            add(f"EEM {k} sign as printed", np.sign(v) == np.sign(ref["avg"]), f"{v:.4f} vs {ref['avg']:.4f}")
    elif rep.truth:
        chain = rep.config.chain
        alt = other_chain(chain)
        rows = [("PDM", f"raw-sensor path, {chain} chain", chain),
                (f"PDM_{alt}_chain", f"raw-sensor path, {alt} chain", alt),
                ("PDM_exact_channels", "exact CG channels", None)]
        floor = t2.get("noise_floor")
        big = _lateral_big(t2["PDM"], rep.truth)
        n_sig = noise_sigmas(floor["draws"], len(big)) if floor else None
        for meth, label, c in rows:
            if meth not in t2:
                continue
            for k in big:
                tv = rep.truth[k]
                v = t2[meth][k]["avg"]
                rel = 100 * (v / tv - 1)
                add(f"PDM ({label}) {k} within 1% of truth", abs(rel) <= 1.0,
                    f"{v:.4f} vs {tv:.4f} ({rel:+.2f}%)")
                sd = floor[c][k]["std_pct"] if floor and c is not None and k in floor.get(c, {}) else 0.0
                if sd > 0:
                    tol = max(1.0, n_sig * sd)
                    add(f"PDM ({label}) {k} within 1% of truth or the noise bound",
                        abs(rel) <= tol, f"{rel:+.2f}% = {rel / sd:+.1f} sigma, bound {n_sig:.2f} sigma "
                        f"(sigma {sd:.2f}% over {floor['draws']} noise draws)")
    if rep.table1:
        for c in TABLE1_CHECKPOINTS:
            g, s = rep.table1["GD"].get(str(c)), rep.table1["SCG"].get(str(c))
            if g is None or s is None:
                continue
            add(f"Table 1: SCG below GD at iteration {c}", s < g, f"SCG {s:.3e} vs GD {g:.3e}")
    return {"passed": all(c["ok"] for c in checks), "n_checks": len(checks),
            "n_failed": sum(not c["ok"] for c in checks), "checks": checks}


PAPER = {"PDM": TABLE2_PDM, "delta": TABLE2_DELTA, "EEM": TABLE2_EEM}


def _table1_markdown(table1: dict) -> str:
    lines = [
        "# Table 1: training cost (Eq. 15 on the [-0.9, 0.9] scale, summed over the CY, Cl, Cn networks)",
        "",
        "| iteration | gradient descent | SCG | GD / SCG |",
        "|---:|---:|---:|---:|",
    ]
    for c in TABLE1_CHECKPOINTS:
        g, s = table1["GD"].get(str(c)), table1["SCG"].get(str(c))
        if g is None and s is None:
            continue
        ratio = f"{g / s:.1f}" if g and s else "-"
        fmt = lambda v: "-" if v is None else f"{v:.4e}"  # noqa: E731
        lines.append(f"| {c} | {fmt(g)} | {fmt(s)} | {ratio} |")
    lines += [
        "",
        f"GD: {table1.get('GD_status', '')}; SCG: {table1.get('SCG_status', '')}.",
        "The paper prints absolute costs down to 3.4e-7, which these noisy records cannot give with",
        "Eq. 15 on this scale (a faithful run levels off near 3e-5 for Cl, 1.6e-4 for CY and 4.4e-4",
        "for Cn); compare the shape: SCG far below gradient descent at every checkpoint.",
        "",
    ]
    return "\n".join(lines)


def write_reproduction(rep: Reproduction, out_dir, *, real: bool, provenance: dict, aircraft=None) -> dict:
    """Write tables (JSON, Markdown), figures (PNG), the model and a summary into ``out_dir``."""
    from pathlib import Path

    from ._io import atomic_savefig, atomic_write_json, atomic_write_text
    from ._keys import derivative_key
    from ._store import save_model
    from .report import table2_markdown
    from .report._figures import (
        fig_cost_history,
        fig_derivative_history,
        fig_derivatives_over_data,
        fig_measured_vs_predicted,
        fig_reconstruction,
    )

    out = Path(out_dir)
    acc = acceptance(rep, real=real)
    files = []

    def j(name, obj):
        atomic_write_json(out / name, obj)
        files.append(name)

    def m(name, text):
        atomic_write_text(out / name, text)
        files.append(name)

    def f(name, fig):
        atomic_savefig(fig, out / name)
        files.append(name)

    if rep.table1:
        j("table1.json", {"GD": rep.table1["GD"], "SCG": rep.table1["SCG"]})
        m("table1.md", _table1_markdown(rep.table1))
        f("table1_cost.png", fig_cost_history(rep.table1_histories))
    t2 = {k: v for k, v in rep.table2.items() if k in ("PDM", "delta", "EEM", "truth", "PDM_exact_channels")
          or k.endswith("_chain")}
    j("table2.json", t2)
    if "noise_floor" in rep.table2:
        j("noise_floor.json", rep.table2["noise_floor"])
    paper = None if not real else PAPER
    md = table2_markdown({k: v for k, v in t2.items() if k in ("PDM", "delta", "EEM", "truth")}, paper=paper)
    lref = aircraft.lateral_ref_length if aircraft is not None else None
    head = [
        "# Table 2: lateral-directional derivatives (AVG, RSTD %)",
        "",
        f"Flight: {rep.flight_name}, {rep.X.shape[0]} samples. PDM and delta: {rep.config.seeds} seeds x "
        f"{rep.config.iterations} SCG iterations, one 5-1-13-1 network per coefficient, pooled over seeds "
        "and samples. EEM: least squares with Cramer-Rao bounds.",
        _chain_sentence(rep.config.chain, real),
    ]
    if lref:
        head.append(f"Cl and Cn are referred to {lref} m; p = p b/(2V), r = r b/(2V) with b = {aircraft.span} m.")
    m("table2.md", "\n".join(head) + "\n\n" + md + "\n")
    j("per_seed.json", {"per_seed": rep.per_seed, "spread": rep.seed_spread})
    if rep.joint is not None:
        j("joint.json", rep.joint)
    names = list(rep.outputs)
    f("fig02_03_measured_vs_network.png", fig_measured_vs_predicted(rep.t_plot, rep.Y, rep.predicted, names))
    keys = [[derivative_key(o, i) for i in rep.inputs] for o in rep.outputs]
    for jo, o in enumerate(rep.outputs):
        f(f"fig04_05_rms_history_{o}.png", fig_derivative_history(
            rep.rms_iters, np.moveaxis(rep.rms_history[:, :, jo, :], 1, 0), keys[jo],
            ylabel="RMS", title=f"RMS over samples of the {o} derivatives against iterations"))
        f(f"fig06_07_derivatives_{o}.png", fig_derivatives_over_data(
            rep.t_plot, np.mean(rep.pdm_samples[:, :, jo, :], axis=0), keys[jo],
            reference={k: rep.table2["EEM"][k]["avg"] for k in keys[jo]},
            title=f"PDM {o} derivatives at every sample (seed mean) and EEM estimates"))
    f("fig08_13_reconstruction.png", fig_reconstruction(rep.t_plot, rep.Y, rep.recon_pdm, rep.recon_eem, names))
    save_model(out / "model.npz", rep.model, aircraft=aircraft, training=rep.train_info,
               extra={"provenance": provenance})
    files.append("model.npz")
    summary = {
        "provenance": provenance,
        "config": rep.config.to_dict(),
        "data": {"flight": rep.flight_name, "samples": int(rep.X.shape[0]), "real": real,
                 "moment_ref_length_m": lref},
        "training": rep.train_info,
        "timings": rep.timings,
        "acceptance": acc,
        "files": sorted(files + ["summary.json", "report.md"]),
    }
    m("report.md", _report_markdown(rep, acc, md, real))
    j("summary.json", summary)
    return summary


def _chain_sentence(chain: str, real: bool) -> str:
    if chain == "paper":
        return "Coefficients through the paper's preprocessing chain."
    return ("Coefficients through the matched preprocessing chain (every signal smoothed alike), not the "
            "paper's" + (": the printed values came from the paper's chain, so the comparison with them is "
                         "not expected to hold to 0.5%." if real else "."))


def _lateral_big(table: dict, truth: dict | None = None) -> list[str]:
    """The lateral keys of ``table`` with |value| >= 0.04 (the truth's value when given)."""
    if truth:
        return [k for k in lateral_keys() if k in table and k in truth and abs(truth[k]) >= 0.04]
    return [k for k in lateral_keys() if k in table and abs(table[k]["avg"]) >= 0.04]


def _chains_markdown(rep: Reproduction) -> list[str]:
    """The derivatives through the two preprocessing chains, side by side."""
    chain, alt = rep.config.chain, other_chain(rep.config.chain)
    t2 = rep.table2
    if f"EEM_{alt}_chain" not in t2:
        return []
    has_pdm = f"PDM_{alt}_chain" in t2
    n_alt = min(rep.config.compare_seeds, rep.config.seeds)
    lines = [
        "## Preprocessing chain",
        "",
        f"The same records through the {alt!r} chain" + (f" (PDM: {n_alt} seed(s))" if has_pdm else "")
        + ". The paper's chain pairs angular accelerations from smoothed rates with unsmoothed rates "
        "and controls; the matched chain smooths every signal once, alike (see `coefficients_from_raw`).",
        "",
    ]
    head = ["key"] + ([f"PDM {chain}", f"PDM {alt}", "change %"] if has_pdm else []) + [f"EEM {chain}", f"EEM {alt}", "change %"]
    lines += ["| " + " | ".join(head) + " |", "|---|" + "---:|" * (len(head) - 1)]
    for k in _lateral_big(t2["PDM"]):
        cells = [k]
        pairs = ([("PDM", f"PDM_{alt}_chain")] if has_pdm else []) + [("EEM", f"EEM_{alt}_chain")]
        for m0, m1 in pairs:
            a_, b_ = t2[m0][k]["avg"], t2[m1][k]["avg"]
            cells += [f"{a_:.4f}", f"{b_:.4f}", f"{100 * (b_ / a_ - 1):+.2f}"]
        lines.append("| " + " | ".join(cells) + " |")
    return lines + [""]


def _truth_markdown(rep: Reproduction) -> list[str]:
    """Twin: every estimate's error against the truth, beside the scatter the noise causes."""
    chain, alt = rep.config.chain, other_chain(rep.config.chain)
    t2, truth = rep.table2, rep.truth
    cols = [("PDM", f"PDM {chain}"), (f"PDM_{alt}_chain", f"PDM {alt}"), ("EEM", f"EEM {chain}"),
            (f"EEM_{alt}_chain", f"EEM {alt}"), ("PDM_exact_channels", "PDM exact channels")]
    cols = [(m, lab) for m, lab in cols if m in t2]
    pdms = [(m, c) for m, c in (("PDM", chain), (f"PDM_{alt}_chain", alt)) if m in t2]
    floor = t2.get("noise_floor")
    head = ["key", "truth"] + [f"{lab} error %" for _, lab in cols]
    if floor:
        head += [f"sigma % ({c})" for _, c in pdms] + [f"PDM {c} / sigma" for _, c in pdms]
    lines = ["## Against the truth", ""]
    if floor:
        big = _lateral_big(t2["PDM"], truth)
        lines += [
            "Error of each estimate against the twin's truth, %. sigma is the draw-to-draw standard "
            f"deviation of the EEM error over {floor['draws']} other draws of the same sensor noise "
            "(`twin_noise_floor`, per chain): the scale of what the noise alone moves an estimate fitted "
            "to one flight. An error of a few sigma is noise; a larger one is bias of the chain or of the "
            f"method. The noise bound of the checks is {noise_sigmas(floor['draws'], len(big)):.2f} sigma "
            "(all 13 derivatives at once, 5% family-wise: `noise_sigmas`).",
            "",
        ]
    else:
        lines += ["Error of each estimate against the twin's truth, %.", ""]
    lines += ["| " + " | ".join(head) + " |", "|---|" + "---:|" * (len(head) - 1)]
    for k in _lateral_big(t2["PDM"], truth):
        err = {m: 100 * (t2[m][k]["avg"] / truth[k] - 1) for m, _ in cols}
        cells = [k, f"{truth[k]:.4f}"] + [f"{err[m]:+.2f}" for m, _ in cols]
        if floor:
            sd = {c: floor.get(c, {}).get(k, {}).get("std_pct", 0.0) for _, c in pdms}
            cells += [f"{sd[c]:.2f}" if sd[c] > 0 else "-" for _, c in pdms]
            cells += [f"{err[m] / sd[c]:+.1f}" if sd[c] > 0 else "-" for m, c in pdms]
        lines.append("| " + " | ".join(cells) + " |")
    return lines + [""]


def _report_markdown(rep: Reproduction, acc: dict, table2_md: str, real: bool) -> str:
    lines = [
        "# Reproduction of 'Neural Partial Differential Method' (DOI 10.2514/1.46053)",
        "",
        f"Data: {'real ATTAS records' if real else 'simulated ATTAS twin (known truth)'} ({rep.flight_name}, "
        f"{rep.X.shape[0]} samples).",
        _chain_sentence(rep.config.chain, real),
        f"Acceptance: {acc['n_checks'] - acc['n_failed']} of {acc['n_checks']} checks pass.",
        "",
        "## Table 2",
        "",
        table2_md,
        "",
    ]
    lines += _chains_markdown(rep)
    if rep.truth:
        lines += _truth_markdown(rep)
    if rep.table1:
        lines += [_table1_markdown(rep.table1).replace("# Table 1", "## Table 1"), ""]
    if rep.joint is not None:
        lines += ["## Architecture", "",
                  "RSTD range (min-max) of each output's derivatives; the paper prints one value per output "
                  "(CY 1.68%, Cl 0.49%, Cn 2.39%).", "",
                  "| output | per-output 5-1-13-1 | joint 5-13-3 |", "|---|---|---|"]
        for o in rep.outputs:
            a, b = rep.train_info["rstd_pattern"][o], rep.joint["rstd_pattern"][o]
            lines.append(f"| {o} | {a['min']:.2f} - {a['max']:.2f} % | {b['min']:.2f} - {b['max']:.2f} % |")
        lines.append("")
    lines += ["## Seeds", "", "| key | min | max | spread % |", "|---|---:|---:|---:|"]
    for k, v in rep.seed_spread.items():
        sp = "-" if v["spread_pct"] is None else f"{v['spread_pct']:.2f}"
        lines.append(f"| {k} | {v['min']:.4f} | {v['max']:.4f} | {sp} |")
    lines += ["", "## Checks", "", "| check | ok | detail |", "|---|---|---|"]
    for c in acc["checks"]:
        lines.append(f"| {c['check']} | {'yes' if c['ok'] else '**no**'} | {c['detail']} |")
    lines += ["", "## Timings (s)", ""]
    lines += [f"- {k}: {v:.1f}" for k, v in rep.timings.items()]
    return "\n".join(lines) + "\n"


def simulated_twin(seed: int = 0, *, with_exact: bool = False, chain: str = "paper"):
    """The embedded default: the ATTAS twin flown through the paper's 85 s of manoeuvres.

    The simulator writes raw sensor signals (noseboom flow angles and airspeed, accelerometer,
    biased noisy rates); they go through the same coefficient chain as the real records (bias
    removal with the simulated biases, noseboom and accelerometer transfer, smoothing,
    differentiation, thrust removal; ``chain`` as in :func:`coefficients_from_raw`). Returns the
    processed flight and the known truth, and with ``with_exact`` also the simulator's exact CG
    channels (regressors from the true states, coefficients without preprocessing) as a third
    item.
    """
    tw = twin_flights(seed, chain=chain, other=False)
    if not with_exact:
        return tw["flight"], tw["truth"]
    return tw["flight"], tw["truth"], tw["exact"]


def twin_flights(seed: int = 0, *, chain: str = "paper", other: bool = True) -> dict:
    """One simulated twin flight in every form the reproduction uses: ``raw`` (the simulator's
    sensor signals), ``flight`` (through ``chain``), ``other`` (through the other chain; only
    with ``other``), ``exact`` (the exact CG channels) and ``truth`` (the derivative dict)."""
    from .aircraft import ATTAS
    from .flight import coefficients_from_raw
    from .sim import simulate_flight

    raw = simulate_flight(ATTAS, seed=seed, name="ATTAS twin (simulated)")
    out = {"raw": raw, "truth": dict(raw.meta["truth"])}
    for key, c in (("flight", chain), ("other", other_chain(chain)))[: 2 if other else 1]:
        out[key] = coefficients_from_raw(raw, ATTAS, chain=c)
        out[key].name = raw.name + ("" if c == "paper" else f", {c} chain")
    exact = raw.with_channels(**{k: raw[f"{k}_true"] for k in ("da", "dr") if f"{k}_true" in raw})
    exact.name = raw.name + ", exact CG channels"
    out["exact"] = exact
    return out


def twin_noise_floor(draws: int = 16, *, first_seed: int = 1, log: Callable[[str], None] | None = None) -> dict:
    """The scatter that the twin's sensor noise alone causes in the estimates.

    Flies the twin with noise seeds ``first_seed`` .. ``first_seed + draws - 1`` (other draws of
    the same noise levels), runs both preprocessing chains and the EEM (linear least squares, the
    twin's aerodynamics being linear) on each, and returns per chain and derivative (|truth| >=
    0.04) the mean and standard deviation over the draws of the error against the truth, in %.
    The benchmark ``python -m benchmarks.twin_noise`` does the same with the PDM as well.
    """
    from .aircraft import ATTAS
    from .flight import coefficients_from_raw
    from .sim import simulate_flight

    if draws < MIN_NOISE_DRAWS:
        raise AeroderivError(f"twin_noise_floor: need at least {MIN_NOISE_DRAWS} noise draws, got {draws}")
    t0 = time.perf_counter()
    errs = {c: [] for c in CHAINS}
    keys = None
    for s in range(first_seed, first_seed + draws):
        raw = simulate_flight(ATTAS, seed=s)
        truth = raw.meta["truth"]
        keys = keys or [k for k in lateral_keys() if k in truth and abs(truth[k]) >= 0.04]
        for c in CHAINS:
            t = eem_table(eem(coefficients_from_raw(raw, ATTAS, chain=c)))["EEM"]
            errs[c].append([100.0 * (t[k]["avg"] / truth[k] - 1.0) for k in keys])
        if log:
            log(f"  noise draw {s - first_seed + 1}/{draws}")
    out = {"draws": draws, "noise_seeds": list(range(first_seed, first_seed + draws)), "method": "EEM",
           "seconds": time.perf_counter() - t0}
    for c in CHAINS:
        e = np.asarray(errs[c])
        out[c] = {k: {"mean_pct": float(e[:, i].mean()), "std_pct": float(e[:, i].std(ddof=1))}
                  for i, k in enumerate(keys)}
    return out
