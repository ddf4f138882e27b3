"""The :class:`~butterfly_robot.simulation.results.SimulationResult` of a closed-loop run,
whichever route ran it (compiled, exported or Python): the transverse errors on the
controller's model, the end's message and event, the metadata and the recorded
measurements."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from butterfly_robot._version import __version__
from butterfly_robot.control.controller import TransverseController
from butterfly_robot.loop import LoopOptions
from butterfly_robot.model.parameters import RobotParameters
from butterfly_robot.model.robot import Robot
from butterfly_robot.simulation._realistic_native import LoopRun
from butterfly_robot.simulation.results import Event, SimulationResult
from butterfly_robot.simulation.simulator import _params_dict

FloatArray = NDArray[np.float64]


def loop_result(
    robot: Robot,
    controller: TransverseController,
    opts: LoopOptions,
    run: LoopRun,
    plant_params: RobotParameters,
    exported: Any | None,
    enc_q: float,
    rhs_per_tick: int,
) -> SimulationResult:
    """The result of ``run``; ``enc_q`` is the encoder's quantum (rad, 0: exact theta),
    ``rhs_per_tick`` the plant's right-hand sides per control tick."""
    nominal = robot.dynamics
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
        rhs_evaluations=run.ticks * rhs_per_tick,
        # The loop only: neither its library's generation nor the compilation.
        wall_time=run.wall_time,
        metadata=meta,
    )


def _end_message(kind: str, t: float, mu: float | None) -> str:
    return {
        "contact_lost": "the ball left the frame (F_n <= 0)",
        "slipped": f"the ball slipped (|F_s| > mu F_n, mu = {mu})",
        "failed": "the state became non-finite",
    }[kind] + f" at t = {t:.4f} s (control-tick resolution)"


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
