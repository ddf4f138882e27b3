"""The realistic loop compiled end to end against the same loop stepped in Python, on
the settings whose code paths differ: camera at the control rate and without latency,
a slow camera with a long latency, no limits, the observer without its disturbance
state, an exact camera, a coarse encoder, no contact check."""

from __future__ import annotations

import numpy as np
import pytest

from butterfly_robot import RobotConfig
from butterfly_robot.compiled import compiler
from butterfly_robot.control import stabilizer_from_config
from butterfly_robot.loop import loop_options
from butterfly_robot.simulation import on_constraint
from butterfly_robot.simulation.closed_loop import _simulate_closed_loop

pytestmark = pytest.mark.skipif(compiler() is None, reason="needs a C compiler")


@pytest.fixture(scope="module")
def setup():
    stab = stabilizer_from_config(RobotConfig())
    x0 = on_constraint(stab.reduced, 0.0, 4.3)
    x0[0] += 0.01
    return stab, x0


@pytest.mark.parametrize(
    "kw",
    [
        {"camera_rate": 1000.0, "camera_latency": 0.0},
        {"camera_rate": 60.0, "camera_latency": 0.03},
        {"torque_limit": None, "mu": None},
        {"disturbance_sigma": 0.0},
        {"camera_noise": 0.0},
        {"encoder_counts": 1024, "seed": 7, "sample_dt": 0.001},
        {"camera_rate": 333.0, "camera_latency": 0.0125, "check_contact": False},
    ],
)
def test_compiled_loop_equals_the_python_loop(setup, kw):
    stab, x0 = setup
    opts = loop_options(None, realistic=True, duration=0.6, compiled=True, **kw)
    native, ticks = (
        _simulate_closed_loop(stab.robot, stab.controller, x0, opts, None, native=n)
        for n in (True, False)
    )
    assert (native.status, native.message) == (ticks.status, ticks.message)
    assert native.metadata["control_ticks"] == ticks.metadata["control_ticks"] == 600
    np.testing.assert_array_equal(native.states, ticks.states)
    np.testing.assert_array_equal(native.u, ticks.u)
    np.testing.assert_array_equal(native.normal_force, ticks.normal_force)
