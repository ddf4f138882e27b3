"""How often the recommended motion is held, over a grid of Riccati weights.

    python examples/weight_sweep.py [--runs 200] [--config FILE]

For each ``r`` in (0.3, 1, 3), ``q_y`` in (10, 30) and ``q_I`` in (0.3, 1, 3)
(``[control] q = [q_y, 1, q_I]``, ``r``), the realistic study of the README (20 s
runs, |y0| <= 0.05 rad, +-10 % launch speed, +-5 % mismatch, mu = 0.6, seed 0) on
examples/recommended_defaults.toml, the gains designed for the torque held at 1 kHz.
Prints the verdicts of each. About 2 minutes on 2 cores with the compiled loop.
"""

from __future__ import annotations

import argparse
import itertools
from pathlib import Path

from butterfly_robot.config import RobotConfig, load_config
from butterfly_robot.studies.robustness import RobustnessSpec, run_robustness

CONFIG = Path(__file__).with_name("recommended_defaults.toml")
R = (0.3, 1.0, 3.0)
Q_Y = (10.0, 30.0)
Q_I = (0.3, 1.0, 3.0)


def main(config: Path = CONFIG, runs: int = 200) -> dict[tuple[float, float, float], int]:
    """The number of held runs per ``(r, q_y, q_I)``; prints one line each."""
    base = load_config(config).to_dict()
    spec = RobustnessSpec(runs=runs, seed=0, theta_error=0.05, speed_error=0.1)
    held = {}
    for r, q_y, q_i in itertools.product(R, Q_Y, Q_I):
        d = dict(base, control={"q": [q_y, 1.0, q_i], "r": r})
        res = run_robustness(RobotConfig.from_dict(d), spec)
        held[(r, q_y, q_i)] = res.verdicts().get("held", 0)
        print(f"r = {r:<4g} q_y = {q_y:<3g} q_I = {q_i:<4g} {res.verdicts()}", flush=True)
    return held


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=200)
    ap.add_argument("--config", type=Path, default=CONFIG)
    a = ap.parse_args()
    main(a.config, a.runs)
