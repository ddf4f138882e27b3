"""The robot's parameters: the configuration tables they are written to and read from,
their relative perturbations (model mismatch), and the robot of a configuration file."""

from __future__ import annotations

import math
import tomllib

import pytest

from butterfly_robot import Circle, ConfigError, Robot
from butterfly_robot.model.parameters import (
    BallParameters,
    RobotParameters,
    parameters_from_tables,
)
from butterfly_robot.model.shapes import CustomShape, Ellipse

# The thesis' Table 4.1 ball (kg, m, m, kg m^2), written out rather than read from the code.
TABLE_MASS, TABLE_RADIUS, TABLE_HALF_GAP, TABLE_INERTIA = 3.0e-3, 16.55e-3, 12.5e-3, 5.48e-7

# Distinct numbers, none of them a default: a field written under another field's key,
# or a default read in place of a given value, changes the result.
MASS, RADIUS, HALF_GAP, INERTIA = 4.2e-3, 18.0e-3, 11.0e-3, 7.1e-7
FRAME_INERTIA, GRAVITY = 2.3e-3, 9.79


def shell(mass: float, radius: float) -> float:
    """A thin spherical shell's moment of inertia about its centre, 2/3 m R^2."""
    return 2 / 3 * mass * radius**2


@pytest.fixture(scope="module")
def params() -> RobotParameters:
    ball = BallParameters(mass=MASS, radius=RADIUS, half_gap=HALF_GAP, inertia=INERTIA)
    return RobotParameters(
        ball=ball, frame_inertia=FRAME_INERTIA, shape=Ellipse(0.11, 0.09), gravity=GRAVITY
    )


def test_to_dict_writes_every_field_under_its_documented_key(params):
    """The ``[ball]``, ``[frame]`` and ``[environment]`` tables hold each number, in SI
    units, under the key of the configuration file, the shape's own keys in ``[frame]``."""
    assert params.to_dict() == {
        "ball": {"mass": MASS, "radius": RADIUS, "half_gap": HALF_GAP, "inertia": INERTIA},
        "frame": {
            "inertia": FRAME_INERTIA,
            "shape": "ellipse",
            "semi_axis_x": 0.11,
            "semi_axis_y": 0.09,
        },
        "environment": {"gravity": GRAVITY},
    }


@pytest.mark.parametrize("shape", [Ellipse(0.11, 0.09), Circle(0.095)])
def test_the_tables_of_to_dict_read_back_to_the_same_parameters(params, shape):
    """``parameters_from_tables(p.to_dict())`` is ``p`` again, with no note: the inertia
    is given, so it is not replaced by a thin shell's."""
    from dataclasses import replace

    p = replace(params, shape=shape)
    assert parameters_from_tables(p.to_dict()) == (p, ())
    assert parameters_from_tables(RobotParameters().to_dict()) == (RobotParameters(), ())


def test_a_custom_shape_is_refused_by_default_and_named_when_not_strict(params):
    """A ``CustomShape`` has no TOML form: ``to_dict()`` raises (``strict`` is on by
    default), ``strict=False`` records the shape by its name (run metadata)."""
    from dataclasses import replace

    p = replace(params, shape=CustomShape(lambda phi: 0.1 + 0 * phi, name="disc"))
    with pytest.raises(ConfigError, match="CustomShape cannot be written to TOML"):
        p.to_dict()
    tables = p.to_dict(strict=False)
    assert tables["frame"] == {"inertia": FRAME_INERTIA, "shape": "disc"}
    assert tables["ball"]["mass"] == MASS and tables["environment"] == {"gravity": GRAVITY}


def test_perturbed_without_arguments_is_the_same_robot(params):
    assert params.perturbed() == params


