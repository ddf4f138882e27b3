"""Real recordings read as they are: terminal captures, rounded time stamps, restarts,
and the unit checks' mirror cases (docs/logs.md).

The real files are the second robot's recordings in ``tests/data/robot_logs`` (README
there); the synthetic captures are written here with the escape sequences, carriage
returns, prompts and build output of those files.
"""

from __future__ import annotations

import gzip
import lzma
import math
import re
from decimal import Decimal
from pathlib import Path

import numpy as np
import pytest

from butterfly_robot.logs import LogError, describe_log, read_log

DATA = Path(__file__).resolve().parent / "data" / "robot_logs"
REAL = sorted(DATA.glob("*.txt.xz"))

# What a `script` capture of the robot's terminal holds around the loop's lines.
OSC = "\x1b]0;butterfly@butterfly-nuc: ~/butterfly_feedback\x07"
PROMPT = (
    f"{OSC}\x1b[01;32mbutterfly@butterfly-nuc\x1b[00m:\x1b[01;34m~/butterfly_feedback\x1b[00m$ "
)
HEADER = [
    "Script started on fre 26 mar 2021 12:12:54 CET",
    PROMPT + "./ma\rake.sh\x1b[A\r",  # the shell's line wrap and a cursor move
    "-- Configuring done\r",
    "[ 13%] Built target cppmisc\r",
    "\x1b[35m\x1b[1mScanning dependencies of target overturn_controller\x1b[0m\r",
    "[ 58%] \x1b[32m\x1b[1mLinking CXX executable overturn_controller\x1b[0m\r",
    PROMPT + "./o \rverturn.sh\r",
    "[inf] initializing hardware..\r",
    "[inf] done\r",
]
HEADER_KINDS = {"blank": 0, "terminal": 3, "message": 2, "other": 4}
HEADER_ESCAPES = sum(line.count("\x1b") for line in HEADER)  # one ESC opens each


def _line(t: str, theta: float, torque: float = 0.0, x: float = 0.0, y: float = 0.0) -> str:
    return f"[inf] t={t},torque={torque:g},theta={theta:g},phi=0,dtheta=1,dphi=0,x={x:g},y={y:g}\r"


def _write_xz(path: Path, lines: list[str], end: str = "\n") -> Path:
    path.write_bytes(lzma.compress(("\n".join(lines) + end).encode()))
    return path


def _half_unit(text: str, significant: int | None) -> float:
    """Half a unit of the last printed digit, derived here from the text alone:
    with ``significant`` digits (``%g``, trailing zeros dropped) or the decimals."""
    d = Decimal(text)
    if significant is not None:
        return 0.5 * 10.0 ** (d.adjusted() - significant + 1)
    return 0.5 * 10.0 ** d.as_tuple().exponent


# -- terminal captures -------------------------------------------------------------


def test_a_terminal_capture_is_read_as_it_is(tmp_path):
    times = [f"{5 + 0.0011 * k:.6g}" for k in range(40)]
    data = [_line(t, 757.0 + 0.0011 * k, torque=0.002) for k, t in enumerate(times)]
    data[3] = "\x1b[K" + data[3]  # an erase-line sequence before a data line
    data[10] = "^C" + data[10]  # the terminal's echo of Ctrl-C
    lines = [*HEADER, *data[:20], "[wrn] camera frame late\r", *data[20:], "[inf] t=5.0451,torq"]
    run = read_log(_write_xz(tmp_path / "capture.txt.xz", lines, end=""))
    assert len(run.t) == 40
    assert np.array_equal(run.t, [float(t) for t in times])  # nothing re-timed here
    assert np.allclose(run.theta, 757.0 + 0.0011 * np.arange(40), rtol=0, atol=5e-4)
    assert run.skipped_by_kind == {**HEADER_KINDS, "message": 3}
    assert run.skipped == sum(run.skipped_by_kind.values()) == 10
    # The last line is cut off (the file ends inside it): malformed, with its number.
    assert run.malformed == 1 and run.malformed_lines == (len(lines),)
    assert run.line is not None and run.line[0] == len(HEADER) + 1
    assert run.stripped["escape_sequences"] == HEADER_ESCAPES + 1
    assert run.stripped["carriage_returns"] == sum(ln.count("\r") for ln in lines)
    assert run.frames == 0  # x = y = 0: the loop saw no ball
    assert run.summary()["skipped_by_kind"]["terminal"] == 3


def test_a_line_the_file_ends_inside_is_malformed_even_if_it_parses(tmp_path):
    lines = [_line(f"{0.001 * k:g}", 0.0) for k in range(1, 6)]
    # Cut off after "y=0.08" of "y=0.0851558": it parses, but its value is short.
    lines[-1] = "[inf] t=0.005,torque=0,theta=0,x=0.01,y=0.08"
    p = tmp_path / "cut.log"
    p.write_text("\n".join(lines))  # no line end after it
    run = read_log(p)
    assert len(run.t) == 4 and run.malformed_lines == (5,)
    p.write_text("\n".join(lines) + "\n")
    assert len(read_log(p).t) == 5


def test_carriage_return_segments_are_read_one_by_one(tmp_path):
    p = tmp_path / "cr.log"
    p.write_text(
        "[inf] t=0.001,torque=0,theta=0,x=0,y=0\r[inf] t=0.002,torque=0,theta=0,x=0,y=0\r\n"
        "[inf] t=0.003,torque=0,theta=0,x=0,y=0\r\n"
    )
    run = read_log(p)
    assert run.t.tolist() == [0.001, 0.002, 0.003] and run.line.tolist() == [1, 1, 2]


def test_gzip_and_plain_read_the_same_samples(tmp_path):
    lines = [_line(f"{0.001 * k:g}", 0.01 * k, x=0.01, y=0.08 + 1e-4 * k) for k in range(1, 30)]
    plain = tmp_path / "run.log"
    plain.write_text("\n".join(lines) + "\n")
    gz = tmp_path / "run.log.gz"
    gz.write_bytes(gzip.compress(plain.read_bytes()))
    xz = _write_xz(tmp_path / "run.log.xz", lines)
    a, b, c = read_log(plain), read_log(gz), read_log(xz)
    for r in (b, c):
        assert np.array_equal(r.t, a.t) and np.array_equal(r.camera_y, a.camera_y)
    assert a.frames == 29
    bad = tmp_path / "cut.log.xz"
    bad.write_bytes(xz.read_bytes()[:-20])
    with pytest.raises(LogError, match=r"not a complete \.xz file"):
        read_log(bad)


