"""``aeroderiv eem``: the equation-error method on a flight CSV, printed like the paper's Table 2.

    aeroderiv eem flight.csv [--json out.json] [--colored [morelli|newey-west] [--max-lag L]]
                             [--lateral-only | --outputs CZ,Cm --inputs alpha,qstar,de]
                             [--origin auto|zero]

reads ``flight.csv`` (and its sidecar ``flight.json`` when present: segments, reference
lengths), fits CY, Cl, Cn on (1, beta, p*, r*, da, dr) (Eqs. 1-3) and, when the channels are
there, CD, CL on (1, alpha) and Cm on (1, alpha, q*, de) (or, with ``--outputs``/``--inputs``,
the given outputs on 1 and the given channels); prints estimate and RSTD (Eq. 25) per
derivative, R^2 per coefficient and the derivatives this flight cannot identify (flags E: the
regressor barely varies, R: RSTD > 50%, C: regressors correlated above 0.9; see
:mod:`aeroderiv_jax.eem`). ``--json`` writes ``{"EEM": {"CY_0": {"avg", "std", "rstd_pct",
"flags"}, ...}, "R2": {coef: value}, "identifiability": {...}, ...}``.

Bounds: white (Cramer-Rao, default) or corrected for coloured residuals by a named estimator
(:mod:`aeroderiv_jax._colored`): ``--colored morelli`` (every lag of the biased residual
autocorrelation, no window: Morelli & Klein, SIDPAC's ``r_colores``) or ``--colored newey-west
--max-lag L`` (Bartlett window to lag L). A bare ``--colored`` keeps its old meaning: morelli, or
newey-west when ``--max-lag`` is given. The JSON's ``std`` is the bound asked for and ``std_white``
the white one beside it. ``--origin auto`` (default) subtracts the sidecar's
``regressor_origin`` (trim values, e.g. those ``aeroderiv data twin-otter`` writes) from the
regressors, so the constant terms are the coefficients at trim; ``--origin zero`` does not.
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
    # nargs="?" so that "--colored FLIGHT.csv" (the old spelling) still reads the file: run()
    # takes a value of --colored that is no estimator's name for the CSV when none was given
    p.add_argument("csv", metavar="FLIGHT.csv", nargs="?",
                   help="flight CSV (as written by 'aeroderiv data')")
    p.add_argument("--json", metavar="OUT.json", help="also write the table as JSON")
    add_colored_arguments(p)
    p.add_argument("--outputs", metavar="C,...",
                   help="fit these outputs (e.g. CZ,Cm) on 1 and --inputs instead of the default "
                   "lateral and longitudinal models")
    p.add_argument("--inputs", metavar="X,...", help="regressors for --outputs (e.g. alpha,qstar,de)")
    p.add_argument("--origin", choices=("auto", "zero"), default="auto",
                   help="auto (default): subtract the sidecar's regressor_origin (trim values) "
                   "from the regressors it lists, so constants are the coefficients at trim; "
                   "zero: regressors as they are")
    p.add_argument("--lateral-only", action="store_true", help="skip the longitudinal fits")
    p.add_argument("--force", action="store_true", help="overwrite an existing --json file")
    p.set_defaults(func=run)


def _names(text: str, option: str) -> tuple[str, ...]:
    names = tuple(s.strip() for s in text.split(",") if s.strip())
    if not names:
        raise AeroderivError(f"{option}: no channel names given")
    if len(set(names)) != len(names):
        raise AeroderivError(f"{option}: a channel is named twice ({text})")
    return names


def add_colored_arguments(p) -> None:
    """``--colored [morelli|newey-west]`` and ``--max-lag L`` (shared by the commands that offer
    coloured-residual bounds; read them back with :func:`colored_from_args`)."""
    p.add_argument("--colored", nargs="?", const=True, default=False, metavar="{morelli,newey-west}",
                   help="standard errors corrected for coloured (autocorrelated) residuals: "
                   "morelli (every lag of the biased residual autocorrelation, no window; "
                   "Morelli & Klein, SIDPAC's r_colores) or newey-west (Bartlett window to lag "
                   "--max-lag); bare --colored: morelli, or newey-west with --max-lag")
    p.add_argument("--max-lag", type=int, metavar="L",
                   help="with --colored newey-west: Bartlett-weighted lags up to L samples")


def colored_from_args(args, positional: str = "csv",
                      what: str = "flight CSV given (aeroderiv eem FLIGHT.csv ...)") -> tuple[str | None, int | None]:
    """--colored / --max-lag -> (estimator or None, max_lag), checked (one-line errors).

    ``--colored`` takes an optional value, so "--colored FILE" (the old flag before a file)
    hands the file to it: a value that is no estimator's name goes back to the positional
    argument ``positional`` (None or a list: declare it ``nargs="?"`` / ``nargs="*"``).
    """
    from .._colored import COLORED_METHODS, resolve_colored

    c = args.colored
    pos = getattr(args, positional)
    if isinstance(c, str) and c not in COLORED_METHODS:
        if pos is None:  # "--colored flight.csv": the old flag followed by the file
            setattr(args, positional, c)
            c = True
        elif isinstance(pos, list) and "." in c:  # a file name, before the other files
            pos.insert(0, c)
            c = True
        else:
            raise AeroderivError(
                f"--colored: unknown estimator {c!r} (morelli or newey-west)"
            )
    if not getattr(args, positional):
        raise AeroderivError(f"no {what}")
    if args.max_lag is not None and c is False:
        raise AeroderivError("--max-lag needs --colored newey-west")
    if c == "morelli" and args.max_lag is not None:
        raise AeroderivError("--colored morelli sums every lag without a window; --max-lag is for "
                             "--colored newey-west")
    if c == "newey-west" and args.max_lag is None:
        raise AeroderivError("--colored newey-west needs --max-lag L (the Bartlett window's last "
                             "lag, in samples; no default: it depends on the residuals' "
                             "correlation time)")
    if args.max_lag is not None and args.max_lag < 0:
        raise AeroderivError(f"--max-lag: must be a non-negative number of samples, got {args.max_lag}")
    args.colored = c
    return resolve_colored(c, args.max_lag)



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


def _sidecar_origin(flight, src) -> dict:
    """The sidecar's ``regressor_origin`` {channel: value}, checked; {} when it has none."""
    import numbers

    o = flight.meta.get("regressor_origin")
    if o is None:
        return {}
    if not isinstance(o, dict):
        raise AeroderivError(f"{src}: sidecar 'regressor_origin' must be an object {{channel: value}}")
    for c, v in o.items():
        if isinstance(v, bool) or not isinstance(v, numbers.Real):
            raise AeroderivError(f"{src}: sidecar 'regressor_origin' of {c!r} must be a number, got {v!r}")
    return {c: float(v) for c, v in o.items()}


