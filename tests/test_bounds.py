"""Bounded resources and plain messages: what a call may ask for is bounded before any
work starts (exit 2, the bound in the message), what is legitimately large is streamed,
and each bad input a new user tries gets one line that names the setting."""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import textwrap
import time
import tracemalloc
from concurrent.futures import Executor, Future
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from butterfly_robot.cli.main import main
from butterfly_robot.cluster import ClusterSettings, run_tasks
from butterfly_robot.cluster import _tasks as tasks_module
from butterfly_robot.control.sampled import MAX_CONTROL_RATE, MAX_DESIGN_TICKS, design_sampled
from butterfly_robot.errors import ConfigError
from butterfly_robot.loop import MAX_TICKS, LoopOptions, loop_options
from butterfly_robot.studies import robustness
from butterfly_robot.studies.robustness import (
    RobustnessResult,
    RobustnessRun,
    RobustnessSpec,
    RunTable,
)

ROOT = Path(__file__).resolve().parents[1]
CLI = [sys.executable, "-m", "butterfly_robot.cli.main"]


def run_main(capsys, *argv: str) -> tuple[int, str]:
    """Exit code and stderr of one CLI call, in this process."""
    rc = main(list(argv))
    return rc, capsys.readouterr().err


def one_line(err: str) -> str:
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1, err
    assert "Traceback" not in err
    return lines[0]


# --------------------------------------------------------------------------- control rate


@pytest.mark.parametrize("rate", ["1e7", "1e9"])
def test_a_control_rate_beyond_the_bound_is_refused_before_any_design(capsys, rate):
    """1e7 Hz grew to 21.6 GB in the design of the sampled gains: now refused at once."""
    start = time.perf_counter()
    rc, err = run_main(
        capsys, "simulate", "--controller", "stabilizing", "--realistic", "--duration", "2",
        "--control-rate", rate,
    )  # fmt: skip
    line = one_line(err)
    assert rc == 2
    assert "--control-rate" in line and f"<= {MAX_CONTROL_RATE:g}" in line
    # Before the design (a design at even 1e4 Hz takes tens of seconds).
    assert time.perf_counter() - start < 5


def test_stabilize_and_export_name_their_control_rate_flag(capsys, tmp_path):
    rc, err = run_main(capsys, "stabilize", "--control-rate", "1e9")
    assert rc == 2 and "`--control-rate`" in one_line(err)
    rc, err = run_main(
        capsys, "export-controller", "--out", str(tmp_path / "x"), "--control-rate", "1e9"
    )
    assert rc == 2 and "--control-rate" in one_line(err)
    assert not (tmp_path / "x").exists()


def test_the_design_refuses_too_many_ticks_per_period_before_computing():
    """An orbit of 10 s at 10 kHz is 10^5 ticks per period: refused from the period alone
    (the stand-in has no other attribute, so any computation would fail otherwise)."""
    lin = SimpleNamespace(period=10.0)
    with pytest.raises(ValueError, match=rf"{10**5} ticks .* {MAX_DESIGN_TICKS}"):
        design_sampled(lin, 1e4, np.eye(3), 1.0)  # type: ignore[arg-type]


def test_a_run_of_too_many_ticks_is_refused_and_the_bound_itself_is_not():
    assert LoopOptions(duration=MAX_TICKS / 1e4, control_rate=1e4).control_rate == 1e4
    with pytest.raises(ValueError, match=r"--duration.* control ticks, more than 1e\+07"):
        LoopOptions(duration=2 * MAX_TICKS / 1e4, control_rate=1e4)


def test_a_camera_faster_than_the_control_names_the_control_rate(capsys):
    """--control-rate 0.1 used to blame `camera_rate` alone."""
    rc, err = run_main(
        capsys, "simulate", "--controller", "stabilizing", "--realistic", "--control-rate", "0.1"
    )
    line = one_line(err)
    assert rc == 2
    assert "--control-rate" in line and "must not exceed the control rate" in line
    with pytest.raises(ValueError, match=r"`loop.control_rate_hz`, --control-rate\) = 100 Hz"):
        loop_options({"control_rate_hz": 100.0}, realistic=True)


