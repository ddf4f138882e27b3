"""The ball radius estimated on line, and the orbit the controller holds on that ball.

The realistic loop's plant is 5 % off the model; the ball radius is the part of that
error the disturbance torque cannot absorb (docs/stabilization.md). With
``[loop] observer_radius_std`` the observer estimates it from the camera's radial
distance, and the controller holds the estimated ball's orbit nearest the planned one
(``control/radius.py``).
"""

from __future__ import annotations

import subprocess
from pathlib import Path

import numpy as np
import pytest
from conftest import run_sanitized_main

from butterfly_robot.compiled import compiler
from butterfly_robot.config import RobotConfig, load_config
from butterfly_robot.control import observer, stabilizer_from_config
from butterfly_robot.control.radius import FIT_POINTS, nearest_orbit_offset
from butterfly_robot.deploy import ExportedController, sources_from_config
from butterfly_robot.loop import SIGMA_ACC_RADIUS, Mismatch, loop_options
from butterfly_robot.planning.robust import minimax_shift
from butterfly_robot.simulation import _python_loop, on_constraint
from butterfly_robot.simulation.closed_loop import _simulate_closed_loop, simulate_closed_loop
from butterfly_robot.simulation.verdict import judge
from butterfly_robot.studies.recommend import RECOMMENDED_I_SATURATION

ROOT = Path(__file__).resolve().parents[1]

needs_cc = pytest.mark.skipif(compiler() is None, reason="needs a C compiler")


@pytest.fixture(scope="module")
def motion():
    """The robust design for the default robot, as ``reproduce`` runs it: the friction
    window, the bounded feedback on a ball too fast, the calibrated observer and the
    radius state."""
    cfg = load_config(ROOT / "examples" / "recommended_defaults.toml")
    d = cfg.to_dict()
    d["control"]["friction_limit"] = 0.5
    d["control"]["i_saturation"] = RECOMMENDED_I_SATURATION
    d["loop"] = {"observer_sigma_acc": SIGMA_ACC_RADIUS, "observer_radius_std": 0.05}
    cfg = RobotConfig.from_dict(d)
    stab = stabilizer_from_config(cfg, control_rate=1000.0)
    x0 = on_constraint(stab.reduced, cfg.launch.varphi, cfg.launch.varphi_dot)
    return cfg, stab, x0


def _keep_filters(monkeypatch) -> list:
    """The Python loop's observers, kept as they are built (to read their estimate)."""
    filters: list = []

    class Kept(observer.LatencyEKF):
        def __init__(self, *a, **k):
            super().__init__(*a, **k)
            filters.append(self)

    monkeypatch.setattr(_python_loop, "LatencyEKF", Kept)
    return filters


def test_minimax_shift_closed_form_and_equioscillation():
    # max |a - k| over a = (1, 3) is least at the midpoint, 2.
    assert minimax_shift(np.array([1.0, 3.0]), np.array([1.0, 1.0])) == pytest.approx(2.0, abs=1e-9)
    rng = np.random.default_rng(3)
    a, b = rng.normal(size=50), rng.uniform(0.5, 2.0, 50)
    k = minimax_shift(a, b)
    d = a - k * b
    # At the optimum the largest deviations either way are equal, and moving k is worse.
    assert d.max() == pytest.approx(-d.min(), rel=1e-9)
    for step in (1e-6, -1e-6):
        assert np.abs(a - (k + step) * b).max() > np.abs(d).max()
    with pytest.raises(ValueError, match="positive"):
        minimax_shift(a, -b)


def test_nearest_orbit_offset_and_its_fit(motion):
    _, stab, _ = motion
    ctl = stab.controller
    lin = ctl.design.linearization
    grid = ctl.phase_origin + ctl.phase_grid
    zero = nearest_orbit_offset(ctl.reduced, lin.varphi0, lin.varphi_dot0, grid, 0.0)
    # The nominal ball's nearest orbit is the planned one (the same quadrature).
    assert np.abs(zero).max() < 1e-9 * ctl.speed_squared_table.max()
    table = ctl.radius_sensitivity_table
    for eps in (-0.05, 0.05):  # between the fit points, not on them
        assert eps not in FIT_POINTS
        d = nearest_orbit_offset(ctl.reduced, lin.varphi0, lin.varphi_dot0, grid, eps)
        # Minimax: as far above the planned orbit as below it somewhere.
        assert d.max() == pytest.approx(-d.min(), rel=1e-6)
        fit = eps * table[:, 0] + eps**2 * table[:, 1]
        # Measured: 0.5 % and 0.7 % of the offset; a straight line misses by 30 %.
        assert np.abs(fit - d).max() < 0.02 * np.abs(d).max()
        assert np.abs(eps * table[:, 0] - d).max() > 0.1 * np.abs(d).max()


