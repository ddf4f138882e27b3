"""Reliability: the user's files survive every flag, faults end in one line and an exit
code, and a kill at any instant leaves one complete version of an output."""

from __future__ import annotations

import json
import os
import signal
import stat
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from butterfly_robot.cli.main import main
from butterfly_robot.errors import OutputPathError
from butterfly_robot.io import MANIFEST, atomic_write_text, prepare_output_dir, write_folder

CLI = [sys.executable, "-m", "butterfly_robot.cli.main"]


def user_files(folder: Path) -> dict[str, bytes]:
    """A user's folder: a document and a sub-folder with data, none written by the package."""
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "thesis.docx").write_bytes(b"my thesis")
    (folder / "sub").mkdir(exist_ok=True)
    (folder / "sub" / "data.csv").write_bytes(b"t,x\n0,1\n")
    return snapshot(folder)


def snapshot(folder: Path) -> dict[str, bytes]:
    return {
        p.relative_to(folder).as_posix(): p.read_bytes()
        for p in sorted(folder.rglob("*"))
        if p.is_file()
    }


def simulate_into(out: str, *extra: str) -> int:
    return main(["simulate", "--duration", "0.05", "--json", "--out", out, *extra])


# --------------------------------------------------------------------------- data loss


@pytest.mark.parametrize("target", [".", "..", "./", "sub/..", "/", "~"])
def test_force_refuses_the_current_home_and_root_folders(tmp_path, monkeypatch, capsys, target):
    """`--out . --force` once deleted every file in the current folder: now it is refused
    before any work, and every file stays."""
    work = tmp_path / "work"
    before = user_files(work)
    monkeypatch.chdir(work)
    monkeypatch.setenv("HOME", str(work))
    assert simulate_into(target, "--force") == 2
    err = capsys.readouterr().err
    assert "is refused" in err
    assert snapshot(work) == before


def test_force_refuses_a_folder_with_files_the_package_did_not_write(tmp_path, capsys):
    out = tmp_path / "userdir"
    before = user_files(out)
    assert simulate_into(str(out), "--force") == 2
    err = capsys.readouterr().err
    assert "holds 2 file(s) the package did not write (sub/data.csv, thesis.docx)" in err
    assert snapshot(out) == before


def test_without_force_a_non_empty_folder_is_refused(tmp_path, capsys):
    out = tmp_path / "userdir"
    before = user_files(out)
    assert simulate_into(str(out)) == 2
    assert "--force" in capsys.readouterr().err
    assert snapshot(out) == before


def test_force_replaces_the_package_output_and_nothing_else(tmp_path, capsys):
    out = tmp_path / "run"
    assert simulate_into(str(out)) == 0
    first = json.loads((out / "run.json").read_text())
    assert simulate_into(str(out), "--force") == 0
    capsys.readouterr()
    assert json.loads((out / "run.json").read_text())["summary"]["t_end_s"] == 0.05
    assert first["summary"]["t_end_s"] == 0.05
    listed = json.loads((out / MANIFEST).read_text())["files"]
    assert sorted(listed) == ["run.csv", "run.json", "run.npz"]
    # Nothing is left beside it: no hidden .new / .old folders.
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]


def test_a_user_file_added_to_a_package_folder_blocks_force(tmp_path, capsys):
    out = tmp_path / "run"
    assert simulate_into(str(out)) == 0
    (out / "notes.txt").write_text("mine")
    assert simulate_into(str(out), "--force") == 2
    assert "notes.txt" in capsys.readouterr().err
    assert (out / "notes.txt").read_text() == "mine"
    assert (out / "run.csv").exists()


def test_a_file_that_appears_during_the_work_is_not_deleted(tmp_path):
    """The emptiness check runs again at the swap: a file created meanwhile survives, and
    the new output is kept aside, not lost."""
    out = tmp_path / "report"

    def writer(folder: Path) -> None:
        (folder / "index.html").write_text("new")
        out.mkdir()
        (out / "yours.txt").write_text("created during the run")

    with pytest.raises(OutputPathError, match=r"The new output is kept in") as info:
        write_folder(out, writer, force=False)
    assert (out / "yours.txt").read_text() == "created during the run"
    kept = Path(str(info.value).split("kept in ")[1].strip("'"))
    assert (kept / "index.html").read_text() == "new"


def test_a_symlinked_out_is_refused(tmp_path, capsys):
    real = tmp_path / "real"
    before = user_files(real)
    (tmp_path / "link").symlink_to(real)
    assert simulate_into(str(tmp_path / "link"), "--force") == 2
    assert "symbolic link" in capsys.readouterr().err
    assert snapshot(real) == before