# -- time stamps -------------------------------------------------------------------


def _g_log(tmp_path: Path, stamps: list[str]) -> Path:
    return _write_xz(
        tmp_path / "g.txt.xz",
        [*HEADER, *(_line(s, 1.0 + 1e-3 * k) for k, s in enumerate(stamps))],
    )


def test_repeated_and_slightly_backward_times_are_retimed_within_their_rounding(tmp_path):
    # Printed with %g and 6 digits (as the robot's loop did): ties from a late tick
    # followed by a quick one, and across 10 s a step back that rounding explains:
    # "10" is 10.0000 +- 5e-5, "9.99999" is 9.99999 +- 5e-6.
    stamps = [f"{9.95 + 0.0011 * k:.6g}" for k in range(40)]
    stamps += ["9.99998", "10", "9.99999", "10.0011", "10.0021", "10.0021", "10.0021", "10.0032"]
    stamps += [f"{10.0043 + 0.0011 * k:.6g}" for k in range(30)]
    stamps[12] = stamps[11]  # a tie below 10 s (unit 1e-5)
    run = read_log(_g_log(tmp_path, stamps))
    printed = np.array([float(s) for s in stamps])
    half = np.array([_half_unit(s, 6) for s in stamps])
    assert np.all(np.diff(run.t) > 0)
    assert np.all(np.abs(run.t - printed) <= half * (1 + 1e-9))
    involved = set()
    for i in np.flatnonzero(np.diff(printed) <= 0):
        involved |= {int(i), int(i) + 1}
    untouched = [i for i in range(len(stamps)) if i not in involved]
    assert np.array_equal(run.t[untouched], printed[untouched])
    assert 0 < run.retimed <= len(involved) == 2 + 2 + 3
    assert run.max_time_shift <= 5e-5
    assert run.summary()["retimed_samples"] == run.retimed
    assert any("re-timed" in s for s in describe_log(run.summary()))


def test_fixed_decimal_stamps_use_their_decimals(tmp_path):
    # "%.3f": trailing zeros printed, so the unit is 1e-3 s wherever the value is.
    stamps = [f"{0.001 * k:.3f}" for k in range(1, 40)]
    stamps.insert(20, stamps[19])
    p = tmp_path / "f.log"
    p.write_text("\n".join(_line(s, 0.0) for s in stamps) + "\n")
    run = read_log(p)
    printed = np.array([float(s) for s in stamps])
    assert np.all(np.diff(run.t) > 0)
    assert np.all(np.abs(run.t - printed) <= 0.5e-3 * (1 + 1e-9))
    assert run.retimed == 2


@pytest.mark.parametrize(
    ("stamps", "line"),
    [
        # One unit back at the same resolution: rounding never turns increasing
        # times into decreasing ones.
        ([f"{5 + 0.0011 * k:.6g}" for k in range(30)] + ["5.0318", "5.0341"], 31),
        ([f"{10.0051 + 0.0011 * k:.6g}" for k in range(30)] + ["10.0181"], 31),
    ],
)
def test_a_real_backward_jump_is_refused_with_its_line(tmp_path, stamps, line):
    p = _g_log(tmp_path, stamps)
    with pytest.raises(LogError, match=rf"line {len(HEADER) + line}: time goes from") as err:
        read_log(p)
    assert f"from {stamps[line - 2]} to {stamps[line - 1]} s" in str(err.value)
    assert "np." not in str(err.value)


def test_messages_print_plain_numbers(tmp_path):
    csv = "t_s,theta_rad,camera_x_m,camera_y_m,torque_Nm\n"
    cases = {
        csv + "0,0,,,0\n2.999,0,,,0\n2.998,0,,,0\n": "line 4: time goes from 2.999 to 2.998 s",
        csv + "0,0,,,0\n0.001,0,,,nan\n": "line 3: `torque` is nan, not a number",
        csv + "0,0,-12.1,84.9,0\n0.001,0,,,0\n": "line 2: `camera_x` = -12.1;",
        csv + "0,0,,,0\n0.001,-57.3,,,0\n": "line 3: theta jumps by 57.3 rad",
        # 3.3 - 0.1 is 3.1999999999999997 in binary: 10 digits, not the float's repr.
        csv + "0,0.1,,,0\n0.001,3.3,,,0\n": "line 3: theta jumps by 3.2 rad",
    }
    for k, (text, expected) in enumerate(cases.items()):
        p = tmp_path / f"m{k}.csv"
        p.write_text(text)
        with pytest.raises(LogError) as err:
            read_log(p)
        assert expected in str(err.value) and "np." not in str(err.value), str(err.value)


# -- several recordings in one capture ----------------------------------------------


def _two_runs(tmp_path: Path, between: list[str]) -> Path:
    first = [_line(f"{5 + 0.0011 * k:.6g}", 10.0 + 0.001 * k) for k in range(30)]
    second = [_line(f"{5 + 0.0011 * k:.6g}", 20.0 + 0.001 * k) for k in range(50)]
    return _write_xz(tmp_path / "two.txt.xz", [*HEADER, *first, *between, *second])


def test_a_restart_after_a_prompt_starts_a_new_recording(tmp_path):
    p = _two_runs(tmp_path, ["[inf] stopped\r", PROMPT + "./overturn.sh\r", *HEADER[-2:]])
    run = read_log(p)
    assert len(run.t) == 50 and run.run_index == 2 and run.theta[0] == 20.0
    assert len(run.runs) == 2 and run.runs[0].startswith("1: lines 10-39, 30 samples")
    first = read_log(p, run=1)
    assert len(first.t) == 30 and first.theta[0] == 10.0
    with pytest.raises(LogError, match="holds 2 recording"):
        read_log(p, run=3)
    assert "2 recordings in the log" in describe_log(run.summary())[0]


def test_a_restart_with_messages_only_and_time_back_to_start(tmp_path):
    run = read_log(_two_runs(tmp_path, HEADER[-2:]))
    assert len(run.t) == 50 and run.summary()["runs_in_log"] == 2


