r"""Reduced dynamics under a VHC (thesis eqs. 4.9-4.13), exact for any shape and VHC.

With ``q = Phi(varphi) = (Theta(varphi), varphi)`` the unactuated row
``B_perp = (0, 1)`` of ``M q_dd + C q_dot + G = B u`` gives

.. math::

    \alpha(\varphi)\ddot\varphi + \beta(\varphi)\dot\varphi^2 + \gamma(\varphi) = 0,\quad
    \alpha = B_\perp M \Phi',\quad
    \beta = B_\perp (C(\Phi, \Phi')\Phi' + M \Phi''),\quad
    \gamma = B_\perp G(\Phi).

The torque that keeps the constraint (thesis eq. 4.4) is the first row with
``q_dd = Phi' varphi_dd + Phi'' varphi_dot^2``.

Integral of motion (thesis eq. 4.30), with
``psi(varphi) = int_{varphi0}^{varphi} 2 beta / alpha`` and
``F(varphi) = int_{varphi0}^{varphi} exp(psi) 2 gamma / alpha``:

.. math::  I_0 = \dot\varphi^2 - e^{-\psi(\varphi)}\,(\dot\varphi_0^2 - F(\varphi)),

which stays zero along every solution. ``psi`` and ``F`` are integrated once over
one period with an 8th-order method (rtol 1e-13) and extended to any ``varphi``
through the periodicity of ``alpha``, ``beta``, ``gamma``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import cached_property
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.integrate import solve_ivp

from butterfly_robot.errors import ConvergenceError, VHCError
from butterfly_robot.model._casadi import sx_function
from butterfly_robot.model.dynamics import Dynamics
from butterfly_robot.planning.vhc import VHC, CustomVHC, check_one_directional

__all__ = ["IntegralOfMotion", "ReducedDynamics", "on_constraint"]

FloatArray = NDArray[np.float64]

#: Tolerances of the quadratures behind the integral of motion.
QUAD_RTOL = 1e-13
QUAD_ATOL = 1e-15


class ReducedDynamics:
    """alpha, beta, gamma and the constraint-keeping torque for one robot and one VHC.

    Parameters
    ----------
    dynamics : Dynamics
    vhc : VHC
    parameters : casadi.SX, optional
        Symbols the VHC expression depends on (e.g. a symbolic ``c``); every
        function then takes their values as the last argument ``p``. Used to
        scan or optimize a family without rebuilding the model.

    Attributes
    ----------
    parameter_values : ndarray
        Values of ``parameters`` at which every function is evaluated (empty for a
        fixed VHC); :meth:`with_parameters` returns a copy with other values.

    Notes
    -----
    Functions of the contact angle ``phi`` end in ``_phi``; the public ones take
    ``varphi``.
    """

    def __init__(self, dynamics: Dynamics, vhc: VHC, parameters: ca.SX | None = None) -> None:
        if not (isinstance(vhc, CustomVHC) and not vhc.one_directional) and parameters is None:
            check_one_directional(vhc)
        self.dynamics = dynamics
        self.vhc = vhc
        self.p = parameters if parameters is not None else ca.SX(0, 1)
        self.period = dynamics.geometry.symmetry_period
        s = dynamics.sym
        geo = s.geo
        v = ca.SX.sym("v")
        th_v = vhc.theta(v)
        th1_v = ca.jacobian(th_v, v)
        th2_v = ca.jacobian(th1_v, v)
        #: ``(Theta, Theta', Theta'') = f_theta(varphi, p)``: the VHC and its derivatives.
        self.f_theta = sx_function("Theta", [v, self.p], [th_v, th1_v, th2_v])
        theta_c, th1, th2 = self.f_theta(geo.g, self.p)
        mass = s.mass
        cor = ca.substitute(
            s.coriolis,
            ca.vertcat(s.theta, s.theta_dot, s.varphi_dot),
            ca.vertcat(theta_c, th1, ca.SX(1)),
        )
        grav = ca.substitute(s.gravity, s.theta, theta_c)
        phi_p = ca.vertcat(th1, 1)
        phi_pp = ca.vertcat(th2, 0)
        alpha = (mass @ phi_p)[1]
        beta = (cor @ phi_p + mass @ phi_pp)[1]
        gamma = grav[1]
        gamma_prime = geo.d_dvarphi(gamma)
        phi = geo.phi
        self.f_abg = sx_function(
            "abg",
            [phi, self.p],
            [alpha, beta, gamma, gamma_prime, geo.g, geo.g_prime, theta_c, th1, th2],
        )
        self.f_alpha = sx_function("alpha_phi", [phi, self.p], [alpha])
        # Quadrature integrands in phi: d/dphi of psi and F use dvarphi = g' dphi.
        psi = ca.SX.sym("psi")
        self.f_quad = sx_function(
            "quad",
            [phi, psi, self.p],
            [ca.vertcat(2 * beta / alpha, ca.exp(psi) * 2 * gamma / alpha) * geo.g_prime],
        )
        # Feed-forward torque (thesis eq. 4.4) at the actual state xi.
        xi = s.xi
        vdd = -(beta * s.varphi_dot**2 + gamma) / alpha
        qdd_d = ca.vertcat(th1 * vdd + th2 * s.varphi_dot**2, vdd)
        u_ff = (s.mass @ qdd_d + s.coriolis @ s.q_dot + s.gravity)[0]
        self.f_feedforward = sx_function("u_ff", [xi, self.p], [u_ff])
        self.f_vhc_error = sx_function("vhc_error", [xi, self.p], [s.theta - theta_c])
        # Reduced-dynamics right-hand side in (phi, varphi_dot).
        self.f_reduced_rhs = sx_function(
            "reduced_rhs",
            [phi, s.varphi_dot, self.p],
            [ca.vertcat(s.varphi_dot / geo.g_prime, vdd)],
        )
        self.parameter_values = np.zeros(self.p.shape[0])
        self._ff_rhs: ca.Function | None = None
        self.quadrature_cache: dict[float, _PeriodQuadrature] = {}
        # Shared by every with_parameters copy: the functions take the parameters as input.
        self._fast: dict[str, Callable[..., FloatArray]] = {}

    def fast(self, name: str) -> Callable[..., FloatArray]:
        """``f_<name>`` as a callable returning a 1-D array, compiled when the compiled
        route works here (the same numbers, some 4 times faster per integration of the
        orbit), else CasADi's virtual machine. Used by the integrations of the planner."""
        hit = self._fast.get(name)
        if hit is not None:
            return hit
        from butterfly_robot.compiled import first_output_function

        out = first_output_function(getattr(self, f"f_{name}"))
        self._fast[name] = out
        return out

    def feedforward_rhs(self) -> ca.Function:
        """``xi_dot(xi, p)`` of the full model under the feed-forward torque, as one function."""
        if self._ff_rhs is None:
            s = self.dynamics.sym
            u = self.f_feedforward(s.xi, self.p)
            xi_dot = ca.substitute(s.xi_dot(), s.u, u)
            self._ff_rhs = sx_function("xi_dot_ff", [s.xi, self.p], [xi_dot])
        return self._ff_rhs

    def with_parameters(self, values: ArrayLike) -> ReducedDynamics:
        """A shallow copy evaluated at VHC parameter ``values``."""
        other = object.__new__(ReducedDynamics)
        other.__dict__.update(self.__dict__)
        vals = np.asarray(values, dtype=float).reshape(-1)
        if vals.shape[0] != self.p.shape[0]:
            raise ValueError(
                f"`values` must have {self.p.shape[0]} entries (one per VHC parameter), "
                f"got {vals.shape[0]}"
            )
        other.parameter_values = vals
        other.quadrature_cache = {}
        return other

    # -- evaluation ------------------------------------------------------------------
    def _abg(self, flat: FloatArray) -> list[FloatArray]:
        """The outputs of ``f_abg`` at the points ``flat``. Many points go through a
        compiled point map when the VHC's coefficients are inputs (the design's grids;
        the same numbers as the virtual machine)."""
        from butterfly_robot.compiled import POINT_MAP_MIN, point_map

        many = flat.size >= POINT_MAP_MIN and self.p.shape[0] > 0
        mapped = point_map(self.f_abg) if many else None
        if mapped is not None:
            return mapped(flat, self.parameter_values)
        out = self.f_abg(flat.reshape(1, -1), self.parameter_values)
        return [np.asarray(o).reshape(-1) for o in out]

    def coefficients_phi(self, phi: ArrayLike) -> dict[str, FloatArray]:
        """alpha, beta, gamma, d gamma/d varphi, varphi, g', Theta, Theta', Theta'' at phi."""
        arr = np.asarray(phi, dtype=float)
        out = self._abg(arr.reshape(-1))
        keys = (
            "alpha",
            "beta",
            "gamma",
            "gamma_prime",
            "varphi",
            "g_prime",
            "Theta",
            "Theta_prime",
            "Theta_second",
        )
        return {k: np.asarray(o).reshape(arr.shape) for k, o in zip(keys, out, strict=True)}

    def coefficients(self, varphi: ArrayLike) -> dict[str, FloatArray]:
        """``alpha, beta, gamma, gamma_prime, Theta`` at ball-centre angles ``varphi``."""
        return self.coefficients_phi(self.dynamics.geometry.phi_from_varphi(varphi))

    def theta_of(self, varphi: ArrayLike) -> FloatArray:
        """``Theta(varphi)`` (rad)."""
        return self.coefficients(varphi)["Theta"]

    def feedforward_internal(self, xi: ArrayLike) -> FloatArray:
        """Torque of thesis eq. 4.4 (N m) at internal states ``xi`` (``(4,)`` or ``(N, 4)``)."""
        arr = np.asarray(xi, dtype=float)
        out = np.asarray(self.f_feedforward(arr.reshape(-1, 4).T, self.parameter_values))
        return out.reshape(arr.shape[:-1])

    def integral_of_motion(self, varphi0: float, varphi_dot0: float) -> IntegralOfMotion:
        """The integral of motion I0(., .; varphi0, varphi_dot0) of thesis eq. 4.30.

        Cheap to build: the quadrature behind it depends on ``varphi0`` only and is
        shared (:meth:`period_quadrature`).
        """
        return IntegralOfMotion(self, varphi0, varphi_dot0)

    def period_quadrature(self, varphi0: float) -> _PeriodQuadrature:
        """``psi`` and ``F`` over one period from ``varphi0`` (independent of the speed).

        Integrated once per ``varphi0`` (it costs tens of milliseconds) and kept in
        ``self.quadrature_cache``; the parameter values are fixed per instance.
        """
        key = float(varphi0)
        hit = self.quadrature_cache.get(key)
        if hit is None:
            hit = _integrate_period(self, key)
            self.quadrature_cache[key] = hit
        return hit


