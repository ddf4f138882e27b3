"""``export-controller``: the designed controller and observer as C99."""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from butterfly_robot.cli._output import print_summary


def _cmd_export(args: argparse.Namespace) -> int:
    from butterfly_robot.config import load_config
    from butterfly_robot.deploy import export_controller, export_settings
    from butterfly_robot.io import prepare_output_dir

    cfg = load_config(args.config)
    prepare_output_dir(Path(args.out), force=args.force)
    settings = export_settings(
        cfg,
        control_rate=args.control_rate,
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


def _cmd_replay(args: argparse.Namespace) -> int:
    from butterfly_robot.config import load_config
    from butterfly_robot.deploy.replay import replay
    from butterfly_robot.io import prepare_output_dir, write_folder
    from butterfly_robot.logs import read_log
    from butterfly_robot.loop import loop_options

    cfg = load_config(args.config)
    if args.out:
        prepare_output_dir(Path(args.out), force=args.force)
    opts = loop_options(cfg.loop, realistic=True)
    counts = opts.observer_settings().encoder_counts
    run = read_log(args.log, encoder_rad_per_count=2 * math.pi / counts)
    use_c = False if args.no_c else None
    result = replay(
        run, cfg, exported=args.exported, use_c=use_c, camera_latency=args.camera_latency
    )
    if args.out:
        write_folder(Path(args.out), result.save, force=args.force)
    print_summary(result.summary(), args.json)
    if args.out and not args.json:
        print(f"wrote {args.out}/replay.csv, replay.json, replay.png")
    problem = result.disagreement()
    if problem is not None:
        # The replay ran, but its two controllers are not the same controller.
        print(f"butterfly-robot replay: {problem}", file=sys.stderr, flush=True)
        return 1
    return 0


def register(sub: Any, common: Callable[[argparse.ArgumentParser], None]) -> None:
    """Add ``export-controller`` and ``replay``."""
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

    p = sub.add_parser(
        "replay",
        help="run a recorded run through the observer and controller (package and C)",
        description="Feed a recorded run (CSV or key=value log, docs/logs.md) tick by tick to "
        "the package's observer and controller and to the exported C library, and compare "
        "their torques with the logged one.",
    )
    common(p)
    p.add_argument("--log", required=True, metavar="FILE", help="the recorded run")
    p.add_argument(
        "--exported",
        metavar="DIR",
        default=None,
        help="an exported controller folder (default: export --config's motion)",
    )
    p.add_argument("--no-c", action="store_true", help="only the package's controller")
    p.add_argument(
        "--camera-latency",
        type=float,
        default=None,
        metavar="S",
        help="latency of frames without a capture time (default [loop] or 0.008)",
    )
    p.add_argument(
        "--out",
        metavar="DIR",
        default=None,
        help="write replay.csv, replay.json and replay.png there (new folder)",
    )
    p.add_argument(
        "--force",
        action="store_true",
        help="replace DIR if this package wrote it (never other files)",
    )
    p.set_defaults(func=_cmd_replay)
