"""The realistic loop judged on what the robot does at every control tick, not on its
10 ms samples: the verdict sees a peak between two samples, the friction need is the
largest of every tick, and the forces of the slip check include the axle friction."""

from __future__ import annotations

import math

import numpy as np
import pytest

from butterfly_robot import RobotConfig
from butterfly_robot.control import stabilizer_from_config
from butterfly_robot.loop import loop_options
from butterfly_robot.simulation import on_constraint
from butterfly_robot.simulation.closed_loop import (
    FRICTION_SMOOTHING,
    PLANT_SUBSTEPS,
    TICK_TAIL_PERIODS,
    simulate_closed_loop,
)
from butterfly_robot.simulation.results import SimulationResult, TickSamples
from butterfly_robot.simulation.verdict import judge


@pytest.fixture(scope="module")
def stab():
    return stabilizer_from_config(RobotConfig(), control_rate=1000.0)


def _on_orbit(stab, varphi):
    """States exactly on the VHC and on the nominal orbit at ``varphi`` (y = y_dot = I = 0)."""
    cfg = RobotConfig()
    iom = stab.reduced.integral_of_motion(cfg.launch.varphi, cfg.launch.varphi_dot)
    c = stab.reduced.coefficients(varphi)
    speed = np.sqrt(iom.speed_squared(varphi)) * math.copysign(1.0, cfg.launch.varphi_dot)
    theta = np.asarray(c["Theta"], dtype=float)
    theta_dot = np.asarray(c["Theta_prime"], dtype=float) * speed
    return np.column_stack([theta, varphi, theta_dot, speed])


def _result(t, states, ticks=None):
    n = len(t)
    zeros = np.zeros(n)
    return SimulationResult(
        status="completed",
        message="constructed",
        t=t,
        states=states,
        u=zeros,
        normal_force=np.ones(n),
        friction_force=zeros,
        energy=zeros,
        vhc_error=zeros,
        iom_error=zeros,
        ticks=ticks,
    )


def test_a_peak_between_two_samples_is_judged_on_the_tick(stab):
    """The stored samples every 10 ms lie on the orbit; one tick between two of them,
    inside the last period, is 5 tolerances off in y. Judged on the samples: held; on
    the ticks: not held, with the tick's |y| as the last-period maximum. The same peak
    a period before the end is outside the judged window and changes nothing."""
    cfg = RobotConfig()
    period = stab.reduced.period
    # Three periods in phase over 3 s; ticks every 1 ms over the last 1.5 s.
    t = np.linspace(0.0, 3.0, 301)
    varphi = cfg.launch.varphi + t / 3.0 * 3 * period
    stored = _on_orbit(stab, varphi)
    t_tick = np.linspace(1.5, 3.0, 1501)
    tick_states = _on_orbit(stab, cfg.launch.varphi + t_tick / 3.0 * 3 * period)
    assert not np.any(np.isclose(t_tick[1495], t))  # between two stored samples

    def ticks_with_peak(i):
        states = tick_states.copy()
        states[i, 0] += 5 * cfg.hold.y
        n = len(t_tick)
        return TickSamples(t_tick, states, np.zeros(n), np.ones(n), np.zeros(n), 0.0)

    limit = cfg.launch.varphi, cfg.launch.varphi_dot
    on_samples = judge(_result(t, stored), stab.reduced, limit, cfg.hold)
    assert on_samples.verdict == "held" and not on_samples.per_tick
    assert on_samples.last_period_max[0] < 1e-9

    on_ticks = judge(_result(t, stored, ticks_with_peak(1495)), stab.reduced, limit, cfg.hold)
    assert on_ticks.verdict == "completed_not_held"
    assert on_ticks.per_tick  # the last period (1 s) lies within the ticks' 1.5 s
    assert on_ticks.last_period_max[0] == pytest.approx(5 * cfg.hold.y, rel=1e-9)

    # At t = 1.6 s, more than one period (1 s) before the end: not judged.
    early = judge(_result(t, stored, ticks_with_peak(100)), stab.reduced, limit, cfg.hold)
    assert early.verdict == "held"


