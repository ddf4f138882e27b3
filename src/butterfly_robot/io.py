"""Safe file output: every file is written under a temporary name in its target
folder and renamed when complete, so a failed or interrupted run never leaves a
half-written file under the final name."""

from __future__ import annotations

import json
import math
import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import IO, Any

import numpy as np

__all__ = [
    "atomic_write",
    "atomic_write_json",
    "atomic_write_text",
    "check_output_dir",
    "to_jsonable",
    "write_folder",
]


def atomic_write(path: Path, writer: Callable[[IO[bytes]], None]) -> None:
    """Call ``writer(file)`` on a temporary file beside ``path``, then rename it to ``path``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".part", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            writer(fh)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def atomic_write_text(path: Path, text: str) -> None:
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    data = text.encode("utf-8")

    def write(fh: IO[bytes]) -> None:
        fh.write(data)

    atomic_write(path, write)


def to_jsonable(obj: Any) -> Any:
    """``obj`` with NumPy scalars and arrays as Python values and NaN/inf as ``None``.

    Strict JSON has no NaN; every JSON file and ``--json`` output goes through here.
    """
    if isinstance(obj, np.ndarray):
        return to_jsonable(obj.tolist())
    if isinstance(obj, np.generic):
        return to_jsonable(obj.item())
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [to_jsonable(v) for v in obj]
    return obj


def atomic_write_json(path: Path, data: Any) -> None:
    """Write ``data`` (see :func:`to_jsonable`) as indented JSON to ``path`` atomically."""
    text = json.dumps(to_jsonable(data), indent=2, sort_keys=False, allow_nan=False)
    atomic_write_text(path, text + "\n")


def check_output_dir(path: Path, *, force: bool) -> None:
    """Raise ``FileExistsError`` if ``path`` is a file, or a non-empty folder without ``force``."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise FileExistsError(f"output path {str(path)!r} exists and is not a folder")
    if path.is_dir() and any(path.iterdir()) and not force:
        raise FileExistsError(
            f"output folder {str(path)!r} exists and is not empty; pass --force to overwrite"
        )


def write_folder(path: Path, writer: Callable[[Path], None], *, force: bool) -> Path:
    """Fill a folder atomically: ``writer(tmp)`` fills a fresh sibling, which then
    replaces ``path``. A failure leaves neither a half-filled ``path`` nor the sibling.

    Raises
    ------
    FileExistsError
        ``path`` exists, is not empty and ``force`` is False (checked before any work).
    """
    import shutil

    path = Path(path)
    check_output_dir(path, force=force)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.", dir=path.parent))
    try:
        writer(tmp)
        if path.exists():
            shutil.rmtree(path)
        tmp.rename(path)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return path
