"""The planning commands: ``plan``, ``analyze-vhc`` and ``design-vhc``."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from typing import Any

from butterfly_robot.cli._cluster import add_cluster_arguments
from butterfly_robot.cli._output import print_json
from butterfly_robot.errors import ConfigError

#: Most random plants of ``design-vhc --robust-samples``: each is evaluated at every
#: point the design tries, beside the 16 corners and the nominal plant (21 plants with
#: the default 4); 1000 make each evaluation about 50 times the default's.
MAX_ROBUST_SAMPLES = 1000


def _cmd_plan(args: argparse.Namespace) -> int:
    from butterfly_robot.config import load_config
    from butterfly_robot.io import check_new_file
    from butterfly_robot.planning import plan

    for flag, path in (("--export-csv", args.export_csv), ("--export-json", args.export_json)):
        if path:
            check_new_file(path, flag)
    cfg = load_config(args.config)
    result = plan(cfg, points=args.points)
    if args.export_csv:
        if result.orbit is None:
            raise ConfigError(f"no orbit to export: {result.message}")
        result.orbit.to_csv(args.export_csv)
    if args.export_json:
        if result.orbit is None:
            raise ConfigError(f"no orbit to export: {result.message}")
        result.orbit.to_json(args.export_json, metadata={"config": cfg.to_dict()})
    if args.json:
        print_json(result.to_dict())
    else:
        print(result.report)
        if result.orbit is not None:
            for k, v in result.orbit.summary().items():
                print(f"  {k:<32} {v:.6g}" if isinstance(v, float) else f"  {k:<32} {v}")
        print(result.message)
    # Exit 0 only for a motion this robot can run: on the frame and within [hardware].
    return 0 if result.within_hardware else 1


def _parse_range(text: str) -> tuple[float, float]:
    try:
        lo, hi = (float(s) for s in text.split(":"))
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"--c-range must look like 0:0.6 (two numbers separated by ':'), got {text!r}"
        ) from None
    return lo, hi


def _cmd_analyze_vhc(args: argparse.Namespace) -> int:
    from butterfly_robot.config import load_config
    from butterfly_robot.model import Robot
    from butterfly_robot.planning import sine_admissible_interval

    cfg = load_config(args.config)
    res = sine_admissible_interval(Robot(cfg.params).dynamics, args.c_range, points=args.points)
    data = res.to_dict()
    if args.json:
        print_json(data)
    else:
        print(f"sine family Theta = varphi - c sin(2 varphi), c in {list(res.c_range)}")
        if not res.intervals:
            print("  no admissible c in the range")
        for lo, hi in res.intervals:
            print(f"  admissible: {lo:.6f} <= c <= {hi:.6f}")
        print(f"  closed form (exact geometry): c < {res.exact_bounds[1]:.6f}")
        if res.thesis_bounds is not None:
            print(f"  thesis eq. 4.29 (R -> 0):     c < {res.thesis_bounds[1]:.6f}")
    return 0


def _design_progress(evaluations: int) -> None:
    if evaluations % 10 == 0:
        print(f"\r  {evaluations} candidates evaluated", end="", file=sys.stderr, flush=True)


def _cmd_design_vhc(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from butterfly_robot.config import load_config, save_config
    from butterfly_robot.io import check_new_file
    from butterfly_robot.model import Robot
    from butterfly_robot.planning import plan
    from butterfly_robot.planning.design import DesignConstraints, design_vhc

    if args.export:
        check_new_file(args.export, "--export")
    cfg = load_config(args.config)
    hw = cfg.hardware
    torque_limit = args.torque_limit if args.torque_limit is not None else hw.torque_limit
    mu_max = args.mu_max
    robust = None
    if args.robust:
        from butterfly_robot._checks import integer, real
        from butterfly_robot.planning.robust import MismatchSet

        rel = real("mismatch_set", args.mismatch_set, lo=0.0, hi=0.3, label="`--mismatch-set`")
        robust = MismatchSet(
            rel,
            rel,
            rel,
            rel,
            samples=integer(
                "robust_samples",
                args.robust_samples,
                lo=0,
                hi=MAX_ROBUST_SAMPLES,
                label="`--robust-samples`",
            ),
            launch_error=real(
                "launch_error", args.launch_error, lo=0.0, hi=0.5, label="`--launch-error`"
            ),
        )
        if mu_max is None:
            mu_max = hw.friction_coefficient - hw.friction_margin
        fraction = real(
            "torque_fraction",
            args.torque_fraction,
            lo=0.0,
            hi=1.0,
            lo_open=True,
            label="`--torque-fraction`",
        )
        torque_limit = torque_limit * fraction
    cons = DesignConstraints(
        normal_force_margin=args.normal_force_margin,
        mu_max=mu_max,
        torque_limit=torque_limit,
        alpha_margin=args.alpha_margin,
        period_min=args.period_min,
        period_max=args.period_max,
        speed_margin=args.speed_margin,
        pattern=not args.no_pattern,
        weights=(args.weights[0], args.weights[1], args.weights[2]),
    )
    from butterfly_robot.cluster import ClusterSettings, study_executor

    # The COBYLA runs go to the workers (a local process pool by default); the result
    # is the serial one.
    with study_executor(ClusterSettings(args.scheduler, args.workers)) as executor:
        res = design_vhc(
            Robot(cfg.params).dynamics,
            args.family,
            args.objective,
            cons,
            harmonics=args.harmonics,
            max_evaluations=args.max_evaluations,
            robust=robust,
            progress=_design_progress if robust is not None and not args.json else None,
            parallel=True,
            executor=executor,
        )
    if robust is not None and not args.json:
        print(file=sys.stderr)  # end the progress line
    data = res.to_dict()
    if res.success and res.vhc is not None:
        from butterfly_robot.config import LaunchState

        found = replace(cfg, vhc=res.vhc, launch=LaunchState(0.0, res.launch_speed))
        data["plan"] = plan(found).to_dict()
        if args.export:
            save_config(found, args.export)
    if args.json:
        print_json(data)
    else:
        print(res.message)
        if res.success:
            print(f"  VHC: {res.vhc}")
            print(f"  launch speed: {res.launch_speed:.6g} rad/s")
            for k, v in res.metrics.items():
                print(f"  {k:<20} {v:.6g}")
            if args.export:
                print(f"wrote {args.export}")
    return 0 if res.success and res.converged else 1


def register(sub: Any, common: Callable[[argparse.ArgumentParser], None]) -> None:
    """Add ``plan``, ``analyze-vhc`` and ``design-vhc``."""
    p = sub.add_parser("plan", help="VHC feasibility and nominal orbit")
    common(p)
    p.add_argument("--export-csv", metavar="FILE", help="write the orbit samples as CSV")
    p.add_argument("--export-json", metavar="FILE", help="write the orbit samples as JSON")
    p.add_argument("--points", type=int, default=501, help="orbit samples (default 501)")
    p.set_defaults(func=_cmd_plan)

    p = sub.add_parser("analyze-vhc", help="admissible c interval of the sine family")
    common(p)
    p.add_argument("--c-range", type=_parse_range, default=(0.0, 0.6), metavar="LO:HI")
    p.add_argument("--points", type=int, default=61, help="scan points (default 61)")
    p.set_defaults(func=_cmd_analyze_vhc)

    p = sub.add_parser("design-vhc", help="optimize a VHC family and the launch speed")
    common(p)
    p.add_argument("--family", choices=("sine", "fourier", "atan"), default="sine")
    p.add_argument("--harmonics", type=int, default=2, help="terms of fourier/atan (default 2)")
    p.add_argument(
        "--objective",
        # planning.design.OBJECTIVES, spelled out: the CLI imports no model to parse.
        choices=("peak_speed", "friction", "torque", "weighted", "hold"),
        default="friction",
        help="what to minimize (default friction); hold, with --robust: the largest "
        "distance of any plant's nearest orbit from the planned one",
    )
    p.add_argument(
        "--weights",
        type=float,
        nargs=3,
        default=(1.0, 1.0, 1.0),
        metavar=("SPEED", "FRICTION", "TORQUE"),
        help="for --objective weighted",
    )
    p.add_argument("--normal-force-margin", type=float, default=0.0, metavar="N")
    p.add_argument("--mu-max", type=float, default=None)
    p.add_argument(
        "--torque-limit",
        type=float,
        default=None,
        metavar="NM",
        help="largest |u| on the orbit (default: [hardware] torque_limit_Nm, 0.1)",
    )
    p.add_argument("--alpha-margin", type=float, default=0.0)
    p.add_argument("--period-min", type=float, default=None, metavar="S")
    p.add_argument("--period-max", type=float, default=None, metavar="S")
    p.add_argument(
        "--speed-margin",
        type=float,
        default=1.0,
        metavar="RAD_S",
        help="smallest varphi_dot on the orbit (default 1 rad/s)",
    )
    p.add_argument(
        "--no-pattern", action="store_true", help="do not require the centre/saddle pattern"
    )
    p.add_argument(
        "--max-evaluations",
        type=int,
        default=300,
        metavar="N",
        help="COBYLA iterations per start (default 300)",
    )
    g = p.add_argument_group(
        "robust design (every plant of a mismatch set keeps the margins of [hardware])"
    )
    g.add_argument(
        "--robust",
        action="store_true",
        help="optimize the worst plant of the mismatch set; --mu-max defaults to "
        "[hardware] friction_coefficient - friction_margin",
    )
    g.add_argument(
        "--mismatch-set",
        type=float,
        default=0.05,
        metavar="REL",
        help="relative error of ball mass, radius, inertia and frame inertia (default 0.05)",
    )
    g.add_argument(
        "--launch-error",
        type=float,
        default=0.0,
        metavar="REL",
        help="launch speed error each plant must absorb unaided (default 0)",
    )
    g.add_argument(
        "--torque-fraction",
        type=float,
        default=0.5,
        metavar="F",
        help="|u| at most this fraction of the torque limit on every plant (default 0.5)",
    )
    g.add_argument(
        "--robust-samples",
        type=int,
        default=4,
        metavar="N",
        help="random plants besides the nominal one and the 16 corners (default 4)",
    )
    add_cluster_arguments(p)
    p.add_argument("--export", metavar="FILE", help="write the found VHC and launch as TOML")
    p.set_defaults(func=_cmd_design_vhc)