def test_friction_need_of_every_tick(stab):
    """On a realistic run shorter than the per-tick stretch, every tick is stored: the
    friction need is the largest |F_s|/F_n of those ticks, and at least that of the
    10 ms samples (a subset of the ticks)."""
    cfg = RobotConfig()
    x0 = on_constraint(stab.reduced, cfg.launch.varphi, cfg.launch.varphi_dot)
    x0[0] += 0.01
    opts = loop_options(cfg.loop, realistic=True, duration=0.8, seed=3)
    assert 0.8 < TICK_TAIL_PERIODS * stab.controller.design.period
    res = simulate_closed_loop(stab.robot, stab.controller, x0, opts)
    ticks = res.ticks
    assert res.status == "completed" and ticks is not None
    assert len(ticks.t) == 801 and ticks.t[0] == 0.0
    np.testing.assert_allclose(np.diff(ticks.t), 1e-3, rtol=1e-9)
    every_tick = float(np.max(np.abs(ticks.friction_force) / ticks.normal_force))
    sampled = float(np.max(np.abs(res.friction_force) / res.normal_force))
    assert ticks.friction_need == every_tick
    assert every_tick >= sampled
    # The stored samples are the ticks at every 10 ms, bit for bit.
    idx = np.searchsorted(ticks.t, res.t)
    np.testing.assert_array_equal(ticks.states[idx], res.states)
    np.testing.assert_array_equal(ticks.friction_force[idx], res.friction_force)


def test_a_long_run_stores_ticks_over_its_last_periods_only(stab, tmp_path):
    """A 5 s run keeps its 10 ms series and, beside it, every tick of its last two
    orbit periods; both are written to and read back from its files."""
    cfg = RobotConfig()
    x0 = on_constraint(stab.reduced, cfg.launch.varphi, cfg.launch.varphi_dot)
    opts = loop_options(cfg.loop, realistic=True, duration=5.0, seed=1)
    res = simulate_closed_loop(stab.robot, stab.controller, x0, opts)
    ticks = res.ticks
    assert ticks is not None and res.status == "completed"
    window = math.ceil(TICK_TAIL_PERIODS * stab.controller.design.period * 1000.0)
    assert len(ticks.t) == window + 1 and ticks.t[-1] == res.t[-1] == 5.0
    np.testing.assert_allclose(np.diff(res.t), 0.01, rtol=1e-9)  # uniform series as before
    verdict = judge(res, stab.reduced, (cfg.launch.varphi, cfg.launch.varphi_dot), cfg.hold)
    assert verdict.per_tick
    back = SimulationResult.load(res.save(tmp_path / "run")["json"])
    assert back.ticks is not None
    np.testing.assert_array_equal(back.ticks.states, ticks.states)
    np.testing.assert_array_equal(back.ticks.friction_force, ticks.friction_force)
    assert back.ticks.friction_need == ticks.friction_need
    np.testing.assert_array_equal(back.states, res.states)


@pytest.mark.parametrize("coulomb_backward", [None, 5e-3])
def test_slip_check_forces_include_the_axle_friction(stab, coulomb_backward):
    """The plant's forces at (xi, u) are the model's constraint forces under the torque
    the frame feels, u - c tanh(theta_dot / s) - b theta_dot, computed by the model's
    own function (no friction in it); without the friction they differ clearly."""
    from butterfly_robot.simulation._plant import plant_functions

    robot = stab.robot
    coulomb, viscous = 2e-3, 6.6e-5
    pf = plant_functions(
        robot.params.shape, robot.params.gravity, 1e-3, PLANT_SUBSTEPS, FRICTION_SMOOTHING
    )
    p = pf.parameters(robot.params, coulomb, coulomb_backward, viscous)
    back = coulomb if coulomb_backward is None else coulomb_backward
    rng = np.random.default_rng(0)
    for theta_dot in (2.5, -1.7, 0.004):
        xi = np.array([rng.uniform(-1, 1), rng.uniform(0, 6), theta_dot, 4.0])
        u = 0.01
        fn, fs = (float(np.asarray(o).ravel()[0]) for o in pf.out(xi, u, p)[:2])
        c = coulomb if theta_dot > 0 else back
        tau_f = c * math.tanh(theta_dot / FRICTION_SMOOTHING) + viscous * theta_dot
        fn_ref, fs_ref = (
            float(np.asarray(f).ravel()[0])
            for f in robot.dynamics.constraint_forces_internal(xi, u - tau_f)
        )
        _, fs_free = (
            float(np.asarray(f).ravel()[0])
            for f in robot.dynamics.constraint_forces_internal(xi, u)
        )
        assert fn == pytest.approx(fn_ref, rel=1e-10, abs=1e-14)
        assert fs == pytest.approx(fs_ref, rel=1e-10, abs=1e-14)
        # The friction moves the forces far more than the comparison's tolerance.
        assert abs(fs_free - fs_ref) > 1e-6 * abs(fs_ref) + 1e-10
