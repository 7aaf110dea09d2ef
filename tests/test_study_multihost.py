"""The multi-host path of the study: two processes joined by ``jax.distributed.initialize()`` on
this CPU (two host devices each, so the seed mesh spans four global devices, two per process),
against the same study unsharded in a third process.

Each process runs in a fresh interpreter (``jax.distributed.initialize`` and ``XLA_FLAGS`` must
come before anything touches the devices); every one is killed on a timeout or as soon as any
of them fails, so the suite cannot hang on a process that waits for a dead peer. CPU collectives
need no setting (JAX 0.10's default for them across processes is gloo). Measured here: both
processes' results equal the unsharded ones bit for bit, for block 1 and block 2; asserted: the
same bits on both processes (one program, gathered), the unsharded reference (another program)
to rounding.
"""

import json
import os
import signal
import socket
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

REL = 1e-9  # as in test_study: sharded == unsharded to 1e-9 relative
TIMEOUT = 180.0
N_SEEDS = 6  # on 4 devices: padded to 8, the copies dropped; block=1 -> lax.map over 2 blocks

# One script for all three processes: "host <process id> <port> <out>" joins the two-process
# cluster and shards the seeds over its global devices; "ref <out>" is the unsharded reference.
WORKER = textwrap.dedent(f"""
    import json, sys
    import jax
    import numpy as np
    mode, out = sys.argv[1], sys.argv[-1]
    jax.config.update("jax_enable_x64", True)
    if mode == "host":
        jax.distributed.initialize(coordinator_address=f"127.0.0.1:{{sys.argv[3]}}", num_processes=2,
                                   process_id=int(sys.argv[2]), initialization_timeout=60)
    from jax.experimental import multihost_utils
    sys.path.insert(0, {str(Path(__file__).parent)!r})
    from test_study import CFG, _data
    from aeroderiv_jax.study import seed_keys, seed_mesh, study

    gathered = []  # arrays that left the devices through process_allgather (study._to_host)
    _allgather = multihost_utils.process_allgather
    def counting_allgather(x, *args, **kwargs):
        gathered.append(tuple(x.shape))
        return _allgather(x, *args, **kwargs)
    multihost_utils.process_allgather = counting_allgather

    data, keys = _data(), seed_keys(5, {N_SEEDS})
    arrays, meta = {{}}, {{"process_index": jax.process_index(), "process_count": jax.process_count(),
                          "devices": len(jax.devices()), "local_devices": len(jax.local_devices())}}
    runs = [("b1", dict(mesh=None if mode == "ref" else seed_mesh(), progress=mode == "host"))]
    if mode == "host":  # mesh="auto" takes every global device; one vmapped block of 2 per device
        runs.append(("b2", dict(config=CFG.replace(block=2), statistics=False)))
    for tag, kw in runs:
        seen = []
        kw.setdefault("config", CFG)
        res = study(keys, data, callback=lambda k, c, s: seen.append(np.array(c)), **kw)
        meta[tag] = {{"n_devices": res.n_devices, "block": res.block}}
        for i, w in enumerate(res.model.params):
            arrays[f"{{tag}}_params{{i}}"] = np.asarray(w)
        for name in ("status", "cost", "iterations", "history", "n_fun", "n_grad", "ok"):
            arrays[f"{{tag}}_{{name}}"] = getattr(res, name)
        arrays[f"{{tag}}_callback_cost"] = np.stack(seen)
        if res.stats is not None:
            for name in ("derivs", "constants", "seed_avg", "seed_std", "pooled_avg", "sample_bands"):
                arrays[f"{{tag}}_stats_{{name}}"] = getattr(res.stats, name)
    meta["gathered"] = len(gathered)
    np.savez(out + ".npz", **arrays)
    with open(out + ".json", "w") as f:
        json.dump(meta, f)
""")


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _run_all(cmds, env, cwd):
    """Run the commands concurrently; (returncode, stdout, stderr) each. Every process is killed
    at the deadline or once one of them fails (its peers would otherwise wait for it)."""
    procs, logs = [], []
    try:
        for i, (cmd, e) in enumerate(zip(cmds, env)):
            o, r = open(cwd / f"p{i}.out", "w+"), open(cwd / f"p{i}.err", "w+")
            logs.append((o, r))
            procs.append(subprocess.Popen(cmd, stdout=o, stderr=r, env=e, cwd=cwd, start_new_session=True))
        deadline = time.monotonic() + TIMEOUT
        while True:
            codes = [p.poll() for p in procs]  # every one polled (no short-circuit)
            if None not in codes or any(c not in (None, 0) for c in codes) or time.monotonic() > deadline:
                break
            time.sleep(0.1)
    finally:
        for p in procs:
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGKILL)  # the session of a process this test started
                p.wait()
    out = []
    for p, (o, r) in zip(procs, logs):
        o.seek(0), r.seek(0)
        out.append((p.returncode, o.read(), r.read()))
        o.close(), r.close()
    return out


