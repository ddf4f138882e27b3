"""``butterfly-robot`` command line: parse, call the library, print or write.

Exit codes: 0 success, 1 the run ended without success (e.g. the ball left the
frame), 2 bad input (usage, configuration or geometry error).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from typing import Any

from butterfly_robot._version import __version__
from butterfly_robot.errors import ButterflyError

__all__ = ["main"]


def _print_json(data: dict[str, Any]) -> None:
    from butterfly_robot.io import to_jsonable

    print(json.dumps(to_jsonable(data), indent=2, allow_nan=False))


def _print_table(title: str, data: dict[str, Any]) -> None:
    print(title)
    width = max(len(k) for k in data)
    for k, v in data.items():
        if isinstance(v, float):
            v = f"{v:.6g}"
        print(f"  {k:<{width}}  {v}")


def _cmd_geometry(args: argparse.Namespace) -> int:
    from butterfly_robot.config import load_config
    from butterfly_robot.model import Robot

    cfg = load_config(args.config)
    summary = Robot(cfg.params).geometry.summary().to_dict()
    if args.json:
        _print_json({**summary, "notes": list(cfg.notes)})
    else:
        _print_table(f"Geometry of the {summary['shape']} frame", summary)
        for note in cfg.notes:
            print(f"note: {note}")
    return 0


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

    p = sub.add_parser("geometry", help="shape facts of the frame and ball")
    common(p)
    p.set_defaults(func=_cmd_geometry)

    from butterfly_robot.cli import commands

    commands.register(sub, common)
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