def test_law_at_zero_radius_error_is_the_nominal_law(motion):
    _, stab, x0 = motion
    ctl = stab.controller
    f, p = ctl.radius_torque_function(), ctl.reduced.parameter_values
    rng = np.random.default_rng(1)
    for _ in range(20):
        x = on_constraint(stab.reduced, rng.uniform(0, 2 * np.pi), x0[3] * rng.uniform(0.9, 1.1))
        xi = stab.robot.dynamics.to_internal(x + rng.normal(0, [0.02, 0.0, 0.1, 0.1]))
        u0, perp0 = (np.asarray(v, dtype=float).ravel() for v in ctl.f_u(xi, p))
        u1, perp1 = (np.asarray(v, dtype=float).ravel() for v in f(xi, p, 0.0))
        assert u1[0] == pytest.approx(u0[0], rel=1e-12, abs=1e-15)
        np.testing.assert_allclose(perp1, perp0, rtol=1e-12, atol=1e-12)


@needs_cc
def test_compiled_loop_equals_the_python_loop_with_the_radius_state(motion):
    cfg, stab, x0 = motion
    start = x0.copy()
    start[0] += 0.03
    opts = loop_options(
        cfg.loop, realistic=True, duration=1.0, mu=0.6, mismatch=Mismatch(0.03, -0.02, 0.045)
    )
    native, ticks = (
        _simulate_closed_loop(stab.robot, stab.controller, start, opts, None, native=n)
        for n in (True, False)
    )
    assert native.status == ticks.status == "completed"
    np.testing.assert_array_equal(native.states, ticks.states)
    np.testing.assert_array_equal(native.u, ticks.u)


def test_the_radius_is_estimated(motion, monkeypatch):
    """A ball 4 % large: the observer finds it to a few parts in 1000 within 2 s, from
    a prior of 0 +- 5 %."""
    cfg, stab, x0 = motion
    filters = _keep_filters(monkeypatch)
    opts = loop_options(
        cfg.loop, realistic=True, duration=2.0, mu=0.6, mismatch=Mismatch(0.0, 0.0, 0.04)
    )
    res = _simulate_closed_loop(stab.robot, stab.controller, x0, opts, None, native=False)
    assert res.status == "completed"
    (ekf,) = filters
    assert ekf.radius and ekf.n == 6
    # Measured 0.0011 off; the prior std is 0.05.
    assert abs(ekf.radius_error - 0.04) < 0.005
    assert np.sqrt(ekf.p[5, 5]) < 0.005


def test_radius_state_holds_a_ball_five_percent_small(motion):
    """The same run (seed, launch, a ball 5 % small and nothing else off) without the
    radius state misses the |y| tolerance; with it, it is held with |y| many times
    smaller (measured 0.018 and 0.0016 rad)."""
    cfg, stab, x0 = motion
    seen = {}
    for rs in (0.0, 0.05):  # 0: off
        opts = loop_options(
            cfg.loop,
            realistic=True,
            duration=10.0,
            mu=0.6,
            radius_std=rs,
            mismatch=Mismatch(0.0, 0.0, -0.05),
        )
        assert (opts.radius_std is None) == (rs == 0.0)
        res = simulate_closed_loop(stab.robot, stab.controller, x0, opts)
        seen[rs] = judge(res, stab.reduced, (0.0, x0[3]), cfg.hold, torque_limit=0.1)
    assert seen[0.0].verdict == "completed_not_held"
    assert seen[0.05].verdict == "held"
    assert seen[0.0].last_period_max[0] > 3 * seen[0.05].last_period_max[0]


