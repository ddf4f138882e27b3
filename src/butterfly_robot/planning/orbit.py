"""The nominal rolling orbit under a VHC, sampled over one period.

The reduced dynamics are integrated in time from ``(varphi0, varphi_dot0)`` (DOP853,
rtol 1e-12) until ``varphi`` has advanced by one period ``P`` (pi on symmetric
frames), located by root finding. Along it ``theta = Theta(varphi)``,
``theta_dot = Theta' varphi_dot``, the torque of thesis eq. 4.4 and the constraint
forces of the full model are evaluated.

The extremes of the summary (peak torque, friction need, smallest ``F_n``, speed
range) are not the largest samples: each candidate peak of the samples is refined on
the integrator's dense solution by a bounded scalar search (:data:`PEAK_XTOL` in time),
so they do not depend on ``points``. The samples miss a peak by ``O(h^2)``: 1.2e-3 of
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
from scipy.optimize import minimize_scalar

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
#: Time resolution of the refined extremes, as a fraction of the period: a smooth peak
#: is then located to O(PEAK_XTOL^2) relative in value.
PEAK_XTOL = 1e-9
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

    def rhs(t: float, y: FloatArray) -> FloatArray:
        return np.asarray(reduced.f_reduced_rhs(y[0], y[1], p)).ravel()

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


def _refined_max(along: Any, t: FloatArray, name: str, sign: float, samples: FloatArray) -> float:
    """Largest ``sign * signal`` over the period, refined around each candidate sample."""
    period = float(t[-1])
    z = sign * samples[:-1]  # the last sample is the first phase again
    n = z.size
    best = float(np.max(z))
    left, right = np.roll(z, 1), np.roll(z, -1)
    floor = best - PEAK_CANDIDATES * max(float(np.ptp(z)), abs(best), 1e-300)
    candidates = np.flatnonzero((z >= left) & (z >= right) & (z >= floor))
    h = period / n

    def value(tau: float) -> float:
        time = np.array([tau % period])
        return float(sign * _signals(along(time))[name][0])

    for i in candidates:
        centre = float(t[i])
        res = minimize_scalar(
            lambda tau: -value(tau),
            bounds=(centre - h, centre + h),
            method="bounded",
            options={"xatol": PEAK_XTOL * period},
        )
        if res.success and math.isfinite(res.fun):
            best = max(best, -float(res.fun))
    return sign * best


def _refined_extremes(along: Any, t: FloatArray, q: dict[str, Any]) -> dict[str, float]:
    sig = _signals(q)
    out = {key: _refined_max(along, t, name, sign, sig[name]) for key, name, sign in _EXTREMES}
    out["torque_peak_Nm"] = max(
        _refined_max(along, t, "u", 1.0, sig["u"]), -_refined_max(along, t, "u", -1.0, sig["u"])
    )
    if np.all(q["fn"] > 0) and out["normal_force_min_N"] > 0:
        out["friction_coefficient_required"] = max(
            _refined_max(along, t, "ratio", 1.0, sig["ratio"]),
            -_refined_max(along, t, "ratio", -1.0, sig["ratio"]),
        )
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
