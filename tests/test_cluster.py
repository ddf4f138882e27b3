"""Studies on executors: task order, dead workers, Dask clusters, per-run seeds."""

from __future__ import annotations

import os
import signal
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from butterfly_robot.cluster import ClusterSettings, run_tasks, study_executor
from butterfly_robot.cluster import _tasks as tasks_module
from butterfly_robot.config import RobotConfig
from butterfly_robot.studies.robustness import RobustnessSpec, run_robustness, run_seeds


def _square(i: int, delay: float = 0.0) -> int:
    if delay:
        time.sleep(delay)
    return i * i


def _die_once(i: int, marker: str) -> int:
    """Kill the worker the first time task ``i`` runs (``marker`` remembers it)."""
    path = Path(marker)
    if i == 3 and not path.exists():
        path.write_text("died")
        os._exit(1)
    return i * i


def _always_die(i: int) -> int:
    if i == 2:
        os._exit(1)
    return i * i


def _raise(i: int) -> int:
    if i == 1:
        raise ValueError("bad input in task 1")
    return i


def test_results_in_task_order_and_progress():
    seen = []
    out = run_tasks(
        _square, [(i, 0.01 * (5 - i)) for i in range(6)], progress=lambda d, n: seen.append(d)
    )
    assert out.results == tuple(i * i for i in range(6)) and out.complete
    assert seen == list(range(1, 7))


def test_a_worker_that_dies_is_replaced_and_its_task_rerun(tmp_path):
    out = run_tasks(_die_once, [(i, str(tmp_path / "m")) for i in range(8)])
    assert (tmp_path / "m").exists()  # the worker did die
    assert out.complete and out.results == tuple(i * i for i in range(8))


def test_a_task_that_kills_every_worker_is_reported_lost():
    out = run_tasks(_always_die, [(i,) for i in range(5)], max_attempts=2)
    assert [t.index for t in out.lost] == [2] and out.lost[0].attempts == 2
    assert "BrokenProcessPool" in out.lost[0].reason
    assert out.results[2] is None
    assert [out.results[i] for i in (0, 1, 3, 4)] == [0, 1, 9, 16]


def test_an_exception_raised_by_a_task_propagates():
    with pytest.raises(ValueError, match="task 1"):
        run_tasks(_raise, [(i,) for i in range(3)])


def test_cluster_settings_are_checked():
    with pytest.raises(ValueError, match="not both"):
        ClusterSettings(scheduler="tcp://h:1", workers=2)
    for bad in (0, -1, 1.5, True):
        with pytest.raises(ValueError, match="workers"):
            ClusterSettings(workers=bad)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="scheduler"):
        ClusterSettings(scheduler=" ")


def test_run_seeds_do_not_depend_on_the_study_size():
    """Run i's draws and noise seed come from child i of the study's SeedSequence."""
    spec = RobustnessSpec(runs=7, seed=11, theta_error=0.05, speed_error=0.1)
    longer = run_seeds(RobustnessSpec(runs=20, seed=11, theta_error=0.05, speed_error=0.1))
    assert run_seeds(spec) == longer[:7]
    draws = np.array([d for d, _ in longer])
    assert np.all(np.abs(draws) <= [0.05, 0.1, 0.05, 0.05, 0.05])
    assert len({s for _, s in longer}) == 20
    other = run_seeds(RobustnessSpec(runs=7, seed=12, theta_error=0.05, speed_error=0.1))
    assert all(a != b for a, b in zip(run_seeds(spec), other, strict=True))


@pytest.fixture
def dask_tasks():
    """Dask workers import functions by name; this module's must travel by value."""
    pytest.importorskip("distributed")
    import cloudpickle

    cloudpickle.register_pickle_by_value(sys.modules[__name__])
    yield
    cloudpickle.unregister_pickle_by_value(sys.modules[__name__])


@pytest.mark.slow
def test_dask_study_equals_the_local_one_with_one_and_two_workers(dask_tasks):
    spec = RobustnessSpec(
        runs=6, seed=5, duration=3.0, theta_error=0.05, mismatch=0.0, loop="continuous"
    )
    local = run_robustness(RobotConfig(), spec)
    for workers in (1, 2):
        seen: list[int] = []
        with study_executor(ClusterSettings(workers=workers)) as ex:
            res = run_robustness(RobotConfig(), spec, executor=ex, progress=_appender(seen))
        assert res.runs == local.runs, workers
        assert seen == list(range(1, 7))


def _appender(seen: list[int]):
    return lambda done, total: seen.append(done)


@pytest.mark.slow
def test_dask_reruns_the_tasks_of_a_killed_worker(dask_tasks):
    import distributed

    with study_executor(ClusterSettings(workers=2)) as ex:
        client = distributed.get_client()
        pids = list(client.run(os.getpid).values())
        # Kill one worker while it runs its first task: the nanny restarts it and the
        # scheduler gives its tasks to a worker again.
        killer = threading.Timer(1.0, os.kill, (pids[0], signal.SIGKILL))
        killer.start()
        try:
            out = run_tasks(_square, [(i, 0.4) for i in range(12)], executor=ex)
        finally:
            killer.cancel()
        assert pids[0] not in client.run(os.getpid).values()  # it did die
    assert out.complete and out.results == tuple(i * i for i in range(12))


def test_an_unreachable_scheduler_is_named(monkeypatch, dask_tasks):
    monkeypatch.setattr(tasks_module, "CONNECT_TIMEOUT_S", 1.0)
    with pytest.raises(ConnectionError, match=r"tcp://127\.0\.0\.1:9"):
        with study_executor(ClusterSettings(scheduler="tcp://127.0.0.1:9")):
            pass


@pytest.mark.slow
def test_a_worker_without_a_compiler_gives_the_same_numbers():
    """Workers build the compiled loop themselves; one without a compiler runs it
    interpreted, and must not change a study's result (docs/decisions.md)."""
    import dataclasses

    from butterfly_robot.control import stabilizer_from_config
    from butterfly_robot.loop import loop_options
    from butterfly_robot.simulation.closed_loop import simulate_closed_loop
    from butterfly_robot.simulation.simulator import on_constraint

    cfg = RobotConfig()
    opts = loop_options(cfg.loop, realistic=True, duration=1.0, mu=0.6, seed=3)
    stab = stabilizer_from_config(cfg, control_rate=opts.control_rate)
    x0 = on_constraint(stab.reduced, 0.0, cfg.launch.varphi_dot)
    x0[0] += 0.01
    runs = [
        simulate_closed_loop(
            stab.robot, stab.controller, x0, dataclasses.replace(opts, compiled=compiled)
        )
        for compiled in (True, False)
    ]
    np.testing.assert_array_equal(runs[0].u, runs[1].u)
    np.testing.assert_array_equal(runs[0].states, runs[1].states)
