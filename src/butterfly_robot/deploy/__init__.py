"""The controller on the robot's computer: C export, software in the loop, replay.

* :func:`export_controller` writes the designed controller and its observer as a
  self-contained C99 library (:mod:`.export`);
* :class:`ExportedController` builds it with the system C compiler and drives it
  through ``ctypes`` (:mod:`.library`); the realistic loop runs it in place of its own
  observer and controller (``simulate_closed_loop(..., exported=...)``, software in
  the loop).
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

from butterfly_robot.deploy.export import (
    EXPORT_FILES,
    ControllerSources,
    ExportSettings,
    controller_sources,
    phase_table,
)
from butterfly_robot.deploy.library import (
    STATUS_BITS,
    ExportedController,
    StepOutput,
    build_program,
    describe_status,
)

if TYPE_CHECKING:
    from butterfly_robot.config import RobotConfig

__all__ = [
    "EXPORT_FILES",
    "STATUS_BITS",
    "ControllerSources",
    "ExportSettings",
    "ExportedController",
    "StepOutput",
    "build_program",
    "controller_sources",
    "describe_status",
    "export_controller",
    "export_settings",
    "phase_table",
    "sources_from_config",
]


def export_settings(config: RobotConfig, **overrides: Any) -> ExportSettings:
    """:class:`ExportSettings` for ``config``: its ``[loop]`` control rate (1 kHz by
    default) and its ``[hardware]`` torque limit, then ``overrides`` (``None`` values
    are ignored)."""
    from butterfly_robot.loop import loop_options

    kw: dict[str, Any] = {
        "control_rate": loop_options(config.loop, realistic=True).control_rate,
        "torque_limit": config.hardware.torque_limit,
    }
    kw.update({k: v for k, v in overrides.items() if v is not None})
    return ExportSettings(**kw)


def sources_from_config(
    config: RobotConfig,
    settings: ExportSettings | None = None,
    config_text: str = "",
    stabilizer: Any = None,
) -> ControllerSources:
    """The exported files for ``config``: the motion ``stabilize`` designs (gains for the
    torque held at ``settings.control_rate``) and the realistic loop's observer, with
    its ``[loop]`` settings (``observer_sigma_acc``, ``observer_disturbance_sigma``,
    ``observer_radius_std``,
    ``camera_noise_m``, ``encoder_counts``). The torque limit defaults to
    ``[hardware] torque_limit_Nm``. ``stabilizer``: the design for ``config`` at
    ``settings.control_rate`` if already built (it is not checked)."""
    from butterfly_robot.control import stabilizer_from_config
    from butterfly_robot.loop import loop_options
    from butterfly_robot.planning.reduced import on_constraint

    opts = loop_options(config.loop, realistic=True)
    if settings is None:
        settings = export_settings(config)
    if opts.camera_rate is None:
        raise ValueError(
            "the exported controller runs an observer: `loop.camera_rate_hz` "
            "must not be switched off"
        )
    stab = stabilizer or stabilizer_from_config(config, control_rate=settings.control_rate)
    x0 = on_constraint(stab.reduced, config.launch.varphi, config.launch.varphi_dot)
    return controller_sources(
        stab, opts.observer_settings(), settings, x0, config_text, config.to_dict()
    )


def export_controller(
    config: RobotConfig,
    out: str | Path,
    *,
    settings: ExportSettings | None = None,
    force: bool = False,
    config_text: str = "",
) -> ControllerSources:
    """Write the exported controller folder ``out`` (in one piece; see
    :func:`butterfly_robot.io.write_folder` for ``force``)."""
    from butterfly_robot.io import prepare_output_dir, write_folder

    prepare_output_dir(Path(out), force=force)
    sources = sources_from_config(config, settings, config_text)
    write_folder(Path(out), sources.write, force=force)
    return sources
