"""The command line called in-process, as a subprocess would see it.

``run_cli("fit", path, "--iterations", 5)`` calls :func:`aeroderiv_jax.cli.main` with the
arguments as strings, stdout and stderr captured, in ``cwd`` if given, and returns a
``subprocess.CompletedProcess`` (returncode, stdout, stderr). The command's own contract (one line
on stderr and exit 2 for bad input, no traceback) is the same as for ``python -m aeroderiv_jax``:
``main`` catches everything a process would otherwise print a traceback for, and
``tests/test_cli_fit.py::test_a_real_process_keeps_the_contract`` checks the process itself.
In-process calls reuse the programs the test session has already compiled, which a new process
would compile (or load) again.
"""

from __future__ import annotations

import contextlib
import io
import subprocess
import traceback


def run_cli(*args, cwd=None) -> subprocess.CompletedProcess:
    from aeroderiv_jax.cli import main

    argv = [str(a) for a in args]
    out, err = io.StringIO(), io.StringIO()
    with contextlib.ExitStack() as stack:
        if cwd is not None:
            stack.enter_context(contextlib.chdir(cwd))
        stack.enter_context(contextlib.redirect_stdout(out))
        stack.enter_context(contextlib.redirect_stderr(err))
        try:
            rc = main(argv)
        except SystemExit as e:  # argparse: usage errors (2) and --help (0)
            rc = e.code if isinstance(e.code, int) else (0 if e.code is None else 1)
        except Exception:  # what a process would show as a traceback
            traceback.print_exc(file=err)
            rc = 1
    return subprocess.CompletedProcess(argv, rc, out.getvalue(), err.getvalue())
