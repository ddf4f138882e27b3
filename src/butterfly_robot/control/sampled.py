r"""Sampled-data transverse design: the torque is held for one control period.

The robot's computer computes the torque at the ticks ``t_k`` and holds it (zero-order
hold) for ``h = 1 / control_rate``. Linearized at the orbit, with ``x = x_perp =
(y, y_dot, I)``, ``u_ff(x)`` the partial-feedback-linearizing torque for ``v = 0``,
``G = d u_ff / d x``, ``L b`` the gain from torque to ``y_dd`` (see
:meth:`TransverseLinearization.torque_channel`) and ``du = u - u*(t)``:

.. math::

    \dot x = A_u(t)\, x + B_u(t)\, du_k,\qquad A_u = A - B\,Lb\,G,\qquad B_u = B\,Lb,
    \qquad t \in [t_k, t_k + h),

and the controller's torque ``u_k = u_ff(x_k) + v_k / Lb(x_k)`` is
``du_k = G_k x_k + v_k / Lb_k``. Over one tick

.. math::

    x_{k+1} = A_{d,k}\, x_k + B_{d,k}\, v_k,\qquad A_{d,k} = \Phi_k + \Gamma_k G_k,\qquad
    B_{d,k} = \Gamma_k / Lb_k,

with ``Phi_k``, ``Gamma_k`` the transition of ``A_u`` and its input integral over the
tick (fixed-step RK4, :data:`SUBSTEPS` per tick). The held feed-forward
``u*(t_k) != u*(t)`` moves the sampled loop's own orbit by ``O(h)``; that shift is a
forcing, not part of the linear map, and is left out.

* **Design** (:func:`design_sampled`): the discrete periodic Riccati equation over
  ``N = round(T / h)`` ticks of ``h' = T / N`` (the period is rarely a whole number of
  ticks; ``h'`` differs from ``h`` by at most ``h / 2N``), stage cost
  ``h' (x^T Q x + r v^2)``, iterated backwards one period after the other until
  ``P_0`` repeats. ``v_k = -K_k x_k``.
* **Analysis** (:func:`sampled_multipliers`): for the true ``h`` and any gain ``K(t)``,
  the product of the closed-loop tick maps from a tick at phase 0 to the end of the
  period, the last tick cut at ``T``. Its eigenvalues are the sampled-data Floquet
  multipliers, those of the return map to the section ``varphi = varphi_0`` (mod the
  period) of the sampled nonlinear loop. As ``h -> 0`` they tend to the continuous ones.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from butterfly_robot._checks import real
from butterfly_robot.control.riccati import RiccatiSolution
from butterfly_robot.control.transverse import TransverseLinearization
from butterfly_robot.errors import ConvergenceError

__all__ = [
    "MAX_CONTROL_RATE",
    "MAX_DESIGN_TICKS",
    "SUBSTEPS",
    "check_control_rate",
    "design_sampled",
    "sampled_monodromy",
    "sampled_multipliers",
    "sampled_transverse_system",
    "solve_periodic_dare",
]

FloatArray = NDArray[np.float64]
GainFn = Callable[[ArrayLike], ArrayLike]

#: RK4 substeps per tick for the tick maps ``Phi_k``, ``Gamma_k``.
SUBSTEPS = 8
#: A last tick shorter than this fraction of ``h`` is dropped from the monodromy.
_TAIL_MIN = 1e-9
#: Largest control rate (Hz) of a sampled design, a loop or an export: ten times the
#: robot's 1 kHz loop. The design costs time and memory per tick of the period: on the
#: default orbit (T = 1.95 s) ``butterfly-robot stabilize --control-rate 1e4`` takes
#: 41 s and 140 MB, ``1e5`` 263 s and 420 MB, and 1e7 Hz grew past 20 GB.
MAX_CONTROL_RATE = 1e4
#: Largest number of ticks in one period of a sampled design (``round(T * rate)``):
#: a period of 5 s at 10 kHz, 50 s at 1 kHz (about 100 s of design time at the bound).
MAX_DESIGN_TICKS = 50_000


def check_control_rate(value: object, label: str = "`control_rate`") -> float:
    """``value`` as a control rate in ``(0, MAX_CONTROL_RATE]`` Hz, or a ``ValueError``
    whose message names ``label`` (the setting as the user spelled it) and the bound."""
    return real(
        "control_rate",
        value,
        "Hz",
        lo=0.0,
        lo_open=True,
        hi=MAX_CONTROL_RATE,
        error=ValueError,
        label=label,
    )


def sampled_transverse_system(
    lin: TransverseLinearization, t_start: ArrayLike, durations: ArrayLike
) -> tuple[FloatArray, FloatArray]:
    """Tick maps ``(A_d, B_d)`` of the held-torque transverse system (see module doc).

    Parameters
    ----------
    lin : TransverseLinearization
    t_start : array_like, shape (N,)
        Orbit times at which the ticks start (s).
    durations : array_like, shape (N,) or scalar
        Tick lengths (s), > 0.

    Returns
    -------
    ad : ndarray, shape (N, 3, 3)
    bd : ndarray, shape (N, 3)
        ``x_{k+1} = A_d x_k + B_d v_k``.
    """
    t0 = np.atleast_1d(np.asarray(t_start, dtype=float))
    dur = np.broadcast_to(np.asarray(durations, dtype=float), t0.shape)
    if np.any(~(dur > 0)):
        raise ValueError("`durations` must be > 0")
    n = t0.size

    def rhs(au: FloatArray, bu: FloatArray, m: FloatArray) -> FloatArray:
        out = au @ m
        out[:, :, 3] += bu
        return out

    m = np.zeros((n, 3, 4))
    m[:, :, :3] = np.eye(3)
    dt = dur / SUBSTEPS
    dtm = dt[:, None, None]
    t = t0.copy()
    # The system is linear in m: RK4's two middle stages share their matrices, and the
    # end of one substep is the start of the next.
    start = lin.held_torque_system(t)
    for _ in range(SUBSTEPS):
        mid = lin.held_torque_system(t + dt / 2)
        end = lin.held_torque_system(t + dt)
        k1 = rhs(*start, m)
        k2 = rhs(*mid, m + dtm / 2 * k1)
        k3 = rhs(*mid, m + dtm / 2 * k2)
        k4 = rhs(*end, m + dtm * k3)
        m = m + dtm / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        t = t + dt
        start = end
    phi, gamma = m[:, :, :3], m[:, :, 3]
    _, lb0, g0 = lin.torque_channel(t0)
    ad = phi + gamma[:, :, None] * g0[:, None, :]
    bd = gamma / lb0[:, None]
    return ad, bd


def solve_periodic_dare(
    ad: ArrayLike,
    bd: ArrayLike,
    q: ArrayLike,
    r: float,
    *,
    tol: float = 1e-9,
    max_periods: int = 200,
) -> tuple[FloatArray, FloatArray, int, float]:
    """Periodic stabilizing solution of the discrete Riccati equation.

    ``P_k = Q + A_k^T P_{k+1} A_k - A_k^T P_{k+1} B_k (r + B_k^T P_{k+1} B_k)^{-1}
    B_k^T P_{k+1} A_k`` with ``P_N = P_0``, found by iterating backwards one period
    (``N`` ticks) after the other from ``P_N = Q`` until ``P_0`` repeats to ``tol``
    (relative, Frobenius norm).

    Parameters
    ----------
    ad : array_like, shape (N, n, n)
    bd : array_like, shape (N, n)
        One period of tick maps (single input).
    q : array_like, shape (n, n)
        Stage weight of the state; ``r`` (> 0) that of the input.

    Returns
    -------
    p : ndarray, shape (N + 1, n, n)
        ``P_0 .. P_N`` (``P_N = P_0``).
    k : ndarray, shape (N + 1, n)
        ``v_k = -k_k x_k``; the last row is the first.
    periods : int
    residual : float

    Raises
    ------
    ConvergenceError
        No convergence in ``max_periods`` periods, or a non-finite ``P``.
    """
    a = np.asarray(ad, dtype=float)
    b = np.asarray(bd, dtype=float)
    qm = np.asarray(q, dtype=float)
    rr = real("r", r, lo=0.0, lo_open=True, error=ValueError)
    n_ticks, n = b.shape
    p_next = qm.copy()
    ps = np.empty((n_ticks + 1, n, n))
    ks = np.empty((n_ticks + 1, n))
    residual = np.inf
    for period in range(1, max_periods + 1):
        ps[n_ticks] = p_next
        for k in range(n_ticks - 1, -1, -1):
            ak, bk = a[k], b[k]
            pb = p_next @ bk
            gain = (pb @ ak) / (rr + bk @ pb)
            pk = qm + ak.T @ p_next @ ak - np.outer(ak.T @ pb, gain)
            pk = 0.5 * (pk + pk.T)
            ps[k] = pk
            ks[k] = gain
            p_next = pk
        if not np.all(np.isfinite(ps)):
            raise ConvergenceError("the discrete periodic Riccati iteration became non-finite")
        residual = float(np.linalg.norm(ps[0] - ps[n_ticks])) / max(
            float(np.linalg.norm(ps[0])), 1e-300
        )
        if residual <= tol:
            ps[n_ticks] = ps[0]
            ks[n_ticks] = ks[0]
            return ps, ks, period, residual
    raise ConvergenceError(
        f"the discrete periodic Riccati iteration did not converge in {max_periods} periods "
        f"(last relative change {residual:.3g} > tol = {tol:g}); check that the sampled "
        f"transverse system is stabilizable at this control rate or raise max_periods"
    )


def design_sampled(
    lin: TransverseLinearization, control_rate: float, q: ArrayLike, r: float
) -> RiccatiSolution:
    """Sampled-data gains for the orbit of ``lin`` (module doc): ``v_k = -K(t_k) x_k``.

    Parameters
    ----------
    control_rate : float
        Ticks per second (Hz); the period must hold at least 8 ticks.
    q : array_like, shape (3, 3)
        Weight of ``x_perp`` per second (the continuous design's ``Q``).
    r : float
        Weight of ``v`` per second.

    Returns
    -------
    RiccatiSolution
        Samples at the ``N + 1`` tick times ``k T / N`` (the last is the first tick of
        the next period); ``K`` has shape ``(N + 1, 1, 3)``.
    """
    rate = check_control_rate(control_rate)
    n_ticks = round(lin.period * rate)
    if n_ticks > MAX_DESIGN_TICKS:
        raise ValueError(
            f"`control_rate` = {rate:g} Hz gives {n_ticks} ticks per period of the orbit "
            f"(T = {lin.period:.4g} s), more than the {MAX_DESIGN_TICKS} a sampled design "
            f"may take (MAX_DESIGN_TICKS); lower it to at most "
            f"{MAX_DESIGN_TICKS / lin.period:.4g} Hz"
        )
    if n_ticks < 8:
        raise ValueError(
            f"`control_rate` = {rate:g} Hz gives {n_ticks} ticks per period of the orbit "
            f"(T = {lin.period:.4g} s); raise it to at least {8 / lin.period:.3g} Hz"
        )
    hp = lin.period / n_ticks
    t = hp * np.arange(n_ticks + 1, dtype=np.float64)
    ad, bd = sampled_transverse_system(lin, t[:-1], hp)
    qm = np.asarray(q, dtype=float) * hp
    p, k, periods, residual = solve_periodic_dare(ad, bd, qm, float(r) * hp)
    return RiccatiSolution(t, p, k[:, None, :], periods, residual)


def sampled_monodromy(lin: TransverseLinearization, h: float, gain: GainFn) -> FloatArray:
    """Closed-loop map of ``x_perp`` over one period with the torque held for ``h`` (s).

    The ticks are at ``t_k = k h`` from a tick at phase 0; the last one is cut at the
    period ``T``. ``gain(t)`` gives ``K`` (shape ``(..., 3)``) at orbit times ``t``.
    """
    hh = real("h", h, lo=0.0, lo_open=True, error=ValueError)
    n_full = int(np.floor(lin.period / hh))
    t0 = hh * np.arange(n_full)
    tail = lin.period - hh * n_full
    dur = np.full(n_full, hh)
    if tail > _TAIL_MIN * hh:
        t0 = np.append(t0, hh * n_full)
        dur = np.append(dur, tail)
    ad, bd = sampled_transverse_system(lin, t0, dur)
    kk = np.asarray(gain(t0), dtype=float).reshape(-1, 3)
    closed = ad - bd[:, :, None] * kk[:, None, :]
    m = np.eye(3)
    for step in closed:
        m = step @ m
    return m


def sampled_multipliers(lin: TransverseLinearization, h: float, gain: GainFn) -> FloatArray:
    """Sampled-data Floquet multipliers: eigenvalues of :func:`sampled_monodromy`."""
    return np.asarray(np.linalg.eigvals(sampled_monodromy(lin, h, gain)))
