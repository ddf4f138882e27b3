r"""Euler-Lagrange dynamics of the robot in ``q = (theta, varphi)``.

Kinetic and potential energy (thesis eq. 2.19, with the exact geometry):

.. math::

    K = \tfrac12 (J_f + J_b + m |\rho|^2)\dot\theta^2
        + (m\,k\cdot(\rho\times\rho_\varphi) - J_b s'/R)\,\dot\theta\dot\varphi
        + \tfrac12 (m + J_b/R^2) s'^2 \dot\varphi^2,
    \qquad P = m\,g_{vec}\cdot(\Pi(\theta)\rho),

with ``rho_varphi = d rho / d varphi = s' tau`` and the ball spin
``omega_b = theta_dot - s' varphi_dot / R``. The equations of motion are
``M(q) q_dd + C(q, q_dot) q_dot + G(q) = B u`` with ``B = (1, 0)`` (``u`` in N m,
counter-clockwise positive like ``theta``); ``C`` is built from the Christoffel
symbols of ``M`` so that ``dM/dt - 2C`` is skew-symmetric. Derivatives with respect to
``varphi`` are taken as ``(d/d phi) / g'(phi)`` on the exact geometry.

Internally the state is ``xi = (theta, phi, theta_dot, varphi_dot)``: ``phi`` is the
contact angle, in which every expression is explicit; ``varphi = g(phi)``.

Constraint forces follow from Newton's law for the ball with its full
acceleration ``a = d^2 (Pi rho) / dt^2`` (centripetal, Coriolis and curvature terms
included): ``m a = F_n Pi n + F_s Pi tau - m g_vec``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike, NDArray

from butterfly_robot.model._casadi import sx_function
from butterfly_robot.model.geometry import Geometry, SymbolicGeometry
from butterfly_robot.model.parameters import RobotParameters

__all__ = [
    "Dynamics",
    "SymbolicDynamics",
    "parametric_dynamics",
    "symbolic_dynamics",
    "thesis_coriolis_rhs",
]

FloatArray = NDArray[np.float64]


def _rot(theta: Any) -> Any:
    c, s = ca.cos(theta), ca.sin(theta)
    return ca.vertcat(ca.horzcat(c, -s), ca.horzcat(s, c))


@dataclass(frozen=True)
class SymbolicDynamics:
    """CasADi expressions of the model (internal use; symbols in :attr:`xi` and :attr:`u`).

    ``xi = (theta, phi, theta_dot, varphi_dot)``; every other field is an expression in them.
    """

    geo: SymbolicGeometry
    theta: ca.SX
    theta_dot: ca.SX
    varphi_dot: ca.SX
    u: ca.SX
    mass: ca.SX  # 2x2
    coriolis: ca.SX  # 2x2, linear in q_dot
    gravity: ca.SX  # 2x1
    dmass: ca.SX  # dM/dvarphi, 2x2
    potential: ca.SX
    energy: ca.SX
    qdd: ca.SX  # 2x1 forward dynamics with input u
    ball_spin: ca.SX  # omega_b
    world_pos: ca.SX  # Pi rho
    normal_force: ca.SX  # with qdd from the forward dynamics
    friction_force: ca.SX
    force_of_qdd: ca.Function  # (xi, qdd) -> (F_n, F_s)

    @property
    def phi(self) -> ca.SX:
        return self.geo.phi

    @property
    def xi(self) -> ca.SX:
        return ca.vertcat(self.theta, self.geo.phi, self.theta_dot, self.varphi_dot)

    @property
    def q_dot(self) -> ca.SX:
        return ca.vertcat(self.theta_dot, self.varphi_dot)

    def xi_dot(self) -> ca.SX:
        """Time derivative of the internal state, ``(theta_dot, phi_dot, theta_dd, varphi_dd)``."""
        return ca.vertcat(
            self.theta_dot, self.varphi_dot / self.geo.g_prime, self.qdd[0], self.qdd[1]
        )


def eom_terms(
    geo: SymbolicGeometry,
    theta: ca.SX,
    q_dot: ca.SX,
    m: Any,
    jb: Any,
    jf: Any,
    r: float,
    grav: float,
) -> tuple[ca.SX, ca.SX, list[ca.SX], ca.SX, ca.SX, ca.SX, ca.SX]:
    """``M``, ``dM/dvarphi``, the Christoffel matrices, ``C``, ``G``, the ball's world
    position and the potential energy, for masses ``m``, ``jb``, ``jf`` given as numbers
    or as symbols (the identification's regressor takes them as symbols)."""
    rho, rho_v, sp = geo.rho, geo.rho_varphi, geo.s_prime
    m11 = jf + jb + m * ca.dot(rho, rho)
    m12 = m * (rho[0] * rho_v[1] - rho[1] * rho_v[0]) - jb / r * sp
    m22 = m * ca.dot(rho_v, rho_v) + jb / r**2 * sp**2
    mass = ca.vertcat(ca.horzcat(m11, m12), ca.horzcat(m12, m22))
    dmass = ca.vertcat(
        ca.horzcat(geo.d_dvarphi(m11), geo.d_dvarphi(m12)),
        ca.horzcat(geo.d_dvarphi(m12), geo.d_dvarphi(m22)),
    )
    # Only d/dvarphi of M is non-zero (index 1), so
    # Gamma_kij = 1/2 (dM_kj/dq_i + dM_ki/dq_j - dM_ij/dq_k) has three kinds of terms.
    gammas = _christoffel(dmass)
    coriolis = _coriolis(gammas, q_dot)
    world_pos = _rot(theta) @ rho
    potential = m * grav * world_pos[1]
    gravity = ca.vertcat(ca.jacobian(potential, theta), geo.d_dvarphi(potential))
    return mass, dmass, gammas, coriolis, gravity, world_pos, potential


def symbolic_dynamics(params: RobotParameters, geo: SymbolicGeometry) -> SymbolicDynamics:
    """Build the symbolic model for ``params`` on the symbolic geometry ``geo``."""
    return _symbolic_dynamics(
        params.ball.mass,
        params.ball.inertia,
        params.frame_inertia,
        params.rolling_radius,
        params.gravity,
        geo,
        (),
    )


def parametric_dynamics(shape: Any, gravity: float) -> tuple[SymbolicDynamics, ca.SX]:
    """The symbolic model with the ball and frame as symbols ``p = (m, J_b, J_f, R)``
    (kg, kg m^2, kg m^2, m; ``R`` the rolling radius), for one frame ``shape``.

    One compiled function then serves every plant of a model-mismatch study. The
    expressions are those of :func:`symbolic_dynamics` with the numbers replaced by
    the symbols; ``force_of_qdd`` takes ``p`` as a third input.
    """
    from butterfly_robot.model.geometry import symbolic_geometry

    p = ca.SX.sym("p_plant", 4)
    geo = symbolic_geometry(shape, p[3])
    return _symbolic_dynamics(p[0], p[1], p[2], p[3], gravity, geo, (p,)), p


def _symbolic_dynamics(
    m: Any, jb: Any, jf: Any, r: Any, grav: float, geo: SymbolicGeometry, extra: tuple[Any, ...]
) -> SymbolicDynamics:
    theta = ca.SX.sym("theta")
    theta_dot = ca.SX.sym("theta_dot")
    varphi_dot = ca.SX.sym("varphi_dot")
    u = ca.SX.sym("u")
    q_dot = ca.vertcat(theta_dot, varphi_dot)
    mass, dmass, _gammas, coriolis, gravity, world_pos, potential = eom_terms(
        geo, theta, q_dot, m, jb, jf, r, grav
    )
    m11, m12, m22 = mass[0, 0], mass[0, 1], mass[1, 1]
    sp = geo.s_prime
    kinetic = 0.5 * ca.dot(q_dot, mass @ q_dot)
    energy = kinetic + potential
    rhs = ca.vertcat(u, 0) - coriolis @ q_dot - gravity
    det = m11 * m22 - m12**2
    qdd = ca.vertcat(m22 * rhs[0] - m12 * rhs[1], -m12 * rhs[0] + m11 * rhs[1]) / det
    ball_spin = theta_dot - sp * varphi_dot / r

    # Ball acceleration from the exact second derivatives of its world position.
    p_t = ca.jacobian(world_pos, theta)
    p_v = geo.d_dvarphi(world_pos)
    p_tt = ca.jacobian(p_t, theta)
    p_tv = geo.d_dvarphi(p_t)
    p_vv = geo.d_dvarphi(p_v)
    qdd_sym = ca.SX.sym("qdd", 2)
    acc = (
        p_t * qdd_sym[0]
        + p_v * qdd_sym[1]
        + p_tt * theta_dot**2
        + 2 * p_tv * theta_dot * varphi_dot
        + p_vv * varphi_dot**2
    )
    total = m * acc + ca.vertcat(0, m * grav)
    rot = _rot(theta)
    fn = ca.dot(rot @ geo.normal, total)
    fs = ca.dot(rot @ geo.tau, total)
    xi = ca.vertcat(theta, geo.phi, theta_dot, varphi_dot)
    force_of_qdd = sx_function("force_of_qdd", [xi, qdd_sym, *extra], [fn, fs])
    fn_u, fs_u = force_of_qdd(xi, qdd, *extra)
    return SymbolicDynamics(
        geo=geo,
        theta=theta,
        theta_dot=theta_dot,
        varphi_dot=varphi_dot,
        u=u,
        mass=mass,
        coriolis=coriolis,
        gravity=gravity,
        dmass=dmass,
        potential=potential,
        energy=energy,
        qdd=qdd,
        ball_spin=ball_spin,
        world_pos=world_pos,
        normal_force=fn_u,
        friction_force=fs_u,
        force_of_qdd=force_of_qdd,
    )


def _christoffel(dmass: ca.SX) -> list[ca.SX]:
    """``Gamma_k[i, j] = 1/2 (dM_kj/dq_i + dM_ki/dq_j - dM_ij/dq_k)``; only d/dvarphi != 0."""

    def dm(i: int, j: int, k: int) -> Any:  # d M_ij / d q_k
        return dmass[i, j] if k == 1 else 0

    gammas = []
    for k in range(2):
        gk = ca.SX.zeros(2, 2)
        for i in range(2):
            for j in range(2):
                gk[i, j] = 0.5 * (dm(k, j, i) + dm(k, i, j) - dm(i, j, k))
        gammas.append(gk)
    return gammas


def _coriolis(gammas: list[ca.SX], q_dot: ca.SX) -> ca.SX:
    c = ca.SX.zeros(2, 2)
    for k in range(2):
        for j in range(2):
            c[k, j] = gammas[k][0, j] * q_dot[0] + gammas[k][1, j] * q_dot[1]
    return c


def thesis_coriolis_rhs(dynamics: Dynamics) -> ca.Function:
    """``xi_dot(xi, u)`` with the thesis' Coriolis matrix (eq. 2.24), for comparison only.

    The thesis writes ``dm12/dvarphi = (m k.(rho x tau) - J_b/R) s'' + m k.(rho x kappa) s'^2``,
    structurally right, but with the ball-path curvature ``|kappa_f| / (1 - R |kappa_f|)``
    (unsigned, wrong offset sign) instead of ``kappa_f / (1 + R kappa_f)``. Its equations
    are then not the Euler-Lagrange equations of its own energy on a non-circular frame.
    """
    s = dynamics.sym
    geo = s.geo
    m = dynamics.params.ball.mass
    r = dynamics.params.rolling_radius
    kf = geo.kappa_f
    k_exact = kf / (1 + r * kf)
    k_thesis = ca.fabs(kf) / (1 - r * ca.fabs(kf))
    rho, n = geo.rho, geo.normal
    # kappa vector = -kappa n; the cross product k.(rho x n) carries the difference.
    rho_x_n = rho[0] * n[1] - rho[1] * n[0]
    delta_dm12 = -m * geo.s_prime**2 * rho_x_n * (k_thesis - k_exact)
    dmass = s.dmass + ca.vertcat(ca.horzcat(0, delta_dm12), ca.horzcat(delta_dm12, 0))
    cor = _coriolis(_christoffel(dmass), s.q_dot)
    rhs = ca.vertcat(s.u, 0) - cor @ s.q_dot - s.gravity
    qdd = ca.solve(s.mass, rhs)
    xi_dot = ca.vertcat(s.theta_dot, s.varphi_dot / geo.g_prime, qdd[0], qdd[1])
    return sx_function("xi_dot_thesis", [s.xi, s.u], [xi_dot])


def _as_states(x: ArrayLike, name: str) -> FloatArray:
    arr = np.asarray(x, dtype=float)
    if arr.shape[-1:] != (4,):
        raise ValueError(
            f"`{name}` must have a last axis of length 4 "
            f"(theta, varphi, theta_dot, varphi_dot), got shape {arr.shape}"
        )
    return arr


class Dynamics:
    """Numerical evaluation of the model in the public coordinates.

    Parameters
    ----------
    params : RobotParameters
    geometry : Geometry
        The geometry of ``params.shape`` for ``params.rolling_radius``.

    Notes
    -----
    Public states are ``x = (theta, varphi, theta_dot, varphi_dot)`` in rad and
    rad/s, shape ``(4,)`` or ``(N, 4)`` (time first). Torque ``u`` in N m.
    Matrices come back time-first: ``(N, 2, 2)``.
    """

    def __init__(self, params: RobotParameters, geometry: Geometry) -> None:
        self.params = params
        self.geometry = geometry
        self.sym = symbolic_dynamics(params, geometry.sym)
        s = self.sym
        xi, u = s.xi, s.u
        self.f_xi_dot = sx_function("xi_dot", [xi, u], [s.xi_dot()])
        self.f_matrices = sx_function("matrices", [xi], [s.mass, s.coriolis, s.gravity, s.dmass])
        self.f_forces = sx_function(
            "forces", [xi, u], [s.normal_force, s.friction_force, s.energy, geometry.sym.g]
        )
        self.f_outputs = sx_function(
            "outputs",
            [xi, u],
            [s.qdd, s.energy, s.normal_force, s.friction_force, s.ball_spin, geometry.sym.g],
        )

    # -- conversions -----------------------------------------------------------------
    def to_internal(self, x: ArrayLike) -> FloatArray:
        """``(theta, varphi, theta_dot, varphi_dot)`` -> ``(theta, phi, theta_dot, varphi_dot)``."""
        arr = _as_states(x, "x").copy()
        arr[..., 1] = self.geometry.phi_from_varphi(arr[..., 1])
        return arr

    def to_public(self, xi: ArrayLike) -> FloatArray:
        """``(theta, phi, theta_dot, varphi_dot)`` -> ``(theta, varphi, theta_dot, varphi_dot)``."""
        arr = _as_states(xi, "xi").copy()
        arr[..., 1] = self.geometry.g(arr[..., 1])
        return arr

    # -- evaluation ------------------------------------------------------------------
    @staticmethod
    def _columns(xi: FloatArray) -> np.ndarray:
        return xi.reshape(-1, 4).T

    def _matrices(self, x: ArrayLike) -> tuple[FloatArray, ...]:
        xi = self.to_internal(x)
        lead = xi.shape[:-1]
        outs = self.f_matrices(self._columns(xi))
        res = []
        for o, rows in zip(outs, (2, 2, 1, 2), strict=True):
            a = np.asarray(o)  # (rows, 2*N) for matrices, (2, N) for vectors
            if rows == 1:
                res.append(a.T.reshape((*lead, 2)))
            else:
                n = a.shape[1] // 2
                res.append(a.reshape(2, n, 2).transpose(1, 0, 2).reshape((*lead, 2, 2)))
        return tuple(res)

    def mass_matrix(self, x: ArrayLike) -> FloatArray:
        """Inertia matrix ``M(q)`` (SI), shape ``(..., 2, 2)``."""
        return self._matrices(x)[0]

    def coriolis_matrix(self, x: ArrayLike) -> FloatArray:
        """Coriolis and centrifugal matrix ``C(q, q_dot)``, shape ``(..., 2, 2)``."""
        return self._matrices(x)[1]

    def gravity_vector(self, x: ArrayLike) -> FloatArray:
        """``G(q) = dP/dq`` (N m), shape ``(..., 2)``."""
        return self._matrices(x)[2]

    def mass_matrix_derivative(self, x: ArrayLike) -> FloatArray:
        """``dM/dvarphi``, shape ``(..., 2, 2)`` (``dM/dt = dM/dvarphi * varphi_dot``)."""
        return self._matrices(x)[3]

    def _outputs(self, x: ArrayLike, u: ArrayLike) -> tuple[FloatArray, ...]:
        return self._outputs_internal(self.to_internal(x), u)

    def _outputs_internal(self, xi: FloatArray, u: ArrayLike) -> tuple[FloatArray, ...]:
        lead = xi.shape[:-1]
        uu = np.broadcast_to(np.asarray(u, dtype=float), lead).reshape(1, -1)
        outs = self.f_outputs(self._columns(xi), uu)
        qdd = np.asarray(outs[0]).T.reshape((*lead, 2))
        rest = tuple(np.asarray(o).reshape(lead) for o in outs[1:])
        return (qdd, *rest)

    def acceleration(self, x: ArrayLike, u: ArrayLike = 0.0) -> FloatArray:
        """Forward dynamics ``q_dd = M^-1 (B u - C q_dot - G)`` (rad/s^2), shape ``(..., 2)``."""
        return self._outputs(x, u)[0]

    def energy(self, x: ArrayLike) -> FloatArray:
        """Total mechanical energy ``K + P`` (J)."""
        return self._outputs(x, 0.0)[1]

    def constraint_forces(self, x: ArrayLike, u: ArrayLike = 0.0) -> tuple[FloatArray, FloatArray]:
        """Normal and friction force on the ball (N) under torque ``u``.

        ``F_n > 0`` means the frame pushes the ball (contact holds); ``F_s`` is
        along ``Pi tau`` (direction of increasing ``phi``). No slip requires
        ``|F_s| <= mu F_n``.
        """
        out = self._outputs(x, u)
        return out[2], out[3]

    def constraint_forces_internal(
        self, xi: ArrayLike, u: ArrayLike = 0.0
    ) -> tuple[FloatArray, FloatArray]:
        """:meth:`constraint_forces` at internal states ``(theta, phi, theta_dot,
        varphi_dot)``, without inverting ``varphi = g(phi)``."""
        out = self._outputs_internal(_as_states(xi, "xi"), u)
        return out[2], out[3]

    def ball_spin(self, x: ArrayLike) -> FloatArray:
        """Ball angular velocity ``omega_b = theta_dot - s' varphi_dot / R`` (rad/s, CCW)."""
        return self._outputs(x, 0.0)[4]

    def state_derivative(self, x: ArrayLike, u: ArrayLike = 0.0) -> FloatArray:
        """``dx/dt`` of the public state, shape like ``x``."""
        qdd = self.acceleration(x, u)
        arr = _as_states(x, "x")
        return np.concatenate([arr[..., 2:4], qdd], axis=-1)
