r"""Periodic Riccati differential equation and Floquet analysis.

For a ``T``-periodic linear system ``dx/dt = A(t) x + B(t) v`` and weights ``Q``
(n x n, >= 0) and ``R`` (m x m, > 0), the periodic stabilizing solution of

.. math::  -\dot P = A^T P + P A + Q - P B R^{-1} B^T P,\qquad P(t + T) = P(t)

gives the gain ``K(t) = R^{-1} B(t)^T P(t)`` of the feedback ``v = -K(t) x``. It is
found by integrating backwards in time, one period after the other, until ``P(0)``
repeats to ``tol`` (relative, Frobenius norm): under stabilizability and
detectability the backward flow converges to the stabilizing solution.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import cached_property

import numpy as np
import scipy.linalg as sla
from numpy.typing import ArrayLike, NDArray
from scipy.integrate import solve_ivp
from scipy.interpolate import CubicSpline

from butterfly_robot import _checks
from butterfly_robot.control.transverse import monodromy
from butterfly_robot.errors import ConvergenceError

__all__ = ["RiccatiSolution", "floquet_multipliers", "solve_periodic_riccati"]

FloatArray = NDArray[np.float64]
MatrixFn = Callable[[float], ArrayLike]


@dataclass(frozen=True)
class RiccatiSolution:
    """Periodic solution sampled on ``t`` (uniform over ``[0, T]``, both ends).

    Attributes
    ----------
    t : ndarray, shape (N,)
    P : ndarray, shape (N, n, n)
    K : ndarray, shape (N, m, n)
        ``v = -K x``.
    periods : int
        Backward periods integrated until convergence.
    residual : float
        Relative change of ``P(0)`` over the last period.
    """

    t: FloatArray
    P: FloatArray
    K: FloatArray
    periods: int
    residual: float

    @cached_property
    def _gain_spline(self) -> CubicSpline:
        flat = self.K.reshape(len(self.t), -1).copy()
        flat[-1] = flat[0]  # exact periodicity for the spline
        return CubicSpline(self.t, flat, bc_type="periodic")

    def gain(self, t: ArrayLike) -> FloatArray:
        """``K`` at times ``t``: periodic cubic spline of the samples (smooth in t)."""
        tt = np.mod(np.asarray(t, dtype=float), self.t[-1])
        out = self._gain_spline(tt)
        return np.asarray(out).reshape((*tt.shape, *self.K.shape[1:]))


def _as_b(b: ArrayLike, n: int) -> FloatArray:
    arr = np.asarray(b, dtype=float)
    return arr.reshape(n, -1)


def solve_periodic_riccati(
    a_of_t: MatrixFn,
    b_of_t: MatrixFn,
    period: float,
    q: ArrayLike,
    r: ArrayLike,
    *,
    samples: int = 801,
    tol: float = 1e-9,
    max_periods: int = 200,
    rtol: float = 1e-10,
    initial: str = "averaged",
) -> RiccatiSolution:
    """Periodic stabilizing solution of the Riccati equation (see module doc).

    Parameters
    ----------
    a_of_t, b_of_t : callable
        ``A(t)`` (n x n) and ``B(t)`` (n x m, or length n for m = 1), ``T``-periodic.
    period : float
        T (s).
    q, r : array_like
        Weights (n x n and m x m, or scalars for ``r``).
    samples : int
        Samples of the solution over one period.
    tol : float
        Convergence criterion on ``P(0)`` between two periods.
    max_periods : int
        Periods to integrate before giving up, at least 1.
    initial : {"averaged", "zero"}
        ``P(T)`` to start from: the algebraic solution for the period-averaged
        ``A, B`` (fewer periods), or zero.

    Raises
    ------
    ConvergenceError
        ``P`` did not converge within ``max_periods`` (the pair may not be
        stabilizable) or became non-finite.
    ValueError
        Shapes or definiteness of ``q``, ``r`` are wrong, or ``max_periods`` is not a
        whole number >= 1.
    """
    max_periods = _checks.integer("max_periods", max_periods, lo=1, error=ValueError)
    a0 = np.asarray(a_of_t(0.0), dtype=float)
    n = a0.shape[0]
    b0 = _as_b(b_of_t(0.0), n)
    m = b0.shape[1]
    qm = np.asarray(q, dtype=float)
    rm = np.atleast_2d(np.asarray(r, dtype=float))
    if qm.shape != (n, n) or not np.allclose(qm, qm.T):
        raise ValueError(f"`q` must be a symmetric {n}x{n} matrix, got shape {qm.shape}")
    if np.min(np.linalg.eigvalsh(qm)) < -1e-14:
        raise ValueError("`q` must be positive semi-definite")
    if rm.shape != (m, m) or np.min(np.linalg.eigvalsh(rm)) <= 0:
        raise ValueError(f"`r` must be a positive definite {m}x{m} matrix, got {rm!r}")
    rinv = np.linalg.inv(rm)

    def rhs(t: float, p: FloatArray) -> FloatArray:
        a = np.asarray(a_of_t(t), dtype=float)
        b = _as_b(b_of_t(t), n)
        pm = p.reshape(n, n)
        dp = -(a.T @ pm + pm @ a + qm - pm @ b @ rinv @ b.T @ pm)
        return (0.5 * (dp + dp.T)).ravel()

    # Start from the solution for the period-averaged system when there is one.
    grid = np.linspace(0.0, period, 33)
    a_mean = np.mean([np.asarray(a_of_t(t), dtype=float) for t in grid], axis=0)
    b_mean = np.mean([_as_b(b_of_t(t), n) for t in grid], axis=0)
    if initial not in ("averaged", "zero"):
        raise ValueError(f"`initial` must be 'averaged' or 'zero', got {initial!r}")
    p_end = np.zeros((n, n))
    if initial == "averaged":
        try:
            p_end = sla.solve_continuous_are(a_mean, b_mean, qm, rm)
        except (np.linalg.LinAlgError, ValueError):
            pass
    t_samples = np.linspace(0.0, period, samples)
    residual = np.inf
    for k in range(1, max_periods + 1):
        sol = solve_ivp(
            rhs,
            (period, 0.0),
            p_end.ravel(),
            method="DOP853",
            rtol=rtol,
            atol=rtol * max(1.0, float(np.max(np.abs(p_end)))),
            t_eval=t_samples[::-1],
        )
        if not sol.success or not np.all(np.isfinite(sol.y)):
            raise ConvergenceError(f"periodic Riccati integration failed: {sol.message}")
        p_start = sol.y[:, -1].reshape(n, n)
        scale = max(float(np.linalg.norm(p_start)), 1e-300)
        residual = float(np.linalg.norm(p_start - p_end)) / scale
        p_end = p_start
        if residual <= tol:
            ps = sol.y.T[::-1].reshape(samples, n, n)
            ps = 0.5 * (ps + ps.transpose(0, 2, 1))
            bs = np.stack([_as_b(b_of_t(t), n) for t in t_samples])
            ks = np.einsum("ij,tkj,tkl->til", rinv, bs, ps)
            return RiccatiSolution(t_samples, ps, ks, k, residual)
    raise ConvergenceError(
        f"periodic Riccati did not converge in {max_periods} periods (last relative change "
        f"{residual:.3g} > tol = {tol:g}); check that (A, B) is stabilizable or raise max_periods"
    )


def floquet_multipliers(
    a_of_t: MatrixFn,
    b_of_t: MatrixFn,
    solution: RiccatiSolution,
    rtol: float = 1e-10,
) -> FloatArray:
    """Eigenvalues of the closed-loop monodromy of ``dx/dt = (A - B K) x`` over one period."""
    period = float(solution.t[-1])
    n = solution.P.shape[1]

    def acl(t: float) -> FloatArray:
        a = np.asarray(a_of_t(t), dtype=float)
        b = _as_b(b_of_t(t), n)
        return np.asarray(a - b @ solution.gain(t), dtype=float)

    return np.asarray(np.linalg.eigvals(monodromy(acl, period, rtol)))
