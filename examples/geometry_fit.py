"""The rolling radius and the camera's pose from the ball-centre positions.

    python examples/geometry_fit.py                 # synthetic: full revolutions, rocking
    python examples/geometry_fit.py --log FILE --config CONFIG   # a recorded run
    python examples/geometry_fit.py --offset        # the camera's offset fitted too
    python examples/geometry_fit.py --plot FILE     # draw the fitted against the truth

The synthetic robot is the config's (default: the package defaults) with a rolling
radius 3 % larger, seen by a camera whose scale is +0.5 % and rotation 10 mrad
(noise 0.5 mm, 120 Hz, latency 8 ms). Two recordings of 60 and 30 s: the frame and the
ball making full revolutions (a sine VHC, c = 0.49), and the ball rocking +-0.3 rad
about the bottom of the waist of a still frame. docs/identification.md quotes the
output. ``--plot FILE`` draws each recording's fitted rolling radius and camera scale
with their 95 % intervals beside the truth and the config's value.
"""

from __future__ import annotations

import argparse
import math
from dataclasses import replace

import numpy as np

from butterfly_robot.config import RobotConfig, load_config
from butterfly_robot.identification import (
    CAMERA_PARAMETERS,
    GeometryResult,
    GeometrySettings,
    fit_geometry,
)
from butterfly_robot.logs import RecordedRun, read_log
from butterfly_robot.model.geometry import Geometry

TRUTH = {"rolling_radius": 1.03, "scale": 1.005, "rotation": 0.010}
RATE, CAMERA, LATENCY, NOISE = 1000.0, 120.0, 0.008, 0.5e-3


def synthetic(cfg: RobotConfig, *, rocking: bool, duration: float, seed: int = 1) -> RecordedRun:
    """A log of the camera's view of the true ball (see the module docstring)."""
    geom = Geometry(cfg.params.shape, TRUTH["rolling_radius"] * cfg.params.rolling_radius)
    t = np.arange(round(duration * RATE)) / RATE
    tcap = np.round(np.arange(0.0, duration - 2 * LATENCY, 1 / CAMERA) * RATE) / RATE
    if rocking:
        phi = 0.3 * np.sin(2.5 * tcap) * np.exp(-tcap / 15)
        theta, th = np.zeros_like(t), np.zeros_like(tcap)
    else:
        phi = 4.0 * tcap
        theta = 4.0 * t - 0.49 * np.sin(8.0 * t)
        th = 4.0 * tcap - 0.49 * np.sin(8.0 * tcap)
    rho = geom.ball_centre(phi)
    world = np.column_stack(
        [
            np.cos(th) * rho[:, 0] - np.sin(th) * rho[:, 1],
            np.sin(th) * rho[:, 0] + np.cos(th) * rho[:, 1],
        ]
    )
    a, s = TRUTH["rotation"], TRUTH["scale"]
    rot = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
    cam = s * world @ rot.T + np.random.default_rng(seed).normal(0.0, NOISE, world.shape)
    arrive = np.round((tcap + LATENCY) * RATE).astype(int)
    x, y = np.full(len(t), math.nan), np.full(len(t), math.nan)
    x[arrive], y[arrive] = cam[:, 0], cam[:, 1]
    return RecordedRun(
        t=t,
        theta=theta,
        torque=np.zeros_like(t),
        camera_x=x,
        camera_y=y,
        camera_t_capture=np.full(len(t), math.nan),
    )


def show(title: str, res: GeometryResult) -> None:
    print(title)
    if {"rolling_radius", "scale"} <= set(res.free):
        i, j = res.free.index("rolling_radius"), res.free.index("scale")
        print(f"  correlation of rolling radius and scale: {res.correlation[i, j]:.3f}")
    for line in res.describe():
        print(line)


def draw(results: dict[str, GeometryResult], plot: str, truth: dict[str, float] | None) -> None:
    """The fitted rolling radius (mm) and camera scale of each result, with 95 %
    intervals, the config's value (dashed) and, if given, the truth (solid)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(7.2, 3.0))
    for ax, name, unit, factor in (
        (axes[0], "rolling_radius", "mm", 1e3),
        (axes[1], "scale", "-", 1.0),
    ):
        labels = []
        for i, (title, res) in enumerate(results.items()):
            e = res.estimates.get(name)
            if e is None:
                continue
            ax.errorbar(
                i,
                e.value * factor,
                yerr=1.96 * e.stderr * factor,
                fmt="o",
                capsize=4,
                color="C0" if e.identified else "C3",
            )
            labels.append(title)
            config_value = e.config_value * factor
        ax.set_xticks(range(len(labels)), labels)
        ax.set_xlim(-0.6, len(labels) - 0.4)
        if labels:
            ax.axhline(config_value, color="k", ls="--", lw=0.8, label="config")
        if truth is not None and name in truth:
            ax.axhline(truth[name] * factor, color="k", lw=0.8, label="truth")
        ax.set_ylabel(f"{name.replace('_', ' ')} ({unit})")
        ax.legend(fontsize=8)
    fig.suptitle("fitted, with 95 % intervals (red: not identified)", fontsize=10)
    fig.tight_layout()
    fig.savefig(plot, dpi=110)
    print(f"wrote {plot}")


def main(
    log: str | None = None,
    config: str | None = None,
    bootstrap: int = 200,
    offset: bool = False,
    plot: str | None = None,
) -> dict:
    camera = CAMERA_PARAMETERS if offset else ("scale", "rotation")
    settings = GeometrySettings(bootstrap=bootstrap, camera=camera)
    if log is not None:
        cfg = load_config(config)
        res = fit_geometry(read_log(log), cfg, settings)
        show(f"{log} with {config}", res)
        if plot:
            draw({"log": res}, plot, None)
        return {"log": res}
    cfg = load_config(config)
    cfg = replace(cfg, loop={**cfg.loop, "camera_latency_s": LATENCY, "camera_noise_m": NOISE})
    print(
        f"truth: rolling radius x{TRUTH['rolling_radius']} "
        f"({TRUTH['rolling_radius'] * cfg.params.rolling_radius:.6g} m), camera scale "
        f"{TRUTH['scale']}, rotation {TRUTH['rotation']} rad"
    )
    out = {}
    for rocking, duration, title in ((False, 60.0, "full revolutions"), (True, 30.0, "rocking")):
        res = fit_geometry(synthetic(cfg, rocking=rocking, duration=duration), cfg, settings)
        show(f"{title}, {duration:g} s", res)
        d = res.seen_distance
        true = Geometry(cfg.params.shape, TRUTH["rolling_radius"] * cfg.params.rolling_radius)
        truth = TRUTH["scale"] * float(np.hypot(*true.ball_centre(d["phi_rad"])))
        print(f"  the truth at that angle: {(truth - d['model']) * 1e3:+.3f} mm")
        out[title] = res
    if plot:
        true_radius = TRUTH["rolling_radius"] * cfg.params.rolling_radius
        draw(out, plot, {"rolling_radius": true_radius, "scale": TRUTH["scale"]})
    return out


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--log", default=None, help="a recorded run (else the synthetic ones)")
    ap.add_argument("--config", default=None, help="the robot's config")
    ap.add_argument("--bootstrap", type=int, default=200, help="block resamples")
    ap.add_argument("--offset", action="store_true", help="fit the camera's offset too")
    ap.add_argument("--plot", metavar="FILE", help="draw the fitted values (PNG)")
    a = ap.parse_args()
    main(a.log, a.config, a.bootstrap, a.offset, a.plot)
