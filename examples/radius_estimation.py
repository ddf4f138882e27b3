"""What estimating the ball radius buys: the README's realistic study with and without it.

    python examples/radius_estimation.py [--runs 200] [--seeds 0 1 2] [--q-i 1]
        [--sigma-acc 0.01] [--i-saturation F] [--mismatch 0.05] [--motions F ...]
        [--cases both|with|without]

For each motion (the robust designs for the default and the second robot, and
examples/fast_sine.toml) the study of the README (|y0| <= 0.05 rad, +-10 % launch
speed, +-5 % mismatch of ball mass, frame inertia and ball radius, camera noise, 2 mN m
axle friction, 0.1 N m limit, mu = 0.6) runs as ``reproduce`` runs a recommended
motion: with the friction window (``[control] friction_limit = 0.5``) and the
calibrated observer (``[loop] observer_sigma_acc = 0.01``). Once without the radius
state, once with it (``[loop] observer_radius_std = 0.05``): the observer then
estimates the ball radius, using the camera's radial distance too, and the controller
holds that ball's orbit nearest the planned one (docs/stabilization.md). Prints the
runs held of ``runs x len(seeds)`` per case, and the misses' kinds. ``--q-i`` sets the
Riccati weight of I (``[control] q = [10, 1, q_I]``), ``--sigma-acc`` the observer's
acceleration uncertainty and ``--i-saturation`` the bound of the feedback on a ball too
fast (``[control] i_saturation``), ``--mismatch`` the +-5 %; ``reproduce`` runs its
motion with ``--q-i 5 --sigma-acc 0.005 --i-saturation 0.08``. ``--motions`` takes files
of examples/ or paths (a design that ``design-vhc --export`` wrote, say); ``--cases with``
(or ``without``) runs only the study with (without) the radius state, the same runs.
"""

from __future__ import annotations

import argparse
from collections import Counter
from pathlib import Path

from butterfly_robot.config import RobotConfig, load_config
from butterfly_robot.loop import RADIUS_STD
from butterfly_robot.studies.robustness import RobustnessSpec, run_robustness

HERE = Path(__file__).parent
MOTIONS = ("recommended_defaults.toml", "fast_sine.toml", "second_robot_recommended.toml")


def as_reproduce_runs_it(
    path: Path, radius: bool, q_i: float, sigma_acc: float = 0.01, i_saturation: float = 0.0
) -> RobotConfig:
    """The motion with the friction window and the calibrated observer, with or without
    the radius state."""
    cfg = load_config(path)
    d = cfg.to_dict()
    # The design's own friction allowance, as recommend_motion sets it (0.5 by default).
    d["control"]["friction_limit"] = (
        cfg.hardware.friction_coefficient - cfg.hardware.friction_margin
    )
    d["control"]["q"] = [d["control"]["q"][0], d["control"]["q"][1], q_i]
    d["control"].pop("i_saturation", None)
    if i_saturation > 0:
        d["control"]["i_saturation"] = i_saturation
    loop = {"observer_sigma_acc": sigma_acc}
    if radius:
        loop["observer_radius_std"] = RADIUS_STD
    d["loop"] = loop
    return RobotConfig.from_dict(d)


def study(cfg: RobotConfig, runs: int, seeds: list[int], mismatch: float = 0.05) -> Counter[str]:
    out: Counter[str] = Counter()
    for seed in seeds:
        spec = RobustnessSpec(
            runs=runs, seed=seed, theta_error=0.05, speed_error=0.1, mismatch=mismatch
        )
        out.update(run_robustness(cfg, spec).verdicts())
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=200)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--q-i", type=float, default=1.0, help="Riccati weight of I")
    ap.add_argument("--sigma-acc", type=float, default=0.01, help="observer_sigma_acc")
    ap.add_argument(
        "--i-saturation", type=float, default=0.0, help="control.i_saturation (0: linear)"
    )
    ap.add_argument("--mismatch", type=float, default=0.05, help="relative mismatch")
    ap.add_argument("--motions", nargs="+", default=list(MOTIONS), help="examples/ files or paths")
    ap.add_argument(
        "--cases", choices=("both", "with", "without"), default="both", help="radius state"
    )
    args = ap.parse_args()
    total = args.runs * len(args.seeds)
    print(
        f"held of {total} ({args.runs} runs x seeds {args.seeds}), q_I = {args.q_i:g}, "
        f"sigma_acc = {args.sigma_acc:g}, i_saturation = {args.i_saturation:g}, "
        f"mismatch = {args.mismatch:g}"
    )
    for name in args.motions:
        path = HERE / name if (HERE / name).exists() else Path(name)
        cases = {"both": (False, True), "with": (True,), "without": (False,)}[args.cases]
        for radius in cases:
            cfg = as_reproduce_runs_it(path, radius, args.q_i, args.sigma_acc, args.i_saturation)
            v = study(cfg, args.runs, args.seeds, args.mismatch)
            held = v.get("held", 0)
            rest = ", ".join(f"{k} {n}" for k, n in sorted(v.items()) if k != "held")
            label = "with the radius state" if radius else "without"
            print(
                f"{name:32s} {label:22s} {held:4d} ({100 * held / total:.1f} %)  {rest}",
                flush=True,
            )


if __name__ == "__main__":
    main()
