"""What every benchmark shares: JAX set-up, the machine record, the ATTAS problem, timing.

Timing rules: every comparison is measured side by side in one process, the
contenders interleaved round-robin (A B C A B C ...) so that a change of machine load hits all
of them alike, each timed ``repeats`` times after a warm-up call (compilation excluded), and
reported as the median with the ratio of medians.
"""

from __future__ import annotations

import os
import platform
import statistics
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
INPUTS = ("beta", "pstar", "rstar", "da", "dr")
OUTPUTS = ("CY", "Cl", "Cn")


def setup_jax(x64: bool = True):
    """Switch float64 on (benchmarks are an edge of the program, like the CLI) and return jax."""
    import jax

    jax.config.update("jax_enable_x64", x64)
    return jax


# ----------------------------------------------------------------------------- machine


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.lower().startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def _version(name: str) -> str | None:
    try:
        from importlib.metadata import version

        return version(name)
    except Exception:  # noqa: BLE001 - absent or unreadable: report as missing
        return None


def _git_commit() -> str | None:
    try:
        out = subprocess.run(
            ["git", "-C", str(REPO), "rev-parse", "--short", "HEAD"],
            capture_output=True, text=True, timeout=10,
        )
        return out.stdout.strip() or None
    except (OSError, subprocess.SubprocessError):
        return None


def machine_info() -> dict:
    """CPU model, cores (all / usable), memory, load, accelerator, versions, git commit."""
    info = {
        "cpu": _cpu_model(),
        "cores": os.cpu_count(),
        "usable_cores": len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None,
        "platform": platform.platform(),
        "python": platform.python_version(),
        "load_average_1_5_15": list(os.getloadavg()) if hasattr(os, "getloadavg") else None,
        "git_commit": _git_commit(),
    }
    try:
        pages = os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
        info["memory_gib"] = round(pages / 2**30, 1)
    except (ValueError, OSError, AttributeError):
        info["memory_gib"] = None
    info["versions"] = {
        n: _version(n)
        for n in ("jax", "jaxlib", "numpy", "scipy", "optimistix", "jaxopt", "equinox", "torch")
    }
    try:
        import jax

        d = jax.devices()[0]
        info["jax_backend"] = jax.default_backend()
        info["jax_device"] = getattr(d, "device_kind", str(d))
        info["jax_devices"] = len(jax.devices())
    except Exception as e:  # noqa: BLE001 - record, do not fail the run
        info["jax_backend"] = f"unavailable: {e}"
    info["XLA_FLAGS"] = os.environ.get("XLA_FLAGS", "")
    return info


# ----------------------------------------------------------------------------- problem


def attas_dir() -> Path | None:
    """The ATTAS records: $AERODERIV_ATTAS_DIR, ../shared/data/attas or shared/data/attas beside
    the project; None when none of them holds the paper's files."""
    cands = [os.environ.get("AERODERIV_ATTAS_DIR")]
    cands += [REPO.parent / "shared/data/attas", REPO / "shared/data/attas"]
    for c in cands:
        if c and (Path(c) / "fAttasElv1.mat").is_file():
            return Path(c)
    return None


def data_label(d) -> str:
    """How a result file names a data folder: relative to the project where it lies beside it
    (``../shared/data/attas``), else by its last two parts; never a machine's absolute path."""
    d = Path(d).resolve()
    for base, prefix in ((REPO, ""), (REPO.parent, "../")):
        try:
            return prefix + str(d.relative_to(base.resolve()))
        except ValueError:
            pass
    return str(Path(*d.parts[-2:]))


def paper_flight():
    """(FlightData, source): the paper's ATTAS records, or a simulated twin where they are
    absent (e.g. a machine the data were not copied to); ``source`` says which."""
    d = attas_dir()
    if d is not None:
        from aeroderiv_jax.flight import load_paper_flight

        return load_paper_flight(d), f"ATTAS fAttasElv1+Ail1+Rud1 ({data_label(d)})"
    from aeroderiv_jax.sim import simulate_flight

    return simulate_flight(seed=0), "simulated ATTAS twin (aeroderiv_jax.sim.simulate_flight, seed 0): real records not found"


