"""The realistic closed loop stepped in Python, tick by tick: the reference the compiled
loop is held to, and the loop without a compiler, without a camera or with a wrapped
exported controller (:func:`butterfly_robot.simulation.closed_loop.simulate_closed_loop`
chooses the route)."""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from butterfly_robot._interrupt import check as check_interrupt
from butterfly_robot.compiled import compile_function, fall_back_to_interpreted
from butterfly_robot.control.controller import TransverseController
from butterfly_robot.control.observer import P0_DIAG, LatencyEKF
from butterfly_robot.errors import CompilerError
from butterfly_robot.loop import LoopOptions
from butterfly_robot.model.robot import Robot
from butterfly_robot.simulation._realistic_native import LoopRun
from butterfly_robot.simulation.controllers import compiled_torque

FloatArray = NDArray[np.float64]

#: Control ticks between two looks for a pending Ctrl-C.
INTERRUPT_EVERY = 100
#: Wall time between two progress reports (s).
PROGRESS_EVERY_S = 0.5


def run_python(
    robot: Robot,
    controller: TransverseController,
    opts: LoopOptions,
    pf: Any,
    exported: Any,
    xi: FloatArray,
    x0: FloatArray,
    p_plant: FloatArray,
    rng: np.random.Generator,
    direction: float,
    *,
    compiled: bool,
    mismatched: bool,
) -> LoopRun:
    """The run stepped in Python, tick by tick: the compiled loop's reference, and the
    loop without a compiler, without a camera or with a wrapped exported controller."""
    nominal = robot.dynamics
    h = 1.0 / opts.control_rate
    n_steps = round(opts.duration * opts.control_rate)
    observe = opts.camera_rate is not None
    enc_q = 2 * math.pi / opts.encoder_counts if opts.encoder_counts else 0.0
    # Its functions compiled one by one, or interpreted.
    torque: Callable[[float, FloatArray], float] = controller.torque_internal
    step_fn: Any = pf.step
    out_fn: Any = pf.out
    if compiled:
        try:
            c_torque = compiled_torque(controller)
            c_step = compile_function(pf.step)
            c_out = compile_function(pf.out)
        except CompilerError as exc:
            if opts.compiled is not None:
                raise
            fall_back_to_interpreted(exc)
            compiled = False
        else:
            torque, step_fn, out_fn = c_torque, c_step, c_out

    def plant_step(xi: FloatArray, u: float) -> Any:
        return step_fn(xi, u, p_plant)

    def f_out(xi: FloatArray, u: float) -> Any:
        return out_fn(xi, u, p_plant)

    latency_steps = round(opts.camera_latency * opts.control_rate)
    start = time.perf_counter()  # the loop only, as the compiled loop's clock
    ekf = None
    if exported is not None:
        exported.init(x0)
    elif observe:
        ekf = LatencyEKF(
            nominal,
            h,
            latency_steps,
            opts.observer_settings(),
            nominal.to_internal(x0),
            np.diag(P0_DIAG),
            compiled=compiled,
        )
        if ekf.radius:
            torque = _radius_torque(controller, ekf, compiled)
    next_frame = 0.0
    # (arrival tick, capture tick, ball world position, theta_enc at capture)
    pending: list[tuple[int, int, FloatArray, float]] = []
    every = max(1, round(opts.sample_dt * opts.control_rate))
    rec = _Recorder()
    log = _MeasurementLog(n_steps + 1) if opts.record_measurements else None
    result, event_t, event_state = "completed", math.nan, (math.nan,) * 4
    u = 0.0
    rolled_one_way = True
    last_report = start
    xi_ctrl = nominal.to_internal(x0)
    d_hat = 0.0
    status_seen = 0
    for k in range(n_steps + 1):
        t = k * h
        # Sensors at tick k.
        counts = math.floor(xi[0] / enc_q + 0.5) if enc_q else 0
        theta_enc = counts * enc_q if enc_q else float(xi[0])
        out = f_out(xi, u)
        fn, fs, energy, varphi = (float(o[0]) for o in out[:4])
        pos = np.asarray(out[4]).ravel()
        if k % every == 0 or k == n_steps:
            rec.add(t, xi, varphi, u, fn, fs, energy)
        if k > 0:
            lost = opts.check_contact and fn <= 0
            slip = opts.mu is not None and abs(fs) > opts.mu * fn
            if lost or slip or not np.all(np.isfinite(xi)):
                kind = "contact_lost" if lost else ("slipped" if slip else "failed")
                result, event_t = kind, t
                event_state = (float(xi[0]), float(varphi), float(xi[2]), float(xi[3]))
                if rec.t[-1] != t:
                    rec.add(t, xi, varphi, u, fn, fs, energy)
                break
            if xi[3] * direction <= 0:
                rolled_one_way = False
        if k == n_steps:
            break
        # Camera capture at tick k; the frame arrives latency_steps later.
        if observe and t >= next_frame - 1e-12:
            noisy = pos + rng.normal(0.0, opts.camera_noise, 2)
            pending.append((k + latency_steps, k, noisy, theta_enc))
            next_frame += 1.0 / float(opts.camera_rate or 1.0)
        # Estimate.
        if exported is not None:
            arrived = []
            # One frame per call (the C API's); with a fixed latency and camera_rate <=
            # control_rate frames never arrive two at a tick.
            if pending and pending[0][0] <= k:
                _, k_cap, ball, _ = pending.pop(0)
                arrived.append((k_cap * h, float(ball[0]), float(ball[1])))
            u = exported.step_torque(t, float(counts), arrived[0] if arrived else None)
            status_seen |= exported.last_status
        else:
            arrived = []
            if ekf is not None:
                if k > 0:
                    ekf.step(u, theta_enc)
                while pending and pending[0][0] <= k:
                    _, k_cap, ball, th_c = pending.pop(0)
                    ekf.camera(k - k_cap, ball, th_c)
                    arrived.append((k_cap * h, float(ball[0]), float(ball[1])))
                xi_ctrl = ekf.xi
                d_hat = ekf.disturbance
            else:
                xi_ctrl = xi.copy()
                if enc_q:
                    xi_ctrl[0] = theta_enc
                if mismatched:
                    # The controller's geometry differs: it sees the true varphi,
                    # mapped to its phi.
                    xi_ctrl[1] = float(nominal.geometry.phi_from_varphi(float(varphi)))
            # Offset-free: the plant receives u + d, so command u - d_hat.
            u = float(torque(t, xi_ctrl)) - d_hat
            if not math.isfinite(u):
                u = 0.0
            if opts.torque_limit is not None:
                u = min(max(u, -opts.torque_limit), opts.torque_limit)
        if log is not None:
            log.add(k, t, theta_enc, counts if enc_q else None, u, arrived)
        xi = np.asarray(plant_step(xi, u)).ravel()
        if k % INTERRUPT_EVERY == 0:
            check_interrupt()
        if opts.progress is not None:
            now = time.perf_counter()
            if now - last_report > PROGRESS_EVERY_S:
                last_report = now
                opts.progress(t, opts.duration)
    return LoopRun(
        result=result,
        ticks=k,
        event_t=event_t,
        event_state=event_state,
        rolled_one_way=rolled_one_way,
        status_seen=status_seen,
        t=np.array(rec.t),
        xi=np.array(rec.xi),
        varphi=np.array(rec.varphi),
        u=np.array(rec.u),
        normal_force=np.array(rec.fn),
        friction_force=np.array(rec.fs),
        energy=np.array(rec.energy),
        log=None if log is None else log.arrays(),
        wall_time=time.perf_counter() - start,
    )


