"""The native simulator: the same run as SciPy's DOP853, events located on the physics,
failures surfaced, libraries cached."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from butterfly_robot import RobotConfig
from butterfly_robot.compiled import compiler
from butterfly_robot.control import stabilizer_from_config
from butterfly_robot.simulation import (
    FeedForward,
    SimulationOptions,
    ZeroTorque,
    on_constraint,
    simulate,
)
from butterfly_robot.simulation._native import native_simulator
from butterfly_robot.studies.robustness import RobustnessSpec, run_robustness

pytestmark = pytest.mark.skipif(compiler() is None, reason="no C compiler")

RTOL = 1e-9


@pytest.fixture(scope="module")
def stab():
    return stabilizer_from_config(RobotConfig())


def _pair(robot, controller, x0, reduced, **kw):
    return [
        simulate(
            robot,
            controller,
            x0,
            SimulationOptions(rtol=RTOL, atol=RTOL, compiled=c, **kw),
            reduced=reduced,
        )
        for c in (False, True)
    ]


def test_compiled_series_equal_the_virtual_machine(robot, stab):
    """Torque, forces, energy and VHC error from the library equal CasADi's to 1e-12."""
    f, pc = stab.controller.torque_function()
    rd = stab.reduced
    sim = native_simulator(robot.dynamics, f, rd)
    rng = np.random.default_rng(8)
    xi = rng.normal(scale=[0.3, 1.0, 1.0, 4.0], size=(40, 4))
    got = sim.series(xi, pc=pc, pr=rd.parameter_values)
    u = np.array([stab.controller.torque_internal(0.0, x) for x in xi])
    forces = robot.dynamics.f_forces(xi.T, u.reshape(1, -1))
    fn, fs, energy, varphi = (np.asarray(o).ravel() for o in forces)
    want = {
        "u": u,
        "normal_force": fn,
        "friction_force": fs,
        "energy": energy,
        "varphi": varphi,
        "vhc_error": np.asarray(rd.f_vhc_error(xi.T, rd.parameter_values)).ravel(),
    }
    for key, value in want.items():
        np.testing.assert_allclose(got[key], value, rtol=1e-12, atol=1e-15, err_msg=key)
    xi_dot = np.asarray(robot.dynamics.f_xi_dot(xi[0], u[0])).ravel()
    np.testing.assert_allclose(
        sim.rhs_loop(xi[0], 3, pc=pc, pr=rd.parameter_values), xi_dot, rtol=1e-12
    )


def test_native_takes_scipys_steps(robot, reduced):
    """Same tableau, controller and events: the same steps, to rounding (the open loop
    is unstable at about 6 1/s, so compare over the first second)."""
    x0 = on_constraint(reduced, 0.0, 4.3)
    scipy_run, native = _pair(robot, FeedForward(reduced), x0, reduced, duration=1.0)
    assert native.rhs_evaluations == scipy_run.rhs_evaluations
    err = np.max(np.abs(native.states - scipy_run.states))
    assert err < 1e-2 * RTOL, f"{err / RTOL:.3g} tolerances apart"
    for key in ("u", "normal_force", "friction_force", "energy", "vhc_error", "iom_error"):
        np.testing.assert_allclose(
            getattr(native, key), getattr(scipy_run, key), rtol=0, atol=1e-2 * RTOL
        )


def test_terminal_events_sit_on_the_physics(robot, reduced):
    """At each located event its own condition holds to the root finder's precision,
    and SciPy locates the same event."""
    x0 = on_constraint(reduced, 0.0, 4.3)
    cases = [
        ({"mu": 0.6}, "slipped", lambda r: 0.6 * r.normal_force[-1] - abs(r.friction_force[-1])),
        ({}, "contact_lost", lambda r: r.normal_force[-1]),
        ({"torque_limit": 0.04}, "torque_limit", lambda r: 0.04 - abs(r.u[-1])),
    ]
    natives = {}
    for kw, kind, g in cases:
        scipy_run, native = natives[kind] = _pair(
            robot, FeedForward(reduced), x0, reduced, duration=6.0, **kw
        )
        assert native.status == scipy_run.status == kind
        assert abs(g(native)) < 1e-9
        # After the unstable growth of about 4 s, rounding shows at the 1e-6 level.
        assert native.t_end == pytest.approx(scipy_run.t_end, abs=1e-5)
        assert [e.kind for e in native.events] == [e.kind for e in scipy_run.events]
        assert native.events[-1].kind == kind
    # The non-terminal flag: |theta - Theta| crosses 0.1 rad between two samples.
    native = natives["contact_lost"][1]
    flag = next(e for e in native.events if e.kind == "vhc_error_0p1_rad")
    i = np.searchsorted(native.t, flag.t)
    assert abs(native.vhc_error[i - 1]) < 0.1 <= abs(native.vhc_error[i])


