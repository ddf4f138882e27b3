"""The transverse controller: its torque law, its transverse coordinates, the radius law,
and what its design reports (``control/controller.py``).

One design, as ``tests/test_stabilization.py`` builds it: the thesis' VHC ``Theta =
varphi - 0.49 sin(2 varphi)`` on the default robot, launched at ``varphi = 0`` with
4.3 rad/s, default weights. The checks go through the full model's acceleration and
the closed form of the VHC, not through the controller's own expressions.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from scipy.interpolate import CubicSpline

from butterfly_robot import Robot
from butterfly_robot.control import TransverseController, design_stabilization

C_VHC = 0.49


def theta_vhc(v):
    """``Theta(varphi)``, ``Theta'`` and ``Theta''`` of the sine VHC, closed form."""
    return (
        v - C_VHC * np.sin(2 * v),
        1 - 2 * C_VHC * np.cos(2 * v),
        4 * C_VHC * np.sin(2 * v),
    )


@pytest.fixture(scope="module")
def controller(reduced):
    return TransverseController(design_stabilization(reduced, 0.0, 4.3))


def _orbit_knots(controller, step):
    """Indices ``j`` of the Riccati samples, ``varphi`` and ``varphi_dot`` of the orbit there."""
    design = controller.design
    lin = design.linearization
    j = np.arange(step // 3, len(design.riccati.t), step)
    phi, vd = lin.orbit_state(design.riccati.t[j])
    return j, controller.reduced.dynamics.geometry.g(phi), vd


def _state(v, speed_squared, dy, dyd):
    """The public state at ``varphi = v`` with ``varphi_dot^2 = speed_squared`` (forward)
    and ``y = dy``, ``y_dot = dyd`` off the VHC."""
    th, th1, _ = theta_vhc(v)
    w = math.sqrt(speed_squared)
    return np.array([th + dy, v, th1 * w + dyd, w])


def _y_ddot(dynamics, x, u):
    """``y_dd = theta_dd - Theta' varphi_dd - Theta'' varphi_dot^2`` of the full model."""
    qdd = dynamics.acceleration(x, u)
    _, th1, th2 = theta_vhc(x[1])
    return qdd[0] - th1 * qdd[1] - th2 * x[3] ** 2


def test_the_torque_makes_y_ddot_minus_k_x_perp(robot, controller):
    """``u(t, x)`` (the public state) is the torque that gives ``y_dd = v = -K x_perp`` on
    the full model, with ``x_perp = (y, y_dot, varphi_dot^2 - Y*)`` off the orbit by
    construction and ``K`` the Riccati gain at the orbit time of that ``varphi``: an
    error of either sign is pushed back (``K_1 > 0``: ``y > 0`` gives ``y_dd < 0``).
    ``transverse_internal`` gives that ``x_perp``, for one state and for many."""
    design = controller.design
    j, varphi, vd = _orbit_knots(controller, 100)
    rng = np.random.default_rng(2)
    states, perps = [], []
    for k, v, w in zip(j, varphi, vd, strict=True):
        kk = design.riccati.K[k, 0, :]
        assert kk[0] > 0
        for sign in (1.0, -1.0):
            dp = sign * np.abs(rng.normal(0.0, [1e-2, 5e-2, 0.5]))
            x = _state(v, w**2 + dp[2], dp[0], dp[1])
            u = controller(0.7, x)
            assert isinstance(u, float)
            v_expected = -kk @ dp
            assert _y_ddot(robot.dynamics, x, u) == pytest.approx(v_expected, rel=1e-6, abs=1e-9)
            # Only y off the VHC: the torque pushes y back.
            x_y = _state(v, w**2, dp[0], 0.0)
            assert np.sign(_y_ddot(robot.dynamics, x_y, controller(0.0, x_y))) == -sign
            xi = robot.dynamics.to_internal(x)
            np.testing.assert_allclose(controller.transverse_internal(xi), dp, rtol=0, atol=1e-8)
            states.append(xi)
            perps.append(dp)
    # Many states at once (through the compiled map from 128 on): the same numbers.
    many = np.tile(np.array(states), (8, 1))
    assert len(many) >= 128
    got = controller.transverse_internal(many)
    assert got.shape == (len(many), 3)
    np.testing.assert_allclose(got, np.tile(np.array(perps), (8, 1)), rtol=0, atol=1e-8)
    np.testing.assert_allclose(
        controller.transverse_internal(many.reshape(8, -1, 4)),
        got.reshape(8, -1, 3),
        rtol=0,
        atol=1e-12,
    )


def test_the_radius_law_holds_the_nearest_orbit_of_the_other_ball(robot, controller):
    """``radius_torque_function``: on the ball of radius ``R_b (1 + eps)`` (its own model,
    ``Robot(params.perturbed(ball_radius=eps))``, state on its geometry) the torque gives
    ``y_dd = -K (y, y_dot, I - eps S1 - eps^2 S2)`` with ``I`` against the planned orbit
    and ``S1``, ``S2`` the columns of ``radius_sensitivity_table``; at ``eps = 0`` it is
    the nominal law ``f_u``."""
    design = controller.design
    lin = design.linearization
    f = controller.radius_torque_function()
    p = controller.reduced.parameter_values
    table = controller.radius_sensitivity_table
    assert table.shape == (len(controller.phase_grid), 2)
    sens = CubicSpline(controller.phase_grid, table, bc_type="periodic")
    j, varphi, _ = _orbit_knots(controller, 110)
    rng = np.random.default_rng(4)
    for eps in (-0.04, 0.0, 0.05):
        other = robot if eps == 0 else Robot(robot.params.perturbed(ball_radius=eps))
        for k, v in zip(j, varphi, strict=True):
            s1, s2 = sens((v - controller.phase_origin) % controller.period)
            offset = eps * s1 + eps**2 * s2
            dy, dyd, d_i = rng.normal(0.0, [1e-3, 1e-2, 0.3])
            ystar = float(lin.iom.speed_squared(np.array([v]))[0])
            x = _state(v, ystar + offset + d_i, dy, dyd)
            xi = other.dynamics.to_internal(x)
            u, x_perp = (np.asarray(o, dtype=float).ravel() for o in f(xi, p, eps))
            np.testing.assert_allclose(x_perp, [dy, dyd, offset + d_i], rtol=0, atol=1e-8)
            v_expected = -design.riccati.K[k, 0, :] @ np.array([dy, dyd, d_i])
            assert _y_ddot(other.dynamics, x, u[0]) == pytest.approx(v_expected, abs=1e-7)
            if eps == 0:
                u0 = float(np.asarray(controller.f_u(xi, p)[0]).item())
                assert u[0] == pytest.approx(u0, rel=1e-12, abs=1e-15)


def test_the_summary_reports_the_design_it_summarizes(controller):
    """Each entry of ``StabilizationDesign.summary`` is the number of the object it names,
    and the whole is JSON (the report and ``stabilize --json`` write it)."""
    design = controller.design
    s = json.loads(json.dumps(design.summary()))
    assert s["period_s"] == design.period == design.linearization.period
    assert s["riccati_periods"] == design.riccati.periods
    assert s["riccati_residual"] == design.riccati.residual
    z = np.array([complex(re, im) for re, im in s["floquet_multipliers"]])
    np.testing.assert_array_equal(z, design.floquet)
    assert s["floquet_abs_max"] == np.abs(design.floquet).max()
    # Continuous design: no rate, and the continuous multipliers are the design's own.
    assert s["design"] == "continuous"
    assert s["control_rate_hz"] is None
    assert s["floquet_abs_max_continuous"] == s["floquet_abs_max"] < 1
    assert s["stable"] is True
    k = design.riccati.K[:, 0, :]
    for i in range(3):
        assert s["gain_min"][i] == min(k[:, i]) < s["gain_max"][i] == max(k[:, i])
    # The weights passed (the defaults of design_stabilization).
    assert s["q"] == [10.0, 1.0, 1.0]
    assert s["r"] == 1.0


def test_describe_names_the_controller_its_settings_and_its_design(controller):
    plain = controller.describe()
    assert plain["name"] == "stabilizing"
    assert plain["friction_limit"] is None and plain["i_saturation"] is None
    bounded = TransverseController(controller.design, friction_limit=0.5, i_saturation=0.3)
    d = bounded.describe()
    assert (d["name"], d["friction_limit"], d["i_saturation"]) == ("stabilizing", 0.5, 0.3)
    summary = controller.design.summary()
    for key, value in summary.items():
        assert d[key] == value == plain[key]
    assert len(d) == len(summary) + 3


@pytest.mark.parametrize("rate", [0.0, -1000.0, float("nan")])
def test_sampled_multipliers_refuse_a_rate_that_is_not_positive(controller, rate):
    with pytest.raises(ValueError, match=r"^`control_rate` must be a finite number > 0, got"):
        controller.design.sampled_multipliers(rate)
