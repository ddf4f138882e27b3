"""Sampled-data transverse design: the torque held for one control tick."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg as sla

from butterfly_robot import RobotConfig
from butterfly_robot.control import (
    design_stabilization,
    solve_periodic_dare,
    stabilizer_from_config,
)
from butterfly_robot.control.return_map import return_map_jacobian


@pytest.fixture(scope="module")
def stab():
    return stabilizer_from_config(RobotConfig())


def test_periodic_dare_of_a_constant_system_is_the_algebraic_solution() -> None:
    """A constant system repeated N times: the periodic solution is SciPy's DARE."""
    a = np.array([[1.0, 0.01, 0.0], [0.02, 0.99, 0.01], [0.0, 0.03, 1.01]])
    b = np.array([0.0, 0.1, 0.05])
    q = np.diag([2.0, 1.0, 0.5])
    r = 0.3
    p, k, _, _ = solve_periodic_dare(np.repeat(a[None], 20, 0), np.repeat(b[None], 20, 0), q, r)
    p_ref = sla.solve_discrete_are(a, b[:, None], q, np.array([[r]]))
    k_ref = (b @ p_ref @ a) / (r + b @ p_ref @ b)
    scale = np.max(np.abs(p_ref))
    assert np.max(np.abs(p - p_ref)) < 1e-7 * scale
    assert np.max(np.abs(k - k_ref)) < 1e-7 * np.max(np.abs(k_ref))


def test_sampled_multipliers_tend_to_the_continuous_ones(stab) -> None:
    """The held torque is an O(h) perturbation: 4x the rate, about 4x closer."""
    design = stab.design
    mu_c = np.sort(np.abs(design.floquet))
    err = [
        np.max(np.abs(np.sort(np.abs(design.sampled_multipliers(rate))) - mu_c))
        for rate in (500.0, 2000.0)
    ]
    assert err[1] < err[0] / 2.5
    assert err[1] < 2.5e-2 * mu_c.max()  # 3 % at 1 kHz, first order in h


@pytest.mark.slow
def test_sampled_design_is_stable_and_tends_to_the_continuous_gains(stab) -> None:
    lin = stab.design.linearization
    k_c = stab.design.riccati.gain(lin.period * np.linspace(0, 1, 50))[:, 0, :]
    diffs = []
    for rate in (200.0, 800.0):
        d = design_stabilization(stab.reduced, 0.0, lin.varphi_dot0, control_rate=rate)
        assert d.stable and d.control_rate == rate
        k_d = d.riccati.gain(lin.period * np.linspace(0, 1, 50))[:, 0, :]
        diffs.append(np.max(np.abs(k_d - k_c) / np.max(np.abs(k_c), axis=0)))
    assert diffs[1] < diffs[0] / 2.5  # first order in h


def test_sampled_multipliers_match_a_finite_difference_return_map(stab) -> None:
    """The tick maps against the nonlinear model, independently of the linearization.

    The sampled nonlinear loop at 1 kHz: the feedback torque is computed at the ticks
    and held; the nominal feed-forward ``u*(varphi)`` is delivered continuously, so
    that the orbit is an exact solution of the loop (the held feed-forward is a
    forcing, left out of the linear map; see ``control/sampled.py``). The return map
    to the section ``varphi = varphi_0 + P`` by central differences: its eigenvalues
    are the sampled-data multipliers of the same gains.
    """
    design = stab.design
    jac = return_map_jacobian(stab.controller, 1000.0, feedforward="continuous")
    mu_fd = np.sort_complex(np.linalg.eigvals(jac))
    mu = np.sort_complex(design.sampled_multipliers(1000.0))
    assert np.max(np.abs(mu_fd - mu) / np.abs(mu)) < 1e-3


def test_offset_free_observer_removes_the_standing_error() -> None:
    """Axle friction and a wrong frame inertia and ball mass act in the torque channel:
    estimating them as a disturbance torque removes the standing error they leave
    under proportional feedback (same plant, same seed, camera without noise so that
    the standing error, not the noise, is what the final value shows)."""
    from pathlib import Path

    from butterfly_robot import load_config
    from butterfly_robot.loop import LoopOptions, Mismatch
    from butterfly_robot.simulation import on_constraint
    from butterfly_robot.simulation.closed_loop import simulate_closed_loop

    cfg = load_config(Path(__file__).parents[1] / "examples" / "robust_orbit.toml")
    st = stabilizer_from_config(cfg, control_rate=1000.0)
    x0 = on_constraint(st.reduced, cfg.launch.varphi, cfg.launch.varphi_dot)
    final = {}
    for sigma in (None, 0.05):
        opts = LoopOptions.realistic(
            duration=6.0,
            camera_noise=0.0,
            mismatch=Mismatch(0.05, 0.05, 0.0),
            coulomb=2e-3,
            disturbance_sigma=sigma,
            seed=3,
        )
        run = simulate_closed_loop(st.robot, st.controller, x0, opts)
        assert run.status == "completed"
        final[sigma] = abs(run.metadata["transverse_error_final"][2])
    assert final[0.05] * 10 <= final[None]


def test_offset_free_needs_the_observer() -> None:
    from butterfly_robot.loop import LoopOptions

    with pytest.raises(ValueError, match="needs the observer"):
        LoopOptions(disturbance_sigma=0.05)
    assert LoopOptions(disturbance_sigma=0.0).disturbance_sigma is None


def test_stabilize_reports_the_sampled_design(capsys) -> None:
    import json

    from butterfly_robot.cli.main import main

    assert main(["stabilize", "--control-rate", "1000", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["design"].startswith("sampled") and out["control_rate_hz"] == 1000.0
    assert out["stable"] and out["floquet_abs_max"] < 1
