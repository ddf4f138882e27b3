from __future__ import annotations

import numpy as np
import pytest

from butterfly_robot import Robot


@pytest.fixture(scope="session")
def robot() -> Robot:
    """The thesis' default robot (butterfly frame)."""
    return Robot()


@pytest.fixture(scope="session")
def reduced(robot: Robot):
    """The thesis' VHC, ``Theta = varphi - 0.49 sin(2 varphi)``, on the default robot."""
    from butterfly_robot.planning import ReducedDynamics
    from butterfly_robot.planning.vhc import SineVHC

    return ReducedDynamics(robot.dynamics, SineVHC(0.49))


def integrate_free(robot: Robot, x0, t_end: float, rtol: float = 1e-12):
    """Integrate the zero-torque model in the internal coordinates with DOP853."""
    from scipy.integrate import solve_ivp

    d = robot.dynamics
    xi0 = d.to_internal(np.asarray(x0, dtype=float))
    sol = solve_ivp(
        lambda t, y: np.asarray(d.f_xi_dot(y, 0.0)).ravel(),
        (0.0, t_end),
        xi0,
        method="DOP853",
        rtol=rtol,
        atol=rtol,
        dense_output=True,
    )
    assert sol.success, sol.message
    return sol


def run_sanitized_main(exe, inputs):
    """Feed ``inputs`` (``(t, counts, camera or None)`` per tick) to a line-protocol
    program built with the sanitizers; returns its torques, after asserting that it
    ended cleanly and that no sanitizer reported anything."""
    import subprocess

    lines = []
    for t, counts, cam in inputs:
        extra = "" if cam is None else " " + " ".join(repr(v) for v in cam)
        lines.append(f"{t!r} {counts!r}{extra}")
    proc = subprocess.run(
        [str(exe)],
        input="\n".join(lines) + "\n",
        capture_output=True,
        text=True,
        env={"ASAN_OPTIONS": "detect_leaks=1:abort_on_error=0"},
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "runtime error" not in proc.stderr and "ERROR: AddressSanitizer" not in proc.stderr
    return [float(line.split()[1]) for line in proc.stdout.splitlines()]
