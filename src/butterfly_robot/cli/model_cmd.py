"""The ``geometry`` command: shape facts of the frame and ball."""

from __future__ import annotations

import argparse
from collections.abc import Callable
from typing import Any

from butterfly_robot.cli._output import print_json, print_table


def _cmd_geometry(args: argparse.Namespace) -> int:
    from butterfly_robot.config import load_config
    from butterfly_robot.model import Robot

    cfg = load_config(args.config)
    summary = Robot(cfg.params).geometry.summary().to_dict()
    if args.json:
        print_json({**summary, "notes": list(cfg.notes)})
    else:
        print_table(f"Geometry of the {summary['shape']} frame", summary)
        for note in cfg.notes:
            print(f"note: {note}")
    return 0


def register(sub: Any, common: Callable[[argparse.ArgumentParser], None]) -> None:
    """Add ``geometry``."""
    p = sub.add_parser("geometry", help="shape facts of the frame and ball")
    common(p)
    p.set_defaults(func=_cmd_geometry)
