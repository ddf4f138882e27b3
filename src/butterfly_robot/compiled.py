"""Compiled model functions: CasADi C code generation, the system C compiler, ctypes.

:func:`compile_function` turns a CasADi function with dense numeric inputs and
outputs into a Python callable backed by generated C. The call goes straight
through ``ctypes`` into preallocated buffers: about 1 µs, against about 20 µs in
CasADi's virtual machine. The numbers are the same to the last bit (tested).

Compiled libraries are cached on disk in ``$BUTTERFLY_ROBOT_CACHE``, else
``$XDG_CACHE_HOME/butterfly-robot``, else ``~/.cache/butterfly-robot``. They are
keyed by the package version and a hash of the generated source, which contains
every model parameter as a constant. A second process loads the library without
compiling. Libraries are written under a temporary name and renamed into place.

The cache heals itself: beside each library lies its SHA-256 (``.so.sha256``), checked
before the library is loaded. A library that is truncated, altered or has no checksum
is rebuilt (and, with no compiler, not loaded). With ``compiled=None`` (the default)
the package runs interpreted, with one warning, when the compiled route cannot work: no
compiler, a compiler that fails, a cache folder that cannot be written.
``compiled=True`` raises :class:`~butterfly_robot.errors.CompilerError` instead.
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import shutil
import subprocess
import tempfile
import warnings
from collections.abc import Callable
from pathlib import Path

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike, NDArray

from butterfly_robot._cache import cache_location
from butterfly_robot.errors import CompilerError

__all__ = [
    "POINT_MAP_CHUNK",
    "POINT_MAP_MIN",
    "CompiledFunction",
    "CompiledRouteWarning",
    "PointMap",
    "build_library",
    "cache_dir",
    "cache_location",
    "compile_function",
    "compiled_unavailable",
    "compiler",
    "fall_back_to_interpreted",
    "first_output_function",
    "generate_c",
    "load_library",
    "point_map",
    "use_compiled",
]

FloatArray = NDArray[np.float64]

#: Compiler flags: optimized, position independent, strict IEEE arithmetic (no
#: -ffast-math), and no fused multiply-add contraction: GCC contracts ``a*b + c`` by
#: default where the CPU has FMA (aarch64, -march=native), which rounds differently
#: from CasADi's virtual machine and from NumPy. Without it the two routes agree
#: bit for bit (tested) on every machine, not only on those without FMA.
#: ``-fno-semantic-interposition`` lets GCC inline the generated helpers (``sq``, ``fmin``)
#: inside a library instead of calling them through the PLT, and ``-fno-math-errno``
#: makes ``sqrt`` one instruction; neither changes a result (IEEE ``sqrt`` is correctly
#: rounded either way).
CFLAGS = (
    "-O2",
    "-shared",
    "-fPIC",
    "-ffp-contract=off",
    "-fno-semantic-interposition",
    "-fno-math-errno",
)


class CompiledRouteWarning(RuntimeWarning):
    """The compiled route is not available; the package runs interpreted (same numbers)."""


def cache_dir() -> Path:
    """Folder of the compiled libraries (created on demand).

    Raises
    ------
    CompilerError
        The folder cannot be created (read-only, a file in its place, full disk).
    """
    path = cache_location()
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise CompilerError(
            f"cannot create the cache folder {str(path)!r} ({exc.strerror or exc}); set "
            "$BUTTERFLY_ROBOT_CACHE to a writable folder"
        ) from exc
    return path


def _probe() -> str | None:
    """Why the compiled route cannot work here, or None if it can."""
    cc = compiler()
    if cc is None:
        return "no C compiler found (set $CC or install gcc)"
    try:
        proc = subprocess.run([cc, "--version"], capture_output=True, timeout=30)
    except (OSError, subprocess.TimeoutExpired) as exc:
        return f"the C compiler {cc!r} does not run ({exc})"
    if proc.returncode != 0:
        return f"the C compiler {cc!r} fails (`{cc} --version` exits with {proc.returncode})"
    try:
        folder = cache_dir()
        fd, name = tempfile.mkstemp(dir=folder, prefix=".probe.")
        os.close(fd)
        os.unlink(name)
    except (CompilerError, OSError) as exc:
        return f"the cache folder {str(cache_location())!r} cannot be written ({exc})"
    return None


# The probe runs one process (`cc --version`); its answer holds for the process.
_PROBE: dict[str, str | None] = {}


def compiled_unavailable() -> str | None:
    """Why the compiled route cannot be used in this process (memoized), or None."""
    # $CC and $PATH decide which compiler is found; searching for it costs 0.2 ms a call.
    key = f"{os.environ.get('CC')}|{os.environ.get('PATH')}|{cache_location()}"
    if key not in _PROBE:
        _PROBE[key] = _probe()
    return _PROBE[key]


_WARNED: set[str] = set()


def use_compiled(compiled: bool | None) -> bool:
    """Resolve a ``compiled`` option.

    ``None`` (auto): compiled if the compiled route works here; otherwise interpreted,
    with one :class:`CompiledRouteWarning` per process and reason. ``True``: compiled,
    or :class:`~butterfly_robot.errors.CompilerError` saying why not. ``False``:
    interpreted.
    """
    if compiled is False:
        return False
    if compiled is not None and compiled is not True:
        raise ValueError(f"`compiled` must be True, False or None, got {compiled!r}")
    why = compiled_unavailable()
    if why is None:
        return True
    if compiled:
        raise CompilerError(f"the compiled route was asked for, but {why}; run without --compiled")
    if why not in _WARNED and compiler() is not None:
        # No compiler at all is an ordinary set-up; a broken one deserves a word.
        _WARNED.add(why)
        warnings.warn(
            f"running interpreted (same numbers, slower): {why}",
            CompiledRouteWarning,
            stacklevel=2,
        )
    return False


def fall_back_to_interpreted(exc: Exception) -> None:
    """Warn once that a compiled build failed and the run goes on interpreted."""
    why = str(exc).splitlines()[0]
    if why not in _WARNED:
        _WARNED.add(why)
        warnings.warn(
            f"running interpreted (same numbers, slower): {why}", CompiledRouteWarning, stacklevel=3
        )


def compiler() -> str | None:
    """The system C compiler (``$CC``, ``cc``, ``gcc`` or ``clang``), or None."""
    for name in (os.environ.get("CC"), "cc", "gcc", "clang"):
        if name and shutil.which(name):
            return shutil.which(name)
    return None


def build_library(name: str, sources: dict[str, bytes], folder: Path | None = None) -> Path:
    """Compile C ``sources`` (file name -> text) into one shared library, or find it cached.

    The cache key is the hash of every source, the flags and the package version (the
    folder). ``.c`` files are compiled; other files (headers) are only written beside them.
    ``folder`` replaces the disk cache (:func:`cache_dir`).
    """
    digest_src = hashlib.sha256(" ".join(CFLAGS).encode())
    for fname in sorted(sources):
        digest_src.update(fname.encode() + b"\0" + sources[fname] + b"\0")
    target = (folder or cache_dir()) / f"{name}_{digest_src.hexdigest()[:20]}.so"
    if _verified(target):
        return target
    cc = compiler()
    if cc is None:
        state = "is damaged or unverified" if target.exists() else "is not built"
        raise CompilerError(
            f"the compiled library {str(target)!r} {state} and no C compiler was found "
            "(set $CC or install gcc); the compiled model needs one"
        )
    try:
        with tempfile.TemporaryDirectory() as tmp:
            for fname, text in sources.items():
                Path(tmp, fname).write_bytes(text)
            c_files = [str(Path(tmp, f)) for f in sorted(sources) if f.endswith(".c")]
            part = target.with_name(f".{target.name}.{os.getpid()}.part")
            try:
                proc = subprocess.run(
                    [cc, *CFLAGS, "-I", tmp, "-o", str(part), *c_files, "-lm"],
                    capture_output=True,
                    text=True,
                )
            except OSError as exc:
                raise CompilerError(f"the C compiler {cc!r} does not run: {exc}") from exc
            if proc.returncode != 0:
                part.unlink(missing_ok=True)
                raise CompilerError(
                    f"compiling {name} with {cc!r} failed (exit {proc.returncode}):\n"
                    f"{proc.stderr[-2000:]}"
                )
            digest = _file_digest(part)
            sums = target.with_name(f".{target.name}.{os.getpid()}.sha256.part")
            sums.write_text(digest + "\n", encoding="ascii")
            # Library first, then its checksum: a reader in between sees a mismatch and
            # rebuilds, never a library with a checksum that vouches for another file.
            os.replace(part, target)
            os.replace(sums, _checksum_path(target))
    except OSError as exc:
        raise CompilerError(
            f"cannot write the compiled library {str(target)!r} ({exc.strerror or exc}); set "
            "$BUTTERFLY_ROBOT_CACHE to a writable folder"
        ) from exc
    return target


def _checksum_path(library: Path) -> Path:
    return library.with_name(library.name + ".sha256")


def _file_digest(path: Path) -> str:
    with open(path, "rb") as fh:
        return hashlib.file_digest(fh, "sha256").hexdigest()


def _verified(library: Path) -> bool:
    """True if ``library`` exists and matches the checksum written beside it."""
    try:
        expected = _checksum_path(library).read_text(encoding="ascii").strip()
        return _file_digest(library) == expected
    except (OSError, UnicodeDecodeError):
        return False


def generate_c(name: str, functions: list[ca.Function]) -> bytes:
    """CasADi's C code for ``functions``, in one file named ``name``.c."""
    with tempfile.TemporaryDirectory() as tmp:
        cg = ca.CodeGenerator(f"{name}.c", {"with_header": False})
        for fn in functions:
            cg.add(fn)
        return Path(cg.generate(tmp + os.sep)).read_bytes()


