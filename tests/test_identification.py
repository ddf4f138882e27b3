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

from butterfly_robot.cli.main import main
from butterfly_robot.config import load_config
from butterfly_robot.identification import IdentifySettings, identify
from butterfly_robot.identification.fit import REL_SE_BOUND
from butterfly_robot.identification.regressor import momentum_regressor, regressor_function
from butterfly_robot.identification.synthetic import (
    SyntheticTruth,
    frame_only_run,
    synthetic_log_set,
)
from butterfly_robot.logs import LogError, RecordedRun, read_log, write_kv_log
from butterfly_robot.model.robot import Robot

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "examples" / "recommended_defaults.toml"
SECOND = ROOT / "examples" / "second_robot.toml"
REAL = ROOT / "tests" / "data" / "robot_logs"
FRAME_FREE = ["frame_inertia", "coulomb_forward", "coulomb_backward", "viscous"]
QUICK = IdentifySettings(bootstrap=20)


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
    res = identify([run], cfg, rows=["frame"], free=FRAME_FREE, settings=QUICK)
    e = res.estimates
    assert all(e[n].identified for n in FRAME_FREE)
    assert e["frame_inertia"].value == pytest.approx(truth[0], rel=0.02)
    assert e["coulomb_forward"].value == pytest.approx(truth[1], rel=0.05)
    assert e["coulomb_backward"].value == pytest.approx(truth[2], rel=0.05)
    assert e["viscous"].value == pytest.approx(truth[3], rel=0.3)
    # The ball is not in this run: its parameters stay at the config, as not free.
    assert not e["ball_mass"].free and e["ball_mass"].value == cfg.params.ball.mass
    assert res.logs[0]["kind"] == "frame-only"


@pytest.mark.parametrize(
    ("speeds", "seen"),
    [
        ((1.0, 2.0, 4.0, 6.0), {"coulomb_forward"}),
        ((-1.0, -2.0, -4.0, -6.0), {"coulomb_backward"}),
        ((1.0, -2.0, 4.0, -6.0, 2.0, -1.0), {"coulomb_forward", "coulomb_backward"}),
    ],
    ids=["forward-only", "backward-only", "mixed"],
)
def test_frame_only_directions_give_their_own_coulomb_friction(speeds, seen):
    """Mirror cases: a run that turns one way sees that way's Coulomb friction only, and
    the same value whichever way it is; a mixed run sees both (2.0 and 3.4 mN m, the
    second robot's asymmetry)."""
    truth = {"coulomb_forward": 2.0e-3, "coulomb_backward": 3.4e-3}
    run = frame_only_run(
        1.0e-3,
        truth["coulomb_forward"],
        truth["coulomb_backward"],
        6.6e-5,
        speeds=speeds,
        dwell=1.0,
    )
    res = identify([run], load_config(SECOND), rows=["frame"], free=FRAME_FREE, settings=QUICK)
    for name in ("coulomb_forward", "coulomb_backward"):
        e = res.estimates[name]
        if name in seen:
            assert e.identified, e.reason
            assert e.value == pytest.approx(truth[name], rel=0.05)
        else:
            assert not e.identified and e.estimate is None and e.reason
            assert e.value == e.config_value
    assert res.estimates["viscous"].value == pytest.approx(6.6e-5, rel=0.3)


def test_negative_viscous_friction_is_not_identified():
    """An axle with negative viscous friction (the plant simulated so) is reported with
    its number but not as identified, and the export keeps the config's value; the
    setting that accepts it does."""
    run = frame_only_run(1.0e-3, 2.0e-3, 3.0e-3, -4e-5, dwell=1.0)
    cfg = load_config(SECOND)
    res = identify([run], cfg, rows=["frame"], free=FRAME_FREE, settings=QUICK)
    v = res.estimates["viscous"]
    assert v.estimate == pytest.approx(-4e-5, rel=0.3)
    assert not v.identified and "not physical" in v.reason
    assert v.value == v.config_value
    assert res.config(cfg).loop.get("viscous_friction_Nms", 0.0) == cfg.loop.get(
        "viscous_friction_Nms", 0.0
    )
    res = identify(
        [run],
        cfg,
        rows=["frame"],
        free=FRAME_FREE,
        settings=IdentifySettings(bootstrap=20, allow_negative_viscous=True),
    )
    assert res.estimates["viscous"].identified
    # The realistic loop takes no negative viscous friction: the export says so.
    with pytest.raises(ValueError, match=r"viscous friction is .* negative"):
        res.config(cfg)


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
    assert back.free and not back.identified and back.estimate is None and back.reason
    assert res.estimates["coulomb_forward"].estimate == pytest.approx(2.5e-3 + 6e-5 * 3, rel=0.1)
    # Without the bootstrap the linearized error alone decides.
    assert res.estimates["coulomb_forward"].identified


