"""Mirror images and boundaries: every rule with a sign or a bound, tried on both sides.

The butterfly frame is symmetric about the world's vertical axis (``delta(-phi) =
delta(phi)``), and gravity is vertical, so the mirror image ``x -> -x`` of a motion is a
motion: the state ``(theta, varphi, theta_dot, varphi_dot)`` goes to its negative, the
torque and the friction force change sign, the normal force stays. The sine VHC is odd
(``Theta(-varphi) = -Theta(varphi)``), so the mirror image of its counter-clockwise
orbit is its clockwise orbit, the one a negative launch speed starts. The transverse
coordinates go to ``(-y, -y_dot, I)``.

The verdict's rules are checked here with errors of both signs and errors exactly at
each tolerance; the clockwise motion of examples/recommended_defaults.toml goes through
plan, stabilize, simulate, export-controller, software in the loop and replay.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from test_verdict import LAUNCH, orbit_run

from butterfly_robot.config import HoldTolerance
from butterfly_robot.simulation import SimulationResult
from butterfly_robot.simulation.verdict import judge

MIRROR_LAUNCH = (LAUNCH[0], -LAUNCH[1])


def mirrored(run: SimulationResult) -> SimulationResult:
    """The mirror image of ``run``: state, torque and friction force negated."""
    from dataclasses import replace

    return replace(
        run,
        states=-run.states,
        u=-run.u,
        friction_force=-run.friction_force,
        vhc_error=-run.vhc_error,
    )


def y_dot_offset_run(reduced, offset: float) -> SimulationResult:
    """The orbit with ``theta_dot`` off by ``offset`` (rad/s): ``y_dot = offset`` plus
    the orbit's own quadrature residual, and theta, varphi on the orbit."""
    run = orbit_run(reduced)
    states = run.states.copy()
    states[:, 2] += offset
    return orbit_run(reduced, states=states)


def speed_scaled_run(reduced, factor: float) -> SimulationResult:
    """The orbit with ``varphi_dot`` scaled by ``factor``: ``I = (factor^2 - 1) Y*``,
    negative for ``factor < 1`` (a ball too slow)."""
    run = orbit_run(reduced)
    states = run.states.copy()
    states[:, 3] *= factor
    return orbit_run(reduced, states=states)


def independent_errors(reduced, run: SimulationResult, launch) -> tuple[float, float, float]:
    """Largest ``|y|, |y_dot|, |I|`` over the last period, from the closed forms of the sine
    VHC (``Theta = varphi - c sin 2 varphi``) and the orbit's ``varphi_dot^2`` at the
    samples of the run itself (the nominal orbit's samples, tiled)."""
    c = reduced.vhc.c
    s = run.states
    period = reduced.period
    direction = math.copysign(1.0, launch[1])
    w = (s[:, 1] - s[-1, 1]) * direction >= -period
    theta, varphi, theta_dot, varphi_dot = s[w].T
    y = theta - (varphi - c * np.sin(2 * varphi))
    y_dot = theta_dot - (1 - 2 * c * np.cos(2 * varphi)) * varphi_dot
    nominal = orbit_run(reduced).states[w, 3] * direction
    big_i = varphi_dot**2 - nominal**2
    return float(np.max(np.abs(y))), float(np.max(np.abs(y_dot))), float(np.max(np.abs(big_i)))


# -- the verdict ----------------------------------------------------------------------


def test_a_standing_error_below_the_orbit_is_not_held(reduced):
    """y = -0.03 rad throughout (the ball's frame lags the constraint): as far from the
    orbit as +0.03 rad, so not held at the 0.01 rad tolerance, with the same |y|."""
    below = judge(orbit_run(reduced, theta_offset=-0.03), reduced, LAUNCH)
    above = judge(orbit_run(reduced, theta_offset=+0.03), reduced, LAUNCH)
    assert below.verdict == above.verdict == "completed_not_held"
    assert below.last_period_max[0] == pytest.approx(0.03, rel=1e-4)
    assert "|y| = 0.03 > 0.01" in below.reason


