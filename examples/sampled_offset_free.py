"""The numbers of docs/stabilization.md on sampled-data design and offset-free control.

    python examples/sampled_offset_free.py    # about 10 s

1. Floquet multipliers (largest modulus) of the transverse loop on the defaults and on
   examples/robust_orbit.toml: continuous design; the same gains with the torque held
   at 1 kHz (tick maps); the sampled-data design at 1 kHz; and the finite-difference
   return map of the nonlinear sampled loop, with the feed-forward continuous (the
   check of the tick maps) and held (the loop as it runs).
2. The standing error of the realistic loop without camera noise, with and without the
   offset-free observer, under 5 % mismatch and 2 mN m axle friction.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from butterfly_robot import RobotConfig, load_config
from butterfly_robot.control import stabilizer_from_config
from butterfly_robot.control.return_map import return_map_jacobian
from butterfly_robot.loop import LoopOptions, Mismatch
from butterfly_robot.simulation import on_constraint
from butterfly_robot.simulation.closed_loop import simulate_closed_loop

ROBUST = Path(__file__).with_name("robust_orbit.toml")


def _abs_max(z: np.ndarray) -> float:
    return float(np.max(np.abs(z)))


def multipliers(cfg: RobotConfig) -> dict[str, float]:
    cont = stabilizer_from_config(cfg)
    samp = stabilizer_from_config(cfg, control_rate=1000.0)
    return {
        "continuous design, continuous loop": _abs_max(cont.design.floquet),
        "continuous design, torque held at 1 kHz": _abs_max(cont.design.sampled_multipliers(1e3)),
        "sampled design, torque held at 1 kHz": _abs_max(samp.design.floquet),
        "return map, continuous feed-forward (continuous design)": _abs_max(
            np.linalg.eigvals(return_map_jacobian(cont.controller, 1e3, feedforward="continuous"))
        ),
        "return map, held torque (continuous design)": _abs_max(
            np.linalg.eigvals(return_map_jacobian(cont.controller, 1e3, feedforward="held"))
        ),
    }


def standing_error(cfg: RobotConfig, mismatch: Mismatch) -> dict[str, float]:
    st = stabilizer_from_config(cfg, control_rate=1000.0)
    x0 = on_constraint(st.reduced, cfg.launch.varphi, cfg.launch.varphi_dot)
    out = {}
    for label, sigma in (("without", None), ("with", 0.05)):
        opts = LoopOptions.realistic(
            duration=10.0, camera_noise=0.0, mismatch=mismatch, disturbance_sigma=sigma, seed=3
        )
        run = simulate_closed_loop(st.robot, st.controller, x0, opts)
        out[f"final |I| {label} the disturbance estimate"] = abs(
            run.metadata["transverse_error_final"][2]
        )
        out[f"last-second max |I| {label}"] = run.metadata["transverse_error_last_second_max"][2]
    return out


def main() -> dict[str, dict[str, float]]:
    results: dict[str, dict[str, float]] = {}
    for name, cfg in (("defaults", RobotConfig()), ("robust_orbit.toml", load_config(ROBUST))):
        results[f"multipliers, {name}"] = multipliers(cfg)
    robust = load_config(ROBUST)
    results["offset-free, mismatch in ball mass and J_f"] = standing_error(
        robust, Mismatch(0.05, 0.05, 0.0)
    )
    results["offset-free, mismatch also in ball radius"] = standing_error(
        robust, Mismatch(0.05, 0.05, 0.05)
    )
    for title, table in results.items():
        print(title)
        for key, value in table.items():
            print(f"  {key:<58} {value:.4g}")
    return results


if __name__ == "__main__":
    main()
