"""Figures of the study; each function returns a :class:`matplotlib.figure.Figure`.

They take a :class:`~butterfly_robot.report.study.Study` (or the objects named in
their signature), so they work in a notebook as well as in ``reproduce``. Axes are
labelled with units and fonts are sized for print.
"""

from __future__ import annotations

import math
import textwrap
from collections.abc import Callable
from typing import Any

import matplotlib

matplotlib.use("Agg")  # headless: figures are written to files or shown by the caller

import matplotlib.lines
import matplotlib.pyplot as plt
import matplotlib.ticker
import numpy as np
from matplotlib.figure import Figure

from butterfly_robot.report.study import Study

__all__ = ["FIGURES", "NEEDS_RECOMMENDED", "style"]

STYLE: dict[str, Any] = {
    "font.size": 12,
    "axes.titlesize": 13,
    "axes.labelsize": 12,
    "legend.fontsize": 10,
    "xtick.labelsize": 11,
    "ytick.labelsize": 11,
    "lines.linewidth": 1.6,
    "axes.grid": True,
    "grid.alpha": 0.3,
    "figure.dpi": 100,
}


def style() -> None:
    """Apply the report's print-readable style to matplotlib."""
    matplotlib.rcParams.update(STYLE)  # type: ignore[arg-type]


def _fig(
    nrows: int = 1, ncols: int = 1, size: tuple[float, float] = (9.0, 4.8)
) -> tuple[Figure, np.ndarray]:
    style()
    fig, axes = plt.subplots(nrows, ncols, figsize=size, squeeze=False, layout="constrained")
    return fig, axes


def _nothing(ax: Any, why: str, width: int = 48) -> None:
    """Say in ``ax``'s own area that it has nothing to draw, and why (no empty axes)."""
    ax.text(
        0.5,
        0.5,
        textwrap.fill(why, width),
        ha="center",
        va="center",
        transform=ax.transAxes,
        fontsize=11,
        color="0.3",
        gid="no-data",
    )
    ax.set_xticks([])
    ax.set_yticks([])
    ax.grid(False)


def _decades_only(ax: Any) -> None:
    """No minor ticks on ``ax``'s log y axis: the decades and the grid are enough to read
    a ratio, and the minor ticks cost a quarter of the drawing time."""
    ax.yaxis.set_minor_locator(matplotlib.ticker.NullLocator())


def _nothing_figure(title: str, why: str, size: tuple[float, float] = (12, 3.2)) -> Figure:
    """A figure with nothing to draw: one area that says why."""
    fig, ax = _fig(size=size)
    _nothing(ax[0, 0], why, width=100)
    ax[0, 0].set_title(title)
    return fig


def _why_no_orbit(study: Study) -> str:
    """Why the configured motion has no nominal orbit (or stabilizer)."""
    fe = study.feasibility
    if not fe.alpha_positive:
        return "alpha vanishes: the VHC is singular, no orbit"
    if not fe.rolls_one_way:
        return (
            "the launch oscillates: no orbit rolls one way "
            f"(it needs |varphi_dot0| > {fe.min_launch_speed:.4g} rad/s)"
        )
    return "no nominal orbit"


def shapes(study: Study) -> Figure:
    """Three frames with the ball-centre paths of a small and a large ball (thesis 3.10-3.16)."""
    fig, ax = _fig(1, 3, (13, 4.6))
    for a, s in zip(ax[0], study.shapes, strict=True):
        a.plot(s.contour[:, 0] * 1e3, s.contour[:, 1] * 1e3, "k", label="frame contour")
        a.plot(
            s.centre_small[:, 0] * 1e3,
            s.centre_small[:, 1] * 1e3,
            "--",
            label="ball centre, R = 2 mm",
        )
        a.plot(
            s.centre_large[:, 0] * 1e3,
            s.centre_large[:, 1] * 1e3,
            ":",
            label="ball centre, R = 25 mm",
        )
        a.set_aspect("equal")
        a.set_title(s.name)
        a.set_xlabel("x' (mm)")
    ax[0, 0].set_ylabel("y' (mm)")
    ax[0, 0].legend(loc="lower left")
    return fig


def g_of_phi(study: Study) -> Figure:
    """``g(phi) - phi`` over a revolution for the three shapes and two ball sizes (3.11-3.17)."""
    fig, ax = _fig()
    a = ax[0, 0]
    for s in study.shapes:
        deg = np.degrees(s.phi)
        a.plot(deg, np.degrees(s.g_small - s.phi), label=f"{s.name}, R = 2 mm")
        a.plot(deg, np.degrees(s.g_large - s.phi), "--", label=f"{s.name}, R = 25 mm")
    a.set_xlabel("contact angle phi (deg)")
    a.set_ylabel("varphi - phi (deg)")
    a.set_title("Ball-centre angle g(phi) minus contact angle")
    a.legend(ncols=2)
    return fig


