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


# -- what each rule rests on (docs/testing.md: the mutants these tests kill) -----------


def _offset_where(run: SimulationResult, mask, offset: float) -> SimulationResult:
    """``run`` with ``theta`` off by ``offset`` (rad) at the samples of ``mask``."""
    from dataclasses import replace

    states = run.states.copy()
    states[mask, 0] += offset
    return replace(run, states=states)


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_only_the_last_period_in_phase_is_judged(reduced, sign):
    """Three periods of the orbit (and their mirror image, a clockwise run): a 0.03 rad
    error that ends before the last period in phase is forgotten, one in the first tenth
    of the last period is not."""
    from test_mirror import MIRROR_LAUNCH, mirrored

    base = orbit_run(reduced, periods=3)
    launch = LAUNCH if sign > 0 else MIRROR_LAUNCH
    period = reduced.period
    # Phase before the end (in periods), counted in the direction of motion.
    before_end = (base.states[-1, 1] - base.states[:, 1]) / period
    early = _offset_where(base, before_end > 1.05, 0.03)
    late = _offset_where(base, (before_end > 0.9) & (before_end < 0.99), 0.03)
    if sign < 0:
        early, late = mirrored(early), mirrored(late)
    v_early = judge(early, reduced, launch)
    assert v_early.verdict == "held", v_early.reason
    assert max(v_early.last_period_max) < 1e-5
    v_late = judge(late, reduced, launch)
    assert v_late.verdict == "completed_not_held"
    assert v_late.last_period_max[0] == pytest.approx(0.03, rel=1e-6)
    assert "over the last period" in v_late.reason


def test_a_run_shorter_than_a_period_is_judged_whole_and_says_so(reduced):
    run = orbit_run(reduced, periods=1, theta_offset=0.03)
    half = run.t.size // 2
    short = SimulationResult(
        **{
            name: getattr(run, name)[:half]
            for name in (
                "t",
                "states",
                "u",
                "normal_force",
                "friction_force",
                "energy",
                "vhc_error",
                "iom_error",
            )
        },
        status="completed",
        message="ran",
    )
    v = judge(short, reduced, LAUNCH)
    assert v.verdict == "completed_not_held"
    assert "over the whole run (shorter than one period)" in v.reason
    long = judge(orbit_run(reduced, periods=2, theta_offset=0.03), reduced, LAUNCH)
    assert "over the last period" in long.reason and "whole run" not in long.reason


def test_a_run_without_a_finite_state_failed_and_reports_no_error(reduced):
    run = orbit_run(reduced)
    v = judge(orbit_run(reduced, states=np.full_like(run.states, np.nan)), reduced, LAUNCH)
    assert v.verdict == "failed" and v.reason == "ran"
    assert len(v.last_period_max) == 3 and all(np.isnan(v.last_period_max))
    d = v.to_dict()
    assert set(d["last_period_max_abs"]) == {"y_rad", "y_dot_rad_s", "I_rad2_s2"}


@pytest.mark.parametrize(
    ("status", "verdict"),
    [("singular", "failed"), ("failed", "failed"), ("contact_lost", "contact_lost")],
)
def test_an_early_end_keeps_the_runs_own_message(reduced, status, verdict):
    v = judge(orbit_run(reduced, status=status, message="the run's words"), reduced, LAUNCH)
    assert v.verdict == verdict and v.reason == "the run's words"


def test_a_ball_that_stops_at_a_sample_or_between_samples_rolled_back(reduced):
    """``varphi_dot`` exactly 0 at one sample is a stop; a reversal the continuous loop
    saw between two samples (``rolled_one_way`` False in the run's metadata) counts like
    one in the samples; the metadata's True changes nothing."""
    run = orbit_run(reduced)
    states = run.states.copy()
    states[50, 3] = 0.0
    stopped = judge(orbit_run(reduced, states=states), reduced, LAUNCH)
    assert stopped.verdict == "rolled_back" and not stopped.rolled_one_way
    assert "varphi_dot changed sign: the ball stopped or rolled back" in stopped.reason
    between = judge(orbit_run(reduced, metadata={"rolled_one_way": False}), reduced, LAUNCH)
    assert between.verdict == "rolled_back" and between.rolled_one_way is False
    fine = judge(orbit_run(reduced, metadata={"rolled_one_way": True}), reduced, LAUNCH)
    assert fine.verdict == "held" and fine.rolled_one_way
    assert "the transverse error stays within tolerance over the last period" in fine.reason


