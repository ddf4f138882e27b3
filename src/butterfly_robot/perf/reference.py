"""Reference model: the butterfly robot written directly in NumPy, as by hand.

This is the version a researcher would write without this package: the same
physics (exact ball-centre curve, Euler-Lagrange dynamics in ``(theta, varphi)``,
the thesis' VHC feed-forward), integrated with ``scipy.integrate.solve_ivp``. Nothing
is shared with the package. Every derivative of the geometry is derived by hand in
closed form (below), as a careful researcher's model would have: finite differences
would make the integrator's step size, and so the reference's cost, depend on the
machine's rounding. It serves two purposes:

* an independent check of the package's model (``tests/test_reference_model.py`` and
  ``butterfly-robot bench`` assert that both give the same trajectory over the first
  period of the orbit);
* the baseline of the speed measurements.

Internal state ``xi = (theta, phi, theta_dot, varphi_dot)`` with ``phi`` the contact angle,
as in the package, because ``varphi = g(phi)`` has a closed form and ``phi`` needs no inversion.

The derivatives (a prime is d/d phi, ``P3`` the third derivative). With
``e_r = (sin phi, cos phi)``, ``e_phi = (cos phi, -sin phi)`` (so ``e_r' = e_phi``,
``e_phi' = -e_r``) and ``d_k`` the k-th derivative of ``delta = A - B cos 2 phi``, the
contour ``P = d_0 e_r`` has

    P1 = d_1 e_r + d_0 e_phi
    P2 = (d_2 - d_0) e_r + 2 d_1 e_phi
    P3 = (d_3 - 3 d_1) e_r + (3 d_2 - d_0) e_phi.

With ``L = |P1|`` and the signed curvature ``kappa = (P1 x P2) / L^3``, the normal
``n = k x P1 / L`` turns as ``n' = -kappa P1``, so the ball centre ``rho = P + R n`` has
``rho' = (1 - R kappa) P1`` and ``rho'' = -R kappa' P1 + (1 - R kappa) P2`` with
``kappa' = (P1 x P3) / L^3 - 3 kappa (P1 . P2) / L^2``. Its polar angle (from +y,
towards +x) ``g = atan2(rho_x, rho_y)`` has ``g' = (rho_y rho_x' - rho_x rho_y') / |rho|^2``
and ``g'' = ((rho_y rho_x'' - rho_x rho_y'') - 2 g' (rho . rho')) / |rho|^2``.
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


def _cross(a: np.ndarray, b: np.ndarray) -> float:
    return float(a[0] * b[1] - a[1] * b[0])


def _curve(phi: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``rho``, ``rho'`` and ``rho''`` (derivatives in ``phi``) of the ball centre (m)."""
    s, c = math.sin(phi), math.cos(phi)
    s2, c2 = math.sin(2 * phi), math.cos(2 * phi)
    d0, d1, d2, d3 = A - B * c2, 2 * B * s2, 4 * B * c2, -8 * B * s2
    er, ep = np.array([s, c]), np.array([c, -s])
    p1 = d1 * er + d0 * ep
    p2 = (d2 - d0) * er + 2 * d1 * ep
    p3 = (d3 - 3 * d1) * er + (3 * d2 - d0) * ep
    length = math.hypot(p1[0], p1[1])
    kappa = _cross(p1, p2) / length**3
    kappa1 = _cross(p1, p3) / length**3 - 3 * kappa * float(p1 @ p2) / length**2
    n = np.array([-p1[1], p1[0]]) / length
    rho = d0 * er + R * n
    rho1 = (1 - R * kappa) * p1
    rho2 = -R * kappa1 * p1 + (1 - R * kappa) * p2
    return rho, rho1, rho2


def rho(phi: float) -> np.ndarray:
    """Ball centre in the body frame at contact angle ``phi`` (m)."""
    return _curve(phi)[0]


def g(phi: float) -> float:
    """Ball-centre polar angle, continuous across revolutions."""
    d = A - B * math.cos(2 * phi)
    d1 = 2 * B * math.sin(2 * phi)
    return phi - math.atan2(R * d1, d * (math.hypot(d, d1) + R))


def _g_derivatives(phi: float) -> tuple[float, float, np.ndarray, np.ndarray, np.ndarray]:
    """``g'``, ``g''``, and ``rho``, ``rho'``, ``rho''``."""
    r, r1, r2 = _curve(phi)
    dd = float(r @ r)
    g1 = (r[1] * r1[0] - r[0] * r1[1]) / dd
    g2 = ((r[1] * r2[0] - r[0] * r2[1]) - 2 * g1 * float(r @ r1)) / dd
    return g1, g2, r, r1, r2


def g_prime(phi: float) -> float:
    """``d varphi / d phi``."""
    return _g_derivatives(phi)[0]


def _mass_and_derivative(phi: float) -> tuple[np.ndarray, np.ndarray]:
    """``M`` and ``dM/d varphi`` at contact angle ``phi``."""
    g1, g2, r, r1, r2 = _g_derivatives(phi)
    rv = r1 / g1  # d rho / d varphi
    rv1 = (r2 * g1 - r1 * g2) / g1**2  # d rv / d phi
    sp = math.hypot(rv[0], rv[1])
    sp1 = float(rv @ rv1) / sp
    m11 = J_F + J_B + M_BALL * float(r @ r)
    m12 = M_BALL * _cross(r, rv) - J_B / R * sp
    m22 = (M_BALL + J_B / R**2) * sp**2
    dm11 = 2 * M_BALL * float(r @ r1)
    dm12 = M_BALL * (_cross(r1, rv) + _cross(r, rv1)) - J_B / R * sp1
    dm22 = (M_BALL + J_B / R**2) * 2 * sp * sp1
    mass = np.array([[m11, m12], [m12, m22]])
    dmass = np.array([[dm11, dm12], [dm12, dm22]]) / g1
    return mass, dmass


def mass_matrix(phi: float) -> np.ndarray:
    return _mass_and_derivative(phi)[0]


def _dmass(phi: float) -> np.ndarray:
    return _mass_and_derivative(phi)[1]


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
    g1, _, r, r1, _ = _g_derivatives(phi)
    rv = r1 / g1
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
    return np.array([th_dot, v_dot / g_prime(phi), q_dd[0], q_dd[1]])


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
