"""The command line: geometry output, JSON, exit codes."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from butterfly_robot import Robot
from butterfly_robot.cli.main import main


def test_geometry_json_matches_library(capsys):
    assert main(["geometry", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    summary = Robot().geometry.summary()
    assert data["max_angle_difference_deg"] == summary.max_angle_difference_deg
    for key in (
        "ball_centre_radius_min_m",
        "ball_centre_radius_max_m",
        "concave_radius_min_m",
        "convex_radius_min_m",
        "cusp_margin",
        "g_prime_min",
        "g_prime_max",
    ):
        assert key in data


def test_geometry_with_config_file(tmp_path, capsys):
    cfg = tmp_path / "c.toml"
    cfg.write_text('[frame]\nshape = "ellipse"\nsemi_axis_x = 0.12\nsemi_axis_y = 0.08\n')
    assert main(["geometry", "--config", str(cfg), "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["shape"] == "ellipse"
    assert data["concave_radius_min_m"] is None  # an ellipse is convex
    assert data["ball_centre_radius_max_m"] > 0.12


def test_bad_config_exit_code_and_message(tmp_path, capsys):
    cfg = tmp_path / "c.toml"
    cfg.write_text("[ball]\nmass = -1\n")
    assert main(["geometry", "--config", str(cfg)]) == 2
    assert "`ball.mass`" in capsys.readouterr().err


def test_console_script_version_and_help():
    out = subprocess.run(
        [sys.executable, "-m", "butterfly_robot.cli.main", "--version"],
        capture_output=True,
        text=True,
        check=True,
    )
    assert out.stdout.startswith("butterfly-robot ")
    out = subprocess.run(
        [sys.executable, "-m", "butterfly_robot.cli.main", "--help"],
        capture_output=True,
        text=True,
        check=True,
    )
    assert "geometry" in out.stdout


def test_stabilize_json(capsys):
    assert main(["stabilize", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["stable"] is True and data["usable"] is True
    # The README's numbers, within their printed precision (3 periods, 9.67e-4).
    assert data["riccati_periods"] == 3
    assert data["floquet_abs_max"] == pytest.approx(9.67e-4, abs=5e-7)
    assert len(data["floquet_multipliers"]) == 3
    assert len(data["gain_min"]) == 3
    assert data["orbit_stays_on_frame"] is True


def test_stabilize_refuses_an_orbit_that_leaves_the_frame(tmp_path, capsys):
    """A Floquet-stable design of an orbit the ball cannot follow is not usable (exit 1)."""
    cfg = tmp_path / "fast.toml"
    cfg.write_text("[launch]\nvarphi_dot = 14.0\n")
    assert main(["stabilize", "--config", str(cfg), "--json"]) == 1
    data = json.loads(capsys.readouterr().out)
    assert data["orbit_stays_on_frame"] is False and data["usable"] is False
    assert data["normal_force_min_N"] <= 0


def test_simulate_stabilizing_json(capsys):
    rc = main(
        [
            "simulate",
            "--controller",
            "stabilizing",
            "--duration",
            "20",
            "--theta-error",
            "0.05",
            "--speed-error",
            "0.1",
            "--rtol",
            "1e-10",
            "--json",
        ]
    )
    data = json.loads(capsys.readouterr().out)
    assert rc == 0 and data["status"] == "completed"
    assert data["lost_contact_at_s"] is None
    # The README's run: 5.14417 revolutions, peak 0.0520153 N m, and the transverse error
    # back at integrator precision (printed 1e-11..1e-9; any machine stays below 1e-8).
    assert data["revolutions"] == pytest.approx(5.14417, abs=5e-6)
    assert data["torque_peak_Nm"] == pytest.approx(0.0520153, abs=5e-8)
    assert data["normal_force_min_N"] == pytest.approx(0.0215478, abs=5e-8)
    assert max(abs(v) for v in data["transverse_error_final"]) < 1e-8


def test_realistic_flags_need_the_stabilizing_controller(capsys):
    assert main(["simulate", "--realistic", "--duration", "0.1"]) == 2
    assert "--controller stabilizing" in capsys.readouterr().err


def test_plan_export_and_analyze_vhc(tmp_path, capsys):
    csv_path = tmp_path / "orbit.csv"
    assert main(["plan", "--json", "--export-csv", str(csv_path)]) == 0
    data = json.loads(capsys.readouterr().out)
    for key in (
        "period_s",
        "varphi_dot_min_rad_s",
        "varphi_dot_max_rad_s",
        "theta_dot_min_rad_s",
        "theta_dot_max_rad_s",
        "normal_force_min_N",
        "friction_coefficient_required",
        "torque_peak_Nm",
        "alpha_min",
        "alpha_max",
        "equilibria",
        "min_launch_speed_rad_s",
        "rolls_one_way",
        "stays_on_frame",
    ):
        assert key in data
    # The README's plan, to its printed digits.
    readme = {
        "period_s": 1.94823,
        "varphi_dot_min_rad_s": 0.890206,
        "varphi_dot_max_rad_s": 4.3,
        "theta_dot_min_rad_s": 0.086,
        "theta_dot_max_rad_s": 5.79394,
        "normal_force_min_N": 0.0215827,
        "friction_coefficient_required": 0.362619,
        "torque_peak_Nm": 0.0514722,
        "min_launch_speed_rad_s": 4.216074,
    }
    for key, value in readme.items():
        assert data[key] == pytest.approx(value, rel=1e-5), key
    assert data["rolls_one_way"] is True and data["stays_on_frame"] is True
    assert csv_path.read_text().startswith("t_s,theta_rad")
    assert main(["analyze-vhc", "--c-range", "0:0.6", "--points", "7", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["admissible_intervals"][0][1] < 0.49


def test_bad_c_range_is_a_usage_error(capsys):
    import pytest

    with pytest.raises(SystemExit) as exc:
        main(["analyze-vhc", "--c-range", "nonsense"])
    assert exc.value.code == 2
    assert "--c-range must look like 0:0.6" in capsys.readouterr().err


def test_simulate_routes_are_recorded_and_agree(tmp_path):
    """--no-compiled runs SciPy in CasADi's virtual machine, --compiled the native
    simulator; each run says which, and both give the same samples."""
    from butterfly_robot.compiled import compiler
    from butterfly_robot.simulation import SimulationResult

    if compiler() is None:
        pytest.skip("the native route needs a C compiler")
    runs = {}
    for flag, route in (("--no-compiled", "scipy DOP853"), ("--compiled", "native DOP853")):
        out = tmp_path / flag.strip("-")
        assert main(["simulate", "--duration", "1", flag, "--out", str(out)]) == 0
        meta = json.loads((out / "run.json").read_text())
        assert meta["metadata"]["solver"]["route"] == route
        runs[route] = SimulationResult.load(out / "run.npz")
    a, b = runs.values()
    np.testing.assert_allclose(a.states, b.states, rtol=0, atol=1e-11)


def _loaded_after(commands: str, modules: tuple[str, ...]) -> list[str]:
    """Which of ``modules`` a fresh interpreter has loaded after running ``commands``
    (``main`` is the CLI's entry point); measured as modules, not as wall time."""
    import ast
    import subprocess
    import sys

    code = (
        "import sys\n"
        "from butterfly_robot.cli.main import main\n"
        f"{commands}\n"
        f"print('LOADED', [m for m in {modules!r} if m in sys.modules])\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    line = [ln for ln in out.stdout.splitlines() if ln.startswith("LOADED")]
    assert line, out.stdout[-500:]
    return ast.literal_eval(line[-1].removeprefix("LOADED "))


def test_version_and_help_start_without_the_numerical_stack():
    """`--version` and `--help` import neither NumPy, SciPy nor CasADi (they cost most of
    a command's start-up)."""
    commands = (
        "for argv in (['--version'], ['--help']):\n"
        "    try:\n"
        "        main(argv)\n"
        "    except SystemExit:\n"
        "        pass"
    )
    assert _loaded_after(commands, ("numpy", "scipy", "casadi", "matplotlib")) == []


def test_geometry_needs_neither_the_optimizers_nor_matplotlib():
    """`geometry` loads the model only: not scipy.optimize (half a second of start-up),
    not the planner's feasibility module, not matplotlib."""
    heavy = (
        "scipy.optimize",
        "butterfly_robot.planning.feasibility",
        "matplotlib",
        "butterfly_robot.control",
    )
    assert _loaded_after("assert main(['geometry', '--json']) == 0", heavy) == []
