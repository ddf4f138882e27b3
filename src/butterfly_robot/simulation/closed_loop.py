"""The realistic closed loop run: sampled control, camera and encoder, observer, friction,
torque limit and model mismatch, as :class:`butterfly_robot.loop.LoopOptions` describes
them (each part off by default, the ideal loop).

The plant is integrated with RK4 (one step per control period) under zero-order
hold. Camera frames are time-stamped on the controller's clock: a capture happens at
the first control tick at or after ``n / camera_rate``, so frames come every 8 or 9 ms
and on average at 120 Hz. Contact and slip are checked at every control tick (1 ms
resolution), not by root finding.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from butterfly_robot._interrupt import check as check_interrupt
from butterfly_robot._version import __version__
from butterfly_robot.compiled import compile_function, fall_back_to_interpreted, use_compiled
from butterfly_robot.control.controller import TransverseController
from butterfly_robot.control.observer import P0_DIAG, LatencyEKF
from butterfly_robot.errors import CompilerError
from butterfly_robot.loop import LOOP_KEYS, LoopOptions, Mismatch, loop_options
from butterfly_robot.model.robot import Robot
from butterfly_robot.simulation._plant import plant_functions
from butterfly_robot.simulation._realistic_native import LoopRun
from butterfly_robot.simulation.controllers import compiled_torque
from butterfly_robot.simulation.results import Event, SimulationResult
from butterfly_robot.simulation.simulator import _params_dict

# The loop's description lives in butterfly_robot.loop; its public names stay importable
# from here, where the package first exposed them.
__all__ = ["LOOP_KEYS", "LoopOptions", "Mismatch", "loop_options", "simulate_closed_loop"]

FloatArray = NDArray[np.float64]

#: RK4 substeps of the plant per control period. One step of 1 ms errs by at most
#: 6.1e-9 rad/s per period on the default robot's realistic run, 1.2e-4 rad/s if
#: 20 000 periods added up (``examples/plant_substeps.py``), far below what the camera
#: noise leaves (tolerance 0.1 rad/s); two cost twice as much.
PLANT_SUBSTEPS = 1
#: Smoothing velocity of the Coulomb friction model (rad/s).
FRICTION_SMOOTHING = 1e-2
#: Control ticks between two looks for a pending Ctrl-C.
INTERRUPT_EVERY = 100
#: Wall time between two progress reports (s).
PROGRESS_EVERY_S = 0.5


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


def _recorded_run(log: dict[str, FloatArray], enc_q: float) -> Any:
    """The per-tick log of a run (``_MeasurementLog.arrays()``) as a ``RecordedRun``."""
    from butterfly_robot.logs import RecordedRun

    # Rows of ticks that computed a torque (a run that ends early leaves the rest).
    sel = np.flatnonzero(~np.isnan(log["t"]))
    cam = log["cam"]
    return RecordedRun(
        t=log["t"][sel],
        theta=log["theta"][sel],
        torque=log["u"][sel],
        camera_x=cam[sel, 1],
        camera_y=cam[sel, 2],
        camera_t_capture=cam[sel, 0],
        encoder_counts=log["counts"][sel] if enc_q else None,
        source="simulate_closed_loop",
    )


def _check_exported(exported: Any, opts: LoopOptions) -> None:
    """The exported controller must be built for this loop's rate and sensors."""
    if opts.camera_rate is None or not opts.encoder_counts:
        raise ValueError(
            "software in the loop needs the camera and the encoder (`camera_rate`, "
            "`encoder_counts`): the exported controller reads both"
        )
    if exported.control_rate != opts.control_rate:
        raise ValueError(
            f"the exported controller runs at {exported.control_rate:g} Hz, the loop at "
            f"`control_rate` = {opts.control_rate:g} Hz; export at the loop's rate"
        )
    if exported.encoder_counts != opts.encoder_counts:
        raise ValueError(
            f"the exported controller reads {exported.encoder_counts} counts per turn, the "
            f"loop's encoder has `encoder_counts` = {opts.encoder_counts}"
        )


