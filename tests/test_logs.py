"""Recorded runs: the two log formats, their errors, and replay through both controllers."""

from __future__ import annotations

import dataclasses
import gzip
import math
import re
from pathlib import Path

import numpy as np
import pytest

from butterfly_robot.config import load_config
from butterfly_robot.control import stabilizer_from_config
from butterfly_robot.logs import (
    LogError,
    RecordedRun,
    formats,
    read_log,
    write_csv_log,
    write_kv_log,
)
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


# A CSV written by hand: two comments (one indented), two blank lines, two malformed
# lines, an extra column and the optional ones.
_HAND_CSV = (
    "# recorded on the bench\n"  # 1 comment
    "\n"  # 2 blank
    "t_s,encoder_counts,theta_rad,camera_t_capture_s,camera_x_m,camera_y_m,torque_Nm,phi\n"
    "   # an indented comment\n"  # 4 comment
    "0.000,0,0.0,,,,0.1,0.5\n"  # 5
    "0.001,1,0.001,,0.01,0.02,0.2,0.6\n"  # 6
    "0.002,oops,0.002,,,,0.3,0.7\n"  # 7 malformed: not a number
    "0.002,2,0.002\n"  # 8 malformed: too few fields
    "\n"  # 9 blank
    "0.003,3,0.003,0.0025,0.03,0.04,0.3,0.7\n"  # 10
    "0.010,4,0.004,,,,0.4,0.8\n"  # 11
)


def test_a_hand_written_csv_is_read_field_by_field(tmp_path):
    p = tmp_path / "hand.csv"
    p.write_text(_HAND_CSV)
    run = read_log(p)
    assert run.kind == "csv" and run.source == str(p)
    assert run.t.tolist() == [0.0, 0.001, 0.003, 0.010]
    assert run.line is not None and run.line.tolist() == [5, 6, 10, 11]
    assert run.line.dtype == np.int64
    assert run.malformed == 2 and run.malformed_lines == (7, 8)
    assert run.skipped == 4 and run.skipped_by_kind == {"blank": 2, "comment": 2}
    assert run.encoder_counts is not None and run.encoder_counts.tolist() == [0, 1, 3, 4]
    assert run.theta.tolist() == [0.0, 0.001, 0.003, 0.004]
    assert set(run.extra) == {"phi"} and run.extra["phi"].tolist() == [0.5, 0.6, 0.7, 0.8]
    cap = run.camera_t_capture
    assert np.isnan(cap[[0, 1, 3]]).all() and cap[2] == 0.0025
    s = run.summary()
    assert s["format"] == "csv" and s["source"] == str(p) and s["samples"] == 4
    assert s["malformed_lines"] == 2 and s["malformed_line_numbers"] == [7, 8]
    assert s["skipped_lines"] == 4 and s["camera_frames"] == 2
    # The longest pause, 3 ms to 10 ms, ends on line 11.
    assert s["largest_time_step_line"] == 11
    assert s["largest_time_step_s"] == pytest.approx(0.007, abs=1e-15)


def test_a_csv_without_capture_times_has_nan_ones(tmp_path):
    p = tmp_path / "log.csv"
    p.write_text("t_s,theta_rad,camera_x_m,camera_y_m,torque_Nm\n0,0,,,0\n0.001,0,,,0\n")
    run = read_log(p)
    assert run.camera_t_capture.dtype == np.float64 and np.isnan(run.camera_t_capture).all()
    assert run.encoder_counts is None and run.extra == {}


def test_csv_times_repeated_within_their_rounding_are_retimed(tmp_path):
    # Printed to the millisecond: 0.001 twice is two ticks inside [0.0005, 0.0015].
    p = tmp_path / "log.csv"
    p.write_text(
        "t_s,theta_rad,camera_x_m,camera_y_m,torque_Nm\n"
        "0.000,0,,,0\n0.001,0,,,0\n0.001,0,,,0\n0.002,0,,,0\n0.003,0,,,0\n"
    )
    run = read_log(p)
    assert run.retimed >= 1 and np.all(np.diff(run.t) > 0)
    assert 0 < run.max_time_shift <= 0.0005
    s = run.summary()
    assert s["retimed_samples"] == run.retimed and 0 < s["max_time_shift_s"] <= 0.0005


_HEAD = "t_s,theta_rad,camera_x_m,camera_y_m,torque_Nm\n"


