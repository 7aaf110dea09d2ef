"""The command line's persistent compilation cache: on by default in the folder it documents,
a second identical run adds nothing to it (it compiled nothing new), and both ways of turning it
off leave no folder behind."""

import os
import subprocess
import sys

import pytest

from aeroderiv_jax.cli import compile_cache_dir


def _simulate(out, env):
    e = dict(os.environ)
    e.update(env)
    r = subprocess.run([sys.executable, "-m", "aeroderiv_jax", *map(str, out)], capture_output=True,
                       text=True, env=e, timeout=600)
    assert r.returncode == 0, r.stderr
    return r


def _entries(d):
    return sorted(os.listdir(d))


@pytest.mark.slow
def test_second_run_compiles_nothing(tmp_path):
    cache = tmp_path / "cache"
    args = ("simulate", "--seed", 3, "--noise", "none", "--manoeuvres", "ail", "-o")
    _simulate((*args, tmp_path / "a.csv"), {"AERODERIV_CACHE_DIR": str(cache)})
    first = _entries(cache)
    assert first, "the first run stored no compiled program"
    _simulate((*args, tmp_path / "b.csv"), {"AERODERIV_CACHE_DIR": str(cache)})
    assert _entries(cache) == first
    # the same results either way
    assert (tmp_path / "a.csv").read_text() == (tmp_path / "b.csv").read_text()


def test_cache_off_by_flag_and_by_environment(tmp_path, monkeypatch):
    import argparse

    import jax

    from aeroderiv_jax.cli import _enable_compile_cache, build_parser

    before = jax.config.jax_compilation_cache_dir
    assert build_parser().parse_args(["--no-compile-cache", "eem", "x.csv"]).no_compile_cache
    for how, env, flag in (("flag", {}, True), ("env", {"AERODERIV_COMPILE_CACHE": "0"}, False)):
        cache = tmp_path / f"cache_{how}"
        monkeypatch.setenv("AERODERIV_CACHE_DIR", str(cache))
        for k, v in env.items():
            monkeypatch.setenv(k, v)
        _enable_compile_cache(argparse.Namespace(no_compile_cache=flag))
        assert not cache.exists(), how
        assert jax.config.jax_compilation_cache_dir == before, how


def test_cache_dir_resolution(monkeypatch, tmp_path):
    monkeypatch.delenv("AERODERIV_COMPILE_CACHE", raising=False)
    monkeypatch.setenv("AERODERIV_CACHE_DIR", str(tmp_path / "x"))
    assert compile_cache_dir() == str(tmp_path / "x")
    monkeypatch.delenv("AERODERIV_CACHE_DIR")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert compile_cache_dir() == os.path.join(str(tmp_path / "xdg"), "aeroderiv_jax", "xla")
    monkeypatch.delenv("XDG_CACHE_HOME")
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert compile_cache_dir() == os.path.join(str(tmp_path / "home"), ".cache", "aeroderiv_jax", "xla")
    for off in ("0", "off", "no", "false", "OFF"):
        monkeypatch.setenv("AERODERIV_COMPILE_CACHE", off)
        assert compile_cache_dir() is None
