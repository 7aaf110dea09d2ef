"""``aeroderiv reproduce``: the paper end to end (Table 1, Table 2, Figs. 2-13)."""

from __future__ import annotations

import time
from pathlib import Path

DEFAULT_OUT = "aeroderiv-reproduce"


def register(sub):
    p = sub.add_parser(
        "reproduce",
        help="reproduce the paper's Table 1, Table 2 and Figs. 2-13",
        description="Train the paper's networks with SCG (and gradient descent for Table 1), read "
        "the derivatives off them (PDM, delta), run the equation-error method and write tables "
        "(JSON, Markdown), figures (PNG), the model and a report; the output-error method "
        "(lateral_6dof on the Ail and Rud manoeuvres) adds an OEM column beside. Without --attas it runs on the "
        "simulated ATTAS twin, generated now through the raw-sensor path, and compares with the "
        "known truth.",
    )
    p.add_argument("--attas", metavar="DIR", help="directory holding fAttasElv1.mat, fAttasAil1.mat, "
                   "fAttasRud1.mat (the real records); default: the simulated twin")
    p.add_argument("--seeds", type=int, default=5, help="initialisations (default 5)")
    p.add_argument("--seed", type=int, default=0, help="base random seed (default 0)")
    p.add_argument("--iterations", type=int, default=3000,
                   help="SCG iterations after which the derivatives are read (default 3000)")
    p.add_argument("--table1-iterations", type=int, default=15000,
                   help="length of the GD and SCG runs of Table 1 (default 15000; 0 skips Table 1)")
    p.add_argument("--no-joint", action="store_true", help="skip the joint 5-13-3 network")
    p.add_argument("--sim-seed", type=int, default=0, help="noise seed of the simulated twin")
    p.add_argument("--chain", choices=("paper", "matched"), default="paper",
                   help="coefficient preprocessing: the paper's (default) or 'matched' (every signal "
                   "smoothed alike); the other one is fitted beside it with --compare-seeds seeds")
    p.epilog = ("exit code: 0 when every criterion is met, or for a run shorter than the paper's "
                "3000 iterations (its checks are reported, none decides); 1 when a full-length run "
                "misses a criterion; 2 bad input; 130 interrupted. On the twin the criteria are the "
                "PDM on the exact CG channels within 1% of the truth, the PDM through the matched "
                "chain within 1% or the noise bound and SCG below GD; the other comparisons with "
                "the truth are measurements.")
    p.add_argument("--compare-seeds", type=int, default=2,
                   help="PDM seeds for the other preprocessing chain (default 2; 0: its EEM only)")
    p.add_argument("--noise-draws", type=int, default=16,
                   help="twin only: other noise draws whose EEM scatter is the noise floor the "
                   "errors are read against (default 16, at least 8; 0 skips it)")
    p.add_argument("--no-oem", action="store_true",
                   help="skip Table 2's OEM column (the output-error method, lateral_6dof on the Ail "
                   "and Rud manoeuvres, fitted to the measured states)")
    p.add_argument("--neural-oe", type=int, default=0, metavar="N",
                   help="add Table 2's neural output-error column: the PDM networks then trained N "
                   "SCG iterations by output error inside lateral_6dof's equations on the Ail and "
                   "Rud manoeuvres (ay at the accelerometer); default 0: skipped (about 0.1-0.2 s "
                   "per iteration and seed here)")
    p.add_argument("-o", "--output", metavar="OUT", help=f"output directory (default ./{DEFAULT_OUT}, "
                   "or a fresh numbered one beside it if that is taken)")
    p.add_argument("--force", action="store_true", help="write into an existing, non-empty OUT")
    p.set_defaults(func=run)


def _fresh_default() -> Path:
    base = Path(DEFAULT_OUT)
    if not base.exists() or not any(base.iterdir()):
        return base
    i = 2
    while Path(f"{DEFAULT_OUT}-{i}").exists():
        i += 1
    return Path(f"{DEFAULT_OUT}-{i}")


