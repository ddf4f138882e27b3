"""The friction window of the torque law (control.friction, control.friction_limit).

The window is checked against the model's own forces (a second route: the forces at
two torques, which are affine in the torque), the clipped law against the friction
bound it promises, and the loop against a launch that slips without the window."""

from __future__ import annotations

import json
from pathlib import Path
from types import SimpleNamespace

import casadi as ca
import numpy as np
import pytest

from butterfly_robot import RobotConfig
from butterfly_robot.compiled import compiler
from butterfly_robot.config import FRICTION_LIMIT_MAX, load_config
from butterfly_robot.control import stabilizer_from_config
from butterfly_robot.control.friction import check_friction_limit, clip_to_window, torque_window
from butterfly_robot.errors import ConfigError
from butterfly_robot.loop import loop_options
from butterfly_robot.simulation import on_constraint
from butterfly_robot.simulation.closed_loop import _simulate_closed_loop, simulate_closed_loop

CONFIG = Path(__file__).resolve().parents[1] / "examples" / "recommended_defaults.toml"
MU = 0.5


def _config(limit: float | None) -> RobotConfig:
    d = load_config(CONFIG).to_dict()
    if limit is not None:
        d["control"]["friction_limit"] = limit
    return RobotConfig.from_dict(d)


@pytest.fixture(scope="module")
def stabs():
    return {lim: stabilizer_from_config(_config(lim), control_rate=1000.0) for lim in (None, MU)}


def _states(n: int, seed: int = 1) -> np.ndarray:
    rng = np.random.default_rng(seed)
    lo, hi = np.array([-0.3, -3.0, -3.0, 2.0]), np.array([0.3, 3.0, 3.0, 12.0])
    return np.asarray(rng.uniform(lo, hi, size=(n, 4)), dtype=float)


def _affine_forces(dyn, xi):
    """``(a_n, b_n, a_s, b_s)`` from the forces at u = 0 and u = 1 (the second route)."""
    fn, fs = dyn.constraint_forces_internal(np.stack([xi, xi]), np.array([0.0, 1.0]))
    return fn[0], fn[1] - fn[0], fs[0], fs[1] - fs[0]


def test_window_bounds_are_where_the_friction_need_equals_mu(stabs):
    dyn = stabs[None].robot.dynamics
    s = dyn.sym
    f = ca.Function("window", [s.xi], list(torque_window(s, MU)))
    checked = 0
    for xi in _states(300):
        lo, hi = (float(v) for v in f(xi))
        a_n, b_n, a_s, b_s = _affine_forces(dyn, xi)
        for bound in (lo, hi):
            if not np.isfinite(bound) or lo > hi:
                continue
            fn, fs = a_n + b_n * bound, a_s + b_s * bound
            # On the bound the friction need is mu, to the rounding of the forces.
            assert abs(abs(fs) - MU * fn) <= 1e-9 * (abs(a_s) + abs(b_s) + abs(a_n) + abs(b_n))
            checked += 1
        if lo <= hi:
            if np.isfinite(lo) and np.isfinite(hi):
                inside = 0.5 * (lo + hi)
            elif np.isfinite(lo):
                inside = lo + 1e-3
            else:
                inside = hi - 1e-3 if np.isfinite(hi) else 0.0
            assert abs(a_s + b_s * inside) <= MU * (a_n + b_n * inside)
        else:
            # Empty: no torque of a fine grid keeps the ball within mu.
            u = np.linspace(-5.0, 5.0, 20001)
            assert not np.any(np.abs(a_s + b_s * u) <= MU * (a_n + b_n * u))
    assert checked > 50