def test_a_step_back_without_lines_between_is_not_a_restart(tmp_path):
    with pytest.raises(LogError, match=rf"line {len(HEADER) + 31}: time goes from 5.0319 to 5 s"):
        read_log(_two_runs(tmp_path, []))


def test_a_long_pause_starts_a_new_recording(tmp_path):
    # The ball recording starts so: one sample at t = 0, then the loop 4.1 s later.
    lines = [_line("0", 1.0), *(_line(f"{4.09652 + 0.0011 * k:.6g}", 1.0) for k in range(40))]
    run = read_log(_write_xz(tmp_path / "p.txt.xz", lines))
    assert len(run.t) == 40 and run.runs[0].startswith("1: lines 1-1, 1 samples")


# -- unit checks: mirror cases ---------------------------------------------------------

CSV = "t_s,theta_rad,camera_x_m,camera_y_m,torque_Nm\n"


@pytest.mark.parametrize(
    ("rows", "match"),
    [
        ("0,0,12.1,84.9,0\n0.001,0,,,0\n", "`camera_x` = 12.1; is it in millimetres"),
        ("0,0,-12.1,84.9,0\n0.001,0,,,0\n", "`camera_x` = -12.1; is it in millimetres"),
        ("0,0,-12.1,-84.9,0\n0.001,0,,,0\n", "`camera_x` = -12.1"),
        ("0,0,0.0121,-84.9,0\n0.001,0,,,0\n", "`camera_y` = -84.9; is it in millimetres"),
        ("0,0,,,0\n0.001,0,-2.01,0,0\n", "line 3: `camera_x` = -2.01"),
        ("0,0,,,0\n0.001,57.3,,,0\n", "theta jumps by 57.3 rad"),
        ("0,0,,,0\n0.001,-57.3,,,0\n", "theta jumps by 57.3 rad"),
        ("0,10,,,0\n0.001,6.8,,,0\n", "theta jumps by 3.2 rad"),
        ("0,-10,,,0\n0.001,-6.8,,,0\n", "theta jumps by 3.2 rad"),
        ("0,0,,,0\n1,0,,,0\n2,0,,,0\n", "milli"),
        ("-2,0,,,0\n-1,0,,,0\n0,0,,,0\n", "milli"),
    ],
)
def test_unit_checks_refuse_both_signs(tmp_path, rows, match):
    p = tmp_path / "log.csv"
    p.write_text(CSV + rows)
    with pytest.raises(LogError, match=match):
        read_log(p)


@pytest.mark.parametrize(
    "rows",
    [
        "0,0,2.0,-2.0,0\n0.001,0,-2.0,2.0,0\n",  # at the bound, both signs
        "0,10,,,0\n0.001,6.9,,,0\n",  # a step of 3.1 rad < pi, backwards
        "0,-10,,,0\n0.001,-13.1,,,0\n",
        "-0.002,0,,,0\n-0.001,0,,,0\n0,0,,,0\n",  # negative times
    ],
)
def test_unit_checks_accept_both_signs_within_the_bounds(tmp_path, rows):
    p = tmp_path / "log.csv"
    p.write_text(CSV + rows)
    assert len(read_log(p).t) == rows.count("\n")


def test_kv_camera_in_millimetres_is_refused_for_either_sign(tmp_path):
    for k, x in enumerate((12.1, -12.1)):
        lines = [_line(f"{0.001 * i:g}", 0.0, x=x, y=84.9) for i in range(1, 5)]
        p = tmp_path / f"mm{k}.log"
        p.write_text("\n".join(lines) + "\n")
        with pytest.raises(LogError, match=f"`camera_x` = {x:g}; is it in millimetres"):
            read_log(p)


# -- the real recordings -------------------------------------------------------------


@pytest.fixture(scope="module")
def texts():
    """Each real file's text, decompressed here (not by the reader)."""
    return {p.name: lzma.decompress(p.read_bytes()).decode() for p in REAL}


@pytest.fixture(scope="module")
def real():
    assert len(REAL) == 7, REAL
    return {p.name: read_log(p) for p in REAL}


def test_the_real_recordings_are_in_the_repository():
    assert DATA.is_relative_to(Path(__file__).resolve().parents[1])
    assert (DATA / "README.md").is_file()
    assert {p.name for p in REAL} == {
        "ball_on_still_frame.txt.xz",
        *(f"frame_only_v_ref_{s}{v}.txt.xz" for s in ("", "negative_") for v in (1, 2, 5)),
    }


def test_each_real_recording_reads_with_sensible_samples(real):
    for name, run in real.items():
        assert len(run.t) > 1000, name
        assert np.all(np.diff(run.t) > 0)
        # The loop ran at about 900 Hz: the median period is 1.1 ms.
        assert abs(float(np.median(np.diff(run.t))) - 1.1e-3) < 0.1e-3, name
        assert run.skipped_by_kind["terminal"] >= 3 and run.skipped_by_kind["other"] >= 20
        assert run.skipped_by_kind["message"] >= 2  # "initializing hardware..", "done"
        assert run.stripped["escape_sequences"] > 50 and run.stripped["carriage_returns"] > 1000
        assert run.malformed <= 1  # at most the line the capture ends inside


def test_every_line_of_a_real_recording_is_accounted_for(real, texts):
    for p in REAL:
        run = real[p.name]
        text = texts[p.name]
        n_lines = text.count("\n") + (0 if text.endswith("\n") else 1)
        other_runs = sum(int(re.search(r", (\d+) samples", r).group(1)) for r in run.runs)
        other_runs -= len(run.t) if run.runs else 0
        assert len(run.t) + other_runs + run.malformed + run.skipped == n_lines, p.name


def test_frame_only_runs_turn_at_their_reference_speed(real):
    for name, run in real.items():
        if not name.startswith("frame_only"):
            continue
        v = float(re.search(r"v_ref_(negative_)?(\d)", name).group(2))
        v = -v if "negative" in name else v
        # theta is accumulated over turns, in radians: its mean rate is the reference.
        rate = (run.theta[-1] - run.theta[0]) / (run.t[-1] - run.t[0])
        assert abs(rate - v) < 0.05 * abs(v), (name, rate)
        assert run.frames == 0  # the ball is out: x = y = 0, no ball seen


