"""The realistic loop compiled end to end (``realistic_loop.c``).

One library holds the loop's driver, the plant (its parameters are run-time inputs,
:mod:`butterfly_robot.simulation._plant`) and the controller with its observer (the
exported controller's C, ``bfr_controller.c``). It runs the ticks of
:func:`~butterfly_robot.simulation.closed_loop.simulate_closed_loop` in the same
order with the same arithmetic, so the two give the same bits for the same seed; the
camera noise is drawn by NumPy and handed over.

Two builds: the package loop (``bfr_controller.c`` with
``BFR_SIMULATE_PACKAGE_LOOP``: the Python loop has no safe state) and software in the
loop (an exported folder's own sources, safe states included).
"""

from __future__ import annotations

import ctypes
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from butterfly_robot._memo import Memo
from butterfly_robot.compiled import build_library, generate_c, load_library
from butterfly_robot.simulation._plant import PLANT_PARAMETERS, PlantFunctions

__all__ = ["LoopRun", "NativeLoop", "native_loop", "package_controller_files"]

FloatArray = NDArray[np.float64]

#: Control ticks per call into C (progress and Ctrl-C are looked at in between).
CHUNK_TICKS = 5000
#: Result codes of ``bfr_sim_run``.
RESULTS = {1: "completed", 2: "contact_lost", 3: "slipped", 4: "failed"}
ERRORS = {
    -1: "a plant function failed",
    -2: "the camera noise or the frame queue ran out (a bug: please report it)",
    -3: "the stored samples ran out (a bug: please report it)",
}
#: A number no torque, position or error of the robot reaches: the package loop has no
#: such limits, so the controller's checks are given these.
UNLIMITED = 1e300

_SOURCE = Path(__file__).parent / "c" / "realistic_loop.c"
_DP = ctypes.POINTER(ctypes.c_double)


class _Config(ctypes.Structure):
    _fields_ = [
        ("n_steps", ctypes.c_long),
        ("every", ctypes.c_long),
        ("latency_steps", ctypes.c_long),
        ("h", ctypes.c_double),
        ("enc_q", ctypes.c_double),
        ("camera_period", ctypes.c_double),
        ("mu", ctypes.c_double),
        ("direction", ctypes.c_double),
        ("check_contact", ctypes.c_int),
        ("p_plant", ctypes.c_double * len(PLANT_PARAMETERS)),
    ]


class _Record(ctypes.Structure):
    _fields_ = [
        ("capacity", ctypes.c_long),
        ("n", ctypes.c_long),
        *((name, _DP) for name in ("t", "xi", "varphi", "u", "fn", "fs", "energy")),
        *((name, _DP) for name in ("log_t", "log_theta", "log_counts", "log_u", "log_cam")),
    ]


@dataclass(frozen=True)
class LoopRun:
    """What one run of the loop returns, compiled or stepped in Python: the stored
    series, how it ended (``result``; ``event_*`` NaN when completed), with
    ``record_measurements`` the per-tick log (NaN where not reached), and the loop's
    wall time (s, without building, loading or compiling anything)."""

    result: str
    ticks: int
    event_t: float
    event_state: tuple[float, float, float, float]
    rolled_one_way: bool
    status_seen: int
    t: FloatArray
    xi: FloatArray
    varphi: FloatArray
    u: FloatArray
    normal_force: FloatArray
    friction_force: FloatArray
    energy: FloatArray
    log: dict[str, FloatArray] | None
    wall_time: float


def package_controller_files(robot: Any, controller: Any, opts: Any) -> dict[str, bytes]:
    """The controller's C for the package loop with ``opts``: the observer as
    :class:`~butterfly_robot.control.observer.LatencyEKF` is set up by the loop, no
    safe state, no limit but the loop's torque limit."""
    from butterfly_robot.deploy.export import ExportSettings, controller_c_files

    rate = float(opts.control_rate)
    settings = ExportSettings(
        control_rate=rate,
        torque_limit=opts.torque_limit if opts.torque_limit is not None else UNLIMITED,
        camera_timeout=UNLIMITED,
        # The Python filter keeps latency_steps + 2 steps; so does this one.
        max_latency=round(opts.camera_latency * rate) / rate,
        y_limit=UNLIMITED,
        position_limit=UNLIMITED,
    )
    files = controller_c_files(robot, controller, opts.observer_settings(), settings, np.zeros(4))
    files["bfr_controller.c"] = b"#define BFR_SIMULATE_PACKAGE_LOOP\n" + files["bfr_controller.c"]
    return files


