"""Recorded runs of the robot: the log formats that ``replay`` and ``identify`` read.

Two formats (``docs/logs.md``):

* **CSV** (what ``simulate --out`` writes as ``run_measurements.csv``): a header row,
  then one row per control tick. Columns: ``t_s``; ``encoder_counts`` or ``theta_rad``
  (or both); ``camera_x_m``, ``camera_y_m`` (the ball centre in world axes, empty or
  ``nan`` when no frame arrived at that tick); optional ``camera_t_capture_s`` (when
  the frame was captured; else ``t_s`` minus the camera latency); ``torque_Nm`` (the
  torque sent at that tick). Lines starting with ``#`` are comments.
* **key=value lines** as real-time loops print them, e.g.
  ``[inf] t=5.00092,torque=-0.0031,theta=559.244,phi=559.103,dtheta=..,dphi=..,x=-0.0121,y=0.0849``:
  a data line has ``t=``; ``t``, ``torque``, ``theta``, ``x``, ``y`` are required,
  ``phi``, ``dtheta``, ``dphi`` (the loop's own estimates) are kept if present. ``x``,
  ``y`` hold the last camera frame: a new frame is a line where they change. Lines
  of other kinds (no ``t=``) are skipped and counted; data lines that do not parse
  are counted as malformed, with their numbers, never silently dropped. Terminal
  captures are read as they are (``capture``): ANSI escape sequences and carriage
  returns are removed, prompts, build output and messages skipped and counted by
  kind, and a file holding several recordings (the loop restarted) gives the longest
  (or the one asked for) with the others listed.

Times printed with few digits that repeat or step back within their rounding are
re-timed inside it (``timing``); compressed logs (``.xz``, ``.gz``, ``.bz2``) are read
directly. ``python -m butterfly_robot.logs FILE...`` prints what the reader made of
each file.
"""

from butterfly_robot.logs.formats import (
    LogError,
    RecordedRun,
    describe_log,
    read_log,
    write_csv_log,
    write_kv_log,
)

__all__ = [
    "LogError",
    "RecordedRun",
    "describe_log",
    "read_log",
    "write_csv_log",
    "write_kv_log",
]
