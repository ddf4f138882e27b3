"""Orbital stabilization: the transverse-linearization controller.

``u(x)``: take the phase from the measured ``varphi`` (the orbit point with the same
``varphi``), form ``x_perp = (y, y_dot, I)``, apply ``v = -K(varphi) x_perp`` and the
partial-feedback-linearizing torque that gives ``y_dd = v``. ``K`` and the orbit's
``Y*(varphi) = varphi_dot*^2`` are stored as periodic cubic B-splines in ``varphi``
over one period. The phase is wrapped exactly (``varphi`` modulo the period), so
nothing is left at the end of a table however long the run.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike, NDArray

from butterfly_robot._checks import real
from butterfly_robot.control.friction import check_friction_limit, clip_to_window, torque_window
from butterfly_robot.control.riccati import (
    RiccatiSolution,
    floquet_multipliers,
    solve_periodic_riccati,
)
from butterfly_robot.control.sampled import design_sampled, sampled_multipliers
from butterfly_robot.control.transverse import TransverseLinearization
from butterfly_robot.model._casadi import sx_function
from butterfly_robot.planning.reduced import ReducedDynamics

__all__ = ["StabilizationDesign", "TransverseController", "design_stabilization"]

FloatArray = NDArray[np.float64]

#: Points per period of the phase tables of K and Y*.
PHASE_POINTS = 2048


@dataclass(frozen=True)
class StabilizationDesign:
    """The result of the design: Riccati solution, gains and Floquet multipliers.

    Attributes
    ----------
    q, r : ndarray
        Weights of ``x_perp = (y, y_dot, I)`` and of ``v``.
    riccati : RiccatiSolution
        ``P(t)``, ``K(t)`` over one period of the orbit.
    floquet : ndarray, shape (3,)
        Closed-loop Floquet multipliers of the transverse system for the loop the gains
        were designed for (must be inside the unit circle): with ``control_rate``, the
        sampled-data multipliers (torque held for one tick, :mod:`.sampled`); otherwise
        those of continuous feedback.
    period : float
        Orbit period (s).
    linearization : TransverseLinearization
    floquet_continuous : ndarray, shape (3,)
        Multipliers of the same gains applied continuously (equal to ``floquet`` for a
        continuous design).
    control_rate : float or None
        Ticks per second the gains were designed for (zero-order hold); ``None``:
        continuous feedback.
    """

    q: FloatArray
    r: FloatArray
    riccati: RiccatiSolution
    floquet: FloatArray
    period: float
    linearization: TransverseLinearization
    floquet_continuous: FloatArray
    control_rate: float | None = None

    def sampled_multipliers(self, control_rate: float) -> FloatArray:
        """Multipliers of these gains with the torque held at ``control_rate`` (Hz)."""
        rate = real("control_rate", control_rate, lo=0.0, lo_open=True, error=ValueError)
        return sampled_multipliers(
            self.linearization, 1.0 / rate, lambda t: self.riccati.gain(t)[..., 0, :]
        )

    @property
    def stable(self) -> bool:
        return bool(np.all(np.abs(self.floquet) < 1))

    def summary(self) -> dict[str, Any]:
        k = self.riccati.K[:, 0, :]
        return {
            "period_s": self.period,
            "riccati_periods": self.riccati.periods,
            "riccati_residual": self.riccati.residual,
            "floquet_multipliers": [[float(z.real), float(z.imag)] for z in self.floquet],
            "floquet_abs_max": float(np.max(np.abs(self.floquet))),
            "design": "continuous" if self.control_rate is None else "sampled (zero-order hold)",
            "control_rate_hz": self.control_rate,
            "floquet_abs_max_continuous": float(np.max(np.abs(self.floquet_continuous))),
            "stable": self.stable,
            "gain_min": k.min(axis=0).tolist(),
            "gain_max": k.max(axis=0).tolist(),
            "q": np.diag(self.q).tolist(),
            "r": float(self.r.ravel()[0]),
        }


def design_stabilization(
    reduced: ReducedDynamics,
    varphi0: float,
    varphi_dot0: float,
    q: ArrayLike = (10.0, 1.0, 1.0),
    r: float = 1.0,
    control_rate: float | None = None,
) -> StabilizationDesign:
    """Transverse linearization, periodic Riccati solution and Floquet multipliers.

    Parameters
    ----------
    q : array_like, shape (3,) or (3, 3)
        Weight of ``x_perp = (y, y_dot, I)`` (a vector is the diagonal), per second.
    r : float
        Weight of ``v``, per second.
    control_rate : float or None
        Design for the loop that runs: the torque computed ``control_rate`` times a
        second and held in between (discrete periodic Riccati equation of the sampled
        transverse system, :func:`.sampled.design_sampled`). ``None``: continuous
        feedback (periodic Riccati differential equation).
    """
    qm = np.asarray(q, dtype=float)
    if qm.ndim == 1:
        qm = np.diag(qm)
    rm = np.atleast_2d(float(r))
    lin = TransverseLinearization(reduced, varphi0, varphi_dot0)

    def a_of(t: float) -> FloatArray:
        return lin.matrices(t)[0]

    def b_of(t: float) -> FloatArray:
        return lin.matrices(t)[1]

    if control_rate is None:
        ric = solve_periodic_riccati(a_of, b_of, lin.period, qm, rm)
        mult = floquet_multipliers(a_of, b_of, ric)
        return StabilizationDesign(qm, rm, ric, mult, lin.period, lin, mult)
    rate = real("control_rate", control_rate, lo=0.0, lo_open=True, error=ValueError)
    ric = design_sampled(lin, rate, qm, float(rm[0, 0]))
    mult = sampled_multipliers(lin, 1.0 / rate, lambda t: ric.gain(t)[..., 0, :])
    mult_c = floquet_multipliers(a_of, b_of, ric)
    return StabilizationDesign(qm, rm, ric, mult, lin.period, lin, mult_c, rate)


class TransverseController:
    """``u = u_pfl(x, v)`` with ``v = -K(varphi) x_perp`` (N m).

    Parameters
    ----------
    design : StabilizationDesign
    reduced : ReducedDynamics, optional
        The model the controller believes in (defaults to the design's). With model
        mismatch, pass the nominal one here and the perturbed robot to the simulator.
    friction_limit : float, optional
        Friction coefficient the torque keeps the ball within on that model: ``u`` is
        clipped into the window of torques with ``|F_s| <= friction_limit F_n`` at the
        state (:mod:`butterfly_robot.control.friction`; left as it is where no torque
        keeps the ball rolling). ``None`` (default): no clipping.
    """

    name = "stabilizing"

    def __init__(
        self,
        design: StabilizationDesign,
        reduced: ReducedDynamics | None = None,
        friction_limit: float | None = None,
    ) -> None:
        lin = design.linearization
        self.design = design
        self.friction_limit = (
            None if friction_limit is None else check_friction_limit(friction_limit)
        )
        self.reduced = reduced if reduced is not None else lin.reduced
        rd = self.reduced
        per = rd.period
        v0 = lin.varphi0
        sign = 1.0 if lin.varphi_dot0 > 0 else -1.0
        grid = v0 + np.linspace(0.0, per, PHASE_POINTS + 1)
        ystar = lin.iom.speed_squared(grid)
        # Gains by orbit time -> by phase varphi.
        t_s = design.riccati.t
        phi_s, _ = lin.orbit_state(t_s)
        varphi_s = rd.dynamics.geometry.g(phi_s)
        if sign < 0:
            varphi_s = varphi_s[::-1]
        k_s = design.riccati.K[:, 0, :] if sign > 0 else design.riccati.K[::-1, 0, :]
        from scipy.interpolate import CubicSpline

        k_grid = CubicSpline(
            np.concatenate([varphi_s[:-1], [varphi_s[0] + sign * per]]) if sign > 0 else varphi_s,
            np.concatenate([k_s[:-1], k_s[:1]]),
            bc_type="periodic",
        )(grid)
        #: The phase tables behind the controller (inspectable; the benchmark's
        #: hand-written reference controller interpolates the same ones):
        #: phase = varphi - phase_origin modulo ``period``, gains ``K`` (N+1, 3) and
        #: ``Y*`` (N+1,) at ``phase_grid`` (N+1,).
        self.phase_origin = float(v0)
        self.period = float(per)
        self.phase_grid = np.linspace(0.0, per, PHASE_POINTS + 1)
        # Periodic by construction: the last row is the first, bit for bit (the two ends
        # are one phase; computed separately they differ in the last digits, and periodic
        # splines, SciPy's among them, refuse that).
        k_grid = np.asarray(k_grid, dtype=float)
        k_grid[-1] = k_grid[0]
        ystar = np.asarray(ystar, dtype=float)
        ystar[-1] = ystar[0]
        self.gain_table = k_grid
        self.speed_squared_table = ystar
        s = rd.dynamics.sym
        xi = s.xi
        geo = s.geo
        varphi = geo.g
        phase = varphi - v0 - per * ca.floor((varphi - v0) / per)
        pts = [np.linspace(0.0, per, PHASE_POINTS + 1).tolist()]
        # One interpolant with four outputs (Y*, K): the knot search and the basis are
        # shared, and each output is the one-output spline's to the bit.
        tables = np.column_stack([ystar, k_grid])
        phase_tables = ca.interpolant("YstarK", "bspline", pts, tables.ravel(order="C").tolist())
        _, _, _, _, _, _, th, th1, _ = rd.f_abg(geo.phi, rd.p)
        y = s.theta - th
        yd = s.theta_dot - th1 * s.varphi_dot
        # Unsigned on purpose: a ball that reverses is steered along the mirrored orbit
        # (the reduced dynamics are time-reversible) and, measured, comes back to the
        # forward one; a signed I = s varphi_dot |varphi_dot| - Y* kept it rocking in a
        # well (docs/stabilization.md, "When the ball stops or reverses").
        at_phase = phase_tables(phase)
        big_i = s.varphi_dot**2 - at_phase[0]
        x_perp = ca.vertcat(y, yd, big_i)
        kvec = at_phase[1:4]
        v = -ca.dot(kvec, x_perp)
        u, _, _ = TransverseLinearization._pfl(rd, xi, v)
        if self.friction_limit is not None:
            u = clip_to_window(u, *torque_window(s, self.friction_limit))
        self.f_u = sx_function("u_stab", [xi, rd.p], [u, x_perp])
        self._f_torque = sx_function("u_stab_torque", [xi, rd.p], [u])

    def torque_internal(self, t: float, xi: FloatArray) -> float:
        return float(self.f_u(xi, self.reduced.parameter_values)[0])

    def torque_function(self) -> tuple[ca.Function, FloatArray]:
        """``(f, p)`` with ``u = f(xi, p)`` (for the native simulator)."""
        return self._f_torque, self.reduced.parameter_values

    def transverse_internal(self, xi: ArrayLike) -> FloatArray:
        """``x_perp = (y, y_dot, I)`` at internal states ``(4,)`` or ``(N, 4)``."""
        arr = np.asarray(xi, dtype=float)
        out = np.asarray(self.f_u(arr.reshape(-1, 4).T, self.reduced.parameter_values)[1])
        return out.T.reshape((*arr.shape[:-1], 3))

    def __call__(self, t: float, x: FloatArray) -> float:
        return self.torque_internal(t, self.reduced.dynamics.to_internal(np.asarray(x, float)))

    def describe(self) -> dict[str, Any]:
        return {"name": self.name, "friction_limit": self.friction_limit, **self.design.summary()}
