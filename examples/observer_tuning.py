"""How the observer's model uncertainty sigma_acc sets the friction the loop needs.

Runs the realistic loop (all parts on, the offset-free observer among them, -5 %
mismatch, gains for the torque held at 1 kHz) for 6 s on the robust orbit of
``examples/robust_orbit.toml`` and prints, for several sigma_acc (rad/s^2), the largest
|F_s|/F_n and |u|. The numbers are quoted in docs/stabilization.md.

    python examples/observer_tuning.py
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from butterfly_robot import load_config
from butterfly_robot.control import stabilizer_from_config
from butterfly_robot.loop import SIGMA_ACC, LoopOptions, Mismatch
from butterfly_robot.simulation import on_constraint
from butterfly_robot.simulation.closed_loop import simulate_closed_loop

DURATION_S = 6.0


def main() -> None:
    cfg = load_config(Path(__file__).with_name("robust_orbit.toml"))
    stab = stabilizer_from_config(cfg, control_rate=LoopOptions.realistic().control_rate)
    x0 = on_constraint(stab.reduced, cfg.launch.varphi, cfg.launch.varphi_dot)
    mismatch = Mismatch(-0.05, -0.05, -0.05)
    sigmas = (3.0, 1.0, 0.5, 0.3, 0.1, 0.05, 0.01)
    cases = [(f"sigma_acc = {s:g} rad/s^2", {"sigma_acc": s}) for s in sigmas]
    cases.append((f"no camera noise (sigma_acc = {SIGMA_ACC:g})", {"camera_noise": 1e-9}))
    print(f"{'case':<36} {'max |F_s|/F_n':>14} {'max |u| N m':>12}")
    for label, kw in cases:
        opts = LoopOptions.realistic(duration=DURATION_S, mismatch=mismatch, **kw)
        res = simulate_closed_loop(stab.robot, stab.controller, x0, opts)
        mu = np.max(np.abs(res.friction_force) / res.normal_force)
        print(f"{label:<36} {mu:14.3f} {np.max(np.abs(res.u)):12.4f}")


if __name__ == "__main__":
    main()
