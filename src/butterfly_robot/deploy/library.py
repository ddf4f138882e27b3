"""Build an exported controller with the system C compiler and drive it from Python.

:class:`ExportedController` loads ``libbfr_controller`` through ``ctypes``; the
package's realistic loop runs it in place of its own observer and controller
(software in the loop, :func:`butterfly_robot.simulation.closed_loop.simulate_closed_loop`
with ``exported=``) and :mod:`butterfly_robot.deploy.replay` feeds it recorded runs.
"""

from __future__ import annotations

import ctypes
import json
import subprocess
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from butterfly_robot.compiled import build_library, compiler, load_library
from butterfly_robot.errors import CompilerError

__all__ = [
    "STATUS_BITS",
    "ExportedController",
    "StepOutput",
    "build_program",
    "describe_status",
]

FloatArray = NDArray[np.float64]

#: Status bits of ``bfr_step``, as ``bfr_controller.h`` defines them.
CAMERA_LOST, BAD_INPUT, ROLLED_BACK, DIVERGED = 1, 2, 4, 8
SATURATED, CAMERA_REJECTED, TIMING = 256, 512, 1024
STATUS_BITS = {
    CAMERA_LOST: "camera_lost",
    BAD_INPUT: "bad_input",
    ROLLED_BACK: "rolled_back",
    DIVERGED: "diverged",
    SATURATED: "saturated",
    CAMERA_REJECTED: "camera_rejected",
    TIMING: "timing",
}
#: The fault bits: torque at the safe value while one is set.
FAULTS = CAMERA_LOST | BAD_INPUT | ROLLED_BACK | DIVERGED
#: Flags of every build: strict C99, and no fused multiply-add contraction (the
#: package's compiled route uses the same, so the numbers agree bit for bit).
STRICT = ("-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-ffp-contract=off")
#: Flags of the sanitized build of the line-protocol program.
SANITIZE = (
    "-O1",
    "-g",
    "-fsanitize=address,undefined",
    "-fno-omit-frame-pointer",
    "-fno-sanitize-recover=all",
)
_SOURCES = ("bfr_controller.c", "bfr_numerics.c")


def describe_status(status: int) -> list[str]:
    """Names of the bits set in a ``bfr_step`` status."""
    return [name for bit, name in STATUS_BITS.items() if status & bit]


def _cc() -> str:
    cc = compiler()
    if cc is None:
        raise CompilerError(
            "no C compiler found (set $CC or install gcc); building the "
            "exported controller needs one"
        )
    return cc


def _run(cmd: list[str], what: str) -> None:
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise CompilerError(
            f"building {what} failed (exit {proc.returncode}):\n{proc.stderr[-3000:]}"
        )


def build_program(
    folder: str | Path, out: str | Path, *, sanitize: bool = False, optimize: str = "-O2"
) -> Path:
    """Compile the line-protocol program ``main.c`` (with ``-fsanitize=address,undefined``
    if ``sanitize``)."""
    src = Path(folder)
    flags = [*STRICT, *(SANITIZE if sanitize else (optimize,))]
    _run(
        [
            _cc(),
            *flags,
            "-I",
            str(src),
            *(str(src / f) for f in (*_SOURCES, "main.c")),
            "-o",
            str(out),
            "-lm",
        ],
        "the line-protocol program",
    )
    return Path(out)


class _Camera(ctypes.Structure):
    _fields_ = [
        ("t_capture_s", ctypes.c_double),
        ("x_m", ctypes.c_double),
        ("y_m", ctypes.c_double),
    ]


class _Output(ctypes.Structure):
    _fields_ = [
        ("torque_Nm", ctypes.c_double),
        ("state", ctypes.c_double * 4),
        ("disturbance_Nm", ctypes.c_double),
        ("radius_error", ctypes.c_double),
        ("transverse", ctypes.c_double * 3),
        ("phase_rad", ctypes.c_double),
        ("status", ctypes.c_int),
    ]


@dataclass(frozen=True)
class StepOutput:
    """One ``bfr_step``: torque (N m), estimate ``(theta, varphi, theta_dot, varphi_dot)``,
    disturbance (N m), ``x_perp = (y, y_dot, I)``, phase (rad), status bits and the
    estimated relative ball-radius error (0 without the radius state)."""

    torque: float
    state: tuple[float, float, float, float]
    disturbance: float
    transverse: tuple[float, float, float]
    phase: float
    status: int
    radius_error: float = 0.0

    @property
    def faults(self) -> list[str]:
        return describe_status(self.status & FAULTS)