def on_constraint(reduced: ReducedDynamics, varphi: float, varphi_dot: float) -> FloatArray:
    """Public state on the VHC: ``(Theta, varphi, Theta' varphi_dot, varphi_dot)``."""
    c = reduced.coefficients(np.array(varphi))
    return np.array([float(c["Theta"]), varphi, float(c["Theta_prime"]) * varphi_dot, varphi_dot])


class _StackedDop853:
    """SciPy's DOP853 dense output with its pieces stacked into arrays, so that many
    points evaluate in a few vectorized operations (``OdeSolution`` loops over its pieces
    in Python: 2 ms for the 444 samples of a 5-s run, against 0.05 ms here). The same
    polynomial, in the same order of operations as ``Dop853DenseOutput``."""

    def __init__(self, sol: Any) -> None:
        pieces = sol.interpolants
        self.breaks = np.asarray(sol.ts, dtype=float)
        self.t_old = np.array([q.t_old for q in pieces])
        self.h = np.array([q.h for q in pieces])
        self.y_old = np.array([q.y_old for q in pieces])  # (S, n)
        self.F = np.array([q.F for q in pieces])  # (S, 7, n)

    def __call__(self, t: FloatArray) -> FloatArray:
        """Values at ``t`` (1-D), shape ``(n, len(t))``."""
        i = np.clip(np.searchsorted(self.breaks, t, side="left") - 1, 0, len(self.h) - 1)
        x = ((t - self.t_old[i]) / self.h[i])[:, None]
        y = np.zeros((t.size, self.y_old.shape[1]))
        for j in range(self.F.shape[1]):
            y += self.F[i, self.F.shape[1] - 1 - j]
            y *= x if j % 2 == 0 else 1 - x
        return (y + self.y_old[i]).T