def test_x_y_zero_is_no_ball_seen(tmp_path):
    """A loop that prints x = y = 0 when it sees no ball: a frame-only run."""
    run = frame_only_run(1.0e-3, 2.0e-3, 3.4e-3, 6.6e-5, dwell=1.0)
    zero = np.zeros(len(run.t))
    path = write_kv_log(
        RecordedRun(run.t, run.theta, run.torque, zero, zero.copy(), run.camera_t_capture),
        tmp_path / "frame_only.log",
    )
    res = identify([read_log(path)], load_config(SECOND), free=FRAME_FREE, settings=QUICK)
    assert res.logs[0]["kind"] == "frame-only"
    assert res.estimates["coulomb_backward"].value == pytest.approx(3.4e-3, rel=0.05)


@pytest.mark.parametrize("n", [3, 100])
def test_a_log_too_short_is_named_with_the_minimum(n, tmp_path):
    t = np.arange(n) * 1e-3
    nan = np.full(n, math.nan)
    short = RecordedRun(t, 0.5 * t, np.full(n, 2e-3), nan, nan.copy(), nan.copy(), source="s.log")
    cfg = load_config(SECOND)
    with pytest.raises(LogError, match=rf"s.log: {n} samples .* needs at least \d+ samples"):
        identify([short], cfg, settings=QUICK)
    # Through the CLI: one plain line, exit 2 (bad input).
    path = write_kv_log(short, tmp_path / "short.log")
    assert main(["identify", "--config", str(SECOND), "--log", str(path)]) == 2


def test_a_log_that_never_moves_is_named():
    """Long enough, but the frame never turns and no ball is seen: no interval is usable,
    and the message says why instead of a least-squares error."""
    n = 3000
    t = np.arange(n) * 1e-3
    nan = np.full(n, math.nan)
    still = RecordedRun(t, np.zeros(n), np.zeros(n), nan, nan.copy(), nan.copy(), source="still")
    with pytest.raises(LogError, match=r"no interval of the logs is usable.*slower than 0\.1"):
        identify([still], load_config(SECOND), settings=QUICK)


@pytest.fixture(scope="module")
def log_set():
    cfg = load_config(CONFIG)
    return cfg, synthetic_log_set(cfg, duration=3.0, frame_only_dwell=0.0, directions=(1.0,))


def test_ball_row_alone_sees_only_the_ratio(log_set):
    """The ball row is homogeneous in (m, J_b): alone it gives the ratio, never a mass
    (and never m -> 0); J_b is the ratio times the config's mass, and says so."""
    cfg, runs = log_set
    fixed_lat = IdentifySettings(bootstrap=20, latency_range=(0.008, 0.008, 0.001))
    res = identify(
        runs[:1], cfg, rows=["ball"], free=["ball_mass", "ball_inertia"], settings=fixed_lat
    )
    m = res.estimates["ball_mass"]
    assert not m.identified and m.estimate is None and "ratio" in m.reason
    assert m.value == cfg.params.ball.mass
    truth = SyntheticTruth().values(cfg)
    r = cfg.params.rolling_radius
    k_true = truth["ball_inertia"] / (truth["ball_mass"] * r**2)
    assert res.ratio is not None and res.ratio.identified
    assert res.ratio.estimate == pytest.approx(k_true, rel=0.05)
    jb = res.estimates["ball_inertia"]
    assert jb.identified and "config's ball mass" in jb.note
    assert jb.value == pytest.approx(res.ratio.estimate * cfg.params.ball.mass * r**2, rel=1e-12)
    assert "config" in res.scale


