"""The exported C controller: strict build, software in the loop, safe states, line protocol.

The export is of examples/recommended_defaults.toml (a motion the realistic loop
holds). Equality with the package's own loop is exact: both evaluate the same
generated expressions in the same order (``control/observer.py``, ``ekf_functions``).
"""

from __future__ import annotations

import math
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from conftest import run_sanitized_main

from butterfly_robot.compiled import compiler
from butterfly_robot.config import load_config
from butterfly_robot.control import stabilizer_from_config
from butterfly_robot.deploy import (
    EXPORT_FILES,
    ExportedController,
    build_program,
    export_controller,
    sources_from_config,
)
from butterfly_robot.loop import loop_options
from butterfly_robot.simulation import on_constraint
from butterfly_robot.simulation.closed_loop import simulate_closed_loop

pytestmark = pytest.mark.skipif(compiler() is None, reason="needs a C compiler")

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "examples" / "recommended_defaults.toml"


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    cfg = load_config(CONFIG)
    folder = tmp_path_factory.mktemp("export") / "ctrl"
    folder.mkdir()
    stab = stabilizer_from_config(cfg, control_rate=1000.0)
    # One design for the export and the Python loop (export_controller: the CLI test).
    sources_from_config(cfg, stabilizer=stab).write(folder)
    x0 = on_constraint(stab.reduced, cfg.launch.varphi, cfg.launch.varphi_dot)
    return cfg, folder, stab, x0


class Recording:
    """An ExportedController that keeps what it was fed and what it answered."""

    def __init__(self, inner: ExportedController) -> None:
        self.inner = inner
        self.folder = inner.folder
        self.control_rate = inner.control_rate
        self.encoder_counts = inner.encoder_counts
        self.inputs: list[tuple[float, float, tuple[float, float, float] | None]] = []
        self.torques: list[float] = []

    def init(self, x0=None) -> int:
        return self.inner.init(x0)

    def step_torque(self, t, counts, camera=None) -> float:
        u = self.inner.step_torque(t, counts, camera)
        self.inputs.append((t, counts, camera))
        self.torques.append(u)
        return u

    @property
    def last_status(self) -> int:
        return self.inner.last_status


def _sil(setup, duration, recording=False, **kw):
    cfg, folder, stab, x0 = setup
    opts = loop_options(cfg.loop, realistic=True, duration=duration, sample_dt=1e-3, mu=0.6, **kw)
    ex = ExportedController(folder)
    ctl = Recording(ex) if recording else ex
    c = simulate_closed_loop(stab.robot, stab.controller, x0, opts, exported=ctl)
    py = simulate_closed_loop(stab.robot, stab.controller, x0, opts)
    return py, c, ctl


def test_export_writes_every_file_and_compiles_strictly(setup):
    _, folder, _, _ = setup
    names = {p.name for p in folder.iterdir() if not p.name.startswith(".")}
    assert names == set(EXPORT_FILES)
    # -std=c99 -Wall -Wextra -Werror -pedantic: a warning anywhere fails the build.
    cc = compiler()
    for src in ("bfr_controller.c", "main.c"):
        proc = subprocess.run(
            [
                cc,
                "-std=c99",
                "-Wall",
                "-Wextra",
                "-Werror",
                "-pedantic",
                "-fsyntax-only",
                "-I",
                str(folder),
                str(folder / src),
            ],
            capture_output=True,
            text=True,
        )
        assert proc.returncode == 0, proc.stderr
    # Only libm: no allocation in the hand-written code.
    text = (folder / "bfr_controller.c").read_text() + (folder / "bfr_numerics.c").read_text()
    for call in ("malloc(", "calloc(", "realloc(", "free("):
        assert call not in text


def test_sil_torques_equal_the_python_loop(setup):
    py, c, _ = _sil(setup, 2.0)
    assert c.status == py.status == "completed"
    assert np.array_equal(c.u, py.u)  # the same arithmetic: equal, not close
    assert np.max(np.abs(c.u)) > 1e-3  # and not trivially (zero torque)


def test_sil_compiled_end_to_end_equals_the_calls_tick_by_tick(setup):
    """Software in the loop in one library (the exported sources with the loop's driver)
    gives what calling the exported library tick by tick gives, safe state included: a
    launch too slow for the orbit rolls back, and the controller latches its fault."""
    cfg, folder, stab, x0 = setup
    slow = x0.copy()
    slow[2:] *= 0.3
    seen = []
    for start in (x0, slow):
        opts = loop_options(
            cfg.loop, realistic=True, duration=2.0, mu=0.6, record_measurements=True
        )
        native = simulate_closed_loop(
            stab.robot, stab.controller, start, opts, exported=ExportedController(folder)
        )
        ticks = simulate_closed_loop(
            stab.robot, stab.controller, start, opts, exported=Recording(ExportedController(folder))
        )
        assert (native.status, native.message) == (ticks.status, ticks.message)
        np.testing.assert_array_equal(native.states, ticks.states)
        np.testing.assert_array_equal(native.u, ticks.u)
        np.testing.assert_array_equal(native.measurements.torque, ticks.measurements.torque)
        assert native.metadata["exported_controller"] == ticks.metadata["exported_controller"]
        seen.append(native.metadata["exported_controller"]["status_seen"])
    assert "rolled_back" in seen[1] and "rolled_back" not in seen[0], seen