@dataclass(frozen=True)
class _PeriodQuadrature:
    phi0: float
    phi_end: float
    sol: Any
    psi_period: float
    f_period: float

    @cached_property
    def table(self) -> Any:
        if all(hasattr(q, "F") for q in self.sol.sol.interpolants):
            return _StackedDop853(self.sol.sol)
        return self.sol.sol  # another SciPy: its own evaluation


#: Contact angles per period on which :func:`_integrate_period` checks ``alpha > 0``.
SINGULAR_SCAN_POINTS = 1025


def _integrate_period(reduced: ReducedDynamics, varphi0: float) -> _PeriodQuadrature:
    geo = reduced.dynamics.geometry
    phi0 = float(geo.phi_from_varphi(varphi0))
    phi_end = float(geo.phi_from_varphi(varphi0 + reduced.period))
    p = reduced.parameter_values
    # psi' = 2 beta / alpha g' is unbounded where alpha vanishes: the integrator would
    # creep towards the pole for ever (minutes per candidate of a design scan). A VHC
    # singular on this robot has no integral of motion; say so at once.
    alpha = reduced.coefficients_phi(np.linspace(phi0, phi_end, SINGULAR_SCAN_POINTS))["alpha"]
    if not float(np.min(alpha)) > 0:
        raise VHCError(
            f"the VHC is singular on this robot: alpha (the coefficient of varphi_ddot) "
            f"reaches {float(np.min(alpha)):.3g} <= 0 over the period, so no orbit and no "
            "launch speed exist; choose a VHC with alpha > 0 (`butterfly-robot plan` "
            "reports alpha, `analyze-vhc` the admissible c of the sine family)"
        )

    f_quad = reduced.fast("quad")

    def rhs(phi: float, y: FloatArray) -> FloatArray:
        return f_quad(phi, y[0], p)

    sol = solve_ivp(
        rhs,
        (phi0, phi_end),
        np.zeros(2),
        method="DOP853",
        rtol=QUAD_RTOL,
        atol=QUAD_ATOL,
        dense_output=True,
    )
    if not sol.success or not np.all(np.isfinite(sol.y)):
        raise ConvergenceError(
            f"integral of motion quadrature failed ({sol.message}); alpha may vanish "
            "on the period (see the feasibility report)"
        )
    return _PeriodQuadrature(phi0, phi_end, sol, float(sol.y[0, -1]), float(sol.y[1, -1]))


