"""Readers and writers of recorded runs (CSV and key=value line logs)."""

from __future__ import annotations

import csv
import io
import math
import os
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from butterfly_robot.io import atomic_write_text

__all__ = ["LogError", "RecordedRun", "read_log", "write_csv_log", "write_kv_log"]

FloatArray = NDArray[np.float64]

#: Line numbers of malformed lines kept for the report (the count is always complete).
MALFORMED_SHOWN = 20
#: A camera coordinate beyond this (m) is taken as a unit error (millimetres?).
CAMERA_RANGE_M = 2.0
#: Median sample spacing above this (s) is taken as a unit error (milliseconds?).
MAX_SPACING_S = 0.5
#: Largest theta step between two samples (rad) before the column is taken as degrees.
MAX_THETA_STEP = math.pi

_KV_REQUIRED = ("t", "torque", "theta", "x", "y")
_KV_OPTIONAL = ("phi", "dtheta", "dphi")
_NUM = re.compile(r"^[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?$|^[+-]?(nan|inf)$", re.IGNORECASE)


class LogError(ValueError):
    """A log that cannot be read as a recorded run; the message names the line or column."""


@dataclass(frozen=True, eq=False)
class RecordedRun:
    """One recorded run, one sample per control tick (time-first arrays).

    Attributes
    ----------
    t : ndarray, shape (N,)
        Time of the tick (s), increasing.
    theta : ndarray, shape (N,)
        Frame angle read by the encoder (rad).
    torque : ndarray, shape (N,)
        Torque sent at the tick (N m).
    camera_x, camera_y : ndarray, shape (N,)
        Ball centre in world axes (m) of a frame that arrived at the tick; NaN if none.
    camera_t_capture : ndarray, shape (N,)
        Capture time of that frame (s); NaN if none or unknown (then ``t`` minus the
        camera latency is used).
    encoder_counts : ndarray, shape (N,) or None
        The raw counts, if the log has them.
    extra : dict of ndarray
        Other logged series (the loop's own ``phi``, ``dtheta``, ``dphi``), by name.
    source, kind : str
        File and format (``"csv"`` or ``"kv"``).
    malformed : int
        Data lines that did not parse (``malformed_lines``: the first numbers).
    skipped : int
        Lines of other kinds (comments, other messages) that were skipped.
    """

    t: FloatArray
    theta: FloatArray
    torque: FloatArray
    camera_x: FloatArray
    camera_y: FloatArray
    camera_t_capture: FloatArray
    encoder_counts: FloatArray | None = None
    extra: dict[str, FloatArray] = field(default_factory=dict)
    source: str = ""
    kind: str = "csv"
    malformed: int = 0
    malformed_lines: tuple[int, ...] = ()
    skipped: int = 0

    def __post_init__(self) -> None:
        n = len(self.t)
        for name in ("theta", "torque", "camera_x", "camera_y", "camera_t_capture"):
            if len(getattr(self, name)) != n:
                raise LogError(f"`{name}` has {len(getattr(self, name))} samples, `t` has {n}")

    @property
    def frames(self) -> int:
        """Camera frames in the log."""
        return int(np.sum(np.isfinite(self.camera_x) & np.isfinite(self.camera_y)))

    def summary(self) -> dict[str, object]:
        return {
            "source": self.source,
            "format": self.kind,
            "samples": len(self.t),
            "t_start_s": float(self.t[0]),
            "t_end_s": float(self.t[-1]),
            "camera_frames": self.frames,
            "malformed_lines": self.malformed,
            "malformed_line_numbers": list(self.malformed_lines),
            "skipped_lines": self.skipped,
        }