@pytest.mark.slow
def test_sil_twenty_seconds_equal_and_sanitized_main_agrees(setup, tmp_path):
    py, c, rec = _sil(setup, 20.0, recording=True)
    assert np.max(np.abs(c.u - py.u)) <= 1e-12
    # The line-protocol program, built with AddressSanitizer and UBSan, fed the same
    # measurements, answers the same torques without a report.
    exe = build_program(setup[1], tmp_path / "bfr_main_asan", sanitize=True)
    assert run_sanitized_main(exe, rec.inputs) == rec.torques


@pytest.mark.slow
def test_sil_ten_minutes_equals_the_package_loop_and_stays_near_the_orbit(tmp_path):
    """The README's ten-minute run of examples/robust_orbit.toml with the exported C
    controller in the loop gives the package loop's torques exactly, rolls one way
    without slipping, and stays near the orbit.

    Whether it is `held` is not asserted: over its last period |I| sits within a few
    per cent of its tolerance (1.078 of 1.125 on one machine, 1.164 on another, 1.134
    with the loop compiled end to end), and
    which side a single ten-minute sample path ends on changes with the last bit of
    any result, and that differs between machines (docs/stabilization.md).
    """
    from butterfly_robot.simulation.verdict import judge

    cfg = load_config(ROOT / "examples" / "robust_orbit.toml")
    stab = stabilizer_from_config(cfg, control_rate=1000.0)
    x0 = on_constraint(stab.reduced, cfg.launch.varphi, cfg.launch.varphi_dot)
    folder = tmp_path / "ctrl"
    folder.mkdir()
    sources_from_config(cfg, stabilizer=stab).write(folder)
    opts = loop_options(cfg.loop, realistic=True, duration=600.0, mu=0.6)
    res = simulate_closed_loop(
        stab.robot, stab.controller, x0, opts, exported=ExportedController(folder)
    )
    package = simulate_closed_loop(stab.robot, stab.controller, x0, opts)
    np.testing.assert_array_equal(res.u, package.u)
    # No safe state latched in ten minutes: only the first frame, older than the filter.
    assert res.metadata["exported_controller"]["status_seen"] == ["camera_rejected"]
    verdict = judge(
        res,
        stab.reduced,
        (cfg.launch.varphi, cfg.launch.varphi_dot),
        cfg.hold,
        torque_limit=opts.torque_limit,
    )
    assert res.status == "completed" and verdict.rolled_one_way, verdict
    y, y_dot, big_i = verdict.last_period_max
    assert y <= verdict.limits[0] and y_dot <= verdict.limits[1], verdict
    assert big_i <= 1.1 * verdict.limits[2], verdict


def test_line_protocol_main_matches_the_library(setup, tmp_path):
    _, _, rec = _sil(setup, 0.3, recording=True)
    # -O0 builds fastest; without FMA contraction the numbers do not depend on it.
    exe = build_program(setup[1], tmp_path / "bfr_main", optimize="-O0")
    lines = ["# comment", ""]
    for t, counts, cam in rec.inputs:
        extra = "" if cam is None else " " + " ".join(repr(v) for v in cam)
        lines.append(f"{t!r} {counts!r}{extra}")
    lines.insert(5, "0.1 not-a-number")
    proc = subprocess.run([str(exe)], input="\n".join(lines) + "\n", capture_output=True, text=True)
    # The malformed line is reported with its number and counted; the rest run on.
    assert proc.returncode == 3
    assert "line 6:" in proc.stderr and "1 malformed line(s)" in proc.stderr
    torques = [float(line.split()[1]) for line in proc.stdout.splitlines()]
    assert torques == rec.torques


@pytest.fixture
def ctl(setup):
    c = ExportedController(setup[1])
    assert c.init() == 0
    return c