def test_a_missing_parent_is_not_created(tmp_path, capsys):
    assert simulate_into(str(tmp_path / "a" / "b")) == 2
    assert "does not exist; create it first" in capsys.readouterr().err
    assert not (tmp_path / "a").exists()


@pytest.mark.parametrize(
    "argv",
    [
        ["plan", "--export-csv", "{f}"],
        ["plan", "--export-json", "{f}"],
        ["animate", "--run", "{run}", "--out", "{f}"],
    ],
)
def test_exports_never_overwrite_a_file(tmp_path, capsys, argv):
    run = tmp_path / "r"
    assert simulate_into(str(run)) == 0
    f = tmp_path / ("robot.gif" if "animate" in argv else "mine.csv")
    f.write_bytes(b"precious")
    args = [a.format(f=f, run=run / "run.json") for a in argv]
    assert main(args) == 2
    assert "does not overwrite files" in capsys.readouterr().err
    assert f.read_bytes() == b"precious"


def test_design_export_never_overwrites_and_is_refused_before_the_design(
    tmp_path, monkeypatch, capsys
):
    """`design-vhc --export FILE` onto an existing file: refused before the minute of
    optimization (the design is never called), and the file is untouched."""
    import butterfly_robot.planning.design as design

    def no_design(*a, **k):
        raise AssertionError("the design ran before the export path was checked")

    monkeypatch.setattr(design, "design_vhc", no_design)
    f = tmp_path / "mine.toml"
    f.write_bytes(b"precious")
    assert main(["design-vhc", "--export", str(f)]) == 2
    assert "does not overwrite files" in capsys.readouterr().err
    assert f.read_bytes() == b"precious"


def test_export_into_a_missing_folder_is_refused(tmp_path, capsys):
    assert main(["plan", "--export-csv", str(tmp_path / "nope" / "orbit.csv")]) == 2
    assert "does not exist; create it first" in capsys.readouterr().err


def test_outputs_get_the_users_umask(tmp_path, capsys):
    old = os.umask(0o022)
    try:
        out = tmp_path / "run"
        assert simulate_into(str(out)) == 0
        atomic_write_text(tmp_path / "x.txt", "x")
    finally:
        os.umask(old)
    assert stat.S_IMODE(out.stat().st_mode) == 0o755
    for p in [*out.iterdir(), tmp_path / "x.txt"]:
        assert stat.S_IMODE(p.stat().st_mode) == 0o644, p


def test_reproduce_checks_a_read_only_target_before_the_study(tmp_path, capsys):
    if os.geteuid() == 0:
        pytest.skip("root writes into read-only folders")
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    start = time.perf_counter()
    assert main(["reproduce", "--quick", "--out", str(ro / "report")]) == 3
    assert time.perf_counter() - start < 5


def test_reproduce_refuses_before_the_study(tmp_path, monkeypatch, capsys):
    """The refusal comes first: no minute of work is thrown away (the study is not run)."""
    import importlib

    rep = importlib.import_module("butterfly_robot.report.reproduce")

    def no_study(*a, **k):
        raise AssertionError("the study ran before the output was checked")

    monkeypatch.setattr(rep, "run_study", no_study)
    before = user_files(tmp_path / "mine")
    assert main(["reproduce", "--quick", "--out", str(tmp_path / "mine"), "--force"]) == 2
    assert snapshot(tmp_path / "mine") == before


_KILLER = textwrap.dedent(
    """
    import os, sys
    from pathlib import Path
    import butterfly_robot.io as bio

    out, when = Path(sys.argv[1]), sys.argv[2]
    if when == "before_swap":
        bio._swap_in = lambda new, target, force: os._exit(9)
    elif when == "before_delete":
        bio._remove_owned = lambda old: os._exit(9)
    elif when == "between_renames":
        bio._exchange = lambda a, b: False
        real_rename = os.rename
        calls = []
        def rename(a, b):
            calls.append(1)
            real_rename(a, b)
            if len(calls) == 1:
                os._exit(9)
        bio.os.rename = rename

    def write(folder):
        (folder / "a.txt").write_text("new a")
        (folder / "b.txt").write_text("new b")

    bio.write_folder(out, write, force=True)
    """
)


