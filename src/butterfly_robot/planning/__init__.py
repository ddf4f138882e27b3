"""Motion planning with virtual holonomic constraints: reduced dynamics, feasibility, orbits."""

from typing import TYPE_CHECKING

from butterfly_robot._lazy import lazy_attributes

if TYPE_CHECKING:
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
    from butterfly_robot.planning.reduced import IntegralOfMotion, ReducedDynamics, on_constraint
    from butterfly_robot.planning.vhc import (
        VHC,
        AtanVHC,
        CustomVHC,
        FourierVHC,
        SineVHC,
        check_one_directional,
        vhc_from_config,
    )

# Loaded on first use (PEP 562): `config` needs only the VHCs, and `geometry` or
# `--help` should not pay for SciPy's optimizers.
_LAZY = {
    "AtanVHC": "vhc",
    "CustomVHC": "vhc",
    "FourierVHC": "vhc",
    "SineVHC": "vhc",
    "VHC": "vhc",
    "check_one_directional": "vhc",
    "vhc_from_config": "vhc",
    "CSV_COLUMNS": "orbit",
    "Equilibrium": "feasibility",
    "FeasibilityReport": "feasibility",
    "IntegralOfMotion": "reduced",
    "NominalOrbit": "orbit",
    "PhasePortrait": "orbit",
    "Plan": "plan",
    "ReducedDynamics": "reduced",
    "SineInterval": "feasibility",
    "analyze": "feasibility",
    "find_equilibria": "feasibility",
    "minimal_launch_speed": "feasibility",
    "nominal_orbit": "orbit",
    "on_constraint": "reduced",
    "phase_portrait": "orbit",
    "plan": "plan",
    "sine_admissible_interval": "feasibility",
    "symmetric_point_threshold": "feasibility",
}


__getattr__ = lazy_attributes("butterfly_robot.planning", _LAZY, globals())


def __dir__() -> list[str]:
    return sorted(__all__)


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
    "on_constraint",
    "phase_portrait",
    "plan",
    "sine_admissible_interval",
    "symmetric_point_threshold",
    "vhc_from_config",
]
