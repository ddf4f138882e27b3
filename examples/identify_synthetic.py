"""Write a synthetic log set for `butterfly-robot identify`, and print the truth.

    python examples/identify_synthetic.py logs [--sigma-acc S]
    python examples/identify_synthetic.py logs_slow --slow-second-robot
    python examples/identify_synthetic.py logs --plot FILE [--bootstrap N]

The robot behind the logs differs from examples/recommended_defaults.toml: frame
inertia +20 %, ball inertia -20 % (a ball with less of its mass at the shell), axle
Coulomb friction 2.5 mN m forwards and 3.5 mN m backwards, viscous 6e-5 N m s, camera
latency 8 ms and noise 0.5 mm, an 8192-count encoder. The folder gets two rolling runs
of 20 s (one launched backwards, written as a key=value log as a real-time loop prints
it) and a frame-only speed run of 16 s; the logs carry no capture times.
``--sigma-acc`` sets the observer's model uncertainty of the rolling runs (rad/s^2):
below 0.03 the loop loses this robot, which its model misses by 20 %, within 5 s,
and the logs end there.

``--slow-second-robot`` writes instead one 30 s closed-loop run of
examples/second_robot.toml rolling slowly (the default VHC launched at 3.7 rad/s: about
1.6 rad/s on average, the frame slower than 0.1 rad/s twice a revolution), whose plant
has a ball 10 % heavier, frame inertia +5 %, ball inertia -5 % (relative to the heavier
ball), Coulomb friction 2.0 / 3.4 mN m and viscous 6.6e-5 N m s: the regime of that
robot's real recording.

``--plot FILE`` also runs ``identify`` on the written logs (as the command in
docs/identification.md does, with ``--bootstrap`` resamples, default 200) and draws each
parameter's estimate with its 95 % interval against the truth, relative to the truth
(%), and prints the estimates.
"""

import argparse
import json
from pathlib import Path

from butterfly_robot.config import load_config
from butterfly_robot.identification.synthetic import SyntheticTruth, synthetic_log_set
from butterfly_robot.io import write_folder
from butterfly_robot.logs import write_csv_log, write_kv_log

CONFIG = Path(__file__).with_name("recommended_defaults.toml")
SECOND = Path(__file__).with_name("second_robot.toml")
SLOW_TRUTH = SyntheticTruth(
    ball_mass=0.1,
    frame_inertia=0.05,
    ball_inertia=-0.05,
    coulomb_forward=2.0e-3,
    coulomb_backward=3.4e-3,
    viscous=6.6e-5,
)


def slow_second_robot(out: str) -> None:
    from dataclasses import replace

    cfg = load_config(SECOND)
    cfg = replace(cfg, launch=replace(cfg.launch, varphi_dot=3.7))
    (run,) = synthetic_log_set(
        cfg, SLOW_TRUTH, duration=30.0, frame_only_dwell=0.0, directions=(1.0,)
    )
    write_folder(
        Path(out), lambda folder: write_csv_log(run, folder / "rolling_slow.csv"), force=False
    )
    print(
        json.dumps(
            {"truth": SLOW_TRUTH.values(cfg), "rolling_s": float(run.t[-1] - run.t[0])},
            indent=1,
        )
    )


def plot_identified(out: str, plot: str, bootstrap: int = 200) -> dict[str, tuple]:
    """Identify the robot from the logs in ``out`` and draw, for each parameter, the
    estimate and its 95 % interval relative to the truth (%) into ``plot``. Returns
    ``{name: (truth, estimate, stderr)}`` (SI units)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from butterfly_robot.identification import IdentifySettings, identify
    from butterfly_robot.logs import read_log

    cfg = load_config(CONFIG)
    truth = SyntheticTruth().values(cfg)
    runs = [read_log(Path(out) / n) for n in LOG_NAMES]
    res = identify(runs, cfg, settings=IdentifySettings(bootstrap=bootstrap))
    rows = {}
    for name, true in truth.items():
        e = res.estimates.get(name)
        if e is None or e.estimate is None or e.stderr is None:
            continue
        rows[name] = (true, e.estimate, e.stderr)
        print(
            f"{name:17s} truth {true:.4g}  identified {e.estimate:.4g} +- {e.stderr:.2g} {e.unit}"
        )
    names = list(rows)
    rel = np.array([100.0 * (rows[n][1] / rows[n][0] - 1.0) for n in names])
    half = np.array([100.0 * 1.96 * rows[n][2] / rows[n][0] for n in names])
    fig, ax = plt.subplots(figsize=(6.4, 3.4))
    y = np.arange(len(names))
    ax.errorbar(rel, y, xerr=half, fmt="o", capsize=3, label="identified, 95 % interval")
    ax.axvline(0.0, color="k", lw=0.8, label="truth")
    ax.set_yticks(y, names)
    ax.invert_yaxis()
    ax.set_xlabel("(identified - truth) / truth (%)")
    ax.set_title(f"identify on the synthetic logs ({bootstrap} bootstrap resamples)")
    ax.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    fig.savefig(plot, dpi=110)
    print(f"wrote {plot}")
    return rows


#: The logs :func:`main` writes.
LOG_NAMES = ("rolling_forward.csv", "rolling_backward.log", "frame_only.csv")


def main(out: str, sigma_acc: float | None = None) -> None:
    cfg = load_config(CONFIG)
    truth = SyntheticTruth()
    fwd, bwd, frame = synthetic_log_set(cfg, truth, sigma_acc=sigma_acc)

    def write(folder: Path) -> None:
        write_csv_log(fwd, folder / LOG_NAMES[0])
        write_kv_log(bwd, folder / LOG_NAMES[1])
        write_csv_log(frame, folder / LOG_NAMES[2])

    write_folder(Path(out), write, force=False)
    print(
        json.dumps(
            {
                "truth": truth.values(cfg),
                "logs": sorted(p.name for p in Path(out).iterdir() if not p.name.startswith(".")),
                "rolling_s": [float(fwd.t[-1] - fwd.t[0]), float(bwd.t[-1] - bwd.t[0])],
            },
            indent=1,
        )
    )


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", nargs="?", default="logs")
    ap.add_argument("--sigma-acc", type=float, metavar="S")
    ap.add_argument("--slow-second-robot", action="store_true")
    ap.add_argument("--plot", metavar="FILE", help="identify and draw against the truth (PNG)")
    ap.add_argument("--bootstrap", type=int, default=200, metavar="N", help="with --plot")
    a = ap.parse_args()
    if a.slow_second_robot:
        slow_second_robot(a.out)
    else:
        main(a.out, a.sigma_acc)
        if a.plot:
            plot_identified(a.out, a.plot, a.bootstrap)
