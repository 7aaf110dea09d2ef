"""The fits of ``aeroderiv oem``: the models and the data they read, the ``--fix``/``--start``
parameters and ``--x0`` initial states, the fit itself (:func:`fit`) and the stall models'
likelihood-ratio test.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from ..._errors import AeroderivError


def _models():
    from ... import oem as O

    def csv6(paths, ay="cg"):
        from ...aircraft import ATTAS, Aircraft
        from ...flight import read_csv

        zs, us, x0s, ts, dt = [], [], [], [], None
        for p in paths:
            fl = read_csv(p)
            ac = fl.meta.get("aircraft")
            ac = Aircraft.from_dict(dict(ac), source=str(p)) if isinstance(ac, dict) else ATTAS
            d = O.lateral_6dof_data(fl, ac, ay=ay)
            if dt is not None and abs(d.dt - dt) > 1e-6 * dt:
                raise AeroderivError(f"{p}: sample time {d.dt:g} s differs from {dt:g} s")
            dt = d.dt
            zs += d.z
            us += d.u
            x0s += d.x0
            ts += d.t
        return O.oem_data(zs, us, dt, x0s, ts), ac

    return {
        "lateral": (O.lateral, O.tc01_data),
        "lateral_pr": (O.lateral_pr, O.tc03_data),
        "short_period": (O.short_period, O.tc11_data),
        "hfb320_longitudinal": (O.hfb320_longitudinal, None),
        "lateral_6dof": (O.lateral_6dof, csv6),
        "stall_kirchhoff": (O.stall_kirchhoff, _stall_data),
        "stall_kirchhoff_lag": (O.stall_kirchhoff_lag, _stall_data),
        "unstable_short_period": (O.unstable_short_period, None),
    }


MODEL_NAMES = ("lateral", "lateral_pr", "short_period", "hfb320_longitudinal", "lateral_6dof",
               "stall_kirchhoff", "stall_kirchhoff_lag", "unstable_short_period")


def _stall_data(paths, states: int):
    """The stall models' data: project CSVs (ISA Mach unless the CSV has a mach column) or
    fAttas_qst records (the project's chain, Mach = channel 31); one segment per manoeuvre."""
    from ... import oem as O
    from ...flight import read_csv

    parts, notes = [], []
    for p in paths:
        if p.suffix.lower() == ".csv":
            fl = read_csv(p)
            parts.append(O.stall_data(fl, states=states))
            if "mach" not in fl:
                notes.append(f"{p}: Mach = V / a(ISA at the CSV's density) (no mach column)")
        else:
            parts.append(O.stall_data_from_record(p, states=states))
    dts = sorted({round(d.dt, 9) for d in parts})
    if len(dts) > 1:
        raise AeroderivError(f"flights have different sample times {dts}")
    data = O.oem_data([z for d in parts for z in d.z], [u for d in parts for u in d.u],
                      parts[0].dt, [x for d in parts for x in d.x0],
                      [t for d in parts for t in d.t])
    return data, notes


def _pairs(text: str | None, option: str, model, names=None, what: str = "parameter") -> dict:
    """NAME=VALUE,... -> {name: float}; ``names``: the allowed names (default the model's
    parameters)."""
    out = {}
    if not text:
        return out
    allowed = tuple(model.start) if names is None else tuple(names)
    for item in text.split(","):
        if not item.strip():
            continue
        name, sep, value = item.partition("=")
        name = name.strip()
        if not sep:
            raise AeroderivError(f"{option}: {item!r}: expected NAME=VALUE")
        if name not in allowed:
            raise AeroderivError(f"{option}: unknown {what} {name!r} of model {model.name} "
                                 f"(has: {', '.join(allowed)})")
        try:
            v = float(value)
        except ValueError:
            raise AeroderivError(f"{option}: {name}={value!r}: not a number") from None
        out[name] = v
    return out


def _x0(data, model, how: str):
    import numpy as np

    if how == "zero":
        return data._replace(x0=tuple(np.zeros(len(model.states)) for _ in data.z))
    cols = []
    for s in model.states:
        if s not in model.outputs:
            raise AeroderivError(f"--x0 first: state {s!r} of model {model.name} is not an output")
        cols.append(model.outputs.index(s))
    return data._replace(x0=tuple(z[0, cols].copy() for z in data.z))


def fit(args: argparse.Namespace):
    """(result, model, data, paths) of the command's fit (also used by tests)."""
    from ... import oem as O
    from ...oem._input_noise import input_noise_sigma

    paths = [Path(f) for f in args.flights]
    for p in paths:
        if not p.is_file():
            raise AeroderivError(f"{p}: file not found")
    make, build = _models()[args.model]
    method = getattr(args, "method", None)
    if method is not None and args.model != "unstable_short_period":
        raise AeroderivError(f"--method: only for --model unstable_short_period, not {args.model}")
    notes = []
    if args.model == "unstable_short_period":
        method = method or "plain"
        if method not in O.UNSTABLE_METHODS:
            raise AeroderivError(f"--method {method!r}: unknown (one of "
                                 f"{', '.join(O.UNSTABLE_METHODS)}, all)")
        if len(paths) != 1:
            raise AeroderivError("unstable_short_period: one file (unStabAC_sim.asc or its CSV)")
        data, model = O.unstable_data(paths[0], method), make(method)
    elif args.model.startswith("stall_kirchhoff"):
        lag = args.model == "stall_kirchhoff_lag"
        data, notes = build(paths, 1 if lag else 0)
        model = make()
    elif args.model == "hfb320_longitudinal":
        if len(paths) != 1:
            raise AeroderivError("hfb320_longitudinal: one record file (hfb320_1_10.asc)")
        data, model = O.tc04_data(paths[0]), make()
    elif args.model == "lateral_6dof":
        ay = getattr(args, "ay", None) or "cg"
        data, ac = build(paths, ay)
        model = make(ac, ay=ay)
    else:
        data, model = build(paths), make()
    fixed = _pairs(args.fix, "--fix", model)
    start = _pairs(args.start, "--start", model)
    both = sorted(set(fixed) & set(start))
    if both:
        raise AeroderivError(f"--fix and --start both name {', '.join(both)}")
    model = model.replace(start={**start, **fixed}, fixed=model.fixed | set(fixed))
    if args.x0 == "estimate":
        model = model.replace(x0="estimate")
    elif args.x0:
        data = _x0(data, model, args.x0)
    if int(args.max_iter) < 0:
        raise AeroderivError(f"--max-iter {args.max_iter}: expected >= 0")
    for n in notes:
        print("note: " + n)
    text = getattr(args, "input_noise", None)
    if text is not None and text.strip() == "estimate":
        noise = "estimate"
    else:
        noise = _pairs(text, "--input-noise", model, model.inputs, "input")
        try:  # the library's own check, said of the option
            input_noise_sigma(model, noise)
        except AeroderivError as e:
            raise AeroderivError(f"--input-noise: {str(e).removeprefix('oem: ')}") from None
    res = O.oem(model, data, colored=getattr(args, "colored_method", None) or False,
                max_lag=getattr(args, "max_lag", None),
                max_iter=args.max_iter, input_noise=noise or None)
    return res, model, data, paths


def _stall_lr(args, paths):
    """stall_kirchhoff_lag: the static fit, then the lag model from its estimates; the
    likelihood-ratio test between them."""
    from ... import oem as O

    fixed = _pairs(args.fix, "--fix", O.stall_kirchhoff_lag())
    static_fixed = {k: v for k, v in fixed.items() if k != "tau1"}
    d0, _ = _stall_data(paths, 0)
    m0 = O.stall_kirchhoff()
    m0 = m0.replace(start=static_fixed, fixed=set(static_fixed))
    r0 = O.oem(m0, d0, max_iter=args.max_iter)
    start = {k: r0.estimates[k] for k in r0.names}
    start.update(_pairs(args.start, "--start", O.stall_kirchhoff_lag()))
    args.start = ",".join(f"{k}={v!r}" for k, v in start.items() if k not in fixed)
    res, model, data, paths = fit(args)
    return r0, res, model, data, paths, O.likelihood_ratio(r0, res)
