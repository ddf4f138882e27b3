"""Simulation of the full robot and of the reduced dynamics; controllers; results."""

from butterfly_robot.simulation.controllers import Controller, FeedForward, ZeroTorque
from butterfly_robot.simulation.results import STATUSES, Event, SimulationResult
from butterfly_robot.simulation.simulator import (
    SimulationOptions,
    on_constraint,
    simulate,
    simulate_reduced,
)

__all__ = [
    "STATUSES",
    "Controller",
    "Event",
    "FeedForward",
    "SimulationOptions",
    "SimulationResult",
    "ZeroTorque",
    "on_constraint",
    "simulate",
    "simulate_reduced",
]
