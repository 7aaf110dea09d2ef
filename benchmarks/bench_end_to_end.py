"""The wall time of ``aeroderiv reproduce`` on the real data.

Runs the command a user runs, in a fresh process (imports, data reading, compilation,
training of every seed, derivatives, tables, figures and writing included), into a temporary
output directory, and times it from outside. ``--quick`` runs a reduced reproduction (2 seeds,
200 iterations, Table 1 over 200 iterations) so that the suite stays short; the full run is
the default command ``aeroderiv reproduce --attas DIR``. Where the ATTAS records are absent it
reproduces on the simulated twin (no ``--attas``) and says so.

Run alone: ``python -m benchmarks.bench_end_to_end [--quick]``.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time

from ._common import REPO, attas_dir, data_label, log, med, table

NAME = "end_to_end"
QUICK_ARGS = ["--seeds", "2", "--iterations", "200", "--table1-iterations", "200"]


def run(quick: bool = False) -> dict:
    d = attas_dir()
    args = ["reproduce"] + (["--attas", str(d)] if d is not None else [])
    if quick:
        args += QUICK_ARGS
    repeats = 1
    env = dict(os.environ)
    env.setdefault("PYTHONUNBUFFERED", "1")
    help_run = subprocess.run([sys.executable, "-m", "aeroderiv_jax", "reproduce", "--help"],
                              capture_output=True, text=True, cwd=REPO, env=env, timeout=300)
    if help_run.returncode != 0:
        return {"skipped": "aeroderiv reproduce is not available: "
                + (help_run.stderr.strip().splitlines() or ["no output"])[-1]}
    times, tails, rcs = [], [], []
    for _ in range(repeats):
        with tempfile.TemporaryDirectory(prefix="aeroderiv-bench-") as tmp:
            out = os.path.join(tmp, "out")
            cmd = [sys.executable, "-m", "aeroderiv_jax", *args, "-o", out]
            log(f"[end_to_end] {' '.join(cmd)}")
            t0 = time.perf_counter()
            p = subprocess.run(cmd, capture_output=True, text=True, cwd=REPO, env=env)
            times.append(time.perf_counter() - t0)
            rcs.append(p.returncode)
            tails.append((p.stdout + p.stderr)[-2000:])
            files = sorted(os.path.relpath(os.path.join(r, f), out)
                           for r, _, fs in os.walk(out) for f in fs) if os.path.isdir(out) else []
    return {
        "command": "aeroderiv " + " ".join(data_label(a) if a == str(d) else a for a in args),
        "data": data_label(d) if d is not None else "simulated twin (ATTAS records not found)",
        "quick": quick,
        "repeats": repeats,
        "wall_seconds": med(times),
        "wall_seconds_repeats": times,
        "returncodes": rcs,
        "ok": all(rc == 0 for rc in rcs),
        "files_written": len(files),
        "output_tail": tails[-1],
    }


def markdown(r: dict) -> str:
    if "skipped" in r:
        return f"Skipped: {r['skipped']}"
    return table(["command", "data", "wall s", "exit", "files"],
                 [[f"`{r['command']}`", r["data"], r["wall_seconds"],
                   "/".join(map(str, r["returncodes"])), r["files_written"]]])


if __name__ == "__main__":
    from ._common import main_single

    main_single(run, markdown)
