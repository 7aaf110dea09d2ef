"""Output error with exact (jacfwd) sensitivities against a finite-difference NumPy port.

FVSysID's TC01 (ATTAS lateral-directional, fAttasAilRud1.asc, 1502 samples, 22 parameters),
timed side by side in one process, the two interleaved (``benchmarks/_common.interleaved``):

* ``jacfwd``: :func:`aeroderiv_jax.oem.oem` - one compiled program per iteration (simulation
  and forward-mode sensitivities through the RK4 recursion); compilation done once before the
  timed runs and reported apart;
* ``finite differences``: :mod:`benchmarks.peers.oem_fd` - what a port of FVSysID or SIDPAC
  does: RK4 in a NumPy loop over the samples, forward differences with relative step 1e-6
  (n_p + 1 simulations per iteration), the same Gauss-Newton on det R.

Reported: seconds per Gauss-Newton iteration and to convergence (medians), their ratio, the
iterations, and how far the two estimates, bounds and det R are apart.

    python -m benchmarks.bench_oem [--quick] [--json out.json]
"""

from __future__ import annotations

from ._common import attas_dir, interleaved, log, main_single, med, ratio, setup_jax, summary, table

jax = setup_jax()

import numpy as np  # noqa: E402

from aeroderiv_jax import oem as O  # noqa: E402

from .peers.oem_fd import TC01_NAMES, oem_fd  # noqa: E402

RECORD = "fAttasAilRud1.asc"


def run(quick: bool) -> dict:
    d = attas_dir()
    if d is None:
        return {"skipped": "ATTAS records not found (set AERODERIV_ATTAS_DIR)"}
    data = O.tc01_data(d / RECORD)
    if quick:  # the first 10 s only
        data = O.oem_data([z[:250] for z in data.z], [u[:250] for u in data.u], data.dt,
                          list(data.x0))
    model = O.lateral()
    repeats = 1 if quick else 3
    first = O.oem(model, data)  # compiles (cached afterwards)
    log(f"oem: compiled in {first.compile_seconds:.2f} s")
    res: dict = {}
    times = interleaved({"jacfwd": lambda: O.oem(model, data), "finite differences":
                         lambda: oem_fd(data)}, repeats, warmup=0, results=res)
    ours, peer = res["jacfwd"], res["finite differences"]
    spi = {"jacfwd": [ours.seconds_per_iteration], "finite differences":
           [peer.seconds_per_iteration]}
    est = np.array([ours.estimates[n] for n in TC01_NAMES])
    crb = np.array([ours.crb[n] for n in TC01_NAMES])
    return {
        "case": f"TC01 {RECORD}" + (" (first 10 s)" if quick else ""),
        "samples": int(sum(z.shape[0] for z in data.z)),
        "parameters": len(TC01_NAMES),
        "repeats": repeats,
        "compile_seconds": first.compile_seconds,
        "seconds_to_convergence": {k: summary(v) for k, v in times.items()},
        "seconds_per_iteration": {k: v[0] for k, v in spi.items()},
        "iterations": {"jacfwd": ours.iterations, "finite differences": peer.iterations},
        "ratio_fd_to_jacfwd": {
            "per_iteration": ratio(spi["finite differences"][0], spi["jacfwd"][0]),
            "to_convergence": ratio(med(times["finite differences"]), med(times["jacfwd"])),
        },
        "max_rel_difference_estimates": float(np.max(np.abs(peer.theta - est) / np.abs(est))),
        "max_difference_over_crb": float(np.max(np.abs(peer.theta - est) / crb)),
        "max_rel_difference_crb": float(np.max(np.abs(peer.crb / crb - 1))),
        "det_R": {"jacfwd": ours.det_R, "finite differences": peer.det_R},
    }


def markdown(res: dict) -> str:
    if "skipped" in res:
        return f"OEM benchmark skipped: {res['skipped']}\n"
    rows = [[k, res["seconds_per_iteration"][k], res["seconds_to_convergence"][k]["median"],
             res["iterations"][k], res["det_R"][k]] for k in res["iterations"]]
    r = res["ratio_fd_to_jacfwd"]
    head = (f"Output error on {res['case']}, {res['samples']} samples, {res['parameters']} "
            f"parameters, median of {res['repeats']} interleaved runs; compile "
            f"{res['compile_seconds']:.2f} s apart\n\n")
    tail = (f"\n\nfinite differences / jacfwd: {r['per_iteration']:.1f}x per iteration, "
            f"{r['to_convergence']:.1f}x to convergence; estimates apart by "
            f"{res['max_rel_difference_estimates']:.1e} (relative), "
            f"{res['max_difference_over_crb']:.1e} CRB; bounds by "
            f"{res['max_rel_difference_crb']:.1e}\n")
    return head + table(["sensitivities", "s / iteration", "s to convergence", "iterations",
                         "det R"], rows) + tail


if __name__ == "__main__":
    main_single(run, markdown)