def _check(run: RecordedRun, where: str, line_of: list[int]) -> RecordedRun:
    """Validate times, ranges and columns; errors name the line or the column."""
    n = len(run.t)
    if n == 0:
        raise LogError(f"{where}: no samples (an empty log)")
    if n < 2:
        raise LogError(f"{where}: one sample only; a run needs at least two")
    for name in ("t", "theta", "torque"):
        arr = getattr(run, name)
        bad = ~np.isfinite(arr)
        if np.all(bad):
            raise LogError(f"{where}: column `{name}` has no finite value")
        if np.any(bad):
            i = int(np.argmax(bad))
            raise LogError(f"{where}, line {line_of[i]}: `{name}` is {arr[i]!r}, not a number")
    dt = np.diff(run.t)
    if np.any(dt <= 0):
        i = int(np.argmax(dt <= 0)) + 1
        raise LogError(
            f"{where}, line {line_of[i]}: time goes from {run.t[i - 1]!r} to {run.t[i]!r} s; "
            "it must increase"
        )
    if float(np.median(dt)) > MAX_SPACING_S:
        raise LogError(
            f"{where}: the median time step is {float(np.median(dt)):g} s; is `t` in "
            "milliseconds? It must be in seconds"
        )
    steps = np.abs(np.diff(run.theta))
    if np.any(steps > MAX_THETA_STEP):
        i = int(np.argmax(steps > MAX_THETA_STEP)) + 1
        raise LogError(
            f"{where}, line {line_of[i]}: theta jumps by {steps[i - 1]:g} rad in one sample; "
            "is it in degrees, or wrapped? It must be in radians, accumulated over turns"
        )
    for name in ("camera_x", "camera_y"):
        arr = getattr(run, name)
        big = np.isfinite(arr) & (np.abs(arr) > CAMERA_RANGE_M)
        if np.any(big):
            i = int(np.argmax(big))
            raise LogError(
                f"{where}, line {line_of[i]}: `{name}` = {arr[i]!r}; is it in millimetres? "
                f"The ball's position must be in metres (|x|, |y| <= {CAMERA_RANGE_M:g})"
            )
    return run


def _float(text: str) -> float:
    text = text.strip()
    if text == "":
        return math.nan
    if not _NUM.match(text):
        raise ValueError(text)
    return float(text)


def _read_csv(text: str, where: str, encoder_rad_per_count: float | None) -> RecordedRun:
    lines = [(i + 1, ln) for i, ln in enumerate(text.splitlines())]
    body = [(i, ln) for i, ln in lines if ln.strip() and not ln.lstrip().startswith("#")]
    if not body:
        raise LogError(f"{where}: no header and no samples (an empty log)")
    header = [h.strip() for h in next(csv.reader([body[0][1]]))]
    if "t_s" not in header:
        raise LogError(f"{where}, line {body[0][0]}: the header has no `t_s` column ({header})")
    if "torque_Nm" not in header:
        raise LogError(f"{where}, line {body[0][0]}: the header has no `torque_Nm` column")
    if "theta_rad" not in header and "encoder_counts" not in header:
        raise LogError(
            f"{where}, line {body[0][0]}: the header needs `theta_rad` or `encoder_counts`"
        )
    for col in ("camera_x_m", "camera_y_m"):
        if col not in header:
            raise LogError(f"{where}, line {body[0][0]}: the header has no `{col}` column")
    idx = {h: j for j, h in enumerate(header)}
    cols: dict[str, list[float]] = {h: [] for h in header}
    line_of: list[int] = []
    malformed: list[int] = []
    for lineno, row in zip(
        (i for i, _ in body[1:]), csv.reader([ln for _, ln in body[1:]]), strict=True
    ):
        try:
            if len(row) != len(header):
                raise ValueError
            values = [_float(row[idx[h]]) for h in header]
        except ValueError:
            malformed.append(lineno)
            continue
        for h, v in zip(header, values, strict=True):
            cols[h].append(v)
        line_of.append(lineno)
    arr = {h: np.array(v, dtype=float) for h, v in cols.items()}
    counts = arr.get("encoder_counts")
    if "theta_rad" in arr:
        theta = arr["theta_rad"]
    else:
        if encoder_rad_per_count is None:
            raise LogError(
                f"{where}: the log has `encoder_counts` but no `theta_rad`; give the encoder's "
                "resolution ([loop] encoder_counts)"
            )
        theta = arr["encoder_counts"] * encoder_rad_per_count
    n = len(arr["t_s"])
    known = {
        "t_s",
        "theta_rad",
        "encoder_counts",
        "torque_Nm",
        "camera_x_m",
        "camera_y_m",
        "camera_t_capture_s",
    }
    run = RecordedRun(
        t=arr["t_s"],
        theta=theta,
        torque=arr["torque_Nm"],
        camera_x=arr["camera_x_m"],
        camera_y=arr["camera_y_m"],
        camera_t_capture=arr.get("camera_t_capture_s", np.full(n, math.nan)),
        encoder_counts=counts,
        extra={h: a for h, a in arr.items() if h not in known},
        source=where,
        kind="csv",
        malformed=len(malformed),
        malformed_lines=tuple(malformed[:MALFORMED_SHOWN]),
        skipped=len(lines) - len(body),
    )
    return _check(run, where, line_of)