def test_camera_silent_gives_the_safe_torque(ctl):
    h = 1.0 / ctl.control_rate
    outs = [ctl.step(k * h, 0.0) for k in range(80)]
    timeout = ctl.description["settings"]["camera_timeout"]
    lost = [o for k, o in enumerate(outs) if "camera_lost" in o.faults]
    assert lost and all(o.torque == 0.0 for o in lost)
    first = next(k for k, o in enumerate(outs) if o.faults)
    assert first * h == pytest.approx(timeout, abs=1.5 * h)
    # Latched: a frame later does not bring the torque back before bfr_init.
    out = ctl.step(80 * h, 0.0, (80 * h, 0.0, 0.09))
    assert out.torque == 0.0 and "camera_lost" in out.faults


def test_nan_encoder_is_a_latched_input_fault(ctl):
    ctl.step(0.0, 0.0)
    out = ctl.step(1e-3, math.nan)
    assert out.faults == ["bad_input"] and out.torque == 0.0
    out = ctl.step(2e-3, 3.0)  # good again, still faulted until bfr_init
    assert out.faults == ["bad_input"] and out.torque == 0.0
    assert ctl.init() == 0
    assert ctl.step(0.0, 0.0).faults == []


def test_reversed_ball_gives_the_safe_torque(ctl, setup):
    x0 = setup[3].copy()
    x0[3] = -x0[3]  # the ball rolls the other way
    x0[2] = -x0[2]
    assert ctl.init(x0) == 0
    out = ctl.step(0.0, 0.0)
    assert "rolled_back" in out.faults and out.torque == 0.0


def test_huge_and_non_finite_values(ctl):
    h = 1e-3
    ctl.step(0.0, 0.0)
    # A camera sample far outside the frame is ignored, with a warning, not a fault.
    out = ctl.step(h, 0.0, (0.0, 1e6, 0.08))
    assert out.status & 512 and not out.faults
    out = ctl.step(2 * h, 0.0, (h, math.inf, 0.08))
    assert out.status & 512 and not out.faults
    assert math.isfinite(out.torque) and abs(out.torque) <= ctl.torque_limit
    # Encoder counts beyond 2^53 and time that does not advance are input faults.
    out = ctl.step(3 * h, 1e300)
    assert "bad_input" in out.faults and out.torque == 0.0
    ctl.init()
    ctl.step(0.0, 0.0)
    assert "bad_input" in ctl.step(0.0, 0.0).faults


def test_torque_is_clamped_far_from_the_orbit(ctl, setup):
    x0 = setup[3].copy()
    x0[0] += 0.3  # 0.3 rad off the VHC: the feedback asks for more than the motor has
    ctl.init(x0)
    out = ctl.step(0.0, round(x0[0] / (2 * math.pi / ctl.encoder_counts)))
    assert out.status & 256 and abs(out.torque) == ctl.torque_limit


def test_two_contexts_are_independent(setup):
    a, b = ExportedController(setup[1]), ExportedController(setup[1])
    alone = ExportedController(setup[1])
    for c in (a, b, alone):
        c.init()
    for k in range(50):
        ua = a.step_torque(k * 1e-3, float(k))
        b.step_torque(k * 1e-3, float(-3 * k))  # another robot, other readings
        assert ua == alone.step_torque(k * 1e-3, float(k))


def test_export_refuses_a_loop_without_camera(tmp_path):
    from butterfly_robot.config import RobotConfig

    cfg = RobotConfig(loop={"camera_rate_hz": 0})
    with pytest.raises(ValueError, match="camera"):
        export_controller(cfg, tmp_path / "x")
    assert not (tmp_path / "x").exists()


def test_cli_export_refuses_to_overwrite(tmp_path):
    from butterfly_robot.cli.main import main

    out = tmp_path / "c"
    assert main(["export-controller", "--config", str(CONFIG), "--out", str(out), "--json"]) == 0
    # Refuses to write over it without --force, and the folder stays whole.
    assert main(["export-controller", "--config", str(CONFIG), "--out", str(out)]) != 0
    assert {p.name for p in out.iterdir() if not p.name.startswith(".")} == set(EXPORT_FILES)


@pytest.mark.slow
@pytest.mark.skipif(shutil.which("make") is None, reason="needs make")
def test_the_exported_makefile_builds(setup, tmp_path):
    folder = tmp_path / "c"
    shutil.copytree(setup[1], folder)
    proc = subprocess.run(["make", "-s", "-C", str(folder)], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    for name in ("libbfr_controller.a", "libbfr_controller.so", "bfr_main"):
        assert (folder / name).is_file()


@pytest.mark.slow
def test_bench_times_the_exported_step():
    from butterfly_robot.perf.exported_step import bench_exported_step

    res = bench_exported_step(load_config(CONFIG), steps=20_000, seconds=0.5)
    assert res["steps"] == 20_000
    assert 0 < res["median_us"] <= res["p999_us"]
    assert res["context_bytes"] > 1000
