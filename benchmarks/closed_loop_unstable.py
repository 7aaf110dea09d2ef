"""The unstable aircraft flown in closed loop, known truth: PDM, EEM and output error over noise
draws (:func:`aeroderiv_jax.nonlinear.closed_loop_table`; the twin and its settings:
:mod:`aeroderiv_jax.nonlinear._closed_loop`).

For each draw (seeds 0 .. K-1 of the sensor noise) every method's estimates of Z_w, Z_q, Z_de,
M_w, M_q, M_de; the table gives, per method and derivative, the error in % of the truth on each
draw, the largest |error| over the draws, and the method's own spread (seed std for the PDM,
Cramer-Rao bound for EEM and OEM) in %, and whether the method reports success.

    python -m benchmarks.closed_loop_unstable [--draws K] [--iterations N] [-o OUT.json]

Prints a Markdown table (pasted into benchmarks/README.md) and writes every number to OUT.json.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import jax

jax.config.update("jax_enable_x64", True)

from aeroderiv_jax import nonlinear as NL  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.closed_loop_unstable")
    ap.add_argument("--draws", type=int, default=3)
    ap.add_argument("--iterations", type=int, default=NL.CLOSED_LOOP_CONFIG.iterations)
    ap.add_argument("-o", "--out", default=None)
    a = ap.parse_args(argv)
    cfg = NL.CLOSED_LOOP_CONFIG.replace(iterations=a.iterations)
    rows, t0 = {}, time.perf_counter()
    for d in range(a.draws):
        tab, _ = NL.closed_loop_table(d, config=cfg)
        for r in tab.rows:
            e = tab.errors(r.method)
            rows.setdefault(r.method, []).append(
                {"draw": d, "success": r.success,
                 "error_pct": {k: 100 * v for k, v in e.items()},
                 "spread_pct": {k: 100 * r.spread[k] / abs(tab.truth[k]) for k in r.spread}})
        print(f"draw {d} done, {time.perf_counter() - t0:.0f} s", file=sys.stderr, flush=True)
    names = NL.UNSTABLE_NAMES
    lines = [f"Closed-loop unstable twin, {a.draws} noise draws, PDM {cfg.arch} x {cfg.seeds} seeds, "
             f"{cfg.iterations} SCG iterations; error in % of the truth per draw, (spread %), "
             "max |error|:", "",
             "| method | ok | " + " | ".join(names) + " | max abs % |",
             "|---|:---:|" + "---:|" * (len(names) + 1)]
    for m, rs in rows.items():
        cells = []
        for n in names:
            errs = [r["error_pct"][n] for r in rs]
            sp = [r["spread_pct"].get(n) for r in rs]
            cells.append(" / ".join(f"{x:+.2f}" for x in errs)
                         + (f" ({max(s for s in sp if s is not None):.2f})" if any(s is not None for s in sp) else ""))
        big = max(abs(r["error_pct"][n]) for r in rs for n in names if n != "Z_q" or "OEM" not in m)
        ok = "/".join("y" if r["success"] else "n" for r in rs)
        lines.append(f"| {m} | {ok} | " + " | ".join(cells) + f" | {big:.2f} |")
    print("\n".join(lines))
    print(f"\n{time.perf_counter() - t0:.0f} s", file=sys.stderr)
    if a.out:
        with open(a.out, "w") as f:
            json.dump({"truth": NL.CLOSED_LOOP_TRUTH, "config": {"arch": cfg.arch, "seeds": cfg.seeds,
                       "iterations": cfg.iterations}, "rows": rows}, f, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