class ExportedController:
    """An exported controller folder, built and loaded (one ``bfr_context``).

    Parameters
    ----------
    folder : path
        What ``export-controller`` wrote.
    library : path, optional
        A library built from it (e.g. by its ``Makefile``); default: build it with the
        system C compiler into the package's cache (once per source).
    """

    def __init__(self, folder: str | Path, library: str | Path | None = None) -> None:
        self.folder = Path(folder)
        try:
            self.description: dict[str, Any] = json.loads(
                (self.folder / "export.json").read_text(encoding="utf-8")
            )
        except (OSError, ValueError) as exc:
            raise ValueError(
                f"{str(self.folder)!r} is not an exported controller folder "
                f"(export.json: {exc}); write one with export-controller"
            ) from exc
        #: The library's C sources (file name -> bytes; not ``main.c``), as read now.
        self.sources: dict[str, bytes] = {
            f.name: f.read_bytes()
            for f in sorted(self.folder.iterdir())
            if f.suffix in (".c", ".h") and f.name != "main.c"
        }
        if library is None:
            # Built into the package's cache (keyed by the sources' hash), not into the
            # folder: the folder holds only what export-controller wrote.
            lib_path = build_library("bfr_controller", self.sources)
        else:
            lib_path = Path(library)
        self._lib = load_library(lib_path)
        self._lib.bfr_context_size.restype = ctypes.c_long
        self._lib.bfr_init.restype = ctypes.c_int
        self._lib.bfr_init.argtypes = [ctypes.c_void_p, ctypes.c_void_p]
        self._lib.bfr_step.restype = ctypes.c_int
        self._lib.bfr_step.argtypes = [
            ctypes.c_void_p,
            ctypes.c_double,
            ctypes.c_double,
            ctypes.POINTER(_Camera),
            ctypes.POINTER(_Output),
        ]
        self._ctx = ctypes.create_string_buffer(int(self._lib.bfr_context_size()))
        self._out = _Output()
        self._cam = _Camera()
        self._x0 = (ctypes.c_double * 4)()
        settings = self.description["settings"]
        self.control_rate = float(settings["control_rate"])
        self.torque_limit = float(settings["torque_limit"])
        self.encoder_counts = int(self.description["observer"]["encoder_counts"])

    def init(self, x0: ArrayLike | None = None) -> int:
        """``bfr_init``: start from ``x0 = (theta, varphi, theta_dot, varphi_dot)`` or,
        with ``None``, from the designed launch state. Returns the status."""
        if x0 is None:
            return int(self._lib.bfr_init(self._ctx, None))
        arr = np.asarray(x0, dtype=float).ravel()
        if arr.shape != (4,):
            raise ValueError(f"`x0` must have 4 entries, got shape {np.shape(x0)}")
        for i in range(4):
            self._x0[i] = float(arr[i])
        return int(self._lib.bfr_init(self._ctx, self._x0))

    def step_torque(
        self, t: float, counts: float, camera: tuple[float, float, float] | None = None
    ) -> float:
        """``bfr_step``; returns only the torque (N m). :attr:`last` holds the rest."""
        cam = None
        if camera is not None:
            self._cam.t_capture_s, self._cam.x_m, self._cam.y_m = camera
            cam = ctypes.byref(self._cam)
        self._lib.bfr_step(self._ctx, t, counts, cam, ctypes.byref(self._out))
        return float(self._out.torque_Nm)

    @property
    def last_status(self) -> int:
        """Status bits of the last ``bfr_step``."""
        return int(self._out.status)

    @property
    def last(self) -> StepOutput:
        o = self._out
        st, tr = o.state, o.transverse
        return StepOutput(
            float(o.torque_Nm),
            (float(st[0]), float(st[1]), float(st[2]), float(st[3])),
            float(o.disturbance_Nm),
            (float(tr[0]), float(tr[1]), float(tr[2])),
            float(o.phase_rad),
            int(o.status),
            float(o.radius_error),
        )

    def step(
        self, t: float, counts: float, camera: tuple[float, float, float] | None = None
    ) -> StepOutput:
        """``bfr_step`` with the whole output."""
        self.step_torque(t, counts, camera)
        return self.last
