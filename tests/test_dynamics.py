"""Dynamics: energy conservation, passivity structure, circle closed form, forces."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import integrate_free

from butterfly_robot import Butterfly, Circle, CircleModel, Ellipse, Robot, RobotParameters

SHAPES = [Butterfly(), Ellipse(), Circle(0.1)]
STARTS = [
    [0.0, 0.3, 0.0, 0.0],
    [0.2, -1.0, 1.5, 3.0],
    [-0.5, 2.5, -2.0, -6.0],
]


@pytest.mark.parametrize("shape", SHAPES, ids=lambda s: s.name)
@pytest.mark.parametrize("x0", STARTS)
def test_energy_conserved_without_torque(shape, x0):
    robot = Robot(RobotParameters(shape=shape))
    sol = integrate_free(robot, x0, 20.0)
    x = robot.dynamics.to_public(sol.y.T)
    e = robot.dynamics.energy(x)
    scale = np.max(np.abs(e))
    assert np.max(np.abs(e - e[0])) / scale <= 1e-9


@pytest.mark.parametrize("shape", SHAPES, ids=lambda s: s.name)
def test_dM_dt_minus_2C_is_skew_symmetric(shape):
    d = Robot(RobotParameters(shape=shape)).dynamics
    x = np.random.default_rng(7).normal(scale=3.0, size=(200, 4))
    m_dot = d.mass_matrix_derivative(x) * x[:, 3, None, None]
    s = m_dot - 2 * d.coriolis_matrix(x)
    scale = np.max(np.abs(m_dot))
    assert np.max(np.abs(s + s.transpose(0, 2, 1))) <= 1e-13 * scale


def test_mass_matrix_positive_definite(robot):
    x = np.random.default_rng(3).normal(scale=3.0, size=(500, 4))
    assert np.all(np.linalg.eigvalsh(robot.dynamics.mass_matrix(x)) > 0)


def test_general_model_equals_circle_closed_form():
    params = RobotParameters(shape=Circle(0.1))
    general = Robot(params).dynamics
    closed = CircleModel(params)
    x = np.random.default_rng(11).normal(scale=3.0, size=(100, 4))
    m_ref = closed.mass_matrix(x)
    np.testing.assert_allclose(
        general.mass_matrix(x), m_ref, rtol=1e-12, atol=1e-12 * np.abs(m_ref).max()
    )
    np.testing.assert_allclose(general.coriolis_matrix(x), 0.0, atol=1e-12 * np.abs(m_ref).max())
    g_ref = closed.gravity_vector(x)
    np.testing.assert_allclose(
        general.gravity_vector(x), g_ref, rtol=1e-12, atol=1e-12 * np.abs(g_ref).max()
    )


def test_energy_balance_with_torque(robot):
    """dE/dt = u theta_dot: the torque's power is the only source of energy."""
    d = robot.dynamics
    x = np.random.default_rng(5).normal(size=(50, 4))
    u = np.random.default_rng(6).normal(scale=0.05, size=50)
    h = 1e-6
    xdot = d.state_derivative(x, u)
    de = (d.energy(x + h * xdot) - d.energy(x - h * xdot)) / (2 * h)
    np.testing.assert_allclose(de, u * x[:, 2], rtol=1e-6, atol=1e-9)


def test_friction_force_drives_ball_spin(robot):
    """F_s = J_b d(omega_b)/dt / R along a simulated trajectory (the ball's rotation law)."""
    sol = integrate_free(robot, [0.0, 0.4, 0.0, 2.0], 2.0)
    d = robot.dynamics
    t = np.linspace(0.1, 1.9, 37)
    h = 1e-5
    spin = [d.ball_spin(d.to_public(sol.sol(t + k * h).T)) for k in (-1, 1)]
    spin_rate = (spin[1] - spin[0]) / (2 * h)
    _, fs = d.constraint_forces(d.to_public(sol.sol(t).T), 0.0)
    expected = robot.params.ball.inertia * spin_rate / robot.params.rolling_radius
    np.testing.assert_allclose(fs, expected, rtol=1e-6, atol=1e-9)