@pytest.mark.parametrize("when", ["before_swap", "before_delete", "between_renames"])
def test_a_kill_at_the_swap_leaves_one_complete_version(tmp_path, when):
    """Killed before the swap: the old version is whole at the target. Killed after it:
    the new one is. Without an atomic exchange, killed between the two renames: both
    versions are whole on disk, the old one under a hidden name beside the target."""
    out = tmp_path / "out"

    def old(folder: Path) -> None:
        (folder / "a.txt").write_text("old a")
        (folder / "b.txt").write_text("old b")

    write_folder(out, old, force=False)
    proc = subprocess.run([sys.executable, "-c", _KILLER, str(out), when], capture_output=True)
    assert proc.returncode == 9, proc.stderr.decode()
    versions = []
    for folder in [out, *tmp_path.glob(".out.*")]:
        files = snapshot(folder) if folder.is_dir() else {}
        content = {k: v for k, v in files.items() if k != MANIFEST}
        versions.append(content)
    complete = [{"a.txt": b"old a", "b.txt": b"old b"}, {"a.txt": b"new a", "b.txt": b"new b"}]
    if when == "before_swap":
        assert versions[0] == complete[0]
    elif when == "before_delete":
        assert versions[0] == complete[1]
    else:
        assert complete[0] in versions and complete[1] in versions


