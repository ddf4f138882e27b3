"""Frame contours: each shape's closed form, its configuration round trip, the checks of
its fields, and the closed-form model of a circular frame against the general model."""

from __future__ import annotations

import math

import numpy as np
import pytest

from butterfly_robot import (
    Butterfly,
    Circle,
    CircleModel,
    CustomShape,
    Ellipse,
    FourierShape,
    Robot,
    RobotParameters,
)
from butterfly_robot.errors import ConfigError
from butterfly_robot.model.shapes import shape_from_config

ANGLES = np.linspace(-3.5, 3.5, 29)


def test_each_shape_gives_its_closed_form_radius():
    """A circle's radius at every angle (also at phi = 0 given as a float), an ellipse
    through its semi-axes with every point on ``(x/a)^2 + (y/b)^2 = 1``, a Fourier
    series term by term."""
    for phi in (0.0, 0, 1.3, -2.0):
        assert Circle(0.09).delta(phi) == 0.09
    e = Ellipse(semi_axis_x=0.12, semi_axis_y=0.07)
    assert float(e.delta(0.0)) == pytest.approx(0.07, rel=1e-14)
    assert float(e.delta(math.pi / 2)) == pytest.approx(0.12, rel=1e-14)
    d = np.array([float(e.delta(p)) for p in ANGLES])
    x, y = d * np.sin(ANGLES), d * np.cos(ANGLES)
    np.testing.assert_allclose((x / 0.12) ** 2 + (y / 0.07) ** 2, 1.0, rtol=1e-13)
    c = (0.1, -0.02, 0.005, 0.001)
    f = FourierShape(c)
    for p in (0.0, *ANGLES):
        expected = c[0] + c[1] * math.cos(2 * p) + c[2] * math.cos(4 * p) + c[3] * math.cos(6 * p)
        assert float(f.delta(p)) == pytest.approx(expected, rel=1e-13)
    assert float(FourierShape((0.08,)).delta(0.0)) == 0.08


def test_every_shape_survives_its_configuration_round_trip():
    """``shape_from_config(s.to_config())`` rebuilds ``s``: same type, same fields."""
    shapes = [
        Butterfly(0.1, 0.03),
        Circle(0.085),
        Ellipse(semi_axis_x=0.11, semi_axis_y=0.075),
        FourierShape((0.1, -0.03, 0.004)),
    ]
    for s in shapes:
        table = s.to_config()
        assert table["shape"] == s.name
        assert shape_from_config(table) == s
        assert shape_from_config(dict(table)).delta(0.4) == pytest.approx(float(s.delta(0.4)))
    assert shape_from_config({}) == Butterfly()
    assert shape_from_config({"shape": "fourier"}) == FourierShape()
    assert shape_from_config({"shape": "fourier", "coefficients": [0.1, 0.01]}) == FourierShape(
        (0.1, 0.01)
    )


def test_fields_are_stored_as_plain_floats():
    """The validated float is kept, not the caller's type, and a Fourier list becomes a
    tuple of floats (hashable, TOML-writable)."""
    c = Circle(np.float32(0.09))
    assert type(c.radius) is float
    e = Ellipse(semi_axis_x=np.float32(0.1), semi_axis_y=np.float32(0.08))
    assert type(e.semi_axis_x) is float and type(e.semi_axis_y) is float
    f = FourierShape([0.1, 0])
    assert f.coefficients == (0.1, 0.0)
    assert all(type(v) is float for v in f.coefficients)
    hash(f)
    assert all(type(v) is float for v in e.to_config().values() if not isinstance(v, str))


