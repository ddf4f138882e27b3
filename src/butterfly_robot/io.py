"""Safe file output.

Three rules hold for everything the package writes (see ``docs/reliability.md``):

1. **Nothing half-written.** A file is written under a temporary name beside its
   target and moved into place when complete; an output folder is filled as a hidden
   sibling and swapped in whole.
2. **Nothing overwritten that the package did not write.** A single file (an export,
   an animation, a saved run) is never put over an existing file. An output folder is
   replaced (``force=True``) only if every file in it is listed in the manifest
   :data:`MANIFEST` the package wrote there; folders that hold the working directory
   or the home folder (``.``, ``..``, ``/``, ``~`` ...) are refused outright.
3. **One complete version at every instant.** The new folder is swapped in with one
   ``rename`` (an atomic exchange where the kernel has one), the old version is then
   deleted file by file from its manifest, never with a recursive delete. Whether the
   target may be replaced is checked before any work and again at the swap.

Files get the user's umask (``0666 & ~umask``, folders ``0777 & ~umask``).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import errno
import json
import math
import os
import sys
import tempfile
import threading
import uuid
from collections.abc import Callable
from pathlib import Path
from typing import IO, Any

import numpy as np

from butterfly_robot._version import __version__
from butterfly_robot.errors import OutputPathError

__all__ = [
    "MANIFEST",
    "atomic_write",
    "atomic_write_json",
    "atomic_write_text",
    "check_new_file",
    "prepare_output_dir",
    "to_jsonable",
    "write_folder",
]

#: The file that marks a folder as written by the package and lists its files.
MANIFEST = ".butterfly-robot-manifest.json"
#: Foreign files named in an error message, at most.
_SHOWN = 5

_UMASK_LOCK = threading.Lock()


def _umask() -> int:
    """The process umask, read without changing it where the kernel reports it."""
    try:
        for line in Path("/proc/self/status").read_text(encoding="ascii").splitlines():
            if line.startswith("Umask:"):
                return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    # No getter elsewhere: set and restore. Another thread creating a file between the
    # two calls would see 0o022, so this is only the fallback.
    with _UMASK_LOCK:
        mask = os.umask(0o022)
        os.umask(mask)
    return mask


def _file_mode() -> int:
    return 0o666 & ~_umask()


def _dir_mode() -> int:
    return 0o777 & ~_umask()


# --------------------------------------------------------------------------- files


def check_new_file(path: str | os.PathLike[str], what: str = "output file") -> Path:
    """``path`` as a :class:`Path` if a new file may be written there.

    Raises
    ------
    OutputPathError
        ``path`` exists (the package never overwrites a file), is a folder, or its
        parent folder does not exist (the package does not create it).
    """
    p = Path(path)
    if str(path) == "" or p.name in ("", ".", ".."):
        raise OutputPathError(f"{what} {str(path)!r} is not a file name")
    if p.is_symlink() or p.exists():
        kind = "a folder" if p.is_dir() else "a file"
        raise OutputPathError(
            f"{what} {str(p)!r} exists ({kind}); the package does not overwrite files: "
            "choose a new name or move the old one away"
        )
    parent = p.parent
    if not parent.is_dir():
        raise OutputPathError(
            f"the folder {str(parent)!r} of {what} {str(p)!r} does not exist; create it first"
        )
    return p


def _place_new(tmp: Path, path: Path) -> None:
    """Move the complete file ``tmp`` to ``path``, failing if ``path`` exists."""
    try:
        # A hard link never replaces an existing file: the check and the move are one step.
        os.link(tmp, path)
    except FileExistsError:
        raise OutputPathError(
            f"{str(path)!r} appeared while it was being written; it was left alone "
            "(choose a new name)"
        ) from None
    except OSError as exc:
        if exc.errno not in (errno.EPERM, errno.ENOTSUP, errno.EXDEV, errno.EMLINK):
            raise
        # A file system without hard links: check, then rename (a small window).
        if path.exists() or path.is_symlink():
            raise OutputPathError(
                f"{str(path)!r} appeared while it was being written; it was left alone"
            ) from None
        os.rename(tmp, path)
        return
    os.unlink(tmp)


def atomic_write(path: str | os.PathLike[str], writer: Callable[[IO[bytes]], object]) -> Path:
    """Call ``writer(file)`` on a temporary file beside ``path``, then move it to ``path``.

    The file is complete before it appears under its name; it never replaces an
    existing file (:func:`check_new_file`), and it gets the user's umask.

    Raises
    ------
    OutputPathError
        See :func:`check_new_file`.
    OSError
        The folder cannot be written (read-only, full disk, ...).
    """
    target = check_new_file(path)
    fd, tmp_name = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".part", dir=target.parent)
    tmp = Path(tmp_name)
    try:
        os.fchmod(fd, _file_mode())
        with os.fdopen(fd, "wb") as fh:
            writer(fh)
            fh.flush()
            os.fsync(fh.fileno())
        _place_new(tmp, target)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return target


def atomic_write_text(path: str | os.PathLike[str], text: str) -> Path:
    """Write ``text`` (UTF-8) to the new file ``path`` (see :func:`atomic_write`)."""
    data = text.encode("utf-8")

    def write(fh: IO[bytes]) -> None:
        fh.write(data)

    return atomic_write(path, write)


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


def atomic_write_json(path: str | os.PathLike[str], data: Any) -> Path:
    """Write ``data`` (see :func:`to_jsonable`) as indented JSON to the new file ``path``."""
    text = json.dumps(to_jsonable(data), indent=2, sort_keys=False, allow_nan=False)
    return atomic_write_text(path, text + "\n")


# --------------------------------------------------------------------------- folders


def _protected(resolved: Path) -> str | None:
    """Why ``resolved`` may never be an output folder, or None."""
    if resolved == Path(resolved.anchor):
        return "it is the root of the file system"
    try:
        home = Path.home().resolve()
    except (RuntimeError, KeyError, OSError):
        home = None
    cwd = Path.cwd().resolve()
    if resolved == cwd:
        return "it is the current folder"
    if cwd.is_relative_to(resolved):
        return "it holds the current folder"
    if home is not None and resolved == home:
        return "it is the home folder"
    if home is not None and home.is_relative_to(resolved):
        return "it holds the home folder"
    return None


def _read_manifest(folder: Path) -> set[str] | None:
    """The relative paths the package wrote into ``folder``, or None if it has no manifest."""
    try:
        data = json.loads((folder / MANIFEST).read_text(encoding="utf-8"))
        files = data["files"]
        if data.get("written_by") != "butterfly-robot" or not isinstance(files, list):
            return None
        return {str(f) for f in files}
    except (OSError, ValueError, KeyError, TypeError):
        return None


def _tree(folder: Path) -> tuple[list[str], list[str]]:
    """Relative paths of the files (and links) and of the sub-folders under ``folder``."""
    files: list[str] = []
    dirs: list[str] = []
    for root, dnames, fnames in os.walk(folder, followlinks=False):
        rel = Path(root).relative_to(folder)
        for d in dnames:
            p = Path(root, d)
            # A link to a folder is a file here: it is never entered, never deleted through.
            (files if p.is_symlink() else dirs).append((rel / d).as_posix())
        files.extend((rel / f).as_posix() for f in fnames)
    return files, dirs


def _foreign(folder: Path) -> list[str]:
    """Files in ``folder`` that the package did not write (its manifest does not list)."""
    listed = _read_manifest(folder) or set()
    files, _ = _tree(folder)
    return sorted(f for f in files if f != MANIFEST and f not in listed)


def _check_replaceable(target: Path, *, force: bool) -> None:
    if target.is_symlink():
        raise OutputPathError(
            f"output folder {str(target)!r} is a symbolic link; give the folder itself"
        )
    if not target.exists():
        return
    if not target.is_dir():
        raise OutputPathError(f"output path {str(target)!r} exists and is not a folder")
    if not any(target.iterdir()):
        return
    if not force:
        raise OutputPathError(
            f"output folder {str(target)!r} exists and is not empty; pass --force to replace "
            "an output the package wrote there, or choose a new folder"
        )
    foreign = _foreign(target)
    if foreign:
        shown = ", ".join(foreign[:_SHOWN]) + (" ..." if len(foreign) > _SHOWN else "")
        raise OutputPathError(
            f"output folder {str(target)!r} holds {len(foreign)} file(s) the package did not "
            f"write ({shown}); --force replaces only the package's own output: choose a new "
            "folder or move those files away"
        )


def prepare_output_dir(path: str | os.PathLike[str], *, force: bool) -> Path:
    """Check, before any work, that an output folder can be written at ``path``.

    Returns the absolute path. The same checks run again at the swap
    (:func:`write_folder`), so a file that appears meanwhile is not lost.

    Raises
    ------
    OutputPathError
        ``path`` is, or holds, the current, home or root folder; is a symbolic link or a
        file; is not empty and ``force`` is False; holds files the package did not write;
        or its parent folder does not exist.
    OSError
        The parent folder cannot be written (read-only, no permission, full disk).
    """
    if str(path) == "":
        raise OutputPathError("the output folder must not be an empty string")
    p = Path(path).expanduser()
    absolute = Path(os.path.abspath(p))
    resolved = absolute.resolve()
    why = _protected(resolved)
    if why is not None:
        raise OutputPathError(
            f"output folder {str(path)!r} is refused: {why}; give a new folder such as "
            "'report' or 'out/run1'"
        )
    parent = absolute.parent
    if not parent.is_dir():
        raise OutputPathError(
            f"the parent folder {str(parent)!r} of output folder {str(path)!r} does not exist; "
            "create it first"
        )
    _check_replaceable(absolute, force=force)
    # Probe: a read-only or full target fails here, not after a long study.
    probe = Path(tempfile.mkdtemp(prefix=f".{absolute.name}.", suffix=".probe", dir=parent))
    probe.rmdir()
    return absolute


def _write_manifest(folder: Path) -> None:
    files, _ = _tree(folder)
    data = {
        "written_by": "butterfly-robot",
        "package_version": __version__,
        "files": sorted(files),
    }
    atomic_write_json(folder / MANIFEST, data)


_RENAME_EXCHANGE = 2
_AT_FDCWD = -100


def _exchange(a: Path, b: Path) -> bool:
    """Swap ``a`` and ``b`` in one step (Linux ``renameat2``); False where unsupported."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        fn = libc.renameat2
    except (OSError, AttributeError):
        return False
    fn.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    rc = fn(_AT_FDCWD, os.fsencode(a), _AT_FDCWD, os.fsencode(b), _RENAME_EXCHANGE)
    if rc == 0:
        return True
    err = ctypes.get_errno()
    if err in (errno.EINVAL, errno.ENOSYS, errno.ENOTSUP):
        return False
    raise OSError(err, os.strerror(err), str(b))