def test_prepare_output_dir_returns_an_absolute_path(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert prepare_output_dir("fresh", force=False) == tmp_path / "fresh"


# --------------------------------------------------------------------------- faults


def run_cli(*args: str, env: dict[str, str] | None = None, **kw) -> subprocess.CompletedProcess:
    full = {**os.environ, **(env or {})}
    return subprocess.run([*CLI, *args], capture_output=True, text=True, env=full, **kw)


def test_closed_pipe_is_quiet_and_exits_141():
    """The reader is gone before the command prints (as `plan | head -1` can be): exit
    141 and no traceback. The read end is closed first, so the write always fails."""
    read_end, write_end = os.pipe()
    os.close(read_end)
    proc = subprocess.run(
        [*CLI, "plan"], stdout=write_end, stderr=subprocess.PIPE, text=True, check=False
    )
    os.close(write_end)
    assert proc.returncode == 141
    assert proc.stderr == ""


def test_ctrl_c_ends_promptly_with_130(tmp_path):
    """SIGINT during a long realistic run: one line on stderr, exit 130, within seconds."""
    # The longest run the CLI stores (10^6 samples); the signal goes once it reports
    # progress, so however fast the machine the run is under way and far from its end.
    cmd = [*CLI, "simulate", "--controller", "stabilizing", "--realistic"]
    proc = subprocess.Popen(
        [*cmd, "--duration", "10000", "--progress", "--json"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    assert proc.stderr is not None
    first = proc.stderr.readline()
    sent = time.perf_counter()
    proc.send_signal(signal.SIGINT)
    _, rest = proc.communicate(timeout=30)
    err = first + rest
    assert time.perf_counter() - sent < 3
    assert proc.returncode == 130
    assert "interrupted" in err and "Traceback" not in err


def test_read_only_target_is_one_line_and_exit_3(tmp_path):
    if os.geteuid() == 0:
        pytest.skip("root writes into read-only folders")
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    proc = run_cli("simulate", "--duration", "0.05", "--out", str(ro / "x"))
    assert proc.returncode == 3 and "Traceback" not in proc.stderr


def test_a_truncated_cached_library_is_rebuilt(tmp_path):
    """The cache heals: a truncated library fails its checksum and is built again."""
    from butterfly_robot.compiled import compiler

    if compiler() is None:
        pytest.skip("needs a C compiler to build the library at all")
    env = {"BUTTERFLY_ROBOT_CACHE": str(tmp_path / "cache")}
    first = run_cli("simulate", "--duration", "0.2", "--json", env=env)
    assert first.returncode == 0, first.stderr
    libs = list((tmp_path / "cache").rglob("bfr_native_*.so"))
    assert libs
    for lib in libs:
        with open(lib, "r+b") as fh:
            fh.truncate(1000)
    again = run_cli("simulate", "--duration", "0.2", "--json", env=env)
    assert again.returncode == 0, again.stderr
    assert json.loads(again.stdout)["t_end_s"] == json.loads(first.stdout)["t_end_s"]
    assert all(lib.stat().st_size > 1000 for lib in libs)


@pytest.mark.parametrize("fault", ["read_only_cache", "file_as_cache", "failing_compiler"])
def test_a_broken_compiled_route_falls_back_with_one_warning(tmp_path, fault):
    cache = tmp_path / "cache"
    env = {"BUTTERFLY_ROBOT_CACHE": str(cache)}
    if fault == "file_as_cache":
        cache.write_text("not a folder")
    elif fault == "read_only_cache":
        if os.geteuid() == 0:
            pytest.skip("root writes into read-only folders")
        cache.mkdir()
        cache.chmod(0o555)
    else:
        env["CC"] = "/bin/false"
    proc = run_cli("simulate", "--duration", "0.2", "--json", env=env)
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout)["status"] == "completed"
    warnings = [ln for ln in proc.stderr.splitlines() if "running interpreted" in ln]
    assert len(warnings) == 1, proc.stderr
    forced = run_cli("simulate", "--duration", "0.2", "--compiled", env=env)
    assert forced.returncode == 3
    assert "the compiled route was asked for" in forced.stderr
    assert "Traceback" not in forced.stderr


def test_help_says_where_the_cache_lives():
    proc = run_cli("--help", env={"BUTTERFLY_ROBOT_CACHE": "/some/where"})
    assert "/some/where" in proc.stdout


def test_without_a_compiler_the_default_runs_interpreted(robot, reduced, monkeypatch, tmp_path):
    # Runs on every machine: it only pretends there is no compiler.
    from butterfly_robot.simulation import FeedForward, SimulationOptions, on_constraint, simulate

    """compiled=None falls back to CasADi's virtual machine and SciPy when no C compiler
    is found; compiled=True then says what is missing."""
    monkeypatch.setattr("butterfly_robot.compiled.compiler", lambda: None)
    monkeypatch.setattr("butterfly_robot.simulation._native._MEMO._items", [])
    monkeypatch.setenv("BUTTERFLY_ROBOT_CACHE", str(tmp_path / "empty-cache"))
    x0 = on_constraint(reduced, 0.0, 4.3)
    res = simulate(
        robot, FeedForward(reduced), x0, SimulationOptions(duration=0.5), reduced=reduced
    )
    assert res.success and res.metadata["solver"]["route"] == "scipy DOP853"
    with pytest.raises(RuntimeError, match="no C compiler"):
        simulate(robot, FeedForward(reduced), x0, SimulationOptions(duration=0.5, compiled=True))


def test_an_unwritable_target_is_one_line_and_exit_3(tmp_path, monkeypatch, capsys):
    """A read-only or full file system (simulated: root ignores permission bits) ends
    in one line and exit code 3, before any work."""
    import errno

    import butterfly_robot.io as bio

    def refuse(*a, **k):
        raise OSError(errno.EROFS, "Read-only file system", str(tmp_path))

    monkeypatch.setattr(bio.tempfile, "mkdtemp", refuse)
    assert main(["reproduce", "--quick", "--out", str(tmp_path / "r")]) == 3
    err = capsys.readouterr().err
    assert err.strip().count("\n") == 0 and "Read-only file system" in err


def test_animate_draws_the_robot_the_run_was_made_on(tmp_path, capsys):
    """A run on a circle is drawn as a circle, from its own recorded parameters."""
    from butterfly_robot.config import RobotConfig
    from butterfly_robot.simulation import SimulationResult

    cfg = tmp_path / "circle.toml"
    cfg.write_text('[frame]\nshape = "circle"\nradius = 0.1\n[vhc]\nc = 0.0\n')
    out = tmp_path / "run"
    assert main(["simulate", "--config", str(cfg), "--duration", "0.2", "--out", str(out)]) == 0
    run = SimulationResult.load(out / "run.json")
    assert RobotConfig.from_dict(run.metadata["parameters"]).params.shape.name == "circle"
    assert main(["animate", "--run", str(out / "run.json"), "--out", str(tmp_path / "a.html")]) == 0
    # With a --config of another robot (or a missing one) the call is refused, not drawn.
    other = tmp_path / "b.toml"
    argv = ["animate", "--run", str(out / "run.json"), "--config", str(other)]
    assert main([*argv, "--out", str(tmp_path / "b.html")]) == 2
    other.write_text("[ball]\nmass = 0.003\n")
    rc = main([*argv, "--out", str(tmp_path / "b.html")])
    assert rc == 2 and "another robot" in capsys.readouterr().err


# --------------------------------------------------------------------------- nonsense


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["simulate", "--rtol", "1"], r"`rtol` must be a finite number >= 1e-13 and <= 0.001"),
        (["simulate", "--duration", "1e9"], r"stores 1e\+11 samples .* more than 1e\+06"),
        (["simulate", "--mu", "-1"], r"`mu` must be a finite number >= 0"),
        (
            ["simulate", "--controller", "stabilizing", "--realistic", "--mu", "nan"],
            r"`mu` \(--mu\) must be a finite number >= 0, got nan",
        ),
        (
            ["simulate", "--controller", "stabilizing", "--realistic", "--rtol", "1e-6"],
            r"--rtol sets the ideal loop's integrator",
        ),
        (
            ["simulate", "--controller", "stabilizing", "--realistic", "--torque-limit", "0.05"],
            r"use --saturation NM",
        ),
        (
            ["simulate", "--controller", "stabilizing", "--realistic", "--mismatch", "0.7"],
            r"`loop.mismatch_ball_mass` \(--mismatch\) must be a finite number > -0.5",
        ),
        (
            ["simulate", "--controller", "stabilizing", "--camera-rate", "-3"],
            r"`camera_rate` \(`loop.camera_rate_hz`, --camera-rate\)",
        ),
        (["plan", "--points", "2"], r"`points` must be a whole number >= 51"),
        (["analyze-vhc", "--points", "100000000"], r"`points` must be a whole number >= 2 and"),
    ],
)
def test_nonsense_is_refused_with_the_setting_named(capsys, argv, message):
    import re

    assert main(argv) == 2
    err = capsys.readouterr().err
    assert re.search(message, err), err


