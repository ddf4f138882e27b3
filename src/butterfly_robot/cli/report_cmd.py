"""The report commands: ``reproduce`` (the main job) and ``animate``."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from butterfly_robot.cli._cluster import add_cluster_arguments


def _cmd_reproduce(args: argparse.Namespace) -> int:
    import time

    from butterfly_robot.config import load_config
    from butterfly_robot.report import reproduce

    start = time.perf_counter()

    def say(msg: str) -> None:
        print(f"reproduce {time.perf_counter() - start:6.1f} s  {msg}", file=sys.stderr, flush=True)

    from butterfly_robot.cluster import ClusterSettings, study_executor

    cluster = ClusterSettings(scheduler=args.scheduler, workers=args.workers)
    with study_executor(cluster) as executor:
        res = reproduce(
            load_config(args.config),
            args.out,
            quick=args.quick,
            force=args.force,
            export=args.export,
            progress=say,
            executor=executor,
            runs=args.runs,
            candidate_runs=args.candidate_runs,
        )
    print(f"wrote {res.out}/index.html ({res.wall_time:.1f} s); open it in a browser")
    rec = res.summary.get("recommended") or {}
    if rec.get("found"):
        mc = rec.get("robustness") or {}
        held, runs = (mc.get("verdicts") or {}).get("held", 0), mc.get("runs", 0)
        verdict = (rec.get("realistic") or {}).get("verdict")
        # The count, not a rounded percentage: 197 of 200 is neither 98 % nor 99 %.
        sel = rec.get("candidates")
        if sel:
            kept = sel["candidates"][sel["kept"]]
            print(
                f"hold stage: kept the {kept['source']} of {len(sel['candidates'])} "
                f"candidates ({kept['held']} of {kept['runs']} runs held, k99 "
                f"{_k(kept['hold_factor']['k99'])})"
            )
        print(
            f"recommended motion: {rec['config']['vhc']}, launch "
            f"{rec['config']['launch']['varphi_dot']:.6g} rad/s; long realistic run {verdict}, "
            f"Monte-Carlo: {held} of {runs} runs held ({100 * held / max(runs, 1):.1f} %)"
        )
        if args.export:
            print(f"wrote {args.export}")
        return 0
    # A valid robot with no admissible motion is a result (the page says why), not bad
    # input: exit 1 (docs/reliability.md).
    print(f"no recommended motion: {(rec.get('design') or {}).get('message')}")
    return 1


def _k(v: float | None) -> str:
    return "inf" if v is None else f"{v:.3g}"


def _cmd_animate(args: argparse.Namespace) -> int:
    from butterfly_robot.config import RobotConfig, load_config
    from butterfly_robot.errors import ConfigError
    from butterfly_robot.io import check_new_file
    from butterfly_robot.model import Robot
    from butterfly_robot.report import write_animation
    from butterfly_robot.simulation import SimulationResult

    check_new_file(args.out, "--out")
    run = SimulationResult.load(args.run)
    recorded = run.metadata.get("parameters")
    own = None
    if isinstance(recorded, dict):
        try:
            own = RobotConfig.from_dict(recorded).params
        except ConfigError:
            own = None  # a custom shape is recorded by name only
    if args.config is not None:
        params = load_config(args.config).params
        if own is not None and own != params:
            raise ConfigError(
                f"the run {args.run!r} was made on another robot than --config {args.config!r} "
                "describes; drop --config to draw the run's own robot"
            )
    elif own is not None:
        params = own
    else:
        raise ConfigError(
            f"the run {args.run!r} does not record a robot that can be rebuilt; pass --config"
        )
    out = write_animation(Robot(params), run, Path(args.out), label=Path(args.run).stem)
    print(f"wrote {out}")
    return 0


def register(sub: Any, common: Callable[[argparse.ArgumentParser], None]) -> None:
    """Add ``reproduce`` and ``animate``."""
    p = sub.add_parser("reproduce", help="the main job: run the whole study, write an HTML report")
    p.add_argument("--config", metavar="FILE", help="TOML configuration (default: thesis)")
    p.add_argument("--out", metavar="DIR", default="report", help="report folder (default: report)")
    p.add_argument("--quick", action="store_true", help="short runs (about a minute)")
    p.add_argument(
        "--export",
        metavar="FILE",
        help="write the recommended motion as a config (a new file; also in DIR/recommended.toml)",
    )
    p.add_argument(
        "--runs",
        type=int,
        default=None,
        metavar="N",
        help="runs of the recommended motion's realistic Monte-Carlo (default 200; 4 with --quick)",
    )
    p.add_argument(
        "--candidate-runs",
        type=int,
        default=None,
        metavar="N",
        help="realistic runs of each candidate motion of the hold stage, the same draws "
        "for each; the lowest k99 is recommended, within 0.1 the first in the design's "
        "order (default 50; 2 with --quick; 0: no "
        "stage, the design's optimum)",
    )
    add_cluster_arguments(p)
    p.add_argument(
        "--force",
        action="store_true",
        help="replace an earlier report in --out (only a folder the package wrote: "
        "a folder with files of yours is refused)",
    )
    p.set_defaults(func=_cmd_reproduce)

    p = sub.add_parser("animate", help="animate a saved run as GIF, MP4 (ffmpeg) or HTML")
    p.add_argument(
        "--config",
        metavar="FILE",
        help="TOML configuration of the run's robot (default: the one recorded in the run)",
    )
    p.add_argument("--run", metavar="FILE", required=True, help="a run's .json or .npz file")
    p.add_argument(
        "--out",
        metavar="FILE",
        required=True,
        help="robot.gif, robot.mp4 or robot.html (a new file: never overwritten)",
    )
    p.set_defaults(func=_cmd_animate)
