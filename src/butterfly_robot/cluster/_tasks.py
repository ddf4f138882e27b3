"""Run independent tasks on an executor; see :mod:`butterfly_robot.cluster`."""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Executor, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

from butterfly_robot._interrupt import check as check_interrupt
from butterfly_robot._interrupt import ignore_in_worker
from butterfly_robot.errors import MissingExtraError

#: How often one task is submitted before it is reported lost (its worker died each time).
MAX_ATTEMPTS = 3
#: Tasks in flight per worker: enough that no worker waits for its next task, few enough
#: that a study of 10^6 tasks never holds more than a window of them (submitted tasks
#: and their futures) at once.
TASKS_PER_WORKER = 4
#: Fewest tasks in flight, whatever the executor reports (a Dask scheduler whose
#: workers are still starting reports none).
MIN_IN_FLIGHT = 16
#: Most Dask ``LocalCluster`` workers per core this process may use: one a core is the
#: fastest (each run holds its core); a second may hide a worker's start-up; more only
#: share the cores, while each costs a process and a scratch folder (1000 workers on 2
#: cores ran out of memory and left about 180 folders behind).
WORKERS_PER_CORE = 2
#: Seconds to wait for a Dask scheduler to answer before giving up.
CONNECT_TIMEOUT_S = 30.0


