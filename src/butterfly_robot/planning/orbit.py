"""The nominal rolling orbit under a VHC, sampled over one period.

The reduced dynamics are integrated in time from ``(varphi0, varphi_dot0)`` (DOP853,
rtol 1e-12) until ``varphi`` has advanced by one period ``P`` (pi on symmetric
frames), located by root finding. Along it ``theta = Theta(varphi)``,
``theta_dot = Theta' varphi_dot``, the torque of thesis eq. 4.4 and the constraint
forces of the full model are evaluated.

The extremes of the summary (peak torque, friction need, smallest ``F_n``, speed
range) are not the largest samples: each candidate peak of the samples is refined on
the integrator's dense solution by a zoom of a few vectorized rounds, so they do not
depend on ``points``. The samples miss a peak by ``O(h^2)``: 1.2e-3 of
the friction need on the defaults at 501 points.
"""

from __future__ import annotations

import csv
import io
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.integrate import solve_ivp

from butterfly_robot._checks import integer
from butterfly_robot._version import __version__
from butterfly_robot.errors import ConvergenceError
from butterfly_robot.io import atomic_write_json, atomic_write_text
from butterfly_robot.planning.reduced import ReducedDynamics

__all__ = ["CSV_COLUMNS", "NominalOrbit", "PhasePortrait", "nominal_orbit", "phase_portrait"]

FloatArray = NDArray[np.float64]

#: Column names of the exported orbit (units in the names).
CSV_COLUMNS = (
    "t_s",
    "theta_rad",
    "varphi_rad",
    "theta_dot_rad_s",
    "varphi_dot_rad_s",
    "u_Nm",
    "normal_force_N",
    "friction_force_N",
)
#: Integration tolerance of the reduced dynamics.
ORBIT_RTOL = 1e-12
#: Longest time searched for one period (s) before giving up.
MAX_PERIOD_S = 600.0
#: Points per bracket and rounds of the zoom that refines each peak (see
#: ``_refined_extremes``): the last points are 1/512 of a sample spacing apart.
ZOOM_POINTS = 17
ZOOM_ROUNDS = 4
#: Local maxima of the samples within this fraction of the signal's range below the
#: largest one are refined too (another peak may be the true maximum).
PEAK_CANDIDATES = 1e-2


