"""``aeroderiv study``: many initialisations trained together, the seed axis sharded over devices.

    aeroderiv study FLIGHT.csv --seeds N -o OUT [--inputs ...] [--outputs ...] [--arch ...]
        [--method scg|gd] [--iterations N] [--seed S] [--block B] [--float32]
        [--higher-order] [--force]

writes OUT/study.json (configuration, devices, every seed's status, cost and iterations, the
failures, the derivative statistics over seeds, over samples and pooled, results tables),
OUT/study.md, the figures OUT/costs.png, OUT/seed_spread.png, OUT/seed_bands.png, the trained
multi-seed model OUT/model.npz and, with --higher-order, OUT/higher_order.json and
OUT/higher_order_terms.png.
"""

from __future__ import annotations

import time
from pathlib import Path

from ._fit import _names

_HELP = "train many seeds together (one vmapped call, seeds sharded over devices) and compare " \
        "the derivatives' spread over seeds with their spread over samples"


def register(sub) -> None:
    p = sub.add_parser(
        "study",
        help=_HELP,
        description=_HELP + ". Every seed is a member of one jitted, vmapped training loop; with "
        "several devices (GPUs, hosts after jax.distributed.initialize(), or CPU host devices "
        "via XLA_FLAGS=--xla_force_host_platform_device_count=N) the seeds are sharded over "
        "them. A seed that fails (NaN, divergence) is reported and left out of the statistics.",
    )
    p.add_argument("flight", metavar="FLIGHT.csv", help="flight in the project's CSV format")
    p.add_argument("--seeds", type=int, default=8, help="initialisations (default 8)")
    p.add_argument("--seed", type=int, default=0, help="base random seed: seed i uses "
                   "split(PRNGKey(SEED), N)[i], as `aeroderiv fit` (default 0)")
    p.add_argument("--inputs", default="beta,pstar,rstar,da,dr",
                   help="regressors (default beta,pstar,rstar,da,dr)")
    p.add_argument("--outputs", default="CY,Cl,Cn", help="coefficients (default CY,Cl,Cn)")
    p.add_argument("--arch", default="paper",
                   help="'paper' (one 5-1-13-1 network per output), 'joint', 'per_output:H1,...' "
                   "or 'joint:H1,...' (default paper; its Hessians are rank one: use a general "
                   "network with --higher-order)")
    p.add_argument("--method", default="scg", choices=("scg", "gd"), help="training method (default scg)")
    p.add_argument("--iterations", type=int, default=3000, help="training iterations (default 3000)")
    p.add_argument("--block", type=int, default=None,
                   help="seeds vmapped together on one device (default: all on a GPU, 1 on a CPU "
                   "so that a block's activations stay in the core's cache)")
    p.add_argument("--float32", action="store_true", help="train in float32 (default float64)")
    p.add_argument("--higher-order", action="store_true",
                   help="also rank the second-order terms (d2C/dx dy) by size and by their "
                   "consistency across seeds")
    p.add_argument("-o", "--output", metavar="OUT", required=True, help="output directory")
    p.add_argument("--force", action="store_true", help="write into an existing, non-empty OUT")
    p.set_defaults(func=run)


def _markdown(res, rows, name: str) -> str:
    from ..train import status_message

    lines = [f"# Multi-seed study of {name}", "",
             f"{res.n_seeds} seeds of `{res.config.arch}` ({res.layout}, sizes {list(res.sizes)}), "
             f"{res.config.method} for {res.config.iterations} iterations, {res.config.dtype}, on "
             f"{res.n_devices} device(s), block {res.block}: {int(res.ok.sum())} ok, "
             f"{len(res.failures)} failed ({status_message(res.status)}).", ""]
    if res.failures:
        lines += ["Failed seeds (left out of the statistics):", ""]
        lines += [f"- seed {f['seed']}: {f['status']} in {', '.join(f['networks'])}: {f['message']}"
                  for f in res.failures]
        lines.append("")
    if not rows:
        return "\n".join(lines) + "No seed is ok: no statistics.\n"
    qs = list(rows[0]["seeds_percentiles"])
    lines += ["Over the seeds: AVG, std and RSTD of the seeds' sample averages, and their percentiles. "
              "Over the samples: the median over seeds of each seed's RSTD (Eq. 25). Pooled: seeds "
              "and samples together.", "",
              "| derivative | AVG (seeds) | std (seeds) | RSTD % (seeds) | " + " | ".join(qs)
              + " | RSTD % (samples, median) | RSTD % (pooled) |",
              "|---|---:|---:|---:|" + "---:|" * len(qs) + "---:|---:|"]

    def g(x, fmt="{:.4g}"):
        return "-" if x is None else fmt.format(x)

    for r in rows:
        lines.append(f"| {r['key']} | {g(r['seeds_avg'])} | {g(r['seeds_std'])} | "
                     f"{g(r['seeds_rstd_pct'], '{:.2f}')} | "
                     + " | ".join(g(r["seeds_percentiles"][q]) for q in qs)
                     + f" | {g(r['samples_rstd_pct_median'], '{:.2f}')} | {g(r['pooled_rstd_pct'], '{:.2f}')} |")
    return "\n".join(lines) + "\n"


