"""Readers and writers of recorded runs (CSV and key=value line logs)."""

from __future__ import annotations

import bz2
import csv
import dataclasses
import gzip
import io
import itertools
import lzma
import math
import os
import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from butterfly_robot.io import atomic_write_text
from butterfly_robot.logs.capture import scan_capture
from butterfly_robot.logs.timing import TIME_RULE, Resolution, TimeStepError, retime

__all__ = [
    "LogError",
    "RecordedRun",
    "describe_log",
    "read_log",
    "write_csv_log",
    "write_kv_log",
]

FloatArray = NDArray[np.float64]

#: Line numbers of malformed lines kept for the report (the count is always complete).
MALFORMED_SHOWN = 20
#: A camera coordinate beyond this (m) is taken as a unit error (millimetres?).
CAMERA_RANGE_M = 2.0
#: Median sample spacing above this (s) is taken as a unit error (milliseconds?).
MAX_SPACING_S = 0.5
#: Largest theta step between two samples (rad) before the column is taken as degrees.
MAX_THETA_STEP = math.pi
#: A pause longer than this (s), and than PAUSE_PERIODS median periods, starts a new run.
PAUSE_S = 1.0
PAUSE_PERIODS = 100
#: Most characters a log may hold (decompressed): about 2 million samples of 100
#: characters, half an hour at 1 kHz; a longer log is refused (split it).
MAX_LOG_CHARS = 200_000_000
#: Compressed logs read directly, by suffix.
_OPENERS: dict[str, Any] = {
    ".xz": lzma.open,
    ".lzma": lzma.open,
    ".gz": gzip.open,
    ".bz2": bz2.open,
}

_KV_REQUIRED = ("t", "torque", "theta", "x", "y")
_KV_OPTIONAL = ("phi", "dtheta", "dphi")
_NUM = re.compile(r"^[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?$|^[+-]?(nan|inf)$", re.IGNORECASE)
_NUM_BODY = r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?|[+-]?(?:nan|inf)"
_PAIR = rf"\s*[A-Za-z_]\w*\s*=\s*(?:{_NUM_BODY})?\s*"
#: A whole data line: key=number pairs separated by commas (an empty value is NaN).
_KV_LINE = re.compile(rf"{_PAIR}(?:,{_PAIR})*", re.IGNORECASE)


class LogError(ValueError):
    """A log that cannot be read as a recorded run; the message names the line or column."""


def _num(value: float) -> str:
    """A number for a message: plain digits (10 significant), never a numpy repr."""
    return f"{float(value):.10g}"