def _remove_tree_files(folder: Path, files: list[str], dirs: list[str]) -> None:
    """Delete ``files`` (relative to ``folder``), then every folder left empty."""
    for f in files:
        (folder / f).unlink(missing_ok=True)
    for d in [*sorted(dirs, key=lambda s: s.count("/"), reverse=True), "."]:
        try:
            (folder / d).rmdir()
        except OSError:
            pass  # not empty: something that is not ours stays


def _remove_owned(folder: Path) -> list[str]:
    """Delete what the manifest of ``folder`` lists, then the emptied folders.

    Returns the files left because the package did not write them (normally none).
    """
    listed = _read_manifest(folder) or set()
    files, dirs = _tree(folder)
    left = [f for f in files if f not in listed and f != MANIFEST]
    ours = [f for f in files if f in listed] + ([] if left else [MANIFEST])
    _remove_tree_files(folder, ours, dirs)
    return left


def _swap_in(new: Path, target: Path, *, force: bool) -> None:
    """Put the complete folder ``new`` at ``target``; the old version is removed after."""
    _check_replaceable(target, force=force)
    if not target.exists():
        try:
            # rename() onto a missing path or an empty folder: never onto a filled one.
            os.rename(new, target)
            return
        except OSError as exc:
            if exc.errno not in (errno.ENOTEMPTY, errno.EEXIST, errno.ENOTDIR):
                raise
            _check_replaceable(target, force=force)
    if _exchange(new, target):
        old = new
    else:
        old = target.with_name(f".{target.name}.{uuid.uuid4().hex[:12]}.old")
        os.rename(target, old)
        try:
            os.rename(new, target)
        except BaseException:
            os.rename(old, target)
            raise
    left = _remove_owned(old)
    if left:
        print(
            f"butterfly-robot: warning: the previous output was moved to {str(old)!r}; it kept "
            f"{len(left)} file(s) the package did not write",
            file=sys.stderr,
        )


