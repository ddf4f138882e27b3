"""Motion planning with virtual holonomic constraints: reduced dynamics, feasibility, orbits."""

from butterfly_robot.planning.feasibility import (
    Equilibrium,
    FeasibilityReport,
    SineInterval,
    analyze,
    find_equilibria,
    minimal_launch_speed,
    sine_admissible_interval,
    symmetric_point_threshold,
)
from butterfly_robot.planning.orbit import (
    CSV_COLUMNS,
    NominalOrbit,
    PhasePortrait,
    nominal_orbit,
    phase_portrait,
)
from butterfly_robot.planning.plan import Plan, plan
from butterfly_robot.planning.reduced import IntegralOfMotion, ReducedDynamics
from butterfly_robot.planning.vhc import (
    VHC,
    AtanVHC,
    CustomVHC,
    FourierVHC,
    SineVHC,
    check_one_directional,
    vhc_from_config,
)

__all__ = [
    "CSV_COLUMNS",
    "VHC",
    "AtanVHC",
    "CustomVHC",
    "Equilibrium",
    "FeasibilityReport",
    "FourierVHC",
    "IntegralOfMotion",
    "NominalOrbit",
    "PhasePortrait",
    "Plan",
    "ReducedDynamics",
    "SineInterval",
    "SineVHC",
    "analyze",
    "check_one_directional",
    "find_equilibria",
    "minimal_launch_speed",
    "nominal_orbit",
    "phase_portrait",
    "plan",
    "sine_admissible_interval",
    "symmetric_point_threshold",
    "vhc_from_config",
]
