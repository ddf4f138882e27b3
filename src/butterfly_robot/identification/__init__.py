"""Calibrate the model to a robot from its recorded runs (``butterfly-robot identify``).

The equations of motion are linear in the frame inertia, the ball's mass and
inertia and the axle friction (:mod:`.regressor`); :func:`identify` fits them by
least squares on both rows, the actuated one against the logged torque and the
unactuated ball row, and scans the camera latency (:mod:`.fit`).
:func:`fit_geometry` fits the rolling radius and the camera's pose to the ball-centre
positions (:mod:`.geometry`).
"""

from butterfly_robot.identification.fit import (
    PARAMETERS,
    Estimate,
    IdentificationResult,
    IdentifySettings,
    identify,
)
from butterfly_robot.identification.geometry import (
    CAMERA_PARAMETERS,
    GEOMETRY_TARGETS,
    GeometryEstimate,
    GeometryResult,
    GeometrySettings,
    camera_positions,
    fit_geometry,
)
from butterfly_robot.identification.regressor import INERTIAL, regressor_function

__all__ = [
    "CAMERA_PARAMETERS",
    "GEOMETRY_TARGETS",
    "INERTIAL",
    "PARAMETERS",
    "Estimate",
    "GeometryEstimate",
    "GeometryResult",
    "GeometrySettings",
    "IdentificationResult",
    "IdentifySettings",
    "camera_positions",
    "fit_geometry",
    "identify",
    "regressor_function",
]
