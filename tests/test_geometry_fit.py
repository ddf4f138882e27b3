"""The rolling geometry and the camera's pose from the ball-centre positions.

The synthetic recordings here are built from the contour formula of ``DESIGN.md``
directly (``rho = delta xi + R n``, ``n = (delta xi - delta' e) / L``), not from the
package's geometry, so the fit is checked against an independent construction.
"""

from __future__ import annotations

import json
import math
from dataclasses import replace

import numpy as np
import pytest

from butterfly_robot.cli.main import main
from butterfly_robot.config import RobotConfig, load_config, save_config
from butterfly_robot.identification import GeometrySettings, fit_geometry
from butterfly_robot.identification.geometry import _ALL, _Contour, _Problem
from butterfly_robot.logs import RecordedRun

RATE = 1000.0  # control loop (Hz)
CAMERA = 120.0  # camera (Hz)
LATENCY = 0.008  # s
NOISE = 0.5e-3  # m
A, B = 0.1095, 0.0405  # the default butterfly (m)


def _delta(phi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return A - B * np.cos(2 * phi), 2 * B * np.sin(2 * phi)


def _ball_centre(phi: np.ndarray, rolling_radius: float, delta=_delta) -> np.ndarray:
    """``rho = delta xi + R n`` from the contour formula (shape (N, 2))."""
    d, d1 = delta(phi)
    xi = np.column_stack([np.sin(phi), np.cos(phi)])
    e = np.column_stack([np.cos(phi), -np.sin(phi)])
    length = np.hypot(d, d1)[:, None]
    n = (d[:, None] * xi - d1[:, None] * e) / length
    return d[:, None] * xi + rolling_radius * n


def _rot(a: np.ndarray | float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s], [s, c]])


def _recording(
    rolling_radius: float,
    scale: float,
    rotation: float,
    *,
    duration: float,
    rocking: bool = False,
    seed: int = 1,
    lost: int = 0,
) -> RecordedRun:
    """A log whose camera sees a ball of the given rolling radius through a camera of
    the given scale and rotation (noise 0.5 mm, latency 8 ms, 120 Hz).

    Rolling: the contact angle turns at 4 rad/s and the frame follows a sine VHC
    (c = 0.49), so both make full revolutions. Rocking: the frame stands still and the
    ball rocks +-0.3 rad about the bottom of the waist, decaying. ``lost`` frames far
    from the ball (a wrong detection) and as many ``x = y = 0`` frames are mixed in.
    """
    t = np.arange(round(duration * RATE)) / RATE
    if rocking:

        def phi_of(tt):
            return 0.3 * np.sin(2.5 * tt) * np.exp(-tt / 15)

        def theta_of(tt):
            return np.zeros_like(tt)
    else:

        def phi_of(tt):
            return 4.0 * tt

        def theta_of(tt):
            return phi_of(tt) - 0.49 * np.sin(2 * phi_of(tt))

    # Captures on the loop's clock, so that arrival = capture + latency exactly.
    tcap = np.round(np.arange(0.0, duration - 2 * LATENCY, 1 / CAMERA) * RATE) / RATE
    th = theta_of(tcap)
    rho = _ball_centre(phi_of(tcap), rolling_radius)
    world = np.einsum("nij,nj->ni", np.moveaxis(_rot(th), -1, 0), rho)
    cam = scale * world @ _rot(rotation).T
    rng = np.random.default_rng(seed)
    cam = cam + rng.normal(0.0, NOISE, cam.shape)
    if lost:
        bad = rng.choice(len(cam), 2 * lost, replace=False)
        cam[bad[:lost]] += rng.uniform(0.03, 0.06, (lost, 2))
        cam[bad[lost:]] = 0.0
    arrive = np.round((tcap + LATENCY) * RATE).astype(int)
    x = np.full(len(t), math.nan)
    y = np.full(len(t), math.nan)
    x[arrive], y[arrive] = cam[:, 0], cam[:, 1]
    return RecordedRun(
        t=t,
        theta=theta_of(t),
        torque=np.zeros_like(t),
        camera_x=x,
        camera_y=y,
        camera_t_capture=np.full(len(t), math.nan),
        source="synthetic camera",
    )


@pytest.fixture(scope="module")
def config() -> RobotConfig:
    cfg = RobotConfig()
    return replace(cfg, loop={"camera_latency_s": LATENCY, "camera_noise_m": NOISE})


#: The plant of the issue: rolling radius +3 %, camera scale +0.5 %, rotation 10 mrad.
TRUE_R, TRUE_S, TRUE_A = 1.03, 1.005, 0.010


@pytest.fixture(scope="module")
def rolling(config):
    r0 = config.params.rolling_radius
    run = _recording(TRUE_R * r0, TRUE_S, TRUE_A, duration=60.0, lost=30)
    return run, fit_geometry(run, config, GeometrySettings(bootstrap=200))


