"""Bar chart of the speed ratios of docs/performance_bench.json (``bench --json``).

Each bar is a ``ratio`` (the hand-written NumPy reference's time over the package's)
or ``ratio_native`` (the same with the package's compiled route) that the file holds;
nothing is measured at build time. Drawn by the documentation build
(docs/performance.md).
"""

import json
from pathlib import Path

import matplotlib.pyplot as plt

bench = json.loads(Path("docs/performance_bench.json").read_text())
labels, values = [], []
for name, entry in bench.items():
    if not isinstance(entry, dict):
        continue
    for key, route in (("ratio", "Python"), ("ratio_native", "compiled")):
        value = entry.get(key)
        if isinstance(value, (int, float)):
            labels.append(f"{name}\n({route})")
            values.append(float(value))

fig, ax = plt.subplots(figsize=(6.4, 3.6))
ax.bar(range(len(values)), values, color="tab:blue")
ax.set_yscale("log")
ax.set_xticks(range(len(values)), labels, fontsize=7)
ax.axhline(1.0, color="k", lw=0.8)
for i, v in enumerate(values):
    ax.annotate(f"{v:.3g}", (i, v), ha="center", va="bottom", fontsize=7)
ax.set_ylabel("reference time / package time")
machine = bench.get("machine", {})
ax.set_title(
    f"docs/performance_bench.json ({machine.get('cpu_count', '?')} cores, "
    f"Python {machine.get('python', '?')})",
    fontsize=9,
)
fig.tight_layout()
