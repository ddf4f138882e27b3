"""Configuration files (TOML): physical parameters, VHC and launch state.

Layout (units SI, every key optional; defaults are the thesis' Table 4.1)::

    [ball]        mass, radius, half_gap, inertia
    [frame]       inertia, shape = "butterfly" | "circle" | "ellipse" | "fourier", shape keys
    [environment] gravity
    [vhc]         family = "sine" | "fourier" | "atan", family keys
    [launch]      varphi, varphi_dot
    [control]     q = [q_y, q_ydot, q_I], r     (stabilizing controller weights)
    [loop]        realistic-loop parts, each switched on by its key

If ``ball.mass`` or ``ball.radius`` is given without ``ball.inertia`` the inertia
is a thin shell, ``2/3 m R_b^2``, and :attr:`RobotConfig.notes` says so.
"""

from __future__ import annotations

import math
import os
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import tomli_w

from butterfly_robot.errors import ConfigError
from butterfly_robot.model.parameters import BallParameters, RobotParameters, thin_shell_inertia
from butterfly_robot.model.shapes import shape_from_config
from butterfly_robot.planning.vhc import VHC, SineVHC, vhc_from_config

__all__ = ["ControlSettings", "LaunchState", "RobotConfig", "load_config", "save_config"]

_TABLES: dict[str, tuple[str, ...]] = {
    "ball": ("mass", "radius", "half_gap", "inertia"),
    "frame": ("inertia", "shape", "a", "b", "radius", "semi_axis_x", "semi_axis_y", "coefficients"),
    "environment": ("gravity",),
    "vhc": ("family", "c", "coefficients", "k0", "k"),
    "launch": ("varphi", "varphi_dot"),
    "control": ("q", "r"),
    # Each key switches one imperfection of the realistic loop on (see simulation.closed_loop).
    "loop": (
        "control_rate_hz",
        "camera_rate_hz",
        "camera_latency_s",
        "camera_noise_m",
        "encoder_counts",
        "torque_limit_Nm",
        "coulomb_friction_Nm",
        "viscous_friction_Nms",
        "mismatch_ball_mass",
        "mismatch_frame_inertia",
        "mismatch_ball_radius",
        "observer_sigma_acc",
        "seed",
    ),
}


@dataclass(frozen=True)
class LaunchState:
    """Launch of the ball on the constraint: ``varphi`` (rad) and ``varphi_dot`` (rad/s)."""

    varphi: float = 0.0
    varphi_dot: float = 4.3

    def __post_init__(self) -> None:
        for key in ("varphi", "varphi_dot"):
            v = getattr(self, key)
            if not isinstance(v, int | float) or isinstance(v, bool) or not math.isfinite(v):
                raise ConfigError(f"`launch.{key}` must be a finite number, got {v!r}")


@dataclass(frozen=True)
class ControlSettings:
    """Weights of the stabilizing controller: ``q`` on ``x_perp = (y, y_dot, I)``, ``r`` on v."""

    q: tuple[float, float, float] = (10.0, 1.0, 1.0)
    r: float = 1.0

    def __post_init__(self) -> None:
        q = self.q
        if not isinstance(q, list | tuple) or len(q) != 3:
            raise ConfigError(f"`control.q` must be a list of 3 numbers >= 0, got {q!r}")
        for i, v in enumerate(q):
            if not isinstance(v, int | float) or not math.isfinite(v) or v < 0:
                raise ConfigError(f"`control.q[{i}]` must be a finite number >= 0, got {v!r}")
        object.__setattr__(self, "q", tuple(float(v) for v in q))
        r = self.r
        if not isinstance(r, int | float) or not math.isfinite(r) or r <= 0:
            raise ConfigError(f"`control.r` must be a finite number > 0, got {r!r}")


@dataclass(frozen=True)
class RobotConfig:
    """A whole study configuration.

    Attributes
    ----------
    params : RobotParameters
    vhc : VHC
    launch : LaunchState
    control : ControlSettings
    loop : dict
        The ``[loop]`` table as given (keys of the realistic loop that are switched on).
    notes : tuple of str
        Facts the user should see (e.g. "ball inertia computed as a thin shell").
    """

    params: RobotParameters = field(default_factory=RobotParameters)
    vhc: VHC = field(default_factory=SineVHC)
    launch: LaunchState = field(default_factory=LaunchState)
    control: ControlSettings = field(default_factory=ControlSettings)
    loop: dict[str, Any] = field(default_factory=dict)
    notes: tuple[str, ...] = ()

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> RobotConfig:
        """Validate and build from a parsed TOML document."""
        if not isinstance(data, dict):
            raise ConfigError("the configuration must be a table of tables")
        for table, value in data.items():
            if table not in _TABLES:
                raise ConfigError(
                    f"unknown table `[{table}]`; allowed tables: {', '.join(_TABLES)}"
                )
            if not isinstance(value, dict):
                raise ConfigError(f"`{table}` must be a table, got {value!r}")
            for key in value:
                if key not in _TABLES[table]:
                    raise ConfigError(
                        f"unknown key `{table}.{key}`; allowed keys in [{table}]: "
                        f"{', '.join(_TABLES[table])}"
                    )
        notes: list[str] = []
        b = dict(data.get("ball", {}))
        defaults = BallParameters()
        mass = b.get("mass", defaults.mass)
        radius = b.get("radius", defaults.radius)
        from_shell = "inertia" not in b and ("mass" in b or "radius" in b)
        if from_shell:
            # Validate first so that a bad mass is reported as such, not as a bad inertia.
            BallParameters(mass=mass, radius=radius, half_gap=b.get("half_gap", radius / 2))
            b["inertia"] = thin_shell_inertia(float(mass), float(radius))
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
        vhc = vhc_from_config(dict(data.get("vhc", {})))
        launch = LaunchState(**data.get("launch", {}))
        control = ControlSettings(**data.get("control", {}))
        loop = dict(data.get("loop", {}))
        for key, value in loop.items():
            if not isinstance(value, int | float) or isinstance(value, bool):
                raise ConfigError(f"`loop.{key}` must be a number, got {value!r}")
        return cls(
            params=params, vhc=vhc, launch=launch, control=control, loop=loop, notes=tuple(notes)
        )

    def to_dict(self) -> dict[str, Any]:
        """The TOML document that rebuilds this configuration."""
        return {
            **self.params.to_dict(),
            "vhc": self.vhc.to_config(),
            "launch": {"varphi": self.launch.varphi, "varphi_dot": self.launch.varphi_dot},
            "control": {"q": list(self.control.q), "r": self.control.r},
            **({"loop": dict(self.loop)} if self.loop else {}),
        }


def load_config(path: str | os.PathLike[str] | None = None) -> RobotConfig:
    """Load a TOML configuration; ``None`` gives the defaults.

    Raises
    ------
    ConfigError
        The file is missing, is not valid TOML, or holds a bad key or value.
    """
    if path is None:
        return RobotConfig()
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"cannot read configuration file {str(p)!r}: {exc.strerror}") from exc
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{str(p)!r} is not valid TOML: {exc}") from exc
    return RobotConfig.from_dict(data)


def save_config(config: RobotConfig, path: str | os.PathLike[str]) -> None:
    """Write ``config`` as TOML (atomically: a temporary file renamed into place)."""
    from butterfly_robot.io import atomic_write_text

    atomic_write_text(Path(path), tomli_w.dumps(config.to_dict()))