def test_normal_force_of_ball_resting_on_top_of_circle():
    """Ball at rest on top of a fixed circle: F_n = m g, F_s = 0 (statics)."""
    robot = Robot(RobotParameters(shape=Circle(0.1)))
    fn, fs = robot.dynamics.constraint_forces([0.0, 0.0, 0.0, 0.0], 0.0)
    m, g = robot.params.ball.mass, robot.params.gravity
    assert fn == pytest.approx(m * g, rel=1e-12)
    assert abs(fs) < 1e-15


def test_centripetal_term_in_normal_force():
    """Thesis error 3: the centripetal term of the frame rotation.

    Ball at the top of a circle, frame spinning at w, ball at rest relative to the frame
    (varphi_dot = 0). The normal component of the ball's acceleration is the centripetal
    -w^2 R_d whatever the angular accelerations (they act along the tangent), so
    F_n = m (g - w^2 R_d). Dropping the term would give F_n = m g.
    """
    params = RobotParameters(shape=Circle(0.1))
    d = Robot(params).dynamics
    w = 3.0
    m, g = params.ball.mass, params.gravity
    r_d = 0.1 + params.rolling_radius
    for u in (0.0, 0.05, -0.05):
        fn, _ = d.constraint_forces([0.0, 0.0, w, 0.0], u)
        assert fn == pytest.approx(m * (g - w**2 * r_d), rel=1e-12)


def test_thesis_coriolis_fails_energy_on_butterfly_but_not_on_circle():
    """Thesis error 2: its C is not the Euler-Lagrange one; the circle hides it."""
    from scipy.integrate import solve_ivp

    from butterfly_robot.model.dynamics import thesis_coriolis_rhs

    drift = {}
    for shape in (Butterfly(), Circle(0.1)):
        d = Robot(RobotParameters(shape=shape)).dynamics
        f = thesis_coriolis_rhs(d)
        xi0 = d.to_internal(np.array([0.0, 0.3, 0.0, 2.0]))
        sol = solve_ivp(
            lambda t, y, f=f: np.asarray(f(y, 0.0)).ravel(),
            (0, 10),
            xi0,
            method="DOP853",
            rtol=1e-12,
            atol=1e-12,
        )
        e = d.energy(d.to_public(sol.y.T))
        drift[shape.name] = np.max(np.abs(e - e[0])) / abs(e[0])
    assert drift["butterfly"] > 1e-3
    assert drift["circle"] < 1e-9


FORCE_STATES = [
    [0.3, 0.4, 1.7, -2.5],
    [-1.1, 2.0, -0.8, 4.0],
    [2.5, -0.7, 2.2, 1.3],
]


def _rot2(theta):
    c, s = np.cos(theta), np.sin(theta)
    return np.array([[c, -s], [s, c]])


@pytest.mark.parametrize("xi", FORCE_STATES)
def test_constraint_forces_are_newton_on_the_world_path_of_the_ball(robot, xi):
    """F_n Pi n + F_s Pi tau = m a + m g e_y, with a the second difference in time of
    Pi(theta) rho(phi) along the model's own accelerations (all terms of a: theta_dd,
    varphi_dd, theta_dot^2, theta_dot varphi_dot, varphi_dot^2)."""
    d, geo = robot.dynamics, robot.dynamics.geometry
    m, grav = d.params.ball.mass, d.params.gravity
    xi = np.asarray(xi)
    u = 0.03
    th, ph, thd, vd = xi
    thdd, vdd = d.acceleration(d.to_public(xi), u)
    gp = float(geo.g_prime(ph))
    e = 1e-5
    gpp = float(geo.g_prime(ph + e) - geo.g_prime(ph - e)) / (2 * e)
    phd = vd / gp
    phdd = (vdd - gpp * phd**2) / gp

    def pos(t):
        return _rot2(th + thd * t + 0.5 * thdd * t**2) @ geo.ball_centre(
            ph + phd * t + 0.5 * phdd * t**2
        )

    h = 1e-3
    a = (pos(h) - 2 * pos(0.0) + pos(-h)) / h**2
    total = m * a + np.array([0.0, m * grav])
    rot = _rot2(th)
    fn, fs = d.constraint_forces_internal(xi, u)
    scale = np.linalg.norm(total)
    assert fn == pytest.approx(rot @ geo.normal(ph) @ total, abs=1e-5 * scale)
    assert fs == pytest.approx(rot @ geo.tangent(ph) @ total, abs=1e-5 * scale)


