"""Robust motion design: a VHC and launch that keep their margins on every plant."""

from __future__ import annotations

import numpy as np
import pytest

from butterfly_robot import RobotConfig
from butterfly_robot.model import Robot
from butterfly_robot.model.parameters import INERTIA_SLACK, thin_shell_inertia
from butterfly_robot.planning import ReducedDynamics
from butterfly_robot.planning.design import DesignConstraints, design_vhc, evaluate_design
from butterfly_robot.planning.robust import MismatchSet, plant_margins, worst_case
from butterfly_robot.planning.vhc import SineVHC


def test_fast_plant_margins_agree_with_the_integrated_orbit() -> None:
    """Two routes to the same orbit: trapezoidal quadrature of the integral of motion
    against the ODE integration of the reduced dynamics."""
    robot = Robot(RobotConfig().params)
    rd = ReducedDynamics(robot.dynamics, SineVHC(0.3))
    exact = evaluate_design(rd, 7.5, points=4001)[0]
    fast = plant_margins(rd, [7.5])[0]
    for key in ("min_launch_speed", "friction", "torque", "normal_force_min", "period"):
        assert fast[key] == pytest.approx(exact[key], rel=2e-3), key
    assert fast["speed_min"] == pytest.approx(exact["speed_min"], rel=1e-2)


def test_launch_below_the_minimal_speed_has_no_orbit() -> None:
    rd = ReducedDynamics(Robot(RobotConfig().params).dynamics, SineVHC(0.3))
    slow, fast = plant_margins(rd, [7.0, 7.5])
    assert "friction" not in slow and "friction" in fast
    assert slow["min_launch_speed"] == pytest.approx(7.2975, abs=2e-3)  # feasibility report


def test_mismatch_set_has_the_nominal_plant_the_corners_and_physical_balls() -> None:
    params = RobotConfig().params
    ms = MismatchSet(samples=3)
    plants = ms.plants(params)
    assert len(plants) == 1 + 16 + 3
    assert plants[0] == params
    for p in plants:
        shell = thin_shell_inertia(p.ball.mass, p.ball.radius)
        assert p.ball.inertia <= shell * (1 + INERTIA_SLACK) * (1 + 1e-12)
    masses = {round(p.ball.mass / params.ball.mass, 12) for p in plants[1:17]}
    assert masses == {0.95, 1.05}
    # A zero side collapses the corners onto fewer plants, each kept once.
    assert len(MismatchSet(0.05, 0.0, 0.0, 0.0, samples=0).plants(params)) == 3


def test_worst_case_is_no_better_than_any_plant() -> None:
    robot = Robot(RobotConfig().params)
    ms = MismatchSet(0.05, 0.05, 0.0, 0.0, samples=0)
    metrics = [
        plant_margins(ReducedDynamics(Robot(p).dynamics, SineVHC(0.3)), [8.0])[0]
        for p in ms.plants(robot.params)
    ]
    w = worst_case(metrics)
    assert w["friction"] == max(m["friction"] for m in metrics)
    assert w["speed_min"] == min(m["speed_min"] for m in metrics)
    assert w["period"] == metrics[0]["period"]
    # One plant without an orbit: the set has none.
    assert "friction" not in worst_case([*metrics, {"alpha_min": 1.0, "min_launch_speed": 9.0}])


@pytest.mark.slow
def test_robust_design_keeps_the_margins_on_every_plant() -> None:
    """The robust optimum, checked plant by plant on the integrated orbit (the other
    route), keeps every margin; the optimum for the nominal plant alone (the same
    route with a one-plant set) does not on every plant."""
    robot = Robot(RobotConfig().params)
    cons = DesignConstraints(mu_max=0.5, torque_limit=0.05, speed_margin=1.0)
    ms = MismatchSet(0.05, 0.05, 0.05, 0.0, samples=0)
    res = design_vhc(robot.dynamics, "sine", "torque", cons, robust=ms)
    assert res.success and res.converged, res.message
    alone = MismatchSet(0.0, 0.0, 0.0, 0.0, samples=0)
    nominal = design_vhc(robot.dynamics, "sine", "torque", cons, robust=alone)
    assert nominal.success

    def worst(result):  # type: ignore[no-untyped-def]
        out = []
        for p in ms.plants(robot.params):
            rd = ReducedDynamics(Robot(p).dynamics, result.vhc)
            m = evaluate_design(rd, result.launch_speed, points=4001)[0]
            out.append(m)
        return out

    for m in worst(res):
        assert m["friction"] <= 0.5 * (1 + 2e-3)
        assert m["torque"] <= 0.05 * (1 + 2e-3)
        assert m["speed_min"] >= 1.0 * (1 - 1e-2)
        assert m["normal_force_min"] > 0
    violated = [
        m
        for m in worst(nominal)
        if "friction" not in m
        or m["friction"] > 0.5
        or m["torque"] > 0.05
        or m["speed_min"] < 1.0
        or m["normal_force_min"] <= 0
    ]
    assert violated
    assert np.isfinite(res.value)