def test_a_useless_frame_row_never_gives_a_small_mass(log_set):
    """Ball row dominated: the torque replaced by noise ten times its size leaves the
    frame row nothing to fix the scale with; the mass is then not identified (kept at the
    config), never pulled towards 0 by the ball row."""
    cfg, runs = log_set
    run = runs[0]
    rng = np.random.default_rng(3)
    noisy = RecordedRun(
        run.t,
        run.theta,
        rng.normal(0.0, 10 * np.std(run.torque), len(run.t)),
        run.camera_x,
        run.camera_y,
        run.camera_t_capture,
        source="noisy torque",
    )
    res = identify(
        [noisy], cfg, settings=IdentifySettings(bootstrap=20, latency_range=(0.008, 0.008, 0.001))
    )
    m = res.estimates["ball_mass"]
    assert not m.identified
    assert m.value == cfg.params.ball.mass
    for name, e in res.estimates.items():
        if e.identified and e.free and name != "camera_latency":
            assert e.rel_stderr is not None and e.rel_stderr < REL_SE_BOUND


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


def test_real_frame_only_runs_give_the_published_friction(capsys):
    """The second robot's real frame-only runs (ball out, x = y = 0, six constant
    speeds): the published fit u = 2.58e-3 sign(theta_dot) + 6.6e-5 theta_dot N m is
    symmetric; the mean of the two Coulomb values within 10 % of it, the viscous within
    20 %, and the asymmetry of DESIGN.md (about 2.0 one way, 3.3-3.7 the other)."""
    import json

    logs = sorted(REAL.glob("frame_only_v_ref_*.txt.xz"))
    assert len(logs) == 6
    argv = [
        "identify",
        "--config",
        str(SECOND),
        "--free",
        ",".join(FRAME_FREE),
        "--bootstrap",
        "20",
        "--json",
    ]
    for p in logs:
        argv += ["--log", str(p)]
    assert main(argv) == 0
    out = json.loads(capsys.readouterr().out)
    e = out["estimates"]
    fwd, bwd = e["coulomb_forward"], e["coulomb_backward"]
    assert fwd["identified"] and bwd["identified"] and e["viscous"]["identified"]
    assert 0.5 * (fwd["value"] + bwd["value"]) == pytest.approx(2.58e-3, rel=0.10)
    assert e["viscous"]["value"] == pytest.approx(6.6e-5, rel=0.20)
    assert 1.7e-3 < fwd["value"] < 2.3e-3
    assert 3.0e-3 < bwd["value"] < 3.8e-3
    assert all(log["kind"] == "frame-only" for log in out["logs"])


def _slow_second_robot():
    """The second robot rolling slowly: the default VHC (c = 0.49) launched at 3.7 rad/s
    rolls at about 1.6 rad/s on average (0.69 to 3.7 rad/s over a revolution), with the
    frame slower than 0.1 rad/s near varphi = 0 and pi: the regime of its real run."""
    from dataclasses import replace

    cfg = load_config(SECOND)
    return replace(cfg, launch=replace(cfg.launch, varphi_dot=3.7))


@pytest.mark.slow
@pytest.mark.parametrize(
    "truth",
    [
        SyntheticTruth(
            ball_mass=0.1,
            frame_inertia=0.05,
            ball_inertia=-0.05,
            coulomb_forward=2.0e-3,
            coulomb_backward=3.4e-3,
            viscous=6.6e-5,
        ),
        SyntheticTruth(
            ball_mass=-0.1,
            frame_inertia=0.03,
            ball_inertia=0.0,
            coulomb_forward=2.0e-3,
            coulomb_backward=3.4e-3,
            viscous=6.6e-5,
        ),
    ],
    ids=["heavier ball", "lighter ball"],
)
def test_slow_rolling_never_reports_a_wrong_mass_as_identified(truth):
    cfg = _slow_second_robot()
    runs = synthetic_log_set(cfg, truth, duration=30.0, frame_only_dwell=0.0, directions=(1.0,))
    assert runs[0].t[-1] > 29.0  # the loop holds the run to its end
    res = identify(runs, cfg, settings=IdentifySettings(bootstrap=100))
    t = truth.values(cfg)
    assert res.logs[0]["samples_dropped"]["slow_frame"] > 0  # the regime of the test
    for name in ("ball_mass", "frame_inertia", "ball_inertia"):
        e = res.estimates[name]
        if e.identified:
            lo, hi = e.interval
            assert lo <= t[name] <= hi, (name, e)
    # The ratio from the ball rows, the slow parts included.
    r = cfg.params.rolling_radius
    assert res.ratio.identified
    assert res.ratio.estimate == pytest.approx(
        t["ball_inertia"] / (t["ball_mass"] * r**2), rel=0.03
    )


