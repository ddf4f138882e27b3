"""Orbital stabilization: transverse linearization, periodic Riccati, controllers, observer."""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import TYPE_CHECKING

from butterfly_robot._memo import Memo
from butterfly_robot.control.controller import (
    StabilizationDesign,
    TransverseController,
    design_stabilization,
)
from butterfly_robot.control.observer import EKFSettings, LatencyEKF, rk4_step_function
from butterfly_robot.control.riccati import (
    RiccatiSolution,
    floquet_multipliers,
    solve_periodic_riccati,
)
from butterfly_robot.control.sampled import (
    design_sampled,
    sampled_monodromy,
    sampled_multipliers,
    solve_periodic_dare,
)
from butterfly_robot.control.transverse import TransverseLinearization, monodromy
from butterfly_robot.model.robot import Robot
from butterfly_robot.planning.reduced import ReducedDynamics

if TYPE_CHECKING:
    from butterfly_robot.config import RobotConfig

__all__ = [
    "EKFSettings",
    "LatencyEKF",
    "RiccatiSolution",
    "StabilizationDesign",
    "Stabilizer",
    "TransverseController",
    "TransverseLinearization",
    "design_sampled",
    "design_stabilization",
    "floquet_multipliers",
    "monodromy",
    "rk4_step_function",
    "sampled_monodromy",
    "sampled_multipliers",
    "solve_periodic_dare",
    "solve_periodic_riccati",
    "stabilizer_from_config",
]


@dataclass(frozen=True)
class Stabilizer:
    """Everything the stabilized runs need, built from one configuration."""

    robot: Robot
    reduced: ReducedDynamics
    design: StabilizationDesign
    controller: TransverseController


# One stabilizer per (config, control rate) and process, the newest kept: a design costs
# about 0.6 s, a realistic run 40 ms. The workers of a study's process pool are forked
# from the process that submits the runs, so they find the design it already made.
MEMO_SIZE = 8
_MEMO: Memo[Stabilizer] = Memo(MEMO_SIZE, by_value=True)


def stabilizer_from_config(config: RobotConfig, control_rate: float | None = None) -> Stabilizer:
    """Robot, VHC, transverse design and controller for ``config``'s orbit and weights.

    ``control_rate`` (Hz): design for the torque held at that rate (the realistic
    loop's); ``None``: continuous feedback. Equal configs give the same (immutable)
    object within a process.
    """
    rate = None if control_rate is None else float(control_rate)
    key = (json.dumps(config.to_dict(), sort_keys=True), rate)
    return _MEMO.get(key, lambda: _stabilizer(config, rate))


def _stabilizer(config: RobotConfig, control_rate: float | None) -> Stabilizer:
    robot = Robot(config.params)
    reduced = ReducedDynamics(robot.dynamics, config.vhc)
    design = design_stabilization(
        reduced,
        config.launch.varphi,
        config.launch.varphi_dot,
        q=config.control.q,
        r=config.control.r,
        control_rate=control_rate,
    )
    return Stabilizer(
        robot,
        reduced,
        design,
        TransverseController(
            design,
            friction_limit=config.control.friction_limit,
            i_saturation=config.control.i_saturation,
        ),
    )
