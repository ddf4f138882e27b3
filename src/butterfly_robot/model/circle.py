r"""Closed-form model of a ball on a circular frame (thesis eqs. 2.37-2.39).

An independent derivation used to check the general model. On a circle of
radius ``R_f`` the ball centre is ``rho = R_d xi(varphi)`` with ``R_d = R_f + R``,
``phi = varphi``, ``s' = R_d`` and ``k . (rho x tau) = -R_d`` (the ball moving
clockwise, ``tau = e(varphi)``). Hence ``M`` is constant and ``C = 0``:

.. math::

    M = \begin{pmatrix} J_f + J_b + m R_d^2 & -(m R_d + J_b / R) R_d \\
        -(m R_d + J_b / R) R_d & (m + J_b / R^2) R_d^2 \end{pmatrix},\quad
    G = m g R_d \sin(\varphi - \theta) \begin{pmatrix} 1 \\ -1 \end{pmatrix},

since the world height of ``Pi(theta) xi(varphi)`` is
``sin theta sin varphi + cos theta cos varphi = cos(varphi - theta)``, so
``P = m g R_d cos(varphi - theta)``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from butterfly_robot.errors import ConfigError
from butterfly_robot.model.parameters import RobotParameters
from butterfly_robot.model.shapes import Circle

__all__ = ["CircleModel"]


class CircleModel:
    """Closed-form ``M``, ``C``, ``G`` of the ball on a circle; states ``(..., 4)``."""

    def __init__(self, params: RobotParameters) -> None:
        if not isinstance(params.shape, Circle):
            raise ConfigError(
                f"CircleModel needs `frame.shape` = 'circle', got {params.shape.name!r}"
            )
        self.params = params
        b = params.ball
        r = params.rolling_radius
        self.r_d = params.shape.radius + r
        m12 = -(b.mass * self.r_d + b.inertia / r) * self.r_d
        self._mass = np.array(
            [
                [params.frame_inertia + b.inertia + b.mass * self.r_d**2, m12],
                [m12, (b.mass + b.inertia / r**2) * self.r_d**2],
            ]
        )

    def mass_matrix(self, x: ArrayLike) -> NDArray[np.float64]:
        lead = np.asarray(x, dtype=float).shape[:-1]
        return np.broadcast_to(self._mass, (*lead, 2, 2)).copy()

    def coriolis_matrix(self, x: ArrayLike) -> NDArray[np.float64]:
        lead = np.asarray(x, dtype=float).shape[:-1]
        return np.zeros((*lead, 2, 2))

    def gravity_vector(self, x: ArrayLike) -> NDArray[np.float64]:
        arr = np.asarray(x, dtype=float)
        k = self.params.ball.mass * self.params.gravity * self.r_d
        s = np.sin(arr[..., 1] - arr[..., 0])
        return np.stack([k * s, -k * s], axis=-1)
