"""What keeps a realistic run from being held: camera noise, model mismatch, or both.

    python examples/hold_budget.py [--runs 24] [--config FILE]

The same realistic study (20 s runs, |y0| <= 0.05 rad, +-10 % launch speed, mu = 0.6)
of examples/recommended_defaults.toml, with one imperfection at a time taken out:

* ``full``: everything, +-5 % mismatch of ball mass, frame inertia and ball radius;
* ``no mismatch``: the plant is the model (camera noise, delay, encoder, friction stay);
* ``no camera noise``: the mismatch stays, the camera is exact;
* ``q_I = 0.1``: everything, with a lighter Riccati weight on I.

For each it prints the verdicts and the 50th/90th percentiles of the largest |y|,
|y_dot| and |I| over each run's last period, next to the tolerances. Then it takes
the true state instead of the observer's estimate, +5 % ball radius and nothing else,
and changes the weight of I in the Riccati design: the radius is the part of the
mismatch the disturbance torque cannot absorb (docs/stabilization.md).
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

import numpy as np

from butterfly_robot.config import RobotConfig, load_config
from butterfly_robot.control import stabilizer_from_config
from butterfly_robot.loop import Mismatch, loop_options
from butterfly_robot.simulation import on_constraint
from butterfly_robot.simulation.closed_loop import simulate_closed_loop
from butterfly_robot.simulation.verdict import judge
from butterfly_robot.studies.robustness import RobustnessSpec, run_robustness

CONFIG = Path(__file__).with_name("recommended_defaults.toml")


def _with(cfg: RobotConfig, section: str, **values: object) -> RobotConfig:
    d = cfg.to_dict()
    d.setdefault(section, {}).update(values)
    return RobotConfig.from_dict(d)


def study(cfg: RobotConfig, runs: int, duration: float) -> dict[str, dict[str, int]]:
    """The four studies; prints one line each."""
    spec = RobustnessSpec(runs=runs, seed=0, duration=duration, theta_error=0.05, speed_error=0.1)
    cases = {
        "full": (cfg, spec),
        "no mismatch": (cfg, dataclasses.replace(spec, mismatch=0.0)),
        "no camera noise": (_with(cfg, "loop", camera_noise_m=0.0), spec),
        "q_I = 0.1": (_with(cfg, "control", q=[cfg.control.q[0], cfg.control.q[1], 0.1]), spec),
    }
    out = {}
    for name, (c, s) in cases.items():
        res = run_robustness(c, s)
        worst = np.array([r.last_period_max for r in res.runs if r.last_period_max is not None])
        p50, p90 = np.percentile(worst, [50, 90], axis=0)
        print(
            f"{name:16s} {res.verdicts()}  last-period max |y|, |y_dot|, |I|: p50 "
            f"{p50[0]:.4f} {p50[1]:.3f} {p50[2]:.2f}, p90 {p90[0]:.4f} {p90[1]:.3f} {p90[2]:.2f}"
        )
        out[name] = res.verdicts()
    return out


def radius_only(cfg: RobotConfig, duration: float) -> dict[float, tuple[float, ...]]:
    """True state fed back, +5 % ball radius only, for a few weights of I."""
    out = {}
    for q_i in (1.0, 0.1, 0.01):
        c = _with(cfg, "control", q=[cfg.control.q[0], cfg.control.q[1], q_i])
        opts = loop_options(c.loop, realistic=True, duration=duration, mu=0.6, seed=0)
        opts = dataclasses.replace(
            opts,
            camera_rate=None,
            disturbance_sigma=None,
            coulomb=0.0,
            encoder_counts=None,
            mismatch=Mismatch(ball_radius=0.05),
        )
        stab = stabilizer_from_config(c, control_rate=opts.control_rate)
        x0 = on_constraint(stab.reduced, c.launch.varphi, c.launch.varphi_dot)
        res = simulate_closed_loop(stab.robot, stab.controller, x0, opts)
        v = judge(res, stab.reduced, (c.launch.varphi, c.launch.varphi_dot), c.hold)
        out[q_i] = v.last_period_max
        y, yd, i = v.last_period_max
        print(
            f"true state, +5 % radius, q_I = {q_i:<5g}: {v.verdict:18s} "
            f"|y| {y:.4f}  |y_dot| {yd:.3f}  |I| {i:.2f}  (limits {v.limits[0]:g}, "
            f"{v.limits[1]:g}, {v.limits[2]:.2f})"
        )
    return out


def main(runs: int = 24, config: Path = CONFIG, duration: float = 20.0) -> None:
    cfg = load_config(config)
    study(cfg, runs, duration)
    radius_only(cfg, min(duration, 10.0))


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=24)
    ap.add_argument("--config", type=Path, default=CONFIG)
    a = ap.parse_args()
    main(a.runs, a.config)
