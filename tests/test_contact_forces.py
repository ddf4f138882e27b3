"""The contact forces checked by an independent route: Newton's law for the ball.

Along a trajectory of the model with the frame and the ball both turning fast
(``theta_dot`` 3 to 4 rad/s, ``varphi_dot`` 2 to 9 rad/s, the ball in contact
throughout, so that the Coriolis term ``2 p_tv theta_dot varphi_dot`` of the ball's
acceleration is large), the ball's world
position ``Pi(theta) rho(phi)`` is written here from the closed form of the butterfly
contour (nothing of the package's geometry), sampled densely from a tight integration
(DOP853, rtol 1e-12), and differentiated twice by an 8th-order central difference. Then

    m a + m g_vec = F_n Pi(theta) n + F_s Pi(theta) tau      (Newton, world frame)
    F_s = J_b d(omega_b)/dt / R                               (the ball's rotation law)

where ``F_n``, ``F_s`` are what :meth:`Dynamics.constraint_forces_internal` reports and
``omega_b = d/dt (theta - s(phi) / R)`` with ``s`` the arc length of the ball-centre
path, here by Gauss-Legendre quadrature of the closed form.

Tolerance, from the error estimate of the difference quotient at step ``h``: its
truncation error is ``|D(h) - D(2 h)| / 255`` (8th order: the ``2 h`` quotient errs
256 times more), and the integrator's error ``e`` in what is differenced (rtol 1e-12 of
its largest value) adds at most ``e sum|c_k| / h^2``. The check allows 3 times their
sum, times the mass (or ``J_b / R``). At ``h = 1 ms`` on this motion that is about
1e-8 N against forces of 1e-2 N, where dropping the factor 2 of the Coriolis term moves
the forces by about 1e-3 N.
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import integrate_free

#: 8th-order central differences on 9 points (first and second derivative).
D1 = np.array([1 / 280, -4 / 105, 1 / 5, -4 / 5, 0.0, 4 / 5, -1 / 5, 4 / 105, -1 / 280])
D2 = np.array([-1 / 560, 8 / 315, -1 / 5, 8 / 5, -205 / 72, 8 / 5, -1 / 5, 8 / 315, -1 / 560])
OFFSETS = np.arange(-4, 5)
#: Start of the trajectory (public state) and the times the forces are checked at.
X0 = [0.0, 0.0, 3.4, 8.0]
T_CHECK = np.linspace(0.05, 0.95, 31)
#: Step of the difference quotient (s).
H = 1e-3
#: The integrator's relative tolerance.
RTOL = 1e-12
#: Gauss-Legendre nodes and weights on [-1, 1] for the arc length.
GL_X, GL_W = np.polynomial.legendre.leggauss(80)


def butterfly_frames(phi: np.ndarray, a: float, b: float, r: float):
    """Ball centre ``rho``, unit tangent ``tau``, normal ``n = k x tau`` and
    ``|d rho / d phi|`` of the butterfly ``delta = a - b cos 2 phi``, from the closed form
    (docs/naming.md: a point at angle phi is ``delta (sin phi, cos phi)``)."""
    d0 = a - b * np.cos(2 * phi)
    d1 = 2 * b * np.sin(2 * phi)
    d2 = 4 * b * np.cos(2 * phi)
    e_r = np.stack([np.sin(phi), np.cos(phi)], axis=-1)
    e_p = np.stack([np.cos(phi), -np.sin(phi)], axis=-1)
    p1 = d1[..., None] * e_r + d0[..., None] * e_p
    p2 = (d2 - d0)[..., None] * e_r + 2 * d1[..., None] * e_p
    length = np.linalg.norm(p1, axis=-1)
    tau = p1 / length[..., None]
    n = np.stack([-tau[..., 1], tau[..., 0]], axis=-1)
    kappa = (p1[..., 0] * p2[..., 1] - p1[..., 1] * p2[..., 0]) / length**3
    rho = d0[..., None] * e_r + r * n
    return rho, tau, n, (1 - r * kappa) * length


def rotate(theta: np.ndarray, v: np.ndarray) -> np.ndarray:
    c, s = np.cos(theta), np.sin(theta)
    return np.stack([c * v[..., 0] - s * v[..., 1], s * v[..., 0] + c * v[..., 1]], axis=-1)


@pytest.fixture(scope="module")
def trajectory(robot):
    """The free motion (u = 0) from ``X0`` over 1 s, rtol 1e-12, as a dense solution."""
    return integrate_free(robot, X0, 1.0, rtol=RTOL)


def samples(sol, step: float) -> np.ndarray:
    """Internal states at ``T_CHECK + k step`` for the 9 stencil offsets, ``(9, N, 4)``."""
    return np.stack([sol.sol(T_CHECK + k * step).T for k in OFFSETS])


def second_derivative(values, step: float) -> tuple[np.ndarray, float]:
    """The 8th-order second difference of ``values(step)`` (samples at the 9 offsets,
    first axis) at ``T_CHECK``, and its error bound (see the module doc)."""
    v_h, v_2h = values(step), values(2 * step)
    d_h = np.tensordot(D2, v_h, axes=(0, 0)) / step**2
    d_2h = np.tensordot(D2, v_2h, axes=(0, 0)) / (2 * step) ** 2
    truncation = np.max(np.abs(d_h - d_2h)) / 255
    noise = RTOL * np.max(np.abs(v_h)) * np.sum(np.abs(D2)) / step**2
    return d_h, float(truncation + noise)


def world_acceleration(robot, sol, step: float = H) -> tuple[np.ndarray, float]:
    """``d^2 (Pi rho) / dt^2`` at ``T_CHECK`` (``(N, 2)``, m/s^2) and its error bound."""
    p = robot.params

    def position(h: float) -> np.ndarray:
        xi = samples(sol, h)
        rho, _, _, _ = butterfly_frames(xi[..., 1], p.shape.a, p.shape.b, p.rolling_radius)
        return rotate(xi[..., 0], rho)

    return second_derivative(position, step)


def spin_rate(robot, sol, step: float = H) -> tuple[np.ndarray, float]:
    """``d omega_b / dt`` at ``T_CHECK`` (rad/s^2) and its error bound: the second
    difference of the ball's rotation angle ``theta - s(phi) / R``, with ``s`` the
    arc length from ``phi(0)`` by Gauss-Legendre quadrature of ``|d rho / d phi|``."""
    p = robot.params
    r = p.rolling_radius
    phi0 = float(sol.sol(0.0)[1])

    def angle(h: float) -> np.ndarray:
        xi = samples(sol, h)
        phi = xi[..., 1]
        half = (phi - phi0) / 2
        nodes = phi0 + half[..., None] * (GL_X + 1)
        speed = butterfly_frames(nodes, p.shape.a, p.shape.b, r)[3]
        arc = half * np.sum(GL_W * speed, axis=-1)
        return xi[..., 0] - arc / r

    return second_derivative(angle, step)


def test_the_trajectory_turns_the_frame_and_rolls_the_ball_fast(robot, trajectory):
    """The check is made where the Coriolis term is large and the ball is in contact:
    |theta_dot| >= 3 and |varphi_dot| >= 2 rad/s, F_n > 0 at every checked time."""
    xi = trajectory.sol(T_CHECK).T
    assert np.min(np.abs(xi[:, 2])) > 3.0 and np.min(np.abs(xi[:, 3])) > 2.0
    fn, _ = robot.dynamics.constraint_forces_internal(xi, 0.0)
    assert np.min(fn) > 0


def reported_force(robot, xi: np.ndarray, scale_fn: float = 1.0) -> np.ndarray:
    """``F_n Pi n + F_s Pi tau`` (N, world frame) from the model's forces, with the frame
    of the contact from the closed form."""
    p = robot.params
    fn, fs = robot.dynamics.constraint_forces_internal(xi, 0.0)
    _, tau, n, _ = butterfly_frames(xi[:, 1], p.shape.a, p.shape.b, p.rolling_radius)
    return scale_fn * fn[:, None] * rotate(xi[:, 0], n) + fs[:, None] * rotate(xi[:, 0], tau)


def test_newton_law_for_the_ball_gives_the_reported_contact_forces(robot, trajectory):
    """``m a + m g_vec`` (the force the frame must exert on the ball, world frame) equals
    the model's normal and friction forces rotated with the frame."""
    p = robot.params
    m = p.ball.mass
    accel, bound = world_acceleration(robot, trajectory)
    contact = m * (accel + np.array([0.0, p.gravity]))
    tol = 3 * m * bound
    # The bound is far below the forces (1e-2 N) and the Coriolis term's share (1e-3 N).
    assert tol < 1e-7, tol
    xi = trajectory.sol(T_CHECK).T
    np.testing.assert_allclose(reported_force(robot, xi), contact, rtol=0, atol=tol)


