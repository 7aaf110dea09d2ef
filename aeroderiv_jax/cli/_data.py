"""``aeroderiv data``: flight-test records -> the project CSV of CG channels and coefficients.

    aeroderiv data attas FILE... [--segments ROW,...] -o flight.csv [--data-dir DIR]
    aeroderiv data attas --paper -o flight.csv [--data-dir DIR]

reads ATTAS records (.mat or .asc, 45 channels), runs the coefficient chain of the paper's
Sec. III and writes ``flight.csv`` (t, alpha, beta, V, p, q, r, phi, theta, da, de, dr, qbar,
pstar, qstar, rstar, CX, CY, CZ, CD, CL, Cl, Cm, Cn: at the CG, SI) and beside it
``flight.json`` (aircraft with its reference lengths, segments, preprocessing, source files
with their SHA-256, provenance).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from .._errors import AeroderivError

_HELP = "convert ATTAS flight-test records to the project CSV (CG channels and coefficients)"

CSV_COLUMNS = (
    "t alpha beta V p q r phi theta da de dr qbar pstar qstar rstar "
    "CX CY CZ CD CL Cl Cm Cn"
).split()


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "data",
        help=_HELP,
        description=_HELP + ". Biases are removed, alpha, beta and V carried from the noseboom "
        "to the CG and smoothed (Spencer 15-point), accelerations carried from the accelerometer "
        "to the CG, angular accelerations differentiated (8-point formula), thrust removed and "
        "moments referred to the aerodynamic reference point. The records come with the "
        "flight-data supplement of Jategaonkar's Flight Vehicle System Identification (AIAA).",
    )
    p.add_argument("source", choices=("attas",), help="record layout (attas: 45-channel ATTAS)")
    p.add_argument("files", nargs="*", metavar="FILE",
                   help="records in order (.mat or .asc); a bare name is also looked up in "
                   "--data-dir / $AERODERIV_ATTAS_DIR")
    p.add_argument("--paper", action="store_true",
                   help="the paper's record: fAttasElv1.mat fAttasAil1.mat fAttasRud1.mat")
    p.add_argument("--data-dir", metavar="DIR",
                   help="directory of the ATTAS records (default $AERODERIV_ATTAS_DIR)")
    p.add_argument("--segments", metavar="ROW,...", default="",
                   help="1-based rows (counted through all files) where a manoeuvre starts "
                   "without a jump in time, e.g. 752 for fAttasAilRud1.asc")
    p.add_argument("--kind", choices=("raw", "corrected"),
                   help="raw: biased, flow at the noseboom (Elv/Ail/Rud); corrected: bias-free, "
                   "flow at the CG (fAttas_qst*); default: from the file name")
    p.add_argument("--aircraft", metavar="AIRCRAFT.json",
                   help="aircraft description (default: the ATTAS preset, Cl/Cn on 10.75 m)")
    p.add_argument("--smoother", choices=("spencer", "savgol"), default="spencer",
                   help="smoothing and differentiation (default spencer: the paper's)")
    p.add_argument("--chain", choices=("paper", "matched"), default="paper",
                   help="preprocessing chain: the paper's (default; smoothed angular accelerations, "
                   "unsmoothed rates and controls) or matched (every signal smoothed alike)")
    p.add_argument("--savgol-window", type=int, default=15, help="Savitzky-Golay window (default 15)")
    p.add_argument("--savgol-order", type=int, default=3, help="Savitzky-Golay order (default 3)")
    p.add_argument("-o", "--output", required=True, metavar="FLIGHT.csv",
                   help="output CSV; the sidecar goes to the same name with .json")
    p.add_argument("--force", action="store_true", help="overwrite existing output files")
    p.set_defaults(func=run)


def _parse_rows(text: str) -> list[int]:
    rows = []
    for part in (s.strip() for s in text.split(",")):
        if not part:
            continue
        try:
            rows.append(int(part))
        except ValueError:
            raise AeroderivError(f"--segments: {part!r} is not a row number") from None
    return rows


def _resolve(files: list[str], data_dir: str | None) -> list[Path]:
    import os

    base = data_dir or os.environ.get("AERODERIV_ATTAS_DIR")
    out = []
    for f in files:
        p = Path(f)
        if not p.is_file() and base is not None and (Path(base) / p).is_file():
            p = Path(base) / p
        if not p.is_file():
            raise AeroderivError(f"{f}: file not found" + ("" if base else " (no --data-dir given)"))
        out.append(p)
    return out


def run(args: argparse.Namespace) -> int:
    from .._io import provenance
    from ..aircraft import ATTAS, load_aircraft
    from ..flight import PAPER_FILES, attas_dir, coefficients_from_raw, read_attas, sidecar_path
    from ..flight import write_csv, write_sidecar

    out = Path(args.output)
    if out.suffix.lower() != ".csv":
        raise AeroderivError(f"{out}: output must be a .csv file")
    side = sidecar_path(out)
    for p in (out, side):
        if p.exists() and not args.force:
            raise AeroderivError(f"{p}: exists (use --force to overwrite)")
    if args.paper:
        if args.files:
            raise AeroderivError("give either --paper or FILE..., not both")
        d = attas_dir(args.data_dir)
        files = [d / f for f in PAPER_FILES]
    elif not args.files:
        raise AeroderivError("no records given (FILE... or --paper)")
    else:
        files = _resolve(args.files, args.data_dir)
    aircraft = load_aircraft(args.aircraft) if args.aircraft else ATTAS
    raw = read_attas(files, segments=_parse_rows(args.segments), kind=args.kind)
    fd = coefficients_from_raw(
        raw, aircraft, smoother=args.smoother, savgol_window=args.savgol_window,
        savgol_order=args.savgol_order, chain=args.chain,
    )
    write_csv(out, fd, columns=CSV_COLUMNS)
    config = {
        "source": args.source,
        "segments_rows": _parse_rows(args.segments),
        "kind": raw.meta["kind"],
        "smoother": args.smoother,
        "chain": args.chain,
        "aircraft": args.aircraft or "ATTAS preset",
    }
    write_sidecar(out, fd, extra={"columns": CSV_COLUMNS, "provenance": provenance(config=config, inputs=files)})
    lref = fd.meta["moment_ref_length"]
    print(
        f"wrote {out} ({fd.n_samples} samples, {len(fd.segments)} segments starting at rows "
        f"{', '.join(str(s + 1) for s in fd.segments)}; Cl, Cn on {lref:g} m, p*, r* on the span "
        f"{aircraft.span:g} m) and {side}"
    )
    return 0