def assumption(study: Study) -> Figure:
    """Error of the common ``phi = varphi`` assumption on the configured frame."""
    fig, ax = _fig(1, 2, (12, 4.4))
    v = np.degrees(study.assumption_varphi)
    ax[0, 0].plot(v, np.degrees(study.assumption_angle))
    ax[0, 0].set_xlabel("varphi (deg)")
    ax[0, 0].set_ylabel("phi - varphi (deg)")
    ax[0, 0].set_title("Angle difference")
    ax[0, 1].plot(v, study.assumption_position * 1e3)
    ax[0, 1].set_xlabel("varphi (deg)")
    ax[0, 1].set_ylabel("|rho_assumed - rho| (mm)")
    ax[0, 1].set_title("Ball-centre position error")
    return fig


def circle_validation(study: Study) -> Figure:
    """General model vs circle closed form from rest at the side (thesis Fig. 2.7-2.9)."""
    g = study.circle_general
    c = study.circle_closed_form_states
    fig, ax = _fig(1, 3, (14, 4.4))
    ax[0, 0].plot(g.t, g.varphi, label="varphi, general")
    ax[0, 0].plot(g.t, c[:, 1], "--", label="varphi, circle closed form")
    ax[0, 0].plot(g.t, g.theta, label="theta, general")
    ax[0, 0].plot(g.t, c[:, 0], "--", label="theta, circle closed form")
    ax[0, 0].set_xlabel("t (s)")
    ax[0, 0].set_ylabel("angle (rad)")
    ax[0, 0].legend()
    ax[0, 1].plot(g.varphi, g.varphi_dot)
    ax[0, 1].set_xlabel("varphi (rad)")
    ax[0, 1].set_ylabel("varphi_dot (rad/s)")
    ax[0, 1].set_title("Phase trajectory")
    ax[0, 2].plot(g.t, g.normal_force * 1e3, label="F_n")
    ax[0, 2].plot(g.t, g.friction_force * 1e3, label="F_s")
    ax[0, 2].set_xlabel("t (s)")
    ax[0, 2].set_ylabel("force (mN)")
    ax[0, 2].set_title("F_n <= 0: the ball would fall off")
    ax[0, 2].legend()
    return fig


def energy_drift(study: Study) -> Figure:
    """Relative energy error with u = 0 on the frame: exact vs the thesis' Coriolis matrix."""
    fig, ax = _fig()
    a = ax[0, 0]
    a.semilogy(study.energy_t, np.abs(study.energy_exact) + 1e-17, label="exact C (this package)")
    a.semilogy(study.energy_t, np.abs(study.energy_thesis) + 1e-17, label="thesis' C (eq. 2.24)")
    a.set_xlabel("t (s)")
    a.set_ylabel("|E(t) - E(0)| / |E(0)|")
    a.set_title(f"Energy with u = 0 on the {study.config.params.shape.name} frame")
    a.legend()
    return fig


def admissible_c(study: Study) -> Figure:
    """Admissible ``c`` of the sine VHC (thesis Fig. 4.4) for the actual ball."""
    fig, ax = _fig(size=(9, 3.8))
    a = ax[0, 0]
    iv = study.interval
    if iv is None:
        _nothing(a, "not a sine-family VHC: no interval of c to scan")
        return fig
    a.step(iv.c_grid, iv.admissible.astype(float), where="mid", label="scan: thesis pattern holds")
    a.axvline(
        iv.exact_bounds[1], color="C1", label=f"exact closed form c < {iv.exact_bounds[1]:.4f}"
    )
    if iv.thesis_bounds is not None:
        a.axvline(
            iv.thesis_bounds[1],
            color="C2",
            ls="--",
            label=f"thesis 4.29 (R -> 0): c < {iv.thesis_bounds[1]:.3f}",
        )
    a.axvline(getattr(study.config.vhc, "c", math.nan), color="k", ls=":", label="configured c")
    a.set_xlabel("c")
    a.set_ylabel("admissible (1 = yes)")
    a.set_ylim(-0.1, 1.3)
    a.legend(loc="lower left")
    return fig


