"""Measured against predicted: ``identify`` on the second robot's real frame-only runs.

The six recordings of ``tests/data/robot_logs/frame_only_v_ref_*.txt.xz`` (a speed loop
holds the frame at +-1, +-2, +-5 rad/s, the ball out) fitted with the config of
``examples/second_robot.toml``, the axle friction free (20 bootstrap resamples instead
of 200: the figure needs no intervals). Left: each interval's frame row, measured and
predicted by the identified model, against time; right: the mean torque of each run
against its mean speed, with the identified friction law. Drawn by the documentation
build (docs/identification.md).
"""

import warnings
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from butterfly_robot.config import load_config
from butterfly_robot.identification import IdentifySettings, identify
from butterfly_robot.logs import read_log

base = load_config("examples/second_robot.toml")
paths = sorted(Path("tests/data/robot_logs").glob("frame_only_v_ref_*.txt.xz"))
with warnings.catch_warnings():
    warnings.simplefilter("ignore")  # the captures' skipped lines, told in docs/logs.md
    runs = [read_log(p) for p in paths]
free = ["frame_inertia", "coulomb_forward", "coulomb_backward", "viscous"]
result = identify(runs, base, free=free, settings=IdentifySettings(bootstrap=20))
loop = result.config(base).loop

s = result.series
fig, ax = plt.subplots(1, 2, figsize=(9, 3.6))
ax[0].plot(s["frame_t"], s["frame_measured"], ".", ms=2, label="measured")
ax[0].plot(s["frame_t"], s["frame_predicted"], ".", ms=2, label="predicted (identified)")
ax[0].set_xlabel("interval time (s, the runs one after another)")
ax[0].set_ylabel("frame row (N m s)")
ax[0].legend(fontsize=8)
speed, torque = [], []
for run in runs:
    steady = np.flatnonzero(run.t > run.t[0] + 0.3 * (run.t[-1] - run.t[0]))
    first, last = steady[0], steady[-1]
    speed.append(float((run.theta[last] - run.theta[first]) / (run.t[last] - run.t[first])))
    torque.append(float(np.mean(run.torque[steady])))
w = np.linspace(min(speed), max(speed), 200)
law = (
    loop["coulomb_friction_Nm"] * (w > 0)
    - loop["coulomb_friction_backward_Nm"] * (w < 0)
    + loop["viscous_friction_Nms"] * w
)
ax[1].plot(speed, torque, "o", label="measured (mean of each run)")
ax[1].plot(w, law, "-", label="identified friction law")
ax[1].set_xlabel("frame speed (rad/s)")
ax[1].set_ylabel("torque (N m)")
ax[1].legend(fontsize=8)
fig.tight_layout()