@pytest.mark.parametrize("sign", [-1.0, 1.0])
def test_a_y_dot_error_of_either_sign_is_not_held(reduced, sign):
    v = judge(y_dot_offset_run(reduced, sign * 0.3), reduced, LAUNCH)
    assert v.verdict == "completed_not_held"
    assert v.last_period_max[1] == pytest.approx(0.3, rel=1e-4)
    assert "|y_dot| = 0.3 > 0.1" in v.reason


@pytest.mark.parametrize("factor", [0.9, 1.1])
def test_a_ball_too_slow_or_too_fast_is_not_held(reduced, factor):
    """``I = (f^2 - 1) Y*`` is negative for a ball 10 % too slow and positive for one
    10 % too fast; either way its largest |I| is ``|f^2 - 1|`` times the orbit's largest
    ``varphi_dot^2`` (4.3^2 at the launch), above the 2 % tolerance."""
    v = judge(speed_scaled_run(reduced, factor), reduced, LAUNCH)
    assert v.verdict == "completed_not_held"
    assert v.last_period_max[2] == pytest.approx(abs(factor**2 - 1) * 4.3**2, rel=1e-4)


@pytest.mark.parametrize(
    "run_of",
    [
        lambda r: orbit_run(r, theta_offset=-0.004),
        lambda r: y_dot_offset_run(r, -0.04),
        lambda r: speed_scaled_run(r, 0.995),
    ],
    ids=["y", "y_dot", "I"],
)
def test_the_judged_errors_are_the_largest_absolute_values(reduced, run_of):
    """The verdict's ``last_period_max`` equals the largest |y|, |y_dot|, |I| computed
    from the closed forms of the sine VHC, for errors below the orbit (negative)."""
    run = run_of(reduced)
    v = judge(run, reduced, LAUNCH)
    expected = independent_errors(reduced, run, LAUNCH)
    # The quadrature of the tiled nominal orbit and the closed forms agree to ~1e-7.
    np.testing.assert_allclose(v.last_period_max, expected, rtol=1e-6, atol=1e-6)


@pytest.mark.parametrize(
    ("index", "run_of", "field"),
    [
        (0, lambda r: orbit_run(r, theta_offset=-0.004), "y"),
        (0, lambda r: orbit_run(r, theta_offset=+0.004), "y"),
        (1, lambda r: y_dot_offset_run(r, -0.04), "y_dot"),
        (1, lambda r: y_dot_offset_run(r, +0.04), "y_dot"),
    ],
    ids=["y-", "y+", "y_dot-", "y_dot+"],
)
def test_an_error_exactly_at_its_tolerance_is_held(reduced, index, run_of, field):
    """The tolerances are inclusive: an error equal to its tolerance is held, and the
    next float below the error as tolerance is not."""
    run = run_of(reduced)
    worst = judge(run, reduced, LAUNCH).last_period_max[index]
    # The judged value is the independent |error| (so the tolerance is set at a real one).
    assert worst == pytest.approx(independent_errors(reduced, run, LAUNCH)[index], rel=1e-4)
    at = judge(run, reduced, LAUNCH, HoldTolerance(**{field: worst}))
    assert at.verdict == "held", at.reason
    below = judge(run, reduced, LAUNCH, HoldTolerance(**{field: math.nextafter(worst, 0.0)}))
    assert below.verdict == "completed_not_held"


