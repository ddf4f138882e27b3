"""The command line: geometry output, JSON, exit codes."""

from __future__ import annotations

import json
import subprocess
import sys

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
