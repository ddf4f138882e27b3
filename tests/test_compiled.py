"""Compiled model functions: same numbers as CasADi's virtual machine, cached on disk."""

from __future__ import annotations

import numpy as np
import pytest

from butterfly_robot import RobotConfig, SineVHC
from butterfly_robot.compiled import cache_dir, compile_function, compiler
from butterfly_robot.control import stabilizer_from_config
from butterfly_robot.planning import ReducedDynamics
from butterfly_robot.simulation import FeedForward, SimulationOptions, on_constraint, simulate
from butterfly_robot.simulation.controllers import compiled_torque

pytestmark = pytest.mark.skipif(compiler() is None, reason="no C compiler")


@pytest.fixture(autouse=True)
def private_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("BUTTERFLY_ROBOT_CACHE", str(tmp_path / "cache"))
    monkeypatch.setattr("butterfly_robot.compiled._MEMO", {})
    monkeypatch.setattr("butterfly_robot.simulation._native._MEMO._items", [])
    monkeypatch.setattr("butterfly_robot.simulation._realistic_native._MEMO._items", [])


def test_compiled_functions_equal_the_virtual_machine(robot):
    rd = ReducedDynamics(robot.dynamics, SineVHC(0.49))
    rng = np.random.default_rng(2)
    f_rhs = compile_function(robot.dynamics.f_xi_dot)
    f_ff = compile_function(rd.f_feedforward)
    f_out = compile_function(robot.dynamics.f_outputs)
    for xi in rng.normal(size=(50, 4)):
        u = float(rng.normal(scale=0.05))
        np.testing.assert_allclose(
            f_rhs(xi, u)[0],
            np.asarray(robot.dynamics.f_xi_dot(xi, u)).ravel(),
            rtol=1e-12,
            atol=1e-14,
        )
        ref = float(rd.f_feedforward(xi, rd.parameter_values))
        assert f_ff(xi, rd.parameter_values)[0][0] == pytest.approx(ref, rel=1e-12, abs=1e-16)
        outs = f_out(xi, u)
        for got, want in zip(outs, robot.dynamics.f_outputs(xi, u), strict=True):
            np.testing.assert_allclose(
                got, np.asarray(want).ravel(order="F"), rtol=1e-12, atol=1e-15
            )


def test_first_output_function_equals_the_full_call(robot):
    """The integrators' lean caller gives the full call's first output to the bit, for
    a vector and a scalar input, and keeps nothing of one call's inputs for the next."""
    from butterfly_robot.compiled import first_output_function

    fn = robot.dynamics.f_xi_dot
    f = compile_function(fn)
    lean = first_output_function(fn)
    rng = np.random.default_rng(5)
    states = rng.normal(size=(3, 4))
    for xi, u in zip(states, (0.01, -0.03, 0.0), strict=True):
        np.testing.assert_array_equal(lean(xi, u), f(xi, u)[0])
    out = lean(states[0], 0.01)
    lean(states[1], -0.03)
    np.testing.assert_array_equal(out, f(states[0], 0.01)[0])  # a copy, not the buffer


def test_compiled_model_under_scipy_equals_interpreted(robot):
    """With another SciPy method than DOP853, SciPy integrates the compiled model and
    the compiled torque: the same steps and numbers as the interpreted run."""
    rd = ReducedDynamics(robot.dynamics, SineVHC(0.49))
    x0 = on_constraint(rd, 0.0, 4.3)
    runs = [
        simulate(
            robot,
            FeedForward(rd),
            x0,
            SimulationOptions(duration=2.0, method="RK45", compiled=c),
            reduced=rd,
        )
        for c in (False, True)
    ]
    assert runs[1].metadata["solver"]["route"] == "scipy RK45 (compiled model)"
    np.testing.assert_allclose(runs[1].states, runs[0].states, rtol=1e-12, atol=1e-12)
    assert runs[1].rhs_evaluations == runs[0].rhs_evaluations


def test_compiled_stabilizing_controller(robot):
    stab = stabilizer_from_config(RobotConfig())
    x0 = on_constraint(stab.reduced, 0.0, 4.3)
    x0[0] += 0.03
    fast = compiled_torque(stab.controller)
    xi = robot.dynamics.to_internal(x0)
    assert fast(0.0, xi) == pytest.approx(stab.controller.torque_internal(0.0, xi), rel=1e-12)