def test_the_realistic_loop_honours_no_contact_check():
    """--no-contact-check reaches the sampled loop: a run that loses contact goes on."""
    from butterfly_robot.config import load_config
    from butterfly_robot.control import stabilizer_from_config
    from butterfly_robot.loop import LoopOptions
    from butterfly_robot.simulation import on_constraint
    from butterfly_robot.simulation.closed_loop import simulate_closed_loop

    stab = stabilizer_from_config(load_config(None))
    x0 = on_constraint(stab.reduced, 0.0, 4.3)
    x0 = on_constraint(stab.reduced, 0.0, 14.0)  # too fast: the orbit leaves the frame
    kw = {"duration": 1.0}
    lost = simulate_closed_loop(stab.robot, stab.controller, x0, LoopOptions(**kw))
    kept = simulate_closed_loop(
        stab.robot, stab.controller, x0, LoopOptions(check_contact=False, **kw)
    )
    assert lost.status == "contact_lost" and np.min(lost.normal_force) <= 0
    # Without the check the run goes on past F_n <= 0 (until the state diverges).
    assert kept.status in ("completed", "failed")
    assert kept.t[-1] > lost.t[-1]


def test_options_name_their_argument_and_take_numpy_scalars():
    from butterfly_robot.simulation import SimulationOptions

    with pytest.raises(ValueError, match=r"`mu` must be a finite number >= 0, got '0.5'"):
        SimulationOptions(mu="0.5")
    with pytest.raises(ValueError, match=r"`method` must be one of DOP853"):
        SimulationOptions(method="Euler")
    opts = SimulationOptions(duration=np.float32(4.0), rtol=np.float64(1e-8))
    assert opts.duration == 4.0 and type(opts.duration) is float


@pytest.mark.skipif(not Path("/proc/self/cmdline").exists(), reason="needs /proc")
def test_ctrl_c_during_reproduce_leaves_no_process_and_no_folder(tmp_path):
    """SIGINT while the recommended motion's design runs beside the configured motion's
    steps, in a forked child with a pool of its own: exit 130, and within seconds no
    process of the command is left (forked processes keep its command line) and no
    report folder is there."""
    out = tmp_path / "report_interrupted"
    proc = subprocess.Popen(
        [*CLI, "reproduce", "--out", str(out)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    assert proc.stderr is not None
    # The design starts with the study: by the step "stabilized" its pool is at work.
    lines = []
    while True:
        line = proc.stderr.readline()
        lines.append(line)
        if "stabilized" in line or not line:
            break
    proc.send_signal(signal.SIGINT)
    _, rest = proc.communicate(timeout=30)
    assert proc.returncode == 130, "".join(lines) + rest
    assert "Traceback" not in rest

    def ours() -> list[str]:
        found = []
        for cmdline in Path("/proc").glob("[0-9]*/cmdline"):
            try:
                text = cmdline.read_bytes().replace(b"\0", b" ").decode(errors="replace")
            except OSError:
                continue
            if str(out) in text:
                found.append(f"{cmdline.parent.name}: {text}")
        return found

    deadline = time.perf_counter() + 10
    while ours() and time.perf_counter() < deadline:
        time.sleep(0.2)
    assert ours() == []
    assert not out.exists()