@dataclass(frozen=True)
class NominalOrbit:
    """One period of the nominal orbit, sampled at ``N`` uniform times (arrays ``(N,)``).

    Attributes
    ----------
    period : float
        T (s): time for varphi to advance by ``period_varphi``.
    t, theta, varphi, theta_dot, varphi_dot, varphi_dd, u, normal_force, friction_force
        Samples (s, rad, rad/s, rad/s^2, N m, N).
    friction_coefficient_required : float
        ``max |F_s| / F_n`` (inf if the ball leaves the frame).
    stays_on_frame : bool
        ``F_n > 0`` at every sample.
    end_state : ndarray, shape (2,)
        ``(varphi, varphi_dot)`` at t = T from the integration (periodicity check).
    extremes : dict
        Refined extremes on the dense solution, keys of :meth:`summary`
        (``varphi_dot_min_rad_s``, ..., ``torque_peak_Nm``, ``friction_coefficient_required``);
        empty for an orbit built from samples only.
    """

    period: float
    period_varphi: float
    t: FloatArray
    theta: FloatArray
    varphi: FloatArray
    theta_dot: FloatArray
    varphi_dot: FloatArray
    varphi_dd: FloatArray
    u: FloatArray
    normal_force: FloatArray
    friction_force: FloatArray
    end_state: FloatArray
    extremes: dict[str, float] = field(default_factory=dict)

    @property
    def states(self) -> FloatArray:
        """``(N, 4)`` public states ``(theta, varphi, theta_dot, varphi_dot)``."""
        return np.stack([self.theta, self.varphi, self.theta_dot, self.varphi_dot], axis=1)

    @property
    def stays_on_frame(self) -> bool:
        return bool(np.all(self.normal_force > 0))

    @property
    def friction_coefficient_required(self) -> float:
        if not self.stays_on_frame:
            return math.inf
        return self.extremes.get(
            "friction_coefficient_required",
            float(np.max(np.abs(self.friction_force) / self.normal_force)),
        )

    @property
    def torque_peak(self) -> float:
        """``max |u|`` over the orbit (N m)."""
        return self.extremes.get("torque_peak_Nm", float(np.max(np.abs(self.u))))

    def summary(self) -> dict[str, Any]:
        """The orbit's key numbers (units in the keys); extremes refined (module doc)."""
        sampled = {
            "varphi_dot_min_rad_s": float(np.min(self.varphi_dot)),
            "varphi_dot_max_rad_s": float(np.max(self.varphi_dot)),
            "theta_dot_min_rad_s": float(np.min(self.theta_dot)),
            "theta_dot_max_rad_s": float(np.max(self.theta_dot)),
            "normal_force_min_N": float(np.min(self.normal_force)),
        }
        return {
            "period_s": self.period,
            **{k: self.extremes.get(k, v) for k, v in sampled.items()},
            "friction_coefficient_required": self.friction_coefficient_required,
            "torque_peak_Nm": self.torque_peak,
            "stays_on_frame": self.stays_on_frame,
        }

    def columns(self) -> dict[str, FloatArray]:
        return dict(
            zip(
                CSV_COLUMNS,
                (
                    self.t,
                    self.theta,
                    self.varphi,
                    self.theta_dot,
                    self.varphi_dot,
                    self.u,
                    self.normal_force,
                    self.friction_force,
                ),
                strict=True,
            )
        )

    def to_csv(self, path: str | os.PathLike[str]) -> None:
        """Write the samples as CSV with the :data:`CSV_COLUMNS` header (atomically)."""
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(CSV_COLUMNS)
        cols = self.columns()
        for i in range(len(self.t)):
            w.writerow([repr(float(cols[c][i])) for c in CSV_COLUMNS])
        atomic_write_text(Path(path), buf.getvalue())

    def to_json(self, path: str | os.PathLike[str], metadata: dict[str, Any] | None = None) -> None:
        """Write summary, metadata and samples (lists per column) as JSON (atomically)."""
        data = {
            "package_version": __version__,
            "summary": self.summary(),
            "metadata": metadata or {},
            "columns": {k: v.tolist() for k, v in self.columns().items()},
        }
        atomic_write_json(Path(path), data)


def _reduced_solution(
    reduced: ReducedDynamics, varphi0: float, varphi_dot0: float, t_max: float
) -> Any:
    geo = reduced.dynamics.geometry
    phi0 = float(geo.phi_from_varphi(varphi0))
    direction = 1.0 if varphi_dot0 >= 0 else -1.0
    phi_end = float(geo.phi_from_varphi(varphi0 + direction * reduced.period))
    p = reduced.parameter_values

    f_rhs = reduced.fast("reduced_rhs")

    def rhs(t: float, y: FloatArray) -> FloatArray:
        return f_rhs(y[0], y[1], p)

    def done(t: float, y: FloatArray) -> float:
        return y[0] - phi_end

    done.terminal = True  # type: ignore[attr-defined]

    def stopped(t: float, y: FloatArray) -> float:
        return y[1]

    stopped.terminal = True  # type: ignore[attr-defined]
    return solve_ivp(
        rhs,
        (0.0, t_max),
        [phi0, varphi_dot0],
        method="DOP853",
        rtol=ORBIT_RTOL,
        atol=ORBIT_RTOL,
        dense_output=True,
        events=[done, stopped],
    )


#: Bounds of the number of orbit samples.
POINTS_MIN, POINTS_MAX = 51, 1_000_001