def reduced_coefficients(study: Study) -> Figure:
    """alpha, beta, gamma and gamma'/alpha with the equilibria (thesis Fig. 4.5-4.9)."""
    c = study.alpha_curve
    v = c["varphi"]
    fig, ax = _fig(2, 2, (12, 7))
    ax[0, 0].plot(v, c["alpha"] * 1e3)
    ax[0, 0].set_ylabel("alpha (1e-3 kg m^2)")
    ax[0, 1].plot(v, c["beta"] * 1e3)
    ax[0, 1].set_ylabel("beta (1e-3 kg m^2)")
    ax[1, 0].plot(v, c["gamma"] * 1e3)
    ax[1, 0].set_ylabel("gamma (1e-3 N m)")
    ax[1, 1].plot(v, c["gamma_prime"] / c["alpha"])
    ax[1, 1].set_ylabel("gamma' / alpha (1/s^2)")
    ax[1, 1].axhline(0, color="k", lw=0.8)
    for e in study.feasibility.equilibria:
        for k in range(3):
            x = e.varphi + (k - 1) * study.feasibility.period_varphi
            if v[0] <= x <= v[-1]:
                marker = "o" if e.kind == "centre" else "x"
                ax[1, 0].plot(x, 0, marker, color="C3", ms=9)
                ax[1, 1].plot(x, e.gamma_prime / e.alpha, marker, color="C3", ms=9)
    for a in ax.ravel():
        a.set_xlabel("varphi (rad)")
    ax[1, 0].set_title("o centre, x saddle")
    return fig


def vhc(study: Study) -> Figure:
    """The VHC and its derivatives (thesis Fig. 4.11)."""
    c = study.alpha_curve
    fig, ax = _fig()
    a = ax[0, 0]
    a.plot(c["varphi"], c["Theta"], label="Theta (rad)")
    a.plot(c["varphi"], c["Theta_prime"], label="Theta'")
    a.plot(c["varphi"], c["Theta_second"], label="Theta'' (1/rad)")
    a.set_xlabel("varphi (rad)")
    a.legend()
    return fig


def phase_portrait(study: Study) -> Figure:
    """Phase portrait of the reduced dynamics with the separatrix and the orbit (4.10, 4.13)."""
    fig, ax = _fig()
    a = ax[0, 0]
    pp = study.portrait
    if pp is None:
        _nothing(a, f"no phase portrait: {_why_no_orbit(study)}")
        return fig
    for curve in pp.curves:
        a.plot(pp.varphi, curve, color="0.6", lw=0.8)
        a.plot(pp.varphi, -curve, color="0.6", lw=0.8)
    a.plot(pp.varphi, pp.separatrix, "C1", label="separatrix (minimal launch)")
    a.plot(pp.varphi, pp.orbit, "C0", lw=2.2, label="nominal orbit")
    for e in study.feasibility.equilibria:
        for k in (-1, 0, 1):
            x = e.varphi + k * study.feasibility.period_varphi
            if pp.varphi[0] <= x <= pp.varphi[-1]:
                a.plot(x, 0, "o" if e.kind == "centre" else "x", color="C3", ms=8)
    a.set_xlabel("varphi (rad)")
    a.set_ylabel("varphi_dot (rad/s)")
    a.legend(loc="lower right")
    return fig


def orbit_forces(study: Study) -> Figure:
    """Torque and constraint forces along the nominal orbit (thesis Fig. 4.14-4.15)."""
    o = study.orbit
    if o is None:
        return _nothing_figure("Nominal orbit", f"no forces to draw: {_why_no_orbit(study)}")
    fig, ax = _fig(1, 2, (12, 4.4))
    ax[0, 0].plot(o.t, o.normal_force * 1e3, label="F_n")
    ax[0, 0].plot(o.t, o.friction_force * 1e3, label="F_s")
    ax[0, 0].set_xlabel("t (s)")
    ax[0, 0].set_ylabel("force (mN)")
    ax[0, 0].set_title(f"needs mu >= {o.friction_coefficient_required:.3f}")
    ax[0, 0].legend()
    ax[0, 1].plot(o.t, o.u * 1e3)
    ax[0, 1].set_xlabel("t (s)")
    ax[0, 1].set_ylabel("u (mN m)")
    ax[0, 1].set_title("Feed-forward torque (thesis eq. 4.4)")
    return fig


def open_loop(study: Study) -> Figure:
    """Open-loop feed-forward: VHC error, torque and normal force (thesis Fig. 4.16-4.20)."""
    r = study.open_loop
    if r is None:
        return _nothing_figure("Open loop", f"no open-loop run: {_why_no_orbit(study)}")
    fig, ax = _fig(1, 3, (14, 4.4))
    ax[0, 0].semilogy(r.t, np.abs(r.vhc_error) + 1e-16)
    ax[0, 0].axhline(0.1, color="k", ls=":")
    ax[0, 0].set_ylabel("|theta - Theta(varphi)| (rad)")
    ax[0, 1].plot(r.t, r.u * 1e3)
    ax[0, 1].set_ylabel("u (mN m)")
    ax[0, 2].plot(r.t, r.normal_force * 1e3)
    ax[0, 2].set_ylabel("F_n (mN)")
    for a in ax[0]:
        a.set_xlabel("t (s)")
    ax[0, 1].set_title(r.message, fontsize=10)
    return fig