def test_stabilized_run_matches_scipy(robot, stab):
    x0 = on_constraint(stab.reduced, 0.0, 4.3)
    x0[0] += 0.02
    scipy_run, native = _pair(robot, stab.controller, x0, stab.reduced, duration=10.0)
    assert native.status == scipy_run.status == "completed"
    assert np.max(np.abs(native.states - scipy_run.states)) < 1e3 * RTOL
    assert abs(native.vhc_error[-1]) < 1e-6 < abs(native.vhc_error[0])


class _Exploding:
    """u = inf: the state becomes non-finite on the first step."""

    name = "exploding"

    def __call__(self, t, x):
        return float("inf")

    def torque_function(self):
        xi, p = ca.SX.sym("xi", 4), ca.SX.sym("p", 0)
        return ca.Function("u_inf", [xi, p], [ca.SX(np.inf) * (1 + xi[0] ** 2)]), np.zeros(0)


def test_non_finite_state_ends_the_run_as_failed(robot, reduced):
    x0 = on_constraint(reduced, 0.0, 4.3)
    res = simulate(
        robot, _Exploding(), x0, SimulationOptions(duration=1.0, compiled=True, check_contact=False)
    )
    assert res.status == "failed"
    assert "non-finite" in res.message
    np.testing.assert_array_equal(res.states[0], x0)


def test_progress_can_abort_and_free_rolling_conserves_energy(robot):
    """The progress callback runs from C and can stop the run; with u = 0 energy stays."""
    f, p = ZeroTorque().torque_function()
    sim = native_simulator(robot.dynamics, f, None)
    xi0 = robot.dynamics.to_internal(np.array([0.0, 0.0, 0.0, 8.0]))
    seen = []
    out = sim.integrate(
        xi0, 100.0, [0.0], pc=p, rtol=1e-12, atol=1e-12, progress=lambda t: seen.append(t) or True
    )
    assert out.status == -3 and len(seen) == 1 and 0 < out.t_end < 100.0
    full = sim.integrate(xi0, 5.0, np.linspace(0, 5, 51), pc=p, rtol=1e-12, atol=1e-12)
    energy = sim.series(full.xi, pc=p)["energy"]
    assert full.status == 0 and np.ptp(energy) < 1e-9 * abs(energy).max()


def test_native_library_reloads_without_a_compiler(robot, reduced, tmp_path, monkeypatch):
    monkeypatch.setenv("BUTTERFLY_ROBOT_CACHE", str(tmp_path / "cache"))
    monkeypatch.setattr("butterfly_robot.simulation._native._MEMO._items", [])
    f, _ = FeedForward(reduced).torque_function()
    first = native_simulator(robot.dynamics, f, reduced)
    monkeypatch.setattr("butterfly_robot.simulation._native._MEMO._items", [])
    monkeypatch.setattr("butterfly_robot.compiled.compiler", lambda: None)
    again = native_simulator(robot.dynamics, f, reduced)
    assert again is not first and again.path == first.path


def test_continuous_batch_converges_and_refuses_mismatch():
    spec = RobustnessSpec(runs=12, seed=3, duration=20.0, mismatch=0.0, loop="continuous")
    res = run_robustness(RobotConfig(), spec)
    assert res.success_rate == 1.0
    assert max(abs(r.transverse_error_final[0]) for r in res.runs) < 1e-6
    assert len({r.theta_error for r in res.runs}) == 12
    with pytest.raises(ValueError, match="mismatch"):
        RobustnessSpec(loop="continuous", mismatch=0.05)