# --------------------------------------------------------------------------- config ranges


@pytest.mark.parametrize(
    ("table", "message"),
    [
        ("[ball]\nmass = 1e200\n", r"`ball.mass` must be a finite number >= 1e-06 and <= 10"),
        ("[ball]\nradius = 16.55\n", r"`ball.radius` .* <= 10 \(m\)"),
        ("[ball]\nhalf_gap = nan\n", r"`ball.half_gap` must be a finite number"),
        ("[frame]\ninertia = 1e9\n", r"`frame.inertia` .* <= 1000"),
        ("[frame]\na = 1e300\n", r"`frame.a` .* <= 10"),
        ('[frame]\nshape = "fourier"\ncoefficients = [0.1, 1e30]\n', r"coefficients\[1\]"),
        ("[environment]\ngravity = 1e5\n", r"`environment.gravity` .* <= 100"),
    ],
)
def test_unphysical_parameters_are_named_not_overflowed(capsys, tmp_path, table, message):
    """`mass = 1e200` used to end in an overflow warning and "zero-size array"."""
    p = tmp_path / "robot.toml"
    p.write_text(table)
    rc, err = run_main(capsys, "plan", "--config", str(p))
    line = one_line(err)
    assert rc == 2 and "warning" not in err
    import re

    assert re.search(message, line), line


def test_the_ranges_hold_their_ends():
    """The bounds are inclusive: a 10 kg ball of 10 m on a frame of 10 m is accepted."""
    from butterfly_robot.model.parameters import BallParameters

    ball = BallParameters(mass=10.0, radius=10.0, half_gap=5.0, inertia=2 / 3 * 10.0 * 100.0)
    assert ball.mass == 10.0
    with pytest.raises(ConfigError, match=r"ball\.mass"):
        BallParameters(mass=math.nextafter(10.0, 11.0))


# --------------------------------------------------------------------------- seeds


@pytest.mark.parametrize(
    "argv",
    [
        ["simulate", "--controller", "stabilizing", "--realistic", "--seed", "-1"],
        ["robustness", "--seed", "-1"],
    ],
)
def test_a_negative_seed_names_seed(capsys, argv):
    rc, err = run_main(capsys, *argv)
    assert rc == 2 and "--seed" in one_line(err) and ">= 0" in err


# --------------------------------------------------------------------------- studies


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--runs", "10000000"], r"`runs` \(--runs\) .* <= 1e\+06, got 10000000"),
        (["--runs", "0"], r"`runs` \(--runs\) must be a whole number >= 1"),
        (["--duration", "-1"], r"`duration` \(--duration\) must be a finite number > 0"),
        (["--duration", "1e5"], r"--duration.*more than 1e\+06"),
        (["--theta-error", "nan"], r"`theta_error` \(--theta-error\)"),
        (["--min-held", "2"], r"`--min-held` must be a finite number >= 0 and <= 1"),
        (["--workers", "0"], r"`workers` \(--workers\) must be an integer >= 1"),
    ],
)
def test_a_study_refuses_what_it_cannot_do_before_any_run(capsys, monkeypatch, argv, message):
    import re

    def no_runs(*a, **k):  # pragma: no cover - reached only if the bound is missing
        raise AssertionError("a run started")

    monkeypatch.setattr(robustness, "_one_run", no_runs)
    rc, err = run_main(capsys, "robustness", *argv)
    assert rc == 2
    assert re.search(message, one_line(err)), err


def test_workers_are_bounded_by_the_cores(capsys, monkeypatch, tmp_path):
    """1000 workers on 2 cores: refused, naming the bound, and no scratch folder made."""
    monkeypatch.setattr(tasks_module, "usable_cores", lambda: 2)
    monkeypatch.setenv("TMPDIR", str(tmp_path))
    with pytest.raises(ValueError, match=r"--workers\) = 5 is more than 4, 2 per core"):
        ClusterSettings(workers=5)
    assert ClusterSettings(workers=4).workers == 4
    rc, err = run_main(capsys, "robustness", "--workers", "1000")
    assert rc == 2 and "more than 4" in one_line(err)
    assert list(tmp_path.iterdir()) == []