class NativeLoop:
    """The compiled loop for one controller build and one plant model (see module doc)."""

    def __init__(self, controller_files: dict[str, bytes], plant: PlantFunctions) -> None:
        fns = [plant.step, plant.out]
        sizes = {
            "ARG": max(int(f.sz_arg()) for f in fns),
            "RES": max(int(f.sz_res()) for f in fns),
            "IW": max(1, max(int(f.sz_iw()) for f in fns)),
            "W": max(1, max(int(f.sz_w()) for f in fns)),
        }
        history = _define(controller_files["bfr_config.h"], "BFR_HISTORY")
        lines = [
            "#ifndef BFR_SIM_CONFIG_H",
            "#define BFR_SIM_CONFIG_H",
            f"#define BFR_SIM_NP {len(PLANT_PARAMETERS)}",
            # Frames in flight never outnumber the observer's buffer of latency + 2 steps.
            f"#define BFR_SIM_QUEUE {history + 1}",
            *(f"#define BFR_SIM_SZ_{k} {v}" for k, v in sizes.items()),
            "#endif",
            "",
        ]
        sources = dict(controller_files)
        sources["bfr_sim_config.h"] = "\n".join(lines).encode()
        sources["bfr_plant.c"] = generate_c("bfr_plant", fns)
        sources["realistic_loop.c"] = _SOURCE.read_bytes()
        self.path = build_library("bfr_realistic_loop", sources)
        lib = load_library(self.path)
        for name in ("bfr_sim_size", "bfr_sim_config_size", "bfr_sim_record_size"):
            getattr(lib, name).restype = ctypes.c_long
        if (lib.bfr_sim_config_size(), lib.bfr_sim_record_size()) != (
            ctypes.sizeof(_Config),
            ctypes.sizeof(_Record),
        ):
            raise RuntimeError("realistic_loop.c and its Python binding disagree on a struct")
        lib.bfr_sim_init.restype = ctypes.c_int
        lib.bfr_sim_init.argtypes = [ctypes.c_void_p, _DP, _DP, _DP]
        lib.bfr_sim_run.restype = ctypes.c_int
        lib.bfr_sim_run.argtypes = [
            ctypes.c_void_p,
            ctypes.POINTER(_Config),
            ctypes.c_long,
            _DP,
            ctypes.c_long,
            ctypes.POINTER(_Record),
        ]
        lib.bfr_sim_outcome.restype = None
        self._lib = lib
        self._size = int(lib.bfr_sim_size())
        self._history = history

    def run(
        self,
        *,
        xi0: FloatArray,
        x0: FloatArray,
        xi_ctrl0: FloatArray | None,
        p_plant: FloatArray,
        opts: Any,
        rng: np.random.Generator,
        direction: float,
        tick: Callable[[int, int], None] | None = None,
    ) -> LoopRun:
        """One run with the loop options ``opts``; ``tick(k, n_steps)`` between chunks
        (progress, Ctrl-C)."""
        rate = float(opts.control_rate)
        h = 1.0 / rate
        n_steps = round(opts.duration * rate)
        every = max(1, round(opts.sample_dt * rate))
        latency = round(opts.camera_latency * rate)
        if latency + 2 > self._history:
            raise ValueError(
                f"the controller was built for a camera latency of at most "
                f"{(self._history - 2) / rate:g} s, the loop has {opts.camera_latency:g} s"
            )
        cfg = _Config(
            n_steps=n_steps,
            every=every,
            latency_steps=latency,
            h=h,
            enc_q=2 * math.pi / opts.encoder_counts,
            camera_period=1.0 / float(opts.camera_rate),
            mu=math.nan if opts.mu is None else float(opts.mu),
            direction=direction,
            check_contact=int(bool(opts.check_contact)),
        )
        for i, v in enumerate(p_plant):
            cfg.p_plant[i] = float(v)
        # The Python loop draws two normals per capture from the same generator.
        n_frames = math.ceil(opts.duration * float(opts.camera_rate)) + 2
        noise = np.ascontiguousarray(rng.normal(0.0, opts.camera_noise, (n_frames, 2)))
        cap = n_steps // every + 3
        series = {k: np.zeros(cap) for k in ("t", "varphi", "u", "fn", "fs", "energy")}
        xi_rows = np.zeros((cap, 4))
        rec = _Record(capacity=cap, n=0)
        rec.xi = xi_rows.ctypes.data_as(_DP)
        for k, arr in series.items():
            setattr(rec, k, arr.ctypes.data_as(_DP))
        log: dict[str, FloatArray] | None = None
        if opts.record_measurements:
            log = {k: np.full(n_steps + 1, math.nan) for k in ("t", "theta", "counts", "u")}
            log["cam"] = np.full((n_steps + 1, 3), math.nan)
            for k, arr in log.items():
                setattr(rec, "log_" + k, arr.ctypes.data_as(_DP))
        sim = ctypes.create_string_buffer(self._size)

        def vec(a: Any) -> Any:
            return np.ascontiguousarray(a, dtype=float).ctypes.data_as(_DP)

        keep = [np.ascontiguousarray(a, dtype=float) for a in (xi0, x0)]
        ctrl = None if xi_ctrl0 is None else np.ascontiguousarray(xi_ctrl0, dtype=float)
        self._lib.bfr_sim_init(
            sim, *(a.ctypes.data_as(_DP) for a in keep), None if ctrl is None else vec(ctrl)
        )
        start = time.perf_counter()
        k_stop = 0
        while True:
            k_stop = min(k_stop + CHUNK_TICKS, n_steps + 1)
            rc = self._lib.bfr_sim_run(
                sim, ctypes.byref(cfg), k_stop, vec(noise), n_frames, ctypes.byref(rec)
            )
            if rc < 0:
                raise RuntimeError(f"the compiled realistic loop failed: {ERRORS.get(rc, rc)}")
            if rc != 0 or k_stop > n_steps:
                break
            if tick is not None:
                tick(k_stop, n_steps)
        wall = time.perf_counter() - start
        k_end, event_t = ctypes.c_long(), ctypes.c_double()
        event_state = np.zeros(4)
        rolled, seen = ctypes.c_int(), ctypes.c_int()
        self._lib.bfr_sim_outcome(
            sim,
            ctypes.byref(k_end),
            ctypes.byref(event_t),
            event_state.ctypes.data_as(_DP),
            ctypes.byref(rolled),
            ctypes.byref(seen),
        )
        n = rec.n
        return LoopRun(
            result=RESULTS[rc],
            ticks=int(k_end.value),
            event_t=float(event_t.value),
            event_state=(
                float(event_state[0]),
                float(event_state[1]),
                float(event_state[2]),
                float(event_state[3]),
            ),
            rolled_one_way=bool(rolled.value),
            status_seen=int(seen.value),
            t=series["t"][:n].copy(),
            xi=xi_rows[:n].copy(),
            varphi=series["varphi"][:n].copy(),
            u=series["u"][:n].copy(),
            normal_force=series["fn"][:n].copy(),
            friction_force=series["fs"][:n].copy(),
            energy=series["energy"][:n].copy(),
            log=log,
            wall_time=wall,
        )


def _define(header: bytes, name: str) -> int:
    for line in header.decode().splitlines():
        parts = line.split()
        if len(parts) >= 3 and parts[0] == "#define" and parts[1] == name:
            return int(parts[2])
    raise ValueError(f"{name} is not defined in bfr_config.h")


# One library per (controller build, plant model) and process: generating its C costs
# about a second, a run some milliseconds.
MEMO_SIZE = 8
_MEMO: Memo[NativeLoop] = Memo(MEMO_SIZE, by_value=False)


def native_loop(
    key: tuple[Any, ...], build: Callable[[], dict[str, bytes]], plant: PlantFunctions
) -> NativeLoop:
    """The compiled loop for the controller files ``build()`` and ``plant``, memoized
    under ``key`` (objects compared by identity, numbers by value)."""
    return _MEMO.get((*key, plant), lambda: NativeLoop(build(), plant))
