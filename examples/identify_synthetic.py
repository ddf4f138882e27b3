"""Write a synthetic log set for `butterfly-robot identify`, and print the truth.

    python examples/identify_synthetic.py logs [--sigma-acc S]

The robot behind the logs differs from examples/recommended_defaults.toml: frame
inertia +20 %, ball inertia -20 % (a ball with less of its mass at the shell), axle
Coulomb friction 2.5 mN m forwards and 3.5 mN m backwards, viscous 6e-5 N m s, camera
latency 8 ms and noise 0.5 mm, an 8192-count encoder. The folder gets two rolling runs
of 20 s (one launched backwards, written as a key=value log as a real-time loop prints
it) and a frame-only speed run of 16 s; the logs carry no capture times.
``--sigma-acc`` sets the observer's model uncertainty of the rolling runs (rad/s^2):
below 0.03 the loop loses this robot, which its model misses by 20 %, within 5 s,
and the logs end there.
"""

import argparse
import json
from pathlib import Path

from butterfly_robot.config import load_config
from butterfly_robot.identification.synthetic import SyntheticTruth, synthetic_log_set
from butterfly_robot.io import write_folder
from butterfly_robot.logs import write_csv_log, write_kv_log

CONFIG = Path(__file__).with_name("recommended_defaults.toml")


def main(out: str, sigma_acc: float | None = None) -> None:
    cfg = load_config(CONFIG)
    truth = SyntheticTruth()
    fwd, bwd, frame = synthetic_log_set(cfg, truth, sigma_acc=sigma_acc)

    def write(folder: Path) -> None:
        write_csv_log(fwd, folder / "rolling_forward.csv")
        write_kv_log(bwd, folder / "rolling_backward.log")
        write_csv_log(frame, folder / "frame_only.csv")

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
    a = ap.parse_args()
    main(a.out, a.sigma_acc)
