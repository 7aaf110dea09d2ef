"""How much of the real stall approach does flow separation explain?

On ``fAttas_qst01.asc`` (alpha 4.8-15.7 deg) FVSysID's test case 27 (``stall_kirchhoff``) puts the
stall angle at 17.3 deg, beyond the largest alpha flown, while the discovery workflow's evidence
does not propose separation. This script sets the two beside each other on the same record:

* **TC27** as published (14 parameters, output error, white and coloured (Morelli) bounds);
* **the same model with attached flow** (X = 1 throughout: alpha_star held at 2 rad, tau2 at 0,
  CD_X and Cm_X at 0, a1 at its start value), the other 9 parameters re-estimated: what the
  separation adds to TC27's own attached-flow model is the drop of the RMS residual per
  coefficient from this fit to TC27's;
* **the workflow's evidence** (:func:`aeroderiv_jax.discover.separation_evidence`) with the
  default baseline and with the CL baseline given TC27's Mach term (Mach alpha) or Mach alone:
  whether the lift-curve slope collapses beyond a knot and whether the CL residual differs
  between down- and up-strokes at the same alpha.

    python -m benchmarks.qst01_separation [--json OUT.json]

Prints the numbers (quoted in the README's stall paragraph) and writes them to OUT.json.
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np

from benchmarks._common import attas_dir, data_label


def _rms(res, outputs):
    r = np.concatenate([np.asarray(x) for x in res.residuals])
    return {c: float(v) for c, v in zip(outputs, np.sqrt((r**2).mean(0)))}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", default=None, help="write the numbers to this file")
    args = ap.parse_args(argv)

    import jax

    jax.config.update("jax_enable_x64", True)
    from aeroderiv_jax import oem as O
    from aeroderiv_jax.aircraft import ATTAS
    from aeroderiv_jax.discover import linear_baseline
    from aeroderiv_jax.discover._separation import separation_evidence
    from aeroderiv_jax.flight import coefficients_from_raw, read_attas
    from aeroderiv_jax.sim._terms import Term

    d = attas_dir()
    if d is None or not (d / "fAttas_qst01.asc").is_file():
        print("qst01_separation: fAttas_qst01.asc not found (set AERODERIV_ATTAS_DIR)", file=sys.stderr)
        return 2
    rec = d / "fAttas_qst01.asc"
    data = O.stall_data_from_record([rec])
    tc27 = O.stall_kirchhoff()
    full = O.oem(tc27, data, colored="morelli")
    attached_values = {"alpha_star": 2.0, "a1": float(tc27.start["a1"]), "tau2": 0.0, "CD_X": 0.0,
                       "Cm_X": 0.0}
    attached = O.oem(tc27.replace(start=attached_values, fixed=frozenset(attached_values)), data)
    outs = tc27.outputs
    rms_full, rms_att = _rms(full, outs), _rms(attached, outs)
    sep = ("alpha_star", "a1", "tau2", "CD_X", "Cm_X")
    out = {
        "data": data_label(rec),
        "tc27": {"status": full.status.name, "iterations": int(full.iterations), "det_R": float(full.det_R),
                 "estimates": {k: float(full.estimates[k]) for k in sep},
                 "crb": {k: float(full.crb[k]) for k in sep},
                 "crb_colored": {k: float(full.crb_colored[k]) for k in sep},
                 "rms": rms_full},
        "attached": {"status": attached.status.name, "det_R": float(attached.det_R), "rms": rms_att},
        "rms_drop_pct": {c: 100.0 * (1.0 - rms_full[c] / rms_att[c]) for c in outs},
    }
    print(f"{out['data']}: TC27 {full.status.name} in {full.iterations} iterations, det R {full.det_R:.4g}; "
          f"attached flow (X = 1) det R {attached.det_R:.4g}")
    print("| coefficient | RMS, attached flow | RMS, TC27 | drop % |")
    print("|---|---:|---:|---:|")
    for c in outs:
        print(f"| {c} | {rms_att[c]:.5f} | {rms_full[c]:.5f} | {out['rms_drop_pct'][c]:.1f} |")
    e, cw, cc = full.estimates, full.crb, full.crb_colored
    print(f"alpha_star = {np.degrees(e['alpha_star']):.2f} deg (CRB {np.degrees(cw['alpha_star']):.2f}, "
          f"coloured {np.degrees(cc['alpha_star']):.2f}); a1 = {e['a1']:.1f} ({cw['a1']:.2f}, {cc['a1']:.2f}); "
          f"tau2 = {e['tau2']:.1f} cbar/V ({cw['tau2']:.2f}, {cc['tau2']:.2f}); "
          f"CD_X = {e['CD_X']:.4f} ({cw['CD_X']:.4f}, {cc['CD_X']:.4f}); "
          f"Cm_X = {e['Cm_X']:.4f} ({cw['Cm_X']:.4f}, {cc['Cm_X']:.4f})")

    fd = coefficients_from_raw(read_attas([rec], kind="corrected"), ATTAS)
    raw = read_attas([rec], kind="corrected")
    fd = fd.with_channels(mach=np.asarray(raw["mach"], float))
    print(f"flown alpha {np.degrees(fd['alpha'].min()):.1f}-{np.degrees(fd['alpha'].max()):.1f} deg")
    base = linear_baseline(("CL", "Cm"), ("alpha", "qstar", "de"))
    variants = {"default baseline": None,
                "CL baseline + Mach alpha": {**base, "CL": list(base["CL"]) + [Term((("alpha", 1.0), ("mach", 1.0)))]},
                "CL baseline + Mach": {**base, "CL": list(base["CL"]) + [Term((("mach", 1.0),))]}}
    out["evidence"] = {}
    for name, b in variants.items():
        ev = separation_evidence(fd, b)
        out["evidence"][name] = {"fires": bool(ev.fires), "reasons": list(ev.reasons)}
        print(f"evidence, {name}: {'fires' if ev.fires else 'does not fire'}; " + "; ".join(ev.reasons))
    if args.json:
        from aeroderiv_jax._io import atomic_write_text

        atomic_write_text(args.json, json.dumps(out, indent=2) + "\n")
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
