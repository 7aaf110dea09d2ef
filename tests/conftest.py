"""Test configuration: float64 once for the whole suite, the ATTAS data location, fixed keys."""

import os
from pathlib import Path

# small least-squares problems run far faster single-threaded on 2 cores (measured: a 1553 x 8 QR
# took 8-80 ms with default threads under load, 0.3 ms with one)
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

# opt-in check that no test depends on this host's vector units (tests/README.md):
# AERODERIV_TEST_MAX_ISA=SSE4_2 appends --xla_cpu_max_isa=SSE4_2 to XLA_FLAGS before jax starts,
# so that XLA (and the subprocesses the tests start) compile for that instruction set. Unset: no
# change.
if os.environ.get("AERODERIV_TEST_MAX_ISA"):
    os.environ["XLA_FLAGS"] = " ".join(
        [os.environ.get("XLA_FLAGS", ""), f"--xla_cpu_max_isa={os.environ['AERODERIV_TEST_MAX_ISA']}"]
    ).strip()

# the command line keeps compiled programs in a persistent cache (cli._enable_compile_cache);
# the tests give it a folder of their own for the session, shared by the CLI subprocesses they
# start (so that a program one of them compiled is not compiled again), never the user's cache
if "AERODERIV_CACHE_DIR" not in os.environ:
    import atexit
    import shutil
    import tempfile

    _cache = tempfile.mkdtemp(prefix="aeroderiv-test-xla-")
    os.environ["AERODERIV_CACHE_DIR"] = _cache
    atexit.register(shutil.rmtree, _cache, ignore_errors=True)

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)
# the same cache for the tests' own programs: the two test workers (pytest-xdist) and the CLI and
# notebook processes the tests start share what any of them compiled; a cached program is the
# same executable, so no result changes
jax.config.update("jax_compilation_cache_dir", os.environ["AERODERIV_CACHE_DIR"])
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)

import pytest  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def pytest_report_header(config):
    flags = os.environ.get("XLA_FLAGS")
    return f"XLA_FLAGS: {flags}" if flags else None


def attas_dir() -> Path:
    return Path(os.environ.get("AERODERIV_ATTAS_DIR", ROOT.parent / "shared" / "data" / "attas"))


@pytest.fixture(scope="session")
def attas_path() -> Path:
    d = attas_dir()
    if not (d / "fAttasElv1.mat").is_file():
        pytest.skip(f"ATTAS records not found in {d} (set AERODERIV_ATTAS_DIR)")
    return d


@pytest.fixture
def key():
    return jax.random.PRNGKey(0)