@pytest.mark.parametrize(
    ("text", "match"),
    [
        # The header on line 2, after a comment: the messages name that line.
        (
            "# bench\nt_s,theta_rad,camera_x_m,camera_y_m\n0,0,,\n0.001,0,,\n",
            "line 2: the header has no `torque_Nm`",
        ),
        (
            "# bench\nt_s,camera_x_m,camera_y_m,torque_Nm\n0,,,0\n0.001,,,0\n",
            "line 2: the header needs `theta_rad`",
        ),
        (
            "# bench\nt_s,theta_rad,camera_y_m,torque_Nm\n0,0,,0\n0.001,0,,0\n",
            "line 2: the header has no `camera_x_m`",
        ),
        # A step back the rounding cannot explain names the times as printed.
        (
            _HEAD + "0.0000,0,,,0\n0.0020,0,,,0\n0.0010,0,,,0\n",
            "from 0.0020 to 0.0010 s, a step back that rounding to the printed 0.0001 s",
        ),
        (_HEAD + "0,0,,,0\n0.002,0,,,0\n0.001,0,,,0\n", r"it must increase\. If a second"),
        (_HEAD + "nan,0,,,0\nnan,0,,,0\n", "column `t` has no finite value"),
        # A median spacing of exactly MAX_SPACING_S (0.5 s) is accepted: only above it.
        # A theta step of exactly pi is accepted: only above it.
        (
            _HEAD + "0,0,,,0\n0.001,0.5,,,0\n0.002,0.6,,,0\n0.003,4.0,,,0\n",
            "line 5: theta jumps by 3.4 rad",
        ),
    ],
)
def test_bad_csv_logs_name_the_line_and_the_cause(tmp_path, text, match):
    p = tmp_path / "log.csv"
    p.write_text(text)
    with pytest.raises(LogError, match=match):
        read_log(p)


def test_the_unit_limits_are_strict(tmp_path):
    # A median step of exactly 0.5 s (0.5 = 2**-1) and a theta step of exactly pi.
    p = tmp_path / "log.csv"
    p.write_text(_HEAD + f"0,0,,,0\n0.5,{math.pi!r},,,0\n1.0,{math.pi!r},,,0\n")
    run = read_log(p)
    assert np.diff(run.t).tolist() == [0.5, 0.5] and run.theta[1] - run.theta[0] == math.pi


def _bare_run(t, **kw):
    n = len(t)
    t = np.asarray(t, dtype=float)
    nan = np.full(n, math.nan)
    return RecordedRun(
        t=t,
        theta=np.zeros(n),
        torque=np.zeros(n),
        camera_x=nan,
        camera_y=nan,
        camera_t_capture=nan,
        **kw,
    )


def test_the_summary_names_the_first_and_last_time_and_the_longest_step():
    s = _bare_run([0.5, 0.6, 0.8, 0.9]).summary()
    assert s["t_start_s"] == 0.5 and s["t_end_s"] == 0.9 and s["samples"] == 4
    assert s["largest_time_step_s"] == pytest.approx(0.2, abs=1e-12)
    # Two samples have one step; one sample has none (and no error).
    assert _bare_run([0.0, 0.25]).summary()["largest_time_step_s"] == 0.25
    one = _bare_run([0.0]).summary()
    assert one["t_start_s"] == one["t_end_s"] == 0.0 and "largest_time_step_s" not in one


def test_arrays_of_other_lengths_are_refused_by_name():
    with pytest.raises(LogError, match="`theta` has 1 samples, `t` has 2"):
        RecordedRun(
            t=np.zeros(2),
            theta=np.zeros(1),
            torque=np.zeros(2),
            camera_x=np.zeros(2),
            camera_y=np.zeros(2),
            camera_t_capture=np.zeros(2),
        )
    with pytest.raises(LogError, match="`line` has 3 entries, `t` has 2"):
        _bare_run([0.0, 1.0], line=np.arange(3))


def test_what_a_terminal_capture_had_removed_is_in_the_summary(tmp_path):
    p = tmp_path / "term.log"
    p.write_text(
        "\x1b[32m[inf] t=0.000,torque=0,theta=0,x=0,y=0\x1b[0m\n"
        "[inf] t=0.001,torque=0,theta=0,x=0,y=0\n"
    )
    s = read_log(p).summary()
    assert s["stripped"]["escape_sequences"] == 2