def test_full_revolutions_recover_radius_scale_and_rotation(config, rolling):
    run, res = rolling
    r0 = config.params.rolling_radius
    e = res.estimates
    assert e["rolling_radius"].value / (TRUE_R * r0) == pytest.approx(1, abs=0.005)
    assert e["scale"].value == pytest.approx(TRUE_S, abs=0.002)
    assert e["rotation"].value == pytest.approx(TRUE_A, abs=0.002)
    for name, truth in (("rolling_radius", TRUE_R * r0), ("scale", TRUE_S), ("rotation", TRUE_A)):
        assert e[name].identified, e[name].reason
        # The stated interval holds the truth.
        assert abs(e[name].value - truth) < 3 * e[name].stderr
    assert res.identified
    assert res.confounded == []
    # The ball radius at the configured half gap: R_b = sqrt(R^2 + r_f^2).
    r_f = config.params.ball.half_gap
    assert e["ball_radius"].value == pytest.approx(math.hypot(e["rolling_radius"].value, r_f))
    # The wrong detections are outliers; the x = y = 0 frames are not frames at all.
    assert res.frames + res.outliers == run.frames - 30
    assert 25 <= res.outliers <= 40
    # The fit explains the positions down to the camera noise.
    assert res.residual_rms["after"] == pytest.approx(NOISE, rel=0.1)
    assert res.residual_rms["before"] > 1.5 * NOISE


def test_the_half_gap_target_reports_the_same_rolling_radius(config, rolling):
    run, res = rolling
    gap = fit_geometry(run, config, GeometrySettings(target="gap"))
    r = gap.estimates["rolling_radius"].value
    assert r == pytest.approx(res.estimates["rolling_radius"].value, rel=1e-9)
    r_b = config.params.ball.radius
    assert gap.estimates["half_gap"].value == pytest.approx(math.sqrt(r_b**2 - r**2))
    exported = gap.config(config)
    assert exported.params.ball.half_gap == gap.estimates["half_gap"].value
    assert exported.params.ball.radius == r_b
    assert exported.params.rolling_radius == pytest.approx(r, rel=1e-12)


def test_export_writes_the_ball_radius_that_plan_uses(config, rolling, tmp_path, capsys):
    _, res = rolling
    path = tmp_path / "exported.toml"
    save_config(res.config(config), path)
    cfg = load_config(path)
    assert cfg.params.ball.radius == res.estimates["ball_radius"].value
    assert cfg.params.ball.half_gap == config.params.ball.half_gap
    assert cfg.loop == config.loop
    # plan on the exported config: a rolling radius 3 % larger moves the saddles of the
    # default motion (c = 0.49) outwards of the config's 1.1460 rad (DESIGN.md).
    capsys.readouterr()
    assert main(["plan", "--config", str(path), "--json"]) in (0, 1)
    saddles = [
        e["varphi_rad"]
        for e in json.loads(capsys.readouterr().out)["equilibria"]
        if e["kind"] == "saddle"
    ]
    assert saddles
    assert min(abs(s - 1.1460) for s in saddles) > 1e-3


