"""``aeroderiv data``: flight-test records -> the project CSV of CG channels and coefficients.

    aeroderiv data attas FILE... [--segments ROW,...] -o flight.csv [--data-dir DIR]
    aeroderiv data attas --paper -o flight.csv [--data-dir DIR]
    aeroderiv data raw SENSORS.csv -o flight.csv [--aircraft AIRCRAFT.json] [--biases ...]

``attas`` reads ATTAS records (.mat or .asc, 45 channels); ``raw`` reads a CSV of raw sensor
channels (what ``aeroderiv simulate`` writes, or a user's own instrumentation: alpha_nb, beta_nb,
V_nb, ax_acc, ay_acc, az_acc, p, q, r, phi, theta, da, de, dr, rho, thrust_l, thrust_r; see
docs/csv-format.md). Both run the coefficient chain of the paper's Sec. III
(:func:`aeroderiv_jax.flight.coefficients_from_raw`) and write ``flight.csv`` (t, alpha, beta, V,
p, q, r, phi, theta, da, de, dr, qbar, pstar, qstar, rstar, CX, CY, CZ, CD, CL, Cl, Cm, Cn: at the
CG, SI) and beside it ``flight.json`` (aircraft with its reference lengths, segments,
preprocessing, source files with their SHA-256, provenance; for ``raw`` also the truth and extra
terms of a simulated input).

``twin-otter`` reads a SIDPAC ``.mat`` record (the NASA Twin Otter's, channels checked against
their labels) and writes its CG channels and CZ, Cm; ``hfb320`` writes the longitudinal channels
of the HFB-320 record (``hfb320_1_10.asc``) in the project vocabulary (see docs/csv-format.md).

Options may come before or after the files: each source is its own sub-command, so the files are
the only positional arguments of its parser.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from .._errors import AeroderivError

_HELP = "convert flight-test records to the project CSV (CG channels and coefficients)"

CSV_COLUMNS = (
    "t alpha beta V p q r phi theta da de dr qbar pstar qstar rstar "
    "CX CY CZ CD CL Cl Cm Cn"
).split()

# raw channels the coefficient chain reads (alternatives: da_l + da_r for da, thrust for the pair;
# alpha, beta, V for the noseboom channels when the flow is measured at the CG)
RAW_REQUIRED = ("ax_acc", "ay_acc", "az_acc", "p", "q", "r", "phi", "theta", "de", "dr", "rho")
_BIAS_CHANNELS = ("ax_acc", "ay_acc", "az_acc", "p", "q", "r")

_CHAIN_TEXT = (
    "Biases are removed, alpha, beta and V carried from the noseboom to the CG and smoothed "
    "(Spencer 15-point), accelerations carried from the accelerometer to the CG, angular "
    "accelerations differentiated (8-point formula), thrust removed and moments referred to the "
    "aerodynamic reference point."
)


def _add_common(p) -> None:
    p.add_argument("--aircraft", metavar="AIRCRAFT.json",
                   help="aircraft description (default: the ATTAS preset, Cl/Cn on 10.75 m; for "
                   "'raw' the sidecar's aircraft when it has one)")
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


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "data",
        help=_HELP,
        description=_HELP + ". " + _CHAIN_TEXT + " Sources: attas (the ATTAS records of the "
        "flight-data supplement of Jategaonkar's Flight Vehicle System Identification, AIAA) and "
        "raw (a CSV of raw sensor channels, e.g. from 'aeroderiv simulate').",
    )
    sources = p.add_subparsers(dest="source", metavar="SOURCE", required=True)

    a = sources.add_parser(
        "attas", help="45-channel ATTAS records (.mat or .asc)",
        description="ATTAS records (.mat or .asc, 45 channels) -> the project CSV. " + _CHAIN_TEXT,
    )
    a.add_argument("files", nargs="*", metavar="FILE",
                   help="records in order (.mat or .asc); a bare name is also looked up in "
                   "--data-dir / $AERODERIV_ATTAS_DIR")
    a.add_argument("--paper", action="store_true",
                   help="the paper's record: fAttasElv1.mat fAttasAil1.mat fAttasRud1.mat")
    a.add_argument("--data-dir", metavar="DIR",
                   help="directory of the ATTAS records (default $AERODERIV_ATTAS_DIR)")
    a.add_argument("--segments", metavar="ROW,...", default="",
                   help="1-based rows (counted through all files) where a manoeuvre starts "
                   "without a jump in time, e.g. 752 for fAttasAilRud1.asc")
    a.add_argument("--kind", choices=("raw", "corrected"),
                   help="raw: biased, flow at the noseboom (Elv/Ail/Rud); corrected: bias-free, "
                   "flow at the CG (fAttas_qst*); default: from the file name")
    _add_common(a)
    a.set_defaults(func=run)

    r = sources.add_parser(
        "raw", help="a CSV of raw sensor channels (e.g. from 'aeroderiv simulate')",
        description="A CSV of raw sensor channels (t, alpha_nb, beta_nb, V_nb, ax_acc, ay_acc, "
        "az_acc, p, q, r, phi, theta, da or da_l and da_r, de, dr, rho, thrust_l and thrust_r or "
        "thrust; SI units; a flight.json sidecar beside it is read) -> the project CSV. "
        + _CHAIN_TEXT,
    )
    r.add_argument("file", metavar="SENSORS.csv", help="CSV of raw sensor channels")
    r.add_argument("--flow-at", choices=("noseboom", "cg"),
                   help="where alpha, beta, V were measured: noseboom (alpha_nb, beta_nb, V_nb; "
                   "carried to the CG) or cg (alpha, beta, V used as they are); default: the "
                   "sidecar's flow_at, else noseboom when the CSV has alpha_nb, else cg")
    r.add_argument("--biases", default="auto", metavar="auto|none|attas|BIASES.json",
                   help="sensor biases to remove from ax_acc, ay_acc, az_acc, p, q, r (SI): 'auto' "
                   "(default: the sidecar's biases, else none), 'none', 'attas' (those of the "
                   "ATTAS Elv1/Ail1/Rud1 records) or a JSON object {channel: bias}")
    _add_common(r)
    r.set_defaults(func=run_raw)
    _register_twin_otter_hfb320(sources)
    _register_unstable(sources)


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
        if not p.exists() and base is not None and (Path(base) / p).is_file():
            p = Path(base) / p
        if p.is_dir():
            raise AeroderivError(f"{f}: is a directory (expected a .mat or .asc record)")
        if not p.is_file():
            raise AeroderivError(f"{f}: file not found" + ("" if base else " (no --data-dir given)"))
        if p.suffix.lower() == ".csv":
            raise AeroderivError(
                f"{f}: a CSV is not an ATTAS record; for a CSV of raw sensor channels use "
                f"'aeroderiv data raw {f} -o FLIGHT.csv'"
            )
        out.append(p)
    return out


def _check_output(out: Path, force: bool) -> Path:
    from ..flight import sidecar_path

    if out.suffix.lower() != ".csv":
        raise AeroderivError(f"{out}: output must be a .csv file")
    side = sidecar_path(out)
    for p in (out, side):
        if p.is_dir():
            raise AeroderivError(f"{p}: is a directory")
        if p.exists() and not force:
            raise AeroderivError(f"{p}: exists (use --force to overwrite)")
    return side


def _chain(args, raw, aircraft, **kw):
    from ..flight import coefficients_from_raw

    return coefficients_from_raw(
        raw, aircraft, smoother=args.smoother, savgol_window=args.savgol_window,
        savgol_order=args.savgol_order, chain=args.chain, **kw,
    )


def _report(out: Path, side: Path, fd, aircraft) -> None:
    lref = fd.meta["moment_ref_length"]
    print(
        f"wrote {out} ({fd.n_samples} samples, {len(fd.segments)} segments starting at rows "
        f"{', '.join(str(s + 1) for s in fd.segments)}; Cl, Cn on {lref:g} m, p*, r* on the span "
        f"{aircraft.span:g} m) and {side}"
    )


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from .._io import provenance
    from ..aircraft import ATTAS, load_aircraft
    from ..flight import PAPER_FILES, attas_dir, read_attas
    from ..flight import write_csv, write_sidecar

    out = Path(args.output)
    side = _check_output(out, args.force)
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
    fd = _chain(args, raw, aircraft)
    columns = CSV_COLUMNS
    if "mach" in raw and "mach" not in fd:  # the recorded Mach number (air data: no CG transfer)
        fd = fd.with_channels(mach=np.asarray(raw["mach"], float))
        columns = CSV_COLUMNS + ["mach"]
    write_csv(out, fd, columns=columns)
    config = {
        "source": args.source,
        "segments_rows": _parse_rows(args.segments),
        "kind": raw.meta["kind"],
        "smoother": args.smoother,
        "chain": args.chain,
        "aircraft": args.aircraft or "ATTAS preset",
    }
    write_sidecar(out, fd, extra={"columns": columns, "provenance": provenance(config=config, inputs=files)})
    _report(out, side, fd, aircraft)
    return 0


def _biases(spec: str, raw) -> tuple[dict, str]:
    from .._io import read_json
    from ..flight import ATTAS_BIASES

    if spec == "none":
        return {}, "none"
    if spec == "attas":
        return dict(ATTAS_BIASES), "the ATTAS records'"
    if spec == "auto":
        b = raw.meta.get("biases")
        if isinstance(b, dict) and b:
            return b, "the sidecar's"
        return {}, "none (the sidecar lists none)" if "biases" in raw.meta else "none (no sidecar biases)"
    b = read_json(spec, "biases")
    if not isinstance(b, dict):
        raise AeroderivError(f"{spec}: biases must be a JSON object {{channel: bias}}")
    return b, spec


def run_raw(args: argparse.Namespace) -> int:
    import numbers

    from .._io import provenance, sha256_file
    from ..aircraft import ATTAS, Aircraft, load_aircraft
    from ..flight import read_csv, write_csv, write_sidecar

    src = args.file
    out = Path(args.output)
    side = _check_output(out, args.force)
    if Path(src).is_dir():
        raise AeroderivError(f"{src}: is a directory (expected a CSV file of raw sensor channels)")
    if Path(src).suffix.lower() != ".csv":
        raise AeroderivError(f"{src}: expected a .csv file of raw sensor channels "
                             "(ATTAS .mat/.asc records go through 'aeroderiv data attas')")
    if Path(src).resolve() == out.resolve():
        raise AeroderivError(f"{out}: the output would overwrite the input")
    raw = read_csv(src)
    flow_at = args.flow_at or raw.meta.get("flow_at") or ("noseboom" if "alpha_nb" in raw else "cg")
    flow = ("alpha_nb", "beta_nb", "V_nb") if flow_at == "noseboom" else ("alpha", "beta", "V")
    need = list(RAW_REQUIRED) + list(flow)
    if "da" not in raw:
        need += ["da_l", "da_r"]
    if not ("thrust" in raw or ("thrust_l" in raw and "thrust_r" in raw)):
        need += ["thrust_l", "thrust_r"]
    missing = [c for c in need if c not in raw]
    if missing:
        raise AeroderivError(
            f"{src}: missing raw channel(s) {', '.join(missing)} for the coefficient chain "
            f"(flow at the {flow_at}; see docs/csv-format.md)"
        )
    biases, bias_from = _biases(args.biases, raw)
    for c, v in biases.items():
        if isinstance(v, bool) or not isinstance(v, numbers.Real):
            raise AeroderivError(f"biases: {c!r} must be a number, got {v!r}")
    dropped = sorted(set(biases) - set(_BIAS_CHANNELS))
    biases = {c: float(v) for c, v in biases.items() if c in _BIAS_CHANNELS}
    if args.aircraft:
        aircraft, ac_from = load_aircraft(args.aircraft), args.aircraft
    elif isinstance(raw.meta.get("aircraft"), dict):
        aircraft = Aircraft.from_dict(dict(raw.meta["aircraft"]), source=f"{src} sidecar 'aircraft'")
        ac_from = "the sidecar"
    else:
        aircraft, ac_from = ATTAS, "ATTAS preset"
    fd = _chain(args, raw, aircraft, biases=biases, flow_at=flow_at)
    fd.meta["sources"] = [{"path": str(src), "sha256": sha256_file(src)}]
    for k in ("truth", "extra_terms"):  # a simulated input's known answer travels on
        if raw.meta.get(k):
            fd.meta[k] = raw.meta[k]
    write_csv(out, fd, columns=CSV_COLUMNS)
    config = {
        "source": "raw",
        "flow_at": flow_at,
        "biases": biases,
        "biases_from": bias_from,
        "smoother": args.smoother,
        "chain": args.chain,
        "aircraft": ac_from,
    }
    inputs = [Path(src)] + ([Path(raw.meta["sidecar"])] if raw.meta.get("sidecar") else [])
    write_sidecar(out, fd, extra={"columns": CSV_COLUMNS, "provenance": provenance(config=config, inputs=inputs)})
    _report(out, side, fd, aircraft)
    notes = [f"aircraft: {ac_from}", f"flow at the {flow_at}", f"biases: {bias_from}"]
    if dropped:
        notes.append(f"biases not removed (no such step in the chain): {', '.join(dropped)}")
    print("; ".join(notes))
    return 0


# --- twin-otter (SIDPAC .mat) and hfb320 (FVSysID .asc): records converted as they are -------------

TWIN_OTTER_COLUMNS = "t alpha beta V p q r phi theta de qbar qstar ax ay az qdot CZ Cm".split()
HFB320_COLUMNS = "t alpha V q theta de qbar thrust ax az qdot".split()


def _register_twin_otter_hfb320(sources) -> None:
    t = sources.add_parser(
        "twin-otter", help="a SIDPAC .mat record (NASA Twin Otter, e.g. totter_lon_020213f1_018.mat)",
        description="A SIDPAC .mat flight record (fdata + varlab; every column read is checked "
        "against its label) -> the project CSV: " + " ".join(TWIN_OTTER_COLUMNS) + " (SI), with "
        "CZ = g m az / (qbar S) and Cm = [Iyy qdot + Ixz (p^2 - r^2) + (Ixx - Izz) p r] / (qbar S "
        "cbar) per sample, qbar and q* = q cbar / (2V) as stored; the sidecar holds the aircraft "
        "(mass, inertia, S, span, cbar) and the regressors' trim values (regressor_origin: initial "
        "values smoothed at 1 Hz, which 'aeroderiv eem' removes from the regressors, as SIDPAC does).",
    )
    t.add_argument("file", metavar="RECORD.mat", help="SIDPAC .mat record; a bare name is also "
                   "looked up in --data-dir")
    t.add_argument("--data-dir", metavar="DIR", help="directory of the record")
    t.add_argument("-o", "--output", required=True, metavar="FLIGHT.csv",
                   help="output CSV; the sidecar goes to the same name with .json")
    t.add_argument("--force", action="store_true", help="overwrite existing output files")
    t.set_defaults(func=run_twin_otter)

    h = sources.add_parser(
        "hfb320", help="the HFB-320 longitudinal record (hfb320_1_10.asc, 20 channels, SI)",
        description="The HFB-320 record of the FVSysID flight-data supplement (20 channels, SI "
        "already, dt 0.1 s) -> the project CSV of its longitudinal channels: "
        + " ".join(HFB320_COLUMNS) + " (flow at the CG; no coefficients: the record is the "
        "output-error example, 'aeroderiv oem --model hfb320_longitudinal').",
    )
    h.add_argument("file", metavar="RECORD.asc", help="hfb320_1_10.asc; a bare name is also looked "
                   "up in --data-dir / $AERODERIV_ATTAS_DIR")
    h.add_argument("--data-dir", metavar="DIR",
                   help="directory of the record (default $AERODERIV_ATTAS_DIR)")
    h.add_argument("-o", "--output", required=True, metavar="FLIGHT.csv",
                   help="output CSV; the sidecar goes to the same name with .json")
    h.add_argument("--force", action="store_true", help="overwrite existing output files")
    h.set_defaults(func=run_hfb320)


def _record_path(f: str, data_dir: str | None, env: str | None = None) -> Path:
    import os

    base = data_dir or (os.environ.get(env) if env else None)
    p = Path(f)
    if not p.exists() and base is not None and (Path(base) / p).is_file():
        p = Path(base) / p
    if p.is_dir():
        raise AeroderivError(f"{f}: is a directory (expected a record file)")
    if not p.is_file():
        raise AeroderivError(f"{f}: file not found" + ("" if base else " (no --data-dir given)"))
    return p


def _write_converted(args, src: Path, out: Path, fd, columns, config) -> Path:
    from .._io import provenance
    from ..flight import write_csv, write_sidecar
    from ..flight._csv import check_angles

    side = _check_output(out, args.force)
    for p in (out, side):
        if p.exists() and p.resolve() == src.resolve():
            raise AeroderivError(f"{p}: the output would overwrite the input")
    missing = [c for c in columns if c not in fd]
    if missing:
        raise AeroderivError(f"{src}: missing channel(s) {', '.join(missing)}")
    check_angles(fd, str(src))
    write_csv(out, fd, columns=columns)
    write_sidecar(out, fd, extra={"columns": list(columns),
                                  "provenance": provenance(config=config, inputs=[src])})
    return side


def run_twin_otter(args: argparse.Namespace) -> int:
    from ..flight import read_sidpac

    out = Path(args.output)
    _check_output(out, args.force)  # before reading: a clash is reported first
    src = _record_path(args.file, args.data_dir)
    fd = read_sidpac(src)
    side = _write_converted(args, src, out, fd, TWIN_OTTER_COLUMNS,
                            {"source": "twin-otter", "layout": "SIDPAC fdata/varlab"})
    ac = fd.meta["aircraft"]
    print(f"wrote {out} ({fd.n_samples} samples, dt {fd.dt:g} s; CZ, Cm on S = {ac['S']:.6g} m^2, "
          f"cbar = {ac['cbar']:.6g} m; mass {ac['mass']:.6g} kg) and {side} (aircraft, "
          f"regressor_origin: trim values smoothed at 1 Hz)")
    return 0


def run_hfb320(args: argparse.Namespace) -> int:
    from ..flight import FlightData, read_hfb320

    out = Path(args.output)
    _check_output(out, args.force)
    src = _record_path(args.file, args.data_dir, "AERODERIV_ATTAS_DIR")
    if src.suffix.lower() == ".csv":
        raise AeroderivError(f"{args.file}: a CSV is not an HFB-320 record (hfb320_1_10.asc, 20 "
                             "whitespace-separated channels)")
    raw = read_hfb320(src)
    ch = {("qdot" if k == "qdot_meas" else k): v for k, v in raw.channels.items()}
    fd = FlightData(raw.t, ch, raw.segments, dict(raw.meta), name=raw.name)
    side = _write_converted(args, src, out, fd, HFB320_COLUMNS, {"source": "hfb320"})
    print(f"wrote {out} ({fd.n_samples} samples, dt {fd.dt:g} s; longitudinal channels "
          f"{', '.join(HFB320_COLUMNS[1:])}, SI) and {side}")
    return 0


# --- unstable (FVSysID's simulated unstable aircraft, unStabAC_sim.asc) ---------------------------

UNSTABLE_COLUMNS = ("t", "dplt", "w", "q", "de", "az")


def _register_unstable(sources) -> None:
    u = sources.add_parser(
        "unstable", help="FVSysID's simulated unstable aircraft (unStabAC_sim.asc, 6 columns, SI)",
        description="unStabAC_sim.asc (t s, pilot command DPlt rad, w m/s, q rad/s, de rad, "
        "az m/s^2) -> a CSV with columns t,dplt,w,q,de,az (SI), for 'aeroderiv oem --model "
        "unstable_short_period'.",
    )
    u.add_argument("file", metavar="RECORD.asc", help="unStabAC_sim.asc")
    u.add_argument("-o", "--output", required=True, metavar="OUT.csv", help="output CSV")
    u.add_argument("--force", action="store_true", help="overwrite an existing output file")
    u.set_defaults(func=run_unstable)


def run_unstable(args: argparse.Namespace) -> int:
    import numpy as np

    from ..oem import read_unstable

    src, out = Path(args.file), Path(args.output)
    if not src.is_file():
        raise AeroderivError(f"{src}: " + ("is a directory" if src.is_dir() else "file not found"))
    if out.suffix.lower() != ".csv":
        raise AeroderivError(f"{out}: output must be a .csv file")
    if out.exists() and not args.force:
        raise AeroderivError(f"{out}: exists (use --force to overwrite)")
    if out.resolve() == src.resolve():
        raise AeroderivError(f"{out}: the output would overwrite the input")
    ch = read_unstable(src)
    table = np.column_stack([ch[c] for c in UNSTABLE_COLUMNS])
    tmp = out.with_name(out.name + ".tmp")
    np.savetxt(tmp, table, delimiter=",", header=",".join(UNSTABLE_COLUMNS), comments="",
               fmt="%.10g")
    tmp.replace(out)
    print(f"wrote {out} ({table.shape[0]} samples, dt {float(np.median(np.diff(ch['t']))):g} s; "
          f"columns {','.join(UNSTABLE_COLUMNS)})")
    return 0