@dataclass(frozen=True, eq=False)
class RecordedRun:
    """One recorded run, one sample per control tick (time-first arrays).

    Attributes
    ----------
    t : ndarray, shape (N,)
        Time of the tick (s), increasing (printed times that repeat within their
        rounding are re-timed: ``retimed``).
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
        Lines of other kinds (comments, messages, terminal lines) that were skipped;
        ``skipped_by_kind`` splits them (``blank``, ``terminal``, ``message``,
        ``other``, ``comment``).
    retimed : int
        Samples whose printed time repeated or stepped back within its rounding and
        was re-timed (:mod:`butterfly_robot.logs.timing`); ``max_time_shift`` (s) is
        the largest change.
    line : ndarray of int, shape (N,) or None
        The file line of each sample.
    run_index, runs : int, tuple of str
        A log may hold several recordings (the loop restarted); ``runs`` describes
        each (empty for one), ``run_index`` (from 1) is the one read.
    stripped : dict of int
        What was removed from a terminal capture: ``escape_sequences``,
        ``control_characters``, ``carriage_returns``.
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
    skipped_by_kind: dict[str, int] = field(default_factory=dict)
    retimed: int = 0
    max_time_shift: float = 0.0
    line: NDArray[np.int64] | None = None
    run_index: int = 1
    runs: tuple[str, ...] = ()
    stripped: dict[str, int] = field(default_factory=dict)

    def __post_init__(self) -> None:
        n = len(self.t)
        for name in ("theta", "torque", "camera_x", "camera_y", "camera_t_capture"):
            if len(getattr(self, name)) != n:
                raise LogError(f"`{name}` has {len(getattr(self, name))} samples, `t` has {n}")
        if self.line is not None and len(self.line) != n:
            raise LogError(f"`line` has {len(self.line)} entries, `t` has {n}")

    @property
    def frames(self) -> int:
        """Camera frames in the log."""
        return int(np.sum(np.isfinite(self.camera_x) & np.isfinite(self.camera_y)))

    def summary(self) -> dict[str, object]:
        """What was read: samples, time span, frames, and every line or sample the
        reader skipped, re-timed or left out (``docs/logs.md``)."""
        out: dict[str, object] = {
            "source": self.source,
            "format": self.kind,
            "samples": len(self.t),
            "t_start_s": float(self.t[0]),
            "t_end_s": float(self.t[-1]),
            "camera_frames": self.frames,
            "malformed_lines": self.malformed,
            "malformed_line_numbers": list(self.malformed_lines),
            "skipped_lines": self.skipped,
            "skipped_by_kind": dict(self.skipped_by_kind),
            "retimed_samples": self.retimed,
            "max_time_shift_s": float(self.max_time_shift),
            "time_stamps": TIME_RULE,
            "runs_in_log": max(len(self.runs), 1),
            "run": self.run_index,
        }
        if len(self.t) > 1:
            # The longest pause between two samples (a stalled loop), and where it ends.
            dt = np.diff(self.t)
            i = int(np.argmax(dt))
            out["largest_time_step_s"] = float(dt[i])
            if self.line is not None:
                out["largest_time_step_line"] = int(self.line[i + 1])
        if self.runs:
            out["runs"] = list(self.runs)
        if any(self.stripped.values()):
            out["stripped"] = dict(self.stripped)
        return out


def describe_log(summary: dict[str, Any]) -> list[str]:
    """Plain lines on what the reader did with a log, from :meth:`RecordedRun.summary`
    (empty for a clean log): runs left out, lines skipped, times re-timed."""
    src = summary.get("source", "")
    out: list[str] = []
    if summary.get("runs_in_log", 1) > 1:
        out.append(
            f"{src}: {summary['runs_in_log']} recordings in the log; read run "
            f"{summary['run']} ({summary['samples']} samples): " + "; ".join(summary["runs"])
        )
    kinds = {k: v for k, v in dict(summary.get("skipped_by_kind") or {}).items() if v}
    if kinds and set(kinds) != {"comment"}:
        out.append(
            f"{src}: {summary['skipped_lines']} lines that are not samples skipped ("
            + ", ".join(f"{k} {v}" for k, v in kinds.items())
            + ")"
        )
    if summary.get("malformed_lines"):
        out.append(
            f"{src}: {summary['malformed_lines']} malformed lines skipped "
            f"(first: {list(summary.get('malformed_line_numbers') or [])[:5]})"
        )
    if summary.get("retimed_samples"):
        out.append(
            f"{src}: {summary['retimed_samples']} samples re-timed, at most "
            f"{float(summary['max_time_shift_s']) * 1e3:.3g} ms ({summary['time_stamps']})"
        )
    return out


def _check(
    run: RecordedRun, where: str, line_of: Sequence[int], t_text: Sequence[str] | None = None
) -> RecordedRun:
    """Validate times, ranges and columns; errors name the line or the column.

    Times that repeat or step back within their printed rounding are re-timed
    (:func:`butterfly_robot.logs.timing.retime`); ``t_text`` holds them as printed.
    """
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
            raise LogError(f"{where}, line {line_of[i]}: `{name}` is {_num(arr[i])}, not a number")
    try:
        timed = retime(run.t, t_text)
    except TimeStepError as exc:
        i = exc.index
        a = t_text[i - 1] if t_text is not None else _num(run.t[i - 1])
        b = t_text[i] if t_text is not None else _num(run.t[i])
        why = (
            f"a step back that rounding to the printed {exc.unit:g} s cannot explain"
            if exc.unit > 0
            else "a repeated time"
        )
        raise LogError(
            f"{where}, line {line_of[i]}: time goes from {a} to {b} s, {why}; it must "
            "increase. If a second recording starts there, split the log at that line"
        ) from None
    if timed.changed:
        run = dataclasses.replace(
            run, t=timed.t, retimed=timed.changed, max_time_shift=timed.max_shift
        )
    dt = np.diff(run.t)
    if float(np.median(dt)) > MAX_SPACING_S:
        raise LogError(
            f"{where}: the median time step is {float(np.median(dt)):g} s; is `t` in "
            "milliseconds? It must be in seconds"
        )
    steps = np.abs(np.diff(run.theta))
    if np.any(steps > MAX_THETA_STEP):
        i = int(np.argmax(steps > MAX_THETA_STEP)) + 1
        raise LogError(
            f"{where}, line {line_of[i]}: theta jumps by {_num(steps[i - 1])} rad in one "
            "sample; is it in degrees, or wrapped? It must be in radians, accumulated over "
            "turns"
        )
    for name in ("camera_x", "camera_y"):
        arr = getattr(run, name)
        big = np.isfinite(arr) & (np.abs(arr) > CAMERA_RANGE_M)
        if np.any(big):
            i = int(np.argmax(big))
            raise LogError(
                f"{where}, line {line_of[i]}: `{name}` = {_num(arr[i])}; is it in millimetres? "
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
    t_text: list[str] = []
    malformed: list[int] = []
    for lineno, ln in body[1:]:
        # Each line on its own: a quote left open must not join the lines after it.
        row = next(csv.reader([ln]))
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
        t_text.append(row[idx["t_s"]].strip())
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
    blank = sum(1 for _, ln in lines if not ln.strip())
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
        skipped_by_kind={"blank": blank, "comment": len(lines) - len(body) - blank},
        line=np.array(line_of, dtype=np.int64),
    )
    return _check(run, where, line_of, t_text)


def _kv_fields(body: str) -> tuple[dict[str, float], str] | None:
    """The key=value pairs of a data line and ``t`` as printed; None if malformed."""
    if _KV_LINE.fullmatch(body) is None:
        return None
    fields: dict[str, float] = {}
    t_text = ""
    for part in body.split(","):
        key, _, value = part.partition("=")
        key, value = key.strip(), value.strip()
        fields[key] = float(value) if value else math.nan
        if key == "t":
            t_text = value
    if any(k not in fields for k in _KV_REQUIRED):
        return None
    return fields, t_text


def _parse_bodies(bodies: list[str]) -> tuple[dict[str, FloatArray], list[str], NDArray[np.bool_]]:
    """Columns of the wanted keys, ``t`` as printed, and which bodies parsed.

    Lines that share a layout (the same keys in the same order, the usual case) are
    read together, a layout at a time, with string operations over all of them; any
    other line is read on its own.
    """
    n = len(bodies)
    wanted = (*_KV_REQUIRED, *_KV_OPTIONAL)
    cols = {k: np.full(n, math.nan) for k in wanted}
    t_arr = np.full(n, "", dtype=object)
    ok = np.zeros(n, dtype=bool)
    n_eq = np.fromiter(map(str.count, bodies, itertools.repeat("=")), dtype=np.int64, count=n)
    n_comma = np.fromiter(map(str.count, bodies, itertools.repeat(",")), dtype=np.int64, count=n)
    regular = n_comma == n_eq - 1

    def read_group(rows: NDArray[np.intp], k: int, checked: bool) -> bool:
        """Read lines of ``k`` pairs together; False if one of them needs a closer look."""
        m = len(rows)
        group = bodies if m == n else [bodies[i] for i in rows.tolist()]
        # "t=1,x=2" and "t=3,x=4" -> ["t", "1", "x", "2", "t", "3", "x", "4"]
        parts = "=".join(group).replace(",", "=").split("=")
        if len(parts) != 2 * m * k:
            return False
        keys, texts = parts[0::2], parts[1::2]
        if checked:  # each line matched _KV_LINE: an empty value is NaN
            texts = [v if v.strip() else "nan" for v in texts]
        elif "_" in "".join(texts):
            return False
        try:
            values = np.array(list(map(float, texts))).reshape(m, k)
        except ValueError:  # an empty value or not a number
            return False
        layout = keys[:k]
        if keys == layout * m:
            same = np.ones(m, dtype=bool)
        else:
            same = np.all(np.array(keys, dtype=object).reshape(m, k) == np.array(layout), axis=1)
        names = [key.strip() for key in layout]
        if any(r not in names for r in _KV_REQUIRED):
            return True  # these lines are read one by one (and found malformed)
        for j, key in enumerate(names):
            if key in cols:
                cols[key][rows[same]] = values[same, j]
        jt = max(j for j, key in enumerate(names) if key == "t")
        t_texts = texts[jt::k]
        if any(c.isspace() for c in set("".join(t_texts))):
            t_texts = [s.strip() for s in t_texts]
        t_arr[rows[same]] = np.array(t_texts, dtype=object)[same]
        ok[rows[same]] = True
        return True

    for k in np.unique(n_eq[regular]).tolist():
        rows = np.flatnonzero(regular & (n_eq == k))
        if not read_group(rows, k, checked=False):
            # Leave out the lines that do not parse, and read the others together.
            good = np.array([_KV_LINE.fullmatch(bodies[i]) is not None for i in rows.tolist()])
            if good.any():
                read_group(rows[good], k, checked=True)
    for i in np.flatnonzero(~ok).tolist():
        parsed = _kv_fields(bodies[i])
        if parsed is None:
            continue
        fields, t_arr[i] = parsed
        for key in wanted:
            if key in fields:
                cols[key][i] = fields[key]
        ok[i] = True
    return cols, t_arr.tolist(), ok


def _runs(
    t: FloatArray, t_text: list[str], restart: NDArray[np.bool_], between: NDArray[np.bool_]
) -> list[tuple[int, int]]:
    """Split the samples into recordings: ``[(first, end), ...]`` index ranges.

    A new recording starts after a shell prompt (``restart``: the program ended and was
    started again), where the time goes back beyond its printed rounding across lines
    that are not samples (``between``: a restart that printed its messages), and after
    a pause longer than ``PAUSE_S`` and ``PAUSE_PERIODS`` median periods. A step back
    with no such lines between is not a restart: the reader refuses it.
    """
    n = len(t)
    if n < 2:
        return [(0, n)]
    dt = np.diff(t)
    pos = dt[np.isfinite(dt) & (dt > 0)]
    pause = max(PAUSE_S, PAUSE_PERIODS * float(np.median(pos))) if pos.size else PAUSE_S
    cut = restart[1:] | (dt > pause)
    back = np.flatnonzero(between[1:] & (dt <= 0) & ~cut)
    if back.size:
        res = Resolution.from_texts(t_text)
        for i in back.tolist():
            reach = (res.unit(t_text[i]) + res.unit(t_text[i + 1])) / 2
            if t[i + 1] + reach <= t[i]:
                cut[i] = True
    cuts = [0, *(np.flatnonzero(cut) + 1).tolist(), n]
    return list(itertools.pairwise(cuts))


def _read_kv(text: str, where: str, run: int | None = None) -> RecordedRun:
    cap = scan_capture(text)
    body_lines = np.array(cap.body_lines, dtype=np.int64)
    cols, t_all, ok = _parse_bodies(cap.bodies)
    if cap.open_line is not None:
        ok &= body_lines != cap.open_line  # cut off inside: its last value may be short
    malformed = body_lines[~ok].tolist()
    if not ok.any() and not malformed:
        raise LogError(
            f"{where}: no line has `t=`: not a key=value log of a control loop (and not a CSV "
            "with a `t_s` header)"
        )
    keep = np.flatnonzero(ok)
    lines_of = body_lines[keep]
    t_text = [t_all[i] for i in keep.tolist()]
    # Lines between consecutive samples: anything that is no sample (not blank), and
    # malformed data lines; shell prompts among them mark a restart of the program.
    events = np.sort(np.concatenate([np.array(cap.event_lines, dtype=np.int64), malformed]))
    terminal = np.array(cap.terminal_lines, dtype=np.int64)
    before = np.searchsorted(events, lines_of)
    between = np.concatenate(([False], np.diff(before) > 0))
    t_before = np.searchsorted(terminal, lines_of)
    restart = np.concatenate(([False], np.diff(t_before) > 0))
    t_keep = cols["t"][keep]
    spans = _runs(t_keep, t_text, restart, between)
    if run is None:
        k = max(range(len(spans)), key=lambda j: spans[j][1] - spans[j][0])
    else:
        if not 1 <= run <= len(spans):
            raise LogError(
                f"{where}: `run` = {run}, but the log holds {len(spans)} recording(s); "
                f"choose 1 to {len(spans)}"
            )
        k = run - 1
    described: tuple[str, ...] = ()
    if len(spans) > 1:
        described = tuple(
            f"{j + 1}: lines {lines_of[a]}-{lines_of[b - 1]}, {b - a} samples, "
            f"t {t_text[a]} to {t_text[b - 1]} s"
            for j, (a, b) in enumerate(spans)
        )
    a, b = spans[k]
    sel = keep[a:b]
    arr = {key: c[sel] for key, c in cols.items()}
    # x, y repeat the last frame: a new frame is where they change. x = y = 0 is the
    # loop's "no ball seen" (the ball centre is never on the axle).
    x, y = arr["x"], arr["y"]
    fin = np.isfinite(x) & np.isfinite(y) & ~((x == 0) & (y == 0))
    new = fin.copy()
    if len(x) > 1:
        same = (x[1:] == x[:-1]) & (y[1:] == y[:-1])
        new[1:] &= ~same
    n = len(arr["t"])
    line_of = lines_of[a:b]
    rec = RecordedRun(
        t=arr["t"],
        theta=arr["theta"],
        torque=arr["torque"],
        camera_x=np.where(new, x, math.nan),
        camera_y=np.where(new, y, math.nan),
        camera_t_capture=np.full(n, math.nan),
        extra={key: arr[key] for key in _KV_OPTIONAL if np.any(np.isfinite(arr[key]))},
        source=where,
        kind="kv",
        malformed=len(malformed),
        malformed_lines=tuple(malformed[:MALFORMED_SHOWN]),
        skipped=sum(cap.kinds.values()),
        skipped_by_kind=dict(cap.kinds),
        line=line_of,
        run_index=k + 1,
        runs=described,
        stripped=dict(cap.removed),
    )
    return _check(rec, where, line_of.tolist(), t_text[a:b])


def _read_text(p: Path) -> str:
    """The log's text, decompressed by suffix (``.xz``, ``.gz``, ``.bz2``), line ends kept."""
    opener = _OPENERS.get(p.suffix.lower())
    try:
        if opener is None:
            fh: Any = open(p, encoding="utf-8", errors="replace", newline="")
        else:
            fh = opener(p, "rt", encoding="utf-8", errors="replace", newline="")
        with fh:
            text = str(fh.read(MAX_LOG_CHARS + 1))
    except OSError as exc:
        raise LogError(f"cannot read the log {str(p)!r}: {exc.strerror or exc}") from exc
    except (EOFError, lzma.LZMAError) as exc:
        raise LogError(
            f"cannot read the log {str(p)!r}: not a complete {p.suffix} file ({exc})"
        ) from exc
    if len(text) > MAX_LOG_CHARS:
        raise LogError(
            f"{p}: the log holds more than {MAX_LOG_CHARS:,} characters (about "
            f"{MAX_LOG_CHARS // 100:,} samples); split it into shorter logs"
        )
    return text


