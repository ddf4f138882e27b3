r"""Exact geometry of the ball-centre curve.

Conventions (see ``docs/naming.md``):

* ``phi``: polar angle of the **contact point**, ``varphi = g(phi)``: polar angle of
  the **ball centre**; both measured from +y', positive towards +x' (clockwise).
* ``xi(phi) = (sin phi, cos phi)``, ``e(phi) = d xi / d phi = (cos phi, -sin phi)``.
* tangent ``tau = delta_vec' / |delta_vec'|``, normal ``n = k x tau`` (points away
  from the frame for a convex contour).
* signed contour curvature ``kappa_f`` defined by ``d tau / d s_f = -kappa_f n``:
  ``kappa_f > 0`` where the contour is convex (bends towards the frame centre).
* ball centre ``rho = delta_vec + R n``; it moves along the offset curve with
  ``ds / ds_f = 1 + R kappa_f``. The offset curve has a cusp where
  ``1 + R kappa_f <= 0``.

Closed form of ``g``. With ``n = (delta xi - delta' e) / L``, ``L = sqrt(delta^2 + delta'^2)``,

.. math::  g(\phi) = \phi - \operatorname{atan2}(R\,\delta'(\phi),\ \delta(\phi)\,(L + R)),

which is continuous across revolutions and satisfies ``g(phi + 2 pi) = g(phi) + 2 pi``.
Every derivative below comes from CasADi's automatic differentiation of these
expressions; nothing is derived by hand.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike, NDArray

from butterfly_robot.errors import ConvergenceError, FrameGeometryError
from butterfly_robot.model._casadi import sx_function
from butterfly_robot.model.shapes import Shape

__all__ = [
    "AssumptionComparison",
    "Geometry",
    "GeometrySummary",
]

FloatArray = NDArray[np.float64]

#: Points per revolution on which frame validity is checked.
VALIDATION_POINTS = 4096
#: Relative tolerance for "the contour closes" and "the contour is pi-symmetric".
CLOSURE_RTOL = 1e-9
#: Newton iterations allowed when inverting g.
NEWTON_MAX_ITER = 60
#: Points of the table of g that gives Newton its start (over [-pi, 3 pi]).
INVERSE_TABLE_POINTS = 4097


@dataclass(frozen=True)
class SymbolicGeometry:
    """CasADi expressions of the geometry in the symbol ``phi`` (internal use)."""

    phi: ca.SX
    delta: ca.SX
    delta_vec: ca.SX
    tau: ca.SX
    normal: ca.SX
    kappa_f: ca.SX
    rho: ca.SX
    g: ca.SX
    g_prime: ca.SX
    rho_varphi: ca.SX  # d rho / d varphi = s' tau
    s_prime: ca.SX  # ds / dvarphi
    s_second: ca.SX  # d^2 s / dvarphi^2
    path_curvature: ca.SX  # d^2 rho / ds^2 (vector)
    ds_dphi: ca.SX

    def d_dvarphi(self, expr: ca.SX) -> ca.SX:
        """Exact derivative with respect to ``varphi`` of an expression in ``phi``."""
        return ca.jacobian(expr, self.phi) / self.g_prime


def symbolic_geometry(shape: Shape, rolling_radius: float | ca.SX) -> SymbolicGeometry:
    """Build the symbolic geometry of ``shape`` for a ball of rolling radius R (m), a
    number or a CasADi symbol."""
    phi = ca.SX.sym("phi")
    r = rolling_radius
    delta = shape.delta(phi)
    if not isinstance(delta, ca.SX):
        delta = ca.SX(delta)
    d1 = ca.jacobian(delta, phi)
    xi = ca.vertcat(ca.sin(phi), ca.cos(phi))
    e = ca.vertcat(ca.cos(phi), -ca.sin(phi))
    delta_vec = delta * xi
    length = ca.sqrt(delta**2 + d1**2)
    tau = (d1 * xi + delta * e) / length
    normal = ca.vertcat(-tau[1], tau[0])
    kappa_f = -ca.dot(ca.jacobian(tau, phi), normal) / length
    rho = delta_vec + r * normal
    g = phi - ca.atan2(r * d1, delta * (length + r))
    g_prime = ca.jacobian(g, phi)
    rho_phi = ca.jacobian(rho, phi)
    ds_dphi = ca.norm_2(rho_phi)
    s_prime = ds_dphi / g_prime
    rho_varphi = rho_phi / g_prime
    s_second = ca.jacobian(s_prime, phi) / g_prime
    tau_b = rho_phi / ds_dphi
    path_curvature = ca.jacobian(tau_b, phi) / ds_dphi
    return SymbolicGeometry(
        phi=phi,
        delta=delta,
        delta_vec=delta_vec,
        tau=tau,
        normal=normal,
        kappa_f=kappa_f,
        rho=rho,
        g=g,
        g_prime=g_prime,
        rho_varphi=rho_varphi,
        s_prime=s_prime,
        s_second=s_second,
        path_curvature=path_curvature,
        ds_dphi=ds_dphi,
    )


def check_ball_centre_curve(
    phi: FloatArray, kappa: FloatArray, g_prime: FloatArray, rolling_radius: float
) -> None:
    """Raise :class:`FrameGeometryError` if the ball-centre curve has a cusp
    (``1 + R kappa_f <= 0``) or ``g`` is not strictly increasing, on the points ``phi``."""
    margin = 1.0 + rolling_radius * kappa
    if np.min(margin) <= 0:
        i = int(np.argmin(margin))
        raise FrameGeometryError(
            "the ball-centre curve has a cusp: at phi = "
            f"{np.degrees(phi[i]):.3f} deg the concave radius of curvature "
            f"{1 / abs(kappa[i]):.6g} m is smaller than the rolling radius "
            f"R = {rolling_radius:.6g} m (1 + R kappa_f = {margin[i]:.3g}); "
            "use a smaller ball or a smoother frame"
        )
    gp = g_prime
    if np.min(gp) <= 0 or not np.all(np.isfinite(gp)):
        i = int(np.argmin(np.nan_to_num(gp, nan=-np.inf)))
        raise FrameGeometryError(
            f"g(phi) is not strictly increasing: g'(phi) = {gp[i]:.3g} at "
            f"phi = {np.degrees(phi[i]):.3f} deg"
        )


def invert_g(g_and_slope: Any, target: FloatArray, start: FloatArray) -> FloatArray:
    """``phi`` with ``g(phi) = target`` for targets in ``[0, 2 pi)`` (safeguarded Newton
    from ``start``); ``g_and_slope(phi)`` returns ``(g, g')`` at the points ``phi``."""
    # |g(phi) - phi| < pi/2 because the atan2 term has a positive second argument.
    lo = target - np.pi / 2
    hi = target + np.pi / 2
    x = np.asarray(start, dtype=float)
    for _ in range(NEWTON_MAX_ITER):
        gv, gp = (np.asarray(a).reshape(-1) for a in g_and_slope(x)[:2])
        f = gv - target
        lo = np.where(f < 0, x, lo)
        hi = np.where(f > 0, x, hi)
        step = f / gp
        x_new = x - step
        # Strict: a converged point whose step rounds to zero sits on its own bracket
        # end, and must not be sent to the middle of the bracket.
        outside = (x_new < lo) | (x_new > hi) | ~np.isfinite(x_new)
        x_new = np.where(outside, 0.5 * (lo + hi), x_new)
        # A few ulp: at the root, rounding in g makes the Newton step flicker by
        # one or two ulp, and a stricter test only waits for the bracket to close.
        done = np.abs(x_new - x) <= 4 * np.spacing(np.maximum(1.0, np.abs(x)))
        x = x_new
        if np.all(done):
            return x
    raise ConvergenceError(
        "inverting varphi = g(phi) did not converge; is the frame valid (call Geometry.validate())?"
    )


@dataclass(frozen=True)
class GeometrySummary:
    """Shape facts for one frame and ball (lengths in m, angles in degrees).

    ``concave_radius_min_m`` is ``None`` when the contour has no concave part;
    ``cusp_margin`` is ``min(1 + R kappa_f)`` (dimensionless, must be > 0).
    """

    shape: str
    rolling_radius_m: float
    ball_centre_radius_min_m: float
    ball_centre_radius_max_m: float
    max_angle_difference_deg: float
    concave_radius_min_m: float | None
    convex_radius_min_m: float | None
    cusp_margin: float
    g_prime_min: float
    g_prime_max: float
    symmetry_period_rad: float

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dictionary with unit-bearing snake_case keys."""
        return dict(self.__dict__)


@dataclass(frozen=True)
class AssumptionComparison:
    """Difference between the exact geometry and the ``phi = varphi`` assumption.

    Attributes
    ----------
    max_angle_difference_rad : float
        ``max |phi - g(phi)|`` over one revolution.
    max_position_difference_m : float
        ``max |rho_assumed(varphi) - rho_exact(varphi)|`` at equal ball-centre angle.
    varphi, angle_difference, position_difference : ndarray, shape (N,)
        The curves behind the maxima.
    """

    max_angle_difference_rad: float
    max_position_difference_m: float
    varphi: FloatArray
    angle_difference: FloatArray
    position_difference: FloatArray


class Geometry:
    """Exact geometry of the ball-centre curve for one frame and one ball.

    Parameters
    ----------
    shape : Shape
        The frame contour.
    rolling_radius : float
        Effective rolling radius ``R = sqrt(R_b^2 - r_f^2)`` (m).
    validate : bool, default True
        Check that the ball can roll on this frame (raises
        :class:`~butterfly_robot.errors.FrameGeometryError` otherwise).

    Notes
    -----
    Methods take the contact angle ``phi`` (rad) as array-like of any shape and
    return arrays of that shape (vectors get a trailing axis of length 2).
    Convert from the ball-centre angle with :meth:`phi_from_varphi`.
    """

    def __init__(self, shape: Shape, rolling_radius: float, *, validate: bool = True) -> None:
        if not (math.isfinite(rolling_radius) and rolling_radius >= 0):
            raise FrameGeometryError(
                f"`rolling_radius` must be finite and >= 0 (m), got {rolling_radius!r}"
            )
        self.shape = shape
        self.rolling_radius = float(rolling_radius)
        self.sym = symbolic_geometry(shape, self.rolling_radius)
        s = self.sym
        self._f_all = sx_function(
            "geometry",
            [s.phi],
            [
                s.delta,
                s.delta_vec,
                s.tau,
                s.normal,
                s.kappa_f,
                s.rho,
                s.g,
                s.g_prime,
                s.s_prime,
                s.s_second,
                s.path_curvature,
            ],
        )
        self._f_g = sx_function("g", [s.phi], [s.g, s.g_prime])
        self.symmetry_period = self._symmetry_period()
        if validate:
            self.validate()

    # -- evaluation -----------------------------------------------------------------
    def _eval(self, phi: ArrayLike, index: int) -> FloatArray:
        arr = np.asarray(phi, dtype=float)
        if arr.size == 0:
            # CasADi takes a 1 x 0 matrix as a scalar: the output's rows from one point.
            rows = np.asarray(self._f_all(np.zeros((1, 1)))[index]).shape[0]
            return np.empty(arr.shape if rows == 1 else (*arr.shape, rows))
        flat = arr.reshape(1, -1)
        out = np.asarray(self._f_all(flat)[index])
        if out.shape[0] == 1:
            return out.reshape(arr.shape)
        return out.T.reshape((*arr.shape, out.shape[0]))

    def delta(self, phi: ArrayLike) -> FloatArray:
        """Contour radius ``delta(phi)`` (m)."""
        return self._eval(phi, 0)

    def contour(self, phi: ArrayLike) -> FloatArray:
        """Contour point ``delta_vec(phi)`` (m), shape ``(..., 2)``."""
        return self._eval(phi, 1)

    def tangent(self, phi: ArrayLike) -> FloatArray:
        """Unit tangent ``tau(phi)``, shape ``(..., 2)``."""
        return self._eval(phi, 2)

    def normal(self, phi: ArrayLike) -> FloatArray:
        """Unit normal ``n = k x tau``, shape ``(..., 2)``."""
        return self._eval(phi, 3)

    def curvature(self, phi: ArrayLike) -> FloatArray:
        """Signed contour curvature ``kappa_f`` (1/m), positive where convex."""
        return self._eval(phi, 4)

    def ball_centre(self, phi: ArrayLike) -> FloatArray:
        """Ball centre ``rho = delta_vec + R n`` (m) in the body frame, shape ``(..., 2)``."""
        return self._eval(phi, 5)

    def g(self, phi: ArrayLike) -> FloatArray:
        """Ball-centre polar angle ``varphi = g(phi)`` (rad), continuous across revolutions."""
        return self._eval(phi, 6)

    def g_prime(self, phi: ArrayLike) -> FloatArray:
        """``d varphi / d phi``."""
        return self._eval(phi, 7)

    def s_prime(self, phi: ArrayLike) -> FloatArray:
        """Arc-length rate of the ball centre ``ds / d varphi`` (m/rad) at contact angle phi."""
        return self._eval(phi, 8)

    def s_second(self, phi: ArrayLike) -> FloatArray:
        """``d^2 s / d varphi^2`` (m/rad^2) at contact angle phi."""
        return self._eval(phi, 9)

    def path_curvature(self, phi: ArrayLike) -> FloatArray:
        """Curvature vector of the ball-centre path ``d^2 rho / d s^2`` (1/m), ``(..., 2)``."""
        return self._eval(phi, 10)

    def phi_from_varphi(self, varphi: ArrayLike) -> FloatArray:
        """Invert ``varphi = g(phi)`` to machine precision (safeguarded Newton).

        Works for any ``varphi`` (many revolutions): the whole turns are split off
        first, using ``g(phi + 2 pi k) = g(phi) + 2 pi k``.

        Raises
        ------
        ConvergenceError
            If Newton's method does not converge (cannot happen on a validated frame).
        """
        v = np.asarray(varphi, dtype=float)
        if not np.all(np.isfinite(v)):
            raise ValueError("`varphi` must be finite")
        turns = np.floor(v / (2 * np.pi))
        target = (v - 2 * np.pi * turns).reshape(-1)
        # Start from the interpolated inverse of a table of g (error about 1e-6 rad), so
        # Newton needs two or three steps instead of a dozen from phi = varphi.
        grid_phi, grid_varphi = self._inverse_table()
        x = np.interp(target, grid_varphi, grid_phi)
        phi = invert_g(self._g_and_slope, target, x)
        return (phi + 2 * np.pi * turns.reshape(-1)).reshape(v.shape)

    def _g_and_slope(self, x: FloatArray) -> tuple[FloatArray, FloatArray]:
        """``(g, g')`` at the points ``x``; many points go through a compiled point map
        (the same numbers as the virtual machine)."""
        from butterfly_robot.compiled import POINT_MAP_MIN, point_map

        mapped = point_map(self._f_g) if x.size >= POINT_MAP_MIN else None
        if mapped is not None:
            gv, gp = mapped(x)
            return gv, gp
        vm = self._f_g(x.reshape(1, -1))
        return np.asarray(vm[0]).reshape(-1), np.asarray(vm[1]).reshape(-1)

    def _inverse_table(self) -> tuple[FloatArray, FloatArray]:
        # Built once per geometry; g is increasing on a validated frame.
        table = getattr(self, "_g_table", None)
        if table is None:
            phi = np.linspace(-np.pi, 3 * np.pi, INVERSE_TABLE_POINTS)
            varphi = np.asarray(self._f_g(phi.reshape(1, -1))[0]).reshape(-1)
            table = (phi, varphi)
            self._g_table = table
        return table

    # -- the common assumption ---------------------------------------------------------
    def assumed_ball_centre(self, varphi: ArrayLike) -> FloatArray:
        """Ball centre under the common assumption ``phi = varphi``: ``delta_vec + R xi`` (m)."""
        v = np.asarray(varphi, dtype=float)
        xi = np.stack([np.sin(v), np.cos(v)], axis=-1)
        return self.contour(v) + self.rolling_radius * xi

    def compare_with_assumption(self, points: int = 2048) -> AssumptionComparison:
        """Quantify the error of the ``phi = varphi`` assumption over one revolution."""
        phi = np.linspace(0.0, 2 * np.pi, points, endpoint=False)
        varphi = self.g(phi)
        exact = self.ball_centre(phi)
        assumed = self.assumed_ball_centre(varphi)
        dpos = np.linalg.norm(assumed - exact, axis=-1)
        dang = phi - varphi
        return AssumptionComparison(
            max_angle_difference_rad=float(np.max(np.abs(dang))),
            max_position_difference_m=float(np.max(dpos)),
            varphi=varphi,
            angle_difference=dang,
            position_difference=dpos,
        )

    # -- validity ---------------------------------------------------------------------
    def _symmetry_period(self) -> float:
        phi = np.linspace(0.0, 2 * np.pi, 257)
        d0 = self.delta(phi)
        scale = float(np.max(np.abs(d0))) or 1.0
        if np.max(np.abs(self.delta(phi + np.pi) - d0)) <= CLOSURE_RTOL * scale:
            return math.pi
        return 2 * math.pi

    def validate(self) -> None:
        """Check that the ball of radius R can roll on the whole contour.

        Raises
        ------
        FrameGeometryError
            Naming where (phi in degrees) and by how much the frame fails: the
            contour does not close, ``delta <= 0``, the offset curve has a cusp
            (``1 + R kappa_f <= 0``) or ``g`` is not strictly increasing.
        """
        phi = np.linspace(0.0, 2 * np.pi, VALIDATION_POINTS, endpoint=False)
        with np.errstate(all="ignore"):
            d = self.delta(phi)
        if not np.all(np.isfinite(d)):
            i = int(np.argmin(np.isfinite(d)))
            raise FrameGeometryError(
                f"delta(phi) is not finite at phi = {np.degrees(phi[i]):.3f} deg"
            )
        if np.min(d) <= 0:
            i = int(np.argmin(d))
            raise FrameGeometryError(
                f"delta(phi) must be > 0 everywhere; it is {d[i]:.6g} m at "
                f"phi = {np.degrees(phi[i]):.3f} deg"
            )
        scale = float(np.max(d))
        gap = np.abs(self.delta(phi + 2 * np.pi) - d)
        if np.max(gap) > CLOSURE_RTOL * scale:
            i = int(np.argmax(gap))
            raise FrameGeometryError(
                "the contour is not closed: delta(phi + 2 pi) differs from delta(phi) by "
                f"{gap[i]:.3g} m at phi = {np.degrees(phi[i]):.3f} deg; use a 2 pi periodic delta"
            )
        check_ball_centre_curve(phi, self.curvature(phi), self.g_prime(phi), self.rolling_radius)

    def summary(self, points: int = VALIDATION_POINTS) -> GeometrySummary:
        """Shape facts over one revolution (see :class:`GeometrySummary`)."""
        phi = np.linspace(0.0, 2 * np.pi, points, endpoint=False)
        radius = np.linalg.norm(self.ball_centre(phi), axis=-1)
        kappa = self.curvature(phi)
        gp = self.g_prime(phi)
        concave = kappa < -1e-12
        convex = kappa > 1e-12
        cmp = self.compare_with_assumption(points)
        return GeometrySummary(
            shape=self.shape.name,
            rolling_radius_m=self.rolling_radius,
            ball_centre_radius_min_m=float(np.min(radius)),
            ball_centre_radius_max_m=float(np.max(radius)),
            max_angle_difference_deg=float(np.degrees(cmp.max_angle_difference_rad)),
            concave_radius_min_m=(
                float(np.min(1.0 / np.abs(kappa[concave]))) if np.any(concave) else None
            ),
            convex_radius_min_m=(float(np.min(1.0 / kappa[convex])) if np.any(convex) else None),
            cusp_margin=float(np.min(1.0 + self.rolling_radius * kappa)),
            g_prime_min=float(np.min(gp)),
            g_prime_max=float(np.max(gp)),
            symmetry_period_rad=self.symmetry_period,
        )
