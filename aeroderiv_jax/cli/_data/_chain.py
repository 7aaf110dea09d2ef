"""``aeroderiv data attas`` and ``aeroderiv data raw``: records through the coefficient chain of
the paper's Sec. III (:func:`aeroderiv_jax.flight.coefficients_from_raw`) to the project CSV of CG
channels and coefficients, and its sidecar.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from ..._errors import AeroderivError
from ._paths import _check_output, _resolve

CSV_COLUMNS = (
    "t alpha beta V p q r phi theta da de dr qbar pstar qstar rstar ax ay az ay_acc "
    "CX CY CZ CD CL Cl Cm Cn"
).split()
# ax, ay, az (specific force at the CG) and ay_acc (the accelerometer's lateral signal where it
# sits, biases removed): what aeroderiv oem --model lateral_6dof reads (--ay cg or sensor)

# raw channels the coefficient chain reads (alternatives: da_l + da_r for da, thrust for the pair;
# alpha, beta, V for the noseboom channels when the flow is measured at the CG)
RAW_REQUIRED = ("ax_acc", "ay_acc", "az_acc", "p", "q", "r", "phi", "theta", "de", "dr", "rho")
_BIAS_CHANNELS = ("ax_acc", "ay_acc", "az_acc", "p", "q", "r")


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


def _chain(args, raw, aircraft, **kw):
    """The coefficient chain's flight (with ay_acc, the accelerometer's lateral signal less its
    bias, for lateral_6dof's ay at the sensor)."""
    from ...flight import coefficients_from_raw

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

    from ..._io import provenance
    from ...aircraft import ATTAS, load_aircraft
    from ...flight import PAPER_FILES, attas_dir, read_attas
    from ...flight import write_csv, write_sidecar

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
    from ..._io import read_json
    from ...flight import ATTAS_BIASES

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

    from ..._io import provenance, sha256_file
    from ...aircraft import ATTAS, Aircraft, load_aircraft
    from ...flight import read_csv, write_csv, write_sidecar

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