def _radius_torque(
    controller: TransverseController, ekf: LatencyEKF, compiled: bool
) -> Callable[[float, FloatArray], float]:
    """The torque law that holds the orbit of the ball the observer estimates (its
    radius error ``ekf.radius_error``, read at each call)."""
    f = controller.radius_torque_function()
    p = controller.reduced.parameter_values
    if compiled:
        fn = compile_function(f)
        return lambda t, xi: float(fn.first(xi, p, ekf.radius_error)[0])
    return lambda t, xi: float(f(xi, p, ekf.radius_error)[0])


@dataclass
class _Recorder:
    """Stored samples of the run (explicit state of the loop, one list per series)."""

    t: list[float] = field(default_factory=list)
    xi: list[FloatArray] = field(default_factory=list)
    varphi: list[float] = field(default_factory=list)
    u: list[float] = field(default_factory=list)
    fn: list[float] = field(default_factory=list)
    fs: list[float] = field(default_factory=list)
    energy: list[float] = field(default_factory=list)

    def add(
        self, t: float, xi: FloatArray, varphi: float, u: float, fn: float, fs: float, e: float
    ) -> None:
        self.t.append(t)
        self.xi.append(xi.copy())
        self.varphi.append(varphi)
        self.u.append(u)
        self.fn.append(fn)
        self.fs.append(fs)
        self.energy.append(e)


class _MeasurementLog:
    """What the controller received and sent, one row per tick (preallocated)."""

    def __init__(self, n: int) -> None:
        self.t = np.full(n, math.nan)
        self.theta = np.full(n, math.nan)
        self.counts = np.full(n, math.nan)
        self.u = np.full(n, math.nan)
        self.cam = np.full((n, 3), math.nan)

    def add(
        self,
        k: int,
        t: float,
        theta_enc: float,
        counts: int | None,
        u: float,
        arrived: list[tuple[float, float, float]],
    ) -> None:
        self.t[k], self.theta[k], self.u[k] = t, theta_enc, u
        if counts is not None:
            self.counts[k] = counts
        if arrived:
            # The last frame of the tick (with a fixed latency there is never more).
            self.cam[k] = arrived[-1]

    def arrays(self) -> dict[str, FloatArray]:
        return {
            "t": self.t,
            "theta": self.theta,
            "counts": self.counts,
            "u": self.u,
            "cam": self.cam,
        }
