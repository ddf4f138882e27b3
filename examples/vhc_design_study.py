"""VHC design study for the default robot (quoted in docs/design.md).

For the sine family, the best achievable peak ball speed, friction need and peak
torque, each alone (design_vhc with the default constraints: centre/saddle pattern,
varphi_dot >= 1 rad/s, |u| <= 0.1 N m, F_n >= 0), then the trade-off between friction
and torque over a grid of (c, launch speed), with its Pareto front. For comparison:
the thesis' c = 0.49 at 4.3 rad/s, and the atan VHC used on the real robot at 5 % above
its minimal launch speed.

    python examples/vhc_design_study.py [--fast] [--plot docs/images/pareto.png]
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from butterfly_robot import AtanVHC, Robot, SineVHC
from butterfly_robot.planning import (
    ReducedDynamics,
    find_equilibria,
    minimal_launch_speed,
    nominal_orbit,
)
from butterfly_robot.planning.design import design_vhc, evaluate_design


def row(label: str, m: dict[str, float], launch: float) -> str:
    return (
        f"{label:<40} {launch:7.3f} {m['peak_speed']:8.3f} {m['friction']:8.3f} "
        f"{m['torque']:9.4f} {m['speed_min']:8.3f}"
    )


def main(fast: bool = False, plot: Path | None = None) -> dict[str, object]:
    robot = Robot()
    print(f"{'design':<40} {'launch':>7} {'peak vd':>8} {'mu':>8} {'|u| N m':>9} {'min vd':>8}")
    results: dict[str, object] = {}
    thesis = ReducedDynamics(robot.dynamics, SineVHC(0.49))
    m, _ = evaluate_design(thesis, 4.3)
    print(row("thesis: sine c = 0.49", m, 4.3))
    results["thesis"] = m
    # On this robot the atan VHC has a saddle at varphi = 0: launch it from its first
    # centre, where the ball is fastest, 5 % above the minimal speed there.
    atan = ReducedDynamics(robot.dynamics, AtanVHC())
    centre = next(e.varphi for e in find_equilibria(atan) if e.kind == "centre")
    launch = 1.05 * minimal_launch_speed(atan, centre)
    orbit = nominal_orbit(atan, centre, launch)
    s = orbit.summary()
    m = {
        "peak_speed": s["varphi_dot_max_rad_s"],
        "friction": s["friction_coefficient_required"],
        "torque": s["torque_peak_Nm"],
        "speed_min": s["varphi_dot_min_rad_s"],
    }
    print(row(f"real robot: atan, launched at {centre:.3f} rad", m, launch))
    results["atan"] = m
    for objective in ("peak_speed", "friction", "torque"):
        res = design_vhc(robot.dynamics, "sine", objective, max_evaluations=60 if fast else 300)
        label = f"best {objective}: sine c = {res.vhc.c:.4f}" if res.vhc else f"{objective}: none"
        print(row(label, res.metrics, res.launch_speed) if res.success else res.message)
        results[objective] = res.to_dict()

    # Trade-off: a grid over c and the launch margin above the minimal speed.
    cs = np.linspace(0.05, 0.46, 5 if fast else 24)
    margins = np.linspace(0.05, 1.5, 4 if fast else 16)
    pts = []
    for c in cs:
        rd = ReducedDynamics(robot.dynamics, SineVHC(float(c)))
        vmin = minimal_launch_speed(rd, 0.0)
        for dm in margins:
            m, orbit = evaluate_design(rd, vmin + dm)
            if orbit is not None and m["speed_min"] >= 1.0 and m["normal_force_min"] > 0:
                pts.append((m["friction"], m["torque"], m["peak_speed"], c, vmin + dm))
    arr = np.array(pts)
    front = [
        p
        for p in arr
        if not np.any(
            (arr[:, 0] <= p[0]) & (arr[:, 1] <= p[1]) & ((arr[:, 0] < p[0]) | (arr[:, 1] < p[1]))
        )
    ]
    front = np.array(sorted(front, key=lambda p: p[0]))
    print(f"\nPareto front (friction vs torque) of {len(arr)} feasible sine designs:")
    for p in front:
        print(
            f"  mu {p[0]:.3f}  |u| {p[1]:.4f} N m  peak vd {p[2]:.2f} rad/s"
            f"  (c = {p[3]:.3f}, launch {p[4]:.3f})"
        )
    results["pareto"] = front.tolist()
    if plot is not None:
        from butterfly_robot.report.figures import _fig

        fig, ax = _fig(size=(8, 5))
        a = ax[0, 0]
        sc = a.scatter(arr[:, 0], arr[:, 1] * 1e3, c=arr[:, 2], s=14, cmap="viridis")
        fig.colorbar(sc, ax=a, label="peak varphi_dot (rad/s)")
        a.plot(front[:, 0], front[:, 1] * 1e3, "r-o", ms=4, label="Pareto front (sine family)")
        t = results["thesis"]
        a.plot(t["friction"], t["torque"] * 1e3, "k*", ms=14, label="thesis c = 0.49, 4.3 rad/s")  # type: ignore[index]
        at = results["atan"]
        a.plot(at["friction"], at["torque"] * 1e3, "ks", ms=9, label="atan VHC of the real robot")  # type: ignore[index]
        a.set_xlabel("friction coefficient needed")
        a.set_ylabel("peak torque (mN m)")
        a.legend(fontsize=9)
        fig.savefig(plot, dpi=110)
        print(f"wrote {plot}")
    return results


if __name__ == "__main__":
    plot = Path(sys.argv[sys.argv.index("--plot") + 1]) if "--plot" in sys.argv else None
    main(fast="--fast" in sys.argv, plot=plot)