class IntegralOfMotion:
    """``I0(varphi, varphi_dot) = varphi_dot^2 - exp(-psi)(varphi_dot0^2 - F)``; zero on solutions.

    Parameters
    ----------
    reduced : ReducedDynamics
    varphi0, varphi_dot0 : float
        The reference state (rad, rad/s).

    Notes
    -----
    ``psi`` and ``F`` are integrated over one period ``P`` (the shape's symmetry
    period) and extended with ``psi(v + kP) = k psi_P + psi(v)`` and
    ``F(v + kP) = F_P sum_{j<k} e^{j psi_P} + e^{k psi_P} F(v)``.
    """

    def __init__(self, reduced: ReducedDynamics, varphi0: float, varphi_dot0: float) -> None:
        self.reduced = reduced
        self.varphi0 = float(varphi0)
        self.varphi_dot0 = float(varphi_dot0)
        self._q = reduced.period_quadrature(self.varphi0)

    @property
    def psi_period(self) -> float:
        """``psi`` over one period; 0 for symmetric shape and VHC (all orbits periodic)."""
        return self._q.psi_period

    @property
    def f_period(self) -> float:
        """``F`` over one period (rad^2/s^2)."""
        return self._q.f_period

    def psi_and_f(
        self, varphi: ArrayLike, phi: ArrayLike | None = None
    ) -> tuple[FloatArray, FloatArray]:
        """``psi(varphi)`` and ``F(varphi)`` for any ``varphi`` (extended by periodicity).

        Pass the contact angles ``phi = g^-1(varphi)`` when they are known, to skip the
        inversion (``g(phi + P) = g(phi) + P``, so the periods of both angles agree).
        """
        v = np.asarray(varphi, dtype=float)
        per = self.reduced.period
        k = np.floor((v - self.varphi0) / per)
        rem = v - k * per
        if phi is None:
            phi = self.reduced.dynamics.geometry.phi_from_varphi(rem)
        else:
            phi = np.asarray(phi, dtype=float).reshape(v.shape) - k * per
        phi = np.clip(phi, self._q.phi0, self._q.phi_end)
        y = self._q.table(phi.ravel())
        psi_r = y[0].reshape(v.shape)
        f_r = y[1].reshape(v.shape)
        pp, fp = self._q.psi_period, self._q.f_period
        if abs(pp) < 1e-14:
            geom = k
        else:
            geom = np.expm1(k * pp) / np.expm1(pp)
        return k * pp + psi_r, fp * geom + np.exp(k * pp) * f_r

    def __call__(
        self, varphi: ArrayLike, varphi_dot: ArrayLike, phi: ArrayLike | None = None
    ) -> FloatArray:
        """``I0`` (rad^2/s^2) at the given states (``phi``: their contact angles, if known)."""
        psi, f = self.psi_and_f(varphi, phi)
        vd = np.asarray(varphi_dot, dtype=float)
        return vd**2 - np.exp(-psi) * (self.varphi_dot0**2 - f)

    def speed_squared(self, varphi: ArrayLike) -> FloatArray:
        """``varphi_dot^2`` on the level set I0 = 0 through the reference state."""
        psi, f = self.psi_and_f(varphi)
        return np.exp(-psi) * (self.varphi_dot0**2 - f)
