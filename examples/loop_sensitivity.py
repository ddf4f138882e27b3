"""How fast the realistic loop amplifies a last-digit difference.

    python examples/loop_sensitivity.py [--plot FILE]   # FILE: the difference against time

Two realistic runs of examples/recommended_defaults.toml, identical but for 1e-15 rad/s
in the initial theta_dot; prints the largest torque difference up to each time. This
is why the exported C controller must agree with the package bit for bit, not to a
tolerance (docs/controller_c_api.md).
"""

from pathlib import Path

import numpy as np

from butterfly_robot.config import load_config
from butterfly_robot.control import stabilizer_from_config
from butterfly_robot.loop import loop_options
from butterfly_robot.simulation import on_constraint
from butterfly_robot.simulation.closed_loop import simulate_closed_loop

CONFIG = Path(__file__).with_name("recommended_defaults.toml")


def main(duration: float = 3.0, plot: str | None = None) -> dict[float, float]:
    cfg = load_config(CONFIG)
    stab = stabilizer_from_config(cfg, control_rate=1000.0)
    x0 = on_constraint(stab.reduced, cfg.launch.varphi, cfg.launch.varphi_dot)
    opts = loop_options(cfg.loop, realistic=True, duration=duration, sample_dt=1e-3, mu=0.6)
    a = simulate_closed_loop(stab.robot, stab.controller, x0, opts)
    x1 = x0.copy()
    x1[2] += 1e-15
    b = simulate_closed_loop(stab.robot, stab.controller, x1, opts)
    n = min(len(a.u), len(b.u))
    diff = np.abs(a.u[:n] - b.u[:n])
    out = {}
    for t in (0.1, 0.5, 1.0, 1.5, 2.0, 3.0):
        if t <= duration:
            out[t] = float(np.max(diff[a.t[:n] <= t]))
            print(f"up to t = {t:3.1f} s: max |u_a - u_b| = {out[t]:.2e} N m")
    if plot:
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(6.4, 3.2))
        ax.semilogy(a.t[:n], np.maximum.accumulate(np.maximum(diff, 1e-18)))
        ax.set_xlabel("t (s)")
        ax.set_ylabel("max |u_a - u_b| up to t (N m)")
        ax.set_title("two realistic runs 1e-15 rad/s apart")
        fig.tight_layout()
        fig.savefig(plot, dpi=110)
        print(f"wrote {plot}")
    return out


if __name__ == "__main__":
    import argparse

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--plot", metavar="FILE", help="save the difference against time (PNG)")
    main(plot=ap.parse_args().plot)