def test_ball_spin_is_theta_dot_minus_s_prime_varphi_dot_over_r(robot):
    """omega_b = theta_dot - s' varphi_dot / R (module doc), linear in the speeds."""
    d, geo = robot.dynamics, robot.dynamics.geometry
    r = d.params.rolling_radius
    ph = 0.7
    for thd, vd in ((0.0, 1.0), (0.0, -3.0), (2.0, 0.5)):
        x = d.to_public(np.array([0.1, ph, thd, vd]))
        expected = thd - float(geo.s_prime(ph)) * vd / r
        assert float(d.ball_spin(x)) == pytest.approx(expected, rel=1e-12)


def test_parametric_model_at_a_plants_numbers_is_that_plants_model():
    """``parametric_dynamics`` at p = (m, J_b, J_f, R) gives the numeric model of those."""
    import casadi as ca

    from butterfly_robot.model.dynamics import parametric_dynamics

    params = RobotParameters(shape=Circle(0.1))
    d = Robot(params).dynamics
    s, p = parametric_dynamics(params.shape, params.gravity)
    f = ca.Function("f", [s.xi, s.u, p], [s.qdd, s.energy, s.normal_force])
    p_val = [params.ball.mass, params.ball.inertia, params.frame_inertia, params.rolling_radius]
    assert len(set(p_val)) == 4  # distinct, so a swapped symbol shows
    xi = np.array([0.3, 0.4, 1.7, -2.5])
    qdd, e, fn = (np.asarray(o).ravel() for o in f(xi, 0.02, p_val))
    want_qdd, want_e, want_fn = d._outputs_internal(xi, 0.02)[:3]
    # Two CasADi routes (numbers substituted, numbers passed) through a 2 x 2 solve.
    np.testing.assert_allclose(qdd, want_qdd, rtol=1e-10, atol=1e-12 * np.max(np.abs(want_qdd)))
    assert float(e[0]) == pytest.approx(float(want_e), rel=1e-12)
    assert float(fn[0]) == pytest.approx(float(want_fn), rel=1e-12)


def test_one_state_gives_unbatched_shapes_and_the_default_torque_is_zero(robot):
    d = robot.dynamics
    xs = np.array([[0.3, 0.4, 1.7, -2.5], [-1.1, 2.0, -0.8, 4.0]])
    x = xs[0]
    for f, shape in (
        (d.mass_matrix, (2, 2)),
        (d.coriolis_matrix, (2, 2)),
        (d.gravity_vector, (2,)),
        (d.mass_matrix_derivative, (2, 2)),
        (d.acceleration, (2,)),
        (d.state_derivative, (4,)),
    ):
        one = f(x)
        assert one.shape == shape
        np.testing.assert_array_equal(one, f(xs)[0])
    np.testing.assert_array_equal(d.acceleration(x), d.acceleration(x, 0.0))
    np.testing.assert_array_equal(d.state_derivative(x), d.state_derivative(x, 0.0))
    assert not np.allclose(d.acceleration(x, 1.0), d.acceleration(x, 0.0))
    assert d.constraint_forces(x) == d.constraint_forces(x, 0.0)
    xi = d.to_internal(x)
    assert d.constraint_forces_internal(xi) == d.constraint_forces_internal(xi, 0.0)
    assert d.constraint_forces(x, 1.0) != d.constraint_forces(x, 0.0)


def test_a_state_without_four_entries_is_refused_by_its_name(robot):
    d = robot.dynamics
    bad = np.zeros((2, 3))
    for f, name in (
        (d.to_internal, "`x`"),
        (d.to_public, "`xi`"),
        (d.state_derivative, "`x`"),
        (d.constraint_forces_internal, "`xi`"),
    ):
        with pytest.raises(ValueError, match=f"{name} must have a last axis of length 4"):
            f(bad)
