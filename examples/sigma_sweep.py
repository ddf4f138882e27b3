"""How often the realistic loop holds the orbit, for several observer model uncertainties.

    python examples/sigma_sweep.py [--config FILE ...] [--sigma S ...] [--runs 200]
                                   [--friction-limit MU] [--mismatch REL] [--plot FILE]

For each config (default: examples/recommended_defaults.toml, examples/robust_orbit.toml
and examples/second_robot_recommended.toml) and each ``sigma_acc`` (rad/s^2, the
observer's acceleration uncertainty, ``[loop] observer_sigma_acc``), the README's
realistic study: 20 s runs, |y0| <= 0.05 rad, +-10 % launch speed, +-5 % mismatch,
mu = 0.6, seed 0; ``--mismatch`` changes the +-5 %. Prints the verdict counts. About
6 s per study on 2 cores. ``--plot FILE`` draws the share of held runs against
``sigma_acc``, one line per config.
"""

from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path

from butterfly_robot.config import RobotConfig, load_config
from butterfly_robot.studies.robustness import RobustnessSpec, run_robustness

HERE = Path(__file__).parent
CONFIGS = (
    HERE / "recommended_defaults.toml",
    HERE / "robust_orbit.toml",
    HERE / "second_robot_recommended.toml",
)
SIGMAS = (0.05, 0.02, 0.01, 0.005)


def main(
    configs: tuple[Path, ...] = CONFIGS,
    sigmas: tuple[float, ...] = SIGMAS,
    runs: int = 200,
    friction_limit: float | None = None,
    mismatch: float = 0.05,
    plot: str | None = None,
) -> dict[tuple[str, float], dict[str, int]]:
    spec = RobustnessSpec(runs=runs, seed=0, theta_error=0.05, speed_error=0.1, mismatch=mismatch)
    out = {}
    for path in configs:
        base = load_config(path)
        if friction_limit is not None:
            base = replace(base, control=replace(base.control, friction_limit=friction_limit))
        for sigma in sigmas:
            d = base.to_dict()
            d["loop"] = {**d.get("loop", {}), "observer_sigma_acc": sigma}
            res = run_robustness(RobotConfig.from_dict(d), spec)
            counts = res.verdicts()
            held = counts.get("held", 0)
            print(f"{path.name:34s} sigma_acc {sigma:<6g} held {held:3d}  {counts}")
            out[(path.name, sigma)] = counts
    if plot:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(6.4, 3.4))
        for path in configs:
            held = [100.0 * out[(path.name, s)].get("held", 0) / runs for s in sigmas]
            ax.semilogx(sigmas, held, "o-", label=path.name)
        ax.set_xlabel("observer model uncertainty sigma_acc (rad/s^2)")
        ax.set_ylabel(f"held (% of {runs} runs)")
        ax.set_ylim(-5, 105)
        ax.set_title("realistic study, 20 s runs")
        ax.legend(fontsize=8)
        fig.tight_layout()
        fig.savefig(plot, dpi=110)
        print(f"wrote {plot}")
    return out


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", type=Path, nargs="+", default=list(CONFIGS))
    ap.add_argument("--sigma", type=float, nargs="+", default=list(SIGMAS))
    ap.add_argument("--runs", type=int, default=200)
    ap.add_argument("--friction-limit", type=float, metavar="MU")
    ap.add_argument("--mismatch", type=float, default=0.05, metavar="REL")
    ap.add_argument("--plot", metavar="FILE", help="draw held against sigma_acc (PNG)")
    a = ap.parse_args()
    main(tuple(a.config), tuple(a.sigma), a.runs, a.friction_limit, a.mismatch, a.plot)