def _read_kv(text: str, where: str) -> RecordedRun:
    data: dict[str, list[float]] = {k: [] for k in (*_KV_REQUIRED, *_KV_OPTIONAL)}
    line_of: list[int] = []
    malformed: list[int] = []
    skipped = 0
    for lineno, line in enumerate(text.splitlines(), start=1):
        body = line.strip()
        if body.startswith("["):
            tag_end = body.find("]")
            body = body[tag_end + 1 :].strip() if tag_end >= 0 else body
        if not re.match(r"^t\s*=", body) and ",t=" not in body.replace(" ", ""):
            skipped += 1
            continue
        fields: dict[str, float] = {}
        try:
            for part in body.split(","):
                key, sep, value = part.partition("=")
                if not sep:
                    raise ValueError(part)
                fields[key.strip()] = _float(value)
            if any(k not in fields for k in _KV_REQUIRED):
                raise ValueError("missing")
        except ValueError:
            malformed.append(lineno)
            continue
        for k in _KV_REQUIRED:
            data[k].append(fields[k])
        for k in _KV_OPTIONAL:
            data[k].append(fields.get(k, math.nan))
        line_of.append(lineno)
    if not line_of and not malformed:
        raise LogError(
            f"{where}: no line has `t=`: not a key=value log of a control loop (and not a CSV "
            "with a `t_s` header)"
        )
    arr = {k: np.array(v, dtype=float) for k, v in data.items()}
    # x, y repeat the last frame: a new frame is where they change.
    x, y = arr["x"], arr["y"]
    fin = np.isfinite(x) & np.isfinite(y)
    new = fin.copy()
    if len(x) > 1:
        same = (x[1:] == x[:-1]) & (y[1:] == y[:-1])
        new[1:] &= ~same
    n = len(arr["t"])
    run = RecordedRun(
        t=arr["t"],
        theta=arr["theta"],
        torque=arr["torque"],
        camera_x=np.where(new, x, math.nan),
        camera_y=np.where(new, y, math.nan),
        camera_t_capture=np.full(n, math.nan),
        extra={k: arr[k] for k in _KV_OPTIONAL if np.any(np.isfinite(arr[k]))},
        source=where,
        kind="kv",
        malformed=len(malformed),
        malformed_lines=tuple(malformed[:MALFORMED_SHOWN]),
        skipped=skipped,
    )
    return _check(run, where, line_of)


def read_log(
    path: str | os.PathLike[str], *, encoder_rad_per_count: float | None = None
) -> RecordedRun:
    """Read a recorded run; the format is told from the content (a CSV header with
    ``t_s``, or key=value lines with ``t=``).

    Raises
    ------
    LogError
        The file is empty, has one sample, time that does not increase, a required
        column with no number, values out of range for their unit, or no known format.
    """
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8", errors="replace")
    except OSError as exc:
        raise LogError(f"cannot read the log {str(p)!r}: {exc.strerror or exc}") from exc
    where = str(p)
    first = next(
        (ln for ln in text.splitlines() if ln.strip() and not ln.lstrip().startswith("#")), ""
    )
    if not first:
        raise LogError(f"{where}: no samples (an empty log)")
    if "t_s" in [h.strip() for h in first.split(",")]:
        return _read_csv(text, where, encoder_rad_per_count)
    if "=" in text:
        return _read_kv(text, where)
    raise LogError(
        f"{where}: unknown format: neither a CSV whose header has `t_s` nor key=value lines "
        "with `t=` (docs/logs.md)"
    )


def write_csv_log(run: RecordedRun, path: str | os.PathLike[str]) -> Path:
    """Write ``run`` in the documented CSV format (a new file, written in one piece)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    cols: dict[str, FloatArray] = {"t_s": run.t}
    if run.encoder_counts is not None:
        cols["encoder_counts"] = run.encoder_counts
    cols.update(
        theta_rad=run.theta,
        camera_t_capture_s=run.camera_t_capture,
        camera_x_m=run.camera_x,
        camera_y_m=run.camera_y,
        torque_Nm=run.torque,
    )
    w.writerow(cols)
    arrays = list(cols.values())
    for i in range(len(run.t)):
        w.writerow(["" if math.isnan(a[i]) else repr(float(a[i])) for a in arrays])
    return atomic_write_text(path, buf.getvalue())


def write_kv_log(run: RecordedRun, path: str | os.PathLike[str]) -> Path:
    """Write ``run`` as key=value lines of a real-time loop (``x``, ``y``: the last
    frame, ``nan`` before the first), with a message line of another kind first."""
    lines = ["[wrn] log started (a line of another kind: skipped by the reader)"]
    x = y = math.nan
    for i in range(len(run.t)):
        if np.isfinite(run.camera_x[i]):
            x, y = float(run.camera_x[i]), float(run.camera_y[i])
        lines.append(
            f"[inf] t={float(run.t[i])!r},torque={float(run.torque[i])!r},"
            f"theta={float(run.theta[i])!r},x={x!r},y={y!r}"
        )
    return atomic_write_text(path, "\n".join(lines) + "\n")
