"""Robots the package has never seen: every pipeline step on drawn robots.

Each step, run through the command line in-process, either succeeds (exit 0) or ends
with a named reason and its documented exit code: 1 for a valid robot whose motion is
not admissible or not held ("no motion of the sine family keeps the margins: torque
2.2 times the limit ..."), never 2 (a valid robot is no bad input), 3 or a traceback.
The robots come from :mod:`strategies` (physical ranges of table-top butterfly robots,
four frame families).
"""

from __future__ import annotations

import contextlib
import io
import json
import os
from pathlib import Path
from typing import Any

import pytest
import tomli_w
from hypothesis import HealthCheck, example, given, settings
from strategies import geometry_refusal, robot_tables, valid_robot_tables

from butterfly_robot.cli.main import main

#: The robot of the issue: a heavier (5 g), larger (20 mm) ball with a narrower gap on
#: a flatter (b = 0.03), heavier (3e-3 kg m^2) butterfly frame, a stronger motor and a
#: grippier plate: every parameter different from the defaults.
HEAVY = {
    "ball": {"mass": 5.0e-3, "radius": 20.0e-3, "half_gap": 14.0e-3, "inertia": 1.0e-6},
    "frame": {"inertia": 3.0e-3, "shape": "butterfly", "a": 0.12, "b": 0.03},
    "hardware": {"torque_limit_Nm": 0.15, "friction_coefficient": 0.8},
}
#: The issue's elliptic frame (the default ball).
ELLIPSE = {"frame": {"shape": "ellipse", "semi_axis_x": 0.08, "semi_axis_y": 0.12}}

#: Found by the strategy: a larger ball on a near-circular ellipse, on which the default
#: sine VHC (c = 0.49) is singular. `stabilize`, `simulate`, `robustness` and
#: `export-controller` of its own motion ended with exit 3, "reduced dynamics
#: integration failed: Required step size is less than spacing between numbers";
#: now exit 2, "the VHC is singular on this robot ...".
SINGULAR_ELLIPSE = {
    "ball": {
        "mass": 0.003,
        "radius": 0.02042914468750104,
        "half_gap": 0.01021457234375052,
        "inertia": 6.097457423065886e-07,
    },
    "frame": {
        "inertia": 0.0017774631028482186,
        "shape": "ellipse",
        "semi_axis_x": 0.12147983978634153,
        "semi_axis_y": 0.11855158166117127,
    },
    "hardware": {"torque_limit_Nm": 0.3322854075296887, "friction_coefficient": 0.8103844299614735},
}
#: Drawn robots of the slow robust-design and reproduce tests. CI runs a few (each
#: robust design is about 40 s of CPU, each reproduce about a minute: see their
#: docstrings); the sizes the issue asks for run as
#: ``BFR_FUZZ_ROBUST_DESIGNS=100 BFR_FUZZ_REPRODUCE=20 python -m pytest -m slow
#: tests/test_robots.py`` (over an hour on two cores).
ROBUST_DESIGNS = int(os.environ.get("BFR_FUZZ_ROBUST_DESIGNS", "4"))
REPRODUCE_ROBOTS = int(os.environ.get("BFR_FUZZ_REPRODUCE", "2"))
#: Exit codes a step may end with on a valid robot: success, or a named result.
RESULT_CODES = (0, 1)