def test_dask_options_without_dask_say_what_to_install(capsys, monkeypatch):
    """A plain install (no `distributed`): one line naming the extra and the default."""
    monkeypatch.setitem(sys.modules, "distributed", None)  # import distributed fails
    monkeypatch.setattr(tasks_module, "usable_cores", lambda: 2)
    rc, err = run_main(capsys, "robustness", "--workers", "2", "--runs", "2")
    line = one_line(err)
    assert rc == 2
    assert "pip install 'butterfly-robot[dask]'" in line and "local process pool" in line


class _CountingExecutor(Executor):
    """Runs each task when submitted, but reports it done only when waited on: counts
    how many tasks are submitted and not yet collected."""

    def __init__(self) -> None:
        self.open = 0
        self.most_open = 0

    def submit(self, fn, /, *args, **kwargs):  # type: ignore[override]
        fut: Future = Future()
        self.open += 1
        self.most_open = max(self.most_open, self.open)
        fut.set_result(fn(*args, **kwargs))
        return fut


class _LazyTasks:
    """Task arguments made on demand; remembers the furthest one asked for."""

    def __init__(self, n: int, ex: _CountingExecutor) -> None:
        self.n, self.ex, self.made = n, ex, 0

    def __len__(self) -> int:
        return self.n

    def __getitem__(self, i: int) -> tuple[int]:
        self.made += 1
        return (i,)


def _square(i: int) -> int:
    return i * i


def test_tasks_are_submitted_a_window_at_a_time_and_collected_as_they_finish():
    ex = _CountingExecutor()
    n = 10_000
    tasks = _LazyTasks(n, ex)
    seen: dict[int, int] = {}

    def collect(i: int, result: int) -> None:
        ex.open -= 1
        seen[i] = result

    out = run_tasks(_square, tasks, executor=ex, collect=collect, in_flight=8)
    assert seen == {i: i * i for i in range(n)}
    assert out.results == () and out.lost == ()
    assert ex.most_open <= 8  # never the whole study at once
    assert tasks.made == n  # each task's arguments made once


def _fake_run(config_json, spec_dict, index, draws, seed) -> RobustnessRun:
    verdict = "held" if index % 2 else "completed_not_held"
    return RobustnessRun(
        index, draws[0], draws[1], tuple(draws[2:]), "completed", True, 1.0,
        (draws[0], 0.0, 0.0), 0.1, verdict, (abs(draws[0]), 0.0, 0.0),
    )  # fmt: skip


class _InlineExecutor(Executor):
    def submit(self, fn, /, *args, **kwargs):  # type: ignore[override]
        fut: Future = Future()
        fut.set_result(fn(*args, **kwargs))
        return fut


def test_a_large_study_keeps_a_few_hundred_bytes_a_run(monkeypatch):
    """16 000 runs (each a stand-in that returns at once, with stand-in draws): the
    study's traced memory peaks below 400 bytes a run. Drawn all at once, with a future
    and a run object kept per run, the same study held about 2.4 kB a run; the columns
    keep 165 bytes a run (the table doubles: up to 1.5 times that while it grows)."""
    from butterfly_robot.config import RobotConfig

    monkeypatch.setattr(robustness, "_one_run", _fake_run)
    monkeypatch.setattr(robustness, "run_seed", lambda spec, i: ([1e-6 * i, 0, 0, 0, 0], i))
    spec = RobustnessSpec(runs=16_000, seed=3, duration=1.0)
    cfg = RobotConfig()
    tracemalloc.start()
    try:
        res = robustness.run_robustness(cfg, spec, executor=_InlineExecutor())
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert len(res.runs) == spec.runs and res.success_rate == 0.5
    assert peak < 400 * spec.runs, peak
    # The runs come back in index order.
    assert [r.theta_error for r in res.runs[:3]] == [0.0, 1e-6, 2e-6]


