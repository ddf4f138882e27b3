r"""The friction window: the torques that keep the ball from slipping, on the model.

At a state ``xi`` the normal and friction forces on the ball are affine in the motor
torque ``u`` (the accelerations are, and the forces are linear in them):
``F_n(u) = a_n + b_n u`` and ``F_s(u) = a_s + b_s u`` (N, with ``u`` in N m). The ball
rolls without slipping while ``|F_s| <= mu F_n``, i.e. while both
``(+-b_s - mu b_n) u <= mu a_n -+ a_s`` hold: an interval ``[u_lo, u_hi]`` of torques,
possibly empty or unbounded on one side. ``|F_s| <= mu F_n`` implies ``F_n >= 0``, so
the window also keeps the contact.

A torque law clipped into the window never asks its model for more friction than
``mu``. When the window is empty (no torque keeps the ball rolling at that state) the
torque is left as it is: no choice of ``u`` helps there, and the law's own torque is
the best bet to get back to where one does.
"""

from __future__ import annotations

from typing import Any

import casadi as ca

from butterfly_robot._checks import real
from butterfly_robot.config import FRICTION_LIMIT_MAX

__all__ = ["check_friction_limit", "clip_to_window", "torque_window"]


def check_friction_limit(value: Any, label: str = "friction_limit") -> float:
    """``value`` as a friction coefficient in ``(0, FRICTION_LIMIT_MAX]``, or a
    ``ValueError`` that names ``label``."""
    return real(label, value, lo=0.0, lo_open=True, hi=FRICTION_LIMIT_MAX, error=ValueError)


def torque_window(dynamics_sym: Any, mu: float) -> tuple[ca.SX, ca.SX]:
    """``(u_lo, u_hi)`` (N m), expressions in the internal state ``dynamics_sym.xi``.

    Parameters
    ----------
    dynamics_sym : SymbolicDynamics
        The model (``Dynamics.sym``), whose ``normal_force`` and ``friction_force`` are
        expressions in ``xi`` and the torque ``u``.
    mu : float
        Friction coefficient to stay within (-).

    Returns
    -------
    u_lo, u_hi : casadi.SX
        Bounds of the window; ``-inf`` / ``+inf`` where a side is open, and
        ``u_lo > u_hi`` where the window is empty.
    """
    m = check_friction_limit(mu, "mu")
    s = dynamics_sym
    zero = ca.SX(0)
    a_n = ca.substitute(s.normal_force, s.u, zero)
    a_s = ca.substitute(s.friction_force, s.u, zero)
    b_n = ca.substitute(ca.jacobian(s.normal_force, s.u), s.u, zero)
    b_s = ca.substitute(ca.jacobian(s.friction_force, s.u), s.u, zero)
    lo = ca.SX(-ca.inf)
    hi = ca.SX(ca.inf)
    for sign in (1.0, -1.0):
        # sign F_s <= mu F_n  <=>  k u <= c
        k = sign * b_s - m * b_n
        c = m * a_n - sign * a_s
        bound = c / ca.if_else(k == 0, 1.0, k)
        hi = ca.if_else(k > 0, ca.fmin(hi, bound), hi)
        lo = ca.if_else(k < 0, ca.fmax(lo, bound), lo)
        # k = 0: the side holds for every u or for none.
        empty = ca.logic_and(k == 0, c < 0)
        lo = ca.if_else(empty, ca.inf, lo)
        hi = ca.if_else(empty, -ca.inf, hi)
    return lo, hi


def clip_to_window(u: ca.SX, lo: ca.SX, hi: ca.SX) -> ca.SX:
    """``u`` clipped into ``[lo, hi]``; ``u`` itself where the window is empty."""
    return ca.if_else(lo <= hi, ca.fmin(ca.fmax(u, lo), hi), u)
