"""``butterfly-robot`` command line: parse, call the library, print or write.

Exit codes (also in ``docs/reliability.md``):

===  ==================================================================================
0    success
1    the run ended without success: its verdict is not ``held``; a ``robustness`` study
     held fewer than ``--min-held`` of its runs (default 0.99) or none; a ``replay``
     whose exported C and package torques disagree; no feasible design, ...
2    bad input: usage, configuration, geometry, or a refused output path
3    the work could not be done: file system error (read-only, full disk), out of
     memory, a numerical method that did not converge, a compiler that failed
130  interrupted (Ctrl-C, SIGINT)
141  standard output closed early (``butterfly-robot plan | head -1``); nothing printed
===  ==================================================================================
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence
from typing import TextIO

from butterfly_robot._interrupt import EXIT_INTERRUPTED as _EXIT_INTERRUPTED
from butterfly_robot._version import __version__
from butterfly_robot.errors import ButterflyError

__all__ = ["EXIT_BROKEN_PIPE", "EXIT_INTERRUPTED", "main"]

#: Exit code after Ctrl-C (128 + SIGINT).
EXIT_INTERRUPTED = _EXIT_INTERRUPTED
#: Exit code when standard output was closed by its reader (128 + SIGPIPE).
EXIT_BROKEN_PIPE = 141


def _build_parser() -> argparse.ArgumentParser:
    from butterfly_robot._cache import cache_location

    parser = argparse.ArgumentParser(
        prog="butterfly-robot",
        description="Model, plan, simulate and stabilize the Butterfly robot.",
        epilog=(
            f"Compiled libraries are cached in {cache_location()} ($BUTTERFLY_ROBOT_CACHE, "
            "else $XDG_CACHE_HOME/butterfly-robot, else ~/.cache/butterfly-robot); a damaged "
            "entry is rebuilt. Exit codes: 0 success, 1 run without success, 2 bad input, "
            "3 could not be done (I/O, memory, numerics), 130 interrupted, 141 output closed. "
            "See docs/reliability.md."
        ),
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    def common(p: argparse.ArgumentParser) -> None:
        p.add_argument("--config", metavar="FILE", help="TOML configuration (default: thesis)")
        p.add_argument("--json", action="store_true", help="print one JSON object on stdout")

    from butterfly_robot.cli import (
        bench_cmd,
        deploy_cmd,
        identify_cmd,
        model_cmd,
        planning_cmd,
        report_cmd,
        simulation_cmd,
    )

    for module in (
        model_cmd,
        planning_cmd,
        simulation_cmd,
        deploy_cmd,
        identify_cmd,
        report_cmd,
        bench_cmd,
    ):
        module.register(sub, common)
    return parser


def _show_warning(
    message: Warning | str,
    category: type[Warning],
    filename: str,
    lineno: int,
    file: TextIO | None = None,
    line: str | None = None,
) -> None:
    # One line per warning for people, not the source location.
    print(f"butterfly-robot: warning: {message}", file=sys.stderr, flush=True)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the console script; returns the exit code."""
    import warnings

    warnings.showwarning = _show_warning
    parser = _build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "command", None):
        parser.print_help()
        return 0

    def fail(msg: str, code: int) -> int:
        print(f"butterfly-robot {args.command}: {msg}", file=sys.stderr, flush=True)
        return code

    from butterfly_robot import _interrupt

    _interrupt.install()
    try:
        code = int(args.func(args))
        _interrupt.check()
        sys.stdout.flush()
        return code
    except BrokenPipeError:
        # The reader went away: say nothing more, and keep Python's exit flush quiet too.
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return EXIT_BROKEN_PIPE
    except BaseException as exc:
        # C code (CasADi, ctypes) can turn a KeyboardInterrupt into another exception.
        if isinstance(exc, KeyboardInterrupt) or _interrupt.requested():
            return fail("interrupted", EXIT_INTERRUPTED)
        if isinstance(exc, MemoryError):
            return fail("error: out of memory; ask for less (a shorter run, fewer points)", 3)
        if isinstance(exc, RuntimeError):
            return fail(f"error: {exc}", 3)
        if isinstance(exc, ButterflyError | ValueError):
            return fail(f"error: {exc}", 2)
        if isinstance(exc, OSError):
            where = f" ({exc.filename})" if exc.filename else ""
            return fail(f"error: {exc.strerror or exc}{where}", 3)
        raise


if __name__ == "__main__":
    sys.exit(main())