@pytest.mark.parametrize(
    ("build", "message"),
    [
        (lambda: Circle(0.0), r"`frame.radius` must be a finite number >= 0.0001 and <= 10 \(m\)"),
        (lambda: Ellipse(semi_axis_x=-1.0), r"`frame.semi_axis_x` must be a finite number >= "),
        (lambda: Ellipse(semi_axis_y=20.0), r"`frame.semi_axis_y` must be a finite number >= "),
        (lambda: FourierShape(()), r"`frame.coefficients` must be a non-empty list of numbers"),
        (lambda: FourierShape(0.1), r"`frame.coefficients` must be a non-empty list of numbers"),
        (lambda: FourierShape((0.1, "x")), r"`frame.coefficients\[1\]` must be a finite number"),
        (lambda: FourierShape((0.1, None)), r"`frame.coefficients\[1\]` must be a finite number"),
        (lambda: FourierShape((0.1, True)), r"`frame.coefficients\[1\]` must be a finite number"),
        (lambda: FourierShape((0.1, math.nan)), r"`frame.coefficients\[1\]` must be a finite"),
        (
            lambda: FourierShape((0.1, -20.0)),
            r"`frame.coefficients\[1\]` must be a finite number >= -10 and <= 10 \(m\)",
        ),
        (lambda: FourierShape((-0.01, 0.0)), r"`frame.coefficients\[0\]` must be a finite number"),
        (lambda: CustomShape(0.1), r"`function` must be callable, got 0.1"),
        (
            lambda: CustomShape(lambda p: 0.1 + 0 * p).to_config(),
            r"CustomShape cannot be written to TOML; approximate it by a `fourier` shape.*"
            r"Python code",
        ),
        (lambda: shape_from_config({"shape": "square"}), r"`frame.shape` = 'square' is not known"),
        (
            lambda: shape_from_config({"shape": "ellipse", "radius": 0.1}),
            r"`frame.radius` is not a key of shape 'ellipse'; allowed keys: "
            r"semi_axis_x, semi_axis_y$",
        ),
        (
            lambda: shape_from_config({"shape": "circle", "radius": 0.1, "a": 0.1}),
            r"`frame.a` is not a key of shape 'circle'",
        ),
        (lambda: CircleModel(RobotParameters()), r"CircleModel needs `frame.shape` = 'circle'"),
    ],
)
def test_bad_fields_are_refused_by_their_name(build, message):
    with pytest.raises(ConfigError, match=message):
        build()


@pytest.fixture(scope="module")
def circle_models():
    params = RobotParameters(shape=Circle(0.1))
    return CircleModel(params), Robot(params).dynamics, params


def test_circle_closed_form_agrees_with_the_general_model_on_every_batch_shape(circle_models):
    """M, C, G of ``CircleModel`` equal the general model's for one state, a batch and a
    2-D batch of states (the general model's shapes are the reference)."""
    closed, general, _ = circle_models
    rng = np.random.default_rng(7)
    for shape in ((4,), (5, 4), (2, 3, 4)):
        x = rng.normal(scale=2.0, size=shape)
        flat = x.reshape(-1, 4)
        for ours, theirs in (
            (closed.mass_matrix, general.mass_matrix),
            (closed.coriolis_matrix, general.coriolis_matrix),
            (closed.gravity_vector, general.gravity_vector),
        ):
            got = ours(x)
            ref = np.asarray(theirs(flat)).reshape(*shape[:-1], *np.shape(theirs(flat))[1:])
            assert got.shape == ref.shape
            scale = np.abs(general.mass_matrix(flat)).max()
            np.testing.assert_allclose(got, ref, rtol=1e-10, atol=1e-12 * scale)


def test_circle_gravity_is_the_gradient_of_the_height_energy(circle_models):
    """``G = dP/dq`` with ``P = m g R_d cos(varphi - theta)`` (central difference)."""
    closed, _, params = circle_models
    r_d = 0.1 + params.rolling_radius
    k = params.ball.mass * params.gravity * r_d

    def energy(x):
        return k * np.cos(x[:, 1] - x[:, 0])

    x = np.array([[0.3, 1.1, 0.5, -0.2], [-2.0, 0.4, 0.0, 1.0]])
    h = 1e-6
    for j in range(2):
        e = np.zeros(4)
        e[j] = h
        grad = (energy(x + e) - energy(x - e)) / (2 * h)
        np.testing.assert_allclose(closed.gravity_vector(x)[:, j], grad, rtol=1e-7)