def test_an_ideal_loop_that_ended_on_the_torque_limit_says_why(reduced):
    """Status ``torque_limit`` (the ideal loop stopped at the limit) is saturated whatever
    the fraction, with the loop's own message; a fraction over the setting says it."""
    v = judge(orbit_run(reduced, status="torque_limit", message="hit the limit"), reduced, LAUNCH)
    assert v.verdict == "torque_saturated" and v.reason == "hit the limit"
    run = orbit_run(reduced)
    limit = 0.5 * float(np.max(np.abs(run.u)))
    frac = judge(run, reduced, LAUNCH, torque_limit=limit)
    assert frac.verdict == "torque_saturated"
    assert f"|u| sat on the torque limit for {frac.saturated_fraction:.1%} of the run" in (
        frac.reason
    )
    assert "(more than hold.saturation_fraction = 0.05)" in frac.reason


def test_an_i_error_is_named_in_the_reason(reduced):
    run = orbit_run(reduced)
    states = run.states.copy()
    states[:, 3] *= 1.05  # I = 0.1025 Y*, over 2 % of the largest Y*
    v = judge(orbit_run(reduced, states=states), reduced, LAUNCH)
    assert v.verdict == "completed_not_held"
    assert "|I| = " in v.reason and "|y| = " not in v.reason


@pytest.mark.parametrize("varphi0", [0.7, 2.5])
def test_the_i_tolerance_uses_the_orbits_largest_speed_wherever_the_launch_is(reduced, varphi0):
    """Launched at ``varphi0`` on the same orbit (the speed there from the orbit's own
    samples), the limit is still 2 % of the largest varphi_dot^2, 4.3^2 at varphi = pi,
    which the launch phase's own grid only approaches (to ~1e-5)."""
    orbit = nominal_orbit(reduced, *LAUNCH, points=4001)
    speed = float(np.interp(varphi0, orbit.varphi, orbit.varphi_dot))
    v = judge(orbit_run(reduced), reduced, (varphi0, speed))
    assert v.limits[2] == pytest.approx(0.02 * 4.3**2, rel=1e-4)


def test_without_ticks_the_verdict_is_not_per_tick(reduced):
    v = judge(orbit_run(reduced), reduced, LAUNCH)
    assert v.per_tick is False
    assert v.to_dict()["judged_per_tick"] is False


def test_the_verdict_goes_into_the_runs_metadata_under_its_names(reduced):
    """The names a run's JSON file carries the verdict under, each with the verdict's own
    value, and the run's other metadata kept (the caller's run unchanged)."""
    from butterfly_robot.simulation.verdict import with_verdict

    run = orbit_run(reduced, theta_offset=0.03, metadata={"kept": 1})
    limit = 0.5 * float(np.max(np.abs(run.u)))
    v = judge(run, reduced, LAUNCH, torque_limit=limit)
    out = with_verdict(run, v)
    assert out.metadata["kept"] == 1 and run.metadata == {"kept": 1}
    d = out.metadata["verdict"]
    assert d == {
        "verdict": v.verdict,
        "verdict_reason": v.reason,
        "rolled_one_way": True,
        "last_period_max_abs": {
            "y_rad": v.last_period_max[0],
            "y_dot_rad_s": v.last_period_max[1],
            "I_rad2_s2": v.last_period_max[2],
        },
        "hold_limits": {"y_rad": 0.01, "y_dot_rad_s": 0.1, "I_rad2_s2": v.limits[2]},
        "torque_saturated_fraction": v.saturated_fraction,
        "judged_per_tick": False,
    }
    assert v.verdict == "torque_saturated" and 0.05 < v.saturated_fraction < 1
    json.dumps(d)


def test_the_direction_is_the_sign_of_the_launch_speed_however_slow(reduced):
    """A ball that turns counter-clockwise at every sample did not roll back, whatever
    the launch speed it is judged against (here 0.5 rad/s, far below the run's)."""
    v = judge(orbit_run(reduced), reduced, (0.0, 0.5))
    assert v.rolled_one_way and v.verdict == "completed_not_held"