@pytest.mark.parametrize("factor", [0.995, 1.005])
def test_an_i_error_exactly_at_its_tolerance_is_held(reduced, factor):
    """The |I| tolerance is ``i_fraction`` times the orbit's largest ``varphi_dot^2``
    (``M``, read as the limit at ``i_fraction = 1``): the fraction whose product with
    ``M`` is exactly the run's largest |I| holds it; a smaller product does not. (Not
    every float is such a product: the speed factor is nudged by 1e-12 until it is.)"""
    for k in range(50):
        run = speed_scaled_run(reduced, factor * (1 + 1e-12 * k))
        m = judge(run, reduced, LAUNCH, HoldTolerance(i_fraction=1.0)).limits[2]
        worst = judge(run, reduced, LAUNCH).last_period_max[2]
        f = worst / m
        while f * m > worst:
            f = math.nextafter(f, 0.0)
        while f * m < worst:
            f = math.nextafter(f, 1.0)
        if f * m == worst:
            break
    assert f * m == worst
    assert worst == pytest.approx(abs(factor**2 - 1) * 4.3**2, rel=1e-4)
    at = judge(run, reduced, LAUNCH, HoldTolerance(i_fraction=f))
    assert at.limits[2] == worst and at.verdict == "held", at.reason
    below = judge(run, reduced, LAUNCH, HoldTolerance(i_fraction=math.nextafter(f, 0.0)))
    assert below.limits[2] < worst and below.verdict == "completed_not_held"


def test_saturation_exactly_at_its_fraction_is_not_saturated(reduced):
    """``|u|`` on the limit, on either side, for exactly ``saturation_fraction`` of the
    samples is allowed; one sample more is not."""
    run = orbit_run(reduced)
    n = run.u.size
    u = np.array(run.u) * 0.01
    k = 10
    u[:k] = 0.1  # on the limit, positive
    u[k : 2 * k] = -0.1  # and negative
    from dataclasses import replace

    run = replace(run, u=u)
    fraction = 2 * k / n
    v = judge(run, reduced, LAUNCH, HoldTolerance(saturation_fraction=fraction), torque_limit=0.1)
    assert v.saturated_fraction == fraction and v.verdict == "held", v.reason
    u = np.array(u)
    u[2 * k] = -0.1
    over = judge(
        replace(run, u=u),
        reduced,
        LAUNCH,
        HoldTolerance(saturation_fraction=fraction),
        torque_limit=0.1,
    )
    assert over.verdict == "torque_saturated"


def test_the_clockwise_orbit_is_held_like_its_mirror_image(reduced):
    """The mirror image of the counter-clockwise orbit, judged for a launch at -4.3 rad/s,
    is held with the same errors and limits, and the mirror image of a standing error of
    either sign is not held."""
    ccw = judge(orbit_run(reduced), reduced, LAUNCH)
    cw = judge(mirrored(orbit_run(reduced)), reduced, MIRROR_LAUNCH)
    assert cw.verdict == "held" and cw.rolled_one_way
    assert cw.limits == ccw.limits
    # |y|, |y_dot| are rounding (1e-15); |I| is the orbit quadrature's residual (1e-10),
    # read at -varphi on one side and +varphi on the other.
    np.testing.assert_allclose(cw.last_period_max, ccw.last_period_max, rtol=0, atol=1e-9)
    for offset in (-0.03, 0.03):
        v = judge(mirrored(orbit_run(reduced, theta_offset=offset)), reduced, MIRROR_LAUNCH)
        assert v.verdict == "completed_not_held"
        assert v.last_period_max[0] == pytest.approx(0.03, rel=1e-4)


def test_a_clockwise_ball_that_turns_counter_clockwise_rolled_back(reduced):
    run = mirrored(orbit_run(reduced))
    states = np.array(run.states)
    states[50, 3] = +0.1
    from dataclasses import replace

    v = judge(replace(run, states=states), reduced, MIRROR_LAUNCH)
    assert v.verdict == "rolled_back" and not v.rolled_one_way
    # And a clockwise run judged as if launched counter-clockwise rolled the wrong way.
    assert judge(run, reduced, LAUNCH).verdict == "rolled_back"


