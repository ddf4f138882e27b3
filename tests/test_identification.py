"""Identification: the regressor against the model, and the fit against known truths.

The frame-only experiment is simulated by its own few lines of physics
(``identification/synthetic.py``: ``J_f theta_dd = u - tau_f``), independent of the
package's model; the rolling runs come from the realistic loop with a plant that
differs from the config.
"""

from __future__ import annotations

import math
from pathlib import Path

import casadi as ca
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from butterfly_robot.config import load_config
from butterfly_robot.identification import IdentifySettings, identify
from butterfly_robot.identification.regressor import momentum_regressor, regressor_function
from butterfly_robot.identification.synthetic import (
    SyntheticTruth,
    frame_only_run,
    synthetic_log_set,
)
from butterfly_robot.logs import LogError, RecordedRun
from butterfly_robot.model.robot import Robot

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "examples" / "recommended_defaults.toml"


def _params(robot):
    p = robot.params
    return np.array([p.frame_inertia, p.ball.mass, p.ball.inertia])


def test_regressor_reproduces_the_equations_of_motion():
    robot = Robot()
    d = robot.dynamics
    f_qdd = ca.Function("qdd", [d.sym.xi, d.sym.u], [d.sym.qdd])
    f = regressor_function(robot)
    rng = np.random.default_rng(0)
    for _ in range(5):
        xi = np.array([rng.uniform(-3, 3), rng.uniform(-3, 3), rng.normal(0, 3), rng.normal(0, 5)])
        u = rng.normal(0, 0.02)
        qdd = np.asarray(f_qdd(xi, u)).ravel()
        y, rest = f(xi, qdd)
        rows = np.asarray(y) @ _params(robot)
        # M q_dd + C q_dot + G = (u, 0), linear in p: nothing is left outside Y p.
        scale = abs(u) + 1e-3
        assert abs(rows[0] - u) <= 1e-12 * scale * 1e3
        assert abs(rows[1]) <= 1e-9 * scale
        assert np.all(np.asarray(rest) == 0)


def test_momentum_form_integrates_to_the_impulse():
    """d pi / dt - dL/dq = (u, 0): over 0.2 s of the model, the momentum's change minus
    the integrated force equals the torque's impulse (an independent route to the
    equations: the Lagrangian instead of M, C, G)."""
    robot = Robot()
    d = robot.dynamics
    f_xd = ca.Function("xd", [d.sym.xi, d.sym.u], [d.sym.xi_dot()])
    u = 0.01
    sol = solve_ivp(
        lambda t, x: np.asarray(f_xd(x, u)).ravel(),
        (0, 0.2),
        [0.1, 0.3, 2.0, 4.0],
        rtol=1e-11,
        atol=1e-12,
        dense_output=True,
    )
    ts = np.linspace(0, 0.2, 4001)
    f = momentum_regressor(robot)
    p = _params(robot)
    pi, force = [], []
    for x in sol.sol(ts).T:
        a, b = f(x)
        pi.append(np.asarray(a) @ p)
        force.append(np.asarray(b) @ p)
    lhs = np.array(pi)[-1] - np.array(pi)[0] - np.trapezoid(np.array(force), ts, axis=0)
    assert lhs[0] == pytest.approx(u * 0.2, rel=1e-6)
    assert abs(lhs[1]) <= 1e-6 * u * 0.2


def test_frame_only_run_gives_the_friction_and_inertia():
    truth = (1.9e-3, 2.5e-3, 3.5e-3, 6e-5)
    run = frame_only_run(*truth, dwell=1.0)
    cfg = load_config(CONFIG)
    res = identify(
        [run],
        cfg,
        rows=["frame"],
        free=["frame_inertia", "coulomb_forward", "coulomb_backward", "viscous"],
        settings=IdentifySettings(bootstrap=20),
    )
    e = res.estimates
    assert e["frame_inertia"].value == pytest.approx(truth[0], rel=0.02)
    assert e["coulomb_forward"].value == pytest.approx(truth[1], rel=0.05)
    assert e["coulomb_backward"].value == pytest.approx(truth[2], rel=0.05)
    assert e["viscous"].value == pytest.approx(truth[3], rel=0.3)
    # The ball is not in this run: its parameters stay at the config, as not free.
    assert not e["ball_mass"].free and e["ball_mass"].value == cfg.params.ball.mass


