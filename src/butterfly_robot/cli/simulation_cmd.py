"""The simulation commands: ``simulate``, ``stabilize`` and ``robustness``.

When a command that judges runs succeeds (``docs/reliability.md``, exit codes): it
exits 0 only when its runs held the orbit (verdict ``held``) at the share it requires,
and 1 otherwise. ``simulate`` judges one run, which must be held. ``robustness``
requires at least ``--min-held`` of its runs held (default :data:`MIN_HELD`, 0.99: the
99 % the package aims at); a study in which no run is held, or a run was lost with its
worker, never succeeds.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from butterfly_robot.cli._cluster import add_cluster_arguments
from butterfly_robot.cli._output import Progress, print_summary

CONTROLLERS = ("none", "feedforward", "stabilizing")
#: Integrator tolerance of ``simulate`` (rtol = atol).
DEFAULT_RTOL = 1e-9
#: Default share of held runs a ``robustness`` study needs to exit 0 (``--min-held``):
#: the 99 % of runs the package aims at on every robot.
MIN_HELD = 0.99


_LOOP_FLAGS = {
    "control_rate": "control_rate",
    "camera_rate": "camera_rate",
    "camera_latency": "camera_latency",
    "camera_noise": "camera_noise",
    "encoder_counts": "encoder_counts",
    "saturation": "torque_limit",
    "coulomb": "coulomb",
    "coulomb_backward": "coulomb_backward",
    "viscous": "viscous",
    "sigma_acc": "sigma_acc",
    "disturbance_sigma": "disturbance_sigma",
    "radius_std": "radius_std",
    "seed": "seed",
}


def _loop_overrides(args: argparse.Namespace) -> dict[str, Any]:
    from butterfly_robot.loop import Mismatch

    kw = {field: getattr(args, flag) for flag, field in _LOOP_FLAGS.items()}
    if args.mismatch is not None:
        kw["mismatch"] = Mismatch(args.mismatch, args.mismatch, args.mismatch)
    return {k: v for k, v in kw.items() if v is not None}


def _load(args: argparse.Namespace) -> Any:
    """The config of ``--config``, with ``--friction-limit`` and ``--i-saturation`` in its
    ``[control]`` table."""
    from dataclasses import replace

    from butterfly_robot.config import load_config

    cfg = load_config(args.config)
    control = cfg.control
    if args.friction_limit is not None:
        control = replace(control, friction_limit=args.friction_limit)
    if args.i_saturation is not None:
        # 0 on the command line turns off a bound the config sets.
        control = replace(control, i_saturation=args.i_saturation or None)
    return cfg if control is cfg.control else replace(cfg, control=control)


def _add_friction_limit(p: argparse.ArgumentParser) -> None:
    """The torque-law options of ``[control]`` that ``simulate`` and ``robustness`` share."""
    p.add_argument(
        "--friction-limit",
        type=float,
        metavar="MU",
        help="clip the stabilizing torque to keep |F_s| <= MU F_n on the controller's model "
        "(overrides [control] friction_limit; e.g. the friction coefficient minus a margin)",
    )
    p.add_argument(
        "--i-saturation",
        type=float,
        metavar="F",
        help="bound the feedback on a ball too fast at F times the orbit's largest "
        "varphi_dot^2 (overrides [control] i_saturation; e.g. 0.08; 0: linear)",
    )


def _cmd_simulate(args: argparse.Namespace) -> int:
    from butterfly_robot.io import prepare_output_dir, write_folder
    from butterfly_robot.simulation import (
        FeedForward,
        SimulationOptions,
        ZeroTorque,
        on_constraint,
        simulate,
    )

    cfg = _load(args)
    if args.out:
        prepare_output_dir(Path(args.out), force=args.force)
    progress = Progress() if (not args.json or args.progress) else None
    overrides = _loop_overrides(args)
    from butterfly_robot.loop import TUNING_KEYS

    parts = set(cfg.loop) - set(TUNING_KEYS)
    sampled = args.realistic or bool(overrides) or bool(parts) or args.exported is not None
    if sampled and args.controller != "stabilizing":
        raise ValueError(
            "the realistic loop (--realistic and its flags) needs --controller stabilizing"
        )
    opts = None
    if sampled:
        from butterfly_robot.loop import loop_options

        # The sampled loop steps RK4 at the control rate and clamps the torque: the ideal
        # loop's tolerance and end-the-run limit do not exist there.
        if args.rtol is not None:
            raise ValueError(
                "--rtol sets the ideal loop's integrator; the realistic loop steps RK4 at "
                "the control rate (set --control-rate)"
            )
        if args.torque_limit is not None:
            raise ValueError(
                "--torque-limit ends an ideal-loop run at the limit; the realistic loop "
                "clamps the torque instead: use --saturation NM"
            )
        opts = loop_options(
            cfg.loop,
            realistic=args.realistic,
            duration=args.duration,
            mu=args.mu,
            progress=progress,
            compiled=args.compiled,
            check_contact=not args.no_contact_check,
            # With --out, what the controller received and sent goes to
            # run_measurements.csv, the log `replay` reads.
            record_measurements=bool(args.out),
            **overrides,
        )
    controller: Any
    if args.controller == "stabilizing":
        from butterfly_robot.control import stabilizer_from_config

        # Gains for the loop that runs: the torque held at its control rate, or continuous.
        rate = None if opts is None else opts.control_rate
        stab = stabilizer_from_config(cfg, control_rate=rate)
        robot, reduced, controller = stab.robot, stab.reduced, stab.controller
    else:
        from butterfly_robot.model import Robot
        from butterfly_robot.planning import ReducedDynamics

        robot = Robot(cfg.params)
        reduced = ReducedDynamics(robot.dynamics, cfg.vhc)
        controller = FeedForward(reduced) if args.controller == "feedforward" else ZeroTorque()
    x0 = on_constraint(reduced, cfg.launch.varphi, cfg.launch.varphi_dot * (1 + args.speed_error))
    x0[0] += args.theta_error
    if opts is not None:
        from butterfly_robot.simulation.closed_loop import simulate_closed_loop

        exported = None
        if args.exported is not None:
            from butterfly_robot.deploy import ExportedController

            # Software in the loop: the exported C library estimates and commands.
            exported = ExportedController(args.exported)
        result = simulate_closed_loop(robot, controller, x0, opts, exported=exported)
    else:
        sim_opts = SimulationOptions(
            duration=args.duration,
            rtol=args.rtol if args.rtol is not None else DEFAULT_RTOL,
            atol=args.rtol if args.rtol is not None else DEFAULT_RTOL,
            mu=args.mu,
            torque_limit=args.torque_limit,
            check_contact=not args.no_contact_check,
            progress=progress,
            compiled=args.compiled,
        )
        result = simulate(robot, controller, x0, sim_opts, reduced=reduced)
    if progress is not None:
        progress.close()
    from butterfly_robot.simulation.verdict import judge, with_verdict

    limit = opts.torque_limit if opts is not None else sim_opts.torque_limit
    verdict = judge(
        result, reduced, (cfg.launch.varphi, cfg.launch.varphi_dot), cfg.hold, torque_limit=limit
    )
    result = with_verdict(result, verdict)
    summary = result.summary()
    summary.pop("events")
    import numpy as np

    if args.controller == "stabilizing" and np.all(np.isfinite(result.states[-1])):
        xi = robot.dynamics.to_internal(result.states[-1])
        summary["transverse_error_final"] = stab.controller.transverse_internal(xi).tolist()
    if args.out:

        def write(folder: Path) -> None:
            result.save(folder, "run")

        write_folder(Path(args.out), write, force=args.force)
    print_summary(summary, args.json)
    if args.out and not args.json:
        extra = ", run_measurements.csv" if result.measurements is not None else ""
        print(f"wrote {args.out}/run.csv, run.npz, run.json{extra}")
    # Exit 0 only when the orbit was held: a run that "completed" off the orbit is no success.
    return 0 if verdict.held else 1


def _cmd_stabilize(args: argparse.Namespace) -> int:
    from butterfly_robot.config import load_config
    from butterfly_robot.control import stabilizer_from_config
    from butterfly_robot.planning import nominal_orbit

    cfg = load_config(args.config)
    if args.control_rate is not None:
        from butterfly_robot.control.sampled import check_control_rate

        check_control_rate(args.control_rate, "`--control-rate`")
    stab = stabilizer_from_config(cfg, control_rate=args.control_rate)
    orbit = nominal_orbit(stab.reduced, cfg.launch.varphi, cfg.launch.varphi_dot)
    summary = stab.design.summary()
    on_frame = bool(orbit.summary()["stays_on_frame"])
    summary["orbit_stays_on_frame"] = on_frame
    summary["normal_force_min_N"] = float(orbit.normal_force.min())
    # Floquet stability of an orbit the ball cannot follow is no design: say so.
    summary["usable"] = bool(stab.design.stable and on_frame)
    print_summary(summary, args.json)
    if not on_frame and not args.json:
        print(
            "the orbit leaves the frame (F_n <= 0 on it): the ball cannot follow it, whatever "
            "the feedback; change the VHC or the launch speed"
        )
    return 0 if summary["usable"] else 1


def _cmd_robustness(args: argparse.Namespace) -> int:
    from butterfly_robot._checks import real
    from butterfly_robot.studies.robustness import RobustnessSpec, run_robustness

    min_held = real(
        "min_held", args.min_held, lo=0.0, hi=1.0, error=ValueError, label="`--min-held`"
    )
    cfg = _load(args)
    spec = RobustnessSpec(
        runs=args.runs,
        seed=args.seed,
        duration=args.duration,
        theta_error=args.theta_error,
        speed_error=args.speed_error,
        mismatch=args.mismatch
        if args.mismatch is not None
        else (0.0 if args.loop == "continuous" else RobustnessSpec.mismatch),
        mu=args.mu,
        loop=args.loop,
    )
    from butterfly_robot.cluster import ClusterSettings, study_executor
    from butterfly_robot.studies.robustness import check_study

    cluster = ClusterSettings(scheduler=args.scheduler, workers=args.workers)
    check_study(cfg, spec)  # before a cluster starts
    progress = Progress("runs") if (not args.json or args.progress) else None
    with study_executor(cluster) as executor:
        res = run_robustness(cfg, spec, executor=executor, progress=progress)
    if progress is not None:
        progress.close()
    summary = res.summary()
    summary["executor"] = cluster.describe()
    print_summary(summary, args.json)
    if res.lost:
        print(
            f"error: {len(res.lost)} of {spec.runs} runs were lost with their workers "
            "(listed under `lost`); they count as not held",
            file=sys.stderr,
        )
        return 1
    held = res.table.count("held")
    if held == 0 or res.success_rate < min_held:
        print(
            f"butterfly-robot robustness: {held} of {spec.runs} runs held "
            f"({res.success_rate:.1%}), below --min-held {min_held:g}: the study did not "
            "succeed (exit 1)",
            file=sys.stderr,
        )
        return 1
    return 0


def register(sub: Any, common: Callable[[argparse.ArgumentParser], None]) -> None:
    """Add ``simulate``, ``stabilize`` and ``robustness``."""
    p = sub.add_parser("simulate", help="simulate the full robot")
    common(p)
    p.add_argument("--controller", choices=CONTROLLERS, default="feedforward")
    p.add_argument("--duration", type=float, default=5.0, metavar="S", help="seconds (default 5)")
    p.add_argument(
        "--rtol",
        type=float,
        default=None,
        help=f"integrator tolerance of the ideal loop, rtol = atol (default {DEFAULT_RTOL:g})",
    )
    p.add_argument("--mu", type=float, default=None, help="friction coefficient for the slip check")
    p.add_argument(
        "--torque-limit",
        type=float,
        default=None,
        metavar="NM",
        help="end the run when |u| reaches it (ideal loop)",
    )
    p.add_argument("--no-contact-check", action="store_true", help="do not stop when F_n <= 0")
    p.add_argument(
        "--compiled",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="run in compiled C (default: if a C compiler is found; cached on disk)",
    )
    p.add_argument(
        "--theta-error",
        type=float,
        default=0.0,
        metavar="RAD",
        help="initial error of theta off the VHC",
    )
    p.add_argument(
        "--speed-error",
        type=float,
        default=0.0,
        metavar="REL",
        help="relative error of the launch speed",
    )
    g = p.add_argument_group("realistic loop (with --controller stabilizing)")
    g.add_argument(
        "--exported",
        metavar="DIR",
        default=None,
        help="software in the loop: the controller exported to DIR (export-controller), "
        "built with the system C compiler, runs in place of the package's observer and "
        "controller",
    )
    g.add_argument(
        "--realistic",
        action="store_true",
        help="camera, encoder, observer, friction, saturation and 5%% mismatch",
    )
    g.add_argument("--control-rate", type=float, metavar="HZ")
    g.add_argument("--camera-rate", type=float, metavar="HZ")
    g.add_argument("--camera-latency", type=float, metavar="S")
    g.add_argument("--camera-noise", type=float, metavar="M")
    g.add_argument("--encoder-counts", type=int, metavar="N")
    g.add_argument("--saturation", type=float, metavar="NM", help="torque saturation")
    g.add_argument("--coulomb", type=float, metavar="NM", help="axle Coulomb friction")
    g.add_argument(
        "--coulomb-backward",
        type=float,
        metavar="NM",
        help="axle Coulomb friction while theta_dot < 0 (default: --coulomb)",
    )
    g.add_argument("--viscous", type=float, metavar="NMS", help="axle viscous friction")
    g.add_argument(
        "--mismatch",
        type=float,
        metavar="REL",
        help="plant ball mass, J_f and ball radius off by this fraction",
    )
    g.add_argument("--sigma-acc", type=float, metavar="RAD_S2", help="observer model uncertainty")
    g.add_argument(
        "--disturbance-sigma",
        type=float,
        metavar="NM_RT_S",
        help="offset-free observer: disturbance torque random walk (N m/sqrt(s)); 0: off",
    )
    g.add_argument(
        "--radius-std",
        type=float,
        metavar="REL",
        help="observer also estimates the ball radius, prior std of its relative error "
        "(e.g. 0.05); 0: off",
    )
    g.add_argument("--seed", type=int, help="seed of the camera noise")
    _add_friction_limit(p)
    p.add_argument("--out", metavar="DIR", help="write run.csv, run.npz, run.json into DIR")
    p.add_argument(
        "--force",
        action="store_true",
        help="replace an earlier output in --out (only a folder the package wrote)",
    )
    p.add_argument("--progress", action="store_true", help="show progress even with --json")
    p.set_defaults(func=_cmd_simulate)

    p = sub.add_parser("stabilize", help="transverse linearization and periodic Riccati design")
    common(p)
    p.add_argument(
        "--control-rate",
        type=float,
        default=None,
        metavar="HZ",
        help="design for the torque held at this rate (sampled-data multipliers); "
        "default: continuous feedback",
    )
    p.set_defaults(func=_cmd_stabilize)

    p = sub.add_parser("robustness", help="Monte-Carlo study of the realistic stabilized loop")
    common(p)
    p.add_argument(
        "--runs", type=int, default=200, help="runs of the study (default 200, at most 10^6)"
    )
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--duration", type=float, default=20.0, metavar="S")
    p.add_argument("--theta-error", type=float, default=0.02, metavar="RAD")
    p.add_argument("--speed-error", type=float, default=0.02, metavar="REL")
    p.add_argument(
        "--mismatch",
        type=float,
        metavar="REL",
        help="plant mismatch bound (default 0.05; 0 with --loop continuous)",
    )
    p.add_argument("--mu", type=float, default=0.6)
    p.add_argument(
        "--loop",
        choices=("realistic", "sampled", "continuous"),
        default="realistic",
        help="realistic loop, sampled ideal loop, or the fast continuous native loop",
    )
    p.add_argument(
        "--min-held",
        type=float,
        default=MIN_HELD,
        metavar="FRACTION",
        help=f"exit 0 only if at least this share of the runs is held (default {MIN_HELD:g}); "
        "a study with no run held exits 1 whatever it is",
    )
    p.add_argument("--progress", action="store_true", help="show progress even with --json")
    _add_friction_limit(p)
    add_cluster_arguments(p)
    p.set_defaults(func=_cmd_robustness)