@needs_cc
def test_exported_controller_with_the_radius_state(motion, tmp_path):
    """The exported C builds strictly, equals the package's loop tick for tick, and
    reports the radius it estimated."""
    cfg, stab, x0 = motion
    folder = tmp_path / "ctrl"
    folder.mkdir()
    sources_from_config(cfg, stabilizer=stab).write(folder)
    header = (folder / "bfr_config.h").read_text()
    assert "#define BFR_ESTIMATE_RADIUS 1" in header
    # The bound of the feedback on a ball too fast reads back bit for bit.
    sat = next(ln for ln in header.splitlines() if ln.startswith("#define BFR_I_SATURATION "))
    assert float(sat.split()[2]) == stab.controller.i_limit > 0
    proc = subprocess.run(
        [
            str(compiler()),
            *("-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-fsyntax-only"),
            *("-I", str(folder), str(folder / "bfr_controller.c")),
        ],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 0, proc.stderr
    opts = loop_options(
        cfg.loop, realistic=True, duration=2.0, mu=0.6, mismatch=Mismatch(0.02, 0.01, -0.03)
    )
    # A subclass is stepped call by call (the end-to-end library keeps its own context).
    ex = type("TickByTick", (ExportedController,), {})(folder)
    c = simulate_closed_loop(stab.robot, stab.controller, x0, opts, exported=ex)
    py = simulate_closed_loop(stab.robot, stab.controller, x0, opts)
    assert c.status == py.status == "completed"
    np.testing.assert_array_equal(c.u, py.u)
    assert abs(ex.last.radius_error + 0.03) < 0.005


@needs_cc
@pytest.mark.slow
def test_sanitized_main_with_the_radius_state(motion, tmp_path):
    """The line-protocol program of a radius-state export, built with AddressSanitizer
    and UBSan and fed 5 s of the measurements a run gave the exported library, answers
    the library's torques without a report."""
    from butterfly_robot.deploy import build_program

    cfg, stab, x0 = motion
    folder = tmp_path / "ctrl"
    folder.mkdir()
    sources_from_config(cfg, stabilizer=stab).write(folder)
    inputs, torques = [], []

    class Recording(ExportedController):
        def step_torque(self, t, counts, camera=None):
            u = super().step_torque(t, counts, camera)
            inputs.append((t, counts, camera))
            torques.append(u)
            return u

    opts = loop_options(
        cfg.loop, realistic=True, duration=5.0, mu=0.6, mismatch=Mismatch(-0.02, 0.03, 0.04)
    )
    res = simulate_closed_loop(stab.robot, stab.controller, x0, opts, exported=Recording(folder))
    assert res.status == "completed"
    exe = build_program(folder, tmp_path / "bfr_main_asan", sanitize=True)
    assert run_sanitized_main(exe, inputs) == torques


def test_a_ball_five_percent_large_rolling_radius_within_one_percent_and_I_held(
    motion, monkeypatch
):
    """A ball 5 % large (its rolling radius sqrt(R_b^2 - r_f^2) then 11.7 % large),
    camera noise on. Within 5 s the estimated rolling radius is within 1 % of the
    plant's. Over 10 s (same seed, same launch) the estimate makes the last period's
    |y| several times smaller and brings |I| within its tolerance. |I| against the
    planned orbit does not shrink 3 times. The camera noise alone leaves a ball exactly
    as modelled two thirds of the |I| that the radius error leaves, and that ball's
    orbit under the planned VHC is not the planned one
    (``python examples/radius_floor.py``; docs/stabilization.md, "What knowing the
    geometry cannot take off |I|")."""
    cfg, stab, x0 = motion
    ball = cfg.params.ball
    filters = _keep_filters(monkeypatch)
    opts = loop_options(
        cfg.loop, realistic=True, duration=5.0, mu=0.6, mismatch=Mismatch(0.0, 0.0, 0.05)
    )
    assert opts.camera_noise > 0
    res = _simulate_closed_loop(stab.robot, stab.controller, x0, opts, None, native=False)
    assert res.status == "completed"
    (ekf,) = filters

    def rolling(radius: float) -> float:
        return float(np.sqrt(radius**2 - ball.half_gap**2))

    true_r = rolling(ball.radius * 1.05)
    est_r = rolling(ball.radius * (1 + ekf.radius_error))
    assert abs(est_r / true_r - 1) < 0.01, (est_r, true_r)

    seen = {}
    for rs in (0.0, 0.05):
        o = loop_options(
            cfg.loop,
            realistic=True,
            duration=10.0,
            mu=0.6,
            radius_std=rs,
            mismatch=Mismatch(0.0, 0.0, 0.05),
        )
        r = simulate_closed_loop(stab.robot, stab.controller, x0, o)
        seen[rs] = judge(r, stab.reduced, (0.0, x0[3]), cfg.hold, torque_limit=0.1)
    assert seen[0.0].verdict == "completed_not_held", seen
    assert seen[0.05].last_period_max[2] <= seen[0.05].limits[2], seen
    assert seen[0.0].last_period_max[0] > 3 * seen[0.05].last_period_max[0], seen


@pytest.fixture(scope="module")
def default_robot():
    """The default robot's parameters and its planned orbit under its fixed sine VHC (no
    controller: the functions of ``control/radius.py`` take the model and the orbit)."""
    from butterfly_robot.model.robot import Robot
    from butterfly_robot.planning.reduced import ReducedDynamics

    cfg = load_config(ROOT / "examples" / "recommended_defaults.toml")
    dyn = Robot(cfg.params).dynamics
    return cfg, ReducedDynamics(dyn, cfg.vhc)


def test_the_ball_model_at_eps_is_the_model_of_the_ball_that_much_larger(default_robot):
    """``radius_parameters`` is the docstring's ``(m, J_b (1 + eps)^2, J_f,
    sqrt(R_b^2 (1 + eps)^2 - r_f^2))``, the numbers of ``RobotParameters.perturbed``, and
    the ball model there gives that robot's own state derivative and forces (its
    numeric model, built from those parameters: a second route)."""
    import casadi as ca

    from butterfly_robot.control.radius import ball_model, radius_parameters
    from butterfly_robot.model.robot import Robot

    cfg, _ = default_robot
    params = cfg.params
    ball = ball_model(params)
    s = ball.sym
    f = ca.Function(
        "on_ball",
        [s.xi, s.u, ball.eps],
        [ball.on_ball(s.xi_dot()), ball.on_ball(s.normal_force), ball.on_ball(s.friction_force)],
    )
    rng = np.random.default_rng(5)
    xis = rng.uniform([-0.3, -3.0, -3.0, 2.0], [0.3, 3.0, 3.0, 10.0], size=(3, 4))
    for eps in (-0.05, 0.04):
        other = params.perturbed(ball_radius=eps)
        expected = (
            other.ball.mass,
            other.ball.inertia,
            other.frame_inertia,
            other.ball.rolling_radius,
        )
        r_b = params.ball.radius * (1 + eps)
        assert expected[1] == pytest.approx(params.ball.inertia * (1 + eps) ** 2, rel=1e-12)
        assert expected[3] == pytest.approx(np.sqrt(r_b**2 - params.ball.half_gap**2), rel=1e-12)
        got = np.asarray(radius_parameters(params, ca.DM(eps)), dtype=float).ravel()
        np.testing.assert_allclose(got, expected, rtol=1e-12)
        dyn = Robot(other).dynamics
        for xi, u in zip(xis, (0.0, 0.02, -0.03), strict=True):
            rate, fn, fs = (np.asarray(v, dtype=float).ravel() for v in f(xi, u, eps))
            np.testing.assert_allclose(rate, np.asarray(dyn.f_xi_dot(xi, u)).ravel(), rtol=1e-9)
            fn0, fs0 = dyn.constraint_forces_internal(xi, u)
            assert fn[0] == pytest.approx(float(fn0), rel=1e-9)
            assert fs[0] == pytest.approx(float(fs0), rel=1e-9, abs=1e-12)


def test_a_vhc_family_at_its_values_gives_the_fixed_vhcs_offset(default_robot):
    """``nearest_orbit_offset`` of a model under a VHC family copied at some values
    (``ReducedDynamics(..., parameters=c).with_parameters``) is that of the same VHC
    written with fixed numbers: the parameters go to the other ball's model too."""
    import casadi as ca

    from butterfly_robot.planning.reduced import ReducedDynamics
    from butterfly_robot.planning.vhc import CustomVHC

    cfg, fixed = default_robot
    c = ca.SX.sym("c")
    family = ReducedDynamics(
        fixed.dynamics, CustomVHC(lambda v: v - c * ca.sin(2 * v), name="sine"), parameters=c
    ).with_parameters([cfg.vhc.c])
    launch = (cfg.launch.varphi, cfg.launch.varphi_dot)
    grid = cfg.launch.varphi + np.linspace(0.0, fixed.period, 65)
    d_fixed = nearest_orbit_offset(fixed, *launch, grid, 0.05)
    d_family = nearest_orbit_offset(family, *launch, grid, 0.05)
    assert np.abs(d_fixed).max() > 1e-3 * launch[1] ** 2  # a ball 5 % large is off the orbit
    np.testing.assert_allclose(d_family, d_fixed, rtol=1e-6, atol=1e-9 * launch[1] ** 2)
