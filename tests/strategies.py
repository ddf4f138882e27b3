"""Hypothesis strategies of physically valid robots, as configuration tables.

A drawn robot is the TOML document ``butterfly_robot.config.RobotConfig.from_dict``
reads (``[ball]``, ``[frame]``, ``[hardware]``), in the ranges of real table-top
butterfly robots:

* the ball: mass 1 to 20 g, radius 10 to 30 mm, half plate gap 30 to 90 % of the
  radius, inertia from a solid sphere (2/5 m R_b^2) to the thin-shell bound
  (2/3 m R_b^2);
* the frame: inertia 3e-4 to 1e-2 kg m^2 (the two real robots: 8.8e-4 and 1.58e-3),
  and a butterfly (``a`` 8 to 14 cm, ``b`` 10 to 40 % of ``a``; the thesis' 37 %), a
  circle (radius 6 to 15 cm), an ellipse (semi-axes 6 to 14 cm, ratio at most 1.6) or a
  Fourier contour (the second robot's: a mean radius, a cos 2 phi term of 10 to 40 % of
  it and three smaller harmonics of at most 2 mm each);
* the hardware: torque limit 0.05 to 0.5 N m, friction coefficient 0.3 to 1.2.

The strategy draws what a lab could build; it does not ask the package which of those
it can roll. A contour whose ball-centre curve has a cusp (the ball cannot follow a
concave part tighter than its rolling radius) is filtered out with ``assume`` by the
package's own geometry check (:class:`~butterfly_robot.errors.FrameGeometryError`):
such a frame is refused as bad input (exit 2), which ``test_robots`` checks separately.
"""

from __future__ import annotations

from typing import Any

from hypothesis import assume
from hypothesis import strategies as st

__all__ = ["butterfly_frames", "frames", "robot_tables", "valid_robot_tables"]


def _finite(lo: float, hi: float) -> st.SearchStrategy[float]:
    return st.floats(lo, hi, allow_nan=False, allow_infinity=False)


@st.composite
def butterfly_frames(draw: st.DrawFn) -> dict[str, Any]:
    a = draw(_finite(0.08, 0.14))
    return {"shape": "butterfly", "a": a, "b": a * draw(_finite(0.1, 0.4))}


@st.composite
def circle_frames(draw: st.DrawFn) -> dict[str, Any]:
    return {"shape": "circle", "radius": draw(_finite(0.06, 0.15))}


@st.composite
def ellipse_frames(draw: st.DrawFn) -> dict[str, Any]:
    x = draw(_finite(0.06, 0.14))
    y = draw(_finite(max(0.06, x / 1.6), min(0.14, x * 1.6)))
    return {"shape": "ellipse", "semi_axis_x": x, "semi_axis_y": y}


@st.composite
def fourier_frames(draw: st.DrawFn) -> dict[str, Any]:
    a0 = draw(_finite(0.09, 0.13))
    a2 = -a0 * draw(_finite(0.1, 0.4))
    rest = [draw(_finite(-0.002, 0.002)) for _ in range(3)]
    return {"shape": "fourier", "coefficients": [a0, a2, *rest]}


def frames() -> st.SearchStrategy[dict[str, Any]]:
    """A frame contour table (``[frame]`` without ``inertia``)."""
    return st.one_of(butterfly_frames(), circle_frames(), ellipse_frames(), fourier_frames())


@st.composite
def robot_tables(draw: st.DrawFn) -> dict[str, Any]:
    """A physical robot as a configuration document (not yet checked for cusps)."""
    mass = draw(_finite(1e-3, 20e-3))
    radius = draw(_finite(10e-3, 30e-3))
    half_gap = radius * draw(_finite(0.3, 0.9))
    # From a solid sphere (2/5) to the thin shell (2/3) of m R_b^2.
    inertia = mass * radius**2 * draw(_finite(0.4, 2.0 / 3.0))
    frame = {"inertia": draw(_finite(3e-4, 1e-2)), **draw(frames())}
    hardware = {
        "torque_limit_Nm": draw(_finite(0.05, 0.5)),
        "friction_coefficient": draw(_finite(0.3, 1.2)),
    }
    return {
        "ball": {"mass": mass, "radius": radius, "half_gap": half_gap, "inertia": inertia},
        "frame": frame,
        "hardware": hardware,
    }


def geometry_refusal(table: dict[str, Any]) -> str | None:
    """The package's reason to refuse the robot's geometry, or ``None`` if it accepts it."""
    from butterfly_robot.config import RobotConfig
    from butterfly_robot.errors import FrameGeometryError
    from butterfly_robot.model import Robot

    try:
        Robot(RobotConfig.from_dict(table).params)
    except FrameGeometryError as exc:
        return str(exc)
    return None


@st.composite
def valid_robot_tables(draw: st.DrawFn) -> dict[str, Any]:
    """A physical robot whose geometry the package accepts (no cusp on the ball path)."""
    table = draw(robot_tables())
    assume(geometry_refusal(table) is None)
    return table
