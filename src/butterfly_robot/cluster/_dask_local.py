"""The Dask ``LocalCluster`` of a study: quiet on Ctrl-C, and no scratch folder left.

Imported only by the Dask route (it imports ``distributed``).
"""

from __future__ import annotations

import contextlib
import logging
import os
import shutil
import signal
import tempfile
from collections.abc import Iterator
from concurrent.futures import Executor
from typing import Any

import dask
import distributed
from distributed.diagnostics.plugin import WorkerPlugin

__all__ = ["local_cluster_executor"]

#: Prefix of the scratch folder a study's workers share (one per study, removed after).
SCRATCH_PREFIX = "butterfly-robot-dask-"

#: Where the scheduler's HTTP routes listen (no dashboard): this machine only, any free
#: port, so a study never competes for distributed's default port 8787.
HTTP_ADDRESS = "127.0.0.1:0"


class IgnoreInterrupt(WorkerPlugin):
    """Each worker leaves Ctrl-C to the study's process, which stops the workers (as the
    local pool's workers do, :func:`butterfly_robot._interrupt.ignore_in_worker`):
    otherwise every worker prints its own ``KeyboardInterrupt`` traceback."""

    name = "butterfly-robot-ignore-interrupt"

    def setup(self, worker: Any) -> None:
        import threading

        # A worker process runs its event loop, and so this, in its main thread.
        if threading.current_thread() is threading.main_thread():
            signal.signal(signal.SIGINT, signal.SIG_IGN)


def _quiet_dask_logs() -> None:
    """Silence ``distributed``'s loggers: a study that stops says so in one line."""
    for name in [
        "distributed",
        *(n for n in logging.root.manager.loggerDict if n.startswith("distributed.")),
    ]:
        logging.getLogger(name).setLevel(logging.CRITICAL)


@contextlib.contextmanager
def local_cluster_executor(workers: int) -> Iterator[Executor]:
    """An executor on a ``LocalCluster`` of ``workers`` single-threaded processes, closed
    afterwards; its scratch folder (a new temporary folder) is removed whatever happens.
    On Ctrl-C or an error the workers are stopped at once, without their logs."""
    scratch = tempfile.mkdtemp(prefix=SCRATCH_PREFIX)
    levels = {
        n: logging.getLogger(n).level
        for n in ["distributed", *logging.root.manager.loggerDict]
        if n.startswith("distributed")
    }
    try:
        # Processes, one thread each: the loop holds the GIL, and a worker that dies
        # must not take the others with it.
        with (
            # The scheduler's and the workers' folders and locks, all in the one folder.
            dask.config.set({"temporary-directory": scratch}),
            distributed.LocalCluster(
                n_workers=workers,
                threads_per_worker=1,
                processes=True,
                dashboard_address=None,
                # Without a dashboard the scheduler still serves its health routes,
                # by default on port 8787: on a machine where another cluster holds
                # that port, distributed warns on the user's stderr. A free local port.
                scheduler_kwargs={"dashboard_address": HTTP_ADDRESS},
                local_directory=scratch,
            ) as cluster,
            distributed.Client(cluster) as client,
        ):
            client.register_plugin(IgnoreInterrupt())
            pids = [int(p) for p in client.run(os.getpid).values()]
            try:
                yield client.get_executor(pure=False)
            except BaseException:
                # The runs in flight are abandoned: stop their workers now rather than
                # wait for each to finish its run, and without a log line per worker.
                _quiet_dask_logs()
                for pid in pids:
                    with contextlib.suppress(OSError):
                        os.kill(pid, signal.SIGKILL)
                raise
    finally:
        for n, level in levels.items():
            logging.getLogger(n).setLevel(level)
        shutil.rmtree(scratch, ignore_errors=True)