def _assert_rel(a, b, name):
    """a == b to REL relative, elementwise (exactly where b is 0; NaN where b is NaN: the
    histories after a member's end)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    assert a.shape == b.shape, name
    assert np.array_equal(np.isnan(a), np.isnan(b)), name
    a, b = a[~np.isnan(b)], b[~np.isnan(b)]
    assert np.all(np.abs(a - b) <= REL * np.abs(b)), f"{name}: largest relative difference " \
        f"{np.max(np.abs(a - b) / np.where(b == 0, np.inf, np.abs(b)), initial=0.0):.3g}"


def _rel_params(a, b):
    """Largest norm-wise relative difference over the seeds (and networks) of a weight stack."""
    a, b = np.asarray(a), np.asarray(b)
    assert a.shape == b.shape
    a, b = a.reshape((-1,) + a.shape[-2:]), b.reshape((-1,) + b.shape[-2:])
    return max(float(np.linalg.norm(x - y) / np.linalg.norm(y)) for x, y in zip(a, b))


@pytest.mark.slow
def test_two_processes_equal_the_unsharded_study(tmp_path):
    # the caller's XLA flags (e.g. --xla_cpu_max_isa, tests/README.md) go to all three processes;
    # the hosts get 2 devices each on top
    flags = [f for f in os.environ.get("XLA_FLAGS", "").split() if "device_count" not in f]
    base = dict(os.environ, JAX_PLATFORMS="cpu", XLA_FLAGS=" ".join(flags))
    host_env = dict(base, XLA_FLAGS=" ".join(flags + ["--xla_force_host_platform_device_count=2"]))
    script = tmp_path / "worker.py"
    script.write_text(WORKER)
    port = _free_port()
    outs = [str(tmp_path / "host0"), str(tmp_path / "host1"), str(tmp_path / "ref")]
    cmds = [[sys.executable, str(script), "host", "0", str(port), outs[0]],
            [sys.executable, str(script), "host", "1", str(port), outs[1]],
            [sys.executable, str(script), "ref", outs[2]]]
    t0 = time.monotonic()
    results = _run_all(cmds, [host_env, host_env, base], tmp_path)
    elapsed = time.monotonic() - t0
    failed = [f"{name} exited with {rc}{' (killed by this test)' if rc == -signal.SIGKILL else ''}:\n{err[-3000:]}"
              for name, (rc, _, err) in zip(("process 0", "process 1", "reference"), results) if rc != 0]
    assert not failed, f"after {elapsed:.0f} s (timeout {TIMEOUT:.0f} s):\n" + "\n".join(failed)

    meta = [json.loads(Path(o + ".json").read_text()) for o in outs]
    got = [dict(np.load(o + ".npz")) for o in outs]
    ref = got.pop()
    # the cluster: 2 processes, each with 2 of the 4 global devices, the mesh over all 4
    for i, m in enumerate(meta[:2]):
        assert m["process_index"] == i and m["process_count"] == 2
        assert m["devices"] == 4 and m["local_devices"] == 2
        assert m["b1"]["n_devices"] == 4 and m["b2"]["n_devices"] == 4  # seed_mesh() and "auto"
        assert m["b1"]["block"] == 1 and m["b2"]["block"] == 2
        assert m["gathered"] > 0  # the results left through process_allgather
    assert meta[2]["process_count"] == 1 and meta[2]["b1"]["n_devices"] == 1 and meta[2]["gathered"] == 0
    # one progress bar, on the first process only
    assert f"study {N_SEEDS} seeds" in results[0][2] and f"study {N_SEEDS} seeds" not in results[1][2]

    seed_major = ("params0", "params1", "status", "cost", "iterations", "history", "n_fun", "n_grad",
                  "ok", "stats_derivs", "stats_constants")
    for g in got:
        # every process holds the whole result (all the seeds, not its own devices' share) ...
        assert set(g) == set(ref) | {k.replace("b1_", "b2_", 1) for k in ref if "_stats_" not in k}
        for k, v in g.items():
            assert v.shape == ref["b1_" + k[3:]].shape, k
        for tag in ("b1", "b2"):
            for name in seed_major:
                if f"{tag}_{name}" in g:
                    assert g[f"{tag}_{name}"].shape[0] == N_SEEDS, f"{tag}_{name}"
            assert g[f"{tag}_callback_cost"].shape[1] == N_SEEDS
        # ... the same one on both processes, bit for bit
        for k in g:
            np.testing.assert_array_equal(g[k], got[0][k], err_msg=k)
        for tag in ("b1", "b2"):
            for name in ("status", "iterations", "n_fun", "n_grad", "ok"):
                np.testing.assert_array_equal(g[f"{tag}_{name}"], ref[f"b1_{name}"], err_msg=f"{tag}_{name}")
            for i in (0, 1):
                assert _rel_params(g[f"{tag}_params{i}"], ref[f"b1_params{i}"]) <= REL
            for name in ("cost", "history", "callback_cost"):
                _assert_rel(g[f"{tag}_{name}"], ref[f"b1_{name}"], f"{tag}_{name}")
        for name in ("derivs", "constants", "seed_avg", "seed_std", "pooled_avg", "sample_bands"):
            _assert_rel(g[f"b1_stats_{name}"], ref[f"b1_stats_{name}"], f"b1_stats_{name}")
        # with the reference's block (1: a lax.map over single seeds) and no communication inside
        # the run, every seed does the same arithmetic as unsharded - measured here: the same bits.
        # But the sharded executable is another XLA program (shard_map, 2 blocks per device
        # against 6), free to fuse and order differently: the counts exactly, every float within
        # the REL that SCG's amplification of rounding stays under (test_study.CFG), elementwise
        # where an entry's own size is the scale, norm-wise for the weights
        for k in ref:
            if ref[k].dtype.kind in "biu":
                np.testing.assert_array_equal(g[k], ref[k], err_msg=k)
            elif "_params" in k:
                assert _rel_params(g[k], ref[k]) <= REL, k
            else:
                _assert_rel(g[k], ref[k], k)