def run(args: argparse.Namespace) -> int:
    from .._io import atomic_write_json, provenance, sha256_file
    from ..eem import LATERAL_OUTPUTS, LATERAL_REGRESSORS, LONGITUDINAL_MODELS, eem, eem_table
    from ..flight import read_csv

    method, max_lag = colored_from_args(args)
    colored = method is not None
    src = Path(args.csv)
    if (args.outputs is None) != (args.inputs is None):
        raise AeroderivError("--outputs and --inputs go together (e.g. --outputs CZ,Cm --inputs alpha,qstar,de)")
    if args.outputs is not None and args.lateral_only:
        raise AeroderivError("--lateral-only is for the default models; with --outputs/--inputs "
                             "only the given fit is made")
    if args.json:
        out = Path(args.json)
        if out.is_dir():
            raise AeroderivError(f"{args.json}: is a directory")
        from ..flight import sidecar_path

        if out.exists() and out.resolve() in (src.resolve(), sidecar_path(src).resolve()):
            raise AeroderivError(f"{args.json}: the JSON would overwrite the input "
                                 f"({'its sidecar' if out.resolve() != src.resolve() else 'the CSV'})")
        if out.exists() and not args.force:
            raise AeroderivError(f"{args.json}: exists (use --force to overwrite)")
    flight = read_csv(src)
    if args.outputs is not None:
        models = [(_names(args.outputs, "--outputs"), _names(args.inputs, "--inputs"))]
        for what, names in (("output", models[0][0]), ("input", models[0][1])):
            missing = [c for c in names if c not in flight]
            if missing:
                raise AeroderivError(
                    f"{src}: no {what} channel {', '.join(map(repr, missing))} "
                    f"(has: {', '.join(flight.channels)})"
                )
    else:
        models = [(LATERAL_OUTPUTS, LATERAL_REGRESSORS)]
        if not args.lateral_only:
            models += [(outs, regs) for outs, regs in LONGITUDINAL_MODELS
                       if all(c in flight for c in (*outs, *regs))]
    origin_all = _sidecar_origin(flight, src) if args.origin == "auto" else {}
    results = []
    for outs, regs in models:
        origin = {c: v for c, v in origin_all.items() if c in regs}
        results.append(eem(flight, outs, regs, colored=method or False, max_lag=max_lag, origin=origin))
    lref = flight.meta.get("moment_ref_length")
    if lref is None and isinstance(flight.meta.get("aircraft"), dict):
        lref = flight.meta["aircraft"].get("moment_ref_length")
    ref = f"Cl, Cn on l_ref = {lref:g} m" if lref else "Cl, Cn reference length unknown (no sidecar)"
    if not any(c in ("Cl", "Cn") for res in results for c in res.outputs):
        ref = "outputs " + ", ".join(c for res in results for c in res.outputs)
    if method == "morelli":
        bound = "coloured-residual bound (morelli: every lag, no window)"
    elif method == "newey-west":
        bound = f"coloured-residual bound (newey-west: Bartlett window to lag {max_lag})"
    else:
        bound = "white-residual bound (Cramer-Rao)"
    print(
        f"EEM (equation error) on {src}: {flight.n_samples} samples, {len(flight.segments)} "
        f"segment(s); {ref}; RSTD = 100 sigma / |estimate|, {bound}"
    )
    used = {c: v for res in results for c, v in (res.origin or {}).items()}
    if used:
        how = flight.meta.get("regressor_origin_method")
        print("constant terms at " + ", ".join(f"{c} = {v:.6g}" for c, v in used.items())
              + " (the sidecar's regressor_origin" + (f": {how}" if how else "") + "; --origin zero: at 0)")
    if args.outputs is not None:
        for line in _format(results, colored):
            print(line)
    else:
        lat, lon = results[0], results[1:]
        for line in _format([lat], colored):
            print(line)
        if lon:
            print("longitudinal (sanity check):")
            for line in _format(lon, colored):
                print(line)
    if args.json:
        table = eem_table(results)
        for res in results:
            for i, coef in enumerate(res.outputs):
                for j, prm in enumerate(res.params):
                    entry = table["EEM"][derivative_key(coef, prm)]
                    entry["std_white"] = float(res.std_error_white[i, j])
                    if colored:
                        entry["rstd_white_pct"] = (
                            100 * float(res.std_error_white[i, j]) / abs(float(res.theta[i, j]))
                        )
        doc = {
            **table,
            "bound": "colored" if colored else "white",
            "colored": method,
            "max_lag": max_lag,
            "origin": used,
            "moment_ref_length": lref,
            "n_samples": flight.n_samples,
            "segments": list(flight.segments),
            "input": {"path": str(src), "sha256": sha256_file(src)},
            "provenance": provenance(config=vars(args) | {"func": None}, inputs=[src]),
        }
        atomic_write_json(args.json, doc)
        print(f"wrote {args.json}")
    return 0