def test_second_process_loads_from_the_cache(robot, monkeypatch):
    first = compile_function(robot.dynamics.f_xi_dot)
    files = sorted(cache_dir().glob("*.so"))
    assert files and first.path in files
    # With no compiler at all, the cached library still loads.
    monkeypatch.setattr("butterfly_robot.compiled.compiler", lambda: None)
    again = compile_function(robot.dynamics.f_xi_dot)
    assert again.path == first.path
    assert not list(cache_dir().glob(".*.part"))


def test_realistic_loop_compiled_end_to_end_is_bit_identical():
    """The loop compiled end to end (driver, plant, observer and controller in one
    library) gives the Python loop's numbers exactly, whether Python evaluates CasADi's
    virtual machine or compiled functions tick by tick: with and without a mismatched
    plant, with asymmetric friction and the measurements recorded, and on a run that
    ends in a slip. One library serves every plant."""
    from butterfly_robot.loop import Mismatch, loop_options
    from butterfly_robot.simulation.closed_loop import _simulate_closed_loop

    stab = stabilizer_from_config(RobotConfig())
    x0 = on_constraint(stab.reduced, 0.0, 4.3)
    x0[0] += 0.01
    cases = [
        {"mismatch": Mismatch()},
        {"mismatch": Mismatch(0.02, -0.02, 0.01), "coulomb_backward": 5e-3},
        {"mismatch": Mismatch(-0.03, 0.01, -0.02), "mu": 0.02, "record_measurements": True},
    ]
    for kw in cases:
        runs = [
            _simulate_closed_loop(
                stab.robot,
                stab.controller,
                x0,
                loop_options(None, realistic=True, duration=0.5, compiled=c, **kw),
                None,
                native=native,
            )
            for c, native in ((False, False), (True, False), (True, True))
        ]
        for other in runs[1:]:
            assert (other.status, other.message) == (runs[0].status, runs[0].message)
            assert other.events == runs[0].events
            for key in ("states", "u", "normal_force", "friction_force", "energy", "iom_error"):
                np.testing.assert_array_equal(getattr(other, key), getattr(runs[0], key))
            for key in ("rolled_one_way", "control_ticks", "transverse_error_final"):
                assert other.metadata[key] == runs[0].metadata[key]
            if kw.get("record_measurements"):
                a, b = other.measurements, runs[0].measurements
                for key in ("t", "theta", "torque", "camera_x", "camera_t_capture"):
                    np.testing.assert_array_equal(getattr(a, key), getattr(b, key))
    assert runs[0].status == "slipped"  # the last case ends early, as it should
    assert len(list(cache_dir().glob("bfr_realistic_loop_*.so"))) == 1


def test_transverse_errors_of_many_states_compiled_equal_the_virtual_machine(monkeypatch):
    """A run's samples go through a compiled map of the transverse coordinates (a column
    of 4 in, a column of 3 out, padded chunks); the numbers are the virtual machine's to
    the bit, for several chunks and for the smallest mapped size."""
    from butterfly_robot.compiled import POINT_MAP_MIN

    stab = stabilizer_from_config(RobotConfig())
    rng = np.random.default_rng(5)
    ctl = stab.controller
    for n in (1300, POINT_MAP_MIN):
        xi = np.column_stack(
            [
                rng.uniform(-0.3, 0.3, n),
                rng.uniform(-10.0, 10.0, n),
                rng.uniform(-1.0, 1.0, n),
                rng.uniform(2.0, 6.0, n),
            ]
        )
        got = ctl.transverse_internal(xi)
        monkeypatch.setattr("butterfly_robot.control.controller.point_map", lambda fn: None)
        want = ctl.transverse_internal(xi)
        monkeypatch.undo()
        assert got.shape == want.shape == (n, 3)
        np.testing.assert_array_equal(got, want)
        # One state: the virtual machine, the same numbers.
        np.testing.assert_array_equal(ctl.transverse_internal(xi[7]), want[7])
