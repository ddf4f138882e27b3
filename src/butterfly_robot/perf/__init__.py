"""Speed measurements, side by side with the hand-written NumPy reference.

The reference is :mod:`butterfly_robot.perf.reference`, shipped with the package, so
``bench`` runs from any install. Every measurement is a median of
repeated runs in the same process; ratios are ``reference / package``.
"""

from __future__ import annotations

import functools
import os
import platform
import statistics
import subprocess
import sys
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from types import ModuleType
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.integrate import solve_ivp

__all__ = ["RTOL", "load_reference", "run_bench"]

FloatArray = NDArray[np.float64]

#: Tolerance of every timed simulation (rtol = atol).
RTOL = 1e-9


def load_reference() -> ModuleType:
    """The hand-written NumPy reference model, :mod:`butterfly_robot.perf.reference`."""
    from butterfly_robot.perf import reference

    return reference


def _median_time(fn: Callable[[], Any], repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def _stabilized_setup() -> tuple[Any, FloatArray]:
    from butterfly_robot.planning.reduced import on_constraint

    stab = _default_stabilizer()
    x0 = on_constraint(stab.reduced, 0.0, 4.3)
    x0[0] += 0.02
    return stab, x0


def _stabilized_run(duration: float, compiled: bool) -> Any:
    from butterfly_robot.simulation import SimulationOptions, simulate

    stab, x0 = _stabilized_setup()
    opts = SimulationOptions(duration=duration, rtol=RTOL, atol=RTOL, compiled=compiled)
    return simulate(stab.robot, stab.controller, x0, opts, reduced=stab.reduced)


@functools.cache
def _default_stabilizer() -> Any:
    # One design per process: the measurements time runs, not the Riccati design.
    from butterfly_robot.config import RobotConfig
    from butterfly_robot.control import stabilizer_from_config

    return stabilizer_from_config(RobotConfig())


def run_bench(
    batch: int = 1000,
    repeats: int = 3,
    progress: Callable[[str], None] | None = None,
    *,
    reference_stabilized: bool = True,
    exported_steps: int = 1_000_000,
    targets: bool = True,
    heavy_targets: bool = False,
) -> dict[str, Any]:
    """Measure the package and the reference on the same work (see ``docs/performance.md``).

    Parameters
    ----------
    batch : int
        Stabilized 20-s runs of the batch, through ``run_robustness`` and a process pool.
    repeats : int
        Runs per measurement; the median is reported.
    reference_stabilized : bool
        Also run the reference's 30-s stabilized simulation (once; it takes minutes).
    exported_steps : int
        Steps of the exported C controller to time (0: skip;
        :func:`butterfly_robot.perf.exported_step.bench_exported_step`).
    targets, heavy_targets : bool
        Measure the second performance issue's targets
        (:func:`butterfly_robot.perf.targets.measure_targets`); ``heavy_targets`` adds
        the designs and a full ``reproduce``.
    """
    from butterfly_robot import Robot, SineVHC
    from butterfly_robot.config import RobotConfig
    from butterfly_robot.planning import ReducedDynamics
    from butterfly_robot.planning.reduced import on_constraint
    from butterfly_robot.simulation import FeedForward, SimulationOptions, simulate
    from butterfly_robot.simulation._native import native_simulator
    from butterfly_robot.studies.robustness import RobustnessSpec, run_robustness

    say = progress or (lambda s: None)
    ref = load_reference()
    robot = Robot()
    reduced = ReducedDynamics(robot.dynamics, SineVHC(0.49))
    xi0 = ref.launch(4.3)
    p = reduced.parameter_values
    f_ff, f_rhs = reduced.f_feedforward, robot.dynamics.f_xi_dot
    ff = FeedForward(reduced)
    native = native_simulator(robot.dynamics, ff.torque_function()[0], reduced)

    def pkg_rhs() -> None:
        for _ in range(1000):
            f_rhs(xi0, f_ff(xi0, p))

    def ref_rhs() -> None:
        for _ in range(100):
            ref.rhs(0.0, xi0)

    say("right-hand side")
    rhs_pkg = _median_time(pkg_rhs, repeats) / 1000
    n_c = 200_000
    rhs_c = _median_time(lambda: native.rhs_loop(xi0, n_c, pc=p, pr=p), repeats) / n_c
    rhs_ref = _median_time(ref_rhs, repeats) / 100

    say("5 s open-loop simulation")
    x0 = on_constraint(reduced, 0.0, 4.3)
    opts = SimulationOptions(duration=5.0, rtol=RTOL, atol=RTOL, compiled=False)
    holder: dict[str, Any] = {}

    def pkg_sim() -> None:
        holder["pkg"] = simulate(robot, ff, x0, opts, reduced=reduced)

    opts_c = replace(opts, compiled=True)

    def pkg_sim_native() -> None:
        holder["pkg_c"] = simulate(robot, ff, x0, opts_c, reduced=reduced)

    def ref_sim() -> None:
        holder["ref"] = solve_ivp(
            ref.rhs, (0.0, 5.0), xi0, method="DOP853", rtol=RTOL, atol=RTOL, dense_output=True
        )

    sim_pkg = _median_time(pkg_sim, repeats)
    sim_c = _median_time(pkg_sim_native, max(repeats, 5))
    sim_ref = _median_time(ref_sim, max(1, repeats - 2))
    # Same trajectory over the first period (before the open-loop error grows).
    period = 1.9482278649687386
    pkg, rs = holder["pkg_c"], holder["ref"]
    mask = pkg.t <= period
    ref_phi = rs.sol(pkg.t[mask])[1]
    pkg_phi = robot.dynamics.to_internal(pkg.states[mask])[:, 1]
    agreement = float(np.max(np.abs(ref_phi - pkg_phi)))
    if agreement > 1e-4:
        raise RuntimeError(
            f"package and reference disagree by {agreement:.3g} rad over the first period"
        )

    say("30 s stabilized simulation")
    _stabilized_run(0.01, compiled=True)  # design and compilation outside the timing
    stab30 = _median_time(lambda: _stabilized_run(30.0, compiled=False), max(1, repeats - 2))
    stab30_c = _median_time(lambda: _stabilized_run(30.0, compiled=True), max(repeats, 5))
    stab_native = _stabilized_run(30.0, compiled=True)
    stab_ref: dict[str, Any] = {}
    if reference_stabilized:
        say("30 s stabilized simulation, reference (minutes: see docs/performance.md)")
        stab_ref = _reference_stabilized(ref, 30.0, stab_native, stab30_c)

    say("import and first run in a new process")
    startup = _startup(repeats)

    say(f"batch of {batch} stabilized 20 s runs")
    workers = os.cpu_count() or 1
    spec = RobustnessSpec(runs=batch, seed=0, duration=20.0, mismatch=0.0, loop="continuous")
    start = time.perf_counter()
    with ProcessPoolExecutor(max_workers=workers) as ex:
        study = run_robustness(RobotConfig(), spec, executor=ex)
    batch_s = time.perf_counter() - start
    result: dict[str, Any] = {
        "machine": {
            "cpu_count": workers,
            "processor": platform.processor() or platform.machine(),
            "python": platform.python_version(),
        },
        "rhs_us": {
            "package": rhs_pkg * 1e6,
            "package_native": rhs_c * 1e6,
            "reference": rhs_ref * 1e6,
            "ratio": rhs_ref / rhs_pkg,
            "ratio_native": rhs_ref / rhs_c,
        },
        "open_loop_5s_ms": {
            "package": sim_pkg * 1e3,
            "package_native": sim_c * 1e3,
            "reference": sim_ref * 1e3,
            "ratio": sim_ref / sim_pkg,
            "ratio_native": sim_ref / sim_c,
            "package_rhs_evaluations": holder["pkg_c"].rhs_evaluations,
            "reference_rhs_evaluations": int(holder["ref"].nfev),
            "first_period_agreement_rad": agreement,
        },
        "stabilized_30s_ms": {
            "package": stab30 * 1e3,
            "package_native": stab30_c * 1e3,
            "package_rhs_evaluations": stab_native.rhs_evaluations,
            **stab_ref,
        },
        "startup_s": startup,
        "batch": {
            "runs": batch,
            "loop": "continuous (native)",
            "duration_s": 20.0,
            "workers": workers,
            "wall_s": batch_s,
            "runs_per_second": batch / batch_s,
            "success_rate": study.success_rate,
            "hold_factor": study.hold_factor().to_dict(),
        },
    }
    if exported_steps > 0:
        from butterfly_robot.config import load_config
        from butterfly_robot.perf.exported_step import bench_exported_step

        say(f"exported C controller: {exported_steps} steps")
        result["exported_step"] = bench_exported_step(load_config(None), steps=exported_steps)
    if targets:
        from butterfly_robot.perf.targets import measure_targets

        found = measure_targets(repeats, heavy=heavy_targets, progress=say)
        result["targets"] = [t.to_dict() for t in found]
    return result


#: A new process's first 5 s run (the libraries are in the disk cache by then).
_FIRST_RUN = """
import time
t0 = time.perf_counter()
from butterfly_robot import Robot, SineVHC
from butterfly_robot.planning import ReducedDynamics
from butterfly_robot.planning.reduced import on_constraint
from butterfly_robot.simulation import FeedForward, SimulationOptions, simulate
t1 = time.perf_counter()
robot = Robot()
rd = ReducedDynamics(robot.dynamics, SineVHC(0.49))
res = simulate(robot, FeedForward(rd), on_constraint(rd, 0.0, 4.3),
               SimulationOptions(duration=5.0, compiled=True), reduced=rd)
assert res.metadata["solver"]["route"] == "native DOP853"
print(t1 - t0, time.perf_counter() - t1)
"""


def _startup(repeats: int) -> dict[str, float]:
    """Import time and a new process's first run, medians over ``repeats`` processes."""

    def run(code: str) -> tuple[float, list[float]]:
        start = time.perf_counter()
        out = subprocess.run(
            [sys.executable, "-c", code], capture_output=True, text=True, check=True
        )
        return time.perf_counter() - start, [float(v) for v in out.stdout.split()]

    bare = statistics.median(run("pass")[0] for _ in range(repeats))
    imports = statistics.median(run("import butterfly_robot")[0] for _ in range(repeats))
    first = [run(_FIRST_RUN)[1] for _ in range(repeats)]
    return {
        "interpreter": bare,
        "import_package": imports - bare,
        "import_simulation": statistics.median(f[0] for f in first),
        "first_5s_run_with_model_build": statistics.median(f[1] for f in first),
    }


def _reference_stabilized(
    ref: ModuleType, duration: float, native: Any, native_s: float
) -> dict[str, Any]:
    """The reference's stabilized run: its own model, the package's phase tables."""
    stab, x0 = _stabilized_setup()
    c = stab.controller
    spline = ref.phase_splines(c.phase_grid, c.gain_table, c.speed_squared_table)
    xi0 = stab.robot.dynamics.to_internal(x0)

    def rhs(t: float, y: FloatArray) -> FloatArray:
        return ref.rhs(t, y, ref.stabilizing_torque(y, c.phase_origin, c.period, spline))

    start = time.perf_counter()
    sol = solve_ivp(
        rhs, (0.0, duration), xi0, method="DOP853", rtol=RTOL, atol=RTOL, dense_output=True
    )
    wall = time.perf_counter() - start
    pkg_xi = stab.robot.dynamics.to_internal(native.states)
    return {
        "reference": wall * 1e3,
        "ratio_native": wall / native_s,
        "reference_rhs_evaluations": int(sol.nfev),
        "agreement_rad": float(np.max(np.abs(sol.sol(native.t).T - pkg_xi)[:, :2])),
    }
