"""The observer's filter (``control/observer.py``): its noise model, its Kalman update,
the camera's model with the ball-radius state, the innovation's wrap and the buffer of
late frames (docs/stabilization.md, "Observer")."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.linalg as sla

from butterfly_robot.control.observer import (
    DISTURBANCE_STD0,
    RADIUS_SIGMA,
    EKFSettings,
    LatencyEKF,
    camera_functions,
    ekf_functions,
    initial_covariance,
    process_noise,
    rk4_step_function,
)

H = 1e-3


@pytest.fixture(scope="module")
def dyn(robot):
    return robot.dynamics


@pytest.fixture(scope="module")
def radius_camera(dyn):
    return camera_functions(dyn, EKFSettings(radius_std=0.05))


def _white_noise_discretized(a: np.ndarray, g: np.ndarray, w: float, h: float) -> np.ndarray:
    """``int_0^h e^(A t) G w G^T e^(A^T t) dt`` by Van Loan's matrix exponential."""
    n = a.shape[0]
    big = np.zeros((2 * n, 2 * n))
    big[:n, :n] = -a
    big[:n, n:] = w * np.outer(g, g)
    big[n:, n:] = a.T
    e = sla.expm(big * h)
    return e[n:, n:].T @ e[:n, n:]


def test_process_noise_is_the_discretized_white_acceleration_and_random_walks():
    """``Q``'s diagonal is that of a white acceleration of intensity ``sigma_acc^2``
    (rad^2/s^3) on a double integrator per axis, and of random walks of intensity
    ``disturbance_sigma^2`` (N^2 m^2/s) and ``RADIUS_SIGMA^2`` (1/s), each over one
    period; in the state's order, ``d`` before ``eps``."""
    sigma_acc, sigma_d, h = 0.3, 0.05, 2e-3
    pair = _white_noise_discretized(
        np.array([[0.0, 1.0], [0.0, 0.0]]), np.array([0.0, 1.0]), sigma_acc**2, h
    )
    walk_d = _white_noise_discretized(np.zeros((1, 1)), np.ones(1), sigma_d**2, h)[0, 0]
    walk_eps = _white_noise_discretized(np.zeros((1, 1)), np.ones(1), RADIUS_SIGMA**2, h)[0, 0]
    xi_part = [pair[0, 0], pair[0, 0], pair[1, 1], pair[1, 1]]
    cases = {
        EKFSettings(sigma_acc=sigma_acc): xi_part,
        EKFSettings(sigma_acc=sigma_acc, disturbance_sigma=sigma_d): [*xi_part, walk_d],
        EKFSettings(sigma_acc=sigma_acc, radius_std=0.05): [*xi_part, walk_eps],
        EKFSettings(sigma_acc=sigma_acc, disturbance_sigma=sigma_d, radius_std=0.05): [
            *xi_part,
            walk_d,
            walk_eps,
        ],
    }
    for settings, expected in cases.items():
        got = process_noise(h, settings)
        assert len(got) == settings.n_states
        np.testing.assert_allclose(got, expected, rtol=1e-9)


def test_initial_covariance_is_p0_then_the_prior_stds_squared():
    """``p0`` for ``xi`` (copied whole), then independent priors of std
    ``DISTURBANCE_STD0`` (N m) for ``d`` and ``radius_std`` for ``eps``."""
    rng = np.random.default_rng(1)
    a = rng.normal(size=(4, 4))
    p0 = a @ a.T + np.eye(4)
    both = initial_covariance(EKFSettings(disturbance_sigma=0.05, radius_std=0.03), p0)
    assert both.shape == (6, 6)
    np.testing.assert_array_equal(both[:4, :4], p0)
    assert math.sqrt(both[4, 4]) == pytest.approx(DISTURBANCE_STD0, rel=1e-12)
    assert math.sqrt(both[5, 5]) == pytest.approx(0.03, rel=1e-12)
    off = both - np.diag(np.diag(both))
    assert not off[4:].any() and not off[:, 4:].any()
    only_eps = initial_covariance(EKFSettings(radius_std=0.02), p0)
    assert only_eps.shape == (5, 5)
    assert math.sqrt(only_eps[4, 4]) == pytest.approx(0.02, rel=1e-12)
    np.testing.assert_array_equal(initial_covariance(EKFSettings(), p0), p0)