def write_folder(
    path: str | os.PathLike[str], writer: Callable[[Path], None], *, force: bool
) -> Path:
    """Fill the output folder ``path`` in one piece.

    ``writer(tmp)`` fills a fresh hidden sibling ``tmp``; the package's manifest is
    added, and the folder is swapped in for ``path``. A failure in ``writer`` removes
    ``tmp`` and leaves ``path`` as it was.

    Raises
    ------
    OutputPathError
        See :func:`prepare_output_dir` (checked before ``writer`` runs and again at the
        swap; if the check fails at the swap, the new output is kept in ``tmp`` and the
        message says where).
    """
    target = prepare_output_dir(path, force=force)
    tmp = Path(tempfile.mkdtemp(prefix=f".{target.name}.", suffix=".new", dir=target.parent))
    try:
        os.chmod(tmp, _dir_mode())
        writer(tmp)
        _write_manifest(tmp)
    except BaseException:
        _remove_owned_or_all(tmp)
        raise
    try:
        _swap_in(tmp, target, force=force)
    except OutputPathError as exc:
        raise OutputPathError(f"{exc}. The new output is kept in {str(tmp)!r}") from None
    return target


def _remove_owned_or_all(tmp: Path) -> None:
    """Remove a temporary folder the package made and filled itself (no manifest yet)."""
    _remove_tree_files(tmp, *_tree(tmp))