def nominal_vs_simulated(study: Study) -> Figure:
    """Phase trajectory of the nominal orbit and of the open-loop run (thesis Fig. 4.22)."""
    fig, ax = _fig()
    a = ax[0, 0]
    if study.orbit is not None:
        a.plot(study.orbit.varphi, study.orbit.varphi_dot, lw=3, label="nominal (one period)")
    if study.open_loop is not None:
        a.plot(
            study.open_loop.varphi, study.open_loop.varphi_dot, "--", label="open-loop simulation"
        )
    if study.orbit is None and study.open_loop is None:
        _nothing(a, f"nothing to draw: {_why_no_orbit(study)}")
        return fig
    a.set_xlabel("varphi (rad)")
    a.set_ylabel("varphi_dot (rad/s)")
    a.legend()
    return fig


def stabilized(study: Study) -> Figure:
    """Transverse errors and torque of the ideal and the realistic stabilized runs."""
    fig, ax = _fig(2, 2, (13, 7.5))
    for col, (name, r) in enumerate(
        (("ideal loop", study.stabilized), ("realistic loop", study.realistic))
    ):
        if r is None or study.stabilizer is None:
            why = _why_no_orbit(study) if study.stabilizer is None else "the run did not run"
            for a in ax[:, col]:
                _nothing(a, f"no {name} run: {why}")
            continue
        finite = np.all(np.isfinite(r.states), axis=1)
        if not np.any(finite):
            for a in ax[:, col]:
                _nothing(a, f"the {name} run has no finite sample ({r.status}: {r.message})")
            continue
        ctl = study.stabilizer.controller
        xi = study.stabilizer.robot.dynamics.to_internal(r.states[finite])
        xp = ctl.transverse_internal(xi)
        for j, lab in enumerate(("|y| (rad)", "|y_dot| (rad/s)", "|I| (rad^2/s^2)")):
            ax[0, col].semilogy(r.t[finite], np.abs(xp[:, j]) + 1e-14, label=lab)
        ax[0, col].set_title(f"{name}: {r.status}")
        ax[0, col].legend()
        ax[1, col].plot(r.t, r.u * 1e3)
        ax[1, col].set_ylabel("u (mN m)")
        for a in ax[:, col]:
            a.set_xlabel("t (s)")
    return fig


def floquet(study: Study) -> Figure:
    """Closed-loop Floquet multipliers of the transverse system and the unit circle."""
    fig, ax = _fig(size=(5.5, 5.0))
    a = ax[0, 0]
    th = np.linspace(0, 2 * np.pi, 200)
    if study.stabilizer is None:
        _nothing(a, f"no stabilizer: {_why_no_orbit(study)}")
        return fig
    a.plot(np.cos(th), np.sin(th), "k", lw=0.8, gid="reference")
    m = study.stabilizer.design.floquet
    a.plot(m.real, m.imag, "x", ms=12, mew=2, color="C3")
    a.set_title(f"max |multiplier| = {np.max(np.abs(m)):.2e}")
    a.set_aspect("equal")
    a.set_xlabel("Re")
    a.set_ylabel("Im")
    return fig


#: Colour of each verdict in the Monte-Carlo figures ("lost": a run whose worker died).
VERDICT_COLOURS = {
    "held": "#2ca02c",
    "completed_not_held": "#ff7f0e",
    "torque_saturated": "#8c564b",
    "rolled_back": "#9467bd",
    "slipped": "#d62728",
    "contact_lost": "#17becf",
    "failed": "#000000",
    "lost": "#7f7f7f",
}
#: The three parts of the transverse error: label, unit.
PARTS = (("|y|", "rad"), ("|y_dot|", "rad/s"), ("|I|", "rad^2/s^2"))
#: Periods of the long run drawn against the phase.
LAST_PERIODS = 5
#: Time bins of the long run's envelopes (a 600 s run has 30 000 samples; a panel is
#: about 500 pixels wide).
ENVELOPE_BINS = 500
#: Smallest transverse error over its tolerance drawn: below, the error is irrelevant
#: (the start on the orbit would stretch the log axis over many decades).
ERROR_FLOOR = 1e-3


def _why_no_recommended(study: Study) -> str:
    rec = study.recommended
    if rec is None:
        return "the recommended motion was not designed"
    if rec.config is None:
        return f"no recommended motion: {rec.design.message}"
    return "the recommended motion did not run"