# -- the clockwise motion through the pipeline ------------------------------------------
#
# What equality holds, and how exactly. In exact arithmetic the clockwise run is the
# mirror image of the counter-clockwise one. In floating point the two are computed
# separately: the clockwise orbit, its Riccati solution and its phase tables come from
# their own integrations (rtol 1e-13 for the orbit, the Riccati's own residual ~1e-12),
# and the tables are read at -varphi, at other nodes. So the designs agree to ~1e-12
# (relative), not to the bit, and that is what the mirror tests hold them to:
# - the plan and the design: extremes, forces, multipliers, gains to 1e-9 relative;
# - the ideal continuous loop (integrator rtol 1e-10): state and torque to 1e-8 over 5 s;
# - the realistic loop without camera noise: 1e-8 rad over its first second. That loop
#   amplifies a last-digit difference (docs/stabilization.md, examples/
#   loop_sensitivity.py): the mirror images measured 1e-13 rad apart at 0.25 s, 1e-10
#   at 1 s, 3e-7 at 2 s and 0.1 rad at 4 s, so longer runs agree only in distribution;
# - with camera noise, run for run not even that: a seed draws the same noise (nx, ny)
#   for both directions, where the mirror image of a frame needs (-nx, ny). The noisy
#   clockwise study is held to the verdicts of its own rules (no run rolled back, no
#   fault latched), and the exported C to the package's loop exactly (the same
#   arithmetic), as for the counter-clockwise motion.

from pathlib import Path  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "examples" / "recommended_defaults.toml"
#: The relative agreement of two separately computed designs (orbit quadrature rtol
#: 1e-13, Riccati residual 1e-12, amplified by the gains' condition): 1e-9.
DESIGN_RTOL = 1e-9


@pytest.fixture(scope="module")
def both():
    """The counter-clockwise motion of examples/recommended_defaults.toml and its
    clockwise mirror image (the launch speed negated), each with its continuous design."""
    from butterfly_robot.config import RobotConfig, load_config
    from butterfly_robot.control import stabilizer_from_config

    ccw = load_config(CONFIG)
    data = ccw.to_dict()
    data["launch"]["varphi_dot"] = -data["launch"]["varphi_dot"]
    cw = RobotConfig.from_dict(data)
    assert cw.launch.varphi_dot < 0
    return {
        "ccw": (ccw, stabilizer_from_config(ccw)),
        "cw": (cw, stabilizer_from_config(cw)),
    }


@pytest.fixture(scope="module")
def both_sampled(both):
    """The same two motions with the gains designed for the torque held at 1 kHz."""
    from butterfly_robot.control import stabilizer_from_config

    return {
        k: (cfg, stabilizer_from_config(cfg, control_rate=1000.0)) for k, (cfg, _) in both.items()
    }


def test_the_clockwise_plan_is_the_mirror_image(both):
    """`plan`: the same period, torque peak, normal force and friction need; the speed
    range negated and swapped; rolls one way and stays on the frame."""
    from butterfly_robot.planning import plan

    a = plan(both["ccw"][0]).orbit.summary()
    b = plan(both["cw"][0]).orbit.summary()
    assert b["stays_on_frame"] and a["stays_on_frame"]
    for key in (
        "period_s",
        "normal_force_min_N",
        "friction_coefficient_required",
        "torque_peak_Nm",
    ):
        assert b[key] == pytest.approx(a[key], rel=DESIGN_RTOL), key
    for lo, hi in (
        ("varphi_dot_min_rad_s", "varphi_dot_max_rad_s"),
        ("theta_dot_min_rad_s", "theta_dot_max_rad_s"),
    ):
        assert b[lo] == pytest.approx(-a[hi], rel=DESIGN_RTOL), lo
        assert b[hi] == pytest.approx(-a[lo], rel=DESIGN_RTOL), hi
    assert b["varphi_dot_max_rad_s"] < 0


