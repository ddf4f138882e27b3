"""``butterfly-robot`` command line: parse, call the library, print or write.

Exit codes: 0 success, 1 the run ended without success (e.g. the ball left the
frame), 2 bad input (usage, configuration or geometry error).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from butterfly_robot._version import __version__
from butterfly_robot.errors import ButterflyError

__all__ = ["main"]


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
    try:
        return int(args.func(args))
    except (ButterflyError, FileExistsError, ValueError) as exc:
        print(f"butterfly-robot {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
