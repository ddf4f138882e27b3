"""Orbital stabilization: Riccati solver, transverse linearization, controller, realistic loop."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import scipy.linalg as sla

from butterfly_robot import ConvergenceError, RobotConfig
from butterfly_robot.control import (
    EKFSettings,
    LatencyEKF,
    TransverseController,
    design_stabilization,
    floquet_multipliers,
    rk4_step_function,
    solve_periodic_riccati,
)
from butterfly_robot.loop import LoopOptions, Mismatch
from butterfly_robot.simulation import SimulationOptions, on_constraint, simulate
from butterfly_robot.simulation.closed_loop import simulate_closed_loop


@pytest.fixture(scope="module")
def design(reduced):
    return design_stabilization(reduced, 0.0, 4.3)


@pytest.fixture(scope="module")
def controller(design):
    return TransverseController(design)


def test_constant_system_reproduces_care():
    a = np.array([[0.0, 1.0, 0.0], [2.0, -1.0, 0.5], [0.0, 0.3, -0.2]])
    b = np.array([0.0, 1.0, 0.4])
    q = np.diag([1.0, 2.0, 0.5])
    sol = solve_periodic_riccati(lambda t: a, lambda t: b, 1.0, q, 0.5, initial="zero")
    p_ref = sla.solve_continuous_are(a, b[:, None], q, np.array([[0.5]]))
    assert sol.periods > 3  # it had to converge, not start at the answer
    np.testing.assert_allclose(sol.P, np.broadcast_to(p_ref, sol.P.shape), rtol=1e-8, atol=1e-8)


def test_rotating_frame_has_the_rotated_care_solution():
    """x = T(t) z with T a rotation of period 1: P_x(t) = T P0 T^T (Q = q I is invariant)."""
    a0 = np.array([[0.3, 1.0], [-0.5, 0.2]])
    b0 = np.array([0.0, 1.0])
    w = 2 * math.pi
    skew = np.array([[0.0, -w], [w, 0.0]])

    def rot(t):
        c, s = math.cos(w * t), math.sin(w * t)
        return np.array([[c, -s], [s, c]])

    def a_of(t):
        tt = rot(t)
        return skew + tt @ a0 @ tt.T

    sol = solve_periodic_riccati(
        a_of, lambda t: rot(t) @ b0, 1.0, 2.0 * np.eye(2), 1.0, samples=101
    )
    p0 = sla.solve_continuous_are(a0, b0[:, None], 2.0 * np.eye(2), np.eye(1))
    for t, p in zip(sol.t, sol.P, strict=True):
        np.testing.assert_allclose(p, rot(t) @ p0 @ rot(t).T, rtol=1e-7, atol=1e-8)
    # Floquet multipliers of the closed loop = exp(eig(A0 - B0 K0) T) (T is periodic).
    k0 = b0[None, :] @ p0
    expected = np.exp(np.linalg.eigvals(a0 - b0[:, None] @ k0))
    got = floquet_multipliers(a_of, lambda t: rot(t) @ b0, sol)
    np.testing.assert_allclose(np.sort_complex(got), np.sort_complex(expected), rtol=1e-5)


def test_unstabilizable_system_raises():
    a = np.diag([1.0, 1.0])
    b = np.array([1.0, 0.0])  # the second unstable mode cannot be reached
    with pytest.raises(ConvergenceError, match=r"(did not converge|failed)"):
        solve_periodic_riccati(lambda t: a, lambda t: b, 1.0, np.eye(2), 1.0, max_periods=20)


def test_open_loop_transverse_multipliers_are_one(design):
    """v = 0: y is a double integrator and I is conserved, so the monodromy is unipotent."""
    mono = design.linearization.open_loop_monodromy()
    np.testing.assert_allclose(np.linalg.eigvals(mono), 1.0, atol=1e-6)
    np.testing.assert_allclose(mono[:2, :2], [[1, design.period], [0, 1]], atol=1e-8)


def test_the_i_row_of_a_is_the_reduced_dynamics_closed_form(reduced, design):
    """With ``y = y_dot = v = 0`` the ball obeys the reduced dynamics at every speed, so
    ``I_dot = J = -2 varphi_dot beta I / alpha`` exactly: ``A_33 = -2 varphi_dot* beta /
    alpha`` along the orbit (alpha and beta of the reduced dynamics, not of the CasADi
    derivative of the full model that ``A`` comes from), and no ``varphi_dot``-derivative
    term is left over (docs/testing.md, the dead paths)."""
    lin = design.linearization
    t = np.linspace(0.0, lin.period, 97)
    phi, vd = lin.orbit_state(t)
    c = reduced.coefficients_phi(phi)
    a, _ = lin.matrices(t)
    expected = -2 * vd * c["beta"] / c["alpha"]
    scale = np.max(np.abs(expected))
    assert scale > 1.0  # the closed form is not trivially zero on this orbit
    np.testing.assert_allclose(a[:, 2, 2], expected, rtol=0, atol=1e-9 * scale)


def test_closed_loop_multipliers_inside_unit_circle(design):
    assert design.stable
    assert np.max(np.abs(design.floquet)) < 0.01


def test_linearization_predicts_the_nonlinear_closed_loop(robot, reduced, controller, design):
    """For a small error, x_perp of the nonlinear loop after a quarter period equals the
    transition matrix of (A - B K) applied to x_perp(0): an independent check of A, B, K."""
    from butterfly_robot.control import monodromy

    def acl(t):
        a, b = design.linearization.matrices(t)
        return a - b[:, None] @ design.riccati.gain(t)

    t_end = design.period / 4
    transition = monodromy(acl, t_end)  # Phi(t_end, 0)
    for bump in ([1e-5, 0, 0, 0], [0, 0, 0, 1e-4], [0, 0, 1e-4, 0]):
        x0 = on_constraint(reduced, 0.0, 4.3) + np.array(bump)
        xp0 = controller.transverse_internal(robot.dynamics.to_internal(x0))
        opts = SimulationOptions(duration=t_end, rtol=1e-12, atol=1e-12)
        res = simulate(robot, controller, x0, opts, reduced=reduced)
        xp_end = controller.transverse_internal(robot.dynamics.to_internal(res.states[-1]))
        predicted = transition @ xp0
        assert np.linalg.norm(predicted) > 1e-3 * np.linalg.norm(xp0)  # not all decayed
        assert np.linalg.norm(xp_end - predicted) < 1e-3 * np.linalg.norm(predicted)


def test_ideal_loop_reaches_the_orbit(robot, reduced, controller):
    x0 = on_constraint(reduced, 0.0, 4.3 * 1.1)
    x0[0] += 0.05
    opts = SimulationOptions(duration=20.0, rtol=1e-10, atol=1e-10)
    res = simulate(robot, controller, x0, opts, reduced=reduced)
    assert res.status == "completed"
    xp = controller.transverse_internal(robot.dynamics.to_internal(res.states[-1]))
    assert abs(xp[0]) < 1e-6
    assert abs(xp[2]) < 1e-6 * 4.3**2


def test_realistic_loop_is_reproducible(robot, reduced, controller):
    x0 = on_constraint(reduced, 0.0, 4.3)
    opts = LoopOptions.realistic(duration=0.3, mismatch=Mismatch())
    a = simulate_closed_loop(robot, controller, x0, opts)
    b = simulate_closed_loop(robot, controller, x0, opts)
    c = simulate_closed_loop(
        robot, controller, x0, LoopOptions.realistic(duration=0.3, seed=7, mismatch=Mismatch())
    )
    np.testing.assert_array_equal(a.states, b.states)
    assert not np.array_equal(a.u, c.u)


def test_sampled_ideal_loop_matches_continuous(robot, reduced, controller):
    """1 kHz ZOH and RK4 stay close to the continuous loop: both settle on the orbit."""
    x0 = on_constraint(reduced, 0.0, 4.3)
    x0[0] += 0.02
    res = simulate_closed_loop(robot, controller, x0, LoopOptions(duration=5.0))
    assert res.status == "completed" and res.metadata["rolled_one_way"]
    assert np.max(np.abs(res.metadata["transverse_error_last_second_max"][:1])) < 2e-3


def test_latency_replay_beats_ignoring_the_delay(robot):
    """The fixed-lag replay uses delayed frames at their capture time; treating them as
    current is biased by the motion during the latency."""
    d = robot.dynamics
    h, lat = 1e-3, 8
    truth_step = rk4_step_function(d, h, 4)
    xi = d.to_internal(np.array([0.0, 0.0, 1.0, 4.0]))
    traj = [xi]
    for _ in range(600):
        traj.append(np.asarray(truth_step(traj[-1], 0.0)).ravel())
    traj = np.array(traj)
    geo = d.geometry
    errors = {}
    for mode in ("replay", "naive"):
        ekf = LatencyEKF(
            d,
            h,
            lat,
            EKFSettings(sigma_acc=0.5, camera_noise=1e-6),
            traj[0] + [0, 0.01, 0, 0.3],
            np.diag([1e-8, 1e-4, 1e-2, 1.0]),
        )
        for k in range(1, len(traj)):
            ekf.step(0.0, traj[k, 0])
            if k >= lat and (k - lat) % 8 == 0:
                cap = traj[k - lat]
                rho = geo.ball_centre(cap[1])
                c, s = math.cos(cap[0]), math.sin(cap[0])
                world = np.array([c * rho[0] - s * rho[1], s * rho[0] + c * rho[1]])
                ekf.camera(lat if mode == "replay" else 0, world, cap[0])
        errors[mode] = abs(ekf.x[3] - traj[-1, 3]) + abs(ekf.x[1] - traj[-1, 1])
    assert errors["replay"] < 1e-3
    assert errors["naive"] > 10 * errors["replay"]


@pytest.mark.slow
def test_robustness_small_study():
    """Four realistic runs of 5 s on the robust orbit: each completes rolling one way,
    without slip or loss of contact, and each verdict is the rule applied to the run's
    own last-period maxima: `held` exactly when |y| <= 0.01 rad, |y_dot| <= 0.1 rad/s and
    |I| <= 2 % of the orbit's largest varphi_dot^2 (from `plan`'s refined extremes:
    7.5^2, the launch speed at the centre varphi = 0), else `completed_not_held`."""
    from butterfly_robot import load_config
    from butterfly_robot.planning import plan
    from butterfly_robot.studies.robustness import RobustnessSpec, run_robustness

    cfg = load_config(Path(__file__).parents[1] / "examples" / "robust_orbit.toml")
    res = run_robustness(cfg, RobustnessSpec(runs=4, seed=1, duration=5.0))
    assert len(res.runs) == 4
    assert all(r.status == "completed" and r.rolled_one_way for r in res.runs)
    top = plan(cfg).orbit.summary()["varphi_dot_max_rad_s"]
    assert top == pytest.approx(7.5, rel=1e-9)
    limits = (0.01, 0.1, 0.02 * top**2)
    for r in res.runs:
        within = all(
            v <= lim * (1 + 1e-9) for v, lim in zip(r.last_period_max, limits, strict=True)
        )
        assert r.verdict == ("held" if within else "completed_not_held"), r


@pytest.mark.slow
def test_robustness_study():
    """20 realistic runs of 20 s on the robust orbit (launch errors +-0.02 rad and +-2 %,
    +-5 % mismatch): at most one does not roll on, and the number held is within three
    standard deviations of the held rate measured on 200 other runs of the same study
    (seed 2: 115 of 200, 57.5 %, none slipped or rolled back; binomial, n = 20: 11.5 +-
    2.2), so a study that holds every run or none fails."""
    from butterfly_robot import load_config
    from butterfly_robot.studies.robustness import RobustnessSpec, run_robustness

    cfg = load_config(Path(__file__).parents[1] / "examples" / "robust_orbit.toml")
    res = run_robustness(cfg, RobustnessSpec(runs=20, seed=1, duration=20.0))
    assert len(res.runs) == 20
    rolled_on = sum(v for k, v in res.verdicts().items() if k in ("held", "completed_not_held"))
    assert rolled_on >= 19, res.summary()
    held = res.verdicts().get("held", 0)
    assert 5 <= held <= 18, res.summary()


def test_config_loop_and_control_tables(tmp_path):
    from butterfly_robot import load_config
    from butterfly_robot.loop import loop_options

    p = tmp_path / "c.toml"
    p.write_text(
        "[control]\nq = [5.0, 1.0, 2.0]\nr = 2.0\n"
        "[loop]\ncamera_rate_hz = 60\nmismatch_ball_mass = 0.1\n"
    )
    cfg = load_config(p)
    assert cfg.control.q == (5.0, 1.0, 2.0) and cfg.control.r == 2.0
    opts = loop_options(cfg.loop)
    assert opts.camera_rate == 60 and opts.mismatch.ball_mass == 0.1
    assert opts.torque_limit is None  # parts not named stay off
    assert loop_options(cfg.loop, realistic=True).torque_limit == 0.1
    assert RobotConfig.from_dict(cfg.to_dict()).loop == cfg.loop


def test_robustness_statistics_from_runs():
    from butterfly_robot.studies.robustness import (
        RobustnessResult,
        RobustnessRun,
        RobustnessSpec,
    )

    def run(i, status, one_way, err, verdict):
        return RobustnessRun(
            i, 0.0, 0.0, (0.0, 0.0, 0.0), status, one_way, 1.0, (err, err, err), 0.2, verdict
        )

    runs = (
        run(0, "completed", True, 1e-3, "held"),
        run(1, "completed", True, 3e-3, "held"),
        run(2, "slipped", True, 0.5, "slipped"),
        run(3, "completed", False, 0.1, "rolled_back"),
        run(4, "completed", True, 0.02, "completed_not_held"),
    )
    res = RobustnessResult(RobustnessSpec(runs=5), runs)
    # Success means held: a run that completed off the orbit does not count.
    assert res.success_rate == 0.4
    assert res.verdicts() == {"slipped": 1, "rolled_back": 1, "completed_not_held": 1, "held": 2}
    assert res.failures() == {"slipped": 1, "rolled_back": 1, "completed_not_held": 1}
    p50 = res.final_error_percentiles((50,))["p50"]["y_rad"]
    assert p50 == pytest.approx((3e-3 + 0.02) / 2)  # the median of the 4 completed runs


def test_stabilizer_is_memoized_by_value():
    """Equal configs (here one through its JSON form, as a study's workers get it) give
    the same design; another control rate or weight gives another."""
    import json

    from butterfly_robot.control import stabilizer_from_config

    cfg = RobotConfig()
    again = RobotConfig.from_dict(json.loads(json.dumps(cfg.to_dict())))
    a = stabilizer_from_config(cfg, control_rate=1000.0)
    assert stabilizer_from_config(again, control_rate=1000) is a
    assert stabilizer_from_config(cfg, control_rate=500.0) is not a
    other = RobotConfig.from_dict({"control": {"q": [20.0, 1.0, 1.0]}})
    b = stabilizer_from_config(other, control_rate=1000.0)
    assert b is not a
    assert not np.array_equal(b.design.riccati.K, a.design.riccati.K)


def test_filter_step_is_the_prediction_then_the_encoder_update(robot):
    """The generated step (prediction and encoder update in one function, the update's
    row a constant) equals the prediction followed by the generic scalar update with
    h = e_0, to rounding; both keep P symmetric."""
    from butterfly_robot.control.observer import _filter_step, ekf_functions, process_noise

    h = 1e-3
    settings = EKFSettings(sigma_acc=0.01, camera_noise=5e-4, disturbance_sigma=0.05)
    step, update = ekf_functions(robot.dynamics, h, settings)
    pred = _filter_step(robot.dynamics, h, True)
    rng = np.random.default_rng(3)
    a = rng.normal(size=(5, 5))
    p = a @ a.T * 1e-4 + np.eye(5) * 1e-6
    x = np.array([0.05, 0.4, -0.2, 4.0, 1e-3])
    u, theta_meas, r = 0.02, 0.0503, 1e-8
    xs, ps = (np.asarray(v) for v in step(x, p, u, theta_meas, r))
    xn, f = (np.asarray(v) for v in pred(x, u))
    pn = f @ p @ f.T + np.diag(process_noise(h, settings))
    e0 = np.eye(5)[0]
    xu, pu = (np.asarray(v) for v in update(xn, pn, e0, theta_meas - xn[0, 0], r))
    np.testing.assert_allclose(xs, xu, rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(ps, pu, rtol=1e-11, atol=1e-18)
    np.testing.assert_allclose(ps, ps.T, rtol=1e-12, atol=1e-18)