def test_the_ball_on_a_still_frame_sits_at_the_rolling_distance(real):
    run = real["ball_on_still_frame.txt.xz"]
    assert np.ptp(run.theta) < 1e-3  # the frame is held still
    assert run.frames > 1000
    r = np.hypot(run.camera_x, run.camera_y)
    r = r[np.isfinite(r)]
    # Ball centre at the bottom of the frame (DESIGN.md's second robot): the contour
    # delta(0) plus the centre's height above the plates, sqrt(R_b^2 - d^2).
    delta0 = 0.1148 - 0.04023 - 0.001535 + 0.001152 + 0.0008215
    expected = delta0 + math.sqrt(0.0166**2 - 0.0135**2)
    assert abs(float(np.median(r)) - expected) < 0.02 * expected
    # It rocks and settles: the first seconds swing wider than the last ones.
    x = run.camera_x[np.isfinite(run.camera_x)]
    assert np.ptp(x[: len(x) // 10]) > 5 * np.ptp(x[-len(x) // 10 :])
    s = run.summary()
    assert s["runs_in_log"] == 3 and s["run"] == 3  # a 1-sample start, t = 0, then 4.1 s on


def test_the_stalled_loop_at_the_end_of_a_recording_is_reported(real, texts):
    # frame_only_v_ref_negative_5 ends with a 46 ms pause (45.3645 -> 45.4103 s).
    s = real["frame_only_v_ref_negative_5.txt.xz"].summary()
    line = s["largest_time_step_line"]
    assert (
        texts["frame_only_v_ref_negative_5.txt.xz"]
        .split("\n")[line - 1]
        .startswith("[inf] t=45.4103,")
    )
    assert abs(s["largest_time_step_s"] - (45.4103 - 45.3645)) < 1e-4


def test_real_time_stamps_are_retimed_within_their_printed_rounding(real, texts):
    for p in REAL:
        run = real[p.name]
        lines = texts[p.name].split("\n")
        # The printed stamps of the samples read, found here with a regex of its own.
        assert run.line is not None
        stamps = re.findall(r"t=([^,]+),", "\n".join([lines[k - 1] for k in run.line]))
        assert len(stamps) == len(run.t)
        assert not any("." in s and s.endswith("0") for s in stamps)  # %g: 6 digits
        shown = np.array([float(s) for s in stamps])
        # 6 significant digits: half a unit of the 6th digit of each (positive) stamp.
        half = 0.5 * 10.0 ** (np.floor(np.log10(shown)) - 5)
        assert np.all(np.abs(run.t - shown) <= half * (1 + 1e-9)), p.name
        ties = int(np.sum(np.diff(shown) == 0))
        assert ties > 0 and run.retimed >= ties, p.name
        assert np.sum(run.t != shown) == run.retimed


def test_a_bad_value_among_many_lines_is_malformed_and_an_empty_one_is_nan(tmp_path):
    lines = [_line(f"{0.001 * k:g}", 0.001 * k) for k in range(1, 201)]
    lines[50] = lines[50].replace("torque=0", "torque=oops")
    lines[60] = lines[60].replace("dphi=0", "dphi=")
    lines[70] = lines[70].replace("theta=", "theta=1_0").replace("1_00.", "1_0.")
    p = tmp_path / "bad.log"
    p.write_text("\n".join(lines) + "\n")
    run = read_log(p)
    assert run.malformed_lines == (51, 71) and len(run.t) == 198
    dphi = run.extra["dphi"]
    assert np.isnan(dphi[59]) and np.count_nonzero(np.isnan(dphi)) == 1


def test_a_log_beyond_the_size_bound_is_refused_before_it_is_parsed(tmp_path, monkeypatch):
    from butterfly_robot.logs import formats

    lines = [_line(f"{0.001 * k:g}", 0.0) for k in range(1, 30)]
    p = _write_xz(tmp_path / "long.txt.xz", lines)
    monkeypatch.setattr(formats, "MAX_LOG_CHARS", 1000)
    with pytest.raises(LogError, match=r"more than 1,000 characters .* split it"):
        read_log(p)
    monkeypatch.setattr(formats, "MAX_LOG_CHARS", 10_000)
    assert len(read_log(p).t) == 29


# -- what the capture reader removes and how it classifies ------------------------------


def test_control_characters_are_removed_and_counted(tmp_path):
    # A bell before a line, a NUL and a backspace after its last value: removed, the
    # line reads; each is counted.
    lines = [_line(f"{0.001 * k:g}", 0.0) for k in range(1, 8)]
    lines[2] = "\x07" + lines[2]
    lines[4] = lines[4].replace("\r", "\x00\x08\r")
    p = tmp_path / "ctl.log"
    p.write_text("\n".join(lines) + "\n")
    run = read_log(p)
    assert run.t.tolist() == [0.001 * k for k in range(1, 8)] and run.malformed == 0
    assert run.skipped == 0
    assert run.stripped["control_characters"] == 3


def test_a_data_line_whose_t_is_not_first_is_a_sample(tmp_path):
    # "[tag] key=..., t=..." has `,t=` (spaces around the pairs allowed): a sample.
    lines = [_line(f"{0.001 * k:g}", 0.0) for k in range(1, 6)]
    lines[2] = "[inf] torque=0.5, t=0.003, theta=0, x=0, y=0\r"
    lines[3] = "[inf] torque=0.25,t=0.004,theta=0,x=0,y=0\r"
    p = tmp_path / "order.log"
    p.write_text("\n".join(lines) + "\n")
    run = read_log(p)
    assert run.t.tolist() == [0.001, 0.002, 0.003, 0.004, 0.005]
    assert run.torque.tolist() == [0.0, 0.0, 0.5, 0.25, 0.0]
    assert run.skipped == 0 and run.malformed == 0


def test_blank_lines_are_counted_and_do_not_separate_recordings(tmp_path):
    lines = [_line(f"{5 + 0.0011 * k:.6g}", 1.0) for k in range(10)]
    text = "\n".join([*lines[:4], "", "   ", *lines[4:]]) + "\n"
    p = tmp_path / "blank.log"
    p.write_text(text)
    run = read_log(p)
    assert len(run.t) == 10 and run.skipped_by_kind["blank"] == 2 and run.skipped == 2
    # A step back with only blank lines between is no restart: it is refused.
    back = [*lines[:4], "", lines[1], *lines[5:]]
    p.write_text("\n".join(back) + "\n")
    with pytest.raises(LogError, match=r"line 6: time goes from 5\.0033 to 5\.0011 s"):
        read_log(p)


def test_samples_of_a_line_with_several_segments_stay_in_file_order(tmp_path):
    # Two samples on one line (a CR between them) among lines of one sample each,
    # across 10 s (where the printed text of the times no longer sorts as they do),
    # and a message after them that is counted.
    stamps = [f"{9.9962 + 0.0011 * k:.6g}" for k in range(6)]  # 9.9962 ... 10.0017
    lines = [_line(s, 1.0) for s in stamps]
    lines[3:5] = [lines[3] + lines[4]]  # "t=9.9995...\rt=10.0006...\r"
    lines.append("[wrn] camera frame late\r")
    p = tmp_path / "segments.log"
    p.write_text("\n".join(lines) + "\n")
    run = read_log(p)
    assert run.t.tolist() == [float(s) for s in stamps]
    assert run.line.tolist() == [1, 2, 3, 4, 4, 5]
    assert run.skipped_by_kind == {"blank": 0, "terminal": 0, "message": 1, "other": 0}


# -- python -m butterfly_robot.logs ----------------------------------------------------


def _cli_logs(tmp_path: Path) -> tuple[Path, Path, Path]:
    """A refused log, a capture of two recordings and a log with a printed tie."""
    bad = tmp_path / "empty.csv"
    bad.write_text("")
    two = _two_runs(tmp_path, ["[inf] stopped\r", PROMPT + "./overturn.sh\r", *HEADER[-2:]])
    stamps = [f"{0.001 * k:.3f}" for k in range(1, 40)]
    stamps.insert(20, stamps[19])
    tie = tmp_path / "tie.log"
    tie.write_text("\n".join(_line(s, -0.5 + 0.01 * k) for k, s in enumerate(stamps)) + "\n")
    return bad, two, tie


def test_the_logs_command_prints_a_line_per_log_and_refuses_a_bad_one(tmp_path, capsys):
    from butterfly_robot.logs.__main__ import main

    bad, two, tie = _cli_logs(tmp_path)
    assert main([str(two), str(tie)]) == 0
    capsys.readouterr()
    # The refused log first: the others are still read, the exit code is 2.
    assert main([str(bad), str(two), str(tie)]) == 2
    out, err = capsys.readouterr()
    assert err.startswith(f"error: {bad}") and "empty" in err and err.count("\n") == 1
    shift = read_log(tie).max_time_shift  # inside half the printed unit of 1 ms
    assert 0 < shift <= 0.5e-3
    # The second recording (50 samples, 5 to 5.0539 s, 1.1 ms apart) is read; the
    # capture's header, the stop message and the restart's prompt are skipped.
    assert out.splitlines() == [
        f"{two}: 50 samples, median period 1.100 ms, t 5 to 5.0539 s, 0 camera frames, "
        "0 re-timed (at most 0 ms), skipped 13 (terminal 4, message 5, other 4), "
        "malformed 0, run 2 of 2",
        f"{tie}: 40 samples, median period 1.000 ms, t 0.001 to 0.039 s, 0 camera frames, "
        f"2 re-timed (at most {shift * 1e3:.3g} ms), skipped 0 (none), malformed 0",
    ]


def test_the_logs_command_prints_the_summaries_as_json(tmp_path, capsys):
    import json

    from butterfly_robot.logs.__main__ import main

    _, two, tie = _cli_logs(tmp_path)
    assert main(["--json", str(two), str(tie)]) == 0
    out, err = capsys.readouterr()
    assert err == ""
    data = json.loads(out)
    assert out == json.dumps(data, indent=2) + "\n"  # indented as the CLI's --json
    a, b = data["logs"]
    assert a["source"] == str(two) and a["format"] == "kv"
    assert a["samples"] == 50 and a["run"] == 2
    assert b["source"] == str(tie) and b["samples"] == 40 and b["retimed_samples"] == 2
    assert (a["t_start_s"], a["t_end_s"], b["t_start_s"], b["t_end_s"]) == (5, 5.0539, 0.001, 0.039)
    assert (
        a["camera_frames"] == 0 and a["malformed_lines"] == 0 and a["malformed_line_numbers"] == []
    )
    assert a["stripped"]["carriage_returns"] == lzma.decompress(two.read_bytes()).count(b"\r")
    assert a["median_period_s"] == pytest.approx(1.1e-3, rel=1e-9)
    assert b["median_period_s"] == pytest.approx(1e-3, rel=1e-9)
    assert a["theta_range_rad"] == [20.0, 20.049]  # printed as 20 ... 20.049
    assert b["theta_range_rad"] == [-0.5, -0.11]  # printed with %g


def test_the_logs_command_has_a_usage_and_a_help(capsys):
    from butterfly_robot.logs.__main__ import main

    with pytest.raises(SystemExit) as exit_:
        main(["--help"])
    assert exit_.value.code == 0
    out = capsys.readouterr().out
    assert out.startswith("usage: python -m butterfly_robot.logs [-h] [--json] FILE [FILE ...]\n")
    assert "what the reader makes of each log" in " ".join(out.split())  # the module doc
    # Each argument is listed with a help text after it.
    assert re.search(r"^ +FILE +\S", out, re.MULTILINE)
    assert re.search(r"^ +--json +\S", out, re.MULTILINE)
    with pytest.raises(SystemExit) as exit_:
        main([])  # at least one log
    assert exit_.value.code == 2


def test_a_line_read_on_its_own_keeps_its_printed_time(tmp_path):
    # Two lines of five pairs in different layouts: the second is read on its own;
    # its time, two printed units back, is refused and named as printed.
    lines = [_line(f"{0.001 * k:g}", 0.0) for k in range(1, 6)]
    lines[2] = "[inf] torque=0.5, t=0.003, theta=0, x=0, y=0\r"
    lines[3] = "[inf] torque=0.25,t=0.001,theta=0,x=0,y=0\r"
    p = tmp_path / "back.log"
    p.write_text("\n".join(lines) + "\n")
    with pytest.raises(LogError, match=r"line 4: time goes from 0\.003 to 0\.001 s") as err:
        read_log(p)
    assert str(err.value).startswith(str(p))  # the message names the file


# -- the printed resolution of time stamps (docs/logs.md) ------------------------------


def test_the_unit_of_a_printed_number_is_its_last_digit():
    from butterfly_robot.logs.timing import printed_unit

    cases = {
        "10.0181": 1e-4,
        "10.018": 1e-3,
        "5": 1.0,
        " 12 ": 1.0,
        "1.5e-05": 1e-6,
        "1.5E-05": 1e-6,
        "2e3": 1e3,
        "-0.25": 1e-2,
    }
    for text, unit in cases.items():
        assert printed_unit(text) == pytest.approx(unit, rel=1e-12), text


def _dotted(n: int, first: float = 1.0) -> list[str]:
    """``n`` increasing stamps with a decimal point, none ending in 0 after it."""
    return [f"{first + k:.0f}.5" for k in range(n)]


def test_a_g_style_log_is_told_from_at_least_twenty_stamps_without_a_trailing_zero():
    from butterfly_robot.logs.timing import Resolution

    # At least 20 stamps with a point and none ending in 0 after it: %g, with the
    # digits of the stamp that shows most ("10.5": 3).
    assert Resolution.from_texts(_dotted(20)).significant == 3
    assert Resolution.from_texts(_dotted(19)).significant is None  # too few to tell
    # One stamp ending in 0 anywhere (not only the last one): fixed decimals.
    stamps = _dotted(30)
    stamps[10] = "11.50"
    assert Resolution.from_texts(stamps).significant is None
    # An exponent, either case: not a %g log of plain decimals.
    for e in ("e", "E"):
        assert Resolution.from_texts([f"{k}.5{e}-05" for k in range(1, 31)]).significant is None
    # Leading zeros and the sign are no significant digits: "-0.01234" shows 4, and a
    # shorter stamp can show more ("1.2345": 5), even after one of its own length
    # with fewer ("0.1234": 4).
    cases = [(["-0.01234", "1.2345"], 5), (["0.1234", "1.2345"], 5), (["-0.0012", "-0.0013"], 3)]
    for extra, significant in cases:
        assert Resolution.from_texts([*_dotted(25), *extra]).significant == significant, extra


def test_the_unit_of_a_g_style_stamp_is_its_last_significant_digit():
    from butterfly_robot.logs.timing import Resolution

    res = Resolution(6)
    # 6 significant digits: "10.018" is 10.0180 (unit 1e-4), "5" is 5.00000 (1e-5),
    # "0.0011" is 0.00110000 (1e-8).
    for text, unit in {"10.018": 1e-4, "5": 1e-5, "0.0011": 1e-8, "123.456": 1e-3}.items():
        assert res.unit(text) == pytest.approx(unit, rel=1e-12), text
    assert Resolution(None).unit("10.018") == pytest.approx(1e-3, rel=1e-12)


def test_describe_log_says_what_the_reader_left_out():
    summary = {
        "source": "run.log",
        "samples": 50,
        "runs_in_log": 2,
        "run": 2,
        "runs": ["1: lines 1-30", "2: lines 31-80"],
        "skipped_lines": 3,
        "skipped_by_kind": {"blank": 0, "terminal": 1, "message": 2, "other": 0},
        "malformed_lines": 7,
        "malformed_line_numbers": [3, 5, 8, 13, 21, 34, 55],
        "retimed_samples": 2,
        "max_time_shift_s": 0.00025,
        "time_stamps": "the rule",
    }
    assert describe_log(summary) == [
        "run.log: 2 recordings in the log; read run 2 (50 samples): 1: lines 1-30; 2: lines 31-80",
        "run.log: 3 lines that are not samples skipped (terminal 1, message 2)",
        "run.log: 7 malformed lines skipped (first: [3, 5, 8, 13, 21])",
        "run.log: 2 samples re-timed, at most 0.25 ms (the rule)",
    ]
    # A clean log, and a CSV whose only skipped lines are comments: nothing to say.
    clean = {"source": "a.csv", "samples": 9, "runs_in_log": 1, "run": 1}
    assert describe_log({**clean, "skipped_by_kind": {"blank": 0, "comment": 0}}) == []
    comments = {**clean, "skipped_lines": 4, "skipped_by_kind": {"blank": 0, "comment": 4}}
    assert describe_log(comments) == []
    blank = {**clean, "skipped_lines": 5, "skipped_by_kind": {"blank": 1, "comment": 4}}
    assert describe_log(blank) == [
        "a.csv: 5 lines that are not samples skipped (blank 1, comment 4)"
    ]


def test_a_step_back_beyond_the_rounding_across_a_message_is_a_restart(tmp_path):
    # Fixed decimals (trailing zeros printed): every stamp's unit is 1e-4 s, and two
    # stamps are told apart beyond their rounding when they differ by one unit or more.
    first = [f"{5 + 0.0011 * k:.4f}" for k in range(10)]  # 5.0000 ... 5.0099
    second = ["5.0097", *(f"{5.0108 + 0.0011 * k:.4f}" for k in range(20))]  # 2 units back
    lines = [*(_line(s, 1.0) for s in first), "[inf] restarted\r", *(_line(s, 2.0) for s in second)]
    run = read_log(_write_xz(tmp_path / "back.txt.xz", lines))
    assert len(run.runs) == 2 and len(run.t) == 21 and run.t[0] == 5.0097 and run.retimed == 0
    # A repeated stamp across a message is within its rounding: re-timed, one recording.
    second[0] = first[-1]
    lines = [*(_line(s, 1.0) for s in first), "[inf] late\r", *(_line(s, 2.0) for s in second)]
    run = read_log(_write_xz(tmp_path / "tie.txt.xz", lines))
    assert run.runs == () and len(run.t) == 31 and run.retimed == 2
    assert np.all(np.diff(run.t) > 0)


def test_the_pause_that_starts_a_recording_is_counted_in_the_loops_own_periods(tmp_path):
    # A 50 Hz loop: 100 periods are 2 s, so a 1.5 s gap is no new recording; a 2.5 s one is.
    for gap, n_runs in ((1.5, 0), (2.5, 2)):
        stamps = [*(0.02 * k for k in range(30)), *(0.58 + gap + 0.02 * k for k in range(30))]
        lines = [_line(f"{s:.2f}", 0.0) for s in stamps]
        p = tmp_path / f"slow{gap}.log"
        p.write_text("\n".join(lines) + "\n")
        run = read_log(p)
        assert len(run.runs) == n_runs and len(run.t) == 60 - n_runs * 15, gap


def test_the_longest_recording_is_read_and_each_is_described(tmp_path):
    # The first recording the longer one; a prompt between, with the time going on.
    first = [_line(f"{5 + 0.0011 * k:.6g}", 10.0) for k in range(40)]
    second = [_line(f"{5.05 + 0.0011 * k:.6g}", 20.0) for k in range(25)]
    p = _write_xz(tmp_path / "two.txt.xz", [*first, PROMPT + "./overturn.sh\r", *second])
    run = read_log(p)
    assert len(run.t) == 40 and run.run_index == 1 and run.theta[0] == 10.0
    assert run.runs == (
        "1: lines 1-40, 40 samples, t 5 to 5.0429 s",
        "2: lines 42-66, 25 samples, t 5.05 to 5.0764 s",
    )
    last = read_log(p, run=2)
    assert len(last.t) == 25 and last.theta[0] == 20.0 and last.run_index == 2


def test_a_new_camera_frame_is_where_x_or_y_changes_and_zero_zero_is_no_ball(tmp_path):
    xy = [(0.0, 0.08), (0.0, 0.08), (0.01, 0.08), (0.0, 0.0), (0.0, 0.0), (0.01, 0.08)]
    lines = [_line(f"{0.001 * k:g}", 0.0, x=x, y=y) for k, (x, y) in enumerate(xy, start=1)]
    p = tmp_path / "frames.log"
    p.write_text("\n".join(lines) + "\n")
    run = read_log(p)
    # A ball on the axis (x = 0) is seen; the loop's "no ball" (0, 0) is no frame.
    assert run.frames == 3
    assert np.array_equal(np.isfinite(run.camera_x), [True, False, True, False, False, True])
    p.write_text("\n".join(lines[:2]) + "\n")  # two samples of one frame
    assert read_log(p).frames == 1


def test_a_malformed_line_stays_malformed_when_the_file_ends_inside_another(tmp_path):
    lines = [_line(f"{0.001 * k:g}", 0.0) for k in range(1, 8)]
    lines[2] = lines[2].replace("torque=0", "torque=oops")
    p = tmp_path / "open.log"
    p.write_text("\n".join(lines))  # no line end after the last line
    run = read_log(p)
    assert run.malformed_lines == (3, 7) and len(run.t) == 5


def test_a_number_with_an_underscore_is_malformed_however_the_line_is_read(tmp_path):
    # Python's float() reads "1_0" as 10; a log's number has no underscore.
    lines = [_line(f"{0.001 * k:g}", 0.0) for k in range(1, 31)]
    lines[9] = lines[9].replace("theta=0", "theta=1_0")
    p = tmp_path / "underscore.log"
    p.write_text("\n".join(lines) + "\n")
    run = read_log(p)
    assert run.malformed_lines == (10,) and len(run.t) == 29 and np.all(run.theta == 0)


def test_spaces_around_the_equals_sign_and_lines_after_a_malformed_one(tmp_path):
    lines = [_line(f"{0.001 * k:g}", 0.0) for k in range(1, 6)]
    lines[1] = "[inf] t=0.002,torque=oops,theta=0,x=0,y=0\r"  # malformed, read alone
    lines[2] = "[inf] t = 0.003 , torque = 0.5 , theta = 0 , x = 0 , y = 0\r"
    lines[3] = "[inf] t = 0.004 , torque = 0.25 , theta = 0 , x = 0 , y = 0\r"
    lines.insert(4, "[inf] torque=0.125,t=0.0045,theta=0,x=0,y=0\r")  # another layout
    p = tmp_path / "spaces.log"
    p.write_text("\n".join(lines) + "\n")
    run = read_log(p)
    assert run.t.tolist() == [0.001, 0.003, 0.004, 0.0045, 0.005]
    assert run.torque.tolist() == [0.0, 0.5, 0.25, 0.125, 0.0]
    assert run.malformed_lines == (2,)


# ---- retime, called directly: closed forms of the module doc's rule ----------------
# Fixed decimals: each stamp's unit is its last printed digit, so "0.002" lies in
# [0.0015, 0.0025]; a cluster's k samples go to the fractions 1/(k+1), ..., k/(k+1) of
# their intervals narrowed by the neighbours that are kept and by the order.


def _retime_texts(texts, resolution=None):
    from butterfly_robot.logs.timing import retime

    return retime(np.array([float(x) for x in texts]), list(texts), resolution)


def test_increasing_times_are_returned_as_floats_unchanged():
    from butterfly_robot.logs.timing import retime

    t = [0, 1, 3]  # integers: the times come back as floats
    r = retime(t, None)
    assert r.t.dtype == np.float64 and r.t.tolist() == [0.0, 1.0, 3.0]
    assert (r.changed, r.clusters, r.max_shift) == (0, 0, 0.0)


def test_a_repeat_without_texts_is_refused_at_its_first_repeat():
    from butterfly_robot.logs.timing import TimeStepError, retime

    with pytest.raises(TimeStepError) as e:
        retime(np.array([0.0, 1.0, 2.0, 2.0, 1.5, 4.0]), None)
    assert (e.value.index, e.value.unit) == (3, 0.0)


def test_a_tie_is_spread_at_thirds_of_the_rounding_interval():
    r = _retime_texts(["0.000", "0.002", "0.002", "0.003"])
    assert r.t == pytest.approx([0.0, 0.0015 + 0.001 / 3, 0.0015 + 0.002 / 3, 0.003], abs=1e-15)
    assert (r.changed, r.clusters) == (2, 1)
    assert r.max_shift == pytest.approx(0.001 / 6, abs=1e-15)


def test_a_given_resolution_is_used_instead_of_the_digits():
    from butterfly_robot.logs.timing import Resolution

    # Two significant digits: "0.002" is 0.0020, unit 1e-4, interval [0.00195, 0.00205].
    r = _retime_texts(["0.000", "0.002", "0.002", "0.003"], Resolution(2))
    assert r.t[1:3] == pytest.approx([0.00195 + 1e-4 / 3, 0.00195 + 2e-4 / 3], abs=1e-15)


def test_the_kept_neighbours_narrow_a_tie():
    # The neighbours 0.0019 and 0.0021 (unit 1e-4) lie inside the tie's interval.
    r = _retime_texts(["0.0019", "0.002", "0.002", "0.0021"])
    assert r.t == pytest.approx(
        [0.0019, 0.0019 + 0.0002 / 3, 0.0019 + 0.0004 / 3, 0.0021], abs=1e-15
    )
    # Only the left one, then only the right one.
    r = _retime_texts(["0.0019", "0.002", "0.002", "0.003"])
    assert r.t[1:3] == pytest.approx([0.0019 + 0.0006 / 3, 0.0019 + 0.0012 / 3], abs=1e-15)
    r = _retime_texts(["0.000", "0.002", "0.002", "0.0021"])
    assert r.t[1:3] == pytest.approx([0.0015 + 0.0006 / 3, 0.0015 + 0.0012 / 3], abs=1e-15)


def test_a_tie_at_either_end_of_the_log_has_no_neighbour_there():
    r = _retime_texts(["0.002", "0.002", "0.003"])
    assert r.t == pytest.approx([0.0015 + 0.001 / 3, 0.0015 + 0.002 / 3, 0.003], abs=1e-15)
    r = _retime_texts(["0.001", "0.002", "0.002"])
    assert r.t == pytest.approx([0.001, 0.0015 + 0.001 / 3, 0.0015 + 0.002 / 3], abs=1e-15)


def test_a_finer_stamp_narrows_the_coarser_one_before_it():
    # "0.0021" lies in [0.00205, 0.00215], the "0.002" after it in [0.0015, 0.0025]:
    # in order, the first stays within its own interval, the second above 0.00205.
    r = _retime_texts(["0.000", "0.0021", "0.002", "0.003"])
    assert r.t[1:3] == pytest.approx([0.00205 + 0.0001 / 3, 0.00205 + 0.00045 * 2 / 3], abs=1e-15)


def test_consecutive_ties_are_one_cluster_and_separated_ties_two():
    r = _retime_texts(["0.000", "0.002", "0.002", "0.002", "0.004"])
    assert r.t[1:4] == pytest.approx([0.00175, 0.002, 0.00225], abs=1e-15)
    assert (r.changed, r.clusters) == (2, 1)  # the middle one stays at 0.002
    r = _retime_texts(["0.000", "0.002", "0.002", "0.003", "0.003", "0.005"])
    assert r.t[1:5] == pytest.approx(
        [0.0015 + 0.001 / 3, 0.0015 + 0.002 / 3, 0.0025 + 0.001 / 3, 0.0025 + 0.002 / 3], abs=1e-15
    )
    assert (r.changed, r.clusters) == (4, 2)


def _unit(u):
    return pytest.approx(u, rel=1e-9, abs=0)


def _refused(texts):
    from butterfly_robot.logs.timing import TimeStepError

    with pytest.raises(TimeStepError) as e:
        _retime_texts(texts)
    return e.value.index, e.value.unit


def test_a_refused_cluster_names_the_step_back_beyond_the_rounding():
    # A tie, then a step back of two units (beyond the rounding) or of one (the two
    # intervals just touch): the second step is named, with its sample's unit.
    assert _refused(["0.010", "0.012", "0.012", "0.010", "0.014"]) == (3, _unit(1e-3))
    assert _refused(["0.010", "0.012", "0.012", "0.011", "0.014"]) == (3, _unit(1e-3))
    # The step back beyond the rounding is from a fine stamp to a coarse one: the unit
    # is the coarse one's.
    assert _refused(["0.000", "0.0021", "0.0021", "0.001", "0.004"]) == (3, _unit(1e-3))
    assert _refused(["0.000", "0.002", "0.0021", "0.0021", "0.0019", "0.004"]) == (
        4,
        _unit(1e-4),
    )


def test_a_refused_cluster_whose_steps_each_fit_the_rounding_names_its_first():
    # Each step back fits the rounding, but the kept neighbour 0.0119 leaves no room.
    assert _refused(["0.0119", "0.012", "0.0116", "0.013"]) == (2, _unit(1e-4))
    # A tie first, then a step back: the tie is named, with its unit.
    assert _refused(["0.0119", "0.012", "0.012", "0.0116", "0.013"]) == (2, _unit(1e-3))


def test_a_repeat_below_the_float_resolution_is_refused():
    # Printed with 15 decimals near 1 s, the rounding interval is a few float steps
    # (2.2e-16 s): twelve samples cannot increase inside it.
    texts = ["0.000"] + ["1.000000000000001"] * 12 + ["2.000"]
    assert _refused(texts) == (2, _unit(1e-15))


def test_a_refused_cluster_reads_each_step_with_its_own_samples_units():
    # "0.003" then "0.0025" fits the rounding; "0.0025" then "0.0023" does not (with
    # the unit of "0.0025", 1e-4, not that of "0.003").
    assert _refused(["0.000", "0.003", "0.0025", "0.0023", "0.004"]) == (3, _unit(1e-4))
    # "0.0024" then "0.002" fits (with the unit of "0.002", 1e-3); "0.002" then
    # "0.0014" does not.
    assert _refused(["0.000", "0.0024", "0.002", "0.0014", "0.004"]) == (3, _unit(1e-4))


def test_a_tie_below_the_float_resolution_is_refused_at_either_place():
    # Near 2 s a float step is 4.4e-16 s, about the half unit of 15 decimals: two
    # samples cannot increase inside it, at the start of the log or after a sample.
    tie = ["2.000000000000001"] * 2
    assert _refused([*tie, "3.000"]) == (1, _unit(1e-15))
    assert _refused(["0.000", *tie, "3.000"]) == (2, _unit(1e-15))
