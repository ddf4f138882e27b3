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
from butterfly_robot.compiled import POINT_MAP_MIN, point_map
from butterfly_robot.config import I_SATURATION_MAX
from butterfly_robot.control.friction import check_friction_limit, clip_to_window, torque_window
from butterfly_robot.control.riccati import (
    RiccatiSolution,
    floquet_multipliers,
    solve_periodic_riccati,
)
from butterfly_robot.control.sampled import design_sampled, sampled_multipliers
from butterfly_robot.control.transverse import TransverseLinearization, pfl_torque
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
    i_saturation : float, optional
        Bound of the feedback on a ball too fast, as a fraction of the orbit's largest
        ``Y*``: ``v = -K (y, y_dot, sat(I))`` with ``sat(I) = L tanh(I / L)`` for
        ``I > 0`` and ``I`` for ``I <= 0``, ``L = i_saturation max Y*`` (rad^2/s^2;
        :attr:`i_limit`). ``sat`` has slope 1 at 0, so the gains, the linearization and
        the Floquet multipliers are those of the linear law. ``None`` (default): linear.
    """

    name = "stabilizing"

    def __init__(
        self,
        design: StabilizationDesign,
        reduced: ReducedDynamics | None = None,
        friction_limit: float | None = None,
        i_saturation: float | None = None,
    ) -> None:
        lin = design.linearization
        self.design = design
        self.friction_limit = (
            None if friction_limit is None else check_friction_limit(friction_limit)
        )
        self.i_saturation = (
            None
            if i_saturation is None
            else real(
                "i_saturation",
                i_saturation,
                lo=0.0,
                lo_open=True,
                hi=I_SATURATION_MAX,
                error=ValueError,
                label="`i_saturation` (`control.i_saturation`)",
            )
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
        #: ``L`` of ``sat(I)`` (rad^2/s^2), ``None`` for the linear law.
        self.i_limit = None if self.i_saturation is None else self.i_saturation * float(ystar.max())
        xi, u, x_perp = self._law()
        self.f_u = sx_function("u_stab", [xi, rd.p], [u, x_perp])
        self._f_torque = sx_function("u_stab_torque", [xi, rd.p], [u])
        self._f_perp = sx_function("x_perp", [xi, rd.p], [x_perp])
        self._radius_fn: ca.Function | None = None
        self._radius_table: FloatArray | None = None

    def _phase_tables(self, varphi: ca.SX, extra: list[FloatArray]) -> ca.SX:
        """``(Y*, K1, K2, K3, *extra)`` at the phase of ``varphi``, as one expression."""
        v0, per = self.phase_origin, self.period
        phase = varphi - v0 - per * ca.floor((varphi - v0) / per)
        pts = [np.linspace(0.0, per, PHASE_POINTS + 1).tolist()]
        # One interpolant with four outputs (Y*, K) (more with extra columns): the knot
        # search and the basis are shared, and each output is the one-output spline's to
        # the bit.
        tables = np.column_stack([self.speed_squared_table, self.gain_table, *extra])
        name = "YstarK" if not extra else "YstarK_extra"
        phase_tables = ca.interpolant(name, "bspline", pts, tables.ravel(order="C").tolist())
        return phase_tables(phase)

    def _saturated(self, big_i: ca.SX) -> ca.SX:
        """``sat(I)`` of the feedback (see the class doc): bounded on the fast side only,
        because a slow ball must be pumped up at full gain before the next saddle."""
        if self.i_limit is None:
            return big_i
        lim = self.i_limit
        return ca.if_else(big_i > 0, lim * ca.tanh(big_i / lim), big_i)

    def _law(self) -> tuple[ca.SX, ca.SX, ca.SX]:
        """``(xi, u, x_perp)``: the torque law on the nominal model, as expressions."""
        rd = self.reduced
        s = rd.dynamics.sym
        xi = s.xi
        at_phase = self._phase_tables(s.geo.g, [])
        _, _, _, _, _, _, th, th1, _ = rd.f_abg(s.geo.phi, rd.p)
        y = s.theta - th
        yd = s.theta_dot - th1 * s.varphi_dot
        # Unsigned on purpose: a ball that reverses is steered along the mirrored orbit
        # (the reduced dynamics are time-reversible) and, measured, comes back to the
        # forward one; a signed I = s varphi_dot |varphi_dot| - Y* kept it rocking in a
        # well (docs/stabilization.md, "When the ball stops or reverses").
        big_i = s.varphi_dot**2 - at_phase[0]
        x_perp = ca.vertcat(y, yd, big_i)
        v = -ca.dot(at_phase[1:4], ca.vertcat(y, yd, self._saturated(big_i)))
        u, _, _ = TransverseLinearization._pfl(rd, xi, v)
        if self.friction_limit is not None:
            u = clip_to_window(u, *torque_window(s, self.friction_limit))
        return xi, u, x_perp

    def _radius_law(self) -> ca.Function:
        """:meth:`radius_torque_function`, built: the law of :meth:`_law` with every
        model quantity on the ball of radius ``R_b (1 + eps)`` and the target orbit
        moved to that ball's nearest one."""
        from butterfly_robot.control.radius import ball_model

        rd = self.reduced
        ball = ball_model(rd.dynamics.params)
        sp, eps, on_ball = ball.sym, ball.eps, ball.on_ball
        xi = sp.xi
        varphi = on_ball(sp.geo.g)
        table = self.radius_sensitivity_table
        at_phase = self._phase_tables(varphi, [table[:, 0], table[:, 1]])
        th, th1, th2 = rd.f_theta(varphi, rd.p)
        y = xi[0] - th
        yd = xi[2] - th1 * xi[3]
        big_i = xi[3] ** 2 - at_phase[0]
        x_perp = ca.vertcat(y, yd, big_i)
        offset = eps * (at_phase[4] + eps * at_phase[5])
        v = -ca.dot(at_phase[1:4], ca.vertcat(y, yd, self._saturated(big_i - offset)))
        # y_dd = v on that ball's model.
        cq = on_ball(sp.coriolis @ sp.q_dot + sp.gravity)
        u, _, _ = pfl_torque(on_ball(sp.mass), cq, th1, th2, xi[3], v)
        if self.friction_limit is not None:
            lo, hi = torque_window(sp, self.friction_limit)
            u = clip_to_window(u, on_ball(lo), on_ball(hi))
        return sx_function("u_stab_radius", [xi, rd.p, eps], [u, x_perp])

    @property
    def radius_sensitivity_table(self) -> FloatArray:
        """``(S1, S2)`` at ``phase_grid``, shape ``(N + 1, 2)`` (rad^2/s^2 per unit and
        per unit squared of the relative radius error): on a ball of radius
        ``R_b (1 + eps)`` the orbit nearest the planned one is about
        ``Y* + eps S1 + eps^2 S2`` (:mod:`butterfly_robot.control.radius`). Computed on
        first use (about 0.4 s)."""
        if self._radius_table is None:
            from butterfly_robot.control.radius import radius_sensitivity

            lin = self.design.linearization
            table = radius_sensitivity(
                self.reduced, lin.varphi0, lin.varphi_dot0, self.phase_origin + self.phase_grid
            )
            table[-1] = table[0]  # one phase, as the other tables
            self._radius_table = table
        return self._radius_table

    def radius_torque_function(self) -> ca.Function:
        """``(u, x_perp) = u_stab_radius(xi, p, eps)``: the torque law for a ball whose
        relative radius error is estimated as ``eps``, at the internal state ``xi`` on
        that ball's geometry (the observer's, :class:`~butterfly_robot.control.observer.
        LatencyEKF` with a radius state). It holds the orbit of that ball nearest the
        planned one, ``v = -K (y, y_dot, I - eps S1 - eps^2 S2)``
        (:attr:`radius_sensitivity_table`), with the partial feedback linearization and
        the friction window on that ball's model; ``x_perp`` is against the planned
        orbit. At ``eps = 0`` it is the law of :attr:`f_u` (to rounding)."""
        if self._radius_fn is None:
            self._radius_fn = self._radius_law()
        return self._radius_fn

    def torque_internal(self, t: float, xi: FloatArray) -> float:
        return float(self.f_u(xi, self.reduced.parameter_values)[0])

    def torque_function(self) -> tuple[ca.Function, FloatArray]:
        """``(f, p)`` with ``u = f(xi, p)`` (for the native simulator)."""
        return self._f_torque, self.reduced.parameter_values

    def transverse_internal(self, xi: ArrayLike) -> FloatArray:
        """``x_perp = (y, y_dot, I)`` at internal states ``(4,)`` or ``(N, 4)``; the same
        numbers through a compiled map for many states (a run's samples)."""
        arr = np.asarray(xi, dtype=float)
        rows = arr.reshape(-1, 4)
        mapped = point_map(self._f_perp) if len(rows) >= POINT_MAP_MIN else None
        if mapped is not None:
            out = mapped(rows, self.reduced.parameter_values)[0]
        else:
            out = np.asarray(self._f_perp(rows.T, self.reduced.parameter_values)).T
        return out.reshape((*arr.shape[:-1], 3))

    def __call__(self, t: float, x: FloatArray) -> float:
        return self.torque_internal(t, self.reduced.dynamics.to_internal(np.asarray(x, float)))

    def describe(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "friction_limit": self.friction_limit,
            "i_saturation": self.i_saturation,
            **self.design.summary(),
        }
