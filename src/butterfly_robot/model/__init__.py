"""The physical model: parameters, frame shapes, geometry, dynamics and constraint forces."""

from butterfly_robot.model.circle import CircleModel
from butterfly_robot.model.dynamics import Dynamics
from butterfly_robot.model.geometry import AssumptionComparison, Geometry, GeometrySummary
from butterfly_robot.model.parameters import BallParameters, RobotParameters, thin_shell_inertia
from butterfly_robot.model.robot import Robot
from butterfly_robot.model.shapes import (
    Butterfly,
    Circle,
    CustomShape,
    Ellipse,
    FourierShape,
    Shape,
    shape_from_config,
)

__all__ = [
    "AssumptionComparison",
    "BallParameters",
    "Butterfly",
    "Circle",
    "CircleModel",
    "CustomShape",
    "Dynamics",
    "Ellipse",
    "FourierShape",
    "Geometry",
    "GeometrySummary",
    "Robot",
    "RobotParameters",
    "Shape",
    "shape_from_config",
    "thin_shell_inertia",
]