def nominal_orbit(
    reduced: ReducedDynamics, varphi0: float, varphi_dot0: float, points: int = 501
) -> NominalOrbit:
    """Compute one period of the rolling orbit through ``(varphi0, varphi_dot0)``.

    Parameters
    ----------
    reduced : ReducedDynamics
    varphi0, varphi_dot0 : float
        Launch (rad, rad/s); ``varphi_dot0 != 0``.
    points : int
        Samples, uniform in time over ``[0, T]`` (both ends included), in
        ``[POINTS_MIN, POINTS_MAX]``: peaks are taken over the samples, and fewer than 51
        miss them by far.

    Raises
    ------
    ConvergenceError
        The launch does not roll one way (the ball stops and turns back) or the
        integration fails.
    """
    points = integer("points", points, lo=POINTS_MIN, hi=POINTS_MAX, error=ValueError)
    if varphi_dot0 == 0 or not math.isfinite(varphi_dot0):
        raise ValueError(f"`varphi_dot0` must be finite and non-zero, got {varphi_dot0!r}")
    sol = _reduced_solution(reduced, varphi0, varphi_dot0, MAX_PERIOD_S)
    if not sol.success:
        raise ConvergenceError(f"reduced dynamics integration failed: {sol.message}")
    if len(sol.t_events[0]) == 0:
        raise ConvergenceError(
            f"the launch varphi_dot0 = {varphi_dot0} rad/s at varphi0 = {varphi0} rad does not "
            "roll one way (varphi_dot reaches zero); launch faster than the minimal speed "
            "of the feasibility report"
        )
    period = float(sol.t_events[0][0])
    t = np.linspace(0.0, period, points)
    geo = reduced.dynamics.geometry
    end_phi, end_vd = sol.y_events[0][0]

    def along(times: FloatArray, exact_end: bool = False) -> dict[str, Any]:
        y = sol.sol(times)
        phi, vd = y[0], y[1]
        if exact_end:
            phi[-1], vd[-1] = end_phi, end_vd
        c = reduced.coefficients_phi(phi)
        theta_dot = c["Theta_prime"] * vd
        xi = np.stack([c["Theta"], phi, theta_dot, vd], axis=1)
        u = reduced.feedforward_internal(xi)
        x = np.stack([c["Theta"], c["varphi"], theta_dot, vd], axis=1)
        fn, fs = reduced.dynamics.constraint_forces(x, u)
        return {"c": c, "phi": phi, "vd": vd, "theta_dot": theta_dot, "u": u, "fn": fn, "fs": fs}

    q = along(t, exact_end=True)
    c, vd = q["c"], q["vd"]
    vdd = -(c["beta"] * vd**2 + c["gamma"]) / c["alpha"]
    extremes = _refined_extremes(along, t, q)
    return NominalOrbit(
        period=period,
        period_varphi=reduced.period,
        t=t,
        theta=c["Theta"],
        varphi=c["varphi"],
        theta_dot=q["theta_dot"],
        varphi_dot=vd,
        varphi_dd=vdd,
        u=q["u"],
        normal_force=q["fn"],
        friction_force=q["fs"],
        end_state=np.array([float(geo.g(end_phi)), float(end_vd)]),
        extremes=extremes,
    )


#: The refined extremes: summary key, signal, sign (+1 largest value, -1 smallest).
_EXTREMES: tuple[tuple[str, str, float], ...] = (
    ("varphi_dot_min_rad_s", "vd", -1.0),
    ("varphi_dot_max_rad_s", "vd", 1.0),
    ("theta_dot_min_rad_s", "theta_dot", -1.0),
    ("theta_dot_max_rad_s", "theta_dot", 1.0),
    ("normal_force_min_N", "fn", -1.0),
)


def _signals(q: dict[str, Any]) -> dict[str, FloatArray]:
    out = {k: q[k] for k in ("vd", "theta_dot", "fn", "u")}
    with np.errstate(divide="ignore", invalid="ignore"):
        out["ratio"] = q["fs"] / q["fn"]
    return out


def _candidates(samples: FloatArray, sign: float) -> NDArray[np.intp]:
    """Indices of the local maxima of ``sign * samples`` (periodic, the last sample is
    the first phase again) within :data:`PEAK_CANDIDATES` of the range of the largest."""
    z = sign * samples[:-1]
    best = float(np.max(z))
    floor = best - PEAK_CANDIDATES * max(float(np.ptp(z)), abs(best), 1e-300)
    local = (z >= np.roll(z, 1)) & (z >= np.roll(z, -1)) & (z >= floor)
    return np.flatnonzero(local)


