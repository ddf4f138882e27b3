"""``export-controller``: the designed controller and observer as C99."""

from __future__ import annotations

import argparse
from collections.abc import Callable
from pathlib import Path
from typing import Any

from butterfly_robot.cli._output import print_summary


def _cmd_export(args: argparse.Namespace) -> int:
    from butterfly_robot.config import load_config
    from butterfly_robot.deploy import ExportSettings, export_controller
    from butterfly_robot.io import prepare_output_dir
    from butterfly_robot.simulation.closed_loop import loop_options

    cfg = load_config(args.config)
    prepare_output_dir(Path(args.out), force=args.force)
    opts = loop_options(cfg.loop, realistic=True)
    settings = ExportSettings(
        control_rate=args.control_rate if args.control_rate is not None else opts.control_rate,
        torque_limit=cfg.hardware.torque_limit,
        safe_torque=args.safe_torque,
        camera_timeout=args.camera_timeout,
        max_latency=args.max_latency,
        y_limit=args.y_limit,
    )
    text = Path(args.config).read_text(encoding="utf-8") if args.config else ""
    sources = export_controller(
        cfg, args.out, settings=settings, force=args.force, config_text=text
    )
    d = sources.description
    summary = {
        "folder": str(args.out),
        "files": sorted(sources.files),
        "control_rate_hz": settings.control_rate,
        "torque_limit_Nm": settings.torque_limit,
        "safe_torque_Nm": settings.safe_torque,
        "camera_timeout_s": settings.camera_timeout,
        "max_latency_s": settings.max_latency,
        "offset_free": d["offset_free"],
        "floquet_abs_max": d["design"]["floquet_abs_max"],
        "launch_state": d["launch_state"],
    }
    print_summary(summary, args.json)
    if not args.json:
        print(f"wrote {args.out}/ (build it with `make -C {args.out}`)")
    return 0


def register(sub: Any, common: Callable[[argparse.ArgumentParser], None]) -> None:
    """Add ``export-controller``."""
    p = sub.add_parser(
        "export-controller",
        help="write the designed controller and observer as a C99 library",
        description="Write the controller `stabilize` designs (gains for the torque held at "
        "the control rate), the realistic loop's observer with its offset-free part, and "
        "their safe states as plain C99 (docs/controller_c_api.md).",
    )
    common(p)
    p.add_argument("--out", required=True, metavar="DIR", help="folder to write (new)")
    p.add_argument(
        "--force",
        action="store_true",
        help="replace DIR if this package wrote it (never other files)",
    )
    p.add_argument(
        "--control-rate",
        type=float,
        default=None,
        metavar="HZ",
        help="control steps per second (default: [loop] control_rate_hz or 1000)",
    )
    p.add_argument(
        "--safe-torque",
        type=float,
        default=0.0,
        metavar="NM",
        help="torque sent in a fault (default 0)",
    )
    p.add_argument(
        "--camera-timeout",
        type=float,
        default=0.05,
        metavar="S",
        help="fault when no camera frame was captured for this long (default 0.05)",
    )
    p.add_argument(
        "--max-latency",
        type=float,
        default=0.05,
        metavar="S",
        help="oldest camera frame the observer can use (default 0.05)",
    )
    p.add_argument(
        "--y-limit",
        type=float,
        default=0.5,
        metavar="RAD",
        help="fault when the estimated |y| exceeds it (default 0.5)",
    )
    p.set_defaults(func=_cmd_export)
