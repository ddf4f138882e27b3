"""Physical parameters of the robot (SI units), with the thesis' Table 4.1 defaults."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any

from butterfly_robot._checks import real
from butterfly_robot.config_file import check_document
from butterfly_robot.errors import ConfigError
from butterfly_robot.model.bounds import (
    FRAME_INERTIA_MAX,
    FRAME_INERTIA_MIN,
    GRAVITY_MAX,
    GRAVITY_MIN,
    INERTIA_MIN,
    LENGTH_MAX,
    LENGTH_MIN,
    MASS_MAX,
    MASS_MIN,
)
from butterfly_robot.model.shapes import Butterfly, Shape, shape_from_config

__all__ = ["BallParameters", "RobotParameters", "parameters_from_tables", "thin_shell_inertia"]


def thin_shell_inertia(mass: float, radius: float) -> float:
    """Moment of inertia of a thin spherical shell, ``2/3 m R_b^2`` (kg m^2)."""
    return 2.0 / 3.0 * mass * radius**2


#: Range of each parameter of the ball (:mod:`butterfly_robot.model.bounds`).
_BALL_RANGES = {
    "mass": (MASS_MIN, MASS_MAX),
    "radius": (LENGTH_MIN, LENGTH_MAX),
    "half_gap": (LENGTH_MIN, LENGTH_MAX),
    "inertia": (INERTIA_MIN, None),
}


def check_ball_value(key: str, value: object) -> float:
    """``ball.<key>`` as a float within its physical range, or a ``ConfigError``."""
    lo, hi = _BALL_RANGES[key]
    return real(f"ball.{key}", value, _UNITS[key], lo=lo, hi=hi)


_UNITS = {"mass": "kg", "radius": "m", "half_gap": "m", "inertia": "kg m^2"}


#: Relative slack on the thin-shell bound of the ball inertia (the thesis' table rounds
#: J_b = 5.48e-7 up from 2/3 m R_b^2 = 5.4776e-7).
INERTIA_SLACK = 0.01


@dataclass(frozen=True)
class BallParameters:
    """The hollow ball.

    Parameters
    ----------
    mass : float
        m (kg).
    radius : float
        R_b (m).
    half_gap : float
        r_f, half the distance between the plates (m); must be smaller than ``radius``.
    inertia : float
        J_b about the centre (kg m^2).
    inertia_from_shell : bool
        True when ``inertia`` was computed as a thin shell because it was not given.
    """

    mass: float = 3.0e-3
    radius: float = 16.55e-3
    half_gap: float = 12.5e-3
    inertia: float = 5.48e-7
    inertia_from_shell: bool = False

    def __post_init__(self) -> None:
        for key in ("mass", "radius", "half_gap", "inertia"):
            object.__setattr__(self, key, check_ball_value(key, getattr(self, key)))
        if self.half_gap >= self.radius:
            raise ConfigError(
                f"`ball.radius` = {self.radius!r} m must be larger than `ball.half_gap` = "
                f"{self.half_gap!r} m, otherwise the ball falls through the plates"
            )
        shell = thin_shell_inertia(self.mass, self.radius)
        if self.inertia > shell * (1 + INERTIA_SLACK):
            raise ConfigError(
                f"`ball.inertia` = {self.inertia!r} kg m^2 is {self.inertia / shell:.3g} times "
                f"2/3 m R_b^2 = {shell:.4g} kg m^2, the inertia of a thin shell, which is the "
                "largest a ball of this mass and radius can have; check its units "
                "(kg m^2) or leave it out to use the thin shell"
            )

    @property
    def rolling_radius(self) -> float:
        """Effective rolling radius ``R = sqrt(R_b^2 - r_f^2)`` (m)."""
        return math.sqrt(self.radius**2 - self.half_gap**2)


@dataclass(frozen=True)
class RobotParameters:
    """Everything physical: ball, frame inertia and contour, gravity.

    Parameters
    ----------
    ball : BallParameters
    frame_inertia : float
        J_f of the frame about its axle (kg m^2).
    shape : Shape
        The frame contour.
    gravity : float
        g (m s^-2), acting along -y of the world.
    """

    ball: BallParameters = field(default_factory=BallParameters)
    frame_inertia: float = 1.581e-3
    shape: Shape = field(default_factory=Butterfly)
    gravity: float = 9.81

    def __post_init__(self) -> None:
        jf = real(
            "frame.inertia",
            self.frame_inertia,
            "kg m^2",
            lo=FRAME_INERTIA_MIN,
            hi=FRAME_INERTIA_MAX,
        )
        object.__setattr__(self, "frame_inertia", jf)
        g = real("environment.gravity", self.gravity, "m s^-2", lo=GRAVITY_MIN, hi=GRAVITY_MAX)
        object.__setattr__(self, "gravity", g)
        if not isinstance(self.ball, BallParameters):
            raise ConfigError(f"`ball` must be a BallParameters, got {type(self.ball).__name__}")

    @property
    def rolling_radius(self) -> float:
        """Effective rolling radius R (m)."""
        return self.ball.rolling_radius

    def to_dict(self, *, strict: bool = True) -> dict[str, Any]:
        """The ``[ball]``, ``[frame]`` and ``[environment]`` tables of these parameters.

        A shape that cannot be written to TOML (a ``CustomShape``) raises with
        ``strict=True`` and is recorded by its name otherwise (for run metadata).
        """
        try:
            shape = self.shape.to_config()
        except ValueError:
            if strict:
                raise
            shape = {"shape": self.shape.name}
        return {
            "ball": {
                "mass": self.ball.mass,
                "radius": self.ball.radius,
                "half_gap": self.ball.half_gap,
                "inertia": self.ball.inertia,
            },
            "frame": {"inertia": self.frame_inertia, **shape},
            "environment": {"gravity": self.gravity},
        }

    def perturbed(
        self,
        *,
        ball_mass: float = 0.0,
        frame_inertia: float = 0.0,
        ball_radius: float = 0.0,
        ball_inertia: float = 0.0,
    ) -> RobotParameters:
        """Copy with relative perturbations (``0.05`` means +5 %), e.g. for model mismatch.

        The ball inertia scales with ``m R_b^2`` (the same ball, heavier or larger), then
        by ``1 + ball_inertia`` (another mass distribution).
        """
        ball = replace(
            self.ball,
            mass=self.ball.mass * (1 + ball_mass),
            radius=self.ball.radius * (1 + ball_radius),
            inertia=self.ball.inertia
            * (1 + ball_mass)
            * (1 + ball_radius) ** 2
            * (1 + ball_inertia),
        )
        return replace(self, ball=ball, frame_inertia=self.frame_inertia * (1 + frame_inertia))


def parameters_from_tables(data: dict[str, Any]) -> tuple[RobotParameters, tuple[str, ...]]:
    """The robot of a configuration document's ``[ball]``, ``[frame]`` and
    ``[environment]`` tables (:mod:`butterfly_robot.config_file`), and the notes the user
    should see (a ball inertia computed as a thin shell).

    Raises
    ------
    ConfigError
        A bad value, shape or key of those tables.
    """
    # The keys first: a key of no table would otherwise reach `BallParameters` as a
    # TypeError, or be read past without a word (a `gravity` misspelt).
    check_document({t: data[t] for t in ("ball", "frame", "environment") if t in data})
    notes: list[str] = []
    b = dict(data.get("ball", {}))
    defaults = BallParameters()
    mass = b.get("mass", defaults.mass)
    radius = b.get("radius", defaults.radius)
    from_shell = "inertia" not in b and ("mass" in b or "radius" in b)
    if from_shell:
        # Validate first so that a bad mass is reported as such, not as a bad inertia.
        mass = check_ball_value("mass", mass)
        radius = check_ball_value("radius", radius)
        b["inertia"] = thin_shell_inertia(mass, radius)
        notes.append(
            f"ball inertia computed as a thin shell: 2/3 m R_b^2 = {b['inertia']:.4g} kg m^2"
        )
    ball = BallParameters(**b, inertia_from_shell=from_shell)
    frame = dict(data.get("frame", {}))
    frame_inertia = frame.pop("inertia", RobotParameters.frame_inertia)
    shape = shape_from_config(frame)
    env = data.get("environment", {})
    params = RobotParameters(
        ball=ball,
        frame_inertia=frame_inertia,
        shape=shape,
        gravity=env.get("gravity", RobotParameters.gravity),
    )
    return params, tuple(notes)
