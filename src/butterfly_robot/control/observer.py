r"""State estimation from a slow, late camera and a quantized encoder.

An extended Kalman filter on the controller's (nominal) model, in the internal state
``xi = (theta, phi, theta_dot, varphi_dot)``, runs at the control rate:

* **predict** with the applied torque over one control period (RK4 of the nominal model;
  Jacobian by automatic differentiation), process noise from an acceleration
  uncertainty ``sigma_acc`` (rad/s^2) on both axes: ``Q = diag(s h^3/3, s h^3/3, s h, s h)``,
  ``s = sigma_acc^2``;
* **encoder** update every period: ``theta`` with variance ``q^2 / 12`` (``q = 2 pi / counts``);
* **disturbance** (offset-free control, optional): a torque ``d`` (N m) that acts on
  the frame with the motor's, ``u + d``, modelled as a random walk of intensity
  ``disturbance_sigma`` (N m per sqrt(s)). It absorbs what the model leaves out in the
  torque channel: axle friction, a wrong frame inertia or ball mass. The controller
  then commands ``u - d_hat``, and a constant disturbance leaves no standing error;
* **camera** update when a frame arrives: the ball centre's polar angle in the body frame,
  ``varphi = atan2`` of ``Pi(theta_enc)^T p_world`` at the capture time, variance
  ``(sigma_px / |rho|)^2``. A frame arrives ``latency`` after its capture: the filter
  goes back to the capture step, applies the update there and re-runs the prediction and
  the encoder updates up to now (a fixed-lag replay; the buffer holds only the latency).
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

from butterfly_robot.model._casadi import sx_function
from butterfly_robot.model.dynamics import Dynamics

__all__ = [
    "P0_DIAG",
    "EKFSettings",
    "LatencyEKF",
    "ekf_functions",
    "process_noise",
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


#: RK4 steps of the filter's prediction per control period. One step of 1 ms errs by
#: at most 5e-9 rad/s per period on the default robot's realistic run, where the
#: process noise stands for 1.6e-3 rad/s per period (``examples/plant_substeps.py``).
FILTER_SUBSTEPS = 1
#: Prior std of the disturbance torque (N m).
DISTURBANCE_STD0 = 5e-3
#: Initial covariance of the estimate ``(theta, phi, theta_dot, varphi_dot)`` that the
#: realistic loop and the exported controller start from (rad^2, rad^2/s^2).
P0_DIAG = (1e-8, 1e-6, 1e-4, 1e-2)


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
        disturbance state (the filter estimates ``xi`` only).
    """

    sigma_acc: float = 0.5
    camera_noise: float = 5e-4
    encoder_counts: int = 8192
    disturbance_sigma: float | None = None


def _filter_step(dynamics: Dynamics, h: float, offset_free: bool) -> ca.Function:
    """``(x_next, F) = step(x, u)``: ``x_next`` by one RK4 step over ``h``, the
    torque ``u`` (plus ``d`` for ``x = (xi, d)``) held; ``F = I + h A`` with ``A`` the
    Jacobian of the continuous dynamics at ``x`` (``d`` constant).

    ``F`` is the first-order transition matrix, not the Jacobian of the RK4 step: they
    differ by ``O(h^2 |A|^2)`` (below 1e-3 of ``F`` at 1 kHz on these robots), far inside
    what the process noise stands for, and it costs a sixth (3.4k instead of 21k
    operations per prediction, docs/decisions.md)."""
    n = 5 if offset_free else 4
    step = rk4_step_function(dynamics, h, FILTER_SUBSTEPS)
    s = dynamics.sym
    f = sx_function("f", [s.xi, s.u], [s.xi_dot()])
    x = ca.SX.sym("x", n)
    u = ca.SX.sym("u")
    torque = u + x[4] if offset_free else u
    xn = step(x[:4], torque)
    rate = f(x[:4], torque)
    if offset_free:
        xn = ca.vertcat(xn, x[4])
        rate = ca.vertcat(rate, 0)
    big_f = ca.SX.eye(n) + h * ca.jacobian(rate, x)
    return sx_function("filter_step", [x, u], [xn, ca.densify(big_f)])


def ekf_functions(
    dynamics: Dynamics, h: float, settings: EKFSettings, prefix: str = ""
) -> tuple[ca.Function, ca.Function]:
    """The filter's arithmetic as two CasADi functions (``P`` dense, column-major):

    * ``ekf_predict(x, P, u) -> (x_next, F P F^T + Q)``: one RK4 step over ``h``,
      ``F = I + h A`` (``A = d xi_dot / d x`` at ``x``; see :func:`_filter_step`);
    * ``ekf_update(x, P, h, innov, r) -> (x + k innov, (I - k h^T) P (I - k h^T)^T +
      r k k^T)`` with ``k = P h / (h^T P h + r)``: one scalar measurement, Joseph form
      (stays symmetric and positive definite).

    Every route (CasADi's virtual machine, the compiled library, the exported C
    controller) evaluates these same expressions in the same order, so the three
    agree bit for bit; a BLAS product would round differently on each machine, and the
    realistic loop amplifies a last-digit difference to 1e-2 N m within seconds.
    """
    offset_free = settings.disturbance_sigma is not None
    n = 5 if offset_free else 4
    step = _filter_step(dynamics, h, offset_free)
    x = ca.SX.sym("x", n)
    p = ca.SX.sym("P", n, n)
    u = ca.SX.sym("u")
    xn, f = step(x, u)
    q = ca.diag(ca.DM(process_noise(h, settings)))
    pn = ca.mtimes(ca.mtimes(f, p), f.T) + q
    predict = sx_function(prefix + "ekf_predict", [x, p, u], [xn, ca.densify(pn)])
    hr = ca.SX.sym("h", n)
    innov = ca.SX.sym("innov")
    r = ca.SX.sym("r")
    ph = ca.mtimes(p, hr)
    k = ph / (ca.dot(hr, ph) + r)
    ikh = ca.SX.eye(n) - ca.mtimes(k, hr.T)
    pu = ca.mtimes(ca.mtimes(ikh, p), ikh.T) + r * ca.mtimes(k, k.T)
    update = sx_function(
        prefix + "ekf_update", [x, p, hr, innov, r], [ca.densify(x + k * innov), ca.densify(pu)]
    )
    return predict, update