def run(args) -> int:
    from .._errors import AeroderivError
    from .._io import prepare_output_dir, provenance
    from ..aircraft import ATTAS
    from ..reproduce._checks import reproduction_outcome
    from ..reproduce import (
        MIN_NOISE_DRAWS,
        ReproduceConfig,
        reproduction_flights,
        run_reproduction,
        twin_check_counts,
        write_reproduction,
    )

    for name in ("seeds", "iterations"):
        if getattr(args, name) < 1:
            raise AeroderivError(f"--{name} {getattr(args, name)}: must be at least 1")
    if args.table1_iterations < 0:
        raise AeroderivError(f"--table1-iterations {args.table1_iterations}: must be >= 0")
    if args.neural_oe < 0:
        raise AeroderivError(f"--neural-oe {args.neural_oe}: must be >= 0 (0 skips the column)")
    if args.neural_oe and args.no_oem:
        raise AeroderivError("--neural-oe: needs the OEM column's data (leave out --no-oem)")
    if args.compare_seeds < 0:
        raise AeroderivError(f"--compare-seeds {args.compare_seeds}: must be >= 0")
    if args.noise_draws != 0 and args.noise_draws < MIN_NOISE_DRAWS:
        raise AeroderivError(f"--noise-draws {args.noise_draws}: must be 0 (skip) or at least {MIN_NOISE_DRAWS}")
    attas = None
    if args.attas:
        from ..flight._readers import attas_dir

        attas = attas_dir(args.attas)  # a wrong folder fails before any output directory exists
    out = Path(args.output) if args.output else _fresh_default()
    out = prepare_output_dir(out, force=args.force)
    t0 = time.perf_counter()
    fl = reproduction_flights(attas, chain=args.chain, sim_seed=args.sim_seed, noise_draws=args.noise_draws,
                              oem=not args.no_oem)
    config = ReproduceConfig(
        seeds=args.seeds, seed=args.seed, iterations=args.iterations,
        table1_iterations=args.table1_iterations, joint=not args.no_joint, chain=args.chain,
        compare_seeds=min(args.compare_seeds, args.seeds), noise_draws=0 if fl.real else args.noise_draws,
        oem=not args.no_oem, neural_oe_iterations=args.neural_oe,
    )
    from ..train import _loop

    _loop.STOP_ON_INTERRUPT = True  # Ctrl-C ends the whole reproduction, not one of its runs
    try:
        rep = run_reproduction(fl.flight, config, truth=fl.truth, exact_flight=fl.exact,
                               other_flight=fl.other, noise_floor=fl.noise_floor, oem_flight=fl.oem,
                               aircraft=ATTAS)
    finally:
        _loop.STOP_ON_INTERRUPT = False
    prov = provenance(config=config.to_dict() | {"attas": args.attas, "sim_seed": args.sim_seed},
                      inputs=fl.inputs, seeds=list(range(args.seeds)))
    summary = write_reproduction(rep, out, real=fl.real, provenance=prov, aircraft=ATTAS)
    checks = summary["paper_checks"]
    outcome = reproduction_outcome(checks, config, real=fl.real)
    elapsed = time.perf_counter() - t0
    for line in outcome["lines"]:  # what was reproduced and what not, first
        print(line)
    print()
    print((out / "table2.md").read_text())
    if rep.table1:
        print((out / "table1.md").read_text())
    if not fl.real:  # the twin: each estimate against the truth, at a glance
        for (label, crit), (ok, n) in twin_check_counts(checks).items():
            print(f"  PDM ({label}): {ok}/{n} within {'1% of the truth' if crit == '1%' else '1% or the noise bound'}")
    if "OEM_fit" in rep.table2:  # a measurement beside the paper's columns
        fit = rep.table2["OEM_fit"]
        print(f"  OEM (lateral_6dof, {' + '.join(fit['segments'])}): {fit['verdict']} "
              f"[{rep.timings.get('oem_seconds', 0.0):.1f} s]")
    if "neural_OE_fit" in rep.table2:
        fit = rep.table2["neural_OE_fit"]
        print(f"  neural OE ({args.neural_oe} SCG iterations, {' + '.join(fit['segments'])}): "
              f"{fit['message']} [{rep.timings.get('neural_oe_seconds', 0.0):.1f} s]")
    for line in outcome["lines"][1:]:  # and again where the output ends
        print(line)
    print(f"wrote {len(summary['files'])} files to {out}/ (report.md: every check)")
    print(f"reproduce finished in {elapsed:.1f} s")
    return outcome["exit_code"]
