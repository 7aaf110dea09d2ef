"""``aeroderiv simulate``: a simulated flight test with a known truth, written as the project CSV.

    aeroderiv simulate -o flight.csv [--seed N] [--noise attas|none|NOISE.json]
        [--noise-scale X] [--extra-terms TERMS.json] [--manoeuvres elv,ail,rud|stall] [--force]

writes ``flight.csv`` (true CG channels, raw sensor channels, ``<name>_true``) and the sidecar
``flight.json`` (segments, aircraft, truth derivatives, extra terms, biases, trim, provenance).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from .._errors import AeroderivError

_HELP = "simulate the paper's flight-test manoeuvres with the ATTAS twin (known truth) to CSV"


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "simulate",
        help=_HELP,
        description=_HELP + ". Each manoeuvre is flown from trim; the CSV holds the true CG "
        "channels (alpha, beta, V, ..., CX ... Cn), the measured sensor signals (alpha_nb, "
        "beta_nb, "
        "V_nb, ax_acc, ay_acc, az_acc, p, q, r, thrust_l, thrust_r, phi, theta, psi, da, de, dr) "
        "and the truth of each measured channel as <name>_true; the JSON sidecar beside it holds "
        "segments, aircraft, the truth derivatives, extra terms, biases, trim and provenance.",
    )
    p.add_argument("-o", "--output", required=True, metavar="FLIGHT.csv",
                   help="output CSV; the sidecar goes to the same name with .json")
    p.add_argument("--seed", type=int, default=0, help="seed of the sensor noise (default 0)")
    p.add_argument("--noise", default="attas", metavar="attas|none|NOISE.json",
                   help="sensor noise: 'attas' (levels measured on the ATTAS records, default), "
                   "'none', or a JSON file {\"std\": {...}, \"tau\": {...}, \"bias\": {...}, "
                   "\"bias_std\": {...}} over the measured channels, SI units")
    p.add_argument("--noise-scale", type=float, default=1.0, metavar="X",
                   help="multiply noise std and biases by X (default 1)")
    p.add_argument("--extra-terms", metavar="TERMS.json",
                   help="hidden aerodynamic terms to add: a JSON list of {\"coefficient\": \"Cl\", "
                   "\"kind\": \"term\"|\"break\", \"factors\": {\"beta\": 1, \"alpha\": 1}, "
                   "[\"knot\": {\"da\": 0.05},] \"value\": 0.5}, or a Kirchhoff flow separation "
                   "{\"coefficient\": \"CL\"|\"Cm\"|\"CD\", \"kind\": \"separation\", \"value\": A, "
                   "\"parameters\": {\"alpha_star\": rad, \"a1\": 1/rad, \"tau2\": s, \"tau1\": s}} "
                   "(entries with equal parameters share one separation state)")
    p.add_argument("--manoeuvres", default="elv,ail,rud", metavar="LIST",
                   help="comma-separated manoeuvres among elv (3-2-1-1 elevator, 25 s), "
                   "ail (bank-to-bank, 30 s), rud (rudder doublet, 30 s), stall (quasi-steady "
                   "stall approach, 65 s: fly it from --V 90); default elv,ail,rud")
    p.add_argument("--aircraft", metavar="AIRCRAFT.json",
                   help="aircraft description (default: the ATTAS preset)")
    p.add_argument("--V", type=float, default=None,
                   help="trim airspeed, m/s (default 130.5; 90 when the only manoeuvre is stall)")
    p.add_argument("--rho", type=float, default=0.730, help="air density, kg/m^3 (default 0.730)")
    p.add_argument("--lateral-trim", choices=("bank", "sideslip"), default="bank",
                   help="free lateral trim variable: bank angle at zero sideslip (default) or "
                   "sideslip at wings level")
    p.add_argument("--substeps", type=int, default=2,
                   help="RK4 steps per 0.04 s sample interval (default 2)")
    p.add_argument("--force", action="store_true", help="overwrite existing output files")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from .._io import provenance, read_json
    from ..aircraft import ATTAS, load_aircraft
    from ..flight import sidecar_path, write_csv, write_sidecar
    from ..sim import ATTAS_NOISE, NoiseSpec, manoeuvres_by_name, parse_extra_terms, simulate_flight

    out = Path(args.output)
    side = sidecar_path(out)
    if out.suffix.lower() != ".csv":
        raise AeroderivError(f"{out}: output must be a .csv file")
    for p in (out, side):
        if p.exists() and not args.force:
            raise AeroderivError(f"{p}: exists (use --force to overwrite)")
        if p.is_dir():
            raise AeroderivError(f"{p}: is a directory")
    if args.seed < 0:
        raise AeroderivError(f"--seed must be >= 0, got {args.seed}")
    if args.substeps < 1:
        raise AeroderivError(f"--substeps must be >= 1, got {args.substeps}")

    inputs = []
    if args.noise == "attas":
        noise = ATTAS_NOISE
    elif args.noise == "none":
        noise = NoiseSpec()
    else:
        npath = Path(args.noise)
        noise = NoiseSpec.from_dict(read_json(npath, "noise"), source=str(npath))
        inputs.append(npath)
    noise = noise.scaled(args.noise_scale)

    terms = ()
    if args.extra_terms:
        tpath = Path(args.extra_terms)
        terms = parse_extra_terms(read_json(tpath, "extra-terms"), source=str(tpath))
        inputs.append(tpath)

    aircraft = ATTAS
    if args.aircraft:
        aircraft = load_aircraft(args.aircraft)
        inputs.append(Path(args.aircraft))

    names = [n.strip() for n in args.manoeuvres.split(",") if n.strip()]
    manoeuvres = manoeuvres_by_name(names)
    if args.V is None:
        args.V = 90.0 if names == ["stall"] else 130.5

    flight = simulate_flight(aircraft, None, manoeuvres, noise, args.seed, terms, V=args.V,
                             rho=args.rho, lateral_trim=args.lateral_trim,
                             substeps=args.substeps, name=out.stem)
    config = {k: getattr(args, k) for k in ("seed", "noise", "noise_scale", "extra_terms",
                                             "manoeuvres", "aircraft", "V", "rho",
                                             "lateral_trim", "substeps")}
    write_csv(out, flight)
    write_sidecar(out, flight, extra={"provenance": provenance(config=config, inputs=inputs,
                                                               seeds=[args.seed])})
    segs = ", ".join(f"{m.name} at {m.t[0]:g} s" for m in manoeuvres)
    print(f"wrote {out} ({flight.n_samples} samples, {len(flight.channels) + 1} columns; {segs}) "
          f"and {side}")
    return 0
