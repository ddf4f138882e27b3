r"""The equations of motion as a regressor: linear in the inertial parameters.

For a given frame contour and ball radius (the geometry), the equations of motion

.. math::
    M(q) \ddot q + C(q, \dot q) \dot q + G(q) = (u - \tau_f, 0)^T

are linear in ``p = (J_f, m, J_b)``: every entry of ``M`` is ``J_f``, ``m`` or ``J_b``
times a function of ``varphi`` (``docs/model.md``), ``C`` comes from the derivatives
of ``M``, and ``G`` is ``m`` times a function of ``q``. So each row is
``Y(q, q_dot, q_dd) p``, with ``Y`` the Jacobian of the row with respect to ``p``
(exact, the rows being linear). The frame row does not contain ``J_f`` in the ball
row: the ball row is ``m Y_2m + J_b Y_2J = 0``, which fixes only ``J_b / m``.
The axle friction ``tau_f = c_+ [theta_dot > 0] - c_- [theta_dot < 0] + b theta_dot``
is linear in ``(c_+, c_-, b)`` too.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import casadi as ca

from butterfly_robot.model._casadi import sx_function
from butterfly_robot.model.dynamics import eom_terms
from butterfly_robot.model.robot import Robot

__all__ = ["INERTIAL", "momentum_regressor", "regressor_function"]

#: The inertial parameters, in the regressor's column order.
INERTIAL = ("frame_inertia", "ball_mass", "ball_inertia")


@dataclass(frozen=True)
class _Symbolic:
    """The model's terms with ``p = (J_f, m, J_b)`` as symbols."""

    p: ca.SX
    xi: ca.SX
    q_dot: ca.SX
    theta: ca.SX
    terms: tuple[Any, ...]  # what eom_terms returns
    geo: object


def _symbolic(robot: Robot) -> _Symbolic:
    jf, m, jb = ca.SX.sym("J_f"), ca.SX.sym("m"), ca.SX.sym("J_b")
    prm = robot.params
    geo = robot.dynamics.sym.geo
    theta, theta_dot, varphi_dot = ca.SX.sym("theta"), ca.SX.sym("theta_dot"), ca.SX.sym("vd")
    q_dot = ca.vertcat(theta_dot, varphi_dot)
    terms = eom_terms(geo, theta, q_dot, m, jb, jf, prm.rolling_radius, prm.gravity)
    xi = ca.vertcat(theta, geo.phi, theta_dot, varphi_dot)
    return _Symbolic(ca.vertcat(jf, m, jb), xi, q_dot, theta, terms, geo)


def regressor_function(robot: Robot) -> ca.Function:
    """``(xi, qdd) -> (Y, rest)``: the rows of the equations of motion, ``Y`` (2 x 3) their
    Jacobian in ``p = (J_f, m, J_b)``, and ``rest`` (2,) what does not depend on ``p``
    (zero up to rounding: tested). ``xi = (theta, phi, theta_dot, varphi_dot)``,
    ``qdd = (theta_dd, varphi_dd)``."""
    s = _symbolic(robot)
    mass, _, _, coriolis, gravity, _, _ = s.terms
    qdd = ca.SX.sym("qdd", 2)
    rows = mass @ qdd + coriolis @ s.q_dot + gravity
    y = ca.jacobian(rows, s.p)
    rest = ca.substitute(rows, s.p, ca.DM.zeros(3))
    return sx_function("regressor", [s.xi, qdd], [ca.densify(y), ca.densify(rest)])


def momentum_regressor(robot: Robot) -> ca.Function:
    """``xi -> (Y_pi, Y_f)``: the generalized momentum ``pi = M(q) q_dot`` and the force
    ``dL/dq = 1/2 q_dot^T dM/dq q_dot - dP/dq``, each (2 x 3), linear in
    ``p = (J_f, m, J_b)``.

    The equations of motion integrated over ``[t_a, t_b]`` read
    ``(Y_pi(t_b) - Y_pi(t_a) - int Y_f dt) p = int (u - tau_f, 0) dt``: no acceleration
    appears, only the velocities, which a camera at 120 Hz gives far more precisely.
    """
    s = _symbolic(robot)
    mass, dmass, _, _, _, _, potential = s.terms
    geo: Any = s.geo
    pi = mass @ s.q_dot
    force = ca.vertcat(
        -ca.jacobian(potential, s.theta),
        0.5 * ca.dot(s.q_dot, dmass @ s.q_dot) - geo.d_dvarphi(potential),
    )
    return sx_function(
        "momentum_regressor",
        [s.xi],
        [ca.densify(ca.jacobian(pi, s.p)), ca.densify(ca.jacobian(force, s.p))],
    )