@pytest.mark.slow
def test_synthetic_truth_is_identified_within_the_stated_tolerances():
    cfg = load_config(CONFIG)
    truth = SyntheticTruth()
    runs = synthetic_log_set(cfg, truth)
    res = identify(runs, cfg)
    e, t = res.estimates, truth.values(cfg)
    r = cfg.params.rolling_radius
    assert all(e[n].identified for n in e), {n: e[n].reason for n in e}
    # The accuracies docs/identification.md states (measured: -0.2 %, -0.1 %, +3.8 %,
    # -0.3 %, -0.2 %, -0.2 ms), each with a margin.
    assert e["frame_inertia"].value == pytest.approx(t["frame_inertia"], rel=0.005)
    assert res.ratio.estimate == pytest.approx(
        t["ball_inertia"] / (t["ball_mass"] * r**2), rel=0.01
    )
    assert e["ball_mass"].value == pytest.approx(t["ball_mass"], rel=0.05)
    assert e["coulomb_forward"].value == pytest.approx(t["coulomb_forward"], rel=0.01)
    assert e["coulomb_backward"].value == pytest.approx(t["coulomb_backward"], rel=0.01)
    assert abs(e["camera_latency"].value - t["camera_latency"]) <= 0.001
    # Every identified inertia within its stated interval.
    for name in ("frame_inertia", "ball_mass", "ball_inertia"):
        lo, hi = e[name].interval
        assert lo <= t[name] <= hi, (name, e[name])
    # The identified config is one every command accepts.
    ident = res.config(cfg)
    assert ident.params.frame_inertia == e["frame_inertia"].value
    assert ident.loop["coulomb_friction_backward_Nm"] == e["coulomb_backward"].value


@pytest.mark.slow
def test_logs_of_three_kinds_fit_together_without_dropping_one():
    """A slowly rolling closed-loop run (synthetic, the second robot), a frame-only run
    and the real ball-on-a-still-frame recording: each log keeps its rows (outliers are
    judged per log), each has its share, and nothing unphysical is identified."""
    cfg = _slow_second_robot()
    truth = SyntheticTruth(
        ball_mass=0.1,
        frame_inertia=0.05,
        ball_inertia=-0.05,
        coulomb_forward=2.0e-3,
        coulomb_backward=3.4e-3,
        viscous=6.6e-5,
    )
    rolling = synthetic_log_set(cfg, truth, duration=8.0, frame_only_dwell=0.0, directions=(1.0,))[
        0
    ]
    t = truth.values(cfg)
    frame = frame_only_run(t["frame_inertia"], 2.0e-3, 3.4e-3, 6.6e-5, dwell=1.0)
    still = read_log(REAL / "ball_on_still_frame.txt.xz")
    res = identify([rolling, frame, still], cfg, settings=IdentifySettings(bootstrap=20))
    kinds = [log["kind"] for log in res.logs]
    assert kinds == ["ball rolling", "frame-only", "ball on a still frame"]
    rolling_log, frame_log, still_log = res.logs
    assert rolling_log["frame_rows_used"] > 0 and rolling_log["ball_rows_used"] > 0
    assert frame_log["frame_rows_used"] > 0 and frame_log["ball_rows_used"] == 0
    assert still_log["frame_rows_used"] == 0  # the frame does not turn: no friction sign
    assert still_log["ball_rows_used"] > 0
    for log in res.logs:
        assert log["outliers"]["frame_row"] + log["outliers"]["ball_row"] < 0.2 * log["intervals"]
    assert sum(log["share_frame_row"] for log in res.logs) == pytest.approx(1.0)
    for name in ("frame_inertia", "ball_mass", "ball_inertia"):
        e = res.estimates[name]
        assert e.value > 0
        if e.identified:
            lo, hi = e.interval
            assert lo <= t[name] <= hi, (name, e)
    for name in ("coulomb_forward", "coulomb_backward"):
        e = res.estimates[name]
        assert e.identified and e.value == pytest.approx(t[name], rel=0.05)