def usable_cores() -> int:
    """Cores this process may run on (its CPU affinity where the system tells it)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def max_local_workers() -> int:
    """Largest ``LocalCluster`` a study may start: :data:`WORKERS_PER_CORE` a core."""
    return WORKERS_PER_CORE * usable_cores()


@dataclass(frozen=True)
class ClusterSettings:
    """Where the runs go. Both ``None``: the local process pool.

    Attributes
    ----------
    scheduler : str or None
        Address of a running Dask scheduler (``tcp://host:8786``).
    workers : int or None
        Start a Dask ``LocalCluster`` with this many worker processes (one thread each)
        for the study, and close it afterwards.
    """

    scheduler: str | None = None
    workers: int | None = None

    def __post_init__(self) -> None:
        if self.scheduler is not None and self.workers is not None:
            raise ValueError(
                "give `scheduler` (a running cluster) or `workers` (a LocalCluster started "
                "for the study), not both"
            )
        if self.workers is not None and (
            not isinstance(self.workers, int) or isinstance(self.workers, bool) or self.workers < 1
        ):
            raise ValueError(f"`workers` (--workers) must be an integer >= 1, got {self.workers!r}")
        if self.workers is not None and self.workers > max_local_workers():
            raise ValueError(
                f"`workers` (--workers) = {self.workers} is more than {max_local_workers()}, "
                f"{WORKERS_PER_CORE} per core of the {usable_cores()} this process may use "
                "(WORKERS_PER_CORE): more workers only share the cores; give at most "
                f"{max_local_workers()}, or --scheduler ADDRESS for a larger cluster"
            )
        if self.scheduler is not None and not (
            isinstance(self.scheduler, str) and self.scheduler.strip()
        ):
            raise ValueError(
                f"`scheduler` must be an address such as 'tcp://host:8786', got {self.scheduler!r}"
            )

    @property
    def uses_dask(self) -> bool:
        return self.scheduler is not None or self.workers is not None

    def describe(self) -> str:
        if self.scheduler is not None:
            return f"Dask scheduler {self.scheduler}"
        if self.workers is not None:
            return f"Dask LocalCluster of {self.workers} workers"
        return f"local process pool of {os.cpu_count() or 1} workers"


@dataclass(frozen=True)
class LostTask:
    """A task whose worker died every time it ran."""

    index: int
    attempts: int
    reason: str


@dataclass(frozen=True)
class TaskOutcome:
    """Results in task order (``None`` where the task was lost) and the lost tasks."""

    results: tuple[Any, ...]
    lost: tuple[LostTask, ...]

    @property
    def complete(self) -> bool:
        return not self.lost


def local_pool(workers: int | None = None) -> ProcessPoolExecutor:
    """A process pool whose workers leave Ctrl-C to the parent."""
    return ProcessPoolExecutor(
        max_workers=workers or os.cpu_count() or 1, initializer=ignore_in_worker
    )


def _dask() -> Any:
    try:
        import distributed
    except ImportError as exc:
        raise MissingExtraError(
            "--workers and --scheduler run on Dask, which needs the `distributed` package: "
            "pip install 'butterfly-robot[dask]', or leave both out to use the local "
            "process pool (the default)"
        ) from exc
    return distributed


@contextmanager
def study_executor(settings: ClusterSettings | None = None) -> Iterator[Executor | None]:
    """An executor for :func:`run_tasks`, closed afterwards; ``None`` for the local pool.

    ``None`` lets :func:`run_tasks` own the local pool, so that it can replace a pool
    broken by a dead worker.
    """
    s = settings if settings is not None else ClusterSettings()
    if not s.uses_dask:
        yield None
        return
    distributed = _dask()
    if s.workers is not None:
        from butterfly_robot.cluster._dask_local import local_cluster_executor

        with local_cluster_executor(s.workers) as ex:
            yield ex
        return
    try:
        client = distributed.Client(s.scheduler, timeout=CONNECT_TIMEOUT_S)
    except (OSError, TimeoutError) as exc:
        raise ConnectionError(
            f"cannot reach the Dask scheduler at {s.scheduler!r} ({exc}); start one "
            "(`dask scheduler`) or pass its address as shown in its log"
        ) from exc
    with client:
        yield client.get_executor(pure=False)


def _worker_lost(exc: BaseException) -> bool:
    """True if ``exc`` means the worker died, not that the task raised."""
    if isinstance(exc, BrokenProcessPool):
        return True
    # distributed.KilledWorker, without importing distributed for the local pool.
    return type(exc).__name__ == "KilledWorker"


def run_tasks(
    fn: Callable[..., Any],
    tasks: Sequence[tuple[Any, ...]],
    *,
    executor: Executor | None = None,
    progress: Callable[[int, int], None] | None = None,
    max_attempts: int = MAX_ATTEMPTS,
    collect: Callable[[int, Any], None] | None = None,
    in_flight: int | None = None,
) -> TaskOutcome:
    """``fn(*tasks[i])`` for every ``i``, through ``executor``; results in task order.

    Parameters
    ----------
    fn : callable
        A module-level function (it is pickled to the workers).
    tasks : sequence of tuple
        The arguments of each call; ``tasks[i]`` is read only when task ``i`` is
        submitted, so a lazy sequence keeps a large study's arguments out of memory.
    executor : concurrent.futures.Executor, optional
        Where the calls go (:func:`study_executor`); default a local process pool owned
        by this call (replaced if a worker dies).
    progress : callable, optional
        ``progress(done, total)`` each time a task finishes, in completion order.
    max_attempts : int
        Runs of one task that each lost their worker before it is reported lost.
    collect : callable, optional
        ``collect(i, result)`` as each task finishes, in completion order; the results
        are then not kept (:attr:`TaskOutcome.results` is empty), so that a study of
        many tasks keeps only what ``collect`` keeps.
    in_flight : int, optional
        Most tasks submitted and not finished at once; default
        :data:`TASKS_PER_WORKER` per worker of the executor, at least
        :data:`MIN_IN_FLIGHT`.

    Notes
    -----
    When a worker of the local pool dies, the whole pool breaks and every task in it
    fails, whichever one killed it. Those tasks run again, one at a time in a fresh
    pool, so that only the task that kills its worker is charged (and, after
    ``max_attempts`` deaths, reported lost); the tasks not yet submitted go on in the
    fresh pool. Dask tells which task was on the dead worker (``KilledWorker``, after
    its own retries); each such report is charged.
    """
    n = len(tasks)
    keep = collect is None
    results: list[Any] = [None] * n if keep else []
    deaths: dict[int, int] = {}
    lost: list[LostTask] = []
    own = executor is None
    ex: Executor = local_pool() if own else executor  # type: ignore[assignment]
    window = in_flight if in_flight is not None else _window(ex)
    if window < 1:
        raise ValueError(f"`in_flight` must be >= 1, got {in_flight!r}")
    done = 0
    finished = False

    def settle(i: int, fut: Future[Any] | None, error: BaseException | None) -> bool:
        """Record task ``i``'s outcome; True if it must run again."""
        nonlocal done
        if error is None and fut is not None:
            if keep:
                results[i] = fut.result()
            else:
                collect(i, fut.result())  # type: ignore[misc]
        elif error is not None and _worker_lost(error):
            deaths[i] = deaths.get(i, 0) + 1
            # A caller's broken pool cannot be replaced: nothing would run the retry.
            replaceable = own or not isinstance(error, BrokenProcessPool)
            if deaths[i] < max_attempts and replaceable:
                return True
            lost.append(LostTask(i, deaths[i], f"{type(error).__name__}: {error}"))
        elif error is not None:
            raise error
        done += 1
        if progress is not None:
            progress(done, n)
        check_interrupt()
        return False

    try:
        # A window of tasks at a time, topped up as they finish.
        futures: dict[Future[Any], int] = {}
        broken: list[int] = []
        nxt = 0
        while nxt < n or futures:
            while nxt < n and len(futures) < window:
                if own and _broken(ex):
                    if futures:
                        break  # the broken pool's tasks come back first
                    _stop(ex)  # type: ignore[arg-type]
                    ex = local_pool()
                try:
                    futures[ex.submit(fn, *tasks[nxt])] = nxt
                except BrokenProcessPool:
                    broken.append(nxt)
                nxt += 1
            if not futures:
                continue
            finished_now, _ = wait(futures, return_when=FIRST_COMPLETED)
            for fut in finished_now:
                i = futures.pop(fut)
                error = fut.exception()
                if own and isinstance(error, BrokenProcessPool):
                    broken.append(i)  # not charged yet: any task of the pool may have killed it
                elif settle(i, fut, error):
                    broken.append(i)
        # Then the tasks of a broken pool (or lost by Dask) one at a time.
        todo = sorted(broken)
        while todo:
            again = []
            for i in todo:
                if own and _broken(ex):
                    _stop(ex)  # type: ignore[arg-type]
                    ex = local_pool()
                try:
                    fut = ex.submit(fn, *tasks[i])
                except BrokenProcessPool as exc:
                    if settle(i, None, exc):
                        again.append(i)
                    continue
                if settle(i, fut, fut.exception()):
                    again.append(i)
            todo = again
        finished = True
    finally:
        if own:
            if finished:
                ex.shutdown(wait=True)
            else:
                # Interrupted or failed: do not wait for the runs in flight.
                _stop(ex)  # type: ignore[arg-type]
    return TaskOutcome(tuple(results), tuple(sorted(lost, key=lambda t: t.index)))


def _window(ex: Executor) -> int:
    """Tasks to keep in flight on ``ex``: :data:`TASKS_PER_WORKER` per worker."""
    workers = getattr(ex, "_max_workers", None)
    client = getattr(ex, "_client", None)
    if workers is None and client is not None:
        try:
            workers = sum(client.nthreads().values())
        except Exception:  # a scheduler that does not answer: the minimum window
            workers = None
    if not isinstance(workers, int):
        workers = usable_cores()
    return max(MIN_IN_FLIGHT, TASKS_PER_WORKER * workers)


def _broken(ex: Executor) -> bool:
    return bool(getattr(ex, "_broken", False))


def _stop(ex: ProcessPoolExecutor) -> None:
    procs = list((getattr(ex, "_processes", None) or {}).values())
    ex.shutdown(wait=False, cancel_futures=True)
    for proc in procs:
        proc.terminate()
    for proc in procs:
        proc.join(timeout=5)
