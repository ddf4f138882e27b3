"""The configuration file as plain data: its tables and keys, and reading a TOML document.

Below every room that builds objects from a configuration: :mod:`butterfly_robot.config`
builds the whole :class:`~butterfly_robot.config.RobotConfig` (the model's parameters,
the VHC, the settings), :meth:`butterfly_robot.model.Robot.from_config` only the robot.
"""

from __future__ import annotations

import os
import tomllib
from pathlib import Path
from typing import Any

from butterfly_robot.errors import ConfigError

__all__ = ["TABLES", "check_document", "read_document"]

#: The tables of a configuration and the keys each may hold.
TABLES: dict[str, tuple[str, ...]] = {
    "ball": ("mass", "radius", "half_gap", "inertia"),
    "frame": ("inertia", "shape", "a", "b", "radius", "semi_axis_x", "semi_axis_y", "coefficients"),
    "environment": ("gravity",),
    "vhc": ("family", "c", "coefficients", "k0", "k"),
    "launch": ("varphi", "varphi_dot"),
    "control": ("q", "r", "friction_limit", "i_saturation"),
    "hold": ("y_rad", "y_dot_rad_s", "i_fraction", "saturation_fraction"),
    "hardware": ("torque_limit_Nm", "friction_coefficient", "friction_margin", "speed_limit_rad_s"),
    # Each key switches one imperfection of the realistic loop on (see butterfly_robot.loop).
    "loop": (
        "control_rate_hz",
        "camera_rate_hz",
        "camera_latency_s",
        "camera_noise_m",
        "encoder_counts",
        "torque_limit_Nm",
        "coulomb_friction_Nm",
        "coulomb_friction_backward_Nm",
        "viscous_friction_Nms",
        "mismatch_ball_mass",
        "mismatch_frame_inertia",
        "mismatch_ball_radius",
        "mismatch_ball_inertia",
        "observer_sigma_acc",
        "observer_disturbance_sigma",
        "observer_radius_std",
        "seed",
    ),
}


def read_document(path: str | os.PathLike[str]) -> dict[str, Any]:
    """The parsed TOML document of the configuration file ``path`` (not yet checked).

    Raises
    ------
    ConfigError
        The file is missing, is not UTF-8 text or not valid TOML.
    """
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"cannot read configuration file {str(p)!r}: {exc.strerror}") from exc
    except UnicodeDecodeError as exc:
        line = p.read_bytes()[: exc.start].count(b"\n") + 1
        raise ConfigError(
            f"configuration file {str(p)!r} is not UTF-8 text (byte {exc.start}, line {line}); "
            "save it as UTF-8"
        ) from exc
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{str(p)!r} is not valid TOML: {exc}") from exc
    return data


def check_document(data: dict[str, Any]) -> None:
    """Check that every key of ``data`` sits in a known table of :data:`TABLES`.

    Raises
    ------
    ConfigError
        A key outside a table, an unknown table, or a key its table does not hold.
    """
    for table, value in data.items():
        if not isinstance(value, dict):
            if table in TABLES:
                raise ConfigError(f"`{table}` must be a table ([{table}]), got {value!r}")
            home = [t for t, keys in TABLES.items() if table in keys]
            where = f"under [{home[0]}]" if home else f"in one of [{'], ['.join(TABLES)}]"
            raise ConfigError(
                f"`{table}` is not in a table: every key belongs in one; write it {where}"
            )
        if table not in TABLES:
            raise ConfigError(f"unknown table `[{table}]`; allowed tables: {', '.join(TABLES)}")
        for key in value:
            if key not in TABLES[table]:
                raise ConfigError(
                    f"unknown key `{table}.{key}`; allowed keys in [{table}]: "
                    f"{', '.join(TABLES[table])}"
                )
