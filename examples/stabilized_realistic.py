"""Stabilize the rolling orbit in a realistic loop and animate the run.

The loop has a 120 Hz camera with 8 ms latency and 0.5 mm noise, an 8192-count
encoder, an observer, 2 mN m axle friction, a 0.1 N m torque limit and a plant whose
ball mass, frame inertia and ball radius are 5 % off the controller's model.

    python examples/stabilized_realistic.py [--fast]   # writes stabilized_realistic.gif
"""

from __future__ import annotations

import sys
from pathlib import Path

from butterfly_robot import load_config
from butterfly_robot.control import stabilizer_from_config
from butterfly_robot.loop import LoopOptions
from butterfly_robot.report import write_animation
from butterfly_robot.simulation import on_constraint
from butterfly_robot.simulation.closed_loop import simulate_closed_loop


def main(fast: bool = False, out: Path | None = None) -> dict[str, object]:
    cfg = load_config(Path(__file__).with_name("robust_orbit.toml"))  # c = 0.3, 7.5 rad/s
    stab = stabilizer_from_config(cfg)
    print(f"Floquet multipliers: {abs(stab.design.floquet).round(6)}")
    x0 = on_constraint(stab.reduced, cfg.launch.varphi, cfg.launch.varphi_dot * 1.02)
    x0[0] += 0.02  # start off the constraint
    opts = LoopOptions.realistic(duration=2.0 if fast else 30.0, mu=0.6)
    run = simulate_closed_loop(stab.robot, stab.controller, x0, opts)
    print(run.message, f"({run.revolutions:.1f} revolutions)")
    gif = out or Path("stabilized_realistic.gif")
    write_animation(stab.robot, run, gif, label="realistic loop")
    print(f"wrote {gif}")
    return {"status": run.status, "rolled_one_way": run.metadata["rolled_one_way"], "gif": str(gif)}


if __name__ == "__main__":
    main(fast="--fast" in sys.argv)
