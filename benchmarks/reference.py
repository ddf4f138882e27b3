"""Reference model: the butterfly robot written directly in NumPy, as by hand.

This is the version a researcher would write without this package: the same
physics (exact ball-centre curve, Euler-Lagrange dynamics in ``(theta, varphi)``,
the thesis' VHC feed-forward), integrated with ``scipy.integrate.solve_ivp``. Every
derivative of the geometry is a central finite difference, and nothing is shared
with the package. It serves two purposes:

* an independent check of the package's model (``benchmarks/test_reference.py`` and
  ``butterfly-robot bench`` assert that both give the same trajectory over the first
  period of the orbit);
* the baseline of the speed measurements.

Internal state ``xi = (theta, phi, theta_dot, varphi_dot)`` with ``phi`` the contact angle,
as in the package, because ``varphi = g(phi)`` has a closed form and ``phi`` needs no inversion.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.interpolate import CubicSpline

# Thesis Table 4.1.
M_BALL = 3.0e-3
J_F = 1.581e-3
J_B = 5.48e-7
GRAV = 9.81
R_B = 16.55e-3
R_F = 12.5e-3
A, B = 0.1095, 0.0405
C_VHC = 0.49
R = math.sqrt(R_B**2 - R_F**2)
H1 = 1e-5  # step of first differences (rad)
H2 = 1e-4  # step of second differences (rad)


def rho(phi: float) -> np.ndarray:
    """Ball centre in the body frame at contact angle ``phi`` (m)."""
    s, c = math.sin(phi), math.cos(phi)
    d = A - B * math.cos(2 * phi)
    d1 = 2 * B * math.sin(2 * phi)
    length = math.hypot(d, d1)
    # n = (d xi - d1 e) / L with xi = (sin, cos), e = (cos, -sin)
    nx = (d * s - d1 * c) / length
    ny = (d * c + d1 * s) / length
    return np.array([d * s + R * nx, d * c + R * ny])


def g(phi: float) -> float:
    """Ball-centre polar angle, continuous across revolutions."""
    d = A - B * math.cos(2 * phi)
    d1 = 2 * B * math.sin(2 * phi)
    return phi - math.atan2(R * d1, d * (math.hypot(d, d1) + R))


def _dphi(f, phi: float, h: float = H1):
    return (f(phi + h) - f(phi - h)) / (2 * h)


def mass_matrix(phi: float) -> np.ndarray:
    gp = _dphi(g, phi)
    r = rho(phi)
    rv = _dphi(rho, phi) / gp
    sp = math.hypot(rv[0], rv[1])
    m11 = J_F + J_B + M_BALL * (r @ r)
    m12 = M_BALL * (r[0] * rv[1] - r[1] * rv[0]) - J_B / R * sp
    m22 = (M_BALL + J_B / R**2) * sp**2
    return np.array([[m11, m12], [m12, m22]])


def _dmass(phi: float) -> np.ndarray:
    return _dphi(mass_matrix, phi, H2) / _dphi(g, phi)


def coriolis(phi: float, q_dot: np.ndarray) -> np.ndarray:
    """Christoffel-symbol Coriolis matrix; only d/dvarphi of M is non-zero."""
    dm = _dmass(phi)
    c = np.zeros((2, 2))
    for k in range(2):
        for j in range(2):
            for i in range(2):
                d_kj_i = dm[k, j] if i == 1 else 0.0
                d_ki_j = dm[k, i] if j == 1 else 0.0
                d_ij_k = dm[i, j] if k == 1 else 0.0
                c[k, j] += 0.5 * (d_kj_i + d_ki_j - d_ij_k) * q_dot[i]
    return c


def gravity(theta: float, phi: float) -> np.ndarray:
    r = rho(phi)
    rv = _dphi(rho, phi) / _dphi(g, phi)
    c, s = math.cos(theta), math.sin(theta)
    # P = m g (sin th rho_x + cos th rho_y)
    g1 = M_BALL * GRAV * (c * r[0] - s * r[1])
    g2 = M_BALL * GRAV * (s * rv[0] + c * rv[1])
    return np.array([g1, g2])


def feedforward(xi: np.ndarray) -> float:
    """Thesis eq. 4.4 for Theta = varphi - c sin(2 varphi)."""
    theta, phi, th_dot, v_dot = xi
    v = g(phi)
    t1 = 1 - 2 * C_VHC * math.cos(2 * v)
    t2 = 4 * C_VHC * math.sin(2 * v)
    mass = mass_matrix(phi)
    dir_ = np.array([t1, 1.0])
    alpha = mass[1] @ dir_
    beta = mass[1, 0] * t2 + (coriolis(phi, dir_) @ dir_)[1]
    gamma = gravity(v - C_VHC * math.sin(2 * v), phi)[1]
    v_dd = -(beta * v_dot**2 + gamma) / alpha
    q_dd = np.array([t1 * v_dd + t2 * v_dot**2, v_dd])
    q_dot = np.array([th_dot, v_dot])
    return float(mass[0] @ q_dd + (coriolis(phi, q_dot) @ q_dot)[0] + gravity(theta, phi)[0])


def rhs(t: float, xi: np.ndarray, u: float | None = None) -> np.ndarray:
    """``d xi / dt`` under the feed-forward torque (or a given ``u``)."""
    theta, phi, th_dot, v_dot = xi
    torque = feedforward(xi) if u is None else u
    q_dot = np.array([th_dot, v_dot])
    rhs_q = np.array([torque, 0.0]) - coriolis(phi, q_dot) @ q_dot - gravity(theta, phi)
    q_dd = np.linalg.solve(mass_matrix(phi), rhs_q)
    return np.array([th_dot, v_dot / _dphi(g, phi), q_dd[0], q_dd[1]])


def phase_splines(grid: np.ndarray, gains: np.ndarray, ystar: np.ndarray) -> CubicSpline:
    """Periodic cubic splines of ``(K1, K2, K3, Y*)`` over the phase (a smooth feedback:
    linear interpolation puts a kink in the right-hand side at every table point)."""
    return CubicSpline(grid, np.column_stack([gains, ystar]), bc_type="periodic")


def stabilizing_torque(xi: np.ndarray, origin: float, period: float, spline: CubicSpline) -> float:
    """Transverse feedback ``v = -K x_perp`` through the torque that gives ``y_dd = v``.

    ``spline`` from :func:`phase_splines` on the package controller's phase tables;
    phase = ``varphi - origin`` modulo ``period``.
    """
    theta, phi, th_dot, v_dot = xi
    v = g(phi)
    k1, k2, k3, ystar = spline((v - origin) % period)
    k = np.array([k1, k2, k3])
    t1 = 1 - 2 * C_VHC * math.cos(2 * v)
    t2 = 4 * C_VHC * math.sin(2 * v)
    y = theta - (v - C_VHC * math.sin(2 * v))
    x_perp = np.array([y, th_dot - t1 * v_dot, v_dot**2 - ystar])
    v_cmd = -float(k @ x_perp)
    q_dot = np.array([th_dot, v_dot])
    minv = np.linalg.inv(mass_matrix(phi))
    h = coriolis(phi, q_dot) @ q_dot + gravity(theta, phi)
    # q_dd = minv ([u, 0] - h); y_dd = theta_dd - t1 varphi_dd - t2 varphi_dot^2 = a u + b.
    a = minv[0, 0] - t1 * minv[1, 0]
    b = -(minv[0] - t1 * minv[1]) @ h - t2 * v_dot**2
    return (v_cmd - b) / a


def launch(varphi_dot0: float = 4.3) -> np.ndarray:
    """Initial internal state on the VHC at varphi = 0 (where phi = 0 too)."""
    return np.array([0.0, 0.0, (1 - 2 * C_VHC) * varphi_dot0, varphi_dot0])