def test_clipped_law_keeps_its_model_within_mu_and_is_the_law_inside(stabs):
    dyn = stabs[None].robot.dynamics
    free, limited = stabs[None].controller, stabs[MU].controller
    s = dyn.sym
    f = ca.Function("window", [s.xi], list(torque_window(s, MU)))
    clipped = unchanged = 0
    for xi in _states(400, seed=2):
        lo, hi = (float(v) for v in f(xi))
        u0 = free.torque_internal(0.0, xi)
        u1 = limited.torque_internal(0.0, xi)
        if lo > hi or lo <= u0 <= hi:
            assert u1 == u0  # empty window or already inside: the law itself, to the bit
            unchanged += 1
            continue
        a_n, b_n, a_s, b_s = _affine_forces(dyn, xi)
        assert abs(a_s + b_s * u1) <= MU * (a_n + b_n * u1) * (1 + 1e-9) + 1e-12
        assert u1 in (lo, hi)
        clipped += 1
    assert clipped > 20 and unchanged > 20


def _slipping_launch(stab):
    # 10 % fast and 0.045 rad behind the constraint: the corner of the README's study
    # where every slip of its 200 runs happens, at about 0.27 s.
    x0 = on_constraint(stab.reduced, 0.0, 8.077026989063738 * 1.09)
    x0[0] -= 0.045
    return x0


def test_the_window_keeps_a_slipping_launch_rolling(stabs):
    cfg = _config(None)
    opts = loop_options(cfg.loop, realistic=True, duration=1.0, mu=0.6, seed=3)
    runs = {
        lim: simulate_closed_loop(st.robot, st.controller, _slipping_launch(st), opts)
        for lim, st in stabs.items()
    }
    assert runs[None].status == "slipped" and runs[None].t_end < 0.5
    held = runs[MU]
    assert held.status == "completed"
    # The plant is 5 % off the model and the state is estimated: the need may pass the
    # model's 0.5, not the 0.6 the ball has.
    assert np.max(np.abs(held.friction_force) / held.normal_force) < 0.6


@pytest.mark.skipif(compiler() is None, reason="needs a C compiler")
def test_compiled_loop_equals_the_python_loop_with_the_window(stabs):
    st = stabs[MU]
    opts = loop_options(None, realistic=True, duration=0.5, mu=0.6, compiled=True)
    native, ticks = (
        _simulate_closed_loop(st.robot, st.controller, _slipping_launch(st), opts, None, native=n)
        for n in (True, False)
    )
    assert native.status == ticks.status == "completed"
    np.testing.assert_array_equal(native.states, ticks.states)
    np.testing.assert_array_equal(native.u, ticks.u)


def test_config_round_trip_and_errors():
    cfg = _config(MU)
    assert cfg.control.friction_limit == MU
    assert RobotConfig.from_dict(cfg.to_dict()).control.friction_limit == MU
    assert "friction_limit" not in _config(None).to_dict()["control"]
    for bad in (0.0, -0.1, 50.0, "x"):
        d = cfg.to_dict()
        d["control"]["friction_limit"] = bad
        with pytest.raises(ConfigError, match=r"control\.friction_limit"):
            RobotConfig.from_dict(d)


def test_cli_friction_limit_flag(capsys):
    from butterfly_robot.cli.main import main

    base = [
        "simulate",
        "--config",
        str(CONFIG),
        "--controller",
        "stabilizing",
        "--realistic",
        "--duration",
        "1",
        "--theta-error",
        "-0.045",
        "--speed-error",
        "0.09",
        "--mu",
        "0.6",
        "--json",
    ]
    statuses = []
    for extra in ([], ["--friction-limit", "0.5"]):
        main(base + extra)
        statuses.append(json.loads(capsys.readouterr().out)["status"])
    assert statuses == ["slipped", "completed"]
    assert main([*base, "--friction-limit", "-1"]) == 2
    assert "control.friction_limit" in capsys.readouterr().err


# -- the window's rules on forces written by hand ----------------------------------------
# F_n = a_n + b_n u and F_s = a_s + b_s u with chosen numbers (binary fractions, so every
# product and quotient below is exact): the cases a real state reaches only by
# coincidence, k = sign b_s - mu b_n = 0 and a window of one torque.