def run_cli(argv: list[str]) -> tuple[int, str, str]:
    """``butterfly-robot ARGV`` in this process: exit code, stdout, stderr."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(argv)
    return code, out.getvalue(), err.getvalue()


def _write(table: dict[str, Any], folder: Path) -> Path:
    path = folder / "robot.toml"
    path.write_text(tomli_w.dumps(table), encoding="utf-8")
    return path


def check_result(name: str, code: int, out: str, err: str) -> None:
    """A step on a valid robot: exit 0, or 1 with its reason printed."""
    assert "Traceback" not in err, (name, err)
    assert code in RESULT_CODES, (name, code, err[-2000:])
    if code == 1:
        assert (out + err).strip(), f"{name} exited 1 without saying why"


def steps(table: dict[str, Any], folder: Path, *, robust: bool, quick_report: bool) -> dict:
    """Run the pipeline on ``table``; returns each step's ``(code, stdout, stderr)``."""
    cfg = str(_write(table, folder))
    done = {}
    done["plan"] = run_cli(["plan", "--config", cfg])
    done["analyze-vhc"] = run_cli(["analyze-vhc", "--config", cfg, "--points", "7"])
    design = folder / "design.toml"
    # The fewest COBYLA iterations: a design, or a named reason, is what is checked.
    done["design-vhc"] = run_cli(
        ["design-vhc", "--config", cfg, "--export", str(design), "--max-evaluations", "10"]
    )
    if robust:
        done["design-vhc --robust"] = run_cli(["design-vhc", "--config", cfg, "--robust", "--json"])
    # The later steps need a motion that rolls: the design's, if it found one.
    motion = str(design) if design.exists() else cfg
    done["stabilize"] = run_cli(["stabilize", "--config", motion])
    done["simulate"] = run_cli(
        [
            *("simulate", "--config", motion, "--controller", "stabilizing"),
            *("--realistic", "--duration", "0.5"),
        ]
    )
    done["robustness"] = run_cli(
        ["robustness", "--config", motion, "--runs", "2", "--duration", "0.5"]
    )
    done["export-controller"] = run_cli(
        ["export-controller", "--config", motion, "--out", str(folder / "c")]
    )
    if quick_report:
        done["reproduce --quick"] = run_cli(
            ["reproduce", "--quick", "--config", cfg, "--out", str(folder / "report")]
        )
    return done


def check_pipeline(table: dict[str, Any], folder: Path, **kw: bool) -> dict:
    done = steps(table, folder, **kw)
    for name, (code, out, err) in done.items():
        # A robot with no rolling motion of its own config is refused by the steps that
        # need one with the reason (exit 2 names the VHC/launch to change); a designed
        # motion must run.
        if code == 2 and name in ("stabilize", "simulate", "robustness", "export-controller"):
            assert not (folder / "design.toml").exists(), (name, err)
            assert "Traceback" not in err, (name, err)
            assert "singular on this robot" in err or "does not roll one way" in err, err
            continue
        check_result(name, code, out, err)
    if "reproduce --quick" in done:
        assert (folder / "report" / "index.html").is_file()
    return done


@pytest.mark.slow
@pytest.mark.parametrize("table", [HEAVY, ELLIPSE], ids=["heavy_flat", "ellipse"])
def test_issue_robots_design_robustly_without_a_crash(table, tmp_path) -> None:
    """The two robots of the issue: `design-vhc --robust` ended with "max() arg is an
    empty sequence" (exit 2) when every plant of a candidate was singular. Now a
    design or a named reason, exit 0 or 1 (slow: 80 to 90 s of wall time each on this
    shared machine; the default set checks the cause in
    test_a_singular_candidate_names_the_plant_and_the_coefficient)."""
    code, out, err = run_cli(["design-vhc", "--config", str(_write(table, tmp_path)), "--robust"])
    check_result("design-vhc --robust", code, out, err)
    assert "empty sequence" not in err
    if code == 1:
        assert "no feasible design found" in out or "NOT CONVERGED" in out


def test_a_singular_candidate_names_the_plant_and_the_coefficient() -> None:
    """A candidate on which the VHC is singular on every plant has no orbit metric; the
    design records why, naming the plant and c (the design's message then gives it)."""
    import numpy as np

    from butterfly_robot.model import Robot
    from butterfly_robot.planning.design import DesignConstraints, _Problem
    from butterfly_robot.planning.robust import MismatchSet, worst_case

    prob = _Problem(
        Robot().dynamics, "sine", 2, "friction", DesignConstraints(), MismatchSet(samples=0)
    )
    # Theta' = 1 - 2 c cos(2 varphi) vanishes at varphi = 0 for c = 0.5 and changes sign
    # beyond it: alpha (which carries Theta') is then not positive on any plant.
    z = np.array([0.8, 6.0])
    m = prob.metrics_at(z)
    assert m["alpha_min"] <= 0 and "min_launch_speed" not in m
    reason = prob.reasons[tuple(np.round(z, 12))]
    assert "singular" in reason and "the nominal plant" in reason and "c = 0.8" in reason
    assert worst_case([{"alpha_min": -1.0}] * 3) == {"alpha_min": -1.0}


