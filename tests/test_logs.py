"""Recorded runs: the two log formats, their errors, and replay through both controllers."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from butterfly_robot.config import load_config
from butterfly_robot.control import stabilizer_from_config
from butterfly_robot.logs import LogError, read_log, write_csv_log, write_kv_log
from butterfly_robot.loop import loop_options
from butterfly_robot.simulation import on_constraint
from butterfly_robot.simulation.closed_loop import simulate_closed_loop

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "examples" / "recommended_defaults.toml"


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    cfg = load_config(CONFIG)
    stab = stabilizer_from_config(cfg, control_rate=1000.0)
    x0 = on_constraint(stab.reduced, cfg.launch.varphi, cfg.launch.varphi_dot)
    opts = loop_options(cfg.loop, realistic=True, duration=0.5, mu=0.6, record_measurements=True)
    res = simulate_closed_loop(stab.robot, stab.controller, x0, opts)
    folder = tmp_path_factory.mktemp("logs")
    csv_path = write_csv_log(res.measurements, folder / "run.csv")
    kv_path = write_kv_log(res.measurements, folder / "run.log")
    return cfg, res, csv_path, kv_path, stab


def test_the_csv_and_the_kv_log_read_back_the_same_run(recorded):
    _, res, csv_path, kv_path, _ = recorded
    a, b = read_log(csv_path), read_log(kv_path)
    m = res.measurements
    for run in (a, b):
        assert np.array_equal(run.t, m.t) and np.array_equal(run.torque, m.torque)
        assert np.array_equal(run.theta, m.theta)
        assert run.frames == m.frames > 50  # about 120 frames per second
    assert b.skipped == 1 and b.malformed == 0  # the message line of another kind


def test_replay_gives_the_logged_torques_from_both_formats(recorded):
    from butterfly_robot.deploy.replay import replay

    cfg, res, csv_path, kv_path, stab = recorded
    ra = replay(read_log(csv_path), cfg, use_c=False, stabilizer=stab)
    rb = replay(read_log(kv_path), cfg, use_c=False, stabilizer=stab)
    # The log holds the capture times, the kv log does not (t minus 8 ms): same ticks.
    assert np.array_equal(ra.torque_python, rb.torque_python)
    # The run was made by the package's loop: its controller answers the same torques.
    assert np.array_equal(ra.torque_python, res.measurements.torque)
    assert np.all(np.isfinite(ra.transverse)) and np.all((ra.phase >= 0) & (ra.phase < 2 * math.pi))


def test_kv_log_with_malformed_lines_reports_them(tmp_path, recorded):
    kv_path = recorded[3]
    lines = kv_path.read_text().splitlines()
    lines.insert(3, "[inf] t=0.5,torque=oops,theta=0,x=0,y=0.08")  # bad number
    lines.insert(7, "[inf] t=0.5,torque=0.0")  # missing keys
    lines.insert(9, "[dbg] controller started")  # another kind: skipped
    p = tmp_path / "bad.log"
    p.write_text("\n".join(lines) + "\n")
    run = read_log(p)
    assert run.malformed == 2 and run.malformed_lines == (4, 8)
    assert run.skipped == 2
    assert len(run.t) == len(lines) - 4


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("", "empty"),
        ("t_s,theta_rad,camera_x_m,camera_y_m,torque_Nm\n", "no samples"),
        ("t_s,theta_rad,camera_x_m,camera_y_m,torque_Nm\n0,0,,,0\n", "one sample"),
        (
            "t_s,theta_rad,camera_x_m,camera_y_m,torque_Nm\n0,0,,,0\n0.002,0,,,0\n0.001,0,,,0\n",
            "line 4: time goes from",
        ),
        ("t_s,theta_rad,camera_x_m,camera_y_m,torque_Nm\n0,nan,,,0\n0.001,nan,,,0\n", "`theta`"),
        (
            "t_s,theta_rad,camera_x_m,camera_y_m,torque_Nm\n0,0,,,0\n0.001,0,,,0\n0.002,0,,,nan\n",
            "line 4: `torque`",
        ),
        ("t_s,theta_rad,camera_x_m,camera_y_m,torque_Nm\n0,0,,,0\n1,0,,,0\n2,0,,,0\n", "milli"),
        ("t_s,theta_rad,camera_x_m,camera_y_m,torque_Nm\n0,0,,,0\n0.001,57.3,,,0\n", "degrees"),
        (
            "t_s,theta_rad,camera_x_m,camera_y_m,torque_Nm\n0,0,12.1,84.9,0\n0.001,0,,,0\n",
            "millimetres",
        ),
        ("t_s,angle,torque_Nm\n0,0,0\n", "theta_rad"),
        ("time;angle;torque\n0;0;0\n", "unknown format"),
        ("[inf] ready=1\n[inf] mode=2\n", "no line has `t=`"),
    ],
)
def test_bad_logs_name_the_line_or_column(tmp_path, text, match):
    p = tmp_path / "log.csv"
    p.write_text(text)
    with pytest.raises(LogError, match=match):
        read_log(p)


def test_encoder_counts_without_resolution_are_refused(tmp_path):
    p = tmp_path / "log.csv"
    p.write_text("t_s,encoder_counts,camera_x_m,camera_y_m,torque_Nm\n0,0,,,0\n0.001,1,,,0\n")
    with pytest.raises(LogError, match="resolution"):
        read_log(p)
    run = read_log(p, encoder_rad_per_count=2 * math.pi / 8192)
    assert run.theta[1] == 2 * math.pi / 8192


def test_cli_simulate_out_then_replay(tmp_path):
    from butterfly_robot.cli.main import main

    out = tmp_path / "sim"
    code = main(
        [
            "simulate",
            "--config",
            str(CONFIG),
            "--controller",
            "stabilizing",
            "--realistic",
            "--duration",
            "0.3",
            "--out",
            str(out),
            "--json",
        ]
    )
    assert code in (0, 1)  # 0.3 s is too short to judge "held"; the files are the point
    assert (out / "run_measurements.csv").is_file()
    rep = tmp_path / "rep"
    assert (
        main(
            [
                "replay",
                "--config",
                str(CONFIG),
                "--log",
                str(out / "run_measurements.csv"),
                "--no-c",
                "--out",
                str(rep),
                "--json",
            ]
        )
        == 0
    )
    assert {p.name for p in rep.iterdir() if not p.name.startswith(".")} == {
        "replay.csv",
        "replay.json",
        "replay.png",
    }
