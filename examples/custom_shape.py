"""A frame of your own: any delta(phi) written with CasADi operations.

Here an egg-like contour, a butterfly with an extra harmonic. The package derives
every derivative itself (tangent, curvature, g(phi), the dynamics) by automatic
differentiation, checks that the ball can roll on it, and plans a VHC.

    python examples/custom_shape.py [--fast] [--plot FILE]   # FILE: the contour and the ball's path
"""

from __future__ import annotations

import sys

import casadi as ca

from butterfly_robot import CustomShape, Robot, RobotParameters, SineVHC
from butterfly_robot.planning import (
    ReducedDynamics,
    analyze,
    nominal_orbit,
    sine_admissible_interval,
)


def delta(phi: ca.SX) -> ca.SX:
    """Contour radius in metres; must be 2 pi periodic (a closed frame)."""
    return 0.11 - 0.035 * ca.cos(2 * phi) + 0.006 * ca.cos(4 * phi)


def main(fast: bool = False, plot: str | None = None) -> dict[str, object]:
    robot = Robot(RobotParameters(shape=CustomShape(delta, name="egg")))  # validates the frame
    summary = robot.geometry.summary()
    print(
        f"cusp margin {summary.cusp_margin:.3f}, max |phi - varphi| "
        f"{summary.max_angle_difference_deg:.2f} deg"
    )

    interval = sine_admissible_interval(robot.dynamics, (0.0, 0.6), points=7 if fast else 31)
    print("admissible c:", interval.intervals)
    c = 0.5 * interval.intervals[0][1]  # well inside the interval
    reduced = ReducedDynamics(robot.dynamics, SineVHC(c))
    report = analyze(reduced, 0.0, 1.0)
    launch = 1.02 * report.min_launch_speed
    orbit = nominal_orbit(reduced, 0.0, launch)
    print(
        f"c = {c:.3f}: launch {launch:.3f} rad/s, period {orbit.period:.3f} s, "
        f"mu >= {orbit.friction_coefficient_required:.3f}, stays on frame: {orbit.stays_on_frame}"
    )
    if plot:
        import matplotlib.pyplot as plt
        import numpy as np

        phi = np.linspace(0.0, 2 * np.pi, 721)
        frame = robot.geometry.contour(phi)
        centre = robot.geometry.ball_centre(phi)
        fig, ax = plt.subplots(figsize=(5.0, 4.0))
        ax.plot(frame[:, 0], frame[:, 1], label="frame contour delta(phi)")
        ax.plot(centre[:, 0], centre[:, 1], "--", label="ball centre rho(phi)")
        ax.set_aspect("equal")
        ax.set_xlabel("x' (m)")
        ax.set_ylabel("y' (m)")
        ax.legend(fontsize=8, loc="center")
        fig.tight_layout()
        fig.savefig(plot, dpi=110)
        print(f"wrote {plot}")
    return {"c": c, "launch": launch, "orbit": orbit.summary()}


if __name__ == "__main__":
    args = sys.argv[1:]
    main(fast="--fast" in args, plot=args[args.index("--plot") + 1] if "--plot" in args else None)
