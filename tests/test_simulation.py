"""Simulator: events by root finding, open-loop feed-forward, long runs, saved results."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from scipy.optimize import brentq

from butterfly_robot import Circle, Robot, RobotParameters
from butterfly_robot.cli.main import main
from butterfly_robot.planning import nominal_orbit
from butterfly_robot.simulation import (
    FeedForward,
    SimulationOptions,
    SimulationResult,
    ZeroTorque,
    on_constraint,
    simulate,
)


@pytest.fixture(scope="module")
def circle_robot():
    return Robot(RobotParameters(shape=Circle(0.1)))


def test_ball_oscillates_under_circle_without_contact_check(circle_robot):
    """Thesis Fig. 2.7/2.9: from rest at the side, the ball swings between pi/2 and 3 pi/2
    (in the world) and the frame would have to pull it: F_n <= 0 throughout."""
    opts = SimulationOptions(
        duration=3.0, rtol=1e-11, atol=1e-11, check_contact=False, sample_dt=1e-3
    )
    res = simulate(circle_robot, ZeroTorque(), [0.0, math.pi / 2, 0.0, 0.0], opts)
    assert res.status == "completed"
    world = res.varphi - res.theta
    assert np.min(world) >= math.pi / 2 - 1e-6
    assert np.max(world) <= 3 * math.pi / 2 + 1e-6
    assert np.max(world) > 3 * math.pi / 2 - 1e-3
    assert np.max(res.normal_force) <= 1e-12
    # The frame recoils the other way (thesis Fig. 2.7b).
    assert np.min(res.theta) < -1e-3


def test_contact_lost_event_at_the_zero_of_normal_force(circle_robot):
    x0 = [0.0, 1.0, 0.0, 0.0]  # above the side: pressed on the frame at first
    tight = SimulationOptions(duration=2.0, rtol=1e-12, atol=1e-12)
    res = simulate(circle_robot, ZeroTorque(), x0, tight)
    assert res.status == "contact_lost"
    t_event = res.first_event("contact_lost").t
    assert res.t_end == t_event
    assert abs(res.normal_force[-1]) < 1e-12
    # Independent: the zero of F_n on a run without the check, by Brent's method.
    free = simulate(
        circle_robot,
        ZeroTorque(),
        x0,
        SimulationOptions(
            duration=2.0, rtol=1e-12, atol=1e-12, check_contact=False, sample_dt=1e-4
        ),
    )
    d = circle_robot.dynamics
    i = int(np.argmax(free.normal_force < 0))
    from scipy.integrate import solve_ivp

    def fn_at(t):
        s = solve_ivp(
            lambda tt, y: np.asarray(d.f_xi_dot(y, 0.0)).ravel(),
            (0, t),
            d.to_internal(np.asarray(x0, float)),
            method="DOP853",
            rtol=1e-13,
            atol=1e-13,
        )
        return float(d.constraint_forces(d.to_public(s.y[:, -1]), 0.0)[0])

    t_zero = brentq(fn_at, free.t[i - 1], free.t[i], xtol=1e-13)
    assert abs(t_event - t_zero) < 1e-8


def test_contact_already_lost_at_start(circle_robot):
    res = simulate(circle_robot, ZeroTorque(), [0.0, 2.5, 0.0, 0.0])
    assert res.status == "contact_lost" and res.t_end == 0.0
    assert "at the start" in res.message


def test_slip_and_torque_limit_events(robot, reduced):
    x0 = on_constraint(reduced, 0.0, 4.3)
    res = simulate(
        robot, FeedForward(reduced), x0, SimulationOptions(duration=2.0, mu=0.1), reduced=reduced
    )
    assert res.status == "slipped"
    assert abs(res.friction_force[-1]) == pytest.approx(0.1 * res.normal_force[-1], rel=1e-6)
    res = simulate(
        robot,
        FeedForward(reduced),
        x0,
        SimulationOptions(duration=2.0, torque_limit=0.02),
        reduced=reduced,
    )
    assert res.status == "torque_limit"
    assert abs(res.u[-1]) == pytest.approx(0.02, rel=1e-6)


def test_feedforward_follows_the_orbit_over_its_first_period(robot, reduced):
    orbit = nominal_orbit(reduced, 0.0, 4.3)
    x0 = on_constraint(reduced, 0.0, 4.3)
    res = simulate(
        robot,
        FeedForward(reduced),
        x0,
        SimulationOptions(duration=orbit.period, rtol=1e-12, atol=1e-12),
        reduced=reduced,
    )
    assert res.status == "completed"
    assert np.max(np.abs(res.vhc_error)) < 1e-6
    assert res.varphi[-1] == pytest.approx(math.pi, abs=1e-6)
    assert np.max(np.abs(res.iom_error)) < 1e-6 * 4.3**2


def test_open_loop_leaves_the_orbit(robot, reduced):
    """The orbit is unstable: the feed-forward alone loses the ball within seconds."""
    x0 = on_constraint(reduced, 0.0, 4.3)
    res = simulate(
        robot, FeedForward(reduced), x0, SimulationOptions(duration=20.0), reduced=reduced
    )
    assert res.status in {"contact_lost", "singular"}
    assert res.first_event("vhc_error_0p1_rad") is not None
    assert res.t_end < 20.0


@pytest.mark.slow
def test_long_free_run_keeps_energy_and_unwrapped_angles(robot):
    """u = 0, no contact check: more than 500 revolutions with energy to 1e-9."""
    opts = SimulationOptions(
        duration=40.0, rtol=1e-13, atol=1e-13, check_contact=False, sample_dt=0.005
    )
    res = simulate(robot, ZeroTorque(), [0.0, 0.0, 0.0, 150.0], opts)
    assert res.status == "completed"
    assert res.revolutions > 500
    assert res.varphi[-1] > 1000 * math.pi
    assert np.all(np.diff(res.varphi) > 0)  # smooth, monotone: no wrap-around
    assert res.energy_drift_rel <= 1e-9


def test_result_round_trip(robot, reduced, tmp_path):
    x0 = on_constraint(reduced, 0.0, 4.3)
    res = simulate(
        robot, FeedForward(reduced), x0, SimulationOptions(duration=0.5), reduced=reduced
    )
    paths = res.save(tmp_path, "run")
    again = SimulationResult.load(paths["json"])
    for name in (
        "t",
        "states",
        "u",
        "normal_force",
        "friction_force",
        "energy",
        "vhc_error",
        "iom_error",
    ):
        np.testing.assert_array_equal(getattr(again, name), getattr(res, name))
    assert again.status == res.status and again.message == res.message
    assert again.events == res.events
    assert again.metadata == json.loads(json.dumps(res.metadata))
    header = paths["csv"].read_text().splitlines()[0]
    assert header.startswith("t_s,theta_rad,varphi_rad")
    assert not list(tmp_path.glob("*.part"))


def test_failed_write_leaves_no_file(tmp_path, monkeypatch):
    from butterfly_robot import io as bio

    target = tmp_path / "x.json"

    def boom(fh):
        fh.write(b"half")
        raise RuntimeError("disk full")

    with pytest.raises(RuntimeError):
        bio.atomic_write(target, boom)
    assert list(tmp_path.iterdir()) == []


def test_custom_callable_controller(robot):
    seen = []

    def damp(t, x):
        seen.append(x.copy())
        return -1e-4 * x[2]

    damp.name = "damper"  # type: ignore[attr-defined]
    res = simulate(robot, damp, [0.0, 0.1, 0.0, 0.0], SimulationOptions(duration=0.2))
    assert res.success and res.metadata["controller"]["name"] == "damper"
    assert np.all(np.isfinite(np.array(seen)))


def test_simulate_cli_json_and_out(tmp_path, capsys):
    out = tmp_path / "run"
    rc = main(["simulate", "--duration", "1", "--json", "--out", str(out)])
    data = json.loads(capsys.readouterr().out)
    assert rc == 0 and data["status"] == "completed"
    for key in (
        "t_end_s",
        "revolutions",
        "vhc_error_exceeds_0p1_rad_at_s",
        "torque_peak_Nm",
        "normal_force_min_N",
        "energy_drift_rel",
        "rhs_evaluations",
        "wall_time_s",
    ):
        assert key in data
    # The package's three files, and its manifest: the list of what it may replace later.
    from butterfly_robot.io import MANIFEST

    assert sorted(p.name for p in out.iterdir()) == sorted(
        [MANIFEST, "run.csv", "run.json", "run.npz"]
    )
    assert data["t_end_s"] == 1.0
    # An existing output folder is not overwritten without --force.
    assert main(["simulate", "--duration", "0.1", "--out", str(out)]) == 2
    assert "--force" in capsys.readouterr().err
    assert main(["simulate", "--duration", "0.1", "--out", str(out), "--force", "--json"]) == 0


def test_json_files_are_strict_json(tmp_path):
    """NaN has no JSON spelling: it is written as null, and the writer refuses to emit NaN."""
    import json as _json

    from butterfly_robot.io import atomic_write_json

    atomic_write_json(
        tmp_path / "x.json", {"a": float("nan"), "b": np.float64(2.5), "c": np.arange(2)}
    )
    text = (tmp_path / "x.json").read_text()
    assert "NaN" not in text
    assert _json.loads(text) == {"a": None, "b": 2.5, "c": [0, 1]}
