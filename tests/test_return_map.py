"""The return map of the sampled nonlinear loop (``control/return_map.py``), by routes
independent of its finite differences: the sampled-data multipliers of the linear tick
maps (``control/sampled.py``), the mirror image of the orbit, and the held torque's
approach to the continuous feed-forward's map as the tick shrinks. The orbit is the
default one launched at ``varphi = 1 rad`` (section and phase origin away from 0).

The maps are taken at 250 Hz (a quarter of the robot's rate): 0.6 s each instead of
2.4 s, and the finite differences still agree with the tick maps to 6e-4 (relative).
"""

from __future__ import annotations

import numpy as np
import pytest

from butterfly_robot import Robot, RobotConfig
from butterfly_robot.control import stabilizer_from_config
from butterfly_robot.control.return_map import return_map_jacobian
from butterfly_robot.planning import ReducedDynamics

#: Ticks per second of the maps below (Hz).
RATE = 250.0
#: Relative agreement of the map's eigenvalues with the tick maps' multipliers at RATE
#: (measured 5.4e-4: the central differences' truncation and the RK4 inside a tick).
EIG_RTOL = 3e-3
#: The mirror image x_perp -> (-y, -y_dot, I) (tests/test_mirror.py).
MIRROR = np.diag([-1.0, -1.0, 1.0])


def _stabilizer(varphi: float, varphi_dot: float):
    data = RobotConfig().to_dict()
    data["launch"]["varphi"] = varphi
    data["launch"]["varphi_dot"] = varphi_dot
    return stabilizer_from_config(RobotConfig.from_dict(data))


#: A launch on the default orbit away from ``varphi = 0`` (rad) and its speed there,
#: 0.89 rad/s (the integral of motion of ``RobotConfig()``'s launch at 4.3 rad/s): the
#: section and the phase origin away from 0, and a forward speed below 1 rad/s.
SHIFT = 1.0


@pytest.fixture(scope="module")
def ccw():
    """The default orbit launched counter-clockwise at ``varphi = SHIFT``."""
    cfg = RobotConfig()
    reduced = ReducedDynamics(Robot(cfg.params).dynamics, cfg.vhc)
    iom = reduced.integral_of_motion(cfg.launch.varphi, cfg.launch.varphi_dot)
    speed = float(np.sqrt(iom.speed_squared(np.array([SHIFT]))[0]))
    return _stabilizer(SHIFT, speed)


@pytest.fixture(scope="module")
def ccw_map(ccw):
    """Its map with the default `feedforward` (the docstring: ``"continuous"``)."""
    return return_map_jacobian(ccw.controller, RATE)


def _sorted_eigs(a: np.ndarray) -> np.ndarray:
    return np.sort_complex(np.asarray(a, dtype=complex))


def test_the_default_map_has_the_sampled_multipliers_as_eigenvalues(ccw, ccw_map) -> None:
    """Without `feedforward` the feed-forward is continuous, the orbit an exact solution
    of the loop, and the 3 x 3 map's eigenvalues the tick maps' multipliers, on a section
    and a phase origin away from 0 and a launch slower than 1 rad/s."""
    lin = ccw.design.linearization
    assert ccw.controller.phase_origin == SHIFT and 0 < lin.varphi_dot0 < 1
    assert ccw_map.shape == (3, 3)
    mu = _sorted_eigs(ccw.design.sampled_multipliers(RATE))
    mu_fd = _sorted_eigs(np.linalg.eigvals(ccw_map))
    assert np.max(np.abs(mu_fd - mu) / np.abs(mu)) < EIG_RTOL


def test_the_clockwise_map_is_the_mirror_image(ccw, ccw_map) -> None:
    """The clockwise orbit launched at ``-SHIFT`` with the speed negated is the mirror
    image of the counter-clockwise one, its section ``varphi = -SHIFT - P`` that of
    ``SHIFT + P``: the map is conjugate by ``(y, y_dot, I) -> (-y, -y_dot, I)``. The two
    maps' differences are mirror images too, so they agree far below their truncation
    error: to the rounding of the differences (4e-6 of the largest entry measured)."""
    cw = _stabilizer(-SHIFT, -ccw.design.linearization.varphi_dot0)
    assert cw.design.linearization.varphi_dot0 < 0
    jac = return_map_jacobian(cw.controller, RATE)
    scale = np.max(np.abs(ccw_map))
    np.testing.assert_allclose(MIRROR @ jac @ MIRROR, ccw_map, rtol=0, atol=3e-5 * scale)


def test_the_held_map_tends_to_the_continuous_one_as_the_tick_shrinks(ccw, ccw_map) -> None:
    """The whole torque held: the held feed-forward is a forcing that moves the loop's
    orbit by ``O(h)`` (module doc), so the map comes to the continuous feed-forward's
    as ``h`` goes to 0: measured 0.040 at 250 Hz and 0.023 at 500 Hz in the largest
    entry of the difference (the continuous map's entries are up to 0.0063; a first
    order would halve it). The held loop stays stable."""
    err = []
    for rate in (RATE, 2 * RATE):
        cont = ccw_map if rate == RATE else return_map_jacobian(ccw.controller, rate)
        held = return_map_jacobian(ccw.controller, rate, feedforward="held")
        assert np.max(np.abs(np.linalg.eigvals(held))) < 1
        err.append(np.max(np.abs(held - cont)))
    assert err[1] < 0.75 * err[0]
    assert err[0] < 0.1


def test_bad_arguments_are_refused_by_name(ccw) -> None:
    with pytest.raises(ValueError, match=r"`feedforward` must be 'continuous' or 'held'"):
        return_map_jacobian(ccw.controller, RATE, feedforward="hold")
    for rate in (0.0, -RATE, float("nan")):
        with pytest.raises(ValueError, match=r"`control_rate` must be a finite number > 0,"):
            return_map_jacobian(ccw.controller, rate)
