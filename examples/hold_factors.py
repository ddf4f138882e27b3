"""The hold factor k99 of the recommended motion of several robots (README, "How well
the recommended motion holds"; docs/stabilization.md).

For each config: the motion ``reproduce`` recommends (``studies.recommend.recommend_motion``,
the screen, then ``select_motion``, the hold stage: of the screen's candidates the one
whose first ``--candidate-runs`` runs have the lowest k99) and its standard study, the
one ``reproduce`` runs: 200 realistic runs of 20 s from seed 0, |y0| <= 0.05 rad, +-10 %
launch speed, +-5 % on ball mass, frame inertia and ball radius, mu from
``[hardware]``. Prints one line per robot and candidate of the stage, then one per
robot: the motion, the held count, k99, k50 and the parts of k99.

    python examples/hold_factors.py [CONFIG ...] [--runs N] [--candidate-runs M] [--seed S] [--json]

Without configs: the defaults, examples/second_robot.toml and examples/flat_frame.toml
(about 40 s each on two cores). ``--candidate-runs 0``: no stage (the screen's optimum).
"""

from __future__ import annotations

import argparse
import json
import math
from dataclasses import replace
from pathlib import Path

from butterfly_robot.config import load_config
from butterfly_robot.report.study import (
    RECOMMENDED_RUN_DURATION_S,
    RECOMMENDED_RUNS,
    RECOMMENDED_SPEED_ERROR,
    RECOMMENDED_THETA_ERROR,
)
from butterfly_robot.studies.candidates import CANDIDATE_RUNS
from butterfly_robot.studies.recommend import recommend_motion, select_motion
from butterfly_robot.studies.robustness import RobustnessSpec, run_robustness

HERE = Path(__file__).resolve().parent
DEFAULT_CONFIGS = ("defaults", str(HERE / "second_robot.toml"), str(HERE / "flat_frame.toml"))


def _num(v: float) -> str:
    return f"{v:.3g}" if math.isfinite(v) else "inf"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("configs", nargs="*", default=list(DEFAULT_CONFIGS))
    ap.add_argument("--runs", type=int, default=RECOMMENDED_RUNS[0])
    ap.add_argument("--candidate-runs", type=int, default=CANDIDATE_RUNS[0])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    rows = []
    for name in args.configs:
        cfg = load_config(None if name == "defaults" else name)
        stage = args.candidate_runs > 0
        rec = recommend_motion(cfg, candidates=stage)
        if rec.config is None:
            rows.append({"config": name, "found": False, "reason": rec.design.message})
            print(f"{name}: no recommended motion: {rec.design.message}")
            continue
        spec = RobustnessSpec(
            runs=args.runs,
            seed=args.seed,
            duration=RECOMMENDED_RUN_DURATION_S[0],
            theta_error=RECOMMENDED_THETA_ERROR,
            speed_error=RECOMMENDED_SPEED_ERROR,
            mu=rec.config.hardware.friction_coefficient,
        )
        prior = None
        if stage:
            rec = select_motion(rec, replace(spec, runs=args.candidate_runs))
            for c in rec.selection.candidates if rec.selection is not None else ():
                k = c.hold
                print(
                    f"{name}: candidate {c.source}: {c.config.vhc.to_config()} at "
                    f"{c.config.launch.varphi_dot:.3f} rad/s, screen {c.screen_value:.4g}: "
                    f"{k.within} of {k.runs} held, k99 = {_num(k.k99)}, k50 = "
                    f"{_num(k.k50)}; {c.reason}",
                    flush=True,
                )
            if rec.selection is not None and args.candidate_runs <= args.runs:
                prior = rec.selection.kept_study()
        rc = rec.config
        res = run_robustness(rc, spec, prior=prior)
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
            "candidates": None if rec.selection is None else rec.selection.to_dict(),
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
