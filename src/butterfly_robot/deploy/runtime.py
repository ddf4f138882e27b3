"""The package's own controller behind the exported C API (for replay).

:class:`PythonController` has the interface of
:class:`~butterfly_robot.deploy.ExportedController` (``init``, ``step_torque``,
``last``) and the same semantics as ``bfr_step`` (``bfr_controller.h``): the first
call computes the torque from the initial estimate; later calls predict over one
period with the torque sent last and apply the encoder; a camera sample is applied at
its capture step (``round((t - t_capture) / h)`` steps back) and the filter replays
up to now; faults latch and send the safe torque. The arithmetic is the exported
library's, bit for bit (the same generated functions, ``ekf_functions``).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from butterfly_robot.control.observer import P0_DIAG, EKFSettings, LatencyEKF
from butterfly_robot.deploy.export import ExportSettings
from butterfly_robot.deploy.library import (
    BAD_INPUT,
    CAMERA_LOST,
    CAMERA_REJECTED,
    DIVERGED,
    ROLLED_BACK,
    SATURATED,
    TIMING,
    StepOutput,
)

__all__ = ["PythonController"]

_MAX_COUNTS = 2.0**53


class PythonController:
    """The package's observer and controller, stepped like the exported library.

    Parameters
    ----------
    stabilizer : butterfly_robot.control.Stabilizer
    observer : EKFSettings
    settings : ExportSettings
    launch_state : array_like, shape (4,)
        Used by ``init(None)``.
    """

    def __init__(
        self, stabilizer: Any, observer: EKFSettings, settings: ExportSettings, launch_state: Any
    ) -> None:
        from butterfly_robot.compiled import use_compiled

        self.stabilizer = stabilizer
        self.observer = observer
        self.settings = settings
        self.control_rate = settings.control_rate
        self.torque_limit = settings.torque_limit
        self.encoder_counts = observer.encoder_counts
        self.h = 1.0 / settings.control_rate
        self._q = 2 * math.pi / observer.encoder_counts
        self._launch = np.asarray(launch_state, dtype=float)
        self._compiled = use_compiled(None)
        lin = stabilizer.design.linearization
        self._direction = 1.0 if lin.varphi_dot0 > 0 else -1.0
        self._ctl = stabilizer.controller
        self._p = self._ctl.reduced.parameter_values
        self.init()

    def init(self, x0: ArrayLike | None = None) -> int:
        x = self._launch if x0 is None else np.asarray(x0, dtype=float)
        self._faults = 0
        self._started = False
        self._t_prev = math.nan
        self._t_cam = math.nan
        self._u_prev = 0.0
        if not np.all(np.isfinite(x)):
            self._faults = BAD_INPUT
            return BAD_INPUT
        dyn = self.stabilizer.robot.dynamics
        self._ekf = LatencyEKF(
            dyn,
            self.h,
            self.settings.history - 2,
            self.observer,
            dyn.to_internal(x),
            np.diag(P0_DIAG),
            compiled=self._compiled,
        )
        self._last = StepOutput(0.0, (0.0, 0.0, 0.0, 0.0), 0.0, (0.0, 0.0, 0.0), 0.0, 0)
        return 0

    @property
    def last(self) -> StepOutput:
        return self._last

    @property
    def last_status(self) -> int:
        return self._last.status

    def step_torque(
        self, t: float, counts: float, camera: tuple[float, float, float] | None = None
    ) -> float:
        s, ekf, warn = self.settings, self._ekf, 0
        if (
            not math.isfinite(t)
            or not math.isfinite(counts)
            or abs(counts) > _MAX_COUNTS
            or (self._started and not t > self._t_prev)
        ):
            self._faults |= BAD_INPUT
        if not self._faults & BAD_INPUT:
            theta = counts * self._q
            if not self._started:
                self._started = True
                self._t_cam = t
            else:
                dt = t - self._t_prev
                if dt < 0.5 * self.h or dt > 1.5 * self.h:
                    warn |= TIMING
                ekf.step(self._u_prev, theta)
            self._t_prev = t
            if camera is not None:
                tc, x, y = camera
                ok = (
                    all(math.isfinite(v) for v in camera)
                    and abs(x) <= s.position_limit
                    and abs(y) <= s.position_limit
                    and tc <= t + 0.5 * self.h
                )
                steps_ago = math.floor((t - tc) / self.h + 0.5) if ok else -1
                if ok and 0 <= steps_ago < len(ekf.history):
                    idx = len(ekf.history) - 1 - steps_ago
                    ekf.camera(steps_ago, np.array([x, y]), ekf.history[idx][3])
                    self._t_cam = max(self._t_cam, tc)
                else:
                    warn |= CAMERA_REJECTED
            if t - self._t_cam > s.camera_timeout:
                self._faults |= CAMERA_LOST
        xi = ekf.xi
        u, x_perp = math.nan, np.full(3, math.nan)
        varphi = math.nan
        if not (np.all(np.isfinite(ekf.x)) and np.all(np.isfinite(ekf.p))):
            self._faults |= DIVERGED
        else:
            varphi = (
                ekf.varphi
                if ekf.radius
                else float(self.stabilizer.robot.dynamics.geometry.g(float(xi[1])))
            )
            out = (
                self._ctl.radius_torque_function()(xi, self._p, ekf.radius_error)
                if ekf.radius
                else self._ctl.f_u(xi, self._p)
            )
            u = float(out[0])
            x_perp = np.asarray(out[1], dtype=float).ravel()
            if not math.isfinite(u) or not abs(x_perp[0]) <= s.y_limit:
                self._faults |= DIVERGED
            if xi[3] * self._direction <= 0:
                self._faults |= ROLLED_BACK
        u = u - ekf.disturbance
        if self._faults:
            u = s.safe_torque
        if not math.isfinite(u):
            u = 0.0
        if u > s.torque_limit:
            u, warn = s.torque_limit, warn | SATURATED
        elif u < -s.torque_limit:
            u, warn = -s.torque_limit, warn | SATURATED
        self._u_prev = u
        origin, period = self._ctl.phase_origin, self._ctl.period
        d = varphi - origin
        self._last = StepOutput(
            u,
            (float(xi[0]), varphi, float(xi[2]), float(xi[3])),
            ekf.disturbance,
            (float(x_perp[0]), float(x_perp[1]), float(x_perp[2])),
            d - period * math.floor(d / period) if math.isfinite(d) else math.nan,
            self._faults | warn,
            ekf.radius_error,
        )
        return u
