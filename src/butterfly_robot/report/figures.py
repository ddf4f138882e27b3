"""Figures of the study; each function returns a :class:`matplotlib.figure.Figure`.

They take a :class:`~butterfly_robot.report.study.Study` (or the objects named in
their signature), so they work in a notebook as well as in ``reproduce``. Axes are
labelled with units and fonts are sized for print.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import matplotlib

matplotlib.use("Agg")  # headless: figures are written to files or shown by the caller

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.figure import Figure

from butterfly_robot.report.study import Study

__all__ = ["FIGURES", "style"]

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
        a.text(0.5, 0.5, "not a sine-family VHC", ha="center", transform=a.transAxes)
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
        a.text(0.5, 0.5, "the launch does not roll one way", ha="center", transform=a.transAxes)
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
    fig, ax = _fig(1, 2, (12, 4.4))
    o = study.orbit
    if o is None:
        return fig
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
    fig, ax = _fig(1, 3, (14, 4.4))
    r = study.open_loop
    if r is None:
        return fig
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
            continue
        ctl = study.stabilizer.controller
        xi = study.stabilizer.robot.dynamics.to_internal(r.states)
        xp = ctl.transverse_internal(xi)
        for j, lab in enumerate(("|y| (rad)", "|y_dot| (rad/s)", "|I| (rad^2/s^2)")):
            ax[0, col].semilogy(r.t, np.abs(xp[:, j]) + 1e-14, label=lab)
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
    a.plot(np.cos(th), np.sin(th), "k", lw=0.8)
    if study.stabilizer is not None:
        m = study.stabilizer.design.floquet
        a.plot(m.real, m.imag, "x", ms=12, mew=2, color="C3")
        a.set_title(f"max |multiplier| = {np.max(np.abs(m)):.2e}")
    a.set_aspect("equal")
    a.set_xlabel("Re")
    a.set_ylabel("Im")
    return fig


def robustness(study: Study) -> Figure:
    """Histogram of the final transverse error |I| over the Monte-Carlo runs."""
    fig, ax = _fig(size=(8, 4.4))
    a = ax[0, 0]
    rr = study.robustness
    if rr is None:
        return fig
    ok = [abs(r.transverse_error_final[2]) for r in rr.runs if r.success]
    if ok:
        a.hist(np.log10(np.array(ok) + 1e-16), bins=15)
    a.set_xlabel("log10 |I| at the end (rad^2/s^2)")
    a.set_ylabel("runs")
    a.set_title(f"{len(rr.runs)} runs, success rate {rr.success_rate:.0%}")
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
    "robustness_histogram": robustness,
}
