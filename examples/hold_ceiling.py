"""What caps how often the best motion is held: the observer, the weight on I, the launch.

    python examples/hold_ceiling.py [--config FILE] [--seeds 0 1 2] [--runs 200]

Runs the README's realistic study (20 s runs, +-5 % mismatch of ball mass, frame
inertia and ball radius, mu = 0.6) of ``--config`` (default examples/fast_sine.toml)
for each seed, with the launch errors of the README (|y0| <= 0.05 rad, +-10 % launch
speed) and with exact launches, for these variants of the config:

* as it is;
* ``[loop] observer_sigma_acc`` 0.005 and 0.002 (a filter that trusts the model more);
* ``[control] q = [10, 1, q_I]`` with q_I = 0.1 and 0.01 (a lighter weight on I,
  which lets a mismatched plant follow its own orbit).

Prints the held runs of all seeds together, and the verdict counts. About 2.5 minutes
on 2 cores.
"""

from __future__ import annotations

import argparse
from collections import Counter
from pathlib import Path
from typing import Any

from butterfly_robot.config import RobotConfig, load_config
from butterfly_robot.studies.robustness import RobustnessSpec, run_robustness

CONFIG = Path(__file__).with_name("fast_sine.toml")
#: (label, table, key, value) of each variant; ``None``: the config as it is.
VARIANTS: tuple[tuple[str, str | None, str | None, Any], ...] = (
    ("as it is", None, None, None),
    ("observer_sigma_acc 0.005", "loop", "observer_sigma_acc", 0.005),
    ("observer_sigma_acc 0.002", "loop", "observer_sigma_acc", 0.002),
    ("q = [10, 1, 0.1]", "control", "q", [10.0, 1.0, 0.1]),
    ("q = [10, 1, 0.01]", "control", "q", [10.0, 1.0, 0.01]),
)
#: (theta error (rad), speed error (relative)) of the launches.
LAUNCHES = ((0.05, 0.1), (0.0, 0.0))


def main(
    config: Path = CONFIG, seeds: tuple[int, ...] = (0, 1, 2), runs: int = 200
) -> dict[tuple[str, tuple[float, float]], Counter[str]]:
    base = load_config(config).to_dict()
    out = {}
    for label, table, key, value in VARIANTS:
        d = {k: dict(v) if isinstance(v, dict) else v for k, v in base.items()}
        if table is not None and key is not None:
            d[table] = {**d.get(table, {}), key: value}
        cfg = RobotConfig.from_dict(d)
        for theta_error, speed_error in LAUNCHES:
            counts: Counter[str] = Counter()
            for seed in seeds:
                spec = RobustnessSpec(
                    runs=runs,
                    seed=seed,
                    theta_error=theta_error,
                    speed_error=speed_error,
                    mismatch=0.05,
                    mu=0.6,
                )
                counts.update(run_robustness(cfg, spec).verdicts())
            total = runs * len(seeds)
            held = counts.get("held", 0)
            launch = "exact launches" if theta_error == speed_error == 0 else "launch errors"
            print(
                f"{label:26s} {launch:15s} held {held:4d} of {total} "
                f"({100 * held / total:.1f} %)  {dict(counts)}",
                flush=True,
            )
            out[(label, (theta_error, speed_error))] = counts
    return out


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", type=Path, default=CONFIG)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--runs", type=int, default=200)
    a = ap.parse_args()
    main(a.config, tuple(a.seeds), a.runs)
