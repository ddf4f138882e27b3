"""Serial work beside a study's parallel work, in a forked child process.

``reproduce`` has serial steps (the figures, a 600 s run) and parallel ones (the design,
the Monte-Carlos) that use every core but leave gaps. :class:`Background` runs one serial
step in a child process forked from the parent, so the two overlap. With the ``fork``
start method the child begins with a copy of the parent's memory: the work and what it
reads (models, compiled libraries, a study) need not be picklable; only its value comes
back, pickled through a pipe. The value is the one the parent would have computed, so
nothing but the wall time changes.

Where ``fork`` is not available or not safe (Windows; macOS, whose system libraries may
not survive a fork), or when the child dies, the work runs in the parent when its value
is asked for.
"""

from __future__ import annotations

import multiprocessing
import os
import pickle
import signal
import sys
from collections.abc import Callable
from typing import Any, Generic, TypeVar

__all__ = ["Background", "fork_available"]

T = TypeVar("T")


def fork_available() -> bool:
    """True where a child process can be forked safely (Linux)."""
    return sys.platform.startswith("linux") and "fork" in multiprocessing.get_all_start_methods()


def _child(fn: Callable[[], Any], conn: Any) -> None:
    # The parent handles Ctrl-C, and ends this process if it must: with the processes
    # this one starts (a study's pool), as one process group.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        os.setpgid(0, 0)
    except OSError:
        pass  # then cancel() ends this process only; its pool's workers exit with it
    # Out of the terminal's foreground group, a write to it (a warning) would stop this
    # process under `stty tostop`; ignored, the write goes through.
    signal.signal(signal.SIGTTOU, signal.SIG_IGN)
    try:
        message: tuple[str, Any] = ("value", fn())
    except BaseException as exc:  # every failure goes back to the parent
        message = ("error", exc)
    try:
        data = pickle.dumps(message, protocol=pickle.HIGHEST_PROTOCOL)
    except Exception as exc:  # an unpicklable value or exception
        data = pickle.dumps(("error", RuntimeError(f"{message[0]} cannot be sent back: {exc}")))
    conn.send_bytes(data)
    conn.close()


class Background(Generic[T]):
    """``fn()`` in a child process forked now; :meth:`result` returns its value.

    Parameters
    ----------
    fn : callable
        The work, without arguments. It must not depend on what the parent does after
        this call (the child sees the parent's memory as it is now).
    enabled : bool
        ``False``: no child; :meth:`result` calls ``fn`` (the serial route).

    Notes
    -----
    Fork before the parent starts threads of its own. The child may start processes of
    its own (a process pool); it leads their process group. It ignores Ctrl-C; call
    :meth:`cancel` (or use the object as a context manager) so that an interrupted
    parent does not leave it, or its processes, running.
    """

    def __init__(self, fn: Callable[[], T], *, enabled: bool = True) -> None:
        self._fn = fn
        self._taken = False
        self._proc: Any = None
        self._conn: Any = None
        if enabled and fork_available():
            ctx = multiprocessing.get_context("fork")
            self._conn, send = ctx.Pipe(duplex=False)
            # Not a daemon: a daemon may not start processes of its own.
            self._proc = ctx.Process(target=_child, args=(fn, send), daemon=False)
            sys.stdout.flush()
            sys.stderr.flush()
            self._proc.start()
            send.close()

    @property
    def forked(self) -> bool:
        """True while the work runs (or ran) in a child process."""
        return self._proc is not None

    def result(self) -> T:
        """The value of ``fn()``: from the child (waiting for it), or computed here if
        there is no child or it died. Raises what ``fn`` raised. Call it once."""
        if self._taken:
            raise RuntimeError("the value of this background work was already taken")
        self._taken = True
        if self._proc is None:
            return self._fn()
        try:
            kind, value = pickle.loads(self._conn.recv_bytes())
        except EOFError:
            # The child died without an answer (killed, out of memory): do it here.
            kind, value = "lost", None
        finally:
            self._close()
        if kind == "error":
            raise value
        if kind == "lost":
            return self._fn()
        return value

    def cancel(self) -> None:
        """End the child and the processes it started, if they still run."""
        if self._proc is not None:
            try:
                os.killpg(self._proc.pid, signal.SIGKILL)
            except (ProcessLookupError, PermissionError):
                # Not yet its own group (killed before setpgid), or already gone.
                self._proc.kill()
            self._close()

    def _close(self) -> None:
        self._proc.join()
        self._conn.close()
        self._proc = None

    def __enter__(self) -> Background[T]:
        return self

    def __exit__(self, *exc: object) -> None:
        self.cancel()
