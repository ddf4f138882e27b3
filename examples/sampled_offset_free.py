"""The numbers of docs/stabilization.md on sampled-data design and offset-free control.

    python examples/sampled_offset_free.py    # about 30 s of CPU

1. Floquet multipliers (largest modulus) of the transverse loop on the defaults and on
   examples/robust_orbit.toml: continuous design; the same gains with the torque held
   at 1 kHz (tick maps); the sampled-data design at 1 kHz; and the finite-difference
   return map of the nonlinear sampled loop, with the feed-forward continuous (the
   check of the tick maps) and held (the loop as it runs).
2. The standing error of the realistic loop without camera noise, with and without the
   offset-free observer, under 5 % mismatch and 2 mN m axle friction: the RMS of I over
   the last 10 s of 20 s runs, least and largest over three launches nudged at the
   level of rounding (the final value at one instant is printed too, to show why it is
   no measure).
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


#: Relative changes of the launch speed at the level of rounding: each gives another
#: sample path of the realistic loop, as another machine's last bits would.
LAUNCH_NUDGES = (0.0, 1e-13, -1e-13)


def standing_error(
    cfg: RobotConfig, mismatch: Mismatch, duration: float = 20.0, window: float = 10.0
) -> dict[str, float]:
    """The standing |I| (rad^2/s^2) with and without the disturbance estimate.

    Measured as the RMS of I over the last ``window`` seconds of a ``duration`` s run,
    over the launches nudged by :data:`LAUNCH_NUDGES`: the smallest and largest of them.
    With the estimate, I oscillates about zero over each period, so its value at one
    instant (the final one) is anywhere between 0 and that oscillation's amplitude, and
    a ratio of two final values says nothing (it took values from 20 to 250 on nudged
    launches). The RMS over several periods varies by a few per cent between them.
    """
    st = stabilizer_from_config(cfg, control_rate=1000.0)
    x_on = on_constraint(st.reduced, cfg.launch.varphi, cfg.launch.varphi_dot)
    out: dict[str, float] = {}
    for label, sigma in (("without", None), ("with", 0.05)):
        rms, final = [], []
        for nudge in LAUNCH_NUDGES:
            x0 = x_on.copy()
            x0[3] *= 1.0 + nudge
            opts = LoopOptions.realistic(
                duration=duration,
                camera_noise=0.0,
                mismatch=mismatch,
                disturbance_sigma=sigma,
                seed=3,
            )
            run = simulate_closed_loop(st.robot, st.controller, x0, opts)
            states = np.array(run.states, dtype=float)
            states[:, 1] = st.robot.geometry.phi_from_varphi(states[:, 1])
            i_err = st.controller.transverse_internal(states)[:, 2]
            last = np.asarray(run.t) >= duration - window
            rms.append(float(np.sqrt(np.mean(i_err[last] ** 2))))
            final.append(abs(float(i_err[-1])))
        out[f"RMS |I| over the last {window:g} s {label} d, least"] = min(rms)
        out[f"RMS |I| over the last {window:g} s {label} d, largest"] = max(rms)
        out[f"final |I| {label} d, least"] = min(final)
        out[f"final |I| {label} d, largest"] = max(final)
    w = f"{window:g}"
    out["factor (RMS without / with d), least"] = (
        out[f"RMS |I| over the last {w} s without d, least"]
        / out[f"RMS |I| over the last {w} s with d, largest"]
    )
    out["factor (RMS without / with d), largest"] = (
        out[f"RMS |I| over the last {w} s without d, largest"]
        / out[f"RMS |I| over the last {w} s with d, least"]
    )
    return out


def offset_free() -> dict[str, dict[str, float]]:
    """The standing-error tables of docs/stabilization.md (robust_orbit.toml)."""
    robust = load_config(ROBUST)
    return {
        "torque channel": standing_error(robust, Mismatch(0.05, 0.05, 0.0)),
        "with radius": standing_error(robust, Mismatch(0.05, 0.05, 0.05)),
    }


def all_multipliers() -> dict[str, dict[str, float]]:
    """The multiplier table of docs/stabilization.md."""
    return {
        "defaults": multipliers(RobotConfig()),
        "robust_orbit": multipliers(load_config(ROBUST)),
    }


def main() -> dict[str, dict[str, float]]:
    results: dict[str, dict[str, float]] = {}
    for name, table in all_multipliers().items():
        results[f"multipliers, {name}"] = table
    of = offset_free()
    results["offset-free, mismatch in ball mass and J_f"] = of["torque channel"]
    results["offset-free, mismatch also in ball radius"] = of["with radius"]
    for title, table in results.items():
        print(title)
        for key, value in table.items():
            print(f"  {key:<58} {value:.4g}")
    return results


if __name__ == "__main__":
    main()
