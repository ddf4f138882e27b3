"""Where a study's runs go: local processes, a Dask ``LocalCluster``, or a Dask cluster.

A study (a robustness Monte-Carlo, a design's multi-start) is a list of independent
tasks. :func:`run_tasks` sends them through a :class:`concurrent.futures.Executor`
and collects the results in task order, whatever order they finish in:

* default: a :class:`~concurrent.futures.ProcessPoolExecutor` on the local cores;
* :class:`ClusterSettings` ``(workers=N)``: a Dask ``LocalCluster`` of ``N``
  single-threaded worker processes, started and closed with the study;
* :class:`ClusterSettings` ``(scheduler="tcp://host:8786")``: a running Dask
  scheduler (a cluster started by ``dask-jobqueue`` on SLURM/PBS, by the Dask
  Kubernetes operator, or by hand with ``dask scheduler`` and ``dask worker``).

A worker that dies takes its tasks with it. They are never silently missing: a task
lost with its worker is submitted again (Dask already re-runs it on another worker
up to ``distributed.scheduler.allowed-failures`` times; a broken local pool is
replaced), and a task still lost after ``max_attempts`` comes back in
:attr:`TaskOutcome.lost` with the reason. An exception raised *by* a task is a bug
or a bad input, not a lost worker: it propagates.

Dask is optional (``pip install "butterfly-robot[dask]"``); only the Dask routes
import it.
"""

from butterfly_robot.cluster._tasks import (
    ClusterSettings,
    LostTask,
    TaskOutcome,
    local_pool,
    run_tasks,
    study_executor,
)

__all__ = [
    "ClusterSettings",
    "LostTask",
    "TaskOutcome",
    "local_pool",
    "run_tasks",
    "study_executor",
]
