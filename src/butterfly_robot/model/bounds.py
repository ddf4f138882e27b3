"""Physical ranges of the robot's parameters: generous, but finite.

A config is typed by hand; a slip of units or of the exponent (``mass = 1e200``,
``radius = 16.55`` meant in millimetres as metres) must be named where it enters, not
end deep in the numerics as an overflow. Every bound here is far outside any robot of
this kind (the thesis' ball weighs 3 g and has a radius of 16.55 mm; its frame spans
0.3 m), so a real robot never meets one. ``docs/reliability.md`` lists them.
"""

from __future__ import annotations

__all__ = [
    "FRAME_INERTIA_MAX",
    "FRAME_INERTIA_MIN",
    "GRAVITY_MAX",
    "GRAVITY_MIN",
    "INERTIA_MIN",
    "LENGTH_MAX",
    "LENGTH_MIN",
    "MASS_MAX",
    "MASS_MIN",
]

#: Smallest ball mass (kg): one milligram.
MASS_MIN = 1e-6
#: Largest ball mass (kg): ten kilograms, a bowling ball and a half.
MASS_MAX = 10.0
#: Smallest length (m) of the ball and the frame (radius, half gap, contour): 0.1 mm.
LENGTH_MIN = 1e-4
#: Largest length (m) of the ball and the frame: ten metres.
LENGTH_MAX = 10.0
#: Smallest ball inertia (kg m^2); the thin shell of the smallest ball (1 mg, 0.1 mm)
#: has 6.7e-15, so this only refuses zero-like typos.
INERTIA_MIN = 1e-18
#: Smallest frame inertia about its axle (kg m^2).
FRAME_INERTIA_MIN = 1e-9
#: Largest frame inertia about its axle (kg m^2): ten kilograms at ten metres.
FRAME_INERTIA_MAX = 1e3
#: Smallest gravity (m s^-2), a hundredth of the Moon's.
GRAVITY_MIN = 1e-2
#: Largest gravity (m s^-2): ten times the Earth's.
GRAVITY_MAX = 100.0
