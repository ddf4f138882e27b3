"""Controllers for the simulator: ``u = controller(t, x)``.

A controller is any callable ``(t, x) -> u`` with ``t`` in s, ``x`` the public state
``(theta, varphi, theta_dot, varphi_dot)`` (shape ``(4,)``, rad and rad/s) and ``u``
the motor torque in N m (counter-clockwise positive). Controllers of this package
also provide ``torque_internal(t, xi)`` on the internal state
``xi = (theta, phi, theta_dot, varphi_dot)``, which spares the inversion of
``varphi = g(phi)`` at every step; the simulator uses it when present. With
``torque_function()``, which returns the torque as a CasADi function ``u = f(xi, p)``
and its parameters ``p``, the native simulator (``SimulationOptions(compiled=True)``)
runs the whole loop in compiled C.
"""

from __future__ import annotations

from collections.abc import Callable
from functools import cache
from typing import Any, Protocol, runtime_checkable

import casadi as ca
import numpy as np
from numpy.typing import NDArray

from butterfly_robot.planning.reduced import ReducedDynamics

__all__ = ["Controller", "FeedForward", "ZeroTorque", "compiled_torque"]


@runtime_checkable
class Controller(Protocol):
    """``u = controller(t, x)`` (N m); ``name`` labels the run's metadata."""

    name: str

    def __call__(self, t: float, x: NDArray[np.float64]) -> float: ...


class ZeroTorque:
    """``u = 0``: the frame turns freely."""

    name = "none"

    def __call__(self, t: float, x: NDArray[np.float64]) -> float:
        return 0.0

    def torque_internal(self, t: float, xi: NDArray[np.float64]) -> float:
        return 0.0

    def torque_function(self) -> tuple[ca.Function, NDArray[np.float64]]:
        """``(f, p)`` with ``u = f(xi, p)``: the torque as a CasADi function (for the
        native simulator)."""
        return _zero_torque_function(), np.zeros(1)

    def describe(self) -> dict[str, Any]:
        return {"name": self.name}


class FeedForward:
    """Thesis eq. 4.4: the torque that keeps ``theta = Theta(varphi)`` if the state is on it.

    ``u = [M11 M12] (Phi' varphi_dd + Phi'' varphi_dot^2) + [C11 C12] q_dot + G1`` with
    ``varphi_dd = -(beta varphi_dot^2 + gamma)/alpha`` at the measured ``varphi, varphi_dot``
    and ``M, C, G`` at the measured state. There is no feedback: errors are not corrected.
    """

    name = "feedforward"

    def __init__(self, reduced: ReducedDynamics) -> None:
        self.reduced = reduced

    def torque_internal(self, t: float, xi: NDArray[np.float64]) -> float:
        return float(self.reduced.f_feedforward(xi, self.reduced.parameter_values))

    def __call__(self, t: float, x: NDArray[np.float64]) -> float:
        xi = self.reduced.dynamics.to_internal(np.asarray(x, dtype=float))
        return self.torque_internal(t, xi)

    def torque_function(self) -> tuple[ca.Function, NDArray[np.float64]]:
        """``(f, p)`` with ``u = f(xi, p)`` (for the native simulator)."""
        return self.reduced.f_feedforward, self.reduced.parameter_values

    def describe(self) -> dict[str, Any]:
        return {"name": self.name, "vhc": self.reduced.vhc.to_config()}


@cache
def _zero_torque_function() -> ca.Function:
    # One function object per process: the native simulator keeps its library per object.
    xi, p = ca.SX.sym("xi", 4), ca.SX.sym("p", 1)
    return ca.Function("u_zero", [xi, p], [ca.SX.zeros(1, 1)])


def compiled_torque(controller: Any) -> Callable[[float, NDArray[np.float64]], float]:
    """``controller.torque_internal(t, xi)`` as compiled C, built from the controller's
    ``torque_function()`` (see :mod:`butterfly_robot.compiled`)."""
    from butterfly_robot.compiled import compile_function

    f, p = controller.torque_function()
    fn = compile_function(f)
    return lambda t, xi: float(fn.first(xi, p)[0])