def _hand_forces() -> SimpleNamespace:
    """The two forces of the model (``torque_window``'s fields) with ``xi`` replaced by
    the four numbers ``ab = (a_n, b_n, a_s, b_s)``."""
    ab, u = ca.SX.sym("ab", 4), ca.SX.sym("u")
    return SimpleNamespace(
        xi=ab, u=u, normal_force=ab[0] + ab[1] * u, friction_force=ab[2] + ab[3] * u
    )


def _hand_window():
    f = _hand_forces()
    lo, hi = torque_window(f, MU)
    window = ca.Function("window", [f.xi], [lo, hi])
    clip = ca.Function("clip", [f.xi, f.u], [clip_to_window(f.u, lo, hi)])
    return window, clip


def _rolls(ab, u):
    """``|F_s| <= mu F_n`` at the torques ``u``: the module doc's rule, by hand."""
    a_n, b_n, a_s, b_s = ab
    return np.abs(a_s + b_s * u) <= MU * (a_n + b_n * u)


@pytest.mark.parametrize(
    ("ab", "expected"),
    [
        # k = 0 on the + side with c = 1/2 > 0 (F_s - mu F_n = -1/2 at every u): that side
        # holds for every torque and bounds nothing; the - side gives u >= -7/4.
        ((4.0, 2.0, 1.5, 1.0), (-1.75, np.inf)),
        # The same on the - side (F_s mirrored): u >= -7/4 from the + side alone.
        ((4.0, 2.0, -1.5, -1.0), (-1.75, np.inf)),
        # k = 0 with c = 0 (|F_s| = mu F_n at every u >= -2): holds, the rule is "<=".
        ((4.0, 2.0, 2.0, 1.0), (-2.0, np.inf)),
        # k = 1 exactly, c = -1/2 < 0: an ordinary bound, F_n = 1, |1 + u| <= 1/2.
        ((1.0, 0.0, 1.0, 1.0), (-1.5, -0.5)),
        # Both sides meet where F_n and F_s vanish together: one torque, u = 1.
        ((2.0, -2.0, -3.0, 3.0), (1.0, 1.0)),
    ],
)
def test_a_hand_written_window_is_the_torques_that_keep_the_ball_rolling(ab, expected):
    window, clip = _hand_window()
    lo, hi = (float(v) for v in window(ab))
    assert (lo, hi) == expected
    grid = np.arange(-4.0, 4.0 + 0.125, 0.125)  # exact, and holds every bound above
    np.testing.assert_array_equal((grid >= lo) & (grid <= hi), _rolls(ab, grid))
    for u in (-4.0, 0.2, 4.0):  # clipped into the window, the one torque included
        assert float(clip(ab, u)) == min(max(u, lo), hi)


def test_a_side_that_fails_for_every_torque_empties_the_window():
    """k = 0 on the + side with c = -1 (F_s - mu F_n = 1 at every u): no torque keeps
    the ball rolling, the window is empty (``u_lo > u_hi``) and the law's torque is left
    as it is."""
    window, clip = _hand_window()
    ab = (4.0, 2.0, 3.0, 1.0)
    lo, hi = (float(v) for v in window(ab))
    assert lo > hi
    assert not np.any(_rolls(ab, np.linspace(-100.0, 100.0, 2001)))
    for u in (-3.0, 0.0, 0.7):
        assert float(clip(ab, u)) == u


def test_the_friction_limit_is_checked_by_its_name_and_range():
    """``(0, FRICTION_LIMIT_MAX]``: 0 and below refused, the upper end itself allowed,
    anything above refused; the ``ValueError`` names ``friction_limit`` (the
    controller's argument) or ``mu`` (the window's)."""
    assert check_friction_limit(FRICTION_LIMIT_MAX) == FRICTION_LIMIT_MAX
    assert check_friction_limit(1e-9) == 1e-9
    for bad in (0.0, -0.1, FRICTION_LIMIT_MAX * (1 + 1e-12), 50.0):
        with pytest.raises(ValueError, match="`friction_limit` must be"):
            check_friction_limit(bad)
        with pytest.raises(ValueError, match="`mu` must be"):
            torque_window(_hand_forces(), bad)