def load_library(path: Path) -> ctypes.CDLL:
    """``ctypes.CDLL(path)``, with a failure to load named as such."""
    try:
        return ctypes.CDLL(str(path))
    except OSError as exc:
        raise CompilerError(f"cannot load the compiled library {str(path)!r}: {exc}") from exc


def _build(fn: ca.Function, folder: Path | None = None) -> Path:
    return build_library(fn.name(), {f"{fn.name()}.c": generate_c(fn.name(), [fn])}, folder)


class CompiledFunction:
    """A compiled CasADi function; call it like the original with numeric arguments.

    Every input and output must be dense. Outputs come back as new 1-D arrays
    (column-major, like ``numpy.asarray(casadi_output).ravel(order='F')``).
    """

    def __init__(self, fn: ca.Function, persistent: bool = True) -> None:
        for i in range(fn.n_in()):
            if not fn.sparsity_in(i).is_dense():
                raise ValueError(f"input {i} of {fn.name()!r} must be dense")
        for i in range(fn.n_out()):
            if not fn.sparsity_out(i).is_dense():
                raise ValueError(f"output {i} of {fn.name()!r} must be dense")
        self.name = fn.name()
        if persistent:
            self.path = _build(fn)
            self._lib = load_library(self.path)
        else:
            # A loaded library stays mapped after its file is gone: nothing is left on disk.
            with tempfile.TemporaryDirectory() as tmp:
                self.path = _build(fn, Path(tmp))
                self._lib = load_library(self.path)
        entry = getattr(self._lib, self.name)
        entry.restype = ctypes.c_int
        sizes = [ctypes.c_longlong() for _ in range(4)]
        getattr(self._lib, f"{self.name}_work")(*[ctypes.byref(s) for s in sizes])
        n_arg, n_res, n_iw, n_w = (max(1, s.value) for s in sizes)
        self._in = [np.zeros(fn.nnz_in(i)) for i in range(fn.n_in())]
        self._out = [np.zeros(fn.nnz_out(i)) for i in range(fn.n_out())]
        dp = ctypes.POINTER(ctypes.c_double)
        self._arg = (dp * n_arg)(*[a.ctypes.data_as(dp) for a in self._in])
        self._res = (dp * n_res)(*[a.ctypes.data_as(dp) for a in self._out])
        self._iw = (ctypes.c_longlong * n_iw)()
        self._w = (ctypes.c_double * n_w)()
        self._entry = entry
        self._fixed = (self._arg, self._res, self._iw, self._w, 0)

    def __call__(self, *args: ArrayLike) -> list[FloatArray]:
        if len(args) != len(self._in):
            raise ValueError(f"{self.name} takes {len(self._in)} arguments, got {len(args)}")
        for buf, a in zip(self._in, args, strict=True):
            # Vectors and scalars copy straight in; matrices go in column-major order.
            np.copyto(
                buf, a if np.ndim(a) <= 1 else np.ravel(np.asarray(a, dtype=float), order="F")
            )
        if self._entry(self._arg, self._res, self._iw, self._w, 0) != 0:
            raise RuntimeError(f"{self.name} failed")
        return [o.copy() for o in self._out]

    def first(self, *args: ArrayLike) -> FloatArray:
        """The first output only (a view that the next call overwrites: copy to keep), for
        scalar and 1-D inputs: no shape checks and the entry point's arguments bound once,
        because an integrator's right-hand side is called some 10^5 times per design."""
        for buf, a in zip(self._in, args, strict=True):
            buf[:] = a
        if self._entry(*self._fixed) != 0:
            raise RuntimeError(f"{self.name} failed")
        return self._out[0]


