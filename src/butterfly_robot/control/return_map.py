"""The return map of the sampled nonlinear loop, by finite differences.

An independent route to the sampled-data multipliers of :mod:`.sampled`: no
linearization, only the full model of the robot, the controller as it runs, RK4
inside each tick and a crossing found by bisection. Start on the section
``varphi = varphi_0`` at a tick with ``x_perp = (y, y_dot, I)`` perturbed, run until
``varphi = varphi_0 + P`` (``P`` the period of the orbit in ``varphi``), and read
``x_perp`` there; central differences give the 3 x 3 Jacobian.

``feedforward`` says what the torque is between ticks:

* ``"held"``: the whole torque is held, as on the robot. The held feed-forward is a
  forcing that moves the loop's own orbit by ``O(h)``; the map then also depends on
  where the ticks fall in the period, so its eigenvalues are not the multipliers of
  a periodic system (``docs/stabilization.md``).
* ``"continuous"``: the feedback part is held and the nominal feed-forward
  ``u*(varphi)`` is delivered continuously, so the orbit is an exact solution of the
  loop and the map's eigenvalues are the sampled-data multipliers of the tick maps.
"""

from __future__ import annotations

import math
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import NDArray

from butterfly_robot._checks import real
from butterfly_robot.control.controller import TransverseController
from butterfly_robot.model._casadi import sx_function

__all__ = ["return_map_jacobian"]

FloatArray = NDArray[np.float64]

#: RK4 substeps per tick of the plant.
SUBSTEPS = 4
#: Bisection steps for the crossing inside the last tick (h / 2^50 is below rounding).
BISECTIONS = 50


def return_map_jacobian(
    controller: TransverseController,
    control_rate: float,
    *,
    feedforward: str = "continuous",
    eps: tuple[float, float, float] = (1e-5, 1e-4, 1e-3),
) -> FloatArray:
    """Jacobian of ``x_perp -> x_perp`` over one period of the sampled loop (module doc).

    Parameters
    ----------
    controller : TransverseController
        On its own (nominal) model; the plant is that model.
    control_rate : float
        Ticks per second (Hz).
    feedforward : {"continuous", "held"}
    eps : tuple of float
        Central-difference steps in ``y`` (rad), ``y_dot`` (rad/s), ``I`` (rad^2/s^2).

    Returns
    -------
    ndarray, shape (3, 3)
    """
    if feedforward not in ("continuous", "held"):
        raise ValueError(f"`feedforward` must be 'continuous' or 'held', got {feedforward!r}")
    h = 1.0 / real("control_rate", control_rate, lo=0.0, lo_open=True, error=ValueError)
    rd = controller.reduced
    lin = controller.design.linearization
    s = rd.dynamics.sym
    geo = rd.dynamics.geometry
    f = sx_function("f", [s.xi, s.u], [s.xi_dot()])
    per = rd.period
    origin = controller.phase_origin
    sign = 1.0 if lin.varphi_dot0 > 0 else -1.0

    def phase_of(varphi: Any) -> Any:
        return varphi - origin - per * ca.floor((varphi - origin) / per)

    # u*(phase) on the controller's own phase grid.
    grid = controller.phase_grid
    phi_grid = geo.phi_from_varphi(origin + grid)
    vd_grid = sign * np.sqrt(controller.speed_squared_table)
    u_grid = np.asarray(
        lin._f_torque_row(phi_grid[None], vd_grid[None], rd.parameter_values)[0]
    ).ravel()
    u_grid[-1] = u_grid[0]
    u_star = ca.interpolant("u_star", "bspline", [grid.tolist()], u_grid.tolist())
    x_s, du_s, dt_s = ca.SX.sym("x", 4), ca.SX.sym("du"), ca.SX.sym("dt")
    continuous = feedforward == "continuous"

    def deriv(x: Any) -> Any:
        if not continuous:
            return f(x, du_s)
        return f(x, du_s + u_star(phase_of(ca.substitute(s.geo.g, s.geo.phi, x[1]))))

    x = x_s
    step = dt_s / SUBSTEPS
    for _ in range(SUBSTEPS):
        k1 = deriv(x)
        k2 = deriv(x + step / 2 * k1)
        k3 = deriv(x + step / 2 * k2)
        k4 = deriv(x + step * k3)
        x = x + step / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    f_tick = ca.Function("tick", [x_s, du_s, dt_s], [x])
    f_varphi = sx_function("varphi", [s.geo.phi], [s.geo.g])
    f_ustar = sx_function("u_star_phi", [s.geo.phi], [u_star(phase_of(s.geo.g))])
    f_abg = sx_function("abg", [s.geo.phi, rd.p], list(rd.f_abg(s.geo.phi, rd.p)))

    phi0 = float(geo.phi_from_varphi(lin.varphi0))
    row = [float(v) for v in f_abg(phi0, rd.parameter_values)]
    theta0, theta1 = row[6], row[7]
    ystar0 = float(controller.speed_squared_table[0])
    target = lin.varphi0 + sign * per

    def tick(xv: FloatArray, du: float, dt: float) -> FloatArray:
        return np.asarray(f_tick(xv, du, dt)).ravel()

    def crossed(xv: FloatArray) -> bool:
        return sign * (float(f_varphi(xv[1])) - target) >= 0

    def feedforward_at(xv: FloatArray) -> float:
        return float(f_ustar(xv[1])) if continuous else 0.0

    def one_period(xp: FloatArray) -> FloatArray:
        vd = sign * math.sqrt(ystar0 + xp[2])
        xv = np.array([theta0 + xp[0], phi0, theta1 * vd + xp[1], vd])
        while True:
            du = controller.torque_internal(0.0, xv) - feedforward_at(xv)
            xn = tick(xv, du, h)
            if crossed(xn):
                break
            xv = xn
        lo, hi = 0.0, h  # the crossing inside the last tick, the torque still held
        for _ in range(BISECTIONS):
            mid = 0.5 * (lo + hi)
            lo, hi = (lo, mid) if crossed(tick(xv, du, mid)) else (mid, hi)
        return np.asarray(controller.transverse_internal(tick(xv, du, 0.5 * (lo + hi))))

    jac = np.empty((3, 3))
    for j in range(3):
        e = np.zeros(3)
        e[j] = eps[j]
        jac[:, j] = (one_period(e) - one_period(-e)) / (2 * eps[j])
    return jac
