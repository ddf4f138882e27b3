"""A design does not depend on the machine's rounding: the optimizer sees its metrics
rounded to ``METRIC_DIGITS`` digits, and the result is a point of the design grid
(``GRID_STEP_COEFFICIENT``, ``GRID_STEP_LAUNCH``) that no feasible neighbour improves.

A perturbation at the level of rounding (an input scaled by 1 +- 1e-15, as another CPU's
arithmetic would give) must give the same design to the bit."""

from __future__ import annotations

import dataclasses
from itertools import product

import numpy as np
import pytest

from butterfly_robot import Robot
from butterfly_robot.planning.design import (
    GRID_IMPROVEMENT,
    GRID_STEP_COEFFICIENT,
    GRID_STEP_LAUNCH,
    _Problem,
    design_vhc,
)


def _perturbed(robot: Robot, eps: float) -> Robot:
    p = robot.params
    ball = dataclasses.replace(p.ball, mass=p.ball.mass * (1 + eps))
    return Robot(dataclasses.replace(p, ball=ball, frame_inertia=p.frame_inertia * (1 - eps)))


def _on_grid(value: float, step: float) -> bool:
    k = value / step
    return abs(k - round(k)) < 1e-6


def _assert_grid_local_minimum(robot: Robot, res, objective: str, robust=None) -> None:
    """No feasible grid neighbour (diagonals included) is better by more than the
    refinement's margin: the property the refinement promises, checked on a fresh
    problem (its own cache)."""
    prob = _Problem(robot.dynamics, "sine", 2, objective, res.constraints, robust)
    z = np.array([res.vhc.c, res.launch_speed])
    v = prob.fun(z)
    assert prob.feasible(z)
    for dc, dv in product((-1, 0, 1), repeat=2):
        if dc == dv == 0:
            continue
        zn = z + np.array([dc * GRID_STEP_COEFFICIENT, dv * GRID_STEP_LAUNCH])
        if prob.feasible(zn):
            assert prob.fun(zn) >= v - GRID_IMPROVEMENT * abs(v) - 1e-12, (dc, dv)


@pytest.mark.slow  # two full plain designs: ~40 s
def test_plain_design_is_the_same_under_rounding_level_perturbations(robot):
    starts = [np.array([0.35])]
    base = design_vhc(robot.dynamics, "sine", "friction", starts=starts)
    assert base.success and base.converged, base.message
    assert "on the grid" in base.message
    assert _on_grid(base.vhc.c, GRID_STEP_COEFFICIENT)
    assert _on_grid(base.launch_speed, GRID_STEP_LAUNCH)
    for eps in (1e-15,):
        other = design_vhc(_perturbed(robot, eps).dynamics, "sine", "friction", starts=starts)
        assert other.vhc == base.vhc and other.launch_speed == base.launch_speed, eps
    _assert_grid_local_minimum(robot, base, "friction")


@pytest.mark.slow
def test_recommended_design_is_the_same_under_rounding_level_perturbations(robot):
    """The robust design with the ``hold`` objective, as ``reproduce`` recommends it
    (the mismatch set and torque fraction of ``RECOMMEND_DEFAULTS``)."""
    from butterfly_robot import load_config
    from butterfly_robot.studies.recommend import recommend_motion

    cfg = load_config(None)
    base = recommend_motion(cfg).design
    assert base.success and base.converged, base.message
    assert _on_grid(base.vhc.c, GRID_STEP_COEFFICIENT)
    assert _on_grid(base.launch_speed, GRID_STEP_LAUNCH)
    p = _perturbed(robot, 1e-15).params
    other = recommend_motion(dataclasses.replace(cfg, params=p)).design
    assert other.vhc == base.vhc and other.launch_speed == base.launch_speed
    _assert_grid_local_minimum(robot, base, "hold", base.robust)
