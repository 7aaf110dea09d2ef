"""Ctrl-C under `aeroderiv fit` (a real subprocess, SIGINT during compilation and during
training), the output folder a failed run leaves (none), the plain progress line, and the
reproduction's criteria and measurements."""

import json
import os
import signal
import subprocess
import sys
import threading
import time

import pytest


#: The child starts as a shell starts a command: SIGINT at its default disposition and unblocked,
#: whatever the test process has (a pytest-xdist worker, a test that left SIGINT ignored: both
#: survive exec, and a child that inherits them never sees the Ctrl-C these tests send). Done in
#: a small launcher that then execs the command, not in a ``preexec_fn``: that makes subprocess
#: fork the test process, and JAX (multithreaded once initialised) warns at every fork, an error
#: under this project's warning filter.
_LAUNCH = ("import os, signal, sys; signal.signal(signal.SIGINT, signal.SIG_DFL); "
           "signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT}); "
           "os.execv(sys.executable, [sys.executable, '-m', 'aeroderiv_jax', *sys.argv[1:]])")


def _start_fit(flight, out, *extra):
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    return subprocess.Popen([sys.executable, "-c", _LAUNCH, "fit", str(flight), "-o", str(out),
                             *map(str, extra)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, env=env)


def _interrupt_when(proc, stream: str, mark: str, delay: float, timeout=600):
    """Send SIGINT `delay` s after `mark` appears on the process's `stream`; return (rc, stdout,
    stderr, a line for failure messages: the child's signal mask and when the SIGINT went)."""
    text = {"stdout": [], "stderr": []}
    seen = threading.Event()

    def read(name):
        s = getattr(proc, name)
        for ch in iter(lambda: s.read(1), ""):
            text[name].append(ch)
            if name == stream and not seen.is_set() and mark in "".join(text[name][-2000:]):
                seen.set()

    ts = [threading.Thread(target=read, args=(n,), daemon=True) for n in text]
    for t in ts:
        t.start()
    t0 = time.monotonic()
    assert seen.wait(timeout), "".join(text["stderr"])[-2000:]
    t_mark = time.monotonic() - t0
    time.sleep(delay)
    if proc.poll() is not None:
        pytest.fail(f"the child ended (rc {proc.returncode}) before the SIGINT, {t_mark:.1f} s + "
                    f"{delay} s after start: {''.join(text['stderr'])[-1000:]}")
    try:  # for the failure message only (the child may end in between)
        with open(f"/proc/{proc.pid}/status") as f:
            mask = " ".join(ln.split()[0] + ln.split()[1] for ln in f if ln.startswith(("SigBlk", "SigIgn")))
    except OSError:
        mask = "signal mask not readable"
    proc.send_signal(signal.SIGINT)
    proc.wait(timeout)
    for t in ts:
        t.join(30)
    proc.stdout.close()
    proc.stderr.close()
    info = f"[the child: {mask}; SIGINT sent {t_mark:.1f} + {delay} s after start]"
    return proc.returncode, "".join(text["stdout"]), "".join(text["stderr"]), info


@pytest.fixture(scope="module")
def flight_csv(tmp_path_factory):
    path = tmp_path_factory.mktemp("flight") / "flight.csv"
    r = subprocess.run([sys.executable, "-m", "aeroderiv_jax", "simulate", "-o", str(path), "--seed", "3",
                        "--noise", "none", "--manoeuvres", "ail,rud"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    return path


@pytest.mark.slow
def test_ctrl_c_during_compilation_leaves_no_folder(flight_csv, tmp_path):
    out = tmp_path / "fit"
    p = _start_fit(flight_csv, out, "--iterations", 3000, "--seeds", 2)
    rc, _, err, info = _interrupt_when(p, "stdout", "training 2 seed(s)", 0.3)
    assert rc == 130, err + info
    lines = [ln for ln in err.strip().splitlines() if ln.strip()]
    assert lines == ["aeroderiv fit: interrupted before any result was written"], err + info
    assert not out.exists(), info


@pytest.mark.slow
def test_ctrl_c_during_training_writes_marked_results(flight_csv, tmp_path):
    out = tmp_path / "fit"
    p = _start_fit(flight_csv, out, "--iterations", 20000, "--seeds", 2)
    # the plain progress line (stderr is a pipe) opens when training starts
    rc, stdout, err, info = _interrupt_when(p, "stderr", "20000 iterations ...", 4.0)
    assert rc == 130, err + info
    assert "Traceback" not in err and "interrupted after" in err.strip().splitlines()[-1]
    assert "\r" not in err  # no bar redraws on a pipe
    for name in ("derivatives.json", "train.json"):
        assert json.loads((out / name).read_text())["interrupted"] is True, name
    assert (out / "derivatives.md").read_text().splitlines()[0].startswith("**Interrupted")
    from aeroderiv_jax._store import load_model

    saved = load_model(out / "model.npz")
    assert saved.training["interrupted"] is True
    train = json.loads((out / "train.json").read_text())
    assert max(max(r) for r in train["iterations"]) < 20000
    assert all(s == "INTERRUPTED" or s == 4 for r in train["status"] for s in r)


def test_a_folder_made_by_a_failed_run_is_taken_away(tmp_path):
    from aeroderiv_jax._io import atomic_write_text, prepare_output_dir, remove_created_dirs_if_empty

    kept = tmp_path / "given"
    kept.mkdir()
    prepare_output_dir(kept)                    # the user's own empty folder stays
    prepare_output_dir(tmp_path / "a" / "b")    # made here, still empty: goes, with its parent
    full = prepare_output_dir(tmp_path / "c")   # made here, written into: stays
    atomic_write_text(full / "x.txt", "x")
    removed = remove_created_dirs_if_empty()
    assert tmp_path / "a" in removed
    assert kept.is_dir() and not (tmp_path / "a").exists() and (full / "x.txt").is_file()


@pytest.mark.slow
def test_bad_channel_fails_before_any_folder(flight_csv, tmp_path):
    from aeroderiv_jax.cli import main

    for cmd in ("fit", "study"):
        out = tmp_path / cmd
        assert main([cmd, str(flight_csv), "--outputs", "CY,Cq", "-o", str(out)]) == 2
        assert not out.exists()


def test_plain_progress_is_one_line(capsys):
    from aeroderiv_jax.train._loop import _PlainProgress

    bar = _PlainProgress(100, "train scg")
    bar.update(50)
    bar.set_postfix(cost="1e-3")
    bar.close(interrupted=True)
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "interrupted at 50/100" in err and "cost=1e-3" in err


def test_twin_criteria_and_measurements():
    from aeroderiv_jax.reproduce._checks import check_role, reproduction_outcome

    assert check_role("PDM (exact CG channels) Cl_p within 1% of truth", False) == "criterion"
    assert check_role("PDM (raw-sensor path, paper chain) Cl_p within 1% of truth", False) == "measurement"
    assert check_role("PDM (raw-sensor path, matched chain) Cl_p within 1% of truth or the noise bound",
                      False) == "criterion"
    assert check_role("PDM Cl_p RSTD within 0.1 pt", True) == "criterion"

    class Cfg:
        iterations = 3000

    checks = {"checks": [
        {"check": "PDM (exact CG channels) Cl_p within 1% of truth", "ok": True, "role": "criterion"},
        {"check": "PDM (raw-sensor path, paper chain) Cl_p within 1% of truth", "ok": False,
         "role": "measurement"}]}
    out = reproduction_outcome(checks, Cfg, real=False)
    assert out["exit_code"] == 0 and out["reproduced"]
    checks["checks"][0]["ok"] = False
    assert reproduction_outcome(checks, Cfg, real=False)["exit_code"] == 1
    Cfg.iterations = 20  # a shortened run: reported, not decided
    assert reproduction_outcome(checks, Cfg, real=False)["exit_code"] == 0
