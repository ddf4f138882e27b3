"""Configuration files (TOML): physical parameters, VHC and launch state.

Layout (units SI, every key optional; defaults are the thesis' Table 4.1)::

    [ball]        mass, radius, half_gap, inertia
    [frame]       inertia, shape = "butterfly" | "circle" | "ellipse" | "fourier", shape keys
    [environment] gravity
    [vhc]         family = "sine" | "fourier" | "atan", family keys
    [launch]      varphi, varphi_dot
    [control]     q = [q_y, q_ydot, q_I], r     (stabilizing controller weights),
                  friction_limit                (clip the torque to keep |F_s| <= it F_n),
                  i_saturation                  (bound the feedback on a ball too fast)
    [hold]        y_rad, y_dot_rad_s, i_fraction, saturation_fraction  (when a run is "held")
    [hardware]    torque_limit_Nm, friction_coefficient, friction_margin, speed_limit_rad_s
    [loop]        realistic-loop parts, each switched on by its key

If ``ball.mass`` or ``ball.radius`` is given without ``ball.inertia`` the inertia
is a thin shell, ``2/3 m R_b^2``, and :attr:`RobotConfig.notes` says so.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import tomli_w

from butterfly_robot._checks import integer, real
from butterfly_robot.config_file import check_document, read_document
from butterfly_robot.errors import ConfigError
from butterfly_robot.model.parameters import RobotParameters, parameters_from_tables
from butterfly_robot.planning.vhc import VHC, SineVHC, vhc_from_config

__all__ = [
    "ControlSettings",
    "HardwareLimits",
    "HoldTolerance",
    "LaunchState",
    "RobotConfig",
    "load_config",
    "save_config",
]

#: Largest |launch.varphi| (rad): one revolution each way; any other launch point is
#: the same point modulo 2 pi, and a huge angle loses its digits (1e20 rad has none).
LAUNCH_VARPHI_MAX = 2 * math.pi
#: Largest |launch.varphi_dot| (rad/s), about 32 revolutions per second.
LAUNCH_SPEED_MAX = 200.0
#: Bounds of the controller weights: the periodic Riccati equation of ratios q/r beyond
#: these is too stiff to integrate in reasonable time (and such gains saturate the motor).
WEIGHT_RATIO_MAX = 1e4
R_MIN, R_MAX = 1e-6, 1e6
#: Largest ``control.friction_limit`` (rubber on metal is about 1; beyond a few the
#: limit never binds and is a typo).
FRICTION_LIMIT_MAX = 5.0
#: Largest ``control.i_saturation``: beyond the orbit's largest varphi_dot^2 the bound
#: never binds on a launch the planner accepts.
I_SATURATION_MAX = 1.0


#: ``[loop]`` keys that are whole numbers.
_LOOP_INTEGERS = ("encoder_counts", "seed")


@dataclass(frozen=True)
class LaunchState:
    """Launch of the ball on the constraint: ``varphi`` (rad) and ``varphi_dot`` (rad/s)."""

    varphi: float = 0.0
    varphi_dot: float = 4.3

    def __post_init__(self) -> None:
        v = real("launch.varphi", self.varphi, "rad", lo=-LAUNCH_VARPHI_MAX, hi=LAUNCH_VARPHI_MAX)
        object.__setattr__(self, "varphi", v)
        w = real(
            "launch.varphi_dot",
            self.varphi_dot,
            "rad/s",
            lo=-LAUNCH_SPEED_MAX,
            hi=LAUNCH_SPEED_MAX,
        )
        if w == 0.0:
            raise ConfigError("`launch.varphi_dot` must not be 0: a ball at rest does not roll")
        object.__setattr__(self, "varphi_dot", w)


@dataclass(frozen=True)
class ControlSettings:
    """The stabilizing controller (the ``[control]`` table).

    Parameters
    ----------
    q, r : weights of ``x_perp = (y, y_dot, I)`` and of ``v`` in the Riccati design.
    friction_limit : float or None
        Friction coefficient (-) the torque keeps the ball within on the controller's
        model: the torque is clipped into the window where ``|F_s| <= friction_limit
        F_n`` at the estimated state (:mod:`butterfly_robot.control.friction`). Set it
        below the robot's friction coefficient (e.g. ``hardware.friction_coefficient -
        hardware.friction_margin``). ``None`` (default): not clipped.
    i_saturation : float or None
        Bound (-) of the feedback on a ball that rolls too fast, as a fraction of the
        orbit's largest ``varphi_dot^2``: the feedback uses ``L tanh(I / L)`` for
        ``I > 0``, with ``L = i_saturation max Y*``, and ``I`` itself for ``I <= 0``
        (a slow ball is pumped up at full gain, or it stops at a saddle). The same gains
        near the orbit (the slope at ``I = 0`` is 1, the Floquet multipliers are
        unchanged); a launch far too fast is slowed within the torque the design leaves
        instead of by a jerk that throws the ball (docs/stabilization.md, "A ball
        launched too fast"). ``None`` (default): linear feedback.
    """

    q: tuple[float, float, float] = (10.0, 1.0, 1.0)
    r: float = 1.0
    friction_limit: float | None = None
    i_saturation: float | None = None

    def __post_init__(self) -> None:
        if self.i_saturation is not None:
            isat = real(
                "control.i_saturation", self.i_saturation, lo=0.0, lo_open=True, hi=I_SATURATION_MAX
            )
            object.__setattr__(self, "i_saturation", isat)
        if self.friction_limit is not None:
            fl = real(
                "control.friction_limit",
                self.friction_limit,
                lo=0.0,
                lo_open=True,
                hi=FRICTION_LIMIT_MAX,
            )
            object.__setattr__(self, "friction_limit", fl)
        r = real("control.r", self.r, lo=R_MIN, hi=R_MAX)
        object.__setattr__(self, "r", r)
        q = self.q
        if isinstance(q, np.ndarray):
            q = q.tolist()
        if not isinstance(q, list | tuple) or len(q) != 3:
            raise ConfigError(f"`control.q` must be a list of 3 numbers >= 0, got {q!r}")
        qs = tuple(
            real(f"control.q[{i}]", v, lo=0.0, hi=WEIGHT_RATIO_MAX * r) for i, v in enumerate(q)
        )
        if qs[0] == 0.0:
            raise ConfigError(
                "`control.q[0]` (the weight on y = theta - Theta(varphi)) must be > 0, "
                "otherwise the constraint itself is not stabilized"
            )
        object.__setattr__(self, "q", qs)


@dataclass(frozen=True)
class HoldTolerance:
    """When a run counts as ``held`` (the ``[hold]`` table of a config).

    Parameters
    ----------
    y : float
        Largest ``|theta - Theta(varphi)|`` over the last period (rad).
    y_dot : float
        Largest ``|y_dot|`` over the last period (rad/s).
    i_fraction : float
        Largest ``|I|`` over the last period, as a fraction of the orbit's largest
        ``varphi_dot^2``.
    saturation_fraction : float
        Largest fraction of the run with ``|u|`` on the torque limit.
    """

    y: float = 0.01
    y_dot: float = 0.1
    i_fraction: float = 0.02
    saturation_fraction: float = 0.05

    def __post_init__(self) -> None:
        for key, cfg_key in (
            ("y", "y_rad"),
            ("y_dot", "y_dot_rad_s"),
            ("i_fraction", "i_fraction"),
            ("saturation_fraction", "saturation_fraction"),
        ):
            v = real(f"hold.{cfg_key}", getattr(self, key), lo=0.0, lo_open=True)
            object.__setattr__(self, key, v)
        if self.saturation_fraction > 1:
            raise ConfigError(
                f"`hold.saturation_fraction` must be <= 1, got {self.saturation_fraction!r}"
            )

    @classmethod
    def from_config(cls, table: dict[str, Any]) -> HoldTolerance:
        keys = {"y_rad": "y", "y_dot_rad_s": "y_dot"}
        return cls(**{keys.get(k, k): v for k, v in table.items()})

    def to_config(self) -> dict[str, float]:
        return {
            "y_rad": self.y,
            "y_dot_rad_s": self.y_dot,
            "i_fraction": self.i_fraction,
            "saturation_fraction": self.saturation_fraction,
        }


@dataclass(frozen=True)
class HardwareLimits:
    """What the robot can give (the ``[hardware]`` table); plans are checked against it.

    Parameters
    ----------
    torque_limit : float
        Largest motor torque ``|u|`` (N m); ``torque_limit_Nm``, default 0.1.
    friction_coefficient : float
        Friction coefficient between ball and plates (-); default 0.6.
    friction_margin : float
        Required margin: an orbit may need at most ``friction_coefficient -
        friction_margin`` (-); default 0.1.
    speed_limit : float or None
        Largest frame speed ``|theta_dot|`` of the motor (rad/s); ``speed_limit_rad_s``,
        default none.
    """

    torque_limit: float = 0.1
    friction_coefficient: float = 0.6
    friction_margin: float = 0.1
    speed_limit: float | None = None

    def __post_init__(self) -> None:
        def num(key: str, cfg_key: str, **kw: Any) -> None:
            v = getattr(self, key)
            if v is not None:
                object.__setattr__(self, key, real(f"hardware.{cfg_key}", v, **kw))

        num("torque_limit", "torque_limit_Nm", lo=0.0, lo_open=True)
        num("friction_coefficient", "friction_coefficient", lo=0.0, lo_open=True)
        num(
            "friction_margin", "friction_margin", lo=0.0, hi=self.friction_coefficient, hi_open=True
        )
        num("speed_limit", "speed_limit_rad_s", lo=0.0, lo_open=True)

    @classmethod
    def from_config(cls, table: dict[str, Any]) -> HardwareLimits:
        keys = {"torque_limit_Nm": "torque_limit", "speed_limit_rad_s": "speed_limit"}
        return cls(**{keys.get(k, k): v for k, v in table.items()})

    def to_config(self) -> dict[str, float]:
        out = {
            "torque_limit_Nm": self.torque_limit,
            "friction_coefficient": self.friction_coefficient,
            "friction_margin": self.friction_margin,
        }
        if self.speed_limit is not None:
            out["speed_limit_rad_s"] = self.speed_limit
        return out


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
    hold: HoldTolerance = field(default_factory=HoldTolerance)
    hardware: HardwareLimits = field(default_factory=HardwareLimits)
    notes: tuple[str, ...] = ()

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> RobotConfig:
        """Validate and build from a parsed TOML document."""
        if not isinstance(data, dict):
            raise ConfigError("the configuration must be a table of tables")
        check_document(data)
        params, notes = parameters_from_tables(data)
        vhc = vhc_from_config(dict(data.get("vhc", {})))
        launch = LaunchState(**data.get("launch", {}))
        control = ControlSettings(**data.get("control", {}))
        hold = HoldTolerance.from_config(dict(data.get("hold", {})))
        hardware = HardwareLimits.from_config(dict(data.get("hardware", {})))
        loop = dict(data.get("loop", {}))
        for key, value in loop.items():
            if key in _LOOP_INTEGERS:
                loop[key] = integer(f"loop.{key}", value, lo=0)
            else:
                loop[key] = real(f"loop.{key}", value)
        return cls(
            params=params,
            vhc=vhc,
            launch=launch,
            control=control,
            loop=loop,
            hold=hold,
            hardware=hardware,
            notes=notes,
        )

    def to_dict(self) -> dict[str, Any]:
        """The TOML document that rebuilds this configuration."""
        return {
            **self.params.to_dict(),
            "vhc": self.vhc.to_config(),
            "launch": {"varphi": self.launch.varphi, "varphi_dot": self.launch.varphi_dot},
            "control": {
                "q": list(self.control.q),
                "r": self.control.r,
                **(
                    {"friction_limit": self.control.friction_limit}
                    if self.control.friction_limit is not None
                    else {}
                ),
                **(
                    {"i_saturation": self.control.i_saturation}
                    if self.control.i_saturation is not None
                    else {}
                ),
            },
            "hold": self.hold.to_config(),
            "hardware": self.hardware.to_config(),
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
    return RobotConfig.from_dict(read_document(path))


def save_config(config: RobotConfig, path: str | os.PathLike[str]) -> None:
    """Write ``config`` as TOML to the new file ``path`` (complete or not at all).

    Raises
    ------
    OutputPathError
        ``path`` exists (it is never overwritten) or its folder does not exist.
    """
    from butterfly_robot.io import atomic_write_text

    atomic_write_text(Path(path), tomli_w.dumps(config.to_dict()))