def test_each_run_draws_alone_what_the_whole_study_draws():
    """A run's draws from its own spawn key equal the i-th child of the study's spawn."""
    spec = RobustnessSpec(runs=5, seed=11, theta_error=0.05, speed_error=0.1)
    scale = np.array([0.05, 0.1, spec.mismatch, spec.mismatch, spec.mismatch])
    for i, child in enumerate(np.random.SeedSequence(11).spawn(5)):
        draw_seq, noise_seq = child.spawn(2)
        draws = np.random.default_rng(draw_seq).uniform(-1.0, 1.0, 5) * scale
        seed = int(noise_seq.generate_state(1, np.uint64)[0])
        assert robustness.run_seed(spec, i) == (draws.tolist(), seed)


def test_the_run_table_is_the_runs_in_index_order():
    runs = [_fake_run("", {}, i, [0.1 * i, 0.2, 0.0, 0.01, -0.01], 0) for i in range(50)]
    shuffled = list(reversed(runs))
    table = RunTable(capacity=1)
    for r in shuffled:
        table.add(r)
    assert list(table) == runs and table == runs and table[-1] == runs[-1]
    assert table[10:12] == tuple(runs[10:12])
    assert table.count("held") == 25
    with pytest.raises(IndexError):
        table[50]


def _study(verdicts: list[str]) -> RobustnessResult:
    runs = tuple(
        RobustnessRun(i, 0.0, 0.0, (0.0, 0.0, 0.0), "completed", True, 1.0, (0.0,) * 3, 0.1, v)
        for i, v in enumerate(verdicts)
    )
    return RobustnessResult(RobustnessSpec(runs=len(runs)), runs)


@pytest.mark.parametrize(
    ("held", "runs", "extra", "code"),
    [
        (0, 10, [], 1),  # no run held: the old exit 0
        (99, 100, [], 0),  # the default --min-held 0.99
        (98, 100, [], 1),
        (6, 10, ["--min-held", "0.6"], 0),
        (5, 10, ["--min-held", "0.6"], 1),
        (0, 10, ["--min-held", "0"], 1),  # no run held never succeeds
    ],
)
def test_robustness_exits_as_simulate_does_by_its_held_share(
    capsys, monkeypatch, held, runs, extra, code
):
    result = _study(["held"] * held + ["completed_not_held"] * (runs - held))
    monkeypatch.setattr(robustness, "run_robustness", lambda *a, **k: result)
    rc, err = run_main(capsys, "robustness", "--runs", str(runs), "--json", *extra)
    assert rc == code
    if code:
        assert f"{held} of {runs} runs held" in one_line(err)


# --------------------------------------------------------------------------- Ctrl-C on Dask

_DASK_STUDY = textwrap.dedent(
    """
    import sys, time
    from butterfly_robot import _interrupt
    from butterfly_robot.cluster import ClusterSettings, run_tasks, study_executor

    def slow(i):
        time.sleep(60)

    if __name__ == "__main__":
        _interrupt.install()
        try:
            with study_executor(ClusterSettings(workers=2)) as ex:
                print("started", flush=True)
                run_tasks(slow, [(i,) for i in range(4)], executor=ex)
        except KeyboardInterrupt:
            print("interrupted", file=sys.stderr, flush=True)
            sys.exit(130)
    """
)


