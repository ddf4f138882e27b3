r"""Transverse linearization of the nominal rolling orbit (Shiriaev et al., IEEE TAC 2005).

Coordinates (``docs/stabilization.md``):

* ``y = theta - Theta(varphi)`` and ``y_dot = theta_dot - Theta'(varphi) varphi_dot``;
* ``I = varphi_dot^2 - Y*(varphi)``, where ``Y*(varphi) = varphi_dot*^2`` is the squared
  speed of the nominal orbit at the same ``varphi``. The phase along the orbit is
  ``varphi`` itself, so the projection of a state onto the orbit is the orbit point
  with the same ``varphi`` (well defined while ``varphi_dot`` keeps its sign).

Partial feedback linearization. With ``q_dd = a(q, q_dot) + b(q) u``,
``a = -M^-1 (C q_dot + G)`` and ``b = M^-1 B``, the torque

.. math::  u = \frac{v - L a + \Theta'' \dot\varphi^2}{L b},\qquad L = (1, -\Theta'),

gives ``y_dd = v`` exactly. ``L b = alpha / det M``, so it exists wherever ``alpha != 0``.
Since ``d Y*/d varphi = -2 (beta Y* + gamma)/alpha`` on the orbit,

.. math::

    \dot I = 2\dot\varphi\,\big(\ddot\varphi + (\beta(\dot\varphi^2 - I) + \gamma)/\alpha\big)
    =: J(\varphi, \dot\varphi, I, y, \dot y, v),

with ``varphi_dd`` of the full model under that torque. The linearization at
``x_perp = 0`` on the orbit is

.. math::

    \frac{d}{dt} x_\perp = A(t) x_\perp + B(t) v,\quad
    A = \begin{pmatrix} 0 & 1 & 0 \\ 0 & 0 & 0 \\ J_y & J_{\dot y} & J_I
        \end{pmatrix},\quad
    B = \begin{pmatrix} 0 \\ 1 \\ J_v \end{pmatrix},

all partial derivatives by CasADi's automatic differentiation. ``A_33`` is the total
change of ``J`` with ``I`` at fixed ``varphi``, ``J_I + J_{varphi_dot}/(2 varphi_dot)``,
but its second term vanishes: with ``y = y_dot = v = 0`` the ball obeys the reduced
dynamics ``alpha varphi_dd + beta varphi_dot^2 + gamma = 0`` at every speed, so
``J = -2 varphi_dot beta I / alpha`` there, and ``J_{varphi_dot} = 0`` at ``I = 0``
(about 1e-13 in floating point; ``docs/testing.md``). It is left out.
"""

from __future__ import annotations

from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.integrate import solve_ivp

from butterfly_robot.errors import ConvergenceError, VHCError
from butterfly_robot.model._casadi import sx_function
from butterfly_robot.planning.orbit import _reduced_solution
from butterfly_robot.planning.reduced import ReducedDynamics

__all__ = ["TransverseLinearization"]

FloatArray = NDArray[np.float64]


def pfl_torque(
    mass: Any, cq: Any, th1: Any, th2: Any, varphi_dot: Any, v: Any
) -> tuple[Any, Any, Any]:
    """``(u, q_dd, L b)``: the torque that gives ``y_dd = v`` under the VHC, from the
    model's mass matrix ``M``, ``C q_dot + G`` and ``Theta'``, ``Theta''`` at the state
    (CasADi expressions). With ``q_dd = a + b u``, ``a = -M^-1 (C q_dot + G)``,
    ``b = M^-1 (1, 0)`` and ``L = (1, -Theta')``: ``u = (v - L a + Theta'' varphi_dot^2)
    / (L b)``."""
    minv = ca.inv(mass)
    a = -minv @ cq
    b = minv @ ca.DM([1, 0])
    lvec = ca.horzcat(1, -th1)
    lb = lvec @ b
    u = (v - lvec @ a + th2 * varphi_dot**2) / lb
    return u, a + b * u, lb


