"""Periodic Riccati solver: closed forms, the equation's residual, the docstring's rules.

Small systems only (two states, one input, or scalar); each test runs well under a
second. The references are SciPy's algebraic Riccati solver, an independent backward
integration with ``solve_ivp`` and central differences of the returned samples.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.linalg as sla
from scipy.integrate import solve_ivp

from butterfly_robot import ConvergenceError
from butterfly_robot.control import solve_periodic_riccati

# An unstable, controllable constant pair (companion form), and a periodic one whose
# variation is a pure sine of period T: its period average is (A0, B0) exactly, and so
# is the mean over any uniform grid of [0, T] that keeps both ends (the sine is odd
# about T / 2).
A0 = np.array([[0.0, 1.0], [2.0, -0.5]])
B0 = np.array([0.0, 1.0])
A1 = np.array([[0.3, -0.2], [0.5, 0.4]])
B1 = np.array([0.2, 0.3])
T = 1.3  # no grid of [T, 33], [0, 33] or [1, T] makes the sine average to zero


def a_const(t):
    return A0


def b_const(t):
    return B0


def a_sine(t):
    return A0 + A1 * math.sin(2 * math.pi * t / T)


def b_sine(t):
    return B0 + B1 * math.sin(2 * math.pi * t / T)


def care(a, b, q, r):
    return sla.solve_continuous_are(a, np.reshape(b, (2, -1)), q, np.atleast_2d(r))


def test_a_constant_system_started_at_its_algebraic_solution_converges_in_one_period():
    """Averaged start on a constant system: ``P(T)`` is already the answer."""
    q, r = np.diag([1.0, 0.5]), 0.7
    sol = solve_periodic_riccati(a_const, b_const, 1.0, q, r, samples=11, max_periods=1)
    assert sol.periods == 1
    assert sol.residual <= 1e-9
    p_ref = care(A0, B0, q, r)
    np.testing.assert_allclose(sol.P, np.broadcast_to(p_ref, sol.P.shape), rtol=1e-9, atol=1e-12)
    k_ref = B0[None, :] @ p_ref / r
    np.testing.assert_allclose(sol.K, np.broadcast_to(k_ref, sol.K.shape), rtol=1e-9, atol=1e-12)


def test_one_pass_starts_from_the_algebraic_solution_of_the_period_average():
    """``tol = inf``: one backward period from ``P(T)`` = CARE of the averaged pair.

    Small weights (``||P|| < 1``) so that the residual is checked as a relative change:
    it must be ``||P(0) - P(T)|| / ||P(0)||`` of the returned samples.
    """
    c = 1e-2
    q, r = c * np.eye(2), c * 1.0
    sol = solve_periodic_riccati(a_sine, b_sine, T, q, r, samples=21, tol=np.inf, max_periods=1)
    assert sol.periods == 1
    np.testing.assert_allclose(sol.P[-1], care(A0, B0, q, r), rtol=1e-9, atol=1e-14)
    p0, pt = sol.P[0], sol.P[-1]
    assert np.linalg.norm(p0) < 0.5  # the premise: a relative and an absolute change differ
    change = np.linalg.norm(p0 - pt) / np.linalg.norm(p0)
    assert change > 1e-3  # the pass moved P(0): the check below has teeth
    assert sol.residual == pytest.approx(change, rel=1e-8)


def test_the_samples_solve_the_riccati_equation_and_close_over_the_period():
    """Fourth-order central differences of the samples against ``A'P + PA + Q - PBR^-1B'P``."""
    q, r = np.diag([1.0, 2.0]), 0.5
    samples = 401
    sol = solve_periodic_riccati(a_sine, b_sine, T, q, r, samples=samples)
    np.testing.assert_array_equal(sol.t, np.linspace(0.0, T, samples))
    assert sol.P.shape == (samples, 2, 2) and sol.K.shape == (samples, 1, 2)
    np.testing.assert_allclose(sol.P, sol.P.transpose(0, 2, 1), atol=1e-12)
    assert np.min(np.linalg.eigvalsh(sol.P)) > 0
    scale = np.max(np.abs(sol.P))
    np.testing.assert_allclose(sol.P[0], sol.P[-1], atol=1e-7 * scale)  # periodic
    h = sol.t[1] - sol.t[0]
    for i in range(2, samples - 2, 20):
        a, b, p = a_sine(sol.t[i]), b_sine(sol.t[i])[:, None], sol.P[i]
        p_dot = (8 * (sol.P[i + 1] - sol.P[i - 1]) - (sol.P[i + 2] - sol.P[i - 2])) / (12 * h)
        rhs = a.T @ p + p @ a + q - p @ b @ b.T @ p / r
        np.testing.assert_allclose(-p_dot, rhs, atol=1e-6 * scale)  # O(h^4) differences
        np.testing.assert_allclose(sol.K[i], b.T @ p / r, rtol=1e-12, atol=1e-14)
    # The closed loop v = -K x is stable: its monodromy (the gain linearly interpolated
    # between the samples) has its multipliers inside the unit circle.
    k_flat = sol.K[:, 0, :]

    def closed_loop(t, x):
        k = np.array([np.interp(t, sol.t, k_flat[:, j]) for j in range(2)])
        xm = x.reshape(2, 2)
        return ((a_sine(t) - np.outer(b_sine(t), k)) @ xm).ravel()

    mono = solve_ivp(closed_loop, (0.0, T), np.eye(2).ravel(), rtol=1e-8, atol=1e-10).y[:, -1]
    open_loop = np.max(np.abs(np.linalg.eigvals(sla.expm(A0 * T))))
    assert open_loop > 1  # the premise: without the gain the system is unstable
    assert np.max(np.abs(np.linalg.eigvals(mono.reshape(2, 2)))) < 0.9


def test_a_scalar_periodic_riccati_equation_matches_its_hamiltonian_floquet_solution():
    """``-p' = 2 a p + q - b^2 p^2 / r``: ``p = lambda / x`` on the decaying solution.

    ``(x, lambda)' = [[a, -b^2/r], [-q, -a]] (x, lambda)``; the stabilizing periodic
    ``p`` is ``lambda / x`` along the eigenvector of the one-period monodromy of this
    Hamiltonian system whose multiplier is inside the unit circle.
    """
    period, q, r = 0.8, 1.5, 0.4

    def a(t):
        return 0.5 + 0.8 * math.sin(2 * math.pi * t / period)

    def b(t):
        return 1.0 + 0.6 * math.cos(2 * math.pi * t / period)

    def ham(t, z):
        h = np.array([[a(t), -(b(t) ** 2) / r], [-q, -a(t)]])
        return (h @ z.reshape(2, 2)).ravel()

    t = np.linspace(0.0, period, 41)
    phi = solve_ivp(ham, (0.0, period), np.eye(2).ravel(), t_eval=t, rtol=1e-12, atol=1e-14)
    mult, vecs = np.linalg.eig(phi.y[:, -1].reshape(2, 2))
    v = np.real(vecs[:, np.argmin(np.abs(mult))])
    z = np.einsum("ijt,j->it", phi.y.reshape(2, 2, -1), v)
    p_ref = z[1] / z[0]
    assert np.all(p_ref > 0)
    for initial in ("averaged", "zero"):
        sol = solve_periodic_riccati(
            lambda s: [[a(s)]], lambda s: [b(s)], period, [[q]], r, samples=41, initial=initial
        )
        np.testing.assert_allclose(sol.P[:, 0, 0], p_ref, rtol=1e-7)
        np.testing.assert_allclose(sol.K[:, 0, 0], [b(s) / r for s in t] * p_ref, rtol=1e-7)


def test_max_periods_is_the_number_of_periods_integrated_before_giving_up():
    q, r = np.eye(2), 1.0
    first = solve_periodic_riccati(a_const, b_const, 1.0, q, r, samples=5, initial="zero")
    k = first.periods
    assert k > 3  # from zero it takes several periods
    again = solve_periodic_riccati(
        a_const, b_const, 1.0, q, r, samples=5, initial="zero", max_periods=k
    )
    assert again.periods == k
    with pytest.raises(
        ConvergenceError, match=rf"did not converge in {k - 1} periods.*max_periods"
    ):
        solve_periodic_riccati(
            a_const, b_const, 1.0, q, r, samples=5, initial="zero", max_periods=k - 1
        )
    # Not a single period to integrate is a bad argument, not a failed computation.
    for bad in (0, -3, 2.5):
        with pytest.raises(ValueError, match=r"`max_periods` must be a whole number >= 1"):
            solve_periodic_riccati(a_const, b_const, 1.0, q, r, samples=5, max_periods=bad)


def test_a_positive_semi_definite_q_is_accepted():
    """``Q >= 0`` (the docstring): a singular ``Q`` with ``(A, sqrt Q)`` detectable."""
    q, r = np.diag([1.0, 0.0]), 1.0
    sol = solve_periodic_riccati(a_const, b_const, 1.0, q, r, samples=5, initial="zero")
    np.testing.assert_allclose(sol.P[0], care(A0, B0, q, r), rtol=1e-7)


@pytest.mark.parametrize(
    ("q", "r", "initial", "message"),
    [
        ([[1.0, 0.5], [0.0, 1.0]], 1.0, "zero", r"`q` must be a symmetric 2x2"),
        (np.eye(3), 1.0, "zero", r"`q` must be a symmetric 2x2"),
        (np.diag([1.0, -0.5]), 1.0, "zero", r"`q` must be positive semi-definite"),
        (np.eye(2), -1.0, "zero", r"`r` must be a positive definite 1x1"),
        (np.eye(2), 0.0, "zero", r"`r` must be a positive definite 1x1"),
        (np.eye(2), np.eye(2), "zero", r"`r` must be a positive definite 1x1"),
        (np.eye(2), 1.0, "mean", r"`initial` must be 'averaged' or 'zero'"),
    ],
)
def test_bad_weights_and_start_are_refused_by_name(q, r, initial, message):
    with pytest.raises(ValueError, match=message):
        solve_periodic_riccati(a_const, b_const, 1.0, q, r, samples=5, initial=initial)


def test_a_non_finite_linearization_is_a_convergence_error():
    """``A`` not finite on part of the period: the integration fails, and says so."""

    def a_of(t):
        return A0 if t >= 0.5 else np.full((2, 2), np.nan)

    with pytest.raises(ConvergenceError, match=r"periodic Riccati integration failed"):
        solve_periodic_riccati(a_of, b_const, 1.0, np.eye(2), 1.0, samples=5, max_periods=3)
