"""Largest |Floquet multiplier| of the transverse loop against the control rate.

Defaults (thesis Table 4.1): the continuous design with its torque held for one tick
(``StabilizationDesign.sampled_multipliers``) and the sampled-data design made for
each rate (``stabilizer_from_config(config, control_rate=...)``), beside the
continuous loop's multipliers. Drawn by the documentation build (docs/stabilization.md).
"""

import matplotlib.pyplot as plt
import numpy as np

from butterfly_robot.config import RobotConfig
from butterfly_robot.control import stabilizer_from_config

config = RobotConfig()
continuous = stabilizer_from_config(config).design
rates = np.array([100.0, 200.0, 500.0, 1000.0])
held = [np.max(np.abs(continuous.sampled_multipliers(f))) for f in rates]
sampled = [np.max(np.abs(stabilizer_from_config(config, f).design.floquet)) for f in rates]

fig, ax = plt.subplots(figsize=(6.4, 3.6))
ax.loglog(rates, held, "o-", label="continuous gains, torque held for a tick")
ax.loglog(rates, sampled, "s--", label="sampled-data design for that rate")
ax.axhline(np.max(np.abs(continuous.floquet)), color="k", lw=0.8, label="continuous loop")
ax.set_xlabel("control rate (Hz)")
ax.set_ylabel("largest |Floquet multiplier|")
ax.set_title("defaults (thesis Table 4.1)", fontsize=9)
ax.legend(fontsize=8)
fig.tight_layout()
