"""Benchmark of the exported controller's step (``butterfly-robot bench``), on the inputs of
a run of software in the loop."""

from __future__ import annotations

import math
import shutil
import subprocess
import tempfile
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["bench_exported_step"]


def bench_exported_step(
    config: Any, steps: int = 1_000_000, seconds: float = 2.0
) -> dict[str, Any]:
    """Time ``bfr_step`` on the inputs of a realistic run of ``config``.

    A ``seconds``-long run of the realistic loop (software in the loop) is recorded;
    a C program (``-O2``) cycles through its inputs ``steps`` times and times each
    call. Returns the median and the 99.9th percentile (µs), and the library's code
    and data sizes (bytes, from ``size``, if found) and its context size.
    """
    from butterfly_robot.compiled import compiler
    from butterfly_robot.control import stabilizer_from_config
    from butterfly_robot.deploy import ExportedController, sources_from_config
    from butterfly_robot.deploy.library import STRICT
    from butterfly_robot.loop import loop_options
    from butterfly_robot.planning.reduced import on_constraint
    from butterfly_robot.simulation.closed_loop import simulate_closed_loop

    cc = compiler()
    if cc is None:
        return {"skipped": "no C compiler"}
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp, "ctrl")
        folder.mkdir()
        sources_from_config(config).write(folder)
        ex = ExportedController(folder)
        stab = stabilizer_from_config(config, control_rate=ex.control_rate)
        x0 = on_constraint(stab.reduced, config.launch.varphi, config.launch.varphi_dot)
        opts = loop_options(config.loop, realistic=True, duration=seconds, record_measurements=True)
        res = simulate_closed_loop(stab.robot, stab.controller, x0, opts, exported=ex)
        m = res.measurements
        counts = m.encoder_counts if m.encoder_counts is not None else m.theta
        rows = np.stack([m.t, counts, m.camera_t_capture, m.camera_x, m.camera_y], axis=1)
        inputs = Path(tmp, "inputs.bin")
        rows.astype("<f8").tofile(inputs)
        src = resources.files("butterfly_robot.deploy") / "c" / "bench_step.c"
        Path(tmp, "bench_step.c").write_bytes(src.read_bytes())
        exe = Path(tmp, "bench_step")
        objs = []
        for name in ("bfr_controller.c", "bfr_numerics.c"):
            obj = Path(tmp, name.replace(".c", ".o"))
            subprocess.run(
                [cc, *STRICT, "-O2", "-I", str(folder), "-c", str(folder / name), "-o", str(obj)],
                check=True,
                capture_output=True,
            )
            objs.append(obj)
        subprocess.run(
            [
                cc,
                "-O2",
                "-ffp-contract=off",
                "-I",
                str(folder),
                str(Path(tmp, "bench_step.c")),
                *map(str, objs),
                "-o",
                str(exe),
                "-lm",
            ],
            check=True,
            capture_output=True,
        )
        out = subprocess.run(
            [str(exe), str(inputs), str(int(steps))], check=True, capture_output=True, text=True
        ).stdout.split()
        sizes: dict[str, Any] = {}
        size_tool = shutil.which("size")
        if size_tool:
            text = subprocess.run(
                [size_tool, *map(str, objs)], capture_output=True, text=True
            ).stdout.splitlines()[1:]
            cols = [ln.split() for ln in text]
            sizes = {
                "text_bytes": sum(int(c[0]) for c in cols),  # code and const tables
                "data_bytes": sum(int(c[1]) + int(c[2]) for c in cols),
            }
        return {
            "steps": int(steps),
            "median_us": float(out[0]) / 1e3,
            "p999_us": float(out[1]) / 1e3,
            "headroom_at_control_rate": (1.0 / ex.control_rate) / (float(out[0]) * 1e-9)
            if float(out[0]) > 0
            else math.inf,
            "context_bytes": int(ex._lib.bfr_context_size()),
            **sizes,
            "inputs": f"{seconds:g} s of software in the loop, cycled",
        }
