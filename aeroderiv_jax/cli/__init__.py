"""The ``aeroderiv`` command line: the only place that parses arguments.

Each subcommand lives in its own module ``aeroderiv_jax/cli/_<name>.py`` with a function
``register(subparsers)`` that adds its parser and sets ``func`` (called with the parsed args;
returns an exit code or None). Errors of the toolkit (:class:`AeroderivError`) and missing files
end in one line on stderr and exit code 2, never a traceback; Ctrl-C ends with code 130.
"""

from __future__ import annotations

import argparse
import importlib
import sys
import warnings

from .._errors import AeroderivError
from .._version import __version__

# subcommand modules, in the order --help lists them
_COMMANDS = ("simulate", "data", "eem", "fit", "derive", "reproduce", "study", "discover")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="aeroderiv",
        description="Stability and control derivatives from flight data with neural networks "
        "(the neural partial differential method) and the equation-error baseline.",
    )
    parser.add_argument("--version", action="version", version=f"aeroderiv_jax {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in _COMMANDS:
        try:
            mod = importlib.import_module(f"{__name__}._{name}")
        except ModuleNotFoundError as e:
            if e.name == f"{__name__}._{name}":
                continue  # subcommand not available in this build
            raise
        mod.register(sub)
    return parser


def _enable_x64(args) -> None:
    import jax

    if not getattr(args, "float32", False):
        jax.config.update("jax_enable_x64", True)


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        _enable_x64(args)
        with warnings.catch_warnings():
            # a warning is one line naming the command, not a source path and a code line
            warnings.showwarning = lambda message, *a, **k: print(
                f"aeroderiv {args.command}: warning: {message}", file=sys.stderr)
            rc = args.func(args)
        return int(rc or 0)
    except AeroderivError as e:
        print(f"aeroderiv {args.command}: error: {e}", file=sys.stderr)
        return 2
    except FileNotFoundError as e:
        print(f"aeroderiv {args.command}: error: {e.filename or e}: file not found", file=sys.stderr)
        return 2
    except (IsADirectoryError, PermissionError) as e:
        print(f"aeroderiv {args.command}: error: {e.filename or e}: {e.strerror}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"aeroderiv {args.command}: interrupted (files already written are complete; "
              "nothing half-written is left)", file=sys.stderr)
        return 130
    except BrokenPipeError:  # output piped into e.g. `head`
        import os

        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