@pytest.mark.parametrize(
    ("kwargs", "factors"),
    [
        # (mass, radius, ball inertia, frame inertia) factors of the docstring's rule.
        ({"ball_mass": 0.1}, (1.1, 1.0, 1.1, 1.0)),
        ({"ball_radius": 0.04}, (1.0, 1.04, 1.04**2, 1.0)),
        ({"ball_radius": -0.05}, (1.0, 0.95, 0.95**2, 1.0)),
        ({"ball_inertia": -0.2}, (1.0, 1.0, 0.8, 1.0)),
        ({"frame_inertia": 0.07}, (1.0, 1.0, 1.0, 1.07)),
        (
            {"ball_mass": -0.1, "ball_radius": 0.03, "ball_inertia": -0.15, "frame_inertia": -0.2},
            (0.9, 1.03, 0.9 * 1.03**2 * 0.85, 0.8),
        ),
    ],
)
def test_perturbed_scales_each_parameter_by_its_relative_change(params, kwargs, factors):
    """``0.05`` means +5 %: the mass, the radius, the frame inertia by ``1 + x``; the
    ball inertia by ``(1 + ball_mass) (1 + ball_radius)^2 (1 + ball_inertia)``; the half
    gap (the plates) unchanged, so the rolling radius is ``sqrt(R_b'^2 - r_f^2)``."""
    fm, fr, fj, ff = factors
    p = params.perturbed(**kwargs)
    assert p.ball.mass == pytest.approx(MASS * fm, rel=1e-12)
    assert p.ball.radius == pytest.approx(RADIUS * fr, rel=1e-12)
    assert p.ball.inertia == pytest.approx(INERTIA * fj, rel=1e-12)
    assert p.frame_inertia == pytest.approx(FRAME_INERTIA * ff, rel=1e-12)
    assert p.ball.half_gap == HALF_GAP
    assert (p.shape, p.gravity) == (params.shape, params.gravity)
    assert p.rolling_radius == pytest.approx(math.sqrt((RADIUS * fr) ** 2 - HALF_GAP**2), rel=1e-12)


@pytest.mark.parametrize("fraction", [2 / 3, 2 / 5])
def test_a_perturbed_ball_is_the_same_kind_of_ball_heavier_and_larger(fraction):
    """A thin shell (2/3 m R^2) or a solid ball (2/5 m R^2) made 8 % heavier and 3 %
    larger is the same kind of ball of the new mass and radius."""
    ball = BallParameters(
        mass=MASS, radius=RADIUS, half_gap=HALF_GAP, inertia=fraction * MASS * RADIUS**2
    )
    p = RobotParameters(ball=ball).perturbed(ball_mass=0.08, ball_radius=0.03)
    m, r = MASS * 1.08, RADIUS * 1.03
    assert (p.ball.mass, p.ball.radius) == pytest.approx((m, r), rel=1e-12)
    assert p.ball.inertia == pytest.approx(fraction * m * r**2, rel=1e-12)


def test_no_tables_give_the_thesis_robot_without_a_note():
    """Without a ``[ball]`` value the thesis' ball is kept, its inertia as the table
    gives it (5.48e-7 kg m^2, not the thin shell's 5.4776e-7); a half gap alone changes
    neither the mass nor the size of the ball, so the table's inertia stays too."""
    for data in ({}, {"ball": {}}, {"vhc": {"c": 0.3}}):
        assert parameters_from_tables(data) == (RobotParameters(), ())
    p, notes = parameters_from_tables({"ball": {"half_gap": 11.0e-3}})
    assert notes == ()
    assert (p.ball.mass, p.ball.radius, p.ball.half_gap, p.ball.inertia) == (
        TABLE_MASS,
        TABLE_RADIUS,
        11.0e-3,
        TABLE_INERTIA,
    )
    assert not p.ball.inertia_from_shell


@pytest.mark.parametrize(
    ("ball", "mass", "radius"),
    [
        ({"mass": MASS}, MASS, TABLE_RADIUS),
        ({"radius": RADIUS}, TABLE_MASS, RADIUS),
        ({"mass": MASS, "radius": RADIUS}, MASS, RADIUS),
    ],
)
def test_another_ball_without_an_inertia_is_a_thin_shell_and_says_so(ball, mass, radius):
    """A mass or a radius without an inertia is another ball than the table's: its
    inertia is the thin shell's 2/3 m R^2 of the given values (the table's for the
    others), flagged, and the note gives the number."""
    p, notes = parameters_from_tables({"ball": ball})
    expected = shell(mass, radius)
    assert (p.ball.mass, p.ball.radius) == (mass, radius)
    assert p.ball.inertia == pytest.approx(expected, rel=1e-12)
    assert p.ball.inertia_from_shell
    assert notes == (f"ball inertia computed as a thin shell: 2/3 m R_b^2 = {expected:.4g} kg m^2",)