def simulate_closed_loop(
    robot: Robot,
    controller: TransverseController,
    x0: ArrayLike,
    options: LoopOptions | None = None,
    exported: Any | None = None,
) -> SimulationResult:
    """Run the sampled closed loop from the public plant state ``x0``.

    ``robot`` is the controller's (nominal) model; the plant has the parameters
    ``options.mismatch.parameters(robot.params)`` (one parametric model for every
    plant, :mod:`butterfly_robot.simulation._plant`). With ``exported`` (a
    :class:`butterfly_robot.deploy.ExportedController`), software in the loop: the
    exported C library estimates and computes the torque in place of the package's
    observer and ``controller`` (which then only gives the transverse errors of the
    record); it receives the encoder counts and the late camera frames with their
    capture times, as on the robot. Returns a :class:`SimulationResult` whose
    status is ``completed``, ``contact_lost``, ``slipped`` or ``failed``; its metadata
    records whether the ball rolled one way throughout (``rolled_one_way``) and the
    largest transverse error over the last second.
    """
    return _simulate_closed_loop(robot, controller, x0, options, exported, native=True)


def _simulate_closed_loop(
    robot: Robot,
    controller: TransverseController,
    x0: ArrayLike,
    options: LoopOptions | None,
    exported: Any | None,
    *,
    native: bool,
) -> SimulationResult:
    """:func:`simulate_closed_loop`; ``native=False`` keeps the loop in Python even with
    ``compiled`` (the compiled functions called tick by tick: the reference the tests
    hold the compiled loop to)."""
    opts = options if options is not None else LoopOptions()
    x0 = np.asarray(x0, dtype=float)
    if x0.shape != (4,) or not np.all(np.isfinite(x0)):
        raise ValueError(f"`x0` must be 4 finite numbers, got {x0!r}")
    rng = np.random.default_rng(opts.seed)
    nominal = robot.dynamics
    h = 1.0 / opts.control_rate
    plant_params = opts.mismatch.parameters(robot.params)
    mismatched = plant_params is not robot.params
    pf = plant_functions(
        robot.params.shape, robot.params.gravity, h, PLANT_SUBSTEPS, FRICTION_SMOOTHING
    )
    p_plant = pf.parameters(plant_params, opts.coulomb, opts.coulomb_backward, opts.viscous)
    if mismatched:
        opts.mismatch._checked(lambda: pf.check(p_plant))
    if exported is not None:
        _check_exported(exported, opts)
    compiled = use_compiled(opts.compiled)
    xi = pf.internal_state(x0, p_plant, nominal.geometry)
    direction = math.copysign(1.0, x0[3]) if x0[3] != 0 else 1.0
    enc_q = 2 * math.pi / opts.encoder_counts if opts.encoder_counts else 0.0
    args = (robot, controller, opts, pf, exported, xi, x0, p_plant, rng, direction)
    run: LoopRun | None = None
    if native and compiled and opts.camera_rate and enc_q and _native_exported(exported):
        run = _run_native(*args)
        compiled = run is not None  # None: it could not be built, so no compiler here
    if run is None:
        run = _run_python(*args, compiled=compiled, mismatched=mismatched)
    events: list[Event] = []
    if run.result == "completed":
        message = f"ran the full {opts.duration:g} s"
    else:
        message = _end_message(run.result, run.event_t, opts.mu)
        events.append(Event(run.result, run.event_t, run.event_state))
    ts = run.t
    states = run.xi.copy()
    states[:, 1] = run.varphi
    # A run that failed may end in non-finite samples: they get NaN errors, not a crash.
    finite = np.all(np.isfinite(states), axis=1)
    x_perp = np.full((len(states), 3), math.nan)
    if np.any(finite):
        xi_nominal = states[finite].copy()
        xi_nominal[:, 1] = nominal.geometry.phi_from_varphi(xi_nominal[:, 1])
        x_perp[finite] = controller.transverse_internal(xi_nominal)
    last_second = ts >= ts[-1] - 1.0
    meta = {
        "package_version": __version__,
        "parameters": _params_dict(robot),
        "plant_parameters": plant_params.to_dict(strict=False),
        "controller": controller.describe(),
        "loop": opts.describe(),
        "rolled_one_way": run.rolled_one_way,
        "transverse_error_final": x_perp[-1].tolist(),
        "transverse_error_last_second_max": np.max(np.abs(x_perp[last_second]), axis=0).tolist(),
        "control_ticks": run.ticks,
    }
    if exported is not None:
        from butterfly_robot.deploy import describe_status

        meta["exported_controller"] = {
            "folder": str(exported.folder),
            "status_seen": describe_status(run.status_seen),
        }
    return SimulationResult(
        measurements=None if run.log is None else _recorded_run(run.log, enc_q),
        status=run.result,
        message=message,
        t=ts,
        states=states,
        u=run.u,
        normal_force=run.normal_force,
        friction_force=run.friction_force,
        energy=run.energy,
        vhc_error=x_perp[:, 0],
        iom_error=x_perp[:, 2],
        events=tuple(events),
        rhs_evaluations=run.ticks * PLANT_SUBSTEPS * 4,
        # The loop only: neither its library's generation nor the compilation.
        wall_time=run.wall_time,
        metadata=meta,
    )