def test_the_clockwise_design_is_the_mirror_image(both):
    """`stabilize`: the same Floquet multipliers; the gains on (y, y_dot) the same and the
    gain on I negated at mirrored phases (u -> -u, y -> -y, y_dot -> -y_dot, I -> I)."""
    (_, sa), (_, sb) = both["ccw"], both["cw"]
    ma = np.sort_complex(np.asarray(sa.design.floquet, dtype=complex))
    mb = np.sort_complex(np.asarray(sb.design.floquet, dtype=complex))
    np.testing.assert_allclose(mb, ma, rtol=0, atol=DESIGN_RTOL)
    assert sb.design.stable and max(abs(mb)) < 1
    da, db = sa.design.summary(), sb.design.summary()
    np.testing.assert_allclose(db["gain_min"][:2], da["gain_min"][:2], rtol=DESIGN_RTOL)
    np.testing.assert_allclose(db["gain_max"][:2], da["gain_max"][:2], rtol=DESIGN_RTOL)
    assert db["gain_min"][2] == pytest.approx(-da["gain_max"][2], rel=DESIGN_RTOL)
    assert db["gain_max"][2] == pytest.approx(-da["gain_min"][2], rel=DESIGN_RTOL)


def test_the_clockwise_ideal_loop_is_the_mirror_image(both):
    """`simulate --controller stabilizing`, from a start 0.02 rad off and 5 % fast and its
    mirror image: states and torque negated, the normal force equal, the friction force
    negated, both held with the same errors, to the integrator's tolerance."""
    from butterfly_robot.simulation import on_constraint, simulate
    from butterfly_robot.simulation.simulator import SimulationOptions

    runs, verdicts = [], []
    for key, sign in (("ccw", 1.0), ("cw", -1.0)):
        cfg, stab = both[key]
        x0 = on_constraint(stab.reduced, cfg.launch.varphi, cfg.launch.varphi_dot)
        x0[0] += sign * 0.02
        x0[3] *= 1.05
        opts = SimulationOptions(duration=5.0, rtol=1e-10, compiled=True)
        run = simulate(stab.robot, stab.controller, x0, opts, reduced=stab.reduced)
        runs.append(run)
        launch = (cfg.launch.varphi, cfg.launch.varphi_dot)
        verdicts.append(judge(run, stab.reduced, launch, cfg.hold))
    a, b = runs
    assert a.status == b.status == "completed"
    np.testing.assert_array_equal(a.t, b.t)
    np.testing.assert_allclose(b.states, -a.states, rtol=0, atol=1e-8)
    np.testing.assert_allclose(b.u, -a.u, rtol=0, atol=1e-10)
    np.testing.assert_allclose(b.normal_force, a.normal_force, rtol=0, atol=1e-10)
    np.testing.assert_allclose(b.friction_force, -a.friction_force, rtol=0, atol=1e-10)
    va, vb = verdicts
    assert va.verdict == vb.verdict == "held" and vb.rolled_one_way
    assert vb.limits == va.limits
    np.testing.assert_allclose(vb.last_period_max, va.last_period_max, rtol=0, atol=1e-8)


def test_the_clockwise_realistic_loop_is_the_mirror_image_without_noise(both_sampled):
    """The realistic loop (camera with latency, encoder, observer with the disturbance
    torque, axle friction, torque limit, +5 % mismatch) with the camera noise off, for
    its first second: states negated and torque negated to 1e-8 (see the block above for
    why only the first second)."""
    from butterfly_robot.simulation import on_constraint
    from butterfly_robot.simulation.closed_loop import loop_options, simulate_closed_loop

    runs = []
    for key, sign in (("ccw", 1.0), ("cw", -1.0)):
        cfg, stab = both_sampled[key]
        x0 = on_constraint(stab.reduced, cfg.launch.varphi, cfg.launch.varphi_dot)
        x0[0] += sign * 0.02
        opts = loop_options(cfg.loop, realistic=True, duration=1.0, mu=0.6, camera_noise=0.0)
        runs.append(simulate_closed_loop(stab.robot, stab.controller, x0, opts))
    a, b = runs
    assert a.status == b.status == "completed"
    assert b.metadata["rolled_one_way"] and a.metadata["rolled_one_way"]
    np.testing.assert_allclose(b.states, -a.states, rtol=0, atol=1e-8)
    np.testing.assert_allclose(b.u, -a.u, rtol=0, atol=1e-8)
    # Not trivially: the loop works (a torque of tens of mN m).
    assert np.max(np.abs(a.u)) > 0.01