def test_a_design_with_no_admissible_motion_says_what_blocks_it() -> None:
    """A torque limit far below any orbit's need (the default robot's orbits need
    several mN m): "no motion of the sine family keeps the margins: torque ... times
    the limit", a result, not an exception (exit 1 on the command line)."""
    import numpy as np

    from butterfly_robot.model import Robot
    from butterfly_robot.planning.design import DesignConstraints, design_vhc

    res = design_vhc(
        Robot().dynamics,
        constraints=DesignConstraints(torque_limit=1e-4),
        starts=[np.array([0.3])],
        max_evaluations=10,
    )
    assert not res.success
    assert "no motion of the sine family keeps the margins" in res.message
    assert "times the limit 0.0001 N m" in res.message


def test_a_frame_the_ball_cannot_follow_is_refused_with_its_reason(tmp_path) -> None:
    """A narrow-waisted butterfly (b = 0.45 a) with a large ball: the ball-centre curve
    has a cusp; the package refuses the geometry (exit 2) and names it."""
    table = {
        "ball": {"radius": 0.03, "half_gap": 0.01},
        "frame": {"shape": "butterfly", "a": 0.08, "b": 0.036},
    }
    why = geometry_refusal(table)
    assert why is not None
    code, _, err = run_cli(["plan", "--config", str(_write(table, tmp_path))])
    assert code == 2 and "Traceback" not in err and "error:" in err


@settings(
    max_examples=1,
    deadline=None,
    derandomize=True,
    database=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much],
)
@given(table=valid_robot_tables())
@example(table=ELLIPSE)
@example(table=SINGULAR_ELLIPSE)
def test_every_step_on_drawn_robots(table, tmp_path_factory) -> None:
    """plan, analyze-vhc, design-vhc, stabilize, a realistic simulate, robustness and
    export-controller (on the designed motion where the design found one) on three
    robots, one drawn and the two regression ellipses (the slow tests draw more): exit 0
    or 1 with the reason, never a traceback."""
    check_pipeline(table, tmp_path_factory.mktemp("robot"), robust=False, quick_report=False)


@pytest.mark.slow
@settings(
    max_examples=3,
    deadline=None,
    derandomize=True,
    database=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much],
)
@given(table=valid_robot_tables())
@example(table=HEAVY)
def test_quick_report_on_drawn_robots(table, tmp_path_factory) -> None:
    """`reproduce --quick` (and the robust design) on drawn robots: a report, exit 0/1."""
    folder = tmp_path_factory.mktemp("robot")
    check_pipeline(table, folder, robust=True, quick_report=True)


@pytest.mark.slow
@settings(
    max_examples=ROBUST_DESIGNS,
    deadline=None,
    derandomize=True,
    database=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much],
)
@given(table=valid_robot_tables())
@example(table=HEAVY)
@example(table=ELLIPSE)
def test_robust_design_on_drawn_robots(table, tmp_path_factory) -> None:
    """`design-vhc --robust` on drawn robots: a design, or a named reason, exit 0/1.

    :data:`ROBUST_DESIGNS` robots and the issue's two: one robust design (21 plants,
    each built as its own model, and the COBYLA search) took 43 s of CPU and 1 min 44 s
    of wall time on the issue's heavy robot (``/usr/bin/time butterfly-robot design-vhc
    --config HEAVY.toml --robust`` on this 2-core machine, shared), so 100 would take
    over an hour (set ``BFR_FUZZ_ROBUST_DESIGNS``).
    """
    folder = tmp_path_factory.mktemp("robot")
    code, out, err = run_cli(["design-vhc", "--config", str(_write(table, folder)), "--robust"])
    check_result("design-vhc --robust", code, out, err)


