"""The :class:`Robot`: one entry point to geometry, dynamics and forces."""

from __future__ import annotations

import os
from functools import cached_property

from butterfly_robot.config_file import check_document, read_document
from butterfly_robot.model.dynamics import Dynamics
from butterfly_robot.model.geometry import Geometry
from butterfly_robot.model.parameters import RobotParameters, parameters_from_tables

__all__ = ["Robot"]


class Robot:
    """A butterfly robot with given physical parameters.

    Parameters
    ----------
    params : RobotParameters, optional
        Defaults to the thesis' Table 4.1 values.

    Examples
    --------
    >>> robot = Robot()
    >>> robot.geometry.summary().max_angle_difference_deg  # doctest: +SKIP
    >>> robot.dynamics.energy([0.0, 0.0, 0.0, 4.3])  # doctest: +SKIP
    """

    def __init__(self, params: RobotParameters | None = None) -> None:
        self.params = params if params is not None else RobotParameters()
        # Validates the frame for this ball; raises FrameGeometryError otherwise.
        self.geometry = Geometry(self.params.shape, self.params.rolling_radius)

    @classmethod
    def from_config(cls, path: str | os.PathLike[str] | None = None) -> Robot:
        """Robot from a TOML configuration file (``None``: the defaults).

        The file's tables and keys are checked, and the robot's tables (``[ball]``,
        ``[frame]``, ``[environment]``) are read; the values of the motion's tables are
        :func:`butterfly_robot.config.load_config`'s to check.
        """
        if path is None:
            return cls()
        data = read_document(path)
        check_document(data)
        return cls(parameters_from_tables(data)[0])

    @cached_property
    def dynamics(self) -> Dynamics:
        """The Euler-Lagrange model (built on first use)."""
        return Dynamics(self.params, self.geometry)

    def __repr__(self) -> str:
        return f"Robot(shape={self.params.shape!r}, R={self.params.rolling_radius:.6g} m)"
