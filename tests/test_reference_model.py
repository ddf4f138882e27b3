"""An independent, hand-written NumPy model (butterfly_robot.perf.reference) agrees."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from butterfly_robot import SineVHC
from butterfly_robot.cli.main import main
from butterfly_robot.perf import load_reference
from butterfly_robot.planning import ReducedDynamics, nominal_orbit
from butterfly_robot.simulation import on_constraint


def test_reference_rhs_matches(robot):
    ref = load_reference()
    rd = ReducedDynamics(robot.dynamics, SineVHC(ref.C_VHC))
    rng = np.random.default_rng(4)
    for xi in rng.normal(size=(20, 4)):
        u = float(rd.f_feedforward(xi, rd.parameter_values))
        # Both are exact to rounding (hand-derived derivatives against CasADi's AD): they
        # agree to about 1e-14 relative; 1e-11 leaves room for any machine's rounding.
        assert abs(u - ref.feedforward(xi)) <= 1e-11 * max(abs(u), 1e-3)
        pkg = np.asarray(robot.dynamics.f_xi_dot(xi, u)).ravel()
        np.testing.assert_allclose(ref.rhs(0.0, xi), pkg, rtol=0, atol=1e-11 * np.abs(pkg).max())


def test_reference_follows_the_package_orbit(robot):
    """Feed-forward from the launch: the reference stays on the package's nominal orbit."""
    ref = load_reference()
    orbit = nominal_orbit(ReducedDynamics(robot.dynamics, SineVHC(ref.C_VHC)), 0.0, 4.3)
    sol = solve_ivp(
        ref.rhs,
        (0, orbit.period),
        ref.launch(4.3),
        method="DOP853",
        rtol=1e-9,
        atol=1e-9,
        t_eval=orbit.t,
    )
    varphi = np.array([ref.g(p) for p in sol.y[1]])
    assert np.max(np.abs(varphi - orbit.varphi)) < 1e-5
    assert np.max(np.abs(sol.y[3] - orbit.varphi_dot)) < 1e-4


def test_reference_stabilizing_torque_matches_the_controller():
    """The hand-written transverse feedback (the reference's own model and PFL, the
    controller's phase tables) gives the package's torque near the orbit."""
    from butterfly_robot.perf import _stabilized_setup

    ref = load_reference()
    stab, _ = _stabilized_setup()
    c = stab.controller
    spline = ref.phase_splines(c.phase_grid, c.gain_table, c.speed_squared_table)
    rng = np.random.default_rng(5)
    for varphi in np.linspace(0.0, 2 * np.pi, 13):
        on = on_constraint(stab.reduced, varphi, 4.3)
        xi = stab.robot.dynamics.to_internal(on + rng.normal(scale=[0.02, 0.0, 0.05, 0.05]))
        u_pkg = c.torque_internal(0.0, xi)
        u_ref = ref.stabilizing_torque(xi, c.phase_origin, c.period, spline)
        assert abs(u_ref - u_pkg) <= 1e-5 * max(abs(u_pkg), 1e-3)


@pytest.mark.slow
def test_bench_cli_json(capsys):
    """The whole bench command (about 45 s: it builds and times every route, and the
    second issue's targets with a 200-run realistic study)."""
    argv = [
        "bench",
        "--json",
        "--batch",
        "2",
        "--repeats",
        "1",
        "--skip-reference-stabilized",
        "--exported-steps",
        "0",  # the exported controller's benchmark has its own (slow) test
    ]
    assert main(argv) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["open_loop_5s_ms"]["first_period_agreement_rad"] < 1e-4
    assert data["rhs_us"]["package"] > 0 and data["rhs_us"]["reference"] > 0
    assert data["batch"]["runs"] == 2 and data["batch"]["success_rate"] == 1.0
    # The second issue's targets: each measured, with its limit and whether it is met
    # (not asserted: times are the machine's).
    names = [t["name"] for t in data["targets"]]
    assert "realistic 20 s run, loop only" in names and "plan, warm process" in names
    for t in data["targets"]:
        assert t["measured"] > 0 and t["met"] == (t["measured"] <= t["limit"]), t


def test_the_reference_ships_with_the_package():
    """`bench` needs the reference: it is part of the package, not of the repository."""
    from pathlib import Path

    import butterfly_robot

    ref = Path(load_reference().__file__).resolve()
    assert ref.is_relative_to(Path(butterfly_robot.__file__).resolve().parent)
