"""The realistic loop's plant as one parametric model.

The ball and frame (``m, J_b, J_f, R``) and the axle friction are inputs of the
plant's functions, not constants folded into them: one compiled library serves every
plant of a model-mismatch study, on every worker, and a run only evaluates it. The
parameter vector ``p`` (:data:`PLANT_PARAMETERS`, SI units) is

=====  ==========================  =========
index  meaning                     unit
=====  ==========================  =========
0      ball mass ``m``             kg
1      ball inertia ``J_b``        kg m^2
2      frame inertia ``J_f``       kg m^2
3      rolling radius ``R``        m
4      Coulomb friction, forward   N m (while ``theta_dot > 0``)
5      Coulomb friction, backward  N m (otherwise)
6      viscous friction            N m s
=====  ==========================  =========

The axle friction ``-c tanh(theta_dot / smoothing) - b theta_dot`` adds to the
motor torque (see :func:`butterfly_robot.control.observer.rk4_step_function`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike, NDArray

from butterfly_robot._memo import Memo
from butterfly_robot.compiled import point_map
from butterfly_robot.control.observer import rk4_expression
from butterfly_robot.model._casadi import sx_function
from butterfly_robot.model.dynamics import parametric_dynamics
from butterfly_robot.model.geometry import (
    VALIDATION_POINTS,
    Geometry,
    check_ball_centre_curve,
    invert_g,
)
from butterfly_robot.model.parameters import RobotParameters

__all__ = ["PLANT_PARAMETERS", "PlantFunctions", "plant_functions"]

FloatArray = NDArray[np.float64]

#: Names of the entries of the plant's parameter vector ``p``.
PLANT_PARAMETERS = (
    "ball_mass_kg",
    "ball_inertia_kg_m2",
    "frame_inertia_kg_m2",
    "rolling_radius_m",
    "coulomb_Nm",
    "coulomb_backward_Nm",
    "viscous_Nms",
)


@dataclass(frozen=True)
class PlantFunctions:
    """CasADi functions of the plant for one frame shape, gravity and control period.

    Attributes
    ----------
    step : casadi.Function
        ``xi_next = step(xi, u, p)``: RK4 over one control period in ``substeps``,
        torque ``u`` (N m) held, axle friction included.
    out : casadi.Function
        ``(F_n, F_s, E, varphi, ball_world) = out(xi, u, p)``: contact forces (N) with
        the forward dynamics under every torque the frame feels, the motor's ``u`` plus
        the axle friction at ``xi`` (as ``step`` applies it), energy (J), ball-centre
        angle (rad), ball centre in world axes (m).
    geometry : casadi.Function
        ``(g, g', kappa_f) = geometry(phi, p)`` (row vector ``phi``).
    """

    step: ca.Function
    out: ca.Function
    geometry: ca.Function
    control_period: float
    substeps: int

    @staticmethod
    def parameters(
        params: RobotParameters, coulomb: float, coulomb_backward: float | None, viscous: float
    ) -> FloatArray:
        """The vector ``p`` of a plant (see the module doc)."""
        back = coulomb if coulomb_backward is None else coulomb_backward
        return np.array(
            [
                params.ball.mass,
                params.ball.inertia,
                params.frame_inertia,
                params.rolling_radius,
                coulomb,
                back,
                viscous,
            ]
        )

    def check(self, p: FloatArray) -> None:
        """Raise :class:`~butterfly_robot.errors.FrameGeometryError` if the ball of
        rolling radius ``p[3]`` cannot roll on the frame (as ``Geometry.validate``)."""
        phi = _grid()
        mapped = point_map(self.geometry)
        if mapped is not None:
            _, gp, kappa = mapped(phi, p)
        else:
            _, gp, kappa = (np.asarray(a).ravel() for a in self.geometry(phi.reshape(1, -1), p))
        check_ball_centre_curve(phi, kappa, gp, float(p[3]))

    def internal_state(self, x0: ArrayLike, p: FloatArray, nominal: Geometry) -> FloatArray:
        """``(theta, phi, theta_dot, varphi_dot)`` of the plant at the public state ``x0``:
        ``phi`` inverts the plant's ``varphi = g(phi)``, Newton from the nominal inverse."""
        x = np.array(x0, dtype=float)
        turns = np.floor(x[1] / (2 * np.pi))
        target = np.array([x[1] - 2 * np.pi * turns])
        start = nominal.phi_from_varphi(target)
        phi = invert_g(lambda v: self.geometry(v.reshape(1, -1), p), target, start)
        x[1] = float(phi[0] + 2 * np.pi * turns)
        return x


def _grid() -> FloatArray:
    return np.linspace(0.0, 2 * np.pi, VALIDATION_POINTS, endpoint=False)


# One set per (shape, gravity, period, substeps, smoothing) and process: building the
# expressions costs about 0.1 s, a run a few milliseconds.
MEMO_SIZE = 8
_MEMO: Memo[PlantFunctions] = Memo(MEMO_SIZE, by_value=True)


def plant_functions(
    shape: Any, gravity: float, h: float, substeps: int, smoothing: float
) -> PlantFunctions:
    """The plant's functions (memoized; see :class:`PlantFunctions`)."""
    key = (shape, float(gravity), float(h), int(substeps), float(smoothing))
    return _MEMO.get(key, lambda: _build(shape, gravity, h, substeps, smoothing))


def _build(shape: Any, gravity: float, h: float, substeps: int, smoothing: float) -> PlantFunctions:
    s, p_model = parametric_dynamics(shape, gravity)
    xi, u = s.xi, s.u
    # The model's symbols, then the friction's: one input vector of symbols.
    p = ca.vertcat(p_model, ca.SX.sym("p_friction", len(PLANT_PARAMETERS) - 4))
    f = sx_function("f", [xi, u, p], [s.xi_dot()])

    def friction(x: ca.SX) -> ca.SX:
        c = ca.if_else(x[2] > 0, p[4], p[5])
        return -c * ca.tanh(x[2] / smoothing) - p[6] * x[2]

    x_next = rk4_expression(lambda x, v: f(x, v, p), xi, u, h, substeps, friction)
    step = sx_function("plant_step", [xi, u, p], [x_next])
    geo = s.geo
    # The forces under the torque the frame feels: the motor's and the axle's friction.
    felt = u + friction(xi)
    forces = [ca.substitute(f, u, felt) for f in (s.normal_force, s.friction_force)]
    out = sx_function("plant_out", [xi, u, p], [*forces, s.energy, geo.g, s.world_pos])
    geometry = sx_function("plant_geometry", [geo.phi, p], [geo.g, geo.g_prime, geo.kappa_f])
    return PlantFunctions(step, out, geometry, float(h), int(substeps))
