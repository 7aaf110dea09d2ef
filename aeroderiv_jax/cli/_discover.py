"""``aeroderiv discover``: where the model and the measurement disagree, which aerodynamic effect
is missing, and how much the gap shrinks once it is added.

    aeroderiv discover FLIGHT.csv [--aircraft AIRCRAFT.json] [--outputs CY,Cl,Cn]
        [--terms TERMS.json] [--confirm OTHER.csv ...] [--no-oem] [--no-separation]
        -o OUT [--force]

writes OUT/report.json (effects, windows, gap), OUT/report.md, OUT/model.json (the baseline plus
the effects found; readable by --terms) and the figures residuals.png, derivative_map.png and,
with --aircraft, simulation.png. With --aircraft the model with the named effects is refitted by
output error against the measured states (--no-oem: not); --confirm refits each effect on other
flights of the same aircraft and says whether it is confirmed there.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from .._errors import AeroderivError

_HELP = ("find where the model and the measured coefficients disagree, name the missing "
         "aerodynamic effect with a test that stays honest under coloured residuals, add it and "
         "show the gap shrink")


def register(subparsers) -> None:
    from ..discover import DiscoverConfig

    d = DiscoverConfig()
    p = subparsers.add_parser(
        "discover", help=_HELP,
        description=_HELP + ". The baseline is the paper's linear Eqs. 1-3 for CY, Cl, Cn (and "
        "CL(alpha), Cm(alpha, q*, de) for longitudinal data) or the terms of --terms; a general "
        "network's PDM Hessians propose candidate terms (products, powers and slope breaks of the "
        "CSV's channels), each confirmed by least squares prewhitened with an AR model of the "
        "residuals, a HAC covariance and block cross-validation.",
    )
    p.add_argument("flight", metavar="FLIGHT.csv", help="flight in the project's CSV format (CG "
                   "channels alpha, beta, pstar, rstar, da, dr, ... and coefficients CY, Cl, Cn ...)")
    p.add_argument("-o", "--output", required=True, metavar="OUT", help="output directory")
    p.add_argument("--aircraft", metavar="AIRCRAFT.json",
                   help="mass, S, span, cbar, Ixx, Iyy, Izz, Ixz (SI), optionally "
                   "moment_ref_length (default: the span): simulate the states too")
    p.add_argument("--outputs", metavar="LIST", help="comma-separated coefficients to model "
                   "(default: CY,Cl,Cn when sideslip varies, plus CL,Cm for longitudinal data)")
    p.add_argument("--terms", metavar="TERMS.json",
                   help="starting model in the format of OUT/model.json (e.g. what another "
                   "flight revealed), instead of the linear baseline")
    p.add_argument("--confirm", nargs="+", metavar="OTHER.csv",
                   help="other flights of the same aircraft (project CSV): each effect found is "
                   "refitted there and reported confirmed or not (default: every effect is "
                   "'unconfirmed: one flight')")
    p.add_argument("--no-oem", action="store_true",
                   help="no output-error refit of the model with the named effects (it runs "
                   "with --aircraft where the states are simulated)")
    p.add_argument("--no-separation", action="store_true",
                   help="do not test flow separation (Kirchhoff, with a down-stroke hysteresis) "
                   "as a candidate where CL is modelled")
    p.add_argument("--iterations", type=int, default=d.iterations,
                   help=f"SCG iterations of the flexible network (default {d.iterations})")
    p.add_argument("--seeds", type=int, default=d.seeds, help=f"network seeds (default {d.seeds})")
    p.add_argument("--arch", default=d.arch,
                   help=f"flexible network, per_output:H1,H2 (default {d.arch})")
    p.add_argument("--alpha", type=float, default=d.alpha,
                   help=f"family-wise level of the term tests (default {d.alpha})")
    p.add_argument("--t-min", type=float, default=d.t_min,
                   help=f"floor of the |t| threshold (default {d.t_min}, calibrated on clean flights)")
    p.add_argument("--force", action="store_true", help="write into an existing non-empty OUT")
    p.set_defaults(func=run)


def _line(s: str) -> str:
    return s[0].upper() + s[1:] if s else s


def run(args: argparse.Namespace) -> int:
    from .._io import provenance
    from ..aircraft import load_aircraft
    from ..discover import DiscoverConfig, discover, read_model, write_report
    from ..discover._checks import check_config, prepare
    from ..discover._confirm import check_confirm_flight
    from ..discover._terms import model_channels
    from ..discover._workflow import default_outputs
    from ..flight import read_csv

    # every option, file and channel is checked before any work
    cfg = DiscoverConfig(iterations=args.iterations, seeds=args.seeds, arch=args.arch,
                         alpha=args.alpha, t_min=args.t_min, oem=not args.no_oem,
                         separation=not args.no_separation)
    check_config(cfg)
    src = Path(args.flight)
    if not src.is_file():
        raise AeroderivError(f"{src}: flight file not found")
    out = Path(args.output)
    if out.exists() and not out.is_dir():
        raise AeroderivError(f"{out}: exists and is not a directory")
    if out.is_dir() and any(out.iterdir()) and not args.force:
        raise AeroderivError(f"{out}: output directory exists and is not empty (use --force to "
                             "overwrite)")
    confirm_src = [Path(p) for p in (args.confirm or [])]
    for opt, p in ([("--aircraft", args.aircraft), ("--terms", args.terms)]
                   + [("--confirm", str(c)) for c in confirm_src]):
        if p and not Path(p).is_file():
            raise AeroderivError(f"{p}: file not found ({opt})")
    aircraft = load_aircraft(args.aircraft) if args.aircraft else None
    terms = read_model(args.terms) if args.terms else None
    outputs = None
    if args.outputs:
        outputs = tuple(c.strip() for c in args.outputs.split(",") if c.strip())
        if not outputs:
            raise AeroderivError("--outputs: no coefficient given")
    flight = read_csv(src)
    if terms is not None:
        missing = [c for c in (outputs or terms) if c not in terms]
        if missing:
            raise AeroderivError(f"{args.terms}: no model for {', '.join(missing)} (--terms)")
    elif outputs is None:
        try:
            outputs = default_outputs(flight)
        except AeroderivError as e:
            raise AeroderivError(f"{e} (--outputs)") from None
    outputs_, model, _, checks = prepare(flight, aircraft, outputs, terms, cfg)
    others = {}
    for c in confirm_src:
        try:
            o = read_csv(c)
        except AeroderivError as e:
            msg = str(e)
            raise AeroderivError(msg if str(c) in msg else f"{c}: {msg} (--confirm)") from None
        need = sorted(set(checks.candidates) | model_channels(model))
        check_confirm_flight(o, str(c), outputs_, need)
        others[c.stem if c.stem not in others else str(c)] = o
    # what the run will not do, and what the flight cannot tell apart, before the work starts
    if checks.simulation_note:
        print(f"{src.name}: {checks.simulation_note}")
    for x in checks.excluded:
        print(f"{src.name}: {x['reason']}")
    for row in checks.confounded:
        print(f"{src.name}: cannot tell apart: {row['sentence']}")
    res = discover(flight, aircraft, outputs=outputs, terms=terms, config=cfg, confirm=others)
    inputs = [src] + [Path(p) for p in (args.aircraft, args.terms) if p] + confirm_src
    prov = provenance(config=cfg.to_dict(), inputs=[str(p) for p in inputs],
                      seeds={"network": cfg.seed})
    write_report(res, out, force=args.force, provenance=prov)
    effects, gap, notes = res.refit.effects, res.refit.gap, res.refit.notes
    names = [e["name"] for e in effects]
    print(f"{src.name}: " + (f"named {', '.join(names)}" if names else "no effect missing"))
    for e in effects:
        print(f"  {e['sentence']} ({e['estimate']:.4g} +- {e['std_error']:.3g}, "
              f"t = {e['statistic']['t']:.1f}; {e['covariance']}; closes "
              f"{100 * e['gap_reduction']:.1f}% of the {e['coefficient']} gap)")
    sep = res.separation
    if sep is not None and not sep.get("named") and sep.get("run"):
        print(f"  flow separation not named: {sep['reason']}")
    for row in res.cannot_tell_apart():
        if row["kind"] == "alias":
            print(f"  cannot tell apart: {row['sentence']}")
    for k, g in gap.items():
        b, a = (("diverged" if v is None else f"{v:.4g}") for v in (g["before"], g["after"]))
        print(f"  gap {k}: {b} -> {a}")
    for n in notes:
        if n != checks.simulation_note:
            print(f"  note: {n}")
    o = res.oem_report()
    if o is not None:
        print(f"  output-error refit: {o.get('verdict', o['status'])}")
        if o.get("reason"):
            print(f"    {o['reason']}")
        for p in o.get("parameters", []):
            if p["name"] in names:
                oe, ee = p["output_error"], p["equation_error"]
                print(f"    {p['name']}: output error {oe['estimate']:.4g} (CRB {oe['crb']:.2g}; "
                      f"coloured {oe['crb_colored']:.2g}), equation error {ee['estimate']:.4g} "
                      f"(+- {ee['std_error']:.2g})")
        for k, v in (o.get("gap") or {}).items():
            g = gap.get(k, {})
            fmt = lambda x: "diverged" if x is None else f"{x:.4g}"  # noqa: E731
            print(f"    gap {k}: baseline {fmt(g.get('before'))}, named (equation error) "
                  f"{fmt(g.get('after'))}, named (output error) {fmt(v)}")
        if "windows" in o:
            print(f"    {len(o['windows'])} window(s) where its simulation leaves the band of noise "
                  "and parameter bounds" + (": " + ", ".join(
                      f"{w['channel']} {w['t_start']:.1f}-{w['t_end']:.1f} s"
                      for w in o["windows"][:6]) if o["windows"] else ""))
    for row in res.confirmation or []:
        print(f"  {row['status']}: {row['sentence']}")
    print(f"wrote {out}/report.json, report.md, model.json and the figures")
    return 0