@pytest.mark.parametrize(
    ("flag", "value"),
    [
        ("--mismatch-set", "-1"),
        ("--launch-error", "0.9"),
        ("--robust-samples", "-2"),
        ("--torque-fraction", "0"),
    ],
)
def test_design_vhc_robust_refuses_bad_flags_by_name(flag, value, capsys) -> None:
    from butterfly_robot.cli.main import main

    assert main(["design-vhc", "--robust", flag, value]) == 2
    assert flag in capsys.readouterr().err


@pytest.mark.parametrize("name", ["recommended_defaults", "second_robot_recommended"])
def test_recommended_motions_are_within_the_hardware_on_the_nominal_plant(name) -> None:
    """The robust designs shipped as examples: their nominal orbit rolls one way, stays
    on the frame and keeps the [hardware] margins (the design kept them on every plant)."""
    from pathlib import Path

    from butterfly_robot import load_config
    from butterfly_robot.planning import plan

    cfg = load_config(Path(__file__).parents[1] / "examples" / f"{name}.toml")
    result = plan(cfg)
    assert result.within_hardware, result.to_dict()
    summary = result.to_dict()
    assert summary["stays_on_frame"] and summary["rolls_one_way"]
    assert summary["friction_coefficient_required"] <= 0.5


def test_hold_gap_closed_forms() -> None:
    from butterfly_robot.planning.robust import hold_gap

    v = np.linspace(0.0, np.pi, 201)
    y0 = 50 + 10 * np.cos(2 * v)
    h = np.exp(0.1 * np.sin(2 * v))
    nominal = (v, y0, np.ones_like(v))
    # Another orbit of the same plant (a level shift along its own H) is no gap at all.
    assert hold_gap(nominal, (v, y0 + 3.0 * h, h)) == pytest.approx(0.0, abs=1e-9)
    # With H = 1 an offset a cos(4 varphi) + c leaves |a| (the level takes c).
    assert hold_gap(nominal, (v, y0 + 0.7 * np.cos(4 * v) + 2.0, np.ones_like(v))) == (
        pytest.approx(0.7, rel=1e-9)
    )


def test_hold_gap_agrees_with_the_nearest_orbit_of_the_controller() -> None:
    """Two routes to how far a ball 5 % off is from the planned orbit: the design's
    trapezoidal quadrature (plant_orbit, hold_gap) and the integral of motion that the
    controller's target uses (control.radius.nearest_orbit_offset)."""
    from butterfly_robot.control.radius import nearest_orbit_offset
    from butterfly_robot.planning.robust import hold_gap, plant_orbit

    params = RobotConfig().params
    vhc, launch = SineVHC(0.2908), 8.077
    rd = ReducedDynamics(Robot(params).dynamics, vhc)
    nominal = plant_orbit(rd, launch)
    grid = np.linspace(0.0, rd.period, 1025)
    for eps in (-0.05, 0.05):
        ball = ReducedDynamics(Robot(params.perturbed(ball_radius=eps)).dynamics, vhc)
        fast = hold_gap(nominal, plant_orbit(ball, launch))
        exact = np.abs(nearest_orbit_offset(rd, 0.0, launch, grid, eps)).max()
        assert fast == pytest.approx(exact, rel=2e-2), eps


def test_hold_objective_needs_a_mismatch_set_and_worst_case_survives_singular_plants() -> None:
    robot = Robot(RobotConfig().params)
    with pytest.raises(ValueError, match="robust"):
        design_vhc(robot.dynamics, "sine", "hold")
    # Plants on which the VHC is singular have only alpha_min.
    assert worst_case([{"alpha_min": -1.0}, {"alpha_min": -2.0}]) == {"alpha_min": -2.0}


@pytest.mark.slow
@pytest.mark.parametrize("name", [None, "second_robot.toml", "flat_frame.toml"])
def test_recommended_motion_is_held_in_realistic_runs(name) -> None:
    """The motion reproduce recommends (the robust design for the hold objective, the
    radius state, the friction window, the bounded feedback on a ball too fast) on the
    default robot, the second real robot and the default ball on a flatter frame: 40 of
    the README's realistic runs, of which at least 38 are held (measured over 1200 runs:
    99.7 %, 99.9 % and 99.4 %; README)."""
    from pathlib import Path

    from butterfly_robot.config import load_config
    from butterfly_robot.studies.recommend import recommend_motion
    from butterfly_robot.studies.robustness import RobustnessSpec, run_robustness

    examples = Path(__file__).resolve().parents[1] / "examples"
    cfg = RobotConfig() if name is None else load_config(examples / name)
    rec = recommend_motion(cfg, parallel=True)
    assert rec.found, rec.design.message
    assert rec.design.objective == "hold" and rec.config.loop["observer_radius_std"] == 0.05
    spec = RobustnessSpec(runs=40, seed=11, theta_error=0.05, speed_error=0.1)
    res = run_robustness(rec.config, spec)
    assert res.verdicts().get("held", 0) >= 38, res.verdicts()
