"""A frame-only friction experiment, simulated: what a lab records with the ball out.

With the ball taken out, the frame obeys ``J_f theta_dd = u - tau_f(theta_dot)``. A PI
speed loop holds a sequence of constant speeds, both ways; the log then separates the
Coulomb friction (per direction) from the viscous one far better than rolling runs,
whose frame speed varies little. This is the experiment, simulated for tests and the
README example; on the robot, record the same run and pass its log to ``identify``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from butterfly_robot.logs import RecordedRun

__all__ = ["SyntheticTruth", "frame_only_run", "synthetic_log_set"]


def frame_only_run(
    frame_inertia: float,
    coulomb_forward: float,
    coulomb_backward: float,
    viscous: float,
    *,
    speeds: Sequence[float] = (1.0, 2.0, 4.0, 6.0, -1.0, -2.0, -4.0, -6.0),
    dwell: float = 2.0,
    control_rate: float = 1000.0,
    encoder_counts: int = 8192,
    torque_limit: float = 0.1,
    smoothing: float = 1e-2,
    substeps: int = 4,
) -> RecordedRun:
    """Simulate the frame alone under a PI speed loop through ``speeds`` (rad/s),
    ``dwell`` seconds each; the encoder is quantized and the torque held per tick.

    Friction: ``tau_f = c tanh(theta_dot / smoothing) + viscous theta_dot`` with
    ``c = coulomb_forward`` while ``theta_dot > 0``, else ``coulomb_backward`` (N m).
    """
    h = 1.0 / control_rate
    q = 2 * math.pi / encoder_counts
    n = round(len(speeds) * dwell * control_rate)
    kp, ki = 5.0 * frame_inertia, 25.0 * frame_inertia  # ~ 5 rad/s: quantization stays small

    def accel(w: float, u: float) -> float:
        c = coulomb_forward if w > 0 else coulomb_backward
        return (u - c * math.tanh(w / smoothing) - viscous * w) / frame_inertia

    t = np.arange(n, dtype=float) * h
    theta_log = np.zeros(n)
    u_log = np.zeros(n)
    th, w, integ = 0.0, 0.0, 0.0
    th_prev_meas = 0.0
    w_est = 0.0
    for k in range(n):
        target = speeds[min(int(t[k] / dwell), len(speeds) - 1)]
        meas = math.floor(th / q + 0.5) * q
        if k > 0:
            # The loop's own speed estimate: a first-order filter of encoder differences.
            w_est += 0.1 * ((meas - th_prev_meas) / h - w_est)
        th_prev_meas = meas
        err = target - w_est
        integ += err * h
        u = min(max(kp * err + ki * integ, -torque_limit), torque_limit)
        theta_log[k], u_log[k] = meas, u
        dt = h / substeps
        for _ in range(substeps):
            k1w = accel(w, u)
            k2w = accel(w + dt / 2 * k1w, u)
            k3w = accel(w + dt / 2 * k2w, u)
            k4w = accel(w + dt * k3w, u)
            th += dt / 6 * (w + 2 * (w + dt / 2 * k1w) + 2 * (w + dt / 2 * k2w) + (w + dt * k3w))
            w += dt / 6 * (k1w + 2 * k2w + 2 * k3w + k4w)
    nan = np.full(n, math.nan)
    return RecordedRun(
        t=t,
        theta=theta_log,
        torque=u_log,
        camera_x=nan,
        camera_y=nan.copy(),
        camera_t_capture=nan.copy(),
        source="frame_only_run (simulated)",
    )


@dataclass(frozen=True)
class SyntheticTruth:
    """The plant behind a synthetic log set, relative to the config (0.2 = +20 %)."""

    frame_inertia: float = 0.2
    # The default ball is a thin shell, the most inertia a ball of its mass and radius
    # can have: the truth has less (-30 % makes the recommended motion lose contact).
    ball_inertia: float = -0.2
    coulomb_forward: float = 2.5e-3
    coulomb_backward: float = 3.5e-3
    viscous: float = 6e-5
    camera_latency: float = 0.008
    camera_noise: float = 0.5e-3
    encoder_counts: int = 8192
    #: The ball's mass, relative (its inertia scales with it: the same ball, heavier).
    ball_mass: float = 0.0

    def values(self, config: Any) -> dict[str, float]:
        """The true parameters, by the names of :data:`.fit.PARAMETERS`."""
        p = config.params
        return {
            "frame_inertia": p.frame_inertia * (1 + self.frame_inertia),
            "ball_mass": p.ball.mass * (1 + self.ball_mass),
            "ball_inertia": p.ball.inertia * (1 + self.ball_mass) * (1 + self.ball_inertia),
            "coulomb_forward": self.coulomb_forward,
            "coulomb_backward": self.coulomb_backward,
            "viscous": self.viscous,
            "camera_latency": self.camera_latency,
        }


def synthetic_log_set(
    config: Any,
    truth: SyntheticTruth | None = None,
    *,
    duration: float = 20.0,
    frame_only_dwell: float = 2.0,
    seed: int = 1,
    directions: Sequence[float] = (1.0, -1.0),
    sigma_acc: float | None = None,
) -> list[RecordedRun]:
    """Logs of a robot whose parameters differ from ``config`` by ``truth``.

    Two rolling runs of the config's stabilized motion in the realistic loop (camera
    at 120 Hz with noise and latency, quantized encoder, torque limit), one launched
    forwards and one backwards (the frame then turns the other way, for the backward
    Coulomb friction), and one frame-only speed run (:func:`frame_only_run`;
    ``frame_only_dwell = 0``: none). ``directions`` picks the rolling runs;
    ``sigma_acc`` the observer's model uncertainty (rad/s^2; ``None``: the default). The
    controller and observer know only ``config``.
    """
    from dataclasses import replace as dc_replace

    from butterfly_robot.control import stabilizer_from_config
    from butterfly_robot.loop import Mismatch, loop_options
    from butterfly_robot.planning.reduced import on_constraint
    from butterfly_robot.simulation.closed_loop import simulate_closed_loop

    tr = truth or SyntheticTruth()
    runs = []
    for k, sign in enumerate(directions):
        cfg = dc_replace(
            config, launch=dc_replace(config.launch, varphi_dot=sign * config.launch.varphi_dot)
        )
        stab = stabilizer_from_config(cfg, control_rate=1000.0)
        x0 = on_constraint(stab.reduced, cfg.launch.varphi, cfg.launch.varphi_dot)
        opts = loop_options(
            {},
            realistic=True,
            duration=duration,
            record_measurements=True,
            mismatch=Mismatch(tr.ball_mass, tr.frame_inertia, 0.0, tr.ball_inertia),
            coulomb=tr.coulomb_forward,
            coulomb_backward=tr.coulomb_backward,
            viscous=tr.viscous,
            camera_latency=tr.camera_latency,
            camera_noise=tr.camera_noise,
            encoder_counts=tr.encoder_counts,
            seed=seed + k,
            sigma_acc=sigma_acc,
        )
        res = simulate_closed_loop(stab.robot, stab.controller, x0, opts)
        run = res.measurements
        # What a robot's log has: no capture times (the latency is to be found).
        runs.append(
            dc_replace(
                run,
                camera_t_capture=np.full(len(run.t), math.nan),
                source=f"rolling run, launched {'forwards' if sign > 0 else 'backwards'}",
            )
        )
    truth_vals = tr.values(config)
    if frame_only_dwell <= 0:
        return runs
    runs.append(
        frame_only_run(
            truth_vals["frame_inertia"],
            tr.coulomb_forward,
            tr.coulomb_backward,
            tr.viscous,
            dwell=frame_only_dwell,
            encoder_counts=tr.encoder_counts,
        )
    )
    return runs
