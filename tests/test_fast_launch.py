"""The bounded feedback on a ball too fast (``[control] i_saturation``)."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from butterfly_robot.config import ConfigError, RobotConfig, load_config
from butterfly_robot.control import stabilizer_from_config
from butterfly_robot.loop import Mismatch, loop_options
from butterfly_robot.simulation.closed_loop import simulate_closed_loop
from butterfly_robot.simulation.simulator import on_constraint
from butterfly_robot.simulation.verdict import judge
from butterfly_robot.studies import robustness

ROOT = Path(__file__).resolve().parents[1]


def _with(cfg: RobotConfig, i_saturation: float | None) -> RobotConfig:
    return replace(cfg, control=replace(cfg.control, i_saturation=i_saturation))


@pytest.fixture(scope="module")
def laws():
    """The default robot's controller: linear, bounded at 8 % and at 16 % of max Y*."""
    cfg = RobotConfig()
    return tuple(
        stabilizer_from_config(_with(cfg, s), control_rate=1000.0) for s in (None, 0.08, 0.16)
    )


def _states(stab, speed_factor: float) -> np.ndarray:
    """Internal states on the constraint (y = y_dot = 0) at 7 phases, with the orbit's
    speed there times ``speed_factor`` (I < 0 below 1, I > 0 above)."""
    rd, ctrl = stab.reduced, stab.controller
    out = []
    for varphi in ctrl.phase_origin + np.linspace(0.0, ctrl.period, 7, endpoint=False):
        phase = (varphi - ctrl.phase_origin) % ctrl.period
        speed = np.sqrt(np.interp(phase, ctrl.phase_grid, ctrl.speed_squared_table))
        xi = rd.dynamics.to_internal(on_constraint(rd, varphi, speed * speed_factor))
        out.append(xi)
    return np.array(out)


def _u(stab, xi) -> tuple[float, float]:
    """``(u, I)`` of the law at ``xi``."""
    u, perp = stab.controller.f_u(xi, stab.reduced.parameter_values)
    return float(u), float(perp[2])


def test_bound_is_a_fraction_of_the_orbit_speed_squared(laws):
    lin, bounded, _ = laws
    assert lin.controller.i_limit is None
    ystar_max = bounded.controller.speed_squared_table.max()
    assert bounded.controller.i_limit == pytest.approx(0.08 * ystar_max, rel=1e-15)


def test_slow_ball_gets_the_linear_law_bit_for_bit(laws):
    lin, bounded, _ = laws
    for xi in _states(lin, 0.9):
        u_lin, big_i = _u(lin, xi)
        assert big_i < 0
        assert _u(bounded, xi)[0] == u_lin


def test_same_law_to_first_order_on_the_orbit(laws):
    """Slope 1 at I = 0: on the orbit the torque and its Jacobian are the linear law's,
    so the linearization and the Floquet multipliers are unchanged."""
    lin, bounded, _ = laws
    p = lin.reduced.parameter_values
    x = ca.SX.sym("x", 4)

    def jacobian(stab):  # type: ignore[no-untyped-def]
        return ca.Function("j", [x], [ca.jacobian(stab.controller.f_u(x, p)[0], x)])

    j_lin, j_bounded = jacobian(lin), jacobian(bounded)
    for xi in _states(lin, 1.0):
        u_lin, big_i = _u(lin, xi)
        # The phase tables are splines, so I is near 0, not 0. sech^2(I / L) = 1 - (I / L)^2
        # to leading order: with |I| < 1e-4 and L about 6 rad^2/s^2 the I term's slope is
        # the linear law's to 3e-10, inside the rtol below.
        assert abs(big_i) < 1e-4
        assert _u(bounded, xi)[0] == pytest.approx(u_lin, rel=1e-12, abs=1e-15)
        a, b = np.asarray(j_lin(xi)).ravel(), np.asarray(j_bounded(xi)).ravel()
        np.testing.assert_allclose(b, a, rtol=1e-9, atol=1e-12 * np.abs(a).max())