def test_the_scalar_update_is_the_linear_kalman_step(dyn):
    """Joseph form with the optimal gain equals the textbook ``P - k h^T P``, and the
    posterior stays symmetric positive definite with a smaller variance along ``h``."""
    settings = EKFSettings(disturbance_sigma=0.05, radius_std=0.05)
    _, update = ekf_functions(dyn, H, settings)
    rng = np.random.default_rng(2)
    a = rng.normal(size=(6, 6))
    p = a @ a.T * 1e-4 + np.eye(6) * 1e-6
    x = np.array([0.1, 0.5, -0.3, 4.0, 2e-3, 0.01])
    hr = np.array([0.0, 0.9, 0.0, 0.0, 0.0, -0.13])
    innov, r = 3e-3, 4e-5
    k = p @ hr / (hr @ p @ hr + r)
    xu, pu = (np.asarray(v) for v in update(x, p, hr, innov, r))
    np.testing.assert_allclose(xu.ravel(), x + k * innov, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(pu, p - np.outer(k, hr @ p), rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(pu, pu.T, rtol=0, atol=1e-18)
    assert np.linalg.eigvalsh(pu).min() > 0
    assert hr @ pu @ hr < hr @ p @ hr


def test_the_radius_cameras_derivatives_are_its_finite_differences(dyn, radius_camera):
    """``(g, dg/dphi, dg/deps, |rho|, d|rho|/dphi, d|rho|/deps)``: each derivative is the
    central difference of its value; at ``eps = 0`` the values are the nominal
    geometry's ball-centre angle and distance."""
    geo = dyn.geometry

    def val(phi, eps):
        return np.array([float(v) for v in radius_camera(phi, eps)])

    d = 1e-6
    for phi, eps in ((0.3, 0.0), (1.9, 0.04), (-2.4, -0.03)):
        out = val(phi, eps)
        dphi = (val(phi + d, eps) - val(phi - d, eps)) / (2 * d)
        deps = (val(phi, eps + d) - val(phi, eps - d)) / (2 * d)
        np.testing.assert_allclose(out[[1, 2]], [dphi[0], deps[0]], rtol=1e-6, atol=1e-9)
        np.testing.assert_allclose(out[[4, 5]], [dphi[3], deps[3]], rtol=1e-6, atol=1e-9)
        if eps == 0.0:
            rho = geo.ball_centre(phi)
            assert out[0] == pytest.approx(float(geo.g(phi)), abs=1e-12)
            assert out[3] == pytest.approx(float(np.hypot(*rho)), rel=1e-12)


def _world(geo, theta: float, phi: float) -> np.ndarray:
    """The ball centre in the world frame: ``Pi(theta) rho(phi)``."""
    rho = geo.ball_centre(phi)
    c, s = math.cos(theta), math.sin(theta)
    return np.array([c * rho[0] - s * rho[1], s * rho[0] + c * rho[1]])


def test_a_frame_corrects_the_same_a_whole_revolution_later(dyn):
    """``g(phi + 2 pi) = g(phi) + 2 pi`` and the camera measures an angle modulo a turn:
    a frame corrects an estimate one revolution on (``varphi`` past ``pi``, where the
    measured angle has wrapped) exactly as the same estimate a revolution back."""
    geo = dyn.geometry
    p0 = np.diag([1e-8, 1e-4, 1e-4, 1e-2])
    xi0 = np.array([0.05, 0.3, 0.2, 4.0])
    frame = _world(geo, 0.05, 0.31)  # the ball 0.01 rad of contact angle ahead
    est = []
    for turns in (0, 1):
        ekf = LatencyEKF(
            dyn, H, 2, EKFSettings(), xi0 + np.array([0, 2 * math.pi * turns, 0, 0]), p0
        )
        ekf.step(0.0, 0.05)
        before = ekf.x.copy()
        est.append((before, ekf.camera(0, frame, 0.05).copy()))
    (b0, a0), (_, a1) = est
    assert abs(a0[1] - b0[1]) > 3e-3  # the frame moved the estimate
    np.testing.assert_allclose(a1 - np.array([0, 2 * math.pi, 0, 0]), a0, rtol=0, atol=1e-9)


def test_a_frame_older_than_the_buffer_is_dropped(dyn):
    """The buffer holds ``latency + 2`` steps, as the exported controller's
    (``BFR_HISTORY``, ``deploy/export.py``): a frame ``latency + 1`` steps old is
    applied, one ``latency + 2`` steps old is dropped and leaves the estimate as it was."""
    lat = 3
    truth_step = rk4_step_function(dyn, H, 2)
    traj = [dyn.to_internal(np.array([0.0, 0.0, 1.0, 4.0]))]
    for _ in range(lat + 6):
        traj.append(np.asarray(truth_step(traj[-1], 0.0)).ravel())
    geo = dyn.geometry
    p0 = np.diag([1e-8, 1e-4, 1e-4, 1e-2])

    def run() -> LatencyEKF:
        ekf = LatencyEKF(dyn, H, lat, EKFSettings(), traj[0] + np.array([0, 0.01, 0, 0.3]), p0)
        for k in range(1, len(traj)):
            ekf.step(0.0, traj[k][0])
        return ekf

    last = len(traj) - 1
    for ago, applied in ((lat + 1, True), (lat + 2, False)):
        ekf = run()
        before = ekf.x.copy()
        cap = traj[last - ago]
        after = ekf.camera(ago, _world(geo, cap[0], cap[1]), cap[0])
        if applied:
            assert abs(after[1] - before[1]) > 1e-3
        else:
            np.testing.assert_array_equal(after, before)


def test_a_noiseless_run_finds_the_true_disturbance_and_ball_radius(dyn):
    """The plant is the robot with a ball 3 % large (its own model, built from the
    perturbed parameters) under a constant disturbance torque of 2 mN m, the filter the
    nominal model with both states; on noiseless frames (8 ms late, every 8 ms) and an
    exact encoder, 0.3 s bring ``d`` and ``eps`` to the truth and the state to the
    plant's (with the radius state ``phi`` is the contact angle on the estimated ball)."""
    from butterfly_robot import Robot

    eps_true, d_true, lat = 0.03, 2e-3, 8
    plant = Robot(dyn.params.perturbed(ball_radius=eps_true)).dynamics
    step = rk4_step_function(plant, H, 2)
    traj = [plant.to_internal(np.array([0.0, 0.0, 1.0, 4.0]))]
    for _ in range(300):
        traj.append(np.asarray(step(traj[-1], d_true)).ravel())
    settings = EKFSettings(sigma_acc=0.05, disturbance_sigma=0.05, radius_std=0.05)
    ekf = LatencyEKF(dyn, H, lat, settings, traj[0], np.diag([1e-8, 1e-6, 1e-4, 1e-2]))
    for k in range(1, len(traj)):
        ekf.step(0.0, traj[k][0])
        if k >= lat and (k - lat) % 8 == 0:
            cap = traj[k - lat]
            ekf.camera(lat, _world(plant.geometry, cap[0], cap[1]), cap[0])
    assert ekf.disturbance == pytest.approx(d_true, abs=1e-5)
    assert ekf.radius_error == pytest.approx(eps_true, abs=5e-4)
    assert math.sqrt(ekf.p[5, 5]) < 0.1 * settings.radius_std
    assert np.all(np.abs(ekf.xi - traj[-1]) < [1e-8, 1e-4, 1e-5, 2e-3])
