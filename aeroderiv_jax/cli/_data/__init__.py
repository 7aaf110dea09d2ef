"""``aeroderiv data``: flight-test records -> the project CSV of CG channels and coefficients.

    aeroderiv data attas FILE... [--segments ROW,...] -o flight.csv [--data-dir DIR]
    aeroderiv data attas --paper -o flight.csv [--data-dir DIR]
    aeroderiv data raw SENSORS.csv -o flight.csv [--aircraft AIRCRAFT.json] [--biases ...]

``attas`` reads ATTAS records (.mat or .asc, 45 channels); ``raw`` reads a CSV of raw sensor
channels (what ``aeroderiv simulate`` writes, or a user's own instrumentation: alpha_nb, beta_nb,
V_nb, ax_acc, ay_acc, az_acc, p, q, r, phi, theta, da, de, dr, rho, thrust_l, thrust_r; see
docs/csv-format.md). Both run the coefficient chain of the paper's Sec. III
(:func:`aeroderiv_jax.flight.coefficients_from_raw`) and write ``flight.csv`` (t, alpha, beta, V,
p, q, r, phi, theta, da, de, dr, qbar, pstar, qstar, rstar, ax, ay, az, ay_acc, CX, CY, CZ, CD, CL, Cl, Cm, Cn: at the
CG, SI, but for ay_acc: the accelerometer's lateral signal less its bias) and beside it ``flight.json`` (aircraft with its reference lengths, segments,
preprocessing, source files with their SHA-256, provenance; for ``raw`` also the truth and extra
terms of a simulated input).

``twin-otter`` reads a SIDPAC ``.mat`` record (the NASA Twin Otter's, channels checked against
their labels) and writes its CG channels and CZ, Cm; ``hfb320`` writes the longitudinal channels
of the HFB-320 record (``hfb320_1_10.asc``) in the project vocabulary (see docs/csv-format.md).

Options may come before or after the files: each source is its own sub-command, so the files are
the only positional arguments of its parser.

This module holds the parsers; the conversions are :mod:`._chain` (attas and raw, through the
coefficient chain), :mod:`._records` (twin-otter, hfb320, unstable: records converted as they
are) and :mod:`._paths` (where the records are found and the checks of the output files).
"""

from __future__ import annotations

from ._chain import run, run_raw
from ._records import HFB320_COLUMNS, TWIN_OTTER_COLUMNS, run_hfb320, run_twin_otter, run_unstable

_HELP = "convert flight-test records to the project CSV (CG channels and coefficients)"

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
