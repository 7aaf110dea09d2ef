"""``aeroderiv eem``: the equation-error method on a flight CSV, printed like the paper's Table 2.

    aeroderiv eem flight.csv [--json out.json] [--colored [--max-lag L]] [--lateral-only]

reads ``flight.csv`` (and its sidecar ``flight.json`` when present: segments, reference
lengths), fits CY, Cl, Cn on (1, beta, p*, r*, da, dr) (Eqs. 1-3) and, when the channels are
there, CD, CL on (1, alpha) and Cm on (1, alpha, q*, de); prints estimate and RSTD (Eq. 25) per
derivative, R^2 per coefficient and the derivatives this flight cannot identify (flags E: the
regressor barely varies, R: RSTD > 50%, C: regressors correlated above 0.9; see
:mod:`aeroderiv_jax.eem`). ``--json`` writes ``{"EEM": {"CY_0": {"avg", "std", "rstd_pct",
"flags"}, ...}, "R2": {coef: value}, "identifiability": {...}, ...}``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from .._errors import AeroderivError
from .._keys import derivative_key

_HELP = "equation-error estimates (least squares, Cramer-Rao bounds, RSTD) from a flight CSV"


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "eem",
        help=_HELP,
        description=_HELP + ". Lateral model of the paper's Eqs. 1-3: CY, Cl, Cn on 1, beta, "
        "p*, r*, da, dr; the longitudinal fits (CD, CL on 1, alpha; Cm on 1, alpha, q*, de) "
        "follow as a sanity check when the CSV has those channels.",
    )
    p.add_argument("csv", metavar="FLIGHT.csv", help="flight CSV (as written by 'aeroderiv data')")
    p.add_argument("--json", metavar="OUT.json", help="also write the table as JSON")
    p.add_argument("--colored", action="store_true",
                   help="standard errors corrected for coloured (autocorrelated) residuals")
    p.add_argument("--max-lag", type=int, metavar="L",
                   help="with --colored: Bartlett-weighted lags up to L (Newey-West); default: "
                   "all lags (Morelli-Klein)")
    p.add_argument("--lateral-only", action="store_true", help="skip the longitudinal fits")
    p.add_argument("--force", action="store_true", help="overwrite an existing --json file")
    p.set_defaults(func=run)


def _format(results, colored: bool) -> list[str]:
    from ..eem import CORRELATION_MAX, FLAG_CODES, RSTD_MAX_PCT, eem_table

    tab = eem_table(results)
    lines = []
    head = f"{'derivative':<12}{'estimate':>11}{'RSTD %':>9}"
    lines.append(head + (f"{'white %':>9}" if colored else "") + "  flags")
    for res in results:
        for i, coef in enumerate(res.outputs):
            for j, prm in enumerate(res.params):
                k = derivative_key(coef, prm)
                row = f"{k:<12}{tab['EEM'][k]['avg']:>11.4f}{tab['EEM'][k]['rstd_pct']:>9.2f}"
                if colored:
                    white = 100 * float(res.std_error_white[i, j]) / abs(float(res.theta[i, j]))
                    row += f"{white:>9.2f}"
                codes = "".join(FLAG_CODES[c] for c in tab["EEM"][k]["flags"])
                lines.append(row + (f"  {codes}" if codes else ""))
    lines.append("R^2: " + ", ".join(f"{c} {v:.4f}" for c, v in tab["R2"].items()))
    flagged = tab["identifiability"]["flagged"]
    if flagged:
        lines.append(
            f"not identifiable on this flight ({len(flagged)} flagged; E: regressor barely varies, "
            f"R: RSTD > {RSTD_MAX_PCT:g}%, C: regressors correlated above {CORRELATION_MAX:g}):"
        )
        for k, msgs in flagged.items():
            lines.append(f"  {k}: " + "; ".join(msgs))
    return lines


def run(args: argparse.Namespace) -> int:
    from .._io import atomic_write_json, provenance, sha256_file
    from ..eem import LONGITUDINAL_MODELS, eem, eem_table
    from ..flight import read_csv

    src = Path(args.csv)
    if args.json and Path(args.json).exists() and not args.force:
        raise AeroderivError(f"{args.json}: exists (use --force to overwrite)")
    if args.max_lag is not None and not args.colored:
        raise AeroderivError("--max-lag needs --colored")
    flight = read_csv(src)
    kw = {"colored": args.colored, "max_lag": args.max_lag}
    results = [eem(flight, **kw)]
    if not args.lateral_only:
        for outs, regs in LONGITUDINAL_MODELS:
            if all(c in flight for c in (*outs, *regs)):
                results.append(eem(flight, outs, regs, **kw))
    lref = flight.meta.get("moment_ref_length")
    if lref is None and isinstance(flight.meta.get("aircraft"), dict):
        lref = flight.meta["aircraft"].get("moment_ref_length")
    ref = f"Cl, Cn on l_ref = {lref:g} m" if lref else "Cl, Cn reference length unknown (no sidecar)"
    bound = "coloured-residual bound" if args.colored else "white-residual bound (Cramer-Rao)"
    print(
        f"EEM (equation error) on {src}: {flight.n_samples} samples, {len(flight.segments)} "
        f"segment(s); {ref}; RSTD = 100 sigma / |estimate|, {bound}"
    )
    lat, lon = results[0], results[1:]
    for line in _format([lat], args.colored):
        print(line)
    if lon:
        print("longitudinal (sanity check):")
        for line in _format(lon, args.colored):
            print(line)
    if args.json:
        table = eem_table(results)
        if args.colored:
            for res in results:
                for i, coef in enumerate(res.outputs):
                    for j, prm in enumerate(res.params):
                        table["EEM"][derivative_key(coef, prm)]["rstd_white_pct"] = (
                            100 * float(res.std_error_white[i, j]) / abs(float(res.theta[i, j]))
                        )
        doc = {
            **table,
            "bound": "colored" if args.colored else "white",
            "max_lag": args.max_lag,
            "moment_ref_length": lref,
            "n_samples": flight.n_samples,
            "segments": list(flight.segments),
            "input": {"path": str(src), "sha256": sha256_file(src)},
            "provenance": provenance(config=vars(args) | {"func": None}, inputs=[src]),
        }
        atomic_write_json(args.json, doc)
        print(f"wrote {args.json}")
    return 0
