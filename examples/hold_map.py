"""Where in the sine family the realistic loop holds the orbit most often.

    python examples/hold_map.py [--runs 100] [--config FILE] [--c C ...] [--launch V ...]
                                [--friction-limit MU] [--sigma-acc S] [--seed N]
                                [--plot FILE]

For each ``c`` of ``Theta = varphi - c sin(2 varphi)`` and each launch speed of a grid,
on the robot of examples/recommended_defaults.toml (its loop, hold tolerances and
gains), the nominal orbit's friction need and torque peak (``plan``), then the
realistic study of the README (20 s runs, |y0| <= 0.05 rad, +-10 % launch speed,
+-5 % mismatch, mu = 0.6, seed 0 or ``--seed``) with ``--runs`` runs. Motions whose launch does not
roll one way, or whose nominal torque exceeds the 0.1 N m limit, are listed and not
simulated. ``--friction-limit`` sets the controller's friction window
(``[control] friction_limit``), ``--sigma-acc`` the observer's model uncertainty
(``[loop] observer_sigma_acc``). The default grid takes about 25 s on 2 cores. ``--plot FILE`` draws
the map: the share of held runs per (c, launch), grey where not simulated.
"""

from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path

from butterfly_robot.config import RobotConfig, load_config
from butterfly_robot.planning import plan
from butterfly_robot.studies.robustness import RobustnessSpec, run_robustness

CONFIG = Path(__file__).with_name("recommended_defaults.toml")
C_VALUES = (0.15, 0.2, 0.25, 0.3, 0.35)
LAUNCHES = (7.5, 8.5, 9.5, 10.5)


def main(
    config: Path = CONFIG,
    runs: int = 100,
    c_values: tuple[float, ...] = C_VALUES,
    launches: tuple[float, ...] = LAUNCHES,
    friction_limit: float | None = None,
    seed: int = 0,
    sigma_acc: float | None = None,
    plot: str | None = None,
) -> dict[tuple[float, float], int | None]:
    """Held runs per ``(c, launch)`` (``None``: not simulated); prints one line each."""
    base = load_config(config)
    if friction_limit is not None:
        base = replace(base, control=replace(base.control, friction_limit=friction_limit))
    if sigma_acc is not None:
        base = replace(base, loop={**base.loop, "observer_sigma_acc": sigma_acc})
    spec = RobustnessSpec(runs=runs, seed=seed, theta_error=0.05, speed_error=0.1)
    limit = base.hardware.torque_limit
    out: dict[tuple[float, float], int | None] = {}
    for c in c_values:
        for v0 in launches:
            d = base.to_dict()
            d["vhc"] = {"family": "sine", "c": c}
            d["launch"] = {"varphi": 0.0, "varphi_dot": v0}
            cfg = RobotConfig.from_dict(d)
            orbit = plan(cfg).orbit
            if orbit is None:
                print(f"c = {c:<5g} {v0:5.2f} rad/s: does not roll one way", flush=True)
                out[(c, v0)] = None
                continue
            s = orbit.summary()
            mu, u = s["friction_coefficient_required"], s["torque_peak_Nm"]
            if u > limit:
                print(f"c = {c:<5g} {v0:5.2f} rad/s: mu {mu:.3f}, |u| {u:.4f} N m > limit")
                out[(c, v0)] = None
                continue
            res = run_robustness(cfg, spec)
            held = res.verdicts().get("held", 0)
            out[(c, v0)] = held
            print(
                f"c = {c:<5g} {v0:5.2f} rad/s: mu {mu:.3f}, |u| {u:.4f} N m, "
                f"held {held} of {runs}  {res.verdicts()}",
                flush=True,
            )
    if plot:
        draw(out, runs, c_values, launches, plot)
    return out


def draw(
    held: dict[tuple[float, float], int | None],
    runs: int,
    c_values: tuple[float, ...],
    launches: tuple[float, ...],
    plot: str,
) -> None:
    """The map of :func:`main`: held runs (% of ``runs``) per ``c`` (rows) and launch
    speed (columns), grey where not simulated, each cell labelled with its count."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    share = np.full((len(c_values), len(launches)), np.nan)
    for i, c in enumerate(c_values):
        for j, v0 in enumerate(launches):
            n = held[(c, v0)]
            if n is not None:
                share[i, j] = 100.0 * n / runs
    fig, ax = plt.subplots(figsize=(1.6 + 1.1 * len(launches), 1.4 + 0.6 * len(c_values)))
    ax.set_facecolor("0.85")
    im = ax.imshow(np.ma.masked_invalid(share), origin="lower", vmin=0, vmax=100, cmap="viridis")
    for i, c in enumerate(c_values):
        for j, v0 in enumerate(launches):
            n = held[(c, v0)]
            dark = n is not None and share[i, j] < 60.0
            label = "-" if n is None else f"{n}"
            ax.text(j, i, label, ha="center", va="center", color="w" if dark else "k")
    ax.set_xticks(range(len(launches)), [f"{v:g}" for v in launches])
    ax.set_yticks(range(len(c_values)), [f"{c:g}" for c in c_values])
    ax.set_xlabel("launch speed (rad/s)")
    ax.set_ylabel("c of the sine VHC (-)")
    fig.colorbar(im, ax=ax, label=f"held (% of {runs} runs)")
    fig.tight_layout()
    fig.savefig(plot, dpi=110)
    print(f"wrote {plot}")


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=100)
    ap.add_argument("--config", type=Path, default=CONFIG)
    ap.add_argument("--c", type=float, nargs="+", default=list(C_VALUES))
    ap.add_argument("--launch", type=float, nargs="+", default=list(LAUNCHES), metavar="V")
    ap.add_argument("--friction-limit", type=float, metavar="MU")
    ap.add_argument("--seed", type=int, default=0, help="seed of the study (default 0)")
    ap.add_argument("--sigma-acc", type=float, metavar="S")
    ap.add_argument("--plot", metavar="FILE", help="draw the map (PNG)")
    a = ap.parse_args()
    main(
        a.config, a.runs, tuple(a.c), tuple(a.launch), a.friction_limit, a.seed, a.sigma_acc, a.plot
    )
