"""The hold factor k99 of the recommended motion of several robots (README, "How well
the recommended motion holds"; docs/stabilization.md).

For each config: the motion ``reproduce`` recommends (``studies.recommend.recommend_motion``,
the screen, then ``select_motion``, the hold stage: of the screen's candidates the one
whose first ``--candidate-runs`` runs from seed 0 have the lowest k99, as ``reproduce``
runs it) and its standard study, the one ``reproduce`` runs: 200 realistic runs of 20 s
from seed ``--seed`` (0 in ``reproduce``), |y0| <= 0.05 rad, +-10 % launch speed, +-5 %
on ball mass, frame inertia and ball radius, mu from ``[hardware]``. Prints one line
per robot and candidate of the stage, then one per robot: the motion, the held count,
k99, k50 and the parts of k99.

    python examples/hold_factors.py [CONFIG ...] [--runs N] [--candidate-runs M]
        [--seed S] [--json] [--long-run]

Without configs: the defaults, examples/second_robot.toml and examples/flat_frame.toml
(about 40 s each on two cores). ``--candidate-runs 0``: no stage (the screen's
optimum). ``--long-run`` adds each motion's 600 s realistic run (``reproduce``'s
"recommended" run: noise seed ``--seed``, the loop's default mismatch) and its
last-period maxima.

:func:`numbers` is what docs/numbers.toml recomputes for the README's first section:
the three rows at seed 0, the defaults' nominal friction and torque need, and the
defaults' 600 s run.
"""

from __future__ import annotations

import argparse
import json
import math
from dataclasses import replace
from pathlib import Path
from typing import Any

from butterfly_robot.config import RobotConfig, load_config
from butterfly_robot.control import stabilizer_from_config
from butterfly_robot.loop import loop_options
from butterfly_robot.planning import plan
from butterfly_robot.planning.reduced import on_constraint
from butterfly_robot.report.study import (
    RECOMMENDED_RUN_DURATION_S,
    RECOMMENDED_RUN_S,
    RECOMMENDED_RUNS,
    RECOMMENDED_SPEED_ERROR,
    RECOMMENDED_THETA_ERROR,
)
from butterfly_robot.simulation.closed_loop import simulate_closed_loop
from butterfly_robot.simulation.verdict import judge
from butterfly_robot.studies.candidates import CANDIDATE_RUNS
from butterfly_robot.studies.recommend import recommend_motion, select_motion
from butterfly_robot.studies.robustness import RobustnessSpec, run_robustness

HERE = Path(__file__).resolve().parent
DEFAULT_CONFIGS = ("defaults", str(HERE / "second_robot.toml"), str(HERE / "flat_frame.toml"))
#: Names of the three robots in :func:`numbers`.
NAMES = dict(zip(DEFAULT_CONFIGS, ("defaults", "second_robot", "flat_frame"), strict=True))


def long_run(rc: RobotConfig, seed: int = 0) -> dict[str, Any]:
    """The recommended motion's 600 s realistic run as ``reproduce`` runs it
    (``report.study``: the config's ``[loop]``, realistic, mu from ``[hardware]``,
    20 ms samples), from noise seed ``seed``; its verdict and last-period maxima
    (rad, rad/s, rad^2/s^2)."""
    opts = loop_options(
        rc.loop,
        realistic=True,
        duration=RECOMMENDED_RUN_S[0],
        mu=rc.hardware.friction_coefficient,
        sample_dt=0.02,
        seed=seed,
    )
    stab = stabilizer_from_config(rc, control_rate=opts.control_rate)
    launch = (rc.launch.varphi, rc.launch.varphi_dot)
    run = simulate_closed_loop(
        stab.robot, stab.controller, on_constraint(stab.reduced, *launch), opts
    )
    v = judge(run, stab.reduced, launch, rc.hold, torque_limit=opts.torque_limit)
    return {"verdict": v.verdict, **v.to_dict()["last_period_max_abs"]}