# One compiled object per CasADi function and process: generating the C source to
# find the cache entry costs about 0.1 s, the call about 1 µs.
_MEMO: dict[int, tuple[ca.Function, CompiledFunction]] = {}


def compile_function(fn: ca.Function, persistent: bool = True) -> CompiledFunction:
    """Compile ``fn`` (or load it from the disk cache) and return the callable.

    ``persistent=False`` compiles into a temporary folder, removed once the library is
    loaded: for one-off models (a randomly mismatched plant) that would only fill the cache.
    """
    if not persistent:
        return CompiledFunction(fn, persistent=False)
    hit = _MEMO.get(id(fn))
    if hit is not None and hit[0] is fn:
        return hit[1]
    compiled = CompiledFunction(fn)
    _MEMO[id(fn)] = (fn, compiled)
    return compiled


def first_output_function(fn: ca.Function) -> Callable[..., FloatArray]:
    """``fn``'s first output as a 1-D array (column-major), compiled when the compiled
    route works here (:meth:`CompiledFunction.first`, copied), else CasADi's virtual
    machine; the same numbers either way. For the right-hand sides that SciPy's
    integrators call many times."""

    def interpreted(*args: ArrayLike) -> FloatArray:
        return np.asarray(fn(*args), dtype=float).ravel(order="F")

    if use_compiled(None):
        try:
            compiled = compile_function(fn)
        except CompilerError as exc:
            fall_back_to_interpreted(exc)
        else:
            return lambda *args: compiled.first(*args).copy()
    return interpreted


