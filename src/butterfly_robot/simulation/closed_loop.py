"""The realistic closed loop run: sampled control, camera and encoder, observer, friction,
torque limit and model mismatch, as :class:`butterfly_robot.loop.LoopOptions` describes
them (each part off by default, the ideal loop).

The plant is integrated with RK4 (one step per control period) under zero-order
hold. Camera frames are time-stamped on the controller's clock: a capture happens at
the first control tick at or after ``n / camera_rate``, so frames come every 8 or 9 ms
and on average at 120 Hz. Contact and slip are checked at every control tick (1 ms
resolution), not by root finding.

What changes together lives together: this module prepares the plant and chooses the
route (the whole loop compiled, :mod:`._realistic_native`, with the package's controller
or an exported one; else the loop stepped in Python, :mod:`._python_loop`, its functions
compiled one by one or interpreted), and :mod:`._loop_result` assembles the result.
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from butterfly_robot._interrupt import check as check_interrupt
from butterfly_robot.compiled import fall_back_to_interpreted, use_compiled
from butterfly_robot.control.controller import TransverseController
from butterfly_robot.errors import CompilerError
from butterfly_robot.loop import LOOP_KEYS, LoopOptions, Mismatch, loop_options
from butterfly_robot.model.robot import Robot
from butterfly_robot.simulation._loop_result import loop_result
from butterfly_robot.simulation._plant import plant_functions
from butterfly_robot.simulation._python_loop import PROGRESS_EVERY_S, run_python
from butterfly_robot.simulation._realistic_native import LoopRun
from butterfly_robot.simulation.results import SimulationResult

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
        run = run_python(*args, compiled=compiled, mismatched=mismatched)
    return loop_result(
        robot, controller, opts, run, plant_params, exported, enc_q, PLANT_SUBSTEPS * 4
    )


def _native_exported(exported: Any) -> bool:
    """The compiled loop takes no controller or an exported folder as such; any other
    object (a wrapper that records the calls, say) is called tick by tick."""
    if exported is None:
        return True
    from butterfly_robot.deploy import ExportedController

    return type(exported) is ExportedController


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