def _run_python(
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


def _native_exported(exported: Any) -> bool:
    """The compiled loop takes no controller or an exported folder as such; any other
    object (a wrapper that records the calls, say) is called tick by tick."""
    if exported is None:
        return True
    from butterfly_robot.deploy import ExportedController

    return type(exported) is ExportedController


def _end_message(kind: str, t: float, mu: float | None) -> str:
    return {
        "contact_lost": "the ball left the frame (F_n <= 0)",
        "slipped": f"the ball slipped (|F_s| > mu F_n, mu = {mu})",
        "failed": "the state became non-finite",
    }[kind] + f" at t = {t:.4f} s (control-tick resolution)"


def _run_native(
    robot: Robot,
    controller: TransverseController,
    opts: LoopOptions,
    pf: Any,
    exported: Any,
    xi0: FloatArray,
    x0: FloatArray,
    p_plant: FloatArray,
    rng: np.random.Generator,
    direction: float,
) -> LoopRun | None:
    """The run in the compiled loop, or None if it cannot be built (no compiler)."""
    from butterfly_robot.simulation._realistic_native import native_loop, package_controller_files

    if exported is not None:
        # The sources the exported controller was built from, read once by it.
        key: tuple[Any, ...] = ("exported", exported)

        def build() -> dict[str, bytes]:
            return dict(exported.sources)

        xi_ctrl0 = None
    else:
        settings = opts.observer_settings()
        key = (
            "package",
            robot,
            controller,
            float(opts.control_rate),
            opts.torque_limit,
            round(opts.camera_latency * opts.control_rate),
            settings.sigma_acc,
            settings.camera_noise,
            settings.encoder_counts,
            settings.disturbance_sigma,
            settings.radius_std,
        )

        def build() -> dict[str, bytes]:
            return package_controller_files(robot, controller, opts)

        xi_ctrl0 = robot.dynamics.to_internal(x0)
    try:
        loop = native_loop(key, build, pf)
    except CompilerError as exc:
        if opts.compiled is not None:
            raise
        fall_back_to_interpreted(exc)
        return None

    last_report = [time.perf_counter()]

    def tick(k: int, n: int) -> None:
        check_interrupt()
        now = time.perf_counter()
        if opts.progress is not None and now - last_report[0] > PROGRESS_EVERY_S:
            last_report[0] = now
            opts.progress(k / opts.control_rate, opts.duration)

    return loop.run(
        xi0=xi0,
        x0=x0,
        xi_ctrl0=xi_ctrl0,
        p_plant=p_plant,
        opts=opts,
        rng=rng,
        direction=direction,
        tick=tick,
    )
