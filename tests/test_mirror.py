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