def test_ctrl_c_of_a_dask_study_is_quiet_and_leaves_no_scratch_folder(tmp_path):
    """SIGINT to the whole process group (as a terminal's Ctrl-C): one line, 130, no
    worker traceback or log, and the temporary folder is as empty as before. Port 8787
    (distributed's default for the scheduler's HTTP routes) is held by another program
    meanwhile, as on a shared machine with a cluster of its own: no warning about it."""
    pytest.importorskip("distributed")
    import socket

    holder = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    try:
        holder.bind(("127.0.0.1", 8787))
        holder.listen()
    except OSError:
        holder.close()  # already held by another program: the same case
    script = tmp_path / "study.py"
    script.write_text(_DASK_STUDY)
    scratch = tmp_path / "tmp"
    scratch.mkdir()
    env = {**os.environ, "TMPDIR": str(scratch)}
    proc = subprocess.Popen(
        [sys.executable, str(script)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
        start_new_session=True,
    )
    assert proc.stdout is not None
    assert proc.stdout.readline().strip() == "started"
    time.sleep(1.0)  # the tasks are on the workers
    sent = time.perf_counter()
    os.killpg(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=30)
    assert time.perf_counter() - sent < 10
    assert proc.returncode == 130
    holder.close()
    assert err.strip() == "interrupted", err
    assert list(scratch.iterdir()) == []


# --------------------------------------------------------------------------- replay


def test_a_replay_whose_controllers_disagree_says_why_and_exits_1(capsys, tmp_path):
    """A log of the recommended motion replayed against an export of the defaults: the C
    and the package differ by about 0.1 N m (the old exit 0); the message names the
    config keys that differ. Against its own export the two agree to the bit: exit 0."""
    from butterfly_robot.compiled import compiler
    from butterfly_robot.config import RobotConfig, load_config
    from butterfly_robot.deploy import export_controller
    from butterfly_robot.deploy.replay import TORQUE_AGREEMENT_NM

    if compiler() is None:
        pytest.skip("no C compiler")
    config = ROOT / "examples" / "recommended_defaults.toml"
    log_dir = tmp_path / "sim"
    rc = main(
        ["simulate", "--config", str(config), "--controller", "stabilizing", "--realistic",
         "--duration", "0.3", "--out", str(log_dir), "--json"]
    )  # fmt: skip
    assert rc in (0, 1)  # too short to be judged held; the log is the point
    export_controller(RobotConfig(), tmp_path / "defaults")
    export_controller(load_config(config), tmp_path / "own")
    capsys.readouterr()
    argv = ["replay", "--config", str(config), "--log", str(log_dir / "run_measurements.csv")]
    rc, err = run_main(capsys, *argv, "--exported", str(tmp_path / "defaults"), "--json")
    line = one_line(err)
    assert rc == 1
    assert "disagree" in line and f"{TORQUE_AGREEMENT_NM:g} N m" in line
    assert "vhc.c: export 0.49" in line and "launch.varphi_dot" in line
    rc, err = run_main(capsys, *argv, "--exported", str(tmp_path / "own"), "--json")
    assert rc == 0 and err == ""


# --------------------------------------------------------------------------- more bad input


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (
            ["simulate", "--controller", "stabilizing", "--realistic", "--camera-latency", "1e4"],
            r"--camera-latency\) must be a finite number >= 0 and <= 1",
        ),
        (["export-controller", "--out", "{tmp}/x", "--max-latency", "1e9"], r"--max-latency"),
        (["design-vhc", "--robust", "--robust-samples", "100000000"], r"<= 1000, got 100000000"),
        (["bench", "--batch", "100000000"], r"`--batch` must be a whole number >= 1 and <= 1e\+06"),
        (["bench", "--batch", "0"], r"`--batch`"),
        (["bench", "--repeats", "0"], r"`--repeats` must be a whole number >= 1"),
        (["bench", "--exported-steps", "-1"], r"`--exported-steps` must be a whole number >= 0"),
        (["simulate", "--duration", "nan"], r"`duration` \(--duration\) must be a finite number"),
    ],
)
def test_more_bad_inputs_get_one_line_before_any_work(capsys, tmp_path, argv, message):
    """What a new user tries: a latency of hours (2.9 GB of observer history at 1e4 s),
    a design over 10^8 plants, a bench of 10^8 runs (refused only after minutes of other
    measurements), a duration that is not a number."""
    import re

    start = time.perf_counter()
    rc, err = run_main(capsys, *(a.format(tmp=tmp_path) for a in argv))
    assert rc == 2 and re.search(message, one_line(err)), err
    assert time.perf_counter() - start < 10