def _motion_label(config: Any) -> str:
    """``sine (c = 0.2908), 8.08 rad/s``: the VHC and launch speed of ``config``."""
    v = config.vhc.to_config()
    params = ", ".join(f"{k} = {val:.4g}" for k, val in v.items() if isinstance(val, float))
    family = v.get("family", type(config.vhc).__name__)
    return f"{family} ({params}), {config.launch.varphi_dot:.3g} rad/s"


def _monte_carlo(rr: Any, title: str, why_absent: str) -> Figure:
    """Each run's last-period maxima over the tolerances, per part, and the verdicts."""
    from butterfly_robot.simulation.verdict import VERDICTS

    if rr is None or not (rr.runs or rr.lost):
        return _nothing_figure(title, why_absent if rr is None else "the study has no runs")
    fig, ax = _fig(1, 4, (17, 5.2))
    verdicts = [r.verdict for r in rr.runs] + ["lost"] * len(rr.lost)
    ratios = np.array(
        [r.hold_ratios() for r in rr.runs] + [(math.inf,) * 3] * len(rr.lost), dtype=float
    ).reshape(-1, 3)
    n = len(verdicts)
    hf = rr.hold_factor()
    finite = ratios[np.isfinite(ratios) & (ratios > 0)]
    marks = [1.0] + ([hf.k99] if math.isfinite(hf.k99) else [])
    lo = min(0.1, min([*marks, *finite.tolist()]) / 2)
    hi = max(10.0, max([*marks, *finite.tolist()]) * 3)
    frac = np.arange(1, n + 1) / n  # the k-th smallest is at fraction k/n of the runs
    kinds = [v for v in (*VERDICTS, "lost") if v in verdicts]
    for j, (part, _unit) in enumerate(PARTS):
        a = ax[0, j]
        order = np.argsort(ratios[:, j], kind="stable")  # inf (off the orbit) sorts last
        r_sorted = ratios[order, j]
        v_sorted = np.array(verdicts, dtype=object)[order]
        for v in kinds:
            on = (v_sorted == v) & np.isfinite(r_sorted)
            off = (v_sorted == v) & ~np.isfinite(r_sorted)
            colour = VERDICT_COLOURS.get(v, "0.5")
            if np.any(on):
                a.scatter(frac[on], np.maximum(r_sorted[on], lo), s=16, color=colour, zorder=3)
            if np.any(off):
                # Off the orbit: no last period to measure; drawn at the top edge.
                a.scatter(
                    frac[off],
                    np.ones(int(np.sum(off))),
                    s=28,
                    marker="^",
                    color=colour,
                    transform=a.get_xaxis_transform(),
                    clip_on=False,
                    zorder=3,
                )
        a.set_yscale("log")
        _decades_only(a)
        a.set_ylim(lo, hi)
        a.set_xlim(0, 1.02)
        a.axhline(1.0, color="k", lw=1.2)
        a.axvline(0.99, color="0.4", ls=":", lw=1.2)
        if math.isfinite(hf.k99):
            a.axhline(hf.k99, color="C3", ls="--", lw=1.4)
        p99 = hf.p99[("y", "y_dot", "I")[j]]
        a.set_title(f"{part}: p99 = {p99:.3g} x tolerance", fontsize=12)
        a.set_xlabel("fraction of the runs (sorted)")
        a.set_ylabel(f"last-period max {part} / tolerance")
    counts = rr.verdicts()
    names = [v for v in (*VERDICTS, "lost") if v in VERDICTS or counts.get(v)]
    bars = ax[0, 3].barh(
        names,
        [counts.get(v, 0) for v in names],
        color=[VERDICT_COLOURS.get(v, "0.5") for v in names],
    )
    ax[0, 3].bar_label(bars, padding=2)
    ax[0, 3].invert_yaxis()
    ax[0, 3].set_xlabel("runs")
    ax[0, 3].set_title("runs per verdict")
    ax[0, 3].set_xlim(0, max(counts.values(), default=1) * 1.2 + 0.5)
    handles: list[Any] = []
    for v in kinds:
        k = verdicts.count(v)
        on_orbit = v in ("held", "completed_not_held")
        label = f"{v} ({k})" + ("" if on_orbit else ": off the orbit, drawn at the top edge")
        handles.append(
            matplotlib.lines.Line2D(
                [],
                [],
                ls="",
                marker="o" if on_orbit else "^",
                color=VERDICT_COLOURS[v],
                label=label,
            )
        )
    handles.append(matplotlib.lines.Line2D([], [], color="k", label="tolerance (1)"))
    handles.append(matplotlib.lines.Line2D([], [], color="0.4", ls=":", label="99 % of the runs"))
    k99 = f"{hf.k99:.3g}" if math.isfinite(hf.k99) else "inf (more than 1 % off the orbit)"
    handles.append(
        matplotlib.lines.Line2D([], [], color="C3", ls="--", label=f"hold factor k99 = {k99}")
    )
    fig.legend(handles=handles, loc="outside lower center", ncols=4)
    k50 = f"{hf.k50:.3g}" if math.isfinite(hf.k50) else "inf"
    fig.suptitle(
        f"{title}: {n} runs of {rr.spec.duration:g} s, {hf.within} held "
        f"({rr.success_rate:.0%}); k99 = {k99.split(' ')[0]}, k50 = {k50}"
    )
    return fig