def _refined_extremes(along: Any, t: FloatArray, q: dict[str, Any]) -> dict[str, float]:
    """Each candidate peak zoomed in on the dense solution, all signals at once.

    A round evaluates :data:`ZOOM_POINTS` times across each candidate's bracket (one
    vectorized evaluation for all of them), keeps the best point, and narrows the bracket
    four-fold around it. After :data:`ZOOM_ROUNDS` rounds the points are 1/512 of a
    sample spacing apart; the vertex of the parabola through the best of them and its
    neighbours then errs by O(spacing^3), far below 1e-12 relative on the orbits here
    (a vertex of coarser points could overshoot, so only the last is used).
    """
    period = float(t[-1])
    h = period / (t.size - 1)
    sig = _signals(q)
    wanted = [(key, name, sign) for key, name, sign in _EXTREMES]
    wanted += [("torque_peak_Nm", "u", 1.0), ("torque_peak_Nm", "u", -1.0)]
    friction = bool(np.all(q["fn"] > 0))
    if friction:
        wanted += [("friction_coefficient_required", "ratio", s) for s in (1.0, -1.0)]
    # One bracket per (wanted entry, candidate): its entry, centre time and best value.
    brackets = [
        (w, i) for w, (_, name, sign) in enumerate(wanted) for i in _candidates(sig[name], sign)
    ]
    owner = np.array([w for w, _ in brackets])
    c = np.array([float(t[i]) for _, i in brackets])
    best = np.array([wanted[w][2] * sig[wanted[w][1]][i] for w, i in brackets])
    width = np.full(c.size, h)
    grid = np.linspace(-1.0, 1.0, ZOOM_POINTS)
    rows = np.arange(c.size)
    for last in [False] * (ZOOM_ROUNDS - 1) + [True]:
        times = (c[:, None] + width[:, None] * grid[None, :]) % period
        vals = _signals(along(times.ravel()))
        z = np.stack(
            [wanted[w][2] * vals[wanted[w][1]].reshape(times.shape)[k] for k, w in enumerate(owner)]
        )
        j = np.clip(np.argmax(z, axis=1), 1, ZOOM_POINTS - 2)
        best = np.maximum(best, z.max(axis=1))
        if last:
            # The vertex only on the finest points: a coarse parabola may overshoot the peak.
            y0, y1, y2 = z[rows, j - 1], z[rows, j], z[rows, j + 1]
            curv = y0 - 2 * y1 + y2
            ok = curv < 0
            best[ok] = np.maximum(best[ok], y1[ok] - (y0[ok] - y2[ok]) ** 2 / (8 * curv[ok]))
        c = c + width * grid[j]
        width = width * (grid[1] - grid[0]) * 2
    out: dict[str, float] = {}
    for w, (key, _, sign) in enumerate(wanted):
        # The largest of sign * signal; a peak of |signal| is the larger of its two sides.
        value = float(np.max(best[owner == w]))
        if key in ("torque_peak_Nm", "friction_coefficient_required"):
            out[key] = max(out.get(key, -math.inf), value)
        else:
            out[key] = sign * value
    if not (friction and out["normal_force_min_N"] > 0):
        out.pop("friction_coefficient_required", None)
    return out


@dataclass(frozen=True)
class PhasePortrait:
    """Level curves of the reduced dynamics in ``(varphi, varphi_dot)`` over a period.

    ``curves[k]`` holds ``varphi_dot`` on ``varphi`` for ``speeds[k]`` (NaN where that
    level set does not reach). ``separatrix`` is the level set through the saddle.
    """

    varphi: FloatArray
    speeds: FloatArray
    curves: FloatArray  # (K, N)
    separatrix: FloatArray
    orbit_speed: float
    orbit: FloatArray


def phase_portrait(
    reduced: ReducedDynamics,
    varphi0: float,
    varphi_dot0: float,
    min_speed: float,
    levels: int = 9,
    points: int = 721,
) -> PhasePortrait:
    """Phase portrait data around the chosen orbit (plotting comes with the report)."""
    v = np.linspace(varphi0 - reduced.period, varphi0 + reduced.period, points)
    speeds = np.linspace(0.2 * max(min_speed, 0.1), 1.6 * max(abs(varphi_dot0), min_speed), levels)

    def level(speed: float) -> FloatArray:
        y2 = reduced.integral_of_motion(varphi0, speed).speed_squared(v)
        with np.errstate(invalid="ignore"):
            out: FloatArray = np.where(y2 >= 0, np.sqrt(np.maximum(y2, 0)), np.nan)
        return out

    curves = np.stack([level(s) for s in speeds])
    return PhasePortrait(
        varphi=v,
        speeds=speeds,
        curves=curves,
        separatrix=level(min_speed),
        orbit_speed=varphi_dot0,
        orbit=level(abs(varphi_dot0)),
    )