@pytest.mark.parametrize(
    "ball", [{"mass": MASS}, {"radius": RADIUS}, {"radius": RADIUS, "mass": MASS}]
)
def test_a_given_inertia_is_kept(ball):
    """An inertia given beside a mass or a radius is kept as given, not a thin shell's."""
    p, notes = parameters_from_tables({"ball": {**ball, "inertia": 3.0e-7}})
    assert p.ball.inertia == 3.0e-7 and not p.ball.inertia_from_shell and notes == ()


def test_the_frame_and_environment_tables_are_read_and_defaulted():
    """``[frame]`` gives the inertia and the shape, ``[environment]`` the gravity; a
    table left out gives Table 4.1's values (J_f = 1.581e-3 kg m^2, g = 9.81 m s^-2)."""
    data = {
        "frame": {"inertia": FRAME_INERTIA, "shape": "circle", "radius": 0.09},
        "environment": {"gravity": 1.62},
    }
    p, _ = parameters_from_tables(data)
    assert (p.frame_inertia, p.shape, p.gravity) == (FRAME_INERTIA, Circle(0.09), 1.62)
    p, _ = parameters_from_tables({"frame": {"shape": "circle", "radius": 0.09}})
    assert (p.frame_inertia, p.shape, p.gravity) == (1.581e-3, Circle(0.09), 9.81)


@pytest.mark.parametrize(
    ("data", "message"),
    [
        ({"ball": {"colour": 1}}, r"unknown key `ball\.colour`; allowed keys in \[ball\]"),
        ({"ball": {"inertia_from_shell": True}}, r"unknown key `ball\.inertia_from_shell`"),
        ({"environment": {"g": 1.62}}, r"unknown key `environment\.g`"),
        ({"frame": {"colour": 1}}, r"unknown key `frame\.colour`"),
        ({"ball": 1}, r"`ball` must be a table \(\[ball\]\), got 1"),
        ({"ball": {"mass": "heavy"}}, r"`ball\.mass` must be a finite number .* of type str"),
        ({"ball": {"radius": "big"}}, r"`ball\.radius` must be a finite number .* of type str"),
        ({"ball": {"mass": -1.0}}, r"`ball\.mass` must be a finite number >= 1e-06"),
    ],
)
def test_a_bad_key_or_value_of_the_robots_tables_is_refused_by_its_name(data, message):
    """The docstring's ``ConfigError`` for a bad key or value, naming it (a mass that is
    not a number is reported as the mass, not as the thin shell's inertia)."""
    with pytest.raises(ConfigError, match=message):
        parameters_from_tables(data)


def test_robot_from_config_is_the_robot_of_the_files_tables(tmp_path):
    """``Robot.from_config(path)`` is the robot of the file's ``[ball]``, ``[frame]`` and
    ``[environment]`` (the motion's tables are read past), written out here by hand:
    the given numbers, the thin shell's inertia for a ball without one; and the same as
    ``Robot(parameters_from_tables(document))``. ``None`` is the thesis robot; a key no
    table holds is refused by its name, in the motion's tables too."""
    path = tmp_path / "robot.toml"
    path.write_text(
        "[ball]\nmass = 0.0042\nradius = 0.018\nhalf_gap = 0.011\n"
        '[frame]\ninertia = 0.0023\nshape = "circle"\nradius = 0.095\n'
        "[environment]\ngravity = 9.79\n[vhc]\nc = 0.3\n"
    )
    robot = Robot.from_config(path)
    expected = RobotParameters(
        ball=BallParameters(
            mass=MASS,
            radius=RADIUS,
            half_gap=HALF_GAP,
            inertia=robot.params.ball.inertia,
            inertia_from_shell=True,
        ),
        frame_inertia=FRAME_INERTIA,
        shape=Circle(0.095),
        gravity=GRAVITY,
    )
    assert robot.params == expected
    assert robot.params.ball.inertia == pytest.approx(shell(MASS, RADIUS), rel=1e-12)
    document = tomllib.loads(path.read_text())
    assert robot.params == parameters_from_tables(document)[0]
    assert robot.geometry.rolling_radius == pytest.approx(
        math.sqrt(RADIUS**2 - HALF_GAP**2), rel=1e-12
    )
    assert Robot.from_config(None).params == RobotParameters()
    bad = tmp_path / "bad.toml"
    bad.write_text("[vhc]\ncolour = 1\n")
    with pytest.raises(ConfigError, match=r"unknown key `vhc\.colour`"):
        Robot.from_config(bad)
