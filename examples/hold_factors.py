"""The hold factor k99 of the recommended motion of several robots (README, "How well
the recommended motion holds"; docs/stabilization.md).

For each config: the motion ``reproduce`` recommends (``studies.recommend.recommend_motion``)
and its standard study, the one ``reproduce`` runs: 200 realistic runs of 20 s from
seed 0, |y0| <= 0.05 rad, +-10 % launch speed, +-5 % on ball mass, frame inertia and
ball radius, mu from ``[hardware]``. Prints one line per robot: the design, the held
count, k99, k50 and the parts of k99.

    python examples/hold_factors.py [CONFIG ...] [--runs N] [--seed S] [--json]

Without configs: the defaults, examples/second_robot.toml and examples/flat_frame.toml
(about 30 s each on two cores).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from butterfly_robot.config import load_config
from butterfly_robot.report.study import (
    RECOMMENDED_RUN_DURATION_S,
    RECOMMENDED_RUNS,
    RECOMMENDED_SPEED_ERROR,
    RECOMMENDED_THETA_ERROR,
)
from butterfly_robot.studies.recommend import recommend_motion
from butterfly_robot.studies.robustness import RobustnessSpec, run_robustness

HERE = Path(__file__).resolve().parent
DEFAULT_CONFIGS = ("defaults", str(HERE / "second_robot.toml"), str(HERE / "flat_frame.toml"))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("configs", nargs="*", default=list(DEFAULT_CONFIGS))
    ap.add_argument("--runs", type=int, default=RECOMMENDED_RUNS[0])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    rows = []
    for name in args.configs:
        cfg = load_config(None if name == "defaults" else name)
        rec = recommend_motion(cfg)
        if rec.config is None:
            rows.append({"config": name, "found": False, "reason": rec.design.message})
            print(f"{name}: no recommended motion: {rec.design.message}")
            continue
        rc = rec.config
        spec = RobustnessSpec(
            runs=args.runs,
            seed=args.seed,
            duration=RECOMMENDED_RUN_DURATION_S[0],
            theta_error=RECOMMENDED_THETA_ERROR,
            speed_error=RECOMMENDED_SPEED_ERROR,
            mu=rc.hardware.friction_coefficient,
        )
        res = run_robustness(rc, spec)
        hf = res.hold_factor()
        row = {
            "config": name,
            "found": True,
            "vhc": rc.vhc.to_config(),
            "launch_speed_rad_s": rc.launch.varphi_dot,
            "held": hf.within,
            "runs": hf.runs,
            "verdicts": res.verdicts(),
            **hf.to_dict(),
        }
        rows.append(row)
        parts = ", ".join(f"{k} {v:.3g}" for k, v in hf.p99.items())
        print(
            f"{name}: {rc.vhc.to_config()} at {rc.launch.varphi_dot:.3f} rad/s: "
            f"{hf.within} of {hf.runs} held, k99 = {hf.k99:.3g}, k50 = {hf.k50:.3g} "
            f"(p99 over tolerance: {parts}); {res.verdicts()}",
            flush=True,
        )
    if args.json:
        print(json.dumps(rows, indent=2))


if __name__ == "__main__":
    main()
