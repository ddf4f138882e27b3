"""One call from a configuration to the feasibility report and the nominal orbit."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from butterfly_robot._memo import Memo
from butterfly_robot.model.robot import Robot
from butterfly_robot.planning.feasibility import FeasibilityReport, analyze
from butterfly_robot.planning.orbit import NominalOrbit, nominal_orbit
from butterfly_robot.planning.reduced import ReducedDynamics

__all__ = ["LimitBreach", "Plan", "hardware_breaches", "plan"]


@dataclass(frozen=True)
class LimitBreach:
    """One hardware limit an orbit needs more than: ``needed`` against ``allowed``."""

    limit: str
    needed: float
    allowed: float
    unit: str

    @property
    def ratio(self) -> float:
        return self.needed / self.allowed

    def describe(self) -> str:
        u = f" {self.unit}" if self.unit else ""
        return (
            f"{self.limit}: needs {self.needed:.4g}{u}, {self.ratio:.3g} times the "
            f"{self.allowed:.4g}{u} allowed"
        )

    def to_dict(self) -> dict[str, Any]:
        return {
            "limit": self.limit,
            "needed": self.needed,
            "allowed": self.allowed,
            "unit": self.unit,
            "ratio": self.ratio,
        }


def hardware_breaches(orbit: NominalOrbit, hardware: Any) -> tuple[LimitBreach, ...]:
    """The limits of ``hardware`` (a :class:`~butterfly_robot.config.HardwareLimits`)
    that the orbit needs more than: torque, friction (with its margin), frame speed."""
    out = []
    torque = orbit.torque_peak
    if torque > hardware.torque_limit:
        out.append(
            LimitBreach("torque (hardware.torque_limit_Nm)", torque, hardware.torque_limit, "N m")
        )
    mu_allowed = hardware.friction_coefficient - hardware.friction_margin
    mu = orbit.friction_coefficient_required
    if mu > mu_allowed:
        out.append(
            LimitBreach(
                "friction (hardware.friction_coefficient - hardware.friction_margin)",
                mu,
                mu_allowed,
                "",
            )
        )
    if hardware.speed_limit is not None:
        o = orbit.summary()
        speed = max(abs(o["theta_dot_min_rad_s"]), abs(o["theta_dot_max_rad_s"]))
        if speed > hardware.speed_limit:
            out.append(
                LimitBreach(
                    "frame speed (hardware.speed_limit_rad_s)", speed, hardware.speed_limit, "rad/s"
                )
            )
    return tuple(out)


@dataclass(frozen=True)
class Plan:
    """Feasibility report and (if the launch rolls one way) the nominal orbit.

    ``orbit`` is ``None`` when the launch oscillates or alpha vanishes; ``message`` says why.
    """

    config: Any
    robot: Robot
    reduced: ReducedDynamics
    report: FeasibilityReport
    orbit: NominalOrbit | None
    message: str
    breaches: tuple[LimitBreach, ...] = ()

    @property
    def within_hardware(self) -> bool:
        """An orbit exists and needs no more than the ``[hardware]`` limits give."""
        return self.orbit is not None and self.orbit.stays_on_frame and not self.breaches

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
        out["hardware"] = self.config.hardware.to_config()
        out["within_hardware_limits"] = self.within_hardware
        out["limits_broken"] = [b.to_dict() for b in self.breaches]
        out["message"] = self.message
        return out


def plan(config: Any, points: int = 501) -> Plan:
    """Analyze the configured VHC and compute the nominal orbit of the configured launch.

    ``config`` is a :class:`butterfly_robot.config.RobotConfig` (its ``params``, ``vhc``,
    ``launch`` and ``hardware``; ``RobotConfig()`` for the defaults): the configuration
    builds on planning, so planning takes it as given.
    """
    cfg = config
    robot, reduced = _model(cfg.params, cfg.vhc)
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
    breaches = hardware_breaches(orbit, cfg.hardware) if orbit.stays_on_frame else ()
    if breaches:
        msg += "; but it breaks the hardware limits: " + "; ".join(b.describe() for b in breaches)
    return Plan(cfg, robot, reduced, report, orbit, msg, breaches)


#: Models that :func:`plan` keeps in one process, newest last: building a robot and its
#: reduced dynamics costs about 0.1 s, planning it again about 60 ms.
MODEL_CACHE_SIZE = 8
_MODELS: Memo[tuple[Robot, ReducedDynamics]] = Memo(MODEL_CACHE_SIZE, by_value=True)


def _model(params: Any, vhc: Any) -> tuple[Robot, ReducedDynamics]:
    """The robot and reduced dynamics of ``params`` and ``vhc``, built once per process
    for equal (frozen) parameters; a shape or VHC that cannot be hashed is built anew."""

    def build() -> tuple[Robot, ReducedDynamics]:
        robot = Robot(params)
        return robot, ReducedDynamics(robot.dynamics, vhc)

    return _MODELS.get((params, vhc), build)
