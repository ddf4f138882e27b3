"""Serial work in a forked child (``butterfly_robot._background``)."""

from __future__ import annotations

import os
import signal

import numpy as np
import pytest

from butterfly_robot._background import Background, fork_available

needs_fork = pytest.mark.skipif(not fork_available(), reason="needs the fork start method")


class _Unpicklable:
    def __reduce__(self):
        raise TypeError("not picklable")


@needs_fork
def test_the_child_sees_the_parents_memory_and_returns_the_value():
    """The work reads an object that cannot be pickled (as a study's models); its
    value comes back equal, computed in another process."""
    big = np.arange(10_000.0)
    lock = _Unpicklable()
    job = Background(lambda: (os.getpid(), float(big.sum()), type(lock).__name__))
    assert job.forked
    pid, total, name = job.result()
    assert pid != os.getpid()
    assert total == float(big.sum())
    assert name == "_Unpicklable"
    with pytest.raises(RuntimeError, match="already taken"):
        job.result()


@needs_fork
def test_an_exception_in_the_child_is_raised_in_the_parent():
    def fail():
        raise ValueError("bad `c`")

    with pytest.raises(ValueError, match="bad `c`"):
        Background(fail).result()


@needs_fork
def test_a_value_that_cannot_be_sent_back_is_an_error_not_a_hang():
    with pytest.raises(RuntimeError, match="cannot be sent back"):
        Background(_Unpicklable).result()


@needs_fork
def test_a_child_that_dies_leaves_the_work_to_the_parent(tmp_path):
    """A child killed before it answers (as by the out-of-memory killer): the parent
    computes the value itself, so the study still completes."""
    marker = tmp_path / "in_child"

    def work():
        if not marker.exists():
            marker.write_text("x")
            os.kill(os.getpid(), signal.SIGKILL)
        return os.getpid()

    assert Background(work).result() == os.getpid()


def test_without_a_child_the_work_runs_in_the_parent():
    job = Background(os.getpid, enabled=False)
    assert not job.forked
    assert job.result() == os.getpid()


@needs_fork
def test_cancel_ends_the_child(tmp_path):
    """A cancelled child (the parent interrupted) stops: it never writes its file."""
    out = tmp_path / "late"

    def slow():
        import time

        time.sleep(5)
        out.write_text("x")

    with Background(slow) as job:
        assert job.forked
    assert not out.exists()