def test_what_the_data_cannot_see_is_not_a_number():
    # One direction only: the backward Coulomb friction is not excited.
    run = frame_only_run(1.9e-3, 2.5e-3, 3.5e-3, 6e-5, speeds=(2.0, 4.0), dwell=1.0)
    cfg = load_config(CONFIG)
    res = identify(
        [run],
        cfg,
        rows=["frame"],
        free=["frame_inertia", "coulomb_forward", "coulomb_backward"],
        settings=IdentifySettings(bootstrap=0),
    )
    back = res.estimates["coulomb_backward"]
    assert back.free and not back.identifiable and back.value is None and back.note
    assert res.estimates["coulomb_forward"].value == pytest.approx(2.5e-3 + 6e-5 * 3, rel=0.1)


@pytest.fixture(scope="module")
def log_set():
    cfg = load_config(CONFIG)
    return cfg, synthetic_log_set(cfg, duration=3.0, frame_only_dwell=0.0, directions=(1.0,))


def test_ball_row_alone_sees_only_the_ratio(log_set):
    cfg, runs = log_set
    res = identify(
        runs[:1],
        cfg,
        rows=["ball"],
        free=["ball_mass", "ball_inertia"],
        settings=IdentifySettings(bootstrap=0, latency_range=(0.008, 0.008, 0.001)),
    )
    for name in ("ball_mass", "ball_inertia"):
        e = res.estimates[name]
        assert not e.identifiable and e.value is None and "ratio" in e.note
    truth = SyntheticTruth().values(cfg)
    r = cfg.params.rolling_radius
    assert res.ball_inertia_ratio == pytest.approx(
        truth["ball_inertia"] / (truth["ball_mass"] * r**2), rel=0.05
    )
    # With the mass fixed, the same row gives the inertia.
    res = identify(
        runs[:1],
        cfg,
        rows=["ball"],
        free=["ball_inertia"],
        settings=IdentifySettings(bootstrap=0, latency_range=(0.008, 0.008, 0.001)),
    )
    assert res.estimates["ball_inertia"].value == pytest.approx(truth["ball_inertia"], rel=0.05)


def test_a_log_with_a_few_camera_frames_is_refused(log_set):
    cfg, runs = log_set
    run = runs[0]
    keep = np.flatnonzero(np.isfinite(run.camera_x))[:5]
    x = np.full(len(run.t), math.nan)
    y = x.copy()
    x[keep], y[keep] = run.camera_x[keep], run.camera_y[keep]
    few = RecordedRun(run.t, run.theta, run.torque, x, y, x.copy(), source="few frames")
    with pytest.raises(LogError, match="few frames: 5 camera frames"):
        identify([few], cfg, settings=IdentifySettings(bootstrap=0))
    with pytest.raises(ValueError, match="unknown parameter 'ball_colour'"):
        identify(runs, cfg, free=["ball_colour"])


@pytest.mark.slow
def test_synthetic_truth_is_identified_within_the_stated_tolerances():
    cfg = load_config(CONFIG)
    truth = SyntheticTruth()
    runs = synthetic_log_set(cfg, truth)
    res = identify(runs, cfg)
    e, t = res.estimates, truth.values(cfg)
    r = cfg.params.rolling_radius
    # The tolerances docs/identification.md states.
    assert e["frame_inertia"].value == pytest.approx(t["frame_inertia"], rel=0.02)
    assert res.ball_inertia_ratio == pytest.approx(
        t["ball_inertia"] / (t["ball_mass"] * r**2), rel=0.05
    )
    assert e["ball_mass"].value == pytest.approx(t["ball_mass"], rel=0.1)
    assert e["coulomb_forward"].value == pytest.approx(t["coulomb_forward"], rel=0.1)
    assert e["coulomb_backward"].value == pytest.approx(t["coulomb_backward"], rel=0.1)
    assert abs(e["camera_latency"].value - t["camera_latency"]) <= 0.002
    # The identified config is one every command accepts.
    ident = res.config(cfg)
    assert ident.params.frame_inertia == e["frame_inertia"].value
    assert ident.loop["coulomb_friction_backward_Nm"] == e["coulomb_backward"].value
