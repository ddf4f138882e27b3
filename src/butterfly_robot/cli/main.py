"""``butterfly-robot`` command line: parse, call the library, print or write.

Exit codes (also in ``docs/reliability.md``):

===  ==================================================================================
0    success
1    the run ended without success (e.g. the ball left the frame, no feasible design)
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

from butterfly_robot._version import __version__
from butterfly_robot.errors import ButterflyError

__all__ = ["EXIT_BROKEN_PIPE", "EXIT_INTERRUPTED", "main"]

#: Exit code after Ctrl-C (128 + SIGINT).
EXIT_INTERRUPTED = 130
#: Exit code when standard output was closed by its reader (128 + SIGPIPE).
EXIT_BROKEN_PIPE = 141


def _build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="butterfly-robot",
        description="Model, plan, simulate and stabilize the Butterfly robot.",
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    def common(p: argparse.ArgumentParser) -> None:
        p.add_argument("--config", metavar="FILE", help="TOML configuration (default: thesis)")
        p.add_argument("--json", action="store_true", help="print one JSON object on stdout")

    from butterfly_robot.cli import (
        bench_cmd,
        model_cmd,
        planning_cmd,
        report_cmd,
        simulation_cmd,
    )

    for module in (model_cmd, planning_cmd, simulation_cmd, report_cmd, bench_cmd):
        module.register(sub, common)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the console script; returns the exit code."""
    parser = _build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "command", None):
        parser.print_help()
        return 0

    def fail(msg: str, code: int) -> int:
        print(f"butterfly-robot {args.command}: {msg}", file=sys.stderr, flush=True)
        return code

    try:
        code = int(args.func(args))
        sys.stdout.flush()
        return code
    except KeyboardInterrupt:
        return fail("interrupted", EXIT_INTERRUPTED)
    except BrokenPipeError:
        # The reader went away: say nothing more, and keep Python's exit flush quiet too.
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return EXIT_BROKEN_PIPE
    except MemoryError:
        return fail("error: out of memory; ask for less (a shorter run, fewer points)", 3)
    except RuntimeError as exc:
        return fail(f"error: {exc}", 3)
    except (ButterflyError, ValueError) as exc:
        return fail(f"error: {exc}", 2)
    except OSError as exc:
        where = f" ({exc.filename})" if exc.filename else ""
        return fail(f"error: {exc.strerror or exc}{where}", 3)


if __name__ == "__main__":
    sys.exit(main())