def run(args) -> int:
    import warnings

    import numpy as np

    from .._errors import AeroderivError
    from .._io import atomic_savefig, atomic_write_json, atomic_write_text, prepare_output_dir, provenance
    from .._store import save_model
    from ..flight import read_csv
    from ..study import (StudyConfig, fig_seed_bands, fig_seed_spread, fig_study_costs, seed_keys,
                         study, study_json, study_summary)

    t0 = time.perf_counter()
    for name in ("seeds", "iterations"):
        if getattr(args, name) < 1:
            raise AeroderivError(f"--{name} {getattr(args, name)}: must be at least 1")
    if args.block is not None and args.block < 1:
        raise AeroderivError(f"--block {args.block}: must be at least 1")
    config = StudyConfig(inputs=_names(args.inputs, "inputs"), outputs=_names(args.outputs, "outputs"),
                         arch=args.arch, method=args.method, iterations=args.iterations,
                         dtype="float32" if args.float32 else "float64", block=args.block)
    flight = read_csv(args.flight)
    out = prepare_output_dir(args.output, force=args.force)
    import jax

    devs = jax.devices()
    print(f"{args.flight}: {flight.n_samples} samples; {args.seeds} seed(s) of {args.arch} with "
          f"{args.method} for {args.iterations} iterations on {len(devs)} {devs[0].platform} "
          f"device(s) ({jax.process_count()} process(es))")
    res = study(seed_keys(args.seed, args.seeds), flight, config, progress=True)
    print(f"training: {res.message}; compile {res.compile_seconds:.1f} s, run {res.run_seconds:.1f} s "
          f"({res.n_seeds * args.iterations / max(res.run_seconds, 1e-9):.0f} seed-iterations/s)")
    for f in res.failures:
        print(f"seed {f['seed']} failed: {f['status']} in {', '.join(f['networks'])}")

    prov = provenance(config=config.to_dict() | {"seeds": args.seeds, "seed": args.seed},
                      inputs=[args.flight], seeds=list(range(args.seeds)))
    doc = study_json(res) | {"provenance": prov, "flight": str(args.flight)}
    rows = study_summary(res)
    written = ["study.json", "study.md", "costs.png", "model.npz"]
    atomic_savefig(fig_study_costs(res), out / "costs.png")
    if res.stats is not None:
        atomic_savefig(fig_seed_spread(res), out / "seed_spread.png")
        pairs = [(o, i) for o in config.outputs for i in config.inputs][: min(6, len(config.inputs) * len(config.outputs))]
        atomic_savefig(fig_seed_bands(res, pairs=pairs), out / "seed_bands.png")
        written += ["seed_spread.png", "seed_bands.png"]

    if args.higher_order:
        from ..explore import RankOneHessianWarning, fig_terms, term_consistency, terms_table

        if res.stats is None:
            print("--higher-order: no seed is ok; skipped")
        else:
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always", RankOneHessianWarning)
                ts = term_consistency(res.model, res.X, res.Y, ok=res.ok)
            rank_one = any(issubclass(w.category, RankOneHessianWarning) for w in caught)
            if rank_one:
                print(f"note: {args.arch} has a single neuron in its first hidden layer: its Hessians "
                      "are rank one and its higher-order terms follow from the first-order weights; "
                      "use a general network (e.g. --arch per_output:8,8) for higher-order work")
            table = terms_table(ts)
            atomic_write_json(out / "higher_order.json", {
                "order": 2, "max_rstd_pct": ts.max_rstd_pct, "rank_one_hessians": rank_one,
                "terms": table, "provenance": prov})
            atomic_savefig(fig_terms(ts), out / "higher_order_terms.png")
            written += ["higher_order.json", "higher_order_terms.png"]
            top = [r for r in table if r["consistent"]][:5]
            print("largest consistent second-order terms: " + (", ".join(
                f"{r['key']} = {r['mean']:.4g} (+-{r['spread']:.2g}, {r['contribution_pct']:.0f}%)"
                for r in top) or "none"))

    atomic_write_json(out / "study.json", doc)
    atomic_write_text(out / "study.md", _markdown(res, rows, Path(args.flight).name))
    save_model(out / "model.npz", res.model,
               training={"method": args.method, "iterations": np.asarray(res.iterations).tolist(),
                         "status": np.asarray(res.status).tolist(), "ok": res.ok.tolist(),
                         "final_cost": np.asarray(res.cost).tolist()},
               extra={"provenance": prov})
    for r in rows[: len(config.inputs) + 1]:
        if r["seeds_rstd_pct"] is not None:
            print(f"  {r['key']:>10s}: AVG {r['seeds_avg']:+.4f}, RSTD over seeds {r['seeds_rstd_pct']:.2f} %, "
                  f"over samples {r['samples_rstd_pct_median']:.2f} %")
    print(f"wrote {', '.join(written)} to {out}/ in {time.perf_counter() - t0:.1f} s")
    return 0
