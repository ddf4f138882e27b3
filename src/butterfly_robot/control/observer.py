r"""State estimation from a slow, late camera and a quantized encoder.

An extended Kalman filter on the controller's (nominal) model, in the internal state
``xi = (theta, phi, theta_dot, varphi_dot)``, runs at the control rate:

* **predict** with the applied torque over one control period (one step of Kutta's
  third-order Runge-Kutta method on the nominal model; the covariance with the
  first-order transition matrix, Jacobian by automatic differentiation), process noise
  from an acceleration uncertainty ``sigma_acc`` (rad/s^2) on both axes:
  ``Q = diag(s h^3/3, s h^3/3, s h, s h)``, ``s = sigma_acc^2``;
* **encoder** update every period, right after the prediction and in the same generated
  function: ``theta`` with variance ``q^2 / 12`` (``q = 2 pi / counts``);
* **disturbance** (offset-free control, optional): a torque ``d`` (N m) that acts on
  the frame with the motor's, ``u + d``, modelled as a random walk of intensity
  ``disturbance_sigma`` (N m per sqrt(s)). It absorbs what the model leaves out in the
  torque channel: axle friction, a wrong frame inertia or ball mass. The controller
  then commands ``u - d_hat``, and a constant disturbance leaves no standing error;
* **ball radius** (optional, ``radius_std``): the relative error ``eps`` of the ball
  radius, a constant (a random walk of :data:`RADIUS_SIGMA` per sqrt(s), so the filter
  keeps listening) with prior std ``radius_std``. The prediction then runs on the model
  of a ball of radius ``R_b (1 + eps)`` and inertia ``J_b (1 + eps)^2`` (the same ball,
  larger), and the camera's radial distance is measured too. The radius is the part of
  a model error that the disturbance torque cannot absorb: it changes the ball's path
  and its rolling, not the torque channel (docs/stabilization.md);
* **camera** update when a frame arrives: the ball centre's polar angle in the body frame,
  ``varphi = atan2`` of ``Pi(theta_enc)^T p_world`` at the capture time, variance
  ``(sigma_px / |rho|)^2``; with the radius state, then also its distance from the axis,
  ``|Pi(theta_enc)^T p_world|``, variance ``sigma_px^2`` (the two polar components of an
  isotropic position error are independent to first order). A frame arrives
  ``latency`` after its capture: the filter goes back to the capture step, applies the
  update there and re-runs the prediction and the encoder updates up to now (a
  fixed-lag replay; the buffer holds only the latency).

State layout: ``x = (theta, phi, theta_dot, varphi_dot[, d][, eps])``. With the radius
state ``phi`` is the contact angle on the estimated ball's geometry, and the controller
takes it on that ball's model
(:meth:`~butterfly_robot.control.TransverseController.radius_torque_function`).
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import NDArray

from butterfly_robot._memo import Memo
from butterfly_robot.model._casadi import sx_function
from butterfly_robot.model.dynamics import Dynamics

__all__ = [
    "MAX_LATENCY_S",
    "P0_DIAG",
    "RADIUS_SIGMA",
    "EKFSettings",
    "LatencyEKF",
    "camera_functions",
    "ekf_functions",
    "initial_covariance",
    "process_noise",
    "rk3_step_function",
    "rk4_step_function",
]

FloatArray = NDArray[np.float64]


def rk4_step_function(
    dynamics: Dynamics,
    h: float,
    substeps: int,
    *,
    coulomb: float = 0.0,
    viscous: float = 0.0,
    smoothing: float = 1e-2,
    jacobian: bool = False,
    coulomb_backward: float | None = None,
) -> ca.Function:
    """``xi_next = step(xi, u)``: RK4 over ``h`` (s) in ``substeps``, torque held constant.

    The axle friction ``-c tanh(theta_dot / smoothing) - viscous theta_dot`` (N m) adds
    to ``u``, with ``c = coulomb`` while ``theta_dot > 0`` and ``c = coulomb_backward``
    (default: ``coulomb``) otherwise. With ``jacobian=True`` the function also returns
    ``d xi_next / d xi``.
    """
    c_back = coulomb if coulomb_backward is None else coulomb_backward
    s = dynamics.sym
    xi, u = s.xi, s.u
    f = sx_function("f", [xi, u], [s.xi_dot()])

    def fric(x: ca.SX) -> ca.SX:
        if c_back == coulomb:  # the symmetric model, as it always was (same expressions)
            return -coulomb * ca.tanh(x[2] / smoothing) - viscous * x[2]
        c = ca.if_else(x[2] > 0, coulomb, c_back)
        return -c * ca.tanh(x[2] / smoothing) - viscous * x[2]

    x = rk4_expression(lambda x, v: f(x, v), xi, u, h, substeps, fric)
    outs = [x, ca.jacobian(x, xi)] if jacobian else [x]
    return sx_function("rk4_step", [xi, u], outs)


def rk4_expression(
    f: Callable[[ca.SX, ca.SX], ca.SX],
    xi: ca.SX,
    u: ca.SX,
    h: float,
    substeps: int,
    friction: Callable[[ca.SX], ca.SX],
) -> ca.SX:
    """The state after ``h`` (s) of RK4 in ``substeps`` on ``xi_dot = f(xi, u + friction(xi))``
    with ``u`` held, as an expression in ``xi`` and ``u``."""
    dt = h / substeps
    x = xi
    for _ in range(substeps):
        k1 = f(x, u + friction(x))
        x2 = x + dt / 2 * k1
        k2 = f(x2, u + friction(x2))
        x3 = x + dt / 2 * k2
        k3 = f(x3, u + friction(x3))
        x4 = x + dt * k3
        k4 = f(x4, u + friction(x4))
        x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return x


def rk3_step_function(dynamics: Dynamics, h: float, substeps: int) -> ca.Function:
    """``xi_next = step(xi, u)``: Kutta's third-order Runge-Kutta method over ``h`` (s)
    in ``substeps``, torque held constant, no axle friction (the filter's model).

    Per substep ``dt``: ``k1 = f(x)``, ``k2 = f(x + dt/2 k1)``, ``k3 = f(x - dt k1 +
    2 dt k2)``, ``x + dt/6 (k1 + 4 k2 + k3)``."""
    s = dynamics.sym
    f = sx_function("f", [s.xi, s.u], [s.xi_dot()])
    xi, u = s.xi, s.u
    return sx_function("rk3_step", [xi, u], [rk3_expression(f, xi, u, h, substeps)])


def rk3_expression(
    f: Callable[[ca.SX, ca.SX], ca.SX], xi: ca.SX, u: ca.SX, h: float, substeps: int
) -> ca.SX:
    """The state after ``h`` (s) of Kutta's third-order method in ``substeps`` on
    ``xi_dot = f(xi, u)`` with ``u`` held, as an expression in ``xi`` and ``u``."""
    dt = h / substeps
    x = xi
    for _ in range(substeps):
        k1 = f(x, u)
        k2 = f(x + dt / 2 * k1, u)
        k3 = f(x - dt * k1 + 2 * dt * k2, u)
        x = x + dt / 6 * (k1 + 4 * k2 + k3)
    return x


#: Steps of the filter's prediction per control period (Kutta's third-order method). One
#: step of 1 ms errs by at most 2.1e-7 rad/s per period on the default robot's realistic
#: run, an acceleration error of 2.1e-4 rad/s^2, where the calibrated filter assumes an
#: uncertainty of 0.01 rad/s^2 (``SIGMA_ACC_CALIBRATED``; ``examples/plant_substeps.py``).
#: RK4 erred 5.2e-9 rad/s, at a third more work per prediction.
FILTER_SUBSTEPS = 1
#: Prior std of the disturbance torque (N m).
DISTURBANCE_STD0 = 5e-3
#: Random-walk intensity of the relative ball-radius error (1/sqrt(s)). The radius is
#: a constant; the floor keeps the filter from trusting its estimate beyond what the
#: model's other errors allow (2e-4 of drift over 4 s, against a radius the camera
#: pins to about 1e-3 in a second).
RADIUS_SIGMA = 1e-4
#: Initial covariance of the estimate ``(theta, phi, theta_dot, varphi_dot)`` that the
#: realistic loop and the exported controller start from (rad^2, rad^2/s^2).
P0_DIAG = (1e-8, 1e-6, 1e-4, 1e-2)
#: Largest camera latency (s) a loop or an export may assume: 125 times the robot's 8 ms.
#: The observer keeps a state and a covariance per tick of the latency; a latency of
#: 10^4 s at 1 kHz took 2.9 GB (``butterfly-robot simulate --controller stabilizing
#: --realistic --camera-latency 1e4 --duration 1``).
MAX_LATENCY_S = 1.0


@dataclass(frozen=True)
class EKFSettings:
    """Noise levels the filter assumes.

    Attributes
    ----------
    sigma_acc : float
        Acceleration uncertainty (rad/s^2) of the model on each axis.
    camera_noise : float
        Std of the measured ball-centre position (m).
    encoder_counts : int
        Counts per revolution of the frame encoder.
    disturbance_sigma : float or None
        Random-walk intensity of the disturbance torque (N m / sqrt(s)); ``None``: no
        disturbance state.
    radius_std : float or None
        Prior std of the relative ball-radius error ``eps`` (0.05: 5 %); ``None``: no
        radius state, and the camera's radial distance is not used.
    """

    sigma_acc: float = 0.5
    camera_noise: float = 5e-4
    encoder_counts: int = 8192
    disturbance_sigma: float | None = None
    radius_std: float | None = None

    @property
    def n_states(self) -> int:
        """Length of the filter's state ``(theta, phi, theta_dot, varphi_dot[, d][, eps])``."""
        return 4 + (self.disturbance_sigma is not None) + (self.radius_std is not None)

    @property
    def radius_index(self) -> int | None:
        """Index of ``eps`` in the state, or ``None``."""
        return None if self.radius_std is None else self.n_states - 1


@dataclass(frozen=True)
class _RadiusModel:
    """The nominal model with the ball radius ``R_b (1 + eps)`` and inertia
    ``J_b (1 + eps)^2`` (mass and frame as nominal), as CasADi functions of ``eps``."""

    f: ca.Function  # xi_dot = f(xi, u, eps)
    camera: ca.Function  # (g, dg/dphi, dg/deps, |rho|, d|rho|/dphi, d|rho|/deps) of (phi, eps)


_RADIUS_MODELS: Memo[_RadiusModel] = Memo(4, by_value=True)


def _radius_model(dynamics: Dynamics, prefix: str = "") -> _RadiusModel:
    """The model of :class:`_RadiusModel` (memoized by the parameters: it costs about
    0.2 s to build), its ``camera`` named with ``prefix``."""
    model = _RADIUS_MODELS.get((dynamics.params,), lambda: _build_radius_model(dynamics))
    if not prefix:
        return model
    phi, eps = ca.SX.sym("phi"), ca.SX.sym("eps")
    return _RadiusModel(
        model.f,
        sx_function(prefix + "camera_radius", [phi, eps], list(model.camera(phi, eps))),
    )


def _build_radius_model(dynamics: Dynamics) -> _RadiusModel:
    from butterfly_robot.control.radius import ball_model

    ball = ball_model(dynamics.params)
    s, p, eps, pv = ball.sym, ball.p_model, ball.eps, ball.p_ball
    f_p = sx_function("f_p", [s.xi, s.u, p], [s.xi_dot()])
    f = sx_function("f_eps", [s.xi, s.u, eps], [f_p(s.xi, s.u, pv)])
    geo = s.geo
    cam_p = sx_function("cam_p", [geo.phi, p], [geo.g, ca.norm_2(geo.rho)])
    phi = ca.SX.sym("phi")
    g, rho = cam_p(phi, pv)
    both = ca.vertcat(phi, eps)
    jg, jr = ca.jacobian(g, both), ca.jacobian(rho, both)
    camera = sx_function("camera_radius", [phi, eps], [g, jg[0], jg[1], rho, jr[0], jr[1]])
    return _RadiusModel(f, camera)


def _filter_step(
    dynamics: Dynamics, h: float, offset_free: bool, radius: _RadiusModel | None = None
) -> ca.Function:
    """``(x_next, F) = step(x, u)``: ``x_next`` by one third-order step over ``h``, the
    torque ``u`` (plus ``d`` for ``x = (xi, d[, eps])``) held, on the model of the ball
    radius ``eps`` with ``radius``; ``F = I + h A`` with ``A`` the Jacobian of the
    continuous dynamics at ``x`` (``d`` and ``eps`` constant).

    ``F`` is the first-order transition matrix, not the Jacobian of the step: they
    differ by ``O(h^2 |A|^2)`` (below 1e-3 of ``F`` at 1 kHz on these robots), far inside
    what the process noise stands for, and it costs a sixth (docs/decisions.md)."""
    n = 4 + offset_free + (radius is not None)
    x = ca.SX.sym("x", n)
    u = ca.SX.sym("u")
    torque = u + x[4] if offset_free else u
    if radius is None:
        step = rk3_step_function(dynamics, h, FILTER_SUBSTEPS)
        s = dynamics.sym
        f = sx_function("f", [s.xi, s.u], [s.xi_dot()])
        xn = step(x[:4], torque)
        rate = f(x[:4], torque)
    else:
        eps = x[n - 1]

        def f_eps(xi: ca.SX, v: ca.SX) -> ca.SX:
            return radius.f(xi, v, eps)

        xn = rk3_expression(f_eps, x[:4], torque, h, FILTER_SUBSTEPS)
        rate = f_eps(x[:4], torque)
    if n > 4:
        xn = ca.vertcat(xn, x[4:])
        rate = ca.vertcat(rate, ca.SX.zeros(n - 4))
    big_f = ca.SX.eye(n) + h * ca.jacobian(rate, x)
    return sx_function("filter_step", [x, u], [xn, ca.densify(big_f)])


def ekf_functions(
    dynamics: Dynamics, h: float, settings: EKFSettings, prefix: str = ""
) -> tuple[ca.Function, ca.Function]:
    """The filter's arithmetic as two CasADi functions (``P`` dense, column-major):

    * ``ekf_step(x, P, u, theta_meas, r_enc) -> (x+, P+)``: the prediction over one
      period ``h`` with the torque ``u`` held (one third-order step, ``F = I + h A``,
      ``A = d xi_dot / d x`` at ``x``; see :func:`_filter_step`), then the encoder's
      update with the reading ``theta_meas`` (rad) of variance ``r_enc`` (rad^2). Every
      prediction is followed by an encoder reading, so they are one function: the
      update's row ``e_0`` is a constant, and its zeros drop out of the products;
    * ``ekf_update(x, P, h, innov, r) -> (x + k innov, (I - k h^T) P (I - k h^T)^T +
      r k k^T)`` with ``k = P h / (h^T P h + r)``: one scalar measurement, Joseph form
      (stays symmetric and positive definite); the camera's.

    With ``settings.radius_std`` the state ends with the relative radius error ``eps``
    and the prediction runs on that ball's model (:func:`camera_functions` gives the
    camera's model then).

    Every route (CasADi's virtual machine, the compiled library, the exported C
    controller) evaluates these same expressions in the same order, so the three
    agree bit for bit; a BLAS product would round differently on each machine, and the
    realistic loop amplifies a last-digit difference to 1e-2 N m within seconds.
    """
    offset_free = settings.disturbance_sigma is not None
    n = settings.n_states
    radius = _radius_model(dynamics) if settings.radius_std is not None else None
    step = _filter_step(dynamics, h, offset_free, radius)
    x = ca.SX.sym("x", n)
    p = ca.SX.sym("P", n, n)
    u = ca.SX.sym("u")
    xn, f = step(x, u)
    q = ca.diag(ca.DM(process_noise(h, settings)))
    pn = ca.mtimes(ca.mtimes(f, p), f.T) + q
    theta_meas = ca.SX.sym("theta_meas")
    r_enc = ca.SX.sym("r_enc")
    e0 = ca.DM.zeros(n)
    e0[0] = 1.0
    x_enc, p_enc = _joseph(xn, pn, ca.SX(e0), theta_meas - xn[0], r_enc)
    step = sx_function(
        prefix + "ekf_step",
        [x, p, u, theta_meas, r_enc],
        [ca.densify(x_enc), ca.densify(p_enc)],
    )
    hr = ca.SX.sym("h", n)
    innov = ca.SX.sym("innov")
    r = ca.SX.sym("r")
    xu, pu = _joseph(x, p, hr, innov, r)
    update = sx_function(
        prefix + "ekf_update", [x, p, hr, innov, r], [ca.densify(xu), ca.densify(pu)]
    )
    return step, update


def _joseph(x: ca.SX, p: ca.SX, hr: ca.SX, innov: ca.SX, r: ca.SX) -> tuple[ca.SX, ca.SX]:
    """One scalar measurement ``h^T x`` in Joseph form: ``(x + k innov, (I - k h^T) P
    (I - k h^T)^T + r k k^T)``, ``k = P h / (h^T P h + r)``."""
    n = x.shape[0]
    ph = ca.mtimes(p, hr)
    k = ph / (ca.dot(hr, ph) + r)
    ikh = ca.SX.eye(n) - ca.mtimes(k, hr.T)
    pu = ca.mtimes(ca.mtimes(ikh, p), ikh.T) + r * ca.mtimes(k, k.T)
    return x + k * innov, pu


def camera_functions(dynamics: Dynamics, settings: EKFSettings, prefix: str = "") -> ca.Function:
    """The camera's model as one CasADi function.

    * without a radius state: ``(g, g', |rho|) = camera(phi)`` on the nominal model:
      the ball-centre angle ``varphi = g(phi)`` (rad), its derivative, and the ball
      centre's distance from the axis (m);
    * with one (``settings.radius_std``): ``(g, dg/dphi, dg/deps, |rho|, d|rho|/dphi,
      d|rho|/deps) = camera_radius(phi, eps)`` on the model of the ball radius
      ``R_b (1 + eps)``.
    """
    if settings.radius_std is None:
        geo = dynamics.sym.geo
        return sx_function(prefix + "camera", [geo.phi], [geo.g, geo.g_prime, ca.norm_2(geo.rho)])
    return _radius_model(dynamics, prefix).camera


def process_noise(h: float, settings: EKFSettings) -> list[float]:
    """Diagonal of ``Q`` per step: ``s h^3/3, s h^3/3, s h, s h`` (``s = sigma_acc^2``),
    with the disturbance state ``disturbance_sigma^2 h``, with the radius state
    ``RADIUS_SIGMA^2 h``."""
    s2 = settings.sigma_acc**2
    q_diag = [s2 * h**3 / 3, s2 * h**3 / 3, s2 * h, s2 * h]
    if settings.disturbance_sigma is not None:
        q_diag.append(settings.disturbance_sigma**2 * h)
    if settings.radius_std is not None:
        q_diag.append(RADIUS_SIGMA**2 * h)
    return q_diag


def initial_covariance(settings: EKFSettings, p0: FloatArray) -> FloatArray:
    """The filter's initial covariance: ``p0`` (4 x 4) for ``xi``, then
    :data:`DISTURBANCE_STD0` squared for ``d`` and ``radius_std`` squared for ``eps``."""
    diag = []
    if settings.disturbance_sigma is not None:
        diag.append(DISTURBANCE_STD0**2)
    if settings.radius_std is not None:
        diag.append(settings.radius_std**2)
    n = 4 + len(diag)
    out = np.zeros((n, n))
    out[:4, :4] = p0
    for i, v in enumerate(diag):
        out[4 + i, 4 + i] = v
    return out


class LatencyEKF:
    """Extended Kalman filter with fixed-lag replay for delayed camera frames.

    Parameters
    ----------
    dynamics : Dynamics
        The controller's model.
    h : float
        Control period (s).
    latency_steps : int
        Camera latency in control periods.
    settings : EKFSettings
    xi0 : ndarray, shape (4,)
        Initial estimate (internal coordinates); ``p0`` (4 x 4) its covariance. With a
        disturbance state, ``d`` starts at 0 with std :data:`DISTURBANCE_STD0`; with a
        radius state, ``eps`` at 0 with std ``settings.radius_std``.
    compiled : bool
        Evaluate the prediction and the camera model as compiled C.
    """

    def __init__(
        self,
        dynamics: Dynamics,
        h: float,
        latency_steps: int,
        settings: EKFSettings,
        xi0: FloatArray,
        p0: FloatArray,
        compiled: bool = False,
    ) -> None:
        self.dynamics = dynamics
        self.settings = settings
        self.offset_free = settings.disturbance_sigma is not None
        self.radius = settings.radius_std is not None
        n = settings.n_states
        self.n = n
        step, update = ekf_functions(dynamics, h, settings)
        q_enc = 2 * math.pi / settings.encoder_counts
        self.r_enc = q_enc**2 / 12
        f_cam = camera_functions(dynamics, settings)
        fns: list[Any] = [step, update, f_cam]
        if compiled:
            from butterfly_robot.compiled import compile_function

            fns = [compile_function(f) for f in fns]
        self.step_fn: Any = fns[0]
        self.update_fn: Any = fns[1]
        self.f_cam: Any = fns[2]
        x0 = np.zeros(n)
        x0[:4] = np.asarray(xi0, dtype=float)
        self.x = x0
        self.p = initial_covariance(settings, np.asarray(p0, dtype=float))
        # (x_post, P_post, u applied after, encoder reading) per step, newest last.
        self.history: deque[tuple[FloatArray, FloatArray, float, float]] = deque(
            maxlen=latency_steps + 2
        )

    @property
    def xi(self) -> FloatArray:
        """The estimated internal state ``(theta, phi, theta_dot, varphi_dot)``; with the
        radius state, ``phi`` is the contact angle on the estimated ball's geometry."""
        return self.x[:4]

    @property
    def varphi(self) -> float:
        """The estimated ball-centre angle (rad), on the estimated ball's geometry."""
        if self.radius:
            return self._camera_radius(self.x)[0]
        return float(np.asarray(self.f_cam(self.x[1])[0]).ravel()[0])

    @property
    def disturbance(self) -> float:
        """The estimated disturbance torque ``d`` (N m); 0 without a disturbance state."""
        return float(self.x[4]) if self.offset_free else 0.0

    @property
    def radius_error(self) -> float:
        """The estimated relative ball-radius error ``eps``; 0 without a radius state."""
        return float(self.x[self.n - 1]) if self.radius else 0.0

    def _predict_encoder(
        self, x: FloatArray, p: FloatArray, u: float, theta_meas: float
    ) -> tuple[FloatArray, FloatArray]:
        """Predict over one period with the torque ``u``, then apply the encoder."""
        xn, pn = self.step_fn(x, p, u, theta_meas, self.r_enc)
        n = self.n
        # Compiled outputs are flat and column-major; CasADi's are DM matrices.
        return np.asarray(xn).ravel(), np.asarray(pn).reshape(n, n, order="F")

    def _update_scalar(
        self, x: FloatArray, p: FloatArray, h_row: FloatArray, innov: float, r: float
    ) -> tuple[FloatArray, FloatArray]:
        xu, pu = self.update_fn(x, p, h_row, innov, r)
        return np.asarray(xu).ravel(), np.asarray(pu).reshape(self.n, self.n, order="F")

    def _camera_radius(self, x: FloatArray) -> tuple[float, ...]:
        return tuple(float(np.asarray(v).ravel()[0]) for v in self.f_cam(x[1], x[self.n - 1]))

    def step(self, u_prev: float, theta_meas: float) -> FloatArray:
        """Predict over the last period (torque ``u_prev``) and apply the encoder reading."""
        if self.history:
            self.history[-1] = (*self.history[-1][:2], u_prev, self.history[-1][3])
        x, p = self._predict_encoder(self.x, self.p, u_prev, theta_meas)
        self.x, self.p = x, p
        self.history.append((x.copy(), p.copy(), math.nan, theta_meas))
        return self.x

    def camera(
        self, steps_ago: int, ball_world: FloatArray, theta_enc_at_capture: float
    ) -> FloatArray:
        """Apply a frame captured ``steps_ago`` control periods ago; returns the new estimate."""
        if steps_ago >= len(self.history):
            return self.x  # older than the buffer: drop it
        idx = len(self.history) - 1 - steps_ago
        x, p, _, _ = self.history[idx]
        c, s = math.cos(theta_enc_at_capture), math.sin(theta_enc_at_capture)
        bx = c * ball_world[0] + s * ball_world[1]
        by = -s * ball_world[0] + c * ball_world[1]
        meas = math.atan2(bx, by)
        sigma = self.settings.camera_noise
        h_row = np.zeros(self.n)
        if not self.radius:
            g, gp, rho = (float(v[0]) for v in self.f_cam(x[1]))
            innov = math.remainder(meas - g, 2 * math.pi)
            ratio = sigma / rho
            r = ratio * ratio  # not ** 2: pow() need not round like a product
            h_row[1] = gp
            x, p = self._update_scalar(x, p, h_row, innov, r)
        else:
            k = self.n - 1
            g, g_phi, g_eps, rho, _, _ = self._camera_radius(x)
            ratio = sigma / rho
            h_row[1], h_row[k] = g_phi, g_eps
            x, p = self._update_scalar(
                x, p, h_row, math.remainder(meas - g, 2 * math.pi), ratio * ratio
            )
            # The distance, linearized again at the corrected estimate. sqrt of the
            # sum, not hypot: the C library's and Python's hypot round differently.
            _, _, _, rho, r_phi, r_eps = self._camera_radius(x)
            h_row[1], h_row[k] = r_phi, r_eps
            x, p = self._update_scalar(
                x, p, h_row, math.sqrt(bx * bx + by * by) - rho, sigma * sigma
            )
        self.history[idx] = (x.copy(), p.copy(), self.history[idx][2], self.history[idx][3])
        for j in range(idx + 1, len(self.history)):
            u_before = self.history[j - 1][2]
            x, p = self._predict_encoder(x, p, u_before, self.history[j][3])
            self.history[j] = (x.copy(), p.copy(), self.history[j][2], self.history[j][3])
        self.x, self.p = x, p
        return self.x
