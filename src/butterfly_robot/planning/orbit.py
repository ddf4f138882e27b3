"""The nominal rolling orbit under a VHC, sampled over one period.

The reduced dynamics are integrated in time from ``(varphi0, varphi_dot0)`` (DOP853,
rtol 1e-12) until ``varphi`` has advanced by one period ``P`` (pi on symmetric
frames), located by root finding. Along it ``theta = Theta(varphi)``,
``theta_dot = Theta' varphi_dot``, the torque of thesis eq. 4.4 and the constraint
forces of the full model are evaluated.
"""

from __future__ import annotations

import csv
import io
import math
import os
from dataclasses import dataclass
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
        return float(np.max(np.abs(self.friction_force) / self.normal_force))

    def summary(self) -> dict[str, Any]:
        """The orbit's key numbers (units in the keys)."""
        return {
            "period_s": self.period,
            "varphi_dot_min_rad_s": float(np.min(self.varphi_dot)),
            "varphi_dot_max_rad_s": float(np.max(self.varphi_dot)),
            "theta_dot_min_rad_s": float(np.min(self.theta_dot)),
            "theta_dot_max_rad_s": float(np.max(self.theta_dot)),
            "normal_force_min_N": float(np.min(self.normal_force)),
            "friction_coefficient_required": self.friction_coefficient_required,
            "torque_peak_Nm": float(np.max(np.abs(self.u))),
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
    y = sol.sol(t)
    geo = reduced.dynamics.geometry
    phi, vd = y[0], y[1]
    phi[-1], vd[-1] = sol.y_events[0][0]
    c = reduced.coefficients_phi(phi)
    vdd = -(c["beta"] * vd**2 + c["gamma"]) / c["alpha"]
    theta = c["Theta"]
    theta_dot = c["Theta_prime"] * vd
    xi = np.stack([theta, phi, theta_dot, vd], axis=1)
    u = reduced.feedforward_internal(xi)
    x = np.stack([theta, c["varphi"], theta_dot, vd], axis=1)
    fn, fs = reduced.dynamics.constraint_forces(x, u)
    end_phi, end_vd = sol.y_events[0][0]
    return NominalOrbit(
        period=period,
        period_varphi=reduced.period,
        t=t,
        theta=theta,
        varphi=c["varphi"],
        theta_dot=theta_dot,
        varphi_dot=vd,
        varphi_dd=vdd,
        u=u,
        normal_force=fn,
        friction_force=fs,
        end_state=np.array([float(geo.g(end_phi)), float(end_vd)]),
    )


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