def read_log(
    path: str | os.PathLike[str],
    *,
    encoder_rad_per_count: float | None = None,
    run: int | None = None,
) -> RecordedRun:
    """Read a recorded run; the format is told from the content (a CSV header with
    ``t_s``, or key=value lines with ``t=``). Compressed logs (``.xz``, ``.gz``,
    ``.bz2``) are read directly.

    Parameters
    ----------
    path : path
    encoder_rad_per_count : float, optional
        Encoder resolution (rad), for a CSV with ``encoder_counts`` only.
    run : int, optional
        Which recording of a key=value log that holds several (the loop restarted;
        ``runs`` in the summary lists them, from 1); default the one with the most
        samples.

    Raises
    ------
    LogError
        The file is empty, has one sample, time that does not increase (beyond its
        printed rounding), a required column with no number, values out of range for
        their unit, or no known format.
    """
    p = Path(path)
    text = _read_text(p)
    where = str(p)
    found = re.search(r"^[ \t\r\f\v]*([^#\s][^\n]*)", text, re.MULTILINE)
    first = found.group(1) if found else ""
    if not first:
        raise LogError(f"{where}: no samples (an empty log)")
    if "t_s" in [h.strip() for h in first.split(",")]:
        if run not in (None, 1):
            raise LogError(f"{where}: `run` = {run}, but a CSV log holds one recording")
        return _read_csv(text, where, encoder_rad_per_count)
    if "=" in text:
        return _read_kv(text, where, run)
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