class TransverseLinearization:
    """The linear periodic transverse system along the orbit through a launch.

    Parameters
    ----------
    reduced : ReducedDynamics
    varphi0, varphi_dot0 : float
        A point of the nominal orbit (rad, rad/s), ``varphi_dot0 != 0``.

    Attributes
    ----------
    period : float
        T (s).
    """

    def __init__(self, reduced: ReducedDynamics, varphi0: float, varphi_dot0: float) -> None:
        self.reduced = reduced
        self.varphi0 = float(varphi0)
        self.varphi_dot0 = float(varphi_dot0)
        # First: a VHC singular on this robot has no integral of motion (VHCError,
        # named), and its reduced dynamics cannot be integrated through alpha = 0.
        iom = reduced.integral_of_motion(varphi0, varphi_dot0)
        sol = _reduced_solution(reduced, varphi0, varphi_dot0, 600.0)
        if not sol.success:
            raise ConvergenceError(f"reduced dynamics integration failed: {sol.message}")
        if len(sol.t_events[0]) == 0:
            # A fact of the configured motion on this robot, not a numerical failure.
            raise VHCError(
                f"no rolling orbit through the launch varphi_dot0 = {self.varphi_dot0:.6g} "
                f"rad/s at varphi0 = {self.varphi0:.6g} rad: it does not roll one way on this "
                "robot; launch faster than the minimal speed `butterfly-robot plan` reports, "
                "or let `butterfly-robot design-vhc` find a motion"
            )
        self.period = float(sol.t_events[0][0])
        self._orbit = sol.sol
        self.iom = iom
        d = reduced.dynamics.sym
        geo = d.geo
        p = reduced.p
        phi, vd = geo.phi, d.varphi_dot
        y = ca.SX.sym("y")
        yd = ca.SX.sym("y_dot")
        i_sym = ca.SX.sym("I")
        v = ca.SX.sym("v")
        alpha, beta, gamma, _, _, _, th, th1, _ = reduced.f_abg(phi, p)
        xi = ca.vertcat(th + y, phi, th1 * vd + yd, vd)
        _, qdd, _ = self._pfl(reduced, xi, v)
        jdot = 2 * vd * (qdd[1] + (beta * (vd**2 - i_sym) + gamma) / alpha)
        args = ca.vertcat(y, yd, i_sym, v)
        grad = ca.jacobian(jdot, args)
        zero = {y: 0, yd: 0, i_sym: 0, v: 0}
        grad0 = ca.substitute(grad, ca.vertcat(*zero.keys()), ca.DM.zeros(4))
        self._f_row3 = sx_function("row3", [phi, vd, p], [grad0])
        # The torque channel, for the sampled-data design (torque held, not v):
        # u_ff = PFL torque for v = 0, its gradient G in (y, y_dot, I), and L b.
        u_ff, _, lb = self._pfl(reduced, xi, ca.DM(0.0))
        g_row = ca.jacobian(u_ff, ca.vertcat(y, yd, vd))
        g_row = ca.horzcat(g_row[0], g_row[1], g_row[2] / (2 * vd))
        sub = ca.vertcat(y, yd)
        outs = [ca.substitute(e, sub, ca.DM.zeros(2)) for e in (u_ff, lb, g_row)]
        self._f_torque_row = sx_function("torque_row", [phi, vd, p], outs)

    @staticmethod
    def _pfl(reduced: ReducedDynamics, xi: Any, v: Any) -> tuple[Any, Any, Any]:
        """Torque that gives ``y_dd = v`` at internal state ``xi``, the resulting ``q_dd``,
        and ``L b``, the gain from the torque to ``y_dd``."""
        s = reduced.dynamics.sym
        sub_from = s.xi
        mass = ca.substitute(s.mass, sub_from, xi)
        cq = ca.substitute(s.coriolis @ s.q_dot + s.gravity, sub_from, xi)
        _, _, _, _, _, _, _, th1, th2 = reduced.f_abg(xi[1], reduced.p)
        return pfl_torque(mass, cq, th1, th2, xi[3], v)

    # -- along the orbit ---------------------------------------------------------------
    def orbit_state(self, t: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """``(phi, varphi_dot)`` of the orbit at times ``t`` (s), extended periodically."""
        tt = np.asarray(t, dtype=float)
        k = np.floor(tt / self.period)
        y = self._orbit(tt - k * self.period)
        # g(phi + P) = g(phi) + P for the symmetry period P, so phi shifts like varphi.
        shift = self.reduced.period * (1 if self.varphi_dot0 > 0 else -1)
        return y[0] + k * shift, y[1]

    def matrices(self, t: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """``A(t)``, ``B(t)`` at times ``t``: shapes ``(..., 3, 3)`` and ``(..., 3)``."""
        tt = np.asarray(t, dtype=float)
        return self._matrices_at(tt.shape, *self.orbit_state(tt.reshape(-1)))

    def _matrices_at(
        self, shape: tuple[int, ...], phi: FloatArray, vd: FloatArray
    ) -> tuple[FloatArray, FloatArray]:
        rows = np.asarray(
            self._f_row3(phi.reshape(1, -1), vd.reshape(1, -1), self.reduced.parameter_values)
        ).reshape(-1, 4)
        n = rows.shape[0]
        a = np.zeros((n, 3, 3))
        a[:, 0, 1] = 1.0
        a[:, 2, 0] = rows[:, 0]
        a[:, 2, 1] = rows[:, 1]
        a[:, 2, 2] = rows[:, 2]
        b = np.zeros((n, 3))
        b[:, 1] = 1.0
        b[:, 2] = rows[:, 3]
        return a.reshape((*shape, 3, 3)), b.reshape((*shape, 3))

    def torque_channel(self, t: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
        """The torque channel along the orbit at times ``t`` (s).

        Returns
        -------
        u_star : ndarray, shape t.shape
            Nominal torque (N m).
        lb : ndarray, shape t.shape
            ``L b``, with ``y_dd = L b (u - u_ff(x))`` (rad/s^2 per N m).
        g : ndarray, shape (..., 3)
            ``G = d u_ff / d x_perp`` at the orbit, where ``u_ff`` is the partial-feedback-
            linearizing torque for ``v = 0`` (N m per unit of ``(y, y_dot, I)``).
        """
        tt = np.asarray(t, dtype=float)
        return self._torque_at(tt.shape, *self.orbit_state(tt.reshape(-1)))

    def _torque_at(
        self, shape: tuple[int, ...], phi: FloatArray, vd: FloatArray
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        pv = self.reduced.parameter_values
        u_s, lb, g = (
            np.asarray(o) for o in self._f_torque_row(phi.reshape(1, -1), vd.reshape(1, -1), pv)
        )
        # CasADi maps a 1 x 3 output over N columns into 1 x 3N.
        return u_s.reshape(shape), lb.reshape(shape), g.reshape((*shape, 3))

    def held_torque_system(self, t: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """``A_u = A - B Lb G`` and ``B_u = B Lb`` at times ``t``: the transverse system
        with the torque deviation ``u - u*`` as input (``control/sampled.py``), from one
        evaluation of the orbit. Shapes ``(..., 3, 3)`` and ``(..., 3)``."""
        tt = np.asarray(t, dtype=float)
        phi, vd = self.orbit_state(tt.reshape(-1))
        a, b = self._matrices_at(tt.shape, phi, vd)
        _, lb, g = self._torque_at(tt.shape, phi, vd)
        bu = b * lb[..., None]
        return a - bu[..., :, None] * g[..., None, :], bu

    def open_loop_monodromy(self, rtol: float = 1e-10) -> FloatArray:
        """Monodromy matrix of ``dx/dt = A(t) x`` over one period (v = 0)."""
        return monodromy(lambda t: self.matrices(t)[0], self.period, rtol)


def monodromy(a_of_t: Any, period: float, rtol: float = 1e-10) -> FloatArray:
    """Monodromy matrix ``Phi(T)`` of ``dx/dt = A(t) x`` with ``Phi(0) = I``."""
    n = np.asarray(a_of_t(0.0)).shape[-1]

    def rhs(t: float, y: FloatArray) -> FloatArray:
        return (np.asarray(a_of_t(t)) @ y.reshape(n, n)).ravel()

    sol = solve_ivp(rhs, (0.0, period), np.eye(n).ravel(), method="DOP853", rtol=rtol, atol=rtol)
    if not sol.success:
        raise ConvergenceError(f"monodromy integration failed: {sol.message}")
    return np.asarray(sol.y[:, -1].reshape(n, n))
