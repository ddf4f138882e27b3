"""Verdicts: a run is `held` only if it follows the orbit; every other ending is named."""

from __future__ import annotations

import json

import numpy as np
import pytest

from butterfly_robot.cli.main import main
from butterfly_robot.config import HoldTolerance
from butterfly_robot.planning import nominal_orbit
from butterfly_robot.simulation import SimulationResult
from butterfly_robot.simulation.verdict import VERDICTS, judge, transverse_error

LAUNCH = (0.0, 4.3)


def orbit_run(reduced, periods: int = 2, *, theta_offset: float = 0.0, **over) -> SimulationResult:
    """Two periods of the nominal orbit as a run, with a standing offset of theta."""
    orbit = nominal_orbit(reduced, *LAUNCH, points=401)
    n = orbit.t.size - 1
    t = np.concatenate([orbit.t[:n] + k * orbit.period for k in range(periods)] + [[0.0]])
    t[-1] = periods * orbit.period

    def tile(a, step=0.0):
        return np.concatenate(
            [a[:n] + k * step for k in range(periods)] + [[a[0] + periods * step]]
        )

    per = orbit.period_varphi
    states = np.stack(
        [
            tile(orbit.theta, per) + theta_offset,
            tile(orbit.varphi, per),
            tile(orbit.theta_dot),
            tile(orbit.varphi_dot),
        ],
        axis=1,
    )
    fields = {
        "status": "completed",
        "message": "ran",
        "t": t,
        "states": states,
        "u": tile(orbit.u),
        "normal_force": tile(orbit.normal_force),
        "friction_force": tile(orbit.friction_force),
        "energy": np.zeros(t.size),
        "vhc_error": np.zeros(t.size),
        "iom_error": np.zeros(t.size),
    }
    fields.update(over)
    return SimulationResult(**fields)


def test_the_nominal_orbit_is_held(reduced):
    v = judge(orbit_run(reduced), reduced, LAUNCH)
    assert v.verdict == "held" and v.rolled_one_way
    # On the orbit itself the transverse error is zero to the quadrature's accuracy.
    assert max(v.last_period_max) < 1e-5


def test_a_standing_error_above_the_tolerance_is_not_held(reduced):
    """y = theta - Theta = 0.03 rad throughout: completed, but not held (limit 0.01)."""
    v = judge(orbit_run(reduced, theta_offset=0.03), reduced, LAUNCH)
    assert v.verdict == "completed_not_held"
    assert v.last_period_max[0] == pytest.approx(0.03, rel=1e-6)
    assert "|y| = 0.03 > 0.01" in v.reason
    # The tolerance comes from the config: at 0.05 rad the same run is held.
    loose = judge(orbit_run(reduced, theta_offset=0.03), reduced, LAUNCH, HoldTolerance(y=0.05))
    assert loose.verdict == "held"


def test_transverse_error_at_every_sample(reduced):
    """A standing offset of theta is y at every sample, with y_dot and I zero (the speeds
    are the orbit's); a non-finite state gives a row of NaN and leaves the others."""
    run = orbit_run(reduced, theta_offset=0.02)
    e = transverse_error(run.states, reduced, LAUNCH)
    assert e.shape == (run.t.size, 3)
    np.testing.assert_allclose(e[:, 0], 0.02, rtol=1e-6)
    assert np.max(np.abs(e[:, 1:])) < 1e-5
    states = np.array(run.states)
    states[5, 1] = np.nan
    bad = transverse_error(states, reduced, LAUNCH)
    assert np.all(np.isnan(bad[5]))
    np.testing.assert_array_equal(np.delete(bad, 5, axis=0), np.delete(e, 5, axis=0))
    assert np.all(np.isnan(transverse_error(states[5:6], reduced, LAUNCH)))


def test_the_i_tolerance_scales_with_the_orbit(reduced):
    """2 % of the orbit's largest varphi_dot^2: 0.02 * 4.3^2 on the thesis' orbit (its
    largest speed is the launch speed at the centre varphi = 0)."""
    v = judge(orbit_run(reduced), reduced, LAUNCH)
    assert v.limits[2] == pytest.approx(0.02 * 4.3**2, rel=1e-6)


def test_saturated_torque_is_named(reduced):
    run = orbit_run(reduced)
    limit = 0.5 * float(np.max(np.abs(run.u)))
    v = judge(run, reduced, LAUNCH, torque_limit=limit)
    assert v.verdict == "torque_saturated" and v.saturated_fraction > 0.05


def test_a_ball_that_rolls_back_is_named(reduced):
    run = orbit_run(reduced)
    vd = run.states[:, 3].copy()
    vd[50] = -0.1
    states = run.states.copy()
    states[:, 3] = vd
    v = judge(orbit_run(reduced, states=states), reduced, LAUNCH)
    assert v.verdict == "rolled_back" and not v.rolled_one_way


@pytest.mark.parametrize("status", ["contact_lost", "slipped", "failed"])
def test_an_early_end_keeps_its_cause(reduced, status):
    v = judge(orbit_run(reduced, status=status, message=status), reduced, LAUNCH)
    assert v.verdict == status and v.verdict in VERDICTS


def test_backward_rolling_run_is_reported_rolled_back(capsys):
    """Launched 10 % too slow and 0.05 rad off, the ball rolls back to varphi < 0 before
    the feedback recovers it: that is no `completed` success (exit 1)."""
    argv = ["simulate", "--controller", "stabilizing", "--duration", "10"]
    rc = main([*argv, "--theta-error", "0.05", "--speed-error", "-0.1", "--json"])
    data = json.loads(capsys.readouterr().out)
    assert data["status"] == "completed"
    assert data["verdict"] == "rolled_back" and data["rolled_one_way"] is False
    assert rc == 1


def test_the_readme_stabilized_run_is_held_and_says_so_in_its_file(tmp_path, capsys):
    out = tmp_path / "run"
    argv = ["simulate", "--controller", "stabilizing", "--duration", "20", "--theta-error"]
    rc = main([*argv, "0.05", "--speed-error", "0.1", "--json", "--out", str(out)])
    data = json.loads(capsys.readouterr().out)
    assert rc == 0 and data["verdict"] == "held" and data["rolled_one_way"] is True
    meta = json.loads((out / "run.json").read_text())
    assert meta["metadata"]["verdict"]["verdict"] == "held"
    assert meta["summary"]["verdict"] == "held"
