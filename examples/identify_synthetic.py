"""Write a synthetic log set for `butterfly-robot identify`, and print the truth.

    python examples/identify_synthetic.py logs

The robot behind the logs differs from examples/recommended_defaults.toml: frame
inertia +20 %, ball inertia -20 % (a ball with less of its mass at the shell), axle
Coulomb friction 2.5 mN m forwards and 3.5 mN m backwards, viscous 6e-5 N m s, camera
latency 8 ms and noise 0.5 mm, an 8192-count encoder. The folder gets two rolling runs
of 20 s (one launched backwards, written as a key=value log as a real-time loop prints
it) and a frame-only speed run of 16 s; the logs carry no capture times.
"""

import json
import sys
from pathlib import Path

from butterfly_robot.config import load_config
from butterfly_robot.identification.synthetic import SyntheticTruth, synthetic_log_set
from butterfly_robot.io import write_folder
from butterfly_robot.logs import write_csv_log, write_kv_log

CONFIG = Path(__file__).with_name("recommended_defaults.toml")


def main(out: str) -> None:
    cfg = load_config(CONFIG)
    truth = SyntheticTruth()
    fwd, bwd, frame = synthetic_log_set(cfg, truth)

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
            },
            indent=1,
        )
    )


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "logs")