def test_the_friction_force_obeys_the_ball_rotation_law(robot, trajectory):
    """``F_s = J_b d(omega_b)/dt / R`` with ``omega_b`` from the rolling kinematics."""
    p = robot.params
    rate, bound = spin_rate(robot, trajectory)
    r = p.rolling_radius
    tol = 3 * p.ball.inertia * bound / r
    xi = trajectory.sol(T_CHECK).T
    _, fs = robot.dynamics.constraint_forces_internal(xi, 0.0)
    assert np.max(np.abs(fs)) > 1e3 * tol, (np.max(np.abs(fs)), tol)
    np.testing.assert_allclose(fs, p.ball.inertia * rate / r, rtol=0, atol=tol)


def test_the_check_sees_a_wrong_force(robot, trajectory):
    """The same comparison with the normal force 0.1 % off fails by far: the tolerance is
    far below the forces (so the check is not vacuous)."""
    p = robot.params
    accel, bound = world_acceleration(robot, trajectory)
    contact = p.ball.mass * (accel + np.array([0.0, p.gravity]))
    xi = trajectory.sol(T_CHECK).T
    wrong = reported_force(robot, xi, scale_fn=1.001)
    assert np.max(np.abs(wrong - contact)) > 100 * 3 * p.ball.mass * bound