def _envelope(t: np.ndarray, v: np.ndarray, bins: int) -> tuple[np.ndarray, ...]:
    """``(t, min, max)`` of ``v`` over ``bins`` consecutive groups of samples."""
    if len(t) <= 2 * bins:
        return t, v, v
    start = np.linspace(0, len(t), bins + 1).astype(int)[:-1]
    return t[start], np.fmin.reduceat(v, start), np.fmax.reduceat(v, start)


def _long_run(run: Any, stab: Any, config: Any, orbit: Any, title: str, why_absent: str) -> Figure:
    """The long realistic run over time, and over its last periods against the phase."""
    from butterfly_robot.simulation.verdict import judge, transverse_error

    if run is None or stab is None:
        return _nothing_figure(title, why_absent)
    launch = (config.launch.varphi, config.launch.varphi_dot)
    verdict = run.metadata.get("verdict") or judge(run, stab.reduced, launch, config.hold).to_dict()
    if np.sum(np.all(np.isfinite(run.states), axis=1)) < 2:
        return _nothing_figure(
            title,
            f"the run ended at t = {run.t[-1]:.4g} s ({verdict['verdict']}: {run.message}) "
            "before two finite samples: nothing to draw over time",
        )
    fig, ax = _fig(2, 3, (17, 8.4))
    limits = np.array(list(verdict["hold_limits"].values()), dtype=float)
    err = np.abs(transverse_error(run.states, stab.reduced, launch)) / limits
    loop = run.metadata.get("loop") or {}
    mu = loop.get("mu") or config.hardware.friction_coefficient
    torque_limit = loop.get("torque_limit") or config.hardware.torque_limit
    window = config.control.friction_limit
    with np.errstate(divide="ignore", invalid="ignore"):
        need = np.where(run.normal_force > 0, np.abs(run.friction_force) / run.normal_force, np.inf)
    t = np.asarray(run.t, dtype=float)
    u = np.asarray(run.u, dtype=float) * 1e3
    # Over time: envelopes of the samples (a long run has more samples than pixels).
    for j, (part, _unit) in enumerate(PARTS):
        tc, _, hi = _envelope(t, err[:, j], ENVELOPE_BINS)
        ax[0, 0].semilogy(
            tc, np.maximum(hi, ERROR_FLOOR), lw=1.0, label=f"{part} / {limits[j]:.3g}"
        )
    ax[0, 0].set_ylabel("transverse error / tolerance")
    tc, lo_u, hi_u = _envelope(t, u, ENVELOPE_BINS)
    ax[0, 1].fill_between(tc, lo_u, hi_u, color="C0", alpha=0.6, lw=0.5, label="u (range)")
    ax[0, 1].set_ylabel("u (mN m)")
    tc, _, hi_n = _envelope(t, np.minimum(need, 10.0), ENVELOPE_BINS)
    ax[0, 2].plot(tc, hi_n, color="C0", lw=1.0, label="friction need |F_s| / F_n")
    ax[0, 2].set_ylabel("|F_s| / F_n")
    for a in ax[0]:
        a.set_xlabel("t (s)")
    # Over the last periods, against the phase of the orbit.
    period = stab.reduced.period
    direction = 1.0 if launch[1] >= 0 else -1.0
    advance = (run.states[:, 1] - launch[0]) * direction
    finite = np.isfinite(advance)
    last = advance[finite][-1] if np.any(finite) else 0.0
    sel = finite & (advance >= last - LAST_PERIODS * period)
    phase = np.mod(advance, period)
    # A break (NaN) where the phase wraps, so each period is its own line.
    wrap = np.concatenate([[False], np.diff(phase[sel]) < 0])

    def periods(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        x, y = phase[sel].astype(float), v[sel].astype(float)
        x[wrap] = np.nan
        return x, y

    covered = (last - advance[finite][0]) / period
    span = (
        f"the last {LAST_PERIODS} periods"
        if covered >= LAST_PERIODS
        else f"the whole run, {covered:.2g} periods"
    )
    for j, (part, _unit) in enumerate(PARTS):
        x, y = periods(err[:, j])
        ax[1, 0].semilogy(x, np.maximum(y, ERROR_FLOOR), lw=1.0, color=f"C{j}", label=part)
    x, y = periods(u)
    ax[1, 1].plot(x, y, color="C0", lw=1.0, label="u, the run")
    x, y = periods(np.minimum(need, 10.0))
    ax[1, 2].plot(x, y, color="C0", lw=1.0, label="friction need, the run")
    if orbit is not None:
        ph = np.mod((orbit.varphi - launch[0]) * direction, period)
        k = np.argsort(ph)
        with np.errstate(divide="ignore", invalid="ignore"):
            nominal = np.abs(orbit.friction_force) / orbit.normal_force
        ax[1, 1].plot(ph[k], orbit.u[k] * 1e3, "k--", lw=1.2, label="nominal orbit")
        ax[1, 2].plot(ph[k], nominal[k], "k--", lw=1.2, label="nominal orbit")
    ax[1, 0].set_ylabel("transverse error / tolerance")
    ax[1, 1].set_ylabel("u (mN m)")
    ax[1, 2].set_ylabel("|F_s| / F_n")
    for a in ax[1]:
        a.set_xlabel(f"phase: varphi - varphi0 mod {period:.4g} (rad); {span}")
    for a in ax[:, 0]:
        a.axhline(1.0, color="k", lw=1.2, label="tolerance")
        a.set_ylim(bottom=ERROR_FLOOR)
        _decades_only(a)
    for a in ax[:, 1]:
        for sign in (1, -1):
            a.axhline(sign * torque_limit * 1e3, color="C3", lw=1.2)
        a.plot([], [], color="C3", label=f"torque limit ±{torque_limit * 1e3:g} mN m")
    for a in ax[:, 2]:
        a.axhline(mu, color="C3", lw=1.2, label=f"friction available mu = {mu:g}")
        if window is not None:
            a.axhline(window, color="C2", ls="--", lw=1.2, label=f"torque law's window {window:g}")
    for a in ax.ravel():
        a.legend(loc="upper right", fontsize=9)
    m = verdict["last_period_max_abs"]
    fig.suptitle(
        f"{title}: {t[-1]:g} s, {verdict['verdict']} (last period max |y| {m['y_rad']:.3g} rad, "
        f"|y_dot| {m['y_dot_rad_s']:.3g} rad/s, |I| {m['I_rad2_s2']:.3g} rad^2/s^2)"
    )
    return fig


def configured_long_run(study: Study) -> Figure:
    """The configured motion's realistic run: transverse error, torque and friction."""
    why = _why_no_orbit(study) if study.stabilizer is None else "the realistic run did not run"
    return _long_run(
        study.realistic,
        study.stabilizer,
        study.config,
        study.orbit,
        f"Configured motion, {_motion_label(study.config)}, realistic run",
        f"no realistic run: {why}",
    )


def recommended_long_run(study: Study) -> Figure:
    """The recommended motion's long realistic run: transverse error, torque, friction."""
    rec = study.recommended
    cfg = rec.config if rec is not None else None
    label = _motion_label(cfg) if cfg is not None else "none"
    return _long_run(
        study.recommended_realistic,
        study.recommended_stabilizer,
        cfg,
        study.recommended_orbit,
        f"Recommended motion, {label}, realistic run",
        f"no long run: {_why_no_recommended(study)}",
    )


def configured_monte_carlo(study: Study) -> Figure:
    """The configured motion's Monte-Carlo: every run against the tolerances."""
    why = _why_no_orbit(study) if study.stabilizer is None else "the Monte-Carlo did not run"
    return _monte_carlo(
        study.robustness, "Configured motion, realistic Monte-Carlo", f"no Monte-Carlo: {why}"
    )


def recommended_monte_carlo(study: Study) -> Figure:
    """The recommended motion's Monte-Carlo: every run against the tolerances."""
    return _monte_carlo(
        study.recommended_robustness,
        "Recommended motion, realistic Monte-Carlo",
        f"no Monte-Carlo: {_why_no_recommended(study)}",
    )


def motions_side_by_side(study: Study) -> Figure:
    """The nominal orbits of both motions in the phase plane with the saddles, and their
    friction need and torque over one period against the ``[hardware]`` limits."""
    hw = study.config.hardware
    rec = study.recommended
    # (name, orbit, feasibility, config, colour, why it is missing)
    motions: list[tuple[str, Any, Any, Any, str, str]] = [
        ("configured", study.orbit, study.feasibility, study.config, "C0", _why_no_orbit(study)),
        (
            "recommended",
            study.recommended_orbit,
            study.recommended_feasibility,
            rec.config if rec is not None else None,
            "C1",
            _why_no_recommended(study),
        ),
    ]
    drawn = [m for m in motions if m[1] is not None and m[3] is not None]
    if not drawn:
        return _nothing_figure(
            "The configured and the recommended motion",
            f"no orbit of either motion to compare: configured, {motions[0][5]}; "
            f"recommended, {motions[1][5]}",
        )
    fig, ax = _fig(1, 3, (17, 5.0))
    for name, o, fe, cfg, colour, _ in drawn:
        label = f"{name}: {_motion_label(cfg)}"
        x = o.varphi - cfg.launch.varphi
        ax[0, 0].plot(o.varphi, o.varphi_dot, color=colour, lw=2.0, label=label)
        if fe is not None:
            lo, hi = float(np.min(o.varphi)), float(np.max(o.varphi))
            for e in fe.equilibria:
                if e.kind != "saddle":
                    continue
                for k in range(-2, 3):
                    v = e.varphi + k * fe.period_varphi
                    if lo - 1e-9 <= v <= hi + 1e-9:
                        ax[0, 0].plot(v, 0.0, "x", color=colour, ms=11, mew=2.5)
        with np.errstate(divide="ignore", invalid="ignore"):
            need = np.abs(o.friction_force) / o.normal_force
        ax[0, 1].plot(
            x,
            need,
            color=colour,
            lw=1.8,
            label=f"{name}: max {o.friction_coefficient_required:.3g}",
        )
        ax[0, 2].plot(
            x,
            o.u * 1e3,
            color=colour,
            lw=1.8,
            label=f"{name}: peak {np.max(np.abs(o.u)) * 1e3:.3g}",
        )
    ax[0, 0].plot([], [], "x", color="0.3", ms=9, mew=2, label="saddles (varphi_dot = 0)")
    ax[0, 0].set_xlabel("varphi (rad)")
    ax[0, 0].set_ylabel("varphi_dot (rad/s)")
    ax[0, 0].set_title("nominal orbits, one period")
    missing = [m for m in motions if m not in drawn]
    for m in missing:
        ax[0, 0].text(
            0.02, 0.02, f"{m[0]}: {m[5]}", transform=ax[0, 0].transAxes, fontsize=9, color="0.3"
        )
    ax[0, 1].axhline(
        hw.friction_coefficient, color="C3", lw=1.2, label=f"mu = {hw.friction_coefficient:g}"
    )
    ax[0, 1].axhline(
        hw.friction_coefficient - hw.friction_margin,
        color="C3",
        ls="--",
        lw=1.2,
        label=f"mu - margin = {hw.friction_coefficient - hw.friction_margin:g}",
    )
    ax[0, 1].set_ylabel("friction need |F_s| / F_n")
    ax[0, 1].set_title("[hardware] friction")
    for sign in (1, -1):
        ax[0, 2].axhline(sign * hw.torque_limit * 1e3, color="C3", lw=1.2)
    ax[0, 2].plot([], [], color="C3", label=f"torque limit ±{hw.torque_limit * 1e3:g} mN m")
    ax[0, 2].set_ylabel("feed-forward torque u (mN m)")
    ax[0, 2].set_title("[hardware] torque")
    for a in ax[0, 1:]:
        a.set_xlabel("varphi - varphi0 (rad), one period")
    for a in ax[0]:
        a.legend(loc="best", fontsize=9)
    return fig


#: Name (file stem) -> figure function, in page order.
FIGURES: dict[str, Callable[[Study], Figure]] = {
    "frame_shapes_and_ball_paths": shapes,
    "ball_centre_angle_g_of_phi": g_of_phi,
    "phi_equals_varphi_assumption_error": assumption,
    "circle_validation_general_vs_closed_form": circle_validation,
    "energy_drift_exact_vs_thesis_coriolis": energy_drift,
    "admissible_c_sine_vhc": admissible_c,
    "reduced_dynamics_alpha_beta_gamma": reduced_coefficients,
    "vhc_and_derivatives": vhc,
    "phase_portrait": phase_portrait,
    "nominal_orbit_forces_and_torque": orbit_forces,
    "open_loop_response": open_loop,
    "nominal_vs_open_loop_phase": nominal_vs_simulated,
    "stabilized_transverse_error_and_torque": stabilized,
    "floquet_multipliers": floquet,
    "configured_motion_long_realistic_run": configured_long_run,
    "configured_motion_monte_carlo": configured_monte_carlo,
    "configured_vs_recommended_motion": motions_side_by_side,
    "recommended_motion_long_realistic_run": recommended_long_run,
    "recommended_motion_monte_carlo": recommended_monte_carlo,
}
#: The figures that show the recommended motion: drawn once it has run (the others are
#: drawn from the configured motion's study, beside the recommended motion's runs).
NEEDS_RECOMMENDED = frozenset(
    {
        "configured_vs_recommended_motion",
        "recommended_motion_long_realistic_run",
        "recommended_motion_monte_carlo",
    }
)
