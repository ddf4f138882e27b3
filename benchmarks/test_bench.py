"""pytest-benchmark suite (not collected by the default test run).

pip install pytest-benchmark
python -m pytest benchmarks -q
"""

from __future__ import annotations

import pytest
from scipy.integrate import solve_ivp

from butterfly_robot import Robot, SineVHC
from butterfly_robot.perf import _stabilized_setup, load_reference
from butterfly_robot.planning import ReducedDynamics
from butterfly_robot.simulation import FeedForward, SimulationOptions, on_constraint, simulate
from butterfly_robot.simulation._native import native_simulator

pytest.importorskip("pytest_benchmark")


@pytest.fixture(scope="module")
def setup():
    robot = Robot()
    reduced = ReducedDynamics(robot.dynamics, SineVHC(0.49))
    return robot, reduced, load_reference()


def test_rhs_package(benchmark, setup):
    robot, reduced, ref = setup
    xi = ref.launch(4.3)
    p = reduced.parameter_values
    benchmark(lambda: robot.dynamics.f_xi_dot(xi, reduced.f_feedforward(xi, p)))


def test_rhs_reference(benchmark, setup):
    _, _, ref = setup
    xi = ref.launch(4.3)
    benchmark(lambda: ref.rhs(0.0, xi))


def test_rhs_native(benchmark, setup):
    robot, reduced, ref = setup
    xi = ref.launch(4.3)
    p = reduced.parameter_values
    f, pc = FeedForward(reduced).torque_function()
    sim = native_simulator(robot.dynamics, f, reduced)
    n = 10_000
    benchmark.extra_info["calls_per_round"] = n
    benchmark(lambda: sim.rhs_loop(xi, n, pc=pc, pr=p))


@pytest.mark.parametrize("compiled", [False, True], ids=["interpreted", "native"])
def test_open_loop_5s_package(benchmark, setup, compiled):
    robot, reduced, _ = setup
    x0 = on_constraint(reduced, 0.0, 4.3)
    opts = SimulationOptions(duration=5.0, rtol=1e-9, atol=1e-9, compiled=compiled)
    benchmark(lambda: simulate(robot, FeedForward(reduced), x0, opts, reduced=reduced))


def test_open_loop_5s_reference(benchmark, setup):
    _, _, ref = setup
    xi0 = ref.launch(4.3)
    benchmark(lambda: solve_ivp(ref.rhs, (0.0, 5.0), xi0, method="DOP853", rtol=1e-9, atol=1e-9))


def test_stabilized_30s_native(benchmark):
    stab, x0 = _stabilized_setup()
    opts = SimulationOptions(duration=30.0, rtol=1e-9, atol=1e-9, compiled=True)
    benchmark(lambda: simulate(stab.robot, stab.controller, x0, opts, reduced=stab.reduced))