def test_fast_ball_feedback_is_bounded_as_the_closed_form(laws):
    """On the constraint the torque is affine in v = -K3 sat(I): u = u0 - c sat(I), with
    the same u0 and c for every bound. The linear law and the 8 % one give u0 and c; the
    16 % one must then be u0 - c 2L tanh(I / 2L)."""
    lin, bounded, twice = laws
    big_l = bounded.controller.i_limit
    for factor in (1.05, 1.1, 1.2):
        for xi in _states(lin, factor):
            u_lin, big_i = _u(lin, xi)
            assert big_i > 0
            s1 = big_l * np.tanh(big_i / big_l)
            c = (_u(bounded, xi)[0] - u_lin) / (big_i - s1)
            u0 = u_lin + c * big_i
            s2 = 2 * big_l * np.tanh(big_i / (2 * big_l))
            assert _u(twice, xi)[0] == pytest.approx(u0 - c * s2, rel=1e-9, abs=1e-12)
            # And the bound: the feedback part is below c L whatever I.
            assert abs(_u(bounded, xi)[0] - u0) < abs(c) * big_l


def test_a_launch_too_fast_slips_with_the_linear_law_and_is_held_bounded():
    """The 3.6 g, 17.5 mm ball launched 10 % fast and 0.05 rad off, in the realistic loop
    on its nominal plant: the linear law jerks the frame to the torque limit and the
    ball slips within 0.3 s, in each of three noise seeds; with the recommended bound
    the run is held."""
    base = load_config(ROOT / "examples" / "mid_ball_hold.toml")
    assert base.control.i_saturation == 0.08
    for isat, expected in ((None, "slipped"), (0.08, "held")):
        cfg = _with(base, isat)
        stab = robustness._stabilizer(json.dumps(cfg.to_dict()), 1000.0)
        x0 = on_constraint(stab.reduced, cfg.launch.varphi, 1.1 * cfg.launch.varphi_dot)
        x0[0] -= 0.05
        for seed in range(3):
            opts = loop_options(
                cfg.loop,
                realistic=True,
                duration=20.0,
                mu=0.6,
                seed=seed,
                mismatch=Mismatch(0.0, 0.0, 0.0),
            )
            res = simulate_closed_loop(stab.robot, stab.controller, x0, opts)
            verdict = judge(
                res,
                stab.reduced,
                (cfg.launch.varphi, cfg.launch.varphi_dot),
                cfg.hold,
                torque_limit=opts.torque_limit,
            )
            assert verdict.verdict == expected, (isat, seed, verdict)
            if expected == "slipped":
                assert res.t_end < 0.3


@pytest.mark.parametrize("value", [0.0, -0.1, 1.5, float("nan"), "a"])
def test_i_saturation_outside_its_range_is_refused(value):
    with pytest.raises(ConfigError, match=r"control\.i_saturation"):
        RobotConfig.from_dict({"control": {"i_saturation": value}})


def test_i_saturation_round_trips_through_the_config():
    cfg = RobotConfig.from_dict({"control": {"i_saturation": 0.08}})
    assert cfg.control.i_saturation == 0.08
    assert RobotConfig.from_dict(cfg.to_dict()) == cfg
    assert "i_saturation" not in RobotConfig().to_dict()["control"]


def test_cli_i_saturation_flag_overrides_the_config(capsys):
    """``simulate --i-saturation``: 0 turns the config's bound off (the mid-ball launch
    then slips within the 1 s run), a value out of range is refused with exit 2."""
    from butterfly_robot.cli.main import main

    base = [
        "simulate",
        "--config",
        str(ROOT / "examples" / "mid_ball_hold.toml"),
        "--controller",
        "stabilizing",
        "--realistic",
        "--duration",
        "1",
        "--theta-error",
        "-0.05",
        "--speed-error",
        "0.1",
        "--mismatch",
        "0",
        "--seed",
        "0",
        "--mu",
        "0.6",
        "--json",
    ]
    statuses = []
    for extra in ([], ["--i-saturation", "0"], ["--i-saturation", "0.08"]):
        main(base + extra)
        statuses.append(json.loads(capsys.readouterr().out)["status"])
    assert statuses == ["completed", "slipped", "completed"]
    assert main([*base, "--i-saturation", "2"]) == 2
    assert "control.i_saturation" in capsys.readouterr().err
