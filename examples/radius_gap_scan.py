"""Which sine motions a ball of the wrong radius can hold at all.

    python examples/radius_gap_scan.py [--config FILE] [--c 0.25 0.3 ...] [--above 0.3 1 2 3]
                                       [--launch 9.0 ...] [--plot FILE]

For each sine VHC ``c`` and launch speed (the orbit's minimal launch speed plus each
``--above``, rad/s, or each of ``--launch``) it prints the nominal orbit's friction
need, torque and least speed, and how far the orbit nearest the planned one of a ball
5 % small or large lies from the planned orbit (``control/radius.py``), as a fraction
of the ``held`` tolerance on |I| (2 % of the orbit's largest varphi_dot^2). Above 1,
no controller holds a ball that far off against the planned orbit; the radius state of
the observer can only reach that nearest orbit (docs/stabilization.md, "The ball
radius"). ``--plot FILE`` draws the gap against the launch speed, one line per ``c``.

    python examples/radius_gap_scan.py --config FILE --fit

With ``--fit`` it prints instead, for the config's own motion, how far the controller's
target ``Y* + eps S1 + eps^2 S2`` and a straight line ``Y* + eps S1`` are from the
exact nearest orbit of a ball 5 % small and large (rad^2/s^2).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from butterfly_robot.config import load_config
from butterfly_robot.control.radius import nearest_orbit_offset
from butterfly_robot.model.robot import Robot
from butterfly_robot.planning.reduced import ReducedDynamics
from butterfly_robot.planning.robust import plant_margins
from butterfly_robot.planning.vhc import SineVHC

HERE = Path(__file__).parent
#: Points per period on which the orbits are compared.
POINTS = 513


def scan(
    config: Path,
    cs: list[float],
    above: list[float],
    radius: float = 0.05,
    launches: list[float] | None = None,
) -> list[dict]:
    """One row per (c, launch): the nominal orbit's metrics and ``gap``, the largest
    distance of the nearest orbit of a ball ``1 +- radius`` times as large, over the
    |I| tolerance. The launches are ``launches`` (rad/s) if given, else the minimal
    launch speed plus each of ``above``."""
    cfg = load_config(config)
    robot = Robot(cfg.params)
    rows = []
    for c in cs:
        rd = ReducedDynamics(robot.dynamics, SineVHC(c))
        v_min = plant_margins(rd, [0.0])[0].get("min_launch_speed")
        if v_min is None:
            continue
        for v0 in launches if launches is not None else [v_min + dv for dv in above]:
            m = plant_margins(rd, [v0])[0]
            if "friction" not in m:
                continue
            grid = np.linspace(0.0, rd.period, POINTS)
            tol = cfg.hold.i_fraction * float(
                np.max(rd.integral_of_motion(0.0, v0).speed_squared(grid))
            )
            gap = max(
                float(np.max(np.abs(nearest_orbit_offset(rd, 0.0, v0, grid, e)))) / tol
                for e in (-radius, radius)
            )
            rows.append({"c": c, "launch": v0, **m, "gap": gap})
    return rows


def draw(rows: list[dict], plot: str) -> None:
    """The rows of :func:`scan`: the gap against the launch speed, one line per ``c``,
    and the limit 1 above which no controller holds the ball against the planned orbit."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 3.4))
    for c in sorted({r["c"] for r in rows}):
        mine = [r for r in rows if r["c"] == c]
        ax.plot([r["launch"] for r in mine], [r["gap"] for r in mine], "o-", label=f"c = {c:g}")
    ax.axhline(1.0, color="k", ls="--", lw=0.8, label="the |I| tolerance")
    ax.set_xlabel("launch speed (rad/s)")
    ax.set_ylabel("nearest orbit's gap / |I| tolerance (-)")
    ax.set_title("a ball 5 % small or large")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(plot, dpi=110)
    print(f"wrote {plot}")


def fit_errors(config: Path, radius: float = 0.05) -> list[dict]:
    """For ``eps = -radius, +radius``: the largest offset of the nearest orbit, and the
    largest error of the quadratic fit and of its linear part (rad^2/s^2)."""
    from butterfly_robot.control import stabilizer_from_config

    ctl = stabilizer_from_config(load_config(config), control_rate=1000.0).controller
    lin = ctl.design.linearization
    grid = ctl.phase_origin + ctl.phase_grid
    s = ctl.radius_sensitivity_table
    rows = []
    for e in (-radius, radius):
        d = nearest_orbit_offset(ctl.reduced, lin.varphi0, lin.varphi_dot0, grid, e)
        rows.append(
            {
                "eps": e,
                "offset": float(np.max(np.abs(d))),
                "quadratic": float(np.max(np.abs(e * s[:, 0] + e * e * s[:, 1] - d))),
                "linear": float(np.max(np.abs(e * s[:, 0] - d))),
            }
        )
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", type=Path, default=HERE / "second_robot.toml")
    ap.add_argument("--c", type=float, nargs="+", default=[0.25, 0.3, 0.35, 0.4, 0.45])
    ap.add_argument("--above", type=float, nargs="+", default=[0.3, 1.0, 2.0, 3.0])
    ap.add_argument("--launch", type=float, nargs="+", help="launch speeds (rad/s) instead")
    ap.add_argument("--fit", action="store_true", help="the controller's fit of the config")
    ap.add_argument("--plot", metavar="FILE", help="draw the gap against the launch (PNG)")
    args = ap.parse_args()
    if args.fit:
        print("eps    largest offset  quadratic fit error  linear error (rad^2/s^2)")
        for r in fit_errors(args.config):
            print(
                f"{r['eps']:+.2f}  {r['offset']:.3f}           {r['quadratic']:.4f}"
                f"               {r['linear']:.3f}"
            )
        return
    print("c     launch  mu     |u| N m  speed_min  gap / |I| tolerance (ball +-5 %)")
    rows = scan(args.config, args.c, args.above, launches=args.launch)
    for r in rows:
        print(
            f"{r['c']:.2f}  {r['launch']:6.2f}  {r['friction']:.3f}  {r['torque']:.4f}   "
            f"{r['speed_min']:5.2f}      {r['gap']:.2f}"
        )
    if args.plot:
        draw(rows, args.plot)


if __name__ == "__main__":
    main()
