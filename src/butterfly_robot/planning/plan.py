"""One call from a configuration to the feasibility report and the nominal orbit."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from butterfly_robot.model.robot import Robot
from butterfly_robot.planning.feasibility import FeasibilityReport, analyze
from butterfly_robot.planning.orbit import NominalOrbit, nominal_orbit
from butterfly_robot.planning.reduced import ReducedDynamics

if TYPE_CHECKING:  # the config module imports the VHC families from this package
    from butterfly_robot.config import RobotConfig

__all__ = ["Plan", "plan"]


@dataclass(frozen=True)
class Plan:
    """Feasibility report and (if the launch rolls one way) the nominal orbit.

    ``orbit`` is ``None`` when the launch oscillates or alpha vanishes; ``message`` says why.
    """

    config: RobotConfig
    robot: Robot
    reduced: ReducedDynamics
    report: FeasibilityReport
    orbit: NominalOrbit | None
    message: str

    def to_dict(self) -> dict[str, Any]:
        """The JSON object of ``butterfly-robot plan --json``."""
        out: dict[str, Any] = {
            "vhc": self.config.vhc.to_config(),
            "launch": {
                "varphi_rad": self.config.launch.varphi,
                "varphi_dot_rad_s": self.config.launch.varphi_dot,
            },
        }
        if self.orbit is not None:
            out.update(self.orbit.summary())
        else:
            out.update({"period_s": None, "stays_on_frame": False})
        out.update(self.report.to_dict())
        out["message"] = self.message
        return out


def plan(config: RobotConfig | None = None, points: int = 501) -> Plan:
    """Analyze the configured VHC and compute the nominal orbit of the configured launch."""
    from butterfly_robot.config import RobotConfig

    cfg = config if config is not None else RobotConfig()
    robot = Robot(cfg.params)
    reduced = ReducedDynamics(robot.dynamics, cfg.vhc)
    report = analyze(reduced, cfg.launch.varphi, cfg.launch.varphi_dot)
    if not report.alpha_positive:
        return Plan(cfg, robot, reduced, report, None, "alpha vanishes: the VHC is singular")
    if not report.rolls_one_way:
        return Plan(
            cfg,
            robot,
            reduced,
            report,
            None,
            f"the launch oscillates: it needs |varphi_dot0| > {report.min_launch_speed:.6g} rad/s",
        )
    orbit = nominal_orbit(reduced, cfg.launch.varphi, cfg.launch.varphi_dot, points)
    msg = (
        "rolls one way and stays on the frame"
        if orbit.stays_on_frame
        else ("rolls one way but the ball leaves the frame (F_n <= 0 on the orbit)")
    )
    return Plan(cfg, robot, reduced, report, orbit, msg)
