"""The thesis study on the defaults: geometry, VHC feasibility, nominal orbit, open loop.

python examples/thesis_study.py          # 20 s open-loop run
python examples/thesis_study.py --fast   # 3 s (used by the tests)
python examples/thesis_study.py --plot open_loop_error.png   # also draw |theta - Theta(varphi)|
"""

from __future__ import annotations

import sys

import numpy as np

from butterfly_robot import RobotConfig
from butterfly_robot.planning import plan
from butterfly_robot.simulation import FeedForward, SimulationOptions, on_constraint, simulate


def main(fast: bool = False, plot: str | None = None) -> dict[str, object]:
    cfg = RobotConfig()  # thesis Table 4.1: butterfly frame, c = 0.49, launch 4.3 rad/s
    result = plan(cfg)
    geometry = result.robot.geometry.summary()
    print(
        f"the phi = varphi assumption is off by up to {geometry.max_angle_difference_deg:.2f} deg"
    )
    print(result.report)  # equilibria, minimal launch speed, ...
    assert result.orbit is not None, result.message
    print(
        f"orbit period {result.orbit.period:.4f} s, needs mu >= "
        f"{result.orbit.friction_coefficient_required:.3f}"
    )

    # The thesis' feed-forward alone: the orbit is unstable and the ball is lost.
    x0 = on_constraint(result.reduced, cfg.launch.varphi, cfg.launch.varphi_dot)
    run = simulate(
        result.robot,
        FeedForward(result.reduced),
        x0,
        SimulationOptions(duration=3.0 if fast else 20.0),
        reduced=result.reduced,
    )
    print(run.message)
    if plot:
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(6.4, 3.2))
        ax.semilogy(run.t, np.maximum(np.abs(run.vhc_error), 1e-16))
        ax.set_xlabel("t (s)")
        ax.set_ylabel("|theta - Theta(varphi)| (rad)")
        ax.set_title("the feed-forward alone on the defaults (thesis Table 4.1)")
        fig.tight_layout()
        fig.savefig(plot, dpi=110)
        print(f"wrote {plot}")
    return {"orbit": result.orbit.summary(), "open_loop": run.status}


if __name__ == "__main__":
    args = sys.argv[1:]
    main(fast="--fast" in args, plot=args[args.index("--plot") + 1] if "--plot" in args else None)
