"""The fixed-step integrators of the plant and the filter (``control/observer.py``):
RK4 with the axle friction, Kutta's third-order method, checked against an adaptive
integrator, their classical orders and the friction law of the docstring."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from butterfly_robot.control.observer import rk3_step_function, rk4_step_function

# A state away from the friction's kink: every speed non-zero, theta_dot and varphi_dot
# of opposite signs (so that reading one for the other changes the friction).
X_FORWARD = (0.3, 0.7, 0.5, -4.0)
X_BACKWARD = (-0.4, 2.1, -0.5, 4.0)
U = 0.02  # N m


@pytest.fixture(scope="module")
def dyn(robot):
    return robot.dynamics


def _step(fn, xi, u):
    return np.asarray(fn(xi, u)).ravel()


def _friction(theta_dot, coulomb, viscous, smoothing, coulomb_backward):
    """The docstring's axle friction (N m), written out in NumPy."""
    c = coulomb if theta_dot > 0 else coulomb_backward
    return -c * math.tanh(theta_dot / smoothing) - viscous * theta_dot


def _reference(dyn, xi, u, h, friction=lambda w: 0.0):
    """``xi(h)`` of ``xi_dot = f(xi, u + friction(theta_dot))`` by DOP853 at 1e-13."""

    def rhs(_t, y):
        return np.asarray(dyn.f_xi_dot(y, u + friction(y[2]))).ravel()

    sol = solve_ivp(rhs, (0.0, h), xi, method="DOP853", rtol=1e-13, atol=1e-13)
    assert sol.success, sol.message
    return sol.y[:, -1]


@pytest.mark.parametrize(
    ("make", "order"), [(rk4_step_function, 4), (rk3_step_function, 3)], ids=["rk4", "rk3"]
)
def test_global_error_falls_as_the_classical_order(dyn, make, order):
    """Over T = 0.05 s in 8 and 16 substeps the error falls by about 2^order (16 for
    RK4, 8 for Kutta's third-order method), against DOP853 (errors 3e-9 and 1e-6 at 16
    substeps, far above DOP853's 1e-13); and the n substeps of one call are n calls of
    one substep over T / n (to rounding)."""
    xi = dyn.to_internal(np.array(X_FORWARD))
    t_end = 0.05
    exact = _reference(dyn, xi, U, t_end)
    fine = make(dyn, t_end, 16)
    err = [np.max(np.abs(_step(fn, xi, U) - exact)) for fn in (make(dyn, t_end, 8), fine)]
    ratio = err[0] / err[1]
    assert 0.75 * 2**order < ratio < 1.25 * 2**order, (err, ratio)
    one = make(dyn, t_end / 16, 1)
    x = xi
    for _ in range(16):
        x = _step(one, x, U)
    np.testing.assert_allclose(_step(fine, xi, U), x, rtol=0, atol=1e-12)


def test_a_saturated_coulomb_friction_is_a_torque_against_the_motion(dyn):
    """At |theta_dot| = 0.5 rad/s and the default smoothing (1e-2 rad/s) the tanh is 1
    to rounding over the step: the friction is the constant torque ``-coulomb`` forward
    and ``+coulomb_backward`` backward, so the step is the frictionless step under that
    torque; the symmetric model (``coulomb_backward`` left out) uses ``coulomb`` both
    ways."""
    h, n = 2e-3, 2
    bare = rk4_step_function(dyn, h, n)
    sym = rk4_step_function(dyn, h, n, coulomb=2e-3)
    asym = rk4_step_function(dyn, h, n, coulomb=2e-3, coulomb_backward=5e-3)
    fwd = dyn.to_internal(np.array(X_FORWARD))
    back = dyn.to_internal(np.array(X_BACKWARD))
    for fn, xi, torque in (
        (sym, fwd, U - 2e-3),
        (sym, back, U + 2e-3),
        (asym, fwd, U - 2e-3),
        (asym, back, U + 5e-3),
    ):
        np.testing.assert_allclose(_step(fn, xi, U), _step(bare, xi, torque), rtol=0, atol=1e-14)
    # And it is not the frictionless step: the friction moves theta_dot by about
    # h coulomb / J (the frame's inertia is of order 1e-3 kg m^2).
    assert abs(_step(sym, fwd, U)[2] - _step(bare, fwd, U)[2]) > 1e-4


@pytest.mark.parametrize(
    ("x", "smoothing", "coulomb_backward"),
    [
        (X_FORWARD, None, None),
        (X_FORWARD, 0.5, None),
        (X_BACKWARD, 0.5, None),
        (X_FORWARD, 0.5, 5e-3),
        (X_BACKWARD, 0.5, 5e-3),
    ],
    ids=[
        "symmetric-default",
        "symmetric-fwd",
        "symmetric-back",
        "asymmetric-fwd",
        "asymmetric-back",
    ],
)
def test_the_step_integrates_the_docstrings_friction_law(dyn, x, smoothing, coulomb_backward):
    """``-c tanh(theta_dot / smoothing) - viscous theta_dot`` added to ``u``, with ``c =
    coulomb`` while ``theta_dot > 0`` and ``coulomb_backward`` otherwise: one step
    against DOP853 on that law written out here. At smoothing 0.5 rad/s the tanh is
    0.76, not 1; the viscous term (1e-3 N m s) moves theta_dot by about 1e-6 rad/s."""
    h, n, coulomb, viscous = 2e-3, 2, 2e-3, 1e-3
    kwargs = {} if smoothing is None else {"smoothing": smoothing}
    fn = rk4_step_function(
        dyn, h, n, coulomb=coulomb, viscous=viscous, coulomb_backward=coulomb_backward, **kwargs
    )
    s = 1e-2 if smoothing is None else smoothing  # the signature's default
    back = coulomb if coulomb_backward is None else coulomb_backward
    xi = dyn.to_internal(np.array(x))
    exact = _reference(dyn, xi, U, h, lambda w: _friction(w, coulomb, viscous, s, back))
    # RK4 over 1 ms substeps errs by far less than 1e-10 here: the order test's error
    # at 3.1 ms substeps over 50 ms is 3e-9, and falls as dt^4 (3e-11 at 1 ms, over
    # 25 times the time of this step).
    np.testing.assert_allclose(_step(fn, xi, U), exact, rtol=0, atol=1e-10)


def test_the_jacobian_is_the_derivative_of_the_step(dyn):
    """``jacobian=True`` adds ``d xi_next / d xi``: a central difference of the step
    (step 1e-6, error of order 1e-12 / 1e-6 rounding plus 1e-12 truncation)."""
    h, n = 2e-3, 2
    fn = rk4_step_function(dyn, h, n, coulomb=2e-3, viscous=1e-3, smoothing=0.5, jacobian=True)
    assert fn.n_out() == 2
    xi = dyn.to_internal(np.array(X_FORWARD))
    x_next, jac = (np.asarray(o) for o in fn(xi, U))
    np.testing.assert_allclose(
        x_next.ravel(),
        _step(rk4_step_function(dyn, h, n, coulomb=2e-3, viscous=1e-3, smoothing=0.5), xi, U),
        rtol=0,
        atol=1e-14,
    )
    eps = 1e-6
    fd = np.empty((4, 4))
    for j in range(4):
        e = np.zeros(4)
        e[j] = eps
        fd[:, j] = (np.asarray(fn(xi + e, U)[0]).ravel() - np.asarray(fn(xi - e, U)[0]).ravel()) / (
            2 * eps
        )
    np.testing.assert_allclose(jac, fd, rtol=0, atol=1e-7)
    assert rk4_step_function(dyn, h, n).n_out() == 1
