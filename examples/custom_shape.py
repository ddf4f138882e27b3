"""A frame of your own: any delta(phi) written with CasADi operations.

Here an egg-like contour, a butterfly with an extra harmonic. The package derives
every derivative itself (tangent, curvature, g(phi), the dynamics) by automatic
differentiation, checks that the ball can roll on it, and plans a VHC.

    python examples/custom_shape.py [--fast]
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


def main(fast: bool = False) -> dict[str, object]:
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
    return {"c": c, "launch": launch, "orbit": orbit.summary()}


if __name__ == "__main__":
    main(fast="--fast" in sys.argv)