@pytest.mark.slow
@settings(
    max_examples=REPRODUCE_ROBOTS,
    deadline=None,
    derandomize=True,
    database=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much],
)
@given(table=valid_robot_tables())
@example(table=HEAVY)
@example(table=ELLIPSE)
def test_reproduce_on_drawn_robots(table, tmp_path_factory) -> None:
    """The main job with its recommended motion (a 10-run Monte-Carlo instead of 200)
    on drawn robots (:data:`REPRODUCE_ROBOTS`, ``BFR_FUZZ_REPRODUCE``) and the issue's
    two: always a report, exit 0 (a recommended motion) or 1 (none,
    and the page says why). One such run took 43 s of CPU and 4 min 25 s of wall time
    on the issue's heavy robot (``/usr/bin/time butterfly-robot reproduce --config
    HEAVY.toml --runs 4`` on this 2-core machine, shared): 20 take 15 to 90 minutes."""
    folder = tmp_path_factory.mktemp("robot")
    report = folder / "report"
    code, out, err = run_cli(
        [
            *("reproduce", "--config", str(_write(table, folder))),
            *("--out", str(report), "--runs", "10"),
        ]
    )
    check_result("reproduce", code, out, err)
    page = (report / "index.html").read_text(encoding="utf-8")
    summary = json.loads((report / "summary.json").read_text(encoding="utf-8"))
    found = summary["recommended"]["found"]
    assert code == (0 if found else 1)
    if not found:
        assert "No recommended motion" in page
        assert summary["recommended"]["design"]["message"].split(":")[0] in page


@pytest.mark.slow  # a full `reproduce --quick` whose design searches everything: ~40 s
def test_a_robot_with_no_admissible_motion_still_gets_its_report(tmp_path) -> None:
    """A motor far too weak for any motion: `reproduce --quick` writes the report, whose
    page states why there is no recommended motion, and exits 1."""
    table = {"hardware": {"torque_limit_Nm": 2e-4}}
    report = tmp_path / "report"
    code, out, err = run_cli(
        ["reproduce", "--quick", "--config", str(_write(table, tmp_path)), "--out", str(report)]
    )
    assert code == 1, err
    assert "no recommended motion" in out
    page = (report / "index.html").read_text(encoding="utf-8")
    assert "No recommended motion" in page and "no feasible design found" in page


def test_the_strategy_draws_physical_robots() -> None:
    """Every drawn robot validates, with its inertia within the thin-shell bound and the
    half gap below the ball radius (the strategy itself must not draw bad input)."""
    from hypothesis import find

    from butterfly_robot.config import RobotConfig

    for shape in ("butterfly", "circle", "ellipse", "fourier"):
        t = find(robot_tables(), lambda t, s=shape: t["frame"]["shape"] == s)
        cfg = RobotConfig.from_dict(t)
        b = cfg.params.ball
        assert b.half_gap < b.radius and b.inertia <= 2 / 3 * b.mass * b.radius**2 * (1 + 1e-12)


def test_a_singular_vhc_has_no_launch_speed_at_once() -> None:
    """On the issue's elliptic frame the sine VHC with c = 0.6 is singular (alpha dips
    below 0: Theta' = 1 - 2c cos 2 varphi < 0 near varphi = 0 for c > 1/2). The
    integral of motion's quadrature used to creep towards the pole of 2 beta/alpha for
    minutes (the plain design's scan hung there); now it is refused at once, named."""
    import time

    from butterfly_robot.config import RobotConfig
    from butterfly_robot.errors import VHCError
    from butterfly_robot.model import Robot
    from butterfly_robot.planning import ReducedDynamics
    from butterfly_robot.planning.feasibility import minimal_launch_speed
    from butterfly_robot.planning.vhc import SineVHC

    rd = ReducedDynamics(Robot(RobotConfig.from_dict(ELLIPSE).params).dynamics, SineVHC(0.6))
    start = time.process_time()
    with pytest.raises(VHCError, match="singular"):
        minimal_launch_speed(rd, 0.0)
    assert time.process_time() - start < 10.0
