"""How much of the realistic loop's misses the ball radius explains, and what knowing
the plant would buy.

    python examples/radius_budget.py [--runs 200] [--config FILE] [--friction-limit MU]
                                     [--sigma-acc S]

The README's realistic study (20 s runs, |y0| <= 0.05 rad, +-10 % launch speed,
+-5 % mismatch of ball mass, frame inertia and ball radius, mu = 0.6, seed 0) of
examples/recommended_defaults.toml, each case with the same draws:

* ``full``: the study itself;
* ``radius only`` / ``mass and J_f only``: the drawn mismatch with the other
  parameters' errors set to 0;
* ``controller knows the plant``: the full mismatch, but the controller and observer
  are designed for each run's own plant (its parameters known exactly). Its verdict
  is given twice: against the nominal orbit (the motion planned for the model, as
  every other case) and against that plant's own orbit of the same VHC and launch.

The last case bounds what a controller that identifies the plant on line (for
example the ball radius from the camera's radial distance) could reach with this
motion. About 3 minutes on 2 cores for 200 runs (the last case designs a controller
per run).
"""

from __future__ import annotations

import argparse
import json
from collections import Counter
from dataclasses import replace
from functools import lru_cache
from pathlib import Path
from typing import Any

from butterfly_robot.cluster import run_tasks
from butterfly_robot.config import RobotConfig, load_config
from butterfly_robot.studies.robustness import RobustnessSpec, run_seeds

CONFIG = Path(__file__).with_name("recommended_defaults.toml")
CASES = ("full", "radius only", "mass and J_f only", "controller knows the plant")


def _plant_config(cfg: RobotConfig, m_mass: float, m_frame: float, m_radius: float) -> RobotConfig:
    """``cfg`` with the plant's parameters (as ``Mismatch.parameters`` perturbs them)."""
    pp = cfg.params.perturbed(ball_mass=m_mass, frame_inertia=m_frame, ball_radius=m_radius)
    return replace(cfg, params=pp)


@lru_cache(maxsize=2)
def _nominal(cfg_json: str) -> Any:
    """The controller designed for the model, once per worker process."""
    from butterfly_robot.control import stabilizer_from_config

    return stabilizer_from_config(RobotConfig.from_dict(json.loads(cfg_json)), control_rate=1000.0)


def one_run(cfg_json: str, case: str, draws: list[float], seed: int) -> tuple[str, ...]:
    """The verdict(s) of one run of ``case``."""
    from butterfly_robot.control import stabilizer_from_config
    from butterfly_robot.loop import Mismatch, loop_options
    from butterfly_robot.simulation import on_constraint
    from butterfly_robot.simulation.closed_loop import simulate_closed_loop
    from butterfly_robot.simulation.verdict import judge

    cfg = RobotConfig.from_dict(json.loads(cfg_json))
    d_theta, d_speed, m_mass, m_frame, m_radius = draws
    if case == "radius only":
        m_mass = m_frame = 0.0
    elif case == "mass and J_f only":
        m_radius = 0.0
    nominal = _nominal(cfg_json)
    if case == "controller knows the plant":
        stab = stabilizer_from_config(
            _plant_config(cfg, m_mass, m_frame, m_radius), control_rate=1000.0
        )
        mismatch = Mismatch()
    else:
        stab = nominal
        mismatch = Mismatch(m_mass, m_frame, m_radius)
    opts = loop_options(
        cfg.loop, realistic=True, duration=20.0, mu=0.6, seed=seed, mismatch=mismatch
    )
    x0 = on_constraint(stab.reduced, cfg.launch.varphi, cfg.launch.varphi_dot * (1 + d_speed))
    x0[0] += d_theta
    res = simulate_closed_loop(stab.robot, stab.controller, x0, opts)
    launch = (cfg.launch.varphi, cfg.launch.varphi_dot)
    limit = opts.torque_limit
    verdicts = [judge(res, nominal.reduced, launch, cfg.hold, torque_limit=limit).verdict]
    if case == "controller knows the plant":
        verdicts.append(judge(res, stab.reduced, launch, cfg.hold, torque_limit=limit).verdict)
    return tuple(verdicts)


def main(
    runs: int = 200,
    config: Path = CONFIG,
    friction_limit: float | None = None,
    sigma_acc: float | None = None,
) -> dict:
    cfg = load_config(config)
    if friction_limit is not None:
        cfg = replace(cfg, control=replace(cfg.control, friction_limit=friction_limit))
    if sigma_acc is not None:
        cfg = replace(cfg, loop={**cfg.loop, "observer_sigma_acc": sigma_acc})
    spec = RobustnessSpec(runs=runs, seed=0, theta_error=0.05, speed_error=0.1)
    seeds = run_seeds(spec)
    out = {}
    for case in CASES:
        tasks = [(json.dumps(cfg.to_dict()), case, draws, seed) for draws, seed in seeds]
        results = [r for r in run_tasks(one_run, tasks).results if r is not None]
        counts = Counter(r[0] for r in results)
        line = f"{case:28s} against the nominal orbit: {dict(counts)}"
        if case == "controller knows the plant":
            own = Counter(r[1] for r in results)
            line += f"; against its plant's own orbit: {dict(own)}"
        print(line, flush=True)
        out[case] = counts
    return out


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=200)
    ap.add_argument("--config", type=Path, default=CONFIG)
    ap.add_argument("--friction-limit", type=float, metavar="MU")
    ap.add_argument("--sigma-acc", type=float, metavar="S", help="[loop] observer_sigma_acc")
    a = ap.parse_args()
    main(a.runs, a.config, a.friction_limit, a.sigma_acc)
