r"""The orbit a controller can hold on a ball whose radius differs from the model's.

A ball of radius ``R_b (1 + eps)`` under the same VHC has other reduced dynamics
(``alpha``, ``beta``, ``gamma`` change with the rolling radius; the ball's mass cancels
and the frame inertia does not enter on the constraint). Its orbits are

    Y_eps(varphi; c) = exp(-psi_eps(varphi)) (c - F_eps(varphi)),

one for each level ``c``, and none of them is the planned ``Y*(varphi)`` exactly. A
controller that drives ``I = varphi_dot^2 - Y*`` to zero on such a plant fights the
plant's own dynamics all along the period, and in the realistic loop that leaves
``|I|`` above the ``held`` tolerance on balls a few per cent off.

For each ``eps`` the plant's orbit nearest the planned one, in the largest distance
over a period, is ``Y_eps(.; c*)`` with the level ``c*`` that makes
``max |Y_eps - Y*|`` least (:func:`~butterfly_robot.planning.robust.minimax_shift`;
the levels differ by multiples of ``exp(-psi_eps)``). :func:`nearest_orbit_offset`
computes that orbit's offset ``D(varphi; eps) = Y_eps(varphi; c*) - Y*(varphi)`` exactly, and
:func:`radius_sensitivity` fits ``D = eps S1 + eps^2 S2`` by least squares through the
offsets at :data:`FIT_POINTS` (the fit is exact at ``eps = 0``, where ``D = 0``). A
straight line ``eps S1`` alone misses the offset by about 30 % of its size at 5 % on the
default robot's motions; the quadratic, measured, by less than 2 % (``tests/test_radius.py``).

The controller, given an estimate of ``eps`` (the observer's radius state), regulates
``I_eps = varphi_dot^2 - Y* - eps S1 - eps^2 S2`` instead of ``I``
(:meth:`~butterfly_robot.control.TransverseController.radius_torque_function`). The
verdict still measures ``I`` against the planned orbit.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from butterfly_robot._memo import Memo
from butterfly_robot.planning.robust import minimax_shift

__all__ = [
    "FIT_POINTS",
    "BallModel",
    "ball_model",
    "nearest_orbit_offset",
    "radius_parameters",
    "radius_sensitivity",
]

FloatArray = NDArray[np.float64]

#: Relative radius errors whose nearest orbits the fit goes through: the +-5 % of a
#: measured ball, with room on both sides.
FIT_POINTS = (-0.06, -0.03, 0.03, 0.06)


@dataclass(frozen=True)
class BallModel:
    """The symbolic model of the ball of radius ``R_b (1 + eps)`` for a symbol ``eps``.

    ``sym`` is :func:`~butterfly_robot.model.dynamics.parametric_dynamics`' model, whose
    expressions take ``p_model = (m, J_b, J_f, R)``; :meth:`on_ball` puts that ball's
    parameters (:func:`radius_parameters` of ``eps``) in."""

    sym: Any
    p_model: Any
    eps: Any
    p_ball: Any

    def on_ball(self, expr: Any) -> Any:
        """``expr`` (in ``p_model``) on the ball of radius ``R_b (1 + eps)``."""
        import casadi as ca

        return ca.substitute(expr, self.p_model, self.p_ball)


_BALL_MODELS: Memo[BallModel] = Memo(4, by_value=True)


def ball_model(params: Any) -> BallModel:
    """:class:`BallModel` of ``params`` (memoized by value: the parametric model costs
    about 0.1 s to build, and the observer and the controller share it)."""
    return _BALL_MODELS.get((params,), lambda: _build_ball_model(params))


def _build_ball_model(params: Any) -> BallModel:
    import casadi as ca

    from butterfly_robot.model.dynamics import parametric_dynamics

    sym, p_model = parametric_dynamics(params.shape, params.gravity)
    eps = ca.SX.sym("eps")
    return BallModel(sym, p_model, eps, radius_parameters(params, eps))


def radius_parameters(params: Any, eps: Any) -> Any:
    """The parametric model's ``p = (m, J_b, J_f, R)``
    (:func:`~butterfly_robot.model.dynamics.parametric_dynamics`) of the ball of radius
    ``R_b (1 + eps)``: the same ball, larger, so ``J_b (1 + eps)^2`` (as
    :meth:`~butterfly_robot.model.parameters.RobotParameters.perturbed`); the mass and
    the frame as ``params``; the rolling radius ``sqrt(R_b^2 (1 + eps)^2 - r_f^2)``.
    ``eps`` is a CasADi symbol or expression."""
    import casadi as ca

    rb = params.ball.radius * (1 + eps)
    return ca.vertcat(
        params.ball.mass,
        params.ball.inertia * (1 + eps) ** 2,
        params.frame_inertia,
        ca.sqrt(rb * rb - params.ball.half_gap**2),
    )


def nearest_orbit_offset(
    reduced: Any, varphi0: float, varphi_dot0: float, varphi: FloatArray, eps: float
) -> FloatArray:
    """``D(varphi; eps)`` (rad^2/s^2): the offset from the planned orbit ``Y*`` of the
    orbit nearest it (largest distance over ``varphi``) of the ball of radius
    ``R_b (1 + eps)`` under the same VHC.

    Parameters
    ----------
    reduced : ReducedDynamics
        The nominal model under the VHC (its parameter values included).
    varphi0, varphi_dot0 : float
        The planned orbit's launch state (rad, rad/s).
    varphi : ndarray, shape (N,)
        Where to evaluate (rad), within one period from ``varphi0``.
    eps : float
        Relative error of the ball radius (the ball inertia scales with ``R_b^2``).
    """
    from butterfly_robot.model.robot import Robot
    from butterfly_robot.planning.reduced import ReducedDynamics

    v = np.asarray(varphi, dtype=float)
    planned = reduced.integral_of_motion(varphi0, varphi_dot0).speed_squared(v)
    dyn = Robot(reduced.dynamics.params.perturbed(ball_radius=eps)).dynamics
    rd = ReducedDynamics(dyn, reduced.vhc, reduced.p if reduced.p.numel() else None)
    if len(reduced.parameter_values):
        rd = rd.with_parameters(reduced.parameter_values)
    # Through the launch state, then moved along the plant's own levels exp(-psi_eps).
    iom = rd.integral_of_motion(varphi0, varphi_dot0)
    offset = iom.speed_squared(v) - planned
    psi, _ = iom.psi_and_f(v)
    level = np.exp(-psi)
    return np.asarray(offset - minimax_shift(offset, level) * level, dtype=float)


def radius_sensitivity(
    reduced: Any, varphi0: float, varphi_dot0: float, varphi: FloatArray
) -> FloatArray:
    """``(S1, S2)`` at ``varphi``, shape ``(N, 2)`` (rad^2/s^2 per unit and per unit
    squared of the relative radius error): the orbit nearest the planned one of a ball
    of radius ``R_b (1 + eps)`` is about ``Y* + eps S1 + eps^2 S2`` (the module doc).

    Parameters as :func:`nearest_orbit_offset`.
    """
    eps = np.array(FIT_POINTS)
    offsets = np.stack(
        [nearest_orbit_offset(reduced, varphi0, varphi_dot0, varphi, float(e)) for e in eps]
    )
    # Least squares of D = eps S1 + eps^2 S2 through the fit points, at every varphi.
    design = np.column_stack([eps, eps**2])
    coef, *_ = np.linalg.lstsq(design, offsets, rcond=None)
    return np.asarray(coef.T, dtype=float)
