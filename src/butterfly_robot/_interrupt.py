"""Ctrl-C that always ends the command promptly.

Python raises ``KeyboardInterrupt`` wherever the main thread is when SIGINT arrives.
Inside CasADi's and ctypes' C code that exception can be turned into another one
(``SystemError``) or lost. :func:`install` therefore also records the request, so the
command line can tell an interrupted run from a failed one, and long loops call
:func:`check` at safe points. A second Ctrl-C ends the process at once.
"""

from __future__ import annotations

import os
import signal
import sys
import threading
from types import FrameType

__all__ = ["EXIT_INTERRUPTED", "check", "install", "requested"]

#: Exit code after Ctrl-C (128 + SIGINT).
EXIT_INTERRUPTED = 130

_STATE = {"requested": False}


def requested() -> bool:
    """True once Ctrl-C was pressed in a process that called :func:`install`."""
    return _STATE["requested"]


def check() -> None:
    """Raise ``KeyboardInterrupt`` if Ctrl-C was pressed (a safe point in a long loop)."""
    if _STATE["requested"]:
        raise KeyboardInterrupt


def _handler(signum: int, frame: FrameType | None) -> None:
    if _STATE["requested"]:
        print("butterfly-robot: interrupted again; stopping now", file=sys.stderr, flush=True)
        os._exit(EXIT_INTERRUPTED)
    _STATE["requested"] = True
    raise KeyboardInterrupt


def install() -> None:
    """Handle SIGINT as described in the module doc (main thread only; else a no-op)."""
    _STATE["requested"] = False
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, _handler)


def ignore_in_worker() -> None:
    """Initializer of pool workers: the parent handles Ctrl-C and stops the workers."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