def paper_problem(seeds: int = 1, seed: int = 0, dtype=None, flight=None, source=None) -> dict:
    """The convergence problem of the benchmarks: inputs beta, p*, r*, da, dr -> CY, Cl, Cn, Eq. 13
    scaling to [-0.9, 0.9], one network per output 5 -> 1 -> 13 -> 1 (``parse_arch("paper")``),
    initial weights as ``fit_flight`` draws them (``init_seed_params``).

    Returns Xn (P x 5), Yn (P x 3), ``params`` with leading axes (seeds, 3) and ``params1``
    (seed 0, leading axis 3), the layer sizes and the data source.
    """
    import jax.numpy as jnp

    from aeroderiv_jax.fitting import FitConfig, init_seed_params, prepare_arrays
    from aeroderiv_jax.nn import fit_scaling, scale

    if flight is None:
        flight, source = paper_flight()
    X, Y = prepare_arrays(flight, INPUTS, OUTPUTS)
    xs, ys = fit_scaling(X, INPUTS), fit_scaling(Y, OUTPUTS)
    dt = dtype or jnp.result_type(float)
    cfg = FitConfig(seeds=seeds, seed=seed)
    layout, sizes, params = init_seed_params(cfg, X.shape[1], Y.shape[1], dt)
    Xn = scale(xs, jnp.asarray(X, dt))
    Yn = scale(ys, jnp.asarray(Y, dt))
    return dict(
        Xn=Xn, Yn=Yn, params=params, params1=tuple(w[0] for w in params), sizes=sizes,
        layout=layout, source=source, samples=int(X.shape[0]), flight=flight,
    )


# ----------------------------------------------------------------------------- timing


def block(x):
    """Wait for JAX's asynchronous dispatch (a no-op on NumPy / torch results)."""
    try:
        import jax

        return jax.block_until_ready(x)
    except Exception:  # noqa: BLE001 - not a JAX value
        return x


def interleaved(fns: dict[str, Callable[[], object]], repeats: int, warmup: int = 1,
                timer: dict[str, Callable[[object], float]] | None = None,
                results: dict | None = None) -> dict[str, list[float]]:
    """Seconds of each ``fns[name]()`` call, ``repeats`` times, round-robin after ``warmup``.

    ``timer[name](result)`` may replace the wall clock for a contender whose call reports its
    own time (e.g. ``TrainResult.run_seconds``, which excludes the argument checks). The last
    result of each contender lands in ``results`` when a dict is given.
    """
    timer = timer or {}
    for _ in range(warmup):
        for f in fns.values():
            block(f())
    out: dict[str, list[float]] = {k: [] for k in fns}
    for _ in range(repeats):
        for name, f in fns.items():
            t0 = time.perf_counter()
            res = block(f())
            dt = time.perf_counter() - t0
            out[name].append(float(timer[name](res)) if name in timer else dt)
            if results is not None:
                results[name] = res
    return out


def med(xs) -> float:
    return float(statistics.median(xs))


def summary(times: list[float], per: float = 1.0) -> dict:
    """Median, min, max and the repeats of ``times``, each divided by ``per``."""
    t = [x / per for x in times]
    return {"median": med(t), "min": min(t), "max": max(t), "repeats": len(t)}


def ratio(a: float, b: float) -> float | None:
    return float(a / b) if b else None


def fmt(x, digits: int = 3) -> str:
    """Compact number for the Markdown tables."""
    if x is None:
        return "-"
    if isinstance(x, (bool, np.bool_)):
        return "yes" if x else "no"
    if isinstance(x, (int, np.integer)):
        return str(int(x))
    if isinstance(x, (float, np.floating)):
        x = float(x)
        if not np.isfinite(x):
            return str(x)
        if x == 0:
            return "0"
        if 1e-3 <= abs(x) < 1e5:
            return f"{x:.{digits}g}"
        return f"{x:.{digits - 1}e}"
    return str(x)


def table(header: list[str], rows: list[list]) -> str:
    """A Markdown table."""
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for r in rows:
        lines.append("| " + " | ".join(fmt(c) for c in r) + " |")
    return "\n".join(lines)


def log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def main_single(run: Callable[[bool], dict], markdown: Callable[[dict], str] | None = None) -> None:
    """``python -m benchmarks.bench_x [--quick] [--json out.json]``: one benchmark alone."""
    import argparse
    import json

    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="small sizes, a few repeats")
    ap.add_argument("--json", help="also write the result to this JSON file")
    args = ap.parse_args()
    res = run(args.quick)
    if args.json:
        from aeroderiv_jax._io import atomic_write_json

        atomic_write_json(args.json, {"machine": machine_info(), "result": res})
    print(markdown(res) if markdown else json.dumps(res, indent=1, default=str))