def test_bytes_that_are_not_utf8_are_replaced_plain_and_compressed(tmp_path):
    raw = b"# caf\xe9 \xff\n" + _HEAD.encode() + b"0,0,,,0\n0.001,0,,,0\n"
    plain = tmp_path / "log.csv"
    plain.write_bytes(raw)
    packed = tmp_path / "log.csv.gz"
    packed.write_bytes(gzip.compress(raw))
    for p in (plain, packed):
        assert read_log(p).t.tolist() == [0.0, 0.001]


def test_a_log_longer_than_the_limit_is_refused(tmp_path, monkeypatch):
    monkeypatch.setattr(formats, "MAX_LOG_CHARS", 1000)
    text = _HEAD + "".join(f"{i / 1000:.3f},0,,,0\n" for i in range(200))
    p = tmp_path / "log.csv"
    p.write_text(text[:1000])  # exactly at the limit: read
    read_log(p)
    p.write_text(text[:1001])
    with pytest.raises(LogError, match=r"more than 1,000 characters \(about 10 samples\); split"):
        read_log(p)


def test_a_missing_or_truncated_log_is_named(tmp_path):
    p = tmp_path / "none.csv"
    with pytest.raises(
        LogError,
        match=rf"cannot read the log {re.escape(repr(str(p)))}: No such file or directory$",
    ):
        read_log(p)
    packed = tmp_path / "log.csv.gz"
    packed.write_bytes(gzip.compress((_HEAD + "0,0,,,0\n0.001,0,,,0\n").encode())[:-12])
    with pytest.raises(
        LogError,
        match=rf"cannot read the log {re.escape(repr(str(packed)))}: not a complete .gz file",
    ):
        read_log(packed)


def test_a_csv_log_is_run_1_and_has_no_run_2(tmp_path):
    p = tmp_path / "log.csv"
    p.write_text(_HEAD + "0,0,,,0\n0.001,0,,,0\n")
    assert read_log(p, run=1).run_index == 1
    with pytest.raises(LogError, match="`run` = 2, but a CSV log holds one recording"):
        read_log(p, run=2)


def test_write_csv_log_writes_every_column_with_empty_fields_for_nan(tmp_path):
    run = _bare_run([0.0, 0.001])
    run = dataclasses.replace(
        run,
        encoder_counts=np.array([0.0, 3.0]),
        camera_x=np.array([math.nan, 0.01]),
        camera_y=np.array([math.nan, 0.02]),
        camera_t_capture=np.array([math.nan, 0.0005]),
    )
    p = write_csv_log(run, tmp_path / "out.csv")
    text = p.read_bytes().decode()
    assert "\r" not in text
    lines = text.split("\n")
    assert lines[0].split(",") == [
        "t_s",
        "encoder_counts",
        "theta_rad",
        "camera_t_capture_s",
        "camera_x_m",
        "camera_y_m",
        "torque_Nm",
    ]
    assert lines[1].split(",")[3:6] == ["", "", ""]
    back = read_log(p)
    assert back.encoder_counts is not None and back.encoder_counts.tolist() == [0.0, 3.0]
    assert back.camera_t_capture[1] == 0.0005 and np.isnan(back.camera_t_capture[0])


def test_a_theta_step_of_exactly_pi_is_not_the_jump_named(tmp_path):
    # Steps pi (accepted), 0, then 4 rad: the error names the 4 rad step on line 5.
    p = tmp_path / "log.csv"
    p.write_text(
        _HEAD
        + f"0,0,,,0\n0.001,{math.pi!r},,,0\n0.002,{math.pi!r},,,0\n0.003,{math.pi + 4!r},,,0\n"
    )
    with pytest.raises(LogError, match="line 5: theta jumps by 4 rad"):
        read_log(p)


def test_a_quote_left_open_makes_its_line_malformed_not_the_rest(tmp_path):
    """A CSV field that opens a quote and never closes it: that line is malformed (named
    by its number), and the lines after it are read as samples; the reader once joined
    them to the open field and failed with a bare ValueError of ``zip``."""
    from butterfly_robot.logs import read_log

    head = "t_s,theta_rad,torque_Nm,camera_x_m,camera_y_m\n"
    rows = [f"{0.001 * k:.3f},{0.01 * k:.3f},0.001,0.010,0.000\n" for k in range(6)]
    rows[2] = '0.002,"0.02,0.001,0.010,0.000\n'
    path = tmp_path / "open_quote.csv"
    path.write_text(head + "".join(rows), encoding="utf-8")
    run = read_log(path)
    assert len(run.t) == 5
    assert 0.003 in np.round(run.t, 6) and 0.002 not in np.round(run.t, 6)
    assert run.summary()["malformed_line_numbers"] == [4]
