"""An independent, hand-written NumPy model agrees with the package (benchmarks/reference.py)."""

from __future__ import annotations

import json

import numpy as np
from scipy.integrate import solve_ivp

from butterfly_robot import SineVHC
from butterfly_robot.cli.main import main
from butterfly_robot.perf import load_reference
from butterfly_robot.planning import ReducedDynamics, nominal_orbit


def test_reference_rhs_matches(robot):
    ref = load_reference()
    rd = ReducedDynamics(robot.dynamics, SineVHC(ref.C_VHC))
    rng = np.random.default_rng(4)
    for xi in rng.normal(size=(20, 4)):
        u = float(rd.f_feedforward(xi, rd.parameter_values))
        assert abs(u - ref.feedforward(xi)) <= 1e-7 * max(abs(u), 1e-3)
        pkg = np.asarray(robot.dynamics.f_xi_dot(xi, u)).ravel()
        np.testing.assert_allclose(ref.rhs(0.0, xi), pkg, rtol=1e-6, atol=1e-7 * np.abs(pkg).max())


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


def test_bench_cli_json(capsys):
    assert main(["bench", "--json", "--batch", "2", "--repeats", "1"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["open_loop_5s_ms"]["first_period_agreement_rad"] < 1e-4
    assert data["rhs_us"]["package"] > 0 and data["rhs_us"]["reference"] > 0
    assert data["batch"]["runs"] == 2
