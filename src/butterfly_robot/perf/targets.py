"""The second performance issue's targets, measured in one process (``bench``).

Each entry of :func:`measure_targets` names its target, the measured value with its
unit and whether the target is met on this machine. Times are the fastest of
``repeats`` runs where a run is short (the machine's noise only adds), a single run
where it takes seconds.
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass
from typing import Any

__all__ = ["BENCH_MOTION", "Target", "measure_targets", "targets_table"]

#: The motion of ``examples/robust_orbit.toml`` (sine VHC, launch at varphi = 0), on the
#: default robot: the realistic loop's benchmark, because it rolls for the whole run.
BENCH_MOTION = {"vhc": {"family": "sine", "c": 0.3}, "launch": {"varphi": 0.0, "varphi_dot": 7.5}}
#: The command line in a new process, whatever the environment's PATH.
_CLI = (sys.executable, "-m", "butterfly_robot.cli.main")
#: Runs of the realistic Monte-Carlo target.
REALISTIC_RUNS = 200


@dataclass(frozen=True)
class Target:
    """One target: ``measured`` (in ``unit``) against ``limit``; ``met`` if not above."""

    name: str
    limit: float
    measured: float
    unit: str
    how: str

    @property
    def met(self) -> bool:
        return math.isfinite(self.measured) and self.measured <= self.limit

    def to_dict(self) -> dict[str, Any]:
        return {**asdict(self), "met": self.met}


def _fastest(fn: Callable[[], Any], repeats: int) -> float:
    best = math.inf
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t)
    return best


def _cli_time(args: list[str], repeats: int) -> float:
    """Fastest wall time of ``butterfly-robot ARGS`` in a new process (s)."""

    def run() -> None:
        subprocess.run(
            [*_CLI, *args],
            capture_output=True,
            check=True,
        )

    return _fastest(run, repeats)


def _bench_config() -> Any:
    from butterfly_robot.config import RobotConfig

    return RobotConfig.from_dict(BENCH_MOTION)


def measure_targets(
    repeats: int = 3,
    *,
    heavy: bool = False,
    progress: Callable[[str], None] | None = None,
) -> list[Target]:
    """Measure every target; ``heavy`` adds the designs and a full ``reproduce``
    (minutes)."""
    from butterfly_robot.config import RobotConfig
    from butterfly_robot.control import stabilizer_from_config
    from butterfly_robot.loop import loop_options
    from butterfly_robot.planning import plan
    from butterfly_robot.planning.reduced import on_constraint
    from butterfly_robot.simulation.closed_loop import simulate_closed_loop
    from butterfly_robot.studies.robustness import RobustnessSpec, run_robustness

    say = progress or (lambda s: None)
    out: list[Target] = []
    say("targets: start-up of the command line")
    out.append(
        Target(
            "--version", 0.15, _cli_time(["--version"], repeats), "s", "butterfly-robot --version"
        )
    )
    out.append(
        Target("geometry", 0.5, _cli_time(["geometry"], repeats), "s", "butterfly-robot geometry")
    )

    say("targets: plan, warm")
    cfg0 = RobotConfig()
    plan(cfg0)
    out.append(
        Target(
            "plan, warm process",
            0.05,
            _fastest(lambda: plan(cfg0), max(repeats, 5)),
            "s",
            "planning.plan(RobotConfig())",
        )
    )

    say("targets: realistic loop, 20 s")
    cfg = _bench_config()
    stab = stabilizer_from_config(cfg, control_rate=1000.0)
    x0 = on_constraint(stab.reduced, cfg.launch.varphi, cfg.launch.varphi_dot)
    opts = loop_options(cfg.loop, realistic=True, duration=20.0, mu=0.6)
    runs: list[Any] = []

    def realistic() -> None:
        runs.append(simulate_closed_loop(stab.robot, stab.controller, x0, opts))

    realistic()  # the library is built outside the timing
    call = _fastest(realistic, max(repeats, 5))
    loop = min(r.wall_time for r in runs[1:])
    how = "simulate_closed_loop, 20 s of examples/robust_orbit.toml's motion, 5 % mismatch"
    out.append(Target("realistic 20 s run, loop only", 0.04, loop, "s", how))
    out.append(Target("realistic 20 s run, whole call", 0.04, call, "s", how))

    say(f"targets: {REALISTIC_RUNS} realistic runs")
    spec = RobustnessSpec(
        runs=REALISTIC_RUNS, theta_error=0.05, speed_error=0.1, mismatch=0.05, mu=0.6
    )
    workers = os.cpu_count() or 1
    start = time.perf_counter()
    with ProcessPoolExecutor(max_workers=workers) as ex:
        run_robustness(cfg, spec, executor=ex)
    batch = time.perf_counter() - start
    out.append(
        Target(
            f"{REALISTIC_RUNS} realistic runs on {workers} cores",
            5.0,
            batch,
            "s",
            "run_robustness on a process pool, worker start-up included",
        )
    )
    if heavy:
        out.extend(_heavy_targets(say))
    return out


def _heavy_targets(say: Callable[[str], None]) -> list[Target]:
    from butterfly_robot.config import RobotConfig
    from butterfly_robot.model import Robot
    from butterfly_robot.planning.design import design_vhc
    from butterfly_robot.studies.recommend import recommend_motion

    out = []
    say("targets: one sine-family design")
    start = time.perf_counter()
    design_vhc(Robot().dynamics, "sine", "friction", parallel=True)
    out.append(
        Target(
            "sine-family design",
            5.0,
            time.perf_counter() - start,
            "s",
            "design_vhc(family='sine', objective='friction', parallel=True): design-vhc",
        )
    )
    say("targets: the robust design")
    start = time.perf_counter()
    recommend_motion(RobotConfig(), parallel=True)
    out.append(
        Target(
            "robust design",
            60.0,
            time.perf_counter() - start,
            "s",
            "recommend_motion(RobotConfig(), parallel=True): design-vhc --robust",
        )
    )
    say("targets: full reproduce (a minute or more)")
    with tempfile.TemporaryDirectory() as tmp:
        start = time.perf_counter()
        subprocess.run(
            [*_CLI, "reproduce", "--out", f"{tmp}/report"],
            capture_output=True,
            check=True,
        )
        out.append(
            Target(
                "full reproduce",
                20.0,
                time.perf_counter() - start,
                "s",
                "butterfly-robot reproduce --out DIR",
            )
        )
    return out


def targets_table(targets: list[Target]) -> list[str]:
    """Text rows: name, measured, limit, met."""
    rows = [f"{'target':<36} {'measured':>10} {'limit':>8}  met"]
    for t in targets:
        rows.append(
            f"{t.name:<36} {t.measured:>9.3g}{t.unit:<1} {t.limit:>7.3g}{t.unit:<1}  "
            f"{'yes' if t.met else 'no'}"
        )
    return rows
