"""butterfly-robot: exact model, VHC planning and simulation of the Butterfly robot.

Public API (see ``docs/naming.md`` for the symbols)::

    from butterfly_robot import Robot, load_config
    robot = Robot.from_config("robot.toml")        # or Robot() for the thesis defaults
    robot.geometry.summary()                        # shape facts
    robot.dynamics.mass_matrix([theta, varphi, theta_dot, varphi_dot])
"""

from typing import TYPE_CHECKING

from butterfly_robot._lazy import lazy_attributes
from butterfly_robot._version import __version__
from butterfly_robot.errors import (
    ButterflyError,
    ConfigError,
    ConvergenceError,
    FrameGeometryError,
    VHCError,
)

if TYPE_CHECKING:
    from butterfly_robot.config import LaunchState, RobotConfig, load_config, save_config
    from butterfly_robot.model import (
        BallParameters,
        Butterfly,
        Circle,
        CircleModel,
        CustomShape,
        Dynamics,
        Ellipse,
        FourierShape,
        Geometry,
        Robot,
        RobotParameters,
    )
    from butterfly_robot.planning.vhc import AtanVHC, CustomVHC, FourierVHC, SineVHC

# The public names load on first use (PEP 562): `butterfly-robot --version` and the
# help text then start without NumPy, SciPy or CasADi.
_LAZY = {
    **dict.fromkeys(("LaunchState", "RobotConfig", "load_config", "save_config"), "config"),
    **dict.fromkeys(
        (
            "BallParameters",
            "Butterfly",
            "Circle",
            "CircleModel",
            "CustomShape",
            "Dynamics",
            "Ellipse",
            "FourierShape",
            "Geometry",
            "Robot",
            "RobotParameters",
        ),
        "model",
    ),
    **dict.fromkeys(("AtanVHC", "CustomVHC", "FourierVHC", "SineVHC"), "planning.vhc"),
}


__getattr__ = lazy_attributes("butterfly_robot", _LAZY, globals())


def __dir__() -> list[str]:
    return sorted(__all__)


__all__ = [
    "AtanVHC",
    "BallParameters",
    "Butterfly",
    "ButterflyError",
    "Circle",
    "CircleModel",
    "ConfigError",
    "ConvergenceError",
    "CustomShape",
    "CustomVHC",
    "Dynamics",
    "Ellipse",
    "FourierShape",
    "FourierVHC",
    "FrameGeometryError",
    "Geometry",
    "LaunchState",
    "Robot",
    "RobotConfig",
    "RobotParameters",
    "SineVHC",
    "VHCError",
    "__version__",
    "load_config",
    "save_config",
]
