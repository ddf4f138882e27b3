"""What a loop that knows the ball's rolling geometry can and cannot take off |I|.

    python examples/radius_floor.py [--config FILE] [--seeds 0 1 2 3] [--duration 30]
                                    [--part both|geometry|floor]

Two measurements on the motion ``reproduce`` recommends for the robot (the defaults
unless ``--config`` names a robot; the recommended motion is designed first, about a
minute), for a ball whose radius is 5 % larger than the model's:

1. **The geometry.** No orbit of that ball under the planned VHC is the planned one.
   A controller that knows the ball could hold another VHC, ``Theta + delta``, whose
   orbit for that ball is nearer the planned speed profile; the verdict still measures
   ``y``, ``y_dot`` and ``I`` against the planned VHC and orbit, so ``delta`` and its
   rate ``delta' varphi_dot`` are spent from the |y| and |y_dot| tolerances. A linear
   program over 8 harmonics of ``delta`` (the orbit linearized in them, then the exact
   orbit of the result) gives the least largest |I| offset for a given allowance of
   |y_dot|, with ``|delta| <= 0.3`` of the |y| tolerance and the frame acceleration it
   adds ``<= 5 rad/s^2``.
2. **The loop's floor.** The realistic loop (camera noise and delay, encoder, 2 mN m
   Coulomb friction, torque limit, mu 0.6, the observer as the recommended motion
   configures it), launched on the orbit, ``--duration`` s, each case with the same
   seeds: the +5 % ball without and with the radius state, and the ball as modelled
   with one imperfection at a time made small (the camera noise a tenth) or taken
   out. Printed: the largest |y|, |y_dot|, |I| over the last period, per seed and
   their mean, next to the tolerances.

About 2 minutes on 2 cores with the defaults.
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

import casadi as ca
import numpy as np
from scipy.optimize import linprog

from butterfly_robot.config import RobotConfig, load_config
from butterfly_robot.control import stabilizer_from_config
from butterfly_robot.loop import Mismatch, loop_options
from butterfly_robot.model.robot import Robot
from butterfly_robot.planning.reduced import ReducedDynamics
from butterfly_robot.planning.robust import minimax_shift
from butterfly_robot.planning.vhc import CustomVHC
from butterfly_robot.simulation import on_constraint
from butterfly_robot.simulation.closed_loop import simulate_closed_loop
from butterfly_robot.simulation.verdict import judge
from butterfly_robot.studies.recommend import recommend_motion

EPS = 0.05
HARMONICS = 8
THETA_SHARE = 0.3  # of the |y| tolerance
ACC_BOUND = 5.0  # rad/s^2
RATE_SHARES = (0.0, 0.1, 0.2, 0.3, 0.5, None)  # of the |y_dot| tolerance; None: unbounded
STEP = 1e-4  # rad, finite differences in the harmonics


def recommended(config: Path | None) -> RobotConfig:
    """The config of the motion ``reproduce`` recommends for ``config`` (or the defaults)."""
    base = load_config(config) if config is not None else RobotConfig()
    rec = recommend_motion(base)
    if rec.config is None:
        raise SystemExit(f"no admissible motion: {rec.design.message}")
    return rec.config


def geometry(cfg: RobotConfig) -> None:
    """Part 1: the least |I| offset against the |y_dot| it costs."""
    stab = stabilizer_from_config(cfg, control_rate=1000.0)
    rd0 = stab.reduced
    v0, vd0 = cfg.launch.varphi, cfg.launch.varphi_dot
    n = HARMONICS
    omega = 2 * np.pi / float(rd0.period)
    varphi = v0 + np.linspace(0.0, float(rd0.period), 481)[:-1]
    a = ca.SX.sym("delta", 2 * n)

    def theta(x: ca.SX) -> ca.SX:
        out = rd0.vhc.theta(x)
        for k in range(1, n + 1):
            out = out + a[k - 1] * ca.sin(k * omega * (x - v0))
            out = out + a[n + k - 1] * ca.cos(k * omega * (x - v0))
        return out

    p_base = np.asarray(rd0.parameter_values, dtype=float).reshape(-1)
    p_sym = ca.vertcat(rd0.p, a) if rd0.p.numel() else a

    def orbit(rd: ReducedDynamics, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        iom = rd.with_parameters(np.concatenate([p_base, x])).integral_of_motion(v0, vd0)
        psi, _ = iom.psi_and_f(varphi)
        return iom.speed_squared(varphi), np.exp(-psi)

    planned = rd0.integral_of_motion(v0, vd0).speed_squared(varphi)
    tol_y, tol_yd = cfg.hold.y, cfg.hold.y_dot
    tol_i = cfg.hold.i_fraction * float(planned.max())
    ball = ReducedDynamics(
        Robot(cfg.params.perturbed(ball_radius=EPS)).dynamics, CustomVHC(theta), p_sym
    )
    zero = np.zeros(2 * n)
    y0, level = orbit(ball, zero)
    jac = np.column_stack(
        [(orbit(ball, STEP * np.eye(2 * n)[j])[0] - y0) / STEP for j in range(2 * n)]
    )
    k = omega * np.arange(1, n + 1)
    arg = np.outer(varphi - v0, k)
    basis = np.hstack([np.sin(arg), np.cos(arg)])
    rate = np.hstack([np.cos(arg) * k, -np.sin(arg) * k])
    accel = np.hstack([-np.sin(arg) * k**2, -np.cos(arg) * k**2])
    vmax, ymax = float(np.sqrt(planned.max())), float(planned.max())
    same = y0 - planned
    gap0 = float(np.max(np.abs(same - minimax_shift(same, level) * level)))
    print(
        f"ball {EPS:+.0%}: the planned VHC's nearest orbit is {gap0:.3f} rad^2/s^2 from the "
        f"planned one ({gap0 / tol_i:.2f} of the |I| tolerance {tol_i:.2f})"
    )
    for share in RATE_SHARES:
        x = _least_gap(
            same,
            jac,
            level,
            basis,
            THETA_SHARE * tol_y,
            accel * ymax,
            ACC_BOUND,
            None if share is None else (rate * vmax, share * tol_yd),
        )
        y, lev = orbit(ball, x)
        off = y - planned
        gap = float(np.max(np.abs(off - minimax_shift(off, lev) * lev)))
        spent_y = float(np.max(np.abs(basis @ x))) / tol_y
        spent_yd = float(np.max(np.abs(rate @ x))) * vmax / tol_yd
        label = "unbounded" if share is None else f"<= {share:.1f}"
        print(
            f"  |y_dot| allowance {label:9s}: |I| offset {gap:.3f} ({gap / tol_i:.2f} of "
            f"tolerance, {gap0 / gap:.1f} times smaller); spent of |y| {spent_y:.2f}, "
            f"of |y_dot| {spent_yd:.2f}"
        )


def _least_gap(
    offset: np.ndarray,
    jac: np.ndarray,
    level: np.ndarray,
    basis: np.ndarray,
    theta_bound: float,
    accel: np.ndarray,
    accel_bound: float,
    rate: tuple[np.ndarray, float] | None,
) -> np.ndarray:
    """Harmonics ``x`` minimizing ``max |offset + jac x - kappa level|`` (a linear program
    in ``(x, kappa, s)``) within the bounds on ``delta``, its acceleration and rate."""
    n, m = jac.shape
    z, one = np.zeros((n, 1)), np.ones((n, 1))
    bounds = [(basis, theta_bound), (accel, accel_bound)]
    if rate is not None:
        bounds.append(rate)
    rows, rhs = [], []
    for sign in (1.0, -1.0):
        rows.append(np.hstack([sign * jac, -sign * level[:, None], -one]))
        rhs.append(-sign * offset)
        for mat, bound in bounds:
            rows.append(np.hstack([sign * mat, z, z]))
            rhs.append(np.full(n, bound))
    cost = np.zeros(m + 2)
    cost[-1] = 1.0
    res = linprog(
        cost, A_ub=np.vstack(rows), b_ub=np.concatenate(rhs), bounds=[(None, None)] * (m + 2)
    )
    if not res.success:
        raise RuntimeError(res.message)
    return np.asarray(res.x[:m])


def floor(cfg: RobotConfig, seeds: list[int], duration: float) -> None:
    """Part 2: the realistic loop's last-period maxima, case by case."""
    stab = stabilizer_from_config(cfg, control_rate=1000.0)
    x0 = on_constraint(stab.reduced, cfg.launch.varphi, cfg.launch.varphi_dot)
    radius_std = loop_options(cfg.loop, realistic=True).radius_std
    big = Mismatch(0.0, 0.0, EPS)
    none = Mismatch(0.0, 0.0, 0.0)
    cases = {
        f"ball {EPS:+.0%}, no radius state": dict(mismatch=big, radius_std=0.0),
        f"ball {EPS:+.0%}, radius state": dict(mismatch=big),
        "ball as modelled": dict(mismatch=none),
        # A tenth, not none: the observer assumes the loop's camera noise, and one that
        # trusts an exact camera to 1 um (loop.CAMERA_NOISE_MIN) holds worse (measured).
        "  camera noise / 10": dict(mismatch=none, camera_noise=0.05e-3),
        "  no Coulomb friction": dict(mismatch=none, coulomb=0.0),
        "  no camera delay": dict(mismatch=none, camera_latency=0.0),
        "  all three": dict(mismatch=none, camera_noise=0.05e-3, coulomb=0.0, camera_latency=0.0),
        f"ball {EPS:+.0%}, camera noise / 10, no radius state": dict(
            mismatch=big, radius_std=0.0, camera_noise=0.05e-3
        ),
        f"ball {EPS:+.0%}, camera noise / 10, radius state": dict(
            mismatch=big, camera_noise=0.05e-3
        ),
    }
    print(f"\nrealistic loop, {duration:g} s, seeds {seeds}, radius state std {radius_std}:")
    for name, over in cases.items():
        rows = []
        for seed in seeds:
            opts = loop_options(cfg.loop, realistic=True, duration=duration, mu=0.6, seed=seed)
            opts = dataclasses.replace(opts, **over)
            res = simulate_closed_loop(stab.robot, stab.controller, x0, opts)
            v = judge(res, stab.reduced, (cfg.launch.varphi, cfg.launch.varphi_dot), cfg.hold)
            rows.append(np.full(3, np.inf) if v.last_period_max is None else v.last_period_max)
        arr = np.array(rows)
        mean = arr.mean(axis=0)
        per = " ".join(f"{r[2]:.2f}" for r in arr)
        print(
            f"{name:50s} mean |y| {mean[0]:.4f} |y_dot| {mean[1]:.3f} |I| {mean[2]:.2f} "
            f"(|I| per seed: {per}; tolerances {v.limits[0]:g}, {v.limits[1]:g}, {v.limits[2]:.2f})"
        )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", type=Path, default=None)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3])
    ap.add_argument("--duration", type=float, default=30.0)
    ap.add_argument("--part", choices=("both", "geometry", "floor"), default="both")
    a = ap.parse_args()
    cfg = recommended(a.config)
    print(f"recommended motion: c = {cfg.vhc.c}, launch {cfg.launch.varphi_dot} rad/s")
    if a.part != "floor":
        geometry(cfg)
    if a.part != "geometry":
        floor(cfg, a.seeds, a.duration)


if __name__ == "__main__":
    main()