#: Points per call of a compiled :class:`PointMap`.
POINT_MAP_CHUNK = 512
#: Fewest points worth a point map: one padded chunk costs about what CasADi's virtual
#: machine takes for some 50 points (its broadcast over a row costs about 2 µs per
#: point), so from here on the map is faster.
POINT_MAP_MIN = 128


class PointMap:
    """``fn`` at many points as compiled C: a map of ``fn`` over :data:`POINT_MAP_CHUNK`
    points of its first input, its other inputs the same for all points.

    ``fn``'s first input is a scalar or a column of ``k``; its outputs are scalars or
    columns. A call evaluates chunk by chunk, the last one padded with its last point
    (the padding is not returned), and gives the numbers of ``fn`` in CasADi's virtual
    machine.
    """

    def __init__(self, fn: ca.Function, chunk: int = POINT_MAP_CHUNK) -> None:
        if fn.size2_in(0) != 1 or any(fn.size2_out(i) != 1 for i in range(fn.n_out())):
            raise ValueError(f"the first input and the outputs of {fn.name()!r} must be columns")
        fixed = list(range(1, fn.n_in()))
        self._compiled = compile_function(fn.map(f"{fn.name()}_map", "serial", chunk, fixed, []))
        self.chunk = chunk
        self.n_out = int(fn.n_out())
        self.size_in = int(fn.size1_in(0))
        self.size_out = tuple(int(fn.size1_out(i)) for i in range(self.n_out))

    def __call__(self, points: ArrayLike, *fixed: ArrayLike) -> list[FloatArray]:
        """One array per output of ``fn`` at the points: ``(N,)`` for a scalar output,
        ``(N, m)`` for a column of ``m``. ``points``: any shape for a scalar first input
        (flattened), ``(N, k)`` for a column of ``k``."""
        k = self.size_in
        rows = np.asarray(points, dtype=float).reshape(-1, k)
        n = rows.shape[0]
        outs = [np.empty((n, m)) for m in self.size_out]
        full = np.empty((self.chunk, k))
        for i in range(0, n, self.chunk):
            part = rows[i : i + self.chunk]
            full[: len(part)] = part
            full[len(part) :] = part[-1]
            # The map's input is k x chunk, one point per column: in column-major order
            # that is the rows of ``full`` one after another.
            for out, m, chunk in zip(
                outs, self.size_out, self._compiled(full.reshape(-1), *fixed), strict=True
            ):
                out[i : i + len(part)] = chunk.reshape(self.chunk, m)[: len(part)]
        return [o[:, 0] if m == 1 else o for o, m in zip(outs, self.size_out, strict=True)]


# One point map per CasADi function and process (None: the compiled route is not here).
_POINT_MAPS: dict[int, tuple[ca.Function, PointMap | None]] = {}


def point_map(fn: ca.Function) -> PointMap | None:
    """The :class:`PointMap` of ``fn`` (memoized per function), or None without a
    working compiler: the caller then evaluates ``fn`` in the virtual machine."""
    hit = _POINT_MAPS.get(id(fn))
    if hit is not None and hit[0] is fn:
        return hit[1]
    mapped = None
    if use_compiled(None):
        try:
            mapped = PointMap(fn)
        except CompilerError:
            mapped = None
    _POINT_MAPS[id(fn)] = (fn, mapped)
    return mapped
