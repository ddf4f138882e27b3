"""pytest-benchmark suite (not collected by the default test run).

pip install pytest-benchmark
python -m pytest benchmarks -q
"""

from __future__ import annotations

import pytest

from butterfly_robot import Robot, SineVHC
from butterfly_robot.perf import load_reference
from butterfly_robot.planning import ReducedDynamics
from butterfly_robot.simulation import FeedForward, SimulationOptions, on_constraint, simulate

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


def test_open_loop_5s_package(benchmark, setup):
    robot, reduced, _ = setup
    x0 = on_constraint(reduced, 0.0, 4.3)
    opts = SimulationOptions(duration=5.0, rtol=1e-9, atol=1e-9)
    benchmark(lambda: simulate(robot, FeedForward(reduced), x0, opts, reduced=reduced))