def test_the_clockwise_study_gives_the_mirror_statistics(both):
    """`robustness --loop continuous` with launch-speed errors: run i of the clockwise
    study is the mirror image of run i of the counter-clockwise one (the same draws, no
    angle error, whose sign would not mirror), so the same verdicts, the same
    last-period maxima and mirrored final errors."""
    from concurrent.futures import ThreadPoolExecutor

    from butterfly_robot.studies.robustness import RobustnessSpec, run_robustness

    spec = RobustnessSpec(
        runs=6,
        seed=3,
        duration=4.0,
        theta_error=0.0,
        speed_error=0.1,
        mismatch=0.0,
        loop="continuous",
    )
    studies = []
    for key in ("ccw", "cw"):
        # In this process: the design of the fixture is found in the memo.
        with ThreadPoolExecutor(1) as pool:
            studies.append(run_robustness(both[key][0], spec, executor=pool))
    a, b = studies
    assert [r.verdict for r in b.runs] == [r.verdict for r in a.runs]
    assert b.verdicts() == a.verdicts() and a.verdicts().get("held", 0) >= 1
    for ra, rb in zip(a.runs, b.runs, strict=True):
        assert rb.rolled_one_way == ra.rolled_one_way
        np.testing.assert_allclose(rb.last_period_max, ra.last_period_max, rtol=0, atol=1e-8)
        y, y_dot, big_i = ra.transverse_error_final
        np.testing.assert_allclose(
            rb.transverse_error_final, (-y, -y_dot, big_i), rtol=0, atol=1e-8
        )


def test_the_clockwise_export_runs_in_the_loop_and_replays_without_a_fault(both_sampled, tmp_path):
    """`export-controller`, `simulate --exported` and `replay` on the clockwise motion,
    with camera noise: the exported C answers the package's loop to the bit, latches no
    fault (rolled_back above all: its check must use the orbit's direction), the run
    rolls one way, and the replay of its log gives the logged torques exactly."""
    from butterfly_robot.compiled import compiler
    from butterfly_robot.deploy import ExportedController, sources_from_config
    from butterfly_robot.deploy.replay import replay
    from butterfly_robot.simulation import on_constraint
    from butterfly_robot.simulation.closed_loop import loop_options, simulate_closed_loop

    if compiler() is None:
        pytest.skip("needs a C compiler")
    cfg, stab = both_sampled["cw"]
    folder = tmp_path / "ctrl"
    folder.mkdir()
    sources_from_config(cfg, stabilizer=stab).write(folder)
    x0 = on_constraint(stab.reduced, cfg.launch.varphi, cfg.launch.varphi_dot)
    opts = loop_options(cfg.loop, realistic=True, duration=2.0, mu=0.6, record_measurements=True)
    c = simulate_closed_loop(
        stab.robot, stab.controller, x0, opts, exported=ExportedController(folder)
    )
    py = simulate_closed_loop(stab.robot, stab.controller, x0, opts)
    assert c.status == py.status == "completed"
    assert c.metadata["rolled_one_way"] and np.all(c.states[:, 3] < 0)
    np.testing.assert_array_equal(c.u, py.u)
    assert np.max(np.abs(c.u)) > 1e-2
    # Only the first frame, older than the filter's first step (as counter-clockwise).
    assert c.metadata["exported_controller"]["status_seen"] == ["camera_rejected"]
    rep = replay(c.measurements, cfg, exported=folder, stabilizer=stab).summary()
    assert rep["max_abs_torque_python_minus_logged_Nm"] == 0.0
    assert rep["max_abs_torque_c_minus_logged_Nm"] == 0.0
    assert rep["first_fault_at_s"] is None and rep["status_seen"] == ["camera_rejected"]