def process_noise(h: float, settings: EKFSettings) -> list[float]:
    """Diagonal of ``Q`` per step: ``s h^3/3, s h^3/3, s h, s h`` (``s = sigma_acc^2``)
    and, with the disturbance state, ``disturbance_sigma^2 h``."""
    s2 = settings.sigma_acc**2
    q_diag = [s2 * h**3 / 3, s2 * h**3 / 3, s2 * h, s2 * h]
    if settings.disturbance_sigma is not None:
        q_diag.append(settings.disturbance_sigma**2 * h)
    return q_diag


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
        disturbance state, ``d`` starts at 0 with std :data:`DISTURBANCE_STD0`.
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
        n = 5 if self.offset_free else 4
        self.n = n
        predict, update = ekf_functions(dynamics, h, settings)
        q_enc = 2 * math.pi / settings.encoder_counts
        self.r_enc = q_enc**2 / 12
        self._h_enc = np.zeros(n)  # the encoder reads theta
        self._h_enc[0] = 1.0
        geo = dynamics.sym.geo
        f_cam = sx_function("cam", [geo.phi], [geo.g, geo.g_prime, ca.norm_2(geo.rho)])
        if compiled:
            from butterfly_robot.compiled import compile_function

            self.predict_fn: Any = compile_function(predict)
            self.update_fn: Any = compile_function(update)
            self.f_cam: Any = compile_function(f_cam)
        else:
            self.predict_fn, self.update_fn, self.f_cam = predict, update, f_cam
        x0 = np.asarray(xi0, dtype=float).copy()
        p_init = np.asarray(p0, dtype=float).copy()
        if self.offset_free:
            x0 = np.append(x0, 0.0)
            p_init = np.pad(p_init, ((0, 1), (0, 1)))
            p_init[4, 4] = DISTURBANCE_STD0**2
        self.x = x0
        self.p = p_init
        # (x_post, P_post, u applied after, encoder reading) per step, newest last.
        self.history: deque[tuple[FloatArray, FloatArray, float, float]] = deque(
            maxlen=latency_steps + 2
        )

    @property
    def xi(self) -> FloatArray:
        """The estimated internal state ``(theta, phi, theta_dot, varphi_dot)``."""
        return self.x[:4]

    @property
    def disturbance(self) -> float:
        """The estimated disturbance torque ``d`` (N m); 0 without a disturbance state."""
        return float(self.x[4]) if self.offset_free else 0.0

    def _predict(self, x: FloatArray, p: FloatArray, u: float) -> tuple[FloatArray, FloatArray]:
        xn, pn = self.predict_fn(x, p, u)
        n = self.n
        # Compiled outputs are flat and column-major; CasADi's are DM matrices.
        return np.asarray(xn).ravel(), np.asarray(pn).reshape(n, n, order="F")

    def _update_scalar(
        self, x: FloatArray, p: FloatArray, h_row: FloatArray, innov: float, r: float
    ) -> tuple[FloatArray, FloatArray]:
        xu, pu = self.update_fn(x, p, h_row, innov, r)
        return np.asarray(xu).ravel(), np.asarray(pu).reshape(self.n, self.n, order="F")

    def _encoder(
        self, x: FloatArray, p: FloatArray, theta_meas: float
    ) -> tuple[FloatArray, FloatArray]:
        return self._update_scalar(x, p, self._h_enc, theta_meas - x[0], self.r_enc)

    def step(self, u_prev: float, theta_meas: float) -> FloatArray:
        """Predict over the last period (torque ``u_prev``) and apply the encoder reading."""
        if self.history:
            self.history[-1] = (*self.history[-1][:2], u_prev, self.history[-1][3])
        x, p = self._predict(self.x, self.p, u_prev)
        x, p = self._encoder(x, p, theta_meas)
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
        g, gp, rho = (float(v[0]) for v in self.f_cam(x[1]))
        meas = math.atan2(bx, by)
        innov = math.remainder(meas - g, 2 * math.pi)
        ratio = self.settings.camera_noise / rho
        r = ratio * ratio  # not ** 2: pow() need not round like a product
        h_row = np.zeros(self.n)
        h_row[1] = gp
        x, p = self._update_scalar(x, p, h_row, innov, r)
        self.history[idx] = (x.copy(), p.copy(), self.history[idx][2], self.history[idx][3])
        for j in range(idx + 1, len(self.history)):
            u_before = self.history[j - 1][2]
            x, p = self._predict(x, p, u_before)
            x, p = self._encoder(x, p, self.history[j][3])
            self.history[j] = (x.copy(), p.copy(), self.history[j][2], self.history[j][3])
        self.x, self.p = x, p
        return self.x
