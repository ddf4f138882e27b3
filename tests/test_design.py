"""VHC design: optimality, constraints at the optimum, infeasible requests."""

from __future__ import annotations

import json

import numpy as np
import pytest

from butterfly_robot import SineVHC, load_config
from butterfly_robot.cli.main import main
from butterfly_robot.planning import ReducedDynamics, nominal_orbit, sine_admissible_interval
from butterfly_robot.planning.design import (
    REPORT_POINTS,
    DesignConstraints,
    design_vhc,
    evaluate_design,
)


@pytest.fixture(scope="module")
def best_friction(robot):
    return design_vhc(robot.dynamics, "sine", "friction")


@pytest.mark.slow
def test_friction_optimum_is_admissible_and_beats_the_thesis(robot, best_friction):
    res = best_friction
    assert res.success, res.message
    c = res.vhc.c
    ((lo, hi),) = sine_admissible_interval(robot.dynamics, (0.0, 0.6), points=13).intervals
    assert lo <= c <= hi
    thesis = nominal_orbit(ReducedDynamics(robot.dynamics, SineVHC(0.49)), 0.0, 4.3)
    assert res.value <= thesis.friction_coefficient_required
    # The README's optimum (c = 0.4449, launch 4.989 rad/s, mu 0.137), reached on the
    # optimizer's tolerance: within 2e-3 in c, 2e-2 rad/s in launch (the optimum lies in a
    # flat valley), 1 % in mu.
    assert res.converged
    assert c == pytest.approx(0.4449, abs=2e-3)
    assert res.launch_speed == pytest.approx(4.989, abs=2e-2)
    assert res.value == pytest.approx(0.137, rel=1e-2)


@pytest.mark.slow
def test_friction_optimum_is_local(robot, best_friction):
    """Perturbing c by +-1e-3 (same launch) is worse or violates a constraint."""
    res = best_friction
    cons = res.constraints
    for dc in (-1e-3, 1e-3):
        rd = ReducedDynamics(robot.dynamics, SineVHC(res.vhc.c + dc))
        m, orbit = evaluate_design(rd, res.launch_speed, REPORT_POINTS)
        feasible = orbit is not None and m["pattern"] > 0 and m["speed_min"] >= cons.speed_margin
        if feasible:
            assert m["friction"] >= res.value - 1e-4


@pytest.mark.slow
def test_constraints_hold_on_a_fine_grid(robot, best_friction):
    res = best_friction
    rd = ReducedDynamics(robot.dynamics, res.vhc)
    orbit = nominal_orbit(rd, 0.0, res.launch_speed, points=4001)
    cons = res.constraints
    assert np.min(orbit.normal_force) >= cons.normal_force_margin - 1e-9
    assert np.max(np.abs(orbit.u)) <= cons.torque_limit + 1e-9
    assert np.min(orbit.varphi_dot) >= cons.speed_margin - 1e-3
    assert orbit.friction_coefficient_required == pytest.approx(res.value, rel=2e-2)


def test_infeasible_request_ends_with_a_message(robot):
    res = design_vhc(
        robot.dynamics,
        "sine",
        "friction",
        DesignConstraints(normal_force_margin=1.0),
        starts=[np.array([0.3])],
        max_evaluations=10,
    )
    assert not res.success
    assert "F_n >= margin" in res.message


@pytest.mark.slow
def test_design_cli_exports_a_config_that_plan_uses(tmp_path, capsys):
    out = tmp_path / "found.toml"
    rc = main(
        [
            "design-vhc",
            "--family",
            "sine",
            "--objective",
            "torque",
            "--json",
            "--export",
            str(out),
        ]
    )
    data = json.loads(capsys.readouterr().out)
    assert rc == 0 and data["success"] and data["converged"]
    # The README's least-torque design: c = 0.3398, launch 6.647 rad/s, 6.64 mN m.
    assert data["vhc"]["c"] == pytest.approx(0.3398, abs=2e-3)
    assert data["launch_speed_rad_s"] == pytest.approx(6.646, abs=2e-2)
    assert data["metrics"]["torque"] == pytest.approx(6.64e-3, rel=1e-2)
    cfg = load_config(out)
    assert cfg.vhc.c == pytest.approx(data["vhc"]["c"])
    assert main(["plan", "--config", str(out), "--json"]) == 0
    planned = json.loads(capsys.readouterr().out)
    assert planned["torque_peak_Nm"] == pytest.approx(data["metrics"]["torque"], rel=2e-2)


@pytest.mark.slow
def test_infeasible_cli_is_not_a_traceback(capsys):
    rc = main(["design-vhc", "--normal-force-margin", "1.0"])
    captured = capsys.readouterr()
    assert rc == 1
    assert "no feasible design found" in captured.out
    assert "Traceback" not in captured.err


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        (
            {"weights": (-1.0, 1.0, 1.0)},
            r"`weights\[0\]` \(--weights\) must be a finite number >= 0",
        ),
        ({"weights": (float("nan"), 1.0, 1.0)}, r"`weights\[0\]`"),
        ({"weights": (0.0, 0.0, 0.0)}, r"must not all be 0"),
        ({"mu_max": -0.1}, r"`mu_max` \(--mu-max\) must be a finite number > 0"),
        ({"torque_limit": float("nan")}, r"`torque_limit` \(--torque-limit\)"),
        ({"period_min": 3.0, "period_max": 2.0}, r"`period_min` = 3 s must be below"),
        ({"speed_margin": -1.0}, r"`speed_margin` \(--speed-margin\)"),
    ],
)
def test_bad_constraints_are_refused_not_reported_infeasible(kwargs, message):
    with pytest.raises(ValueError, match=message):
        DesignConstraints(**kwargs)


def test_a_zero_evaluation_budget_is_refused(robot, capsys):
    with pytest.raises(ValueError, match=r"`max_evaluations` \(--max-evaluations\) must be"):
        design_vhc(robot.dynamics, "sine", "friction", max_evaluations=0)
    assert main(["design-vhc", "--max-evaluations", "0"]) == 2
    assert main(["design-vhc", "--weights", "1", "nan", "1"]) == 2


def test_parallel_cobyla_starts_give_the_serial_design(robot):
    """The COBYLA starts as tasks in worker processes, each with its own cache: the
    same end point, objective and evaluation count as one process."""
    from butterfly_robot.planning.robust import MismatchSet

    kw = {
        "starts": [np.array([0.25]), np.array([0.4])],
        "max_evaluations": 12,
        "robust": MismatchSet(0.05, 0.0, 0.0, 0.0, samples=0),
    }
    serial = design_vhc(robot.dynamics, "sine", "friction", **kw)
    parallel = design_vhc(robot.dynamics, "sine", "friction", parallel=True, **kw)
    assert serial.vhc == parallel.vhc and serial.launch_speed == parallel.launch_speed
    assert serial.value == parallel.value and serial.metrics == parallel.metrics
    assert serial.evaluations == parallel.evaluations and serial.message == parallel.message
