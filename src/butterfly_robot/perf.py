"""Speed measurements, side by side with the hand-written NumPy reference.

The reference lives in the repository's ``benchmarks/reference.py`` (not in the
package), so :func:`run_bench` needs a clone. Every measurement is a median of
repeated runs in the same process; ratios are ``reference / package``.
"""

from __future__ import annotations

import importlib.util
import os
import platform
import statistics
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np
from scipy.integrate import solve_ivp

__all__ = ["load_reference", "run_bench"]

#: Where the reference is, relative to this file in a source checkout.
REFERENCE = Path(__file__).resolve().parents[2] / "benchmarks" / "reference.py"


def load_reference(path: Path = REFERENCE) -> ModuleType:
    """Import ``benchmarks/reference.py`` by path.

    Raises
    ------
    FileNotFoundError
        Not run from a clone of the repository.
    """
    if not path.is_file():
        raise FileNotFoundError(
            f"the reference model {str(path)!r} is not there: run `bench` from a clone of the "
            "repository (pip install -e .)"
        )
    spec = importlib.util.spec_from_file_location("butterfly_reference", path)
    if spec is None or spec.loader is None:
        raise ImportError(f"cannot import {str(path)!r}")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _median_time(fn: Callable[[], Any], repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def _stabilized_run(duration: float, compiled: bool = False) -> int:
    from butterfly_robot.config import RobotConfig
    from butterfly_robot.simulation import SimulationOptions, on_constraint, simulate

    stab = _cached_stabilizer(RobotConfig())
    x0 = on_constraint(stab.reduced, 0.0, 4.3)
    x0[0] += 0.02
    opts = SimulationOptions(duration=duration, compiled=compiled)
    res = simulate(stab.robot, stab.controller, x0, opts, reduced=stab.reduced)
    return res.rhs_evaluations


# One design per worker process: the batch measures runs, not the Riccati design.
_STAB: dict[str, Any] = {}


def _cached_stabilizer(cfg: Any) -> Any:
    from butterfly_robot.control import stabilizer_from_config

    if "s" not in _STAB:
        _STAB["s"] = stabilizer_from_config(cfg)
    return _STAB["s"]


def run_bench(
    batch: int = 20, repeats: int = 3, progress: Callable[[str], None] | None = None
) -> dict[str, Any]:
    """Measure the package and the reference on the same work (see ``docs/performance.md``)."""
    from butterfly_robot import Robot, SineVHC
    from butterfly_robot.planning import ReducedDynamics
    from butterfly_robot.simulation import FeedForward, SimulationOptions, on_constraint, simulate

    say = progress or (lambda s: None)
    ref = load_reference()
    robot = Robot()
    reduced = ReducedDynamics(robot.dynamics, SineVHC(0.49))
    xi0 = ref.launch(4.3)
    p = reduced.parameter_values
    f_ff, f_rhs = reduced.f_feedforward, robot.dynamics.f_xi_dot

    def pkg_rhs() -> None:
        for _ in range(1000):
            f_rhs(xi0, f_ff(xi0, p))

    def ref_rhs() -> None:
        for _ in range(100):
            ref.rhs(0.0, xi0)

    from butterfly_robot.compiled import compile_function

    c_fused = compile_function(reduced.feedforward_rhs())

    def pkg_rhs_compiled() -> None:
        for _ in range(1000):
            c_fused.first(xi0, p)

    say("right-hand side")
    rhs_pkg = _median_time(pkg_rhs, repeats) / 1000
    rhs_c = _median_time(pkg_rhs_compiled, repeats) / 1000
    rhs_ref = _median_time(ref_rhs, repeats) / 100

    say("5 s open-loop simulation")
    x0 = on_constraint(reduced, 0.0, 4.3)
    opts = SimulationOptions(duration=5.0, rtol=1e-9, atol=1e-9)
    holder: dict[str, Any] = {}

    def pkg_sim() -> None:
        holder["pkg"] = simulate(robot, FeedForward(reduced), x0, opts, reduced=reduced)

    opts_c = replace(opts, compiled=True)

    def pkg_sim_compiled() -> None:
        holder["pkg_c"] = simulate(robot, FeedForward(reduced), x0, opts_c, reduced=reduced)

    def ref_sim() -> None:
        holder["ref"] = solve_ivp(
            ref.rhs, (0.0, 5.0), xi0, method="DOP853", rtol=1e-9, atol=1e-9, dense_output=True
        )

    sim_pkg = _median_time(pkg_sim, repeats)
    pkg_sim_compiled()  # compile (or load) outside the timing
    sim_c = _median_time(pkg_sim_compiled, repeats)
    sim_ref = _median_time(ref_sim, max(1, repeats - 2))
    # Same trajectory over the first period (before the open-loop error grows).
    period = 1.9482278649687386
    pkg, rs = holder["pkg"], holder["ref"]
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
    stab30 = _median_time(lambda: _stabilized_run(30.0), repeats)
    stab30_c = _median_time(lambda: _stabilized_run(30.0, compiled=True), repeats)

    say(f"batch of {batch} stabilized 20 s runs")
    workers = os.cpu_count() or 1
    start = time.perf_counter()
    with ProcessPoolExecutor(max_workers=workers) as ex:
        list(ex.map(_stabilized_run, [20.0] * batch, [True] * batch))
    batch_s = time.perf_counter() - start
    return {
        "machine": {
            "cpu_count": workers,
            "processor": platform.processor() or platform.machine(),
            "python": platform.python_version(),
        },
        "rhs_us": {
            "package": rhs_pkg * 1e6,
            "package_compiled": rhs_c * 1e6,
            "reference": rhs_ref * 1e6,
            "ratio": rhs_ref / rhs_pkg,
            "ratio_compiled": rhs_ref / rhs_c,
        },
        "open_loop_5s_ms": {
            "package": sim_pkg * 1e3,
            "package_compiled": sim_c * 1e3,
            "reference": sim_ref * 1e3,
            "ratio": sim_ref / sim_pkg,
            "ratio_compiled": sim_ref / sim_c,
            "package_rhs_evaluations": holder["pkg"].rhs_evaluations,
            "reference_rhs_evaluations": int(holder["ref"].nfev),
            "first_period_agreement_rad": agreement,
        },
        "stabilized_30s_ms": {"package": stab30 * 1e3, "package_compiled": stab30_c * 1e3},
        "batch": {
            "runs": batch,
            "compiled": True,
            "duration_s": 20.0,
            "wall_s": batch_s,
            "runs_per_second": batch / batch_s,
            "projected_1000_runs_s": 1000 * batch_s / batch,
        },
    }