def test_geometry_command_reads_the_exported_radius(config, rolling, tmp_path, capsys):
    _, res = rolling
    path = tmp_path / "exported.toml"
    save_config(res.config(config), path)
    capsys.readouterr()
    assert main(["geometry", "--config", str(path), "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    r = math.sqrt(res.estimates["ball_radius"].value ** 2 - config.params.ball.half_gap**2)
    assert data["rolling_radius_m"] == pytest.approx(r, rel=1e-12)
    assert data["ball_centre_radius_min_m"] == pytest.approx(A - B + r, rel=1e-9)


def test_a_rocking_ball_sees_only_the_distance_not_scale_and_radius(config):
    r0 = config.params.rolling_radius
    run = _recording(TRUE_R * r0, TRUE_S, TRUE_A, duration=30.0, rocking=True)
    res = fit_geometry(run, config, GeometrySettings(bootstrap=200))
    e = res.estimates
    assert not e["rolling_radius"].identified
    assert not e["scale"].identified
    assert "confounded with rolling radius" in e["scale"].reason
    assert not res.identified
    pair = next(c for c in res.confounded if set(c["parameters"]) == {"rolling_radius", "scale"})
    assert abs(pair["correlation"]) > 0.98
    # Not identified: the export keeps the config.
    assert res.config(config) is config
    # What the camera does see: the distance from the axle where the ball rocks, which
    # the truth gives as s |rho(phi; R_true)| (a rotation does not change a distance).
    d = res.seen_distance
    phi = np.array([d["phi_rad"]])
    truth = TRUE_S * float(np.hypot(*_ball_centre(phi, TRUE_R * r0)[0]))
    model = float(np.hypot(*_ball_centre(phi, r0)[0]))
    assert d["model"] == pytest.approx(model, rel=1e-9)
    assert abs(d["fitted"] - truth) < 3 * d["stderr"] + 1e-5
    assert d["stderr"] < 0.1e-3
    # Each alone explains the same outward shift.
    alt = res.alternatives
    assert alt["rolling_radius_alone"].value > r0
    assert alt["scale_alone"].value > 1
    assert alt["rolling_radius_alone"].value - r0 == pytest.approx(d["difference"], rel=0.2)


def test_jacobian_is_the_derivative_of_the_residuals(config):
    r0 = config.params.rolling_radius
    run = _recording(TRUE_R * r0, TRUE_S, TRUE_A, duration=2.0, seed=4)
    ok = np.isfinite(run.camera_x)
    tc = run.t[ok] - LATENCY
    theta = np.interp(tc, run.t, run.theta)
    xy = np.column_stack([run.camera_x[ok], run.camera_y[ok]])
    nominal = np.array([r0, 1.0, 0.0, 0.0, 0.0])
    free = list(range(len(_ALL)))
    phi0 = np.arctan2(xy[:, 0], xy[:, 1]) + theta
    prob = _Problem(_Contour(config.params.shape), theta, xy, nominal, free, NOISE, phi0)
    x = np.array([1.01 * r0, 1.003, 0.004, 2e-4, -3e-4])
    prob.residuals(x)  # converge the nearest angles at x
    jac = prob.jacobian(x)
    steps = np.array([1e-7, 1e-7, 1e-7, 1e-7, 1e-7])
    for k, h in enumerate(steps):
        xp, xm = x.copy(), x.copy()
        xp[k] += h
        xm[k] -= h
        num = (prob.residuals(xp) - prob.residuals(xm)) / (2 * h)
        # Second-order terms of the envelope (phi moves with x): about h * curvature.
        assert np.max(np.abs(num - jac[:, k])) < 1e-5 * max(1.0, np.max(np.abs(jac[:, k])))


def test_a_log_without_the_ball_is_refused_with_the_fix(config):
    run = _recording(config.params.rolling_radius, 1.0, 0.0, duration=1.0)
    empty = replace(run, camera_x=np.full(len(run.t), np.nan), camera_y=np.zeros(len(run.t)))
    with pytest.raises(ValueError, match="--geometry none"):
        fit_geometry(empty, config)


def test_settings_name_the_bad_argument():
    with pytest.raises(ValueError, match="target"):
        GeometrySettings(target="diameter")
    with pytest.raises(ValueError, match="camera"):
        GeometrySettings(camera=("zoom",))
    with pytest.raises(ValueError, match="nothing to fit"):
        GeometrySettings(fit_radius=False, camera=())


@pytest.fixture(scope="module")
def frame_only_log(tmp_path_factory):
    from butterfly_robot.identification.synthetic import frame_only_run
    from butterfly_robot.logs import write_csv_log

    path = tmp_path_factory.mktemp("frame_only") / "frame_only.csv"
    write_csv_log(frame_only_run(1.581e-3, 2e-3, 2e-3, 6e-5, dwell=0.5), path)
    return path


def test_identify_skips_the_geometry_of_a_log_without_the_ball(frame_only_log, capsys):
    args = ["identify", "--log", str(frame_only_log), "--rows", "frame", "--bootstrap", "0"]
    capsys.readouterr()
    assert main([*args, "--json"]) == 0
    assert "geometry" not in json.loads(capsys.readouterr().out)
    # Asked for explicitly, it is refused as bad input, with the way out.
    assert main([*args, "--geometry", "radius"]) == 2
    assert "--geometry none" in capsys.readouterr().err


@pytest.mark.slow
def test_identify_fits_the_radius_of_a_realistic_rolling_run(tmp_path, capsys):
    """The realistic loop with a ball 1.3 % larger (rolling radius +3 %): ``identify``
    reports the ball radius, ``--export`` writes it."""
    from butterfly_robot.control import stabilizer_from_config
    from butterfly_robot.logs import write_csv_log
    from butterfly_robot.simulation import on_constraint
    from butterfly_robot.simulation.closed_loop import Mismatch, loop_options, simulate_closed_loop

    cfg = RobotConfig()
    stab = stabilizer_from_config(cfg, control_rate=1000.0)
    x0 = on_constraint(stab.reduced, cfg.launch.varphi, cfg.launch.varphi_dot)
    opts = loop_options(
        {},
        realistic=True,
        duration=6.0,
        record_measurements=True,
        mismatch=Mismatch(ball_radius=0.013),
        seed=3,
    )
    run = simulate_closed_loop(stab.robot, stab.controller, x0, opts).measurements
    log = tmp_path / "run.csv"
    write_csv_log(replace(run, camera_t_capture=np.full(len(run.t), math.nan)), log)
    out = tmp_path / "exported.toml"
    capsys.readouterr()
    code = main(
        ["identify", "--log", str(log), "--bootstrap", "50", "--export", str(out), "--json"]
    )
    assert code == 0
    geo = json.loads(capsys.readouterr().out)["geometry"]
    r_b = geo["estimates"]["ball_radius"]
    truth = 1.013 * cfg.params.ball.radius
    assert abs(r_b["value"] - truth) < 3 * r_b["stderr"]
    assert r_b["identified"]
    assert load_config(out).params.ball.radius == r_b["value"]


def _fourier_delta(coefficients):
    """``delta = sum_k c_k cos(2 k phi)`` and its derivative (DESIGN.md's contour)."""

    def delta(phi):
        d = sum(c * np.cos(2 * k * phi) for k, c in enumerate(coefficients))
        d1 = sum(-2 * k * c * np.sin(2 * k * phi) for k, c in enumerate(coefficients))
        return d, d1

    return delta


def test_real_ball_on_a_still_frame(tmp_path):
    """The second robot's real recording: the ball rocking on a still frame. What it
    sees is the ball centre's distance from the axle where the ball rocks: 0.4 to
    0.8 mm more than the model's (DESIGN.md); whether the rolling radius or the
    camera's scale makes it, the frames cannot tell, and the fit says so."""
    import lzma
    from pathlib import Path

    from butterfly_robot.logs import read_log

    data = Path(__file__).parent / "data" / "robot_logs" / "ball_on_still_frame.txt.xz"
    text = tmp_path / "ball_on_still_frame.txt"
    text.write_bytes(lzma.decompress(data.read_bytes()))
    run = read_log(text)
    cfg = load_config(Path(__file__).parents[1] / "examples" / "second_robot.toml")
    res = fit_geometry(run, cfg, GeometrySettings(bootstrap=200))
    e = res.estimates
    assert not e["rolling_radius"].identified
    assert not e["scale"].identified
    assert not res.identified
    assert {"rolling_radius", "scale"} in [set(c["parameters"]) for c in res.confounded]
    # The model's own distance at the reported angle, from the contour formula.
    d = res.seen_distance
    coeffs = [0.1148, -0.04023, -0.001535, 0.001152, 0.0008215]
    r_roll = math.sqrt(16.6e-3**2 - 13.5e-3**2)
    model = float(
        np.hypot(*_ball_centre(np.array([d["phi_rad"]]), r_roll, _fourier_delta(coeffs))[0])
    )
    assert d["model"] == pytest.approx(model, rel=1e-9)
    # The ball rocks about the bottom of the waist (|phi| < 0.2 rad).
    assert abs(d["phi_rad"]) < 0.2
    assert 0.4e-3 <= d["fitted"] - model <= 0.8e-3
    assert d["stderr"] < 0.1e-3
    # Either alone: a larger rolling radius, or a camera reading long, with an interval.
    alt = res.alternatives
    assert alt["rolling_radius_alone"].value > r_roll + 0.3e-3
    assert alt["scale_alone"].value > 1.004
    for a in alt.values():
        assert 0 < a.stderr < 0.01 * a.value
    # The camera sees the ball to a tenth of a millimetre.
    assert res.residual_rms["after"] < 0.2e-3


def test_with_the_offset_free_the_fit_names_what_it_cannot_separate(config, rolling):
    """Rolling: the ball stays within c = 0.49 rad of the top of the world, so an
    offset along the world's y moves it as the rolling radius does. Rocking: the
    radius, the scale and that offset together, and the rotation with the offset
    along x (a rotation about the axle moves a ball at the top sideways)."""
    from butterfly_robot.identification import CAMERA_PARAMETERS

    settings = GeometrySettings(camera=CAMERA_PARAMETERS)
    run, _ = rolling
    res = fit_geometry(run, config, settings)
    groups = [set(c["parameters"]) for c in res.confounded]
    assert {"rolling_radius", "offset_y"} in groups
    assert not res.identified
    assert res.estimates["scale"].identified and res.estimates["offset_x"].identified
    r0 = config.params.rolling_radius
    rock = _recording(TRUE_R * r0, TRUE_S, TRUE_A, duration=30.0, rocking=True)
    res = fit_geometry(rock, config, settings)
    groups = [set(c["parameters"]) for c in res.confounded]
    assert {"rolling_radius", "scale", "offset_y"} in groups
    assert {"rotation", "offset_x"} in groups
    assert not any(e.identified for e in res.estimates.values())