def row(
    name: str,
    runs: int = RECOMMENDED_RUNS[0],
    seed: int = 0,
    candidate_runs: int = CANDIDATE_RUNS[0],
) -> dict[str, Any]:
    """One robot: its recommended motion (the hold stage on ``candidate_runs`` runs from
    seed 0, as ``reproduce``; 0: the screen's optimum), that motion's nominal friction
    and torque need (``plan``), and its standard study from ``seed`` with the hold
    factor."""
    cfg = load_config(None if name == "defaults" else name)
    stage = candidate_runs > 0
    rec = recommend_motion(cfg, candidates=stage)
    if rec.config is None:
        return {"config": name, "found": False, "reason": rec.design.message}
    spec = RobustnessSpec(
        runs=runs,
        seed=seed,
        duration=RECOMMENDED_RUN_DURATION_S[0],
        theta_error=RECOMMENDED_THETA_ERROR,
        speed_error=RECOMMENDED_SPEED_ERROR,
        mu=rec.config.hardware.friction_coefficient,
    )
    prior = None
    if stage:
        rec = select_motion(rec, replace(spec, runs=candidate_runs, seed=0))
        for c in rec.selection.candidates if rec.selection is not None else ():
            k = c.hold
            print(
                f"{name}: candidate {c.source}: {c.config.vhc.to_config()} at "
                f"{c.config.launch.varphi_dot:.3f} rad/s, screen {c.screen_value:.4g}: "
                f"{k.within} of {k.runs} held, k99 = {_num(k.k99)}, k50 = "
                f"{_num(k.k50)}; {c.reason}",
                flush=True,
            )
        # The kept candidate's runs are the first of its study when the seeds agree.
        if rec.selection is not None and seed == 0 and candidate_runs <= runs:
            prior = rec.selection.kept_study()
    rc = rec.config
    if rc is None:  # the stage keeps one of the screen's motions; for the type checker
        return {"config": name, "found": False, "reason": rec.design.message}
    res = run_robustness(rc, spec, prior=prior)
    hf = res.hold_factor()
    orbit = plan(rc).orbit
    nominal = orbit.summary() if orbit is not None else {}
    return {
        "config": name,
        "found": True,
        "config_object": rc,
        "vhc": rc.vhc.to_config(),
        "c": rc.vhc.to_config().get("c"),
        "launch_speed_rad_s": rc.launch.varphi_dot,
        "friction_coefficient_required": nominal.get("friction_coefficient_required"),
        "torque_peak_Nm": nominal.get("torque_peak_Nm"),
        "held": hf.within,
        "runs": hf.runs,
        "verdicts": res.verdicts(),
        **hf.to_dict(),
        "candidates": None if rec.selection is None else rec.selection.to_dict(),
    }


def _num(v: float) -> str:
    return f"{v:.3g}" if math.isfinite(v) else "inf"


def numbers() -> dict[str, Any]:
    """What docs/numbers.toml recomputes: ``{robot: row}`` for the three robots at
    seed 0, and ``"long_run"``, the defaults' 600 s run (a few minutes in all)."""
    out: dict[str, Any] = {NAMES[name]: row(name) for name in DEFAULT_CONFIGS}
    out["long_run"] = long_run(out["defaults"]["config_object"])
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("configs", nargs="*", default=list(DEFAULT_CONFIGS))
    ap.add_argument("--runs", type=int, default=RECOMMENDED_RUNS[0])
    ap.add_argument("--candidate-runs", type=int, default=CANDIDATE_RUNS[0])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--long-run", action="store_true", help="add the 600 s run")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    rows = []
    for name in args.configs:
        r = row(name, args.runs, args.seed, args.candidate_runs)
        if not r["found"]:
            print(f"{name}: no recommended motion: {r['reason']}")
            rows.append(r)
            continue
        rc = r.pop("config_object")
        parts = ", ".join(f"{k} {v:.3g}" for k, v in r["p99_over_tolerance"].items())
        print(
            f"{name}: {r['vhc']} at {r['launch_speed_rad_s']:.3f} rad/s (nominal mu "
            f"{r['friction_coefficient_required']:.3g}, |u| {r['torque_peak_Nm']:.3g} N m): "
            f"{r['held']} of {r['runs']} held, k99 = {r['k99']:.3g}, k50 = {r['k50']:.3g} "
            f"(p99 over tolerance: {parts}); {r['verdicts']}",
            flush=True,
        )
        if args.long_run:
            r["long_run"] = long_run(rc, args.seed)
            print(f"  600 s run, seed {args.seed}: {r['long_run']}", flush=True)
        rows.append(r)
    if args.json:
        print(json.dumps(rows, indent=2))


if __name__ == "__main__":
    main()
