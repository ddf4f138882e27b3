"""The ``simulate`` sub-command."""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

CONTROLLERS = ("none", "feedforward")


class _Progress:
    """Progress on stderr, shown only once a run has taken more than a second."""

    def __init__(self) -> None:
        self.shown = False

    def __call__(self, t: float, duration: float) -> None:
        self.shown = True
        print(f"\rsimulating: t = {t:8.3f} / {duration:g} s", end="", file=sys.stderr, flush=True)

    def close(self) -> None:
        if self.shown:
            print(file=sys.stderr)


def _cmd_simulate(args: argparse.Namespace) -> int:
    from butterfly_robot.cli.main import _print_json
    from butterfly_robot.config import load_config
    from butterfly_robot.model import Robot
    from butterfly_robot.planning import ReducedDynamics
    from butterfly_robot.simulation import (
        FeedForward,
        SimulationOptions,
        ZeroTorque,
        on_constraint,
        simulate,
    )

    cfg = load_config(args.config)
    out_dir = None
    if args.out:
        out_dir = Path(args.out)
        if out_dir.exists() and any(out_dir.iterdir()) and not args.force:
            raise FileExistsError(
                f"output folder {str(out_dir)!r} exists and is not empty; pass --force to overwrite"
            )
    robot = Robot(cfg.params)
    reduced = ReducedDynamics(robot.dynamics, cfg.vhc)
    controller = FeedForward(reduced) if args.controller == "feedforward" else ZeroTorque()
    progress = _Progress() if (not args.json or args.progress) else None
    opts = SimulationOptions(
        duration=args.duration,
        rtol=args.rtol,
        atol=args.rtol,
        mu=args.mu,
        torque_limit=args.torque_limit,
        check_contact=not args.no_contact_check,
        progress=progress,
    )
    x0 = on_constraint(reduced, cfg.launch.varphi, cfg.launch.varphi_dot)
    result = simulate(robot, controller, x0, opts, reduced=reduced)
    if progress is not None:
        progress.close()
    summary = result.summary()
    summary.pop("events")
    if out_dir is not None:
        # Write into a fresh sibling folder, then move it into place: a failed write
        # never leaves a half-filled output folder.
        out_dir.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}.", dir=out_dir.parent))
        try:
            result.save(tmp, "run")
            if out_dir.exists():
                shutil.rmtree(out_dir)
            tmp.rename(out_dir)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
    if args.json:
        _print_json(summary)
    else:
        for k, v in summary.items():
            print(f"  {k:<32} {v:.6g}" if isinstance(v, float) else f"  {k:<32} {v}")
        if out_dir is not None:
            print(f"wrote {out_dir}/run.csv, run.npz, run.json")
    return 0 if result.success else 1


def register(sub: Any, common: Callable[[argparse.ArgumentParser], None]) -> None:
    """Add ``simulate``."""
    p = sub.add_parser("simulate", help="simulate the full robot")
    common(p)
    p.add_argument("--controller", choices=CONTROLLERS, default="feedforward")
    p.add_argument("--duration", type=float, default=5.0, metavar="S", help="seconds (default 5)")
    p.add_argument("--rtol", type=float, default=1e-9, help="integrator tolerance (default 1e-9)")
    p.add_argument("--mu", type=float, default=None, help="friction coefficient for the slip check")
    p.add_argument("--torque-limit", type=float, default=None, metavar="NM")
    p.add_argument("--no-contact-check", action="store_true", help="do not stop when F_n <= 0")
    p.add_argument("--out", metavar="DIR", help="write run.csv, run.npz, run.json into DIR")
    p.add_argument("--force", action="store_true", help="overwrite a non-empty --out folder")
    p.add_argument("--progress", action="store_true", help="show progress even with --json")
    p.set_defaults(func=_cmd_simulate)
