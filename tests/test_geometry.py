"""Geometry of the ball-centre curve: closed forms, symmetries, inversion, validity."""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest

from butterfly_robot import (
    Butterfly,
    Circle,
    CustomShape,
    Ellipse,
    FourierShape,
    FrameGeometryError,
    Geometry,
)

R = math.sqrt(16.55e-3**2 - 12.5e-3**2)
PHI = np.linspace(-7.0, 7.0, 1201)


def test_circle_closed_form():
    rf = 0.1
    geo = Geometry(Circle(rf), R)
    np.testing.assert_allclose(geo.g(PHI), PHI, atol=1e-14)
    np.testing.assert_allclose(geo.curvature(PHI), 1 / rf, rtol=1e-12)
    # Ball path curvature 1/(R_f + R) pointing to the centre (the thesis has 1/(R_f - R)).
    k = geo.path_curvature(PHI)
    centre_dir = -geo.ball_centre(PHI) / np.linalg.norm(geo.ball_centre(PHI), axis=-1)[:, None]
    np.testing.assert_allclose(k, centre_dir / (rf + R), rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(geo.s_prime(PHI), rf + R, rtol=1e-12)


def test_normal_points_away_from_convex_frame():
    geo = Geometry(Ellipse(), R)
    phi = np.linspace(0, 2 * np.pi, 50)
    outward = np.einsum("ij,ij->i", geo.normal(phi), geo.contour(phi))
    assert np.all(outward > 0)
    np.testing.assert_allclose(
        np.einsum("ij,ij->i", geo.normal(phi), geo.tangent(phi)), 0, atol=1e-15
    )


def test_ball_centre_is_at_distance_R_from_contour_along_normal():
    geo = Geometry(Butterfly(), R)
    d = geo.ball_centre(PHI) - geo.contour(PHI)
    np.testing.assert_allclose(np.linalg.norm(d, axis=-1), R, rtol=1e-13)
    # The polar angle of rho is g(phi) (independent route: atan2 of the vector).
    rho = geo.ball_centre(PHI)
    ang = np.arctan2(rho[:, 0], rho[:, 1])
    np.testing.assert_allclose(np.angle(np.exp(1j * (ang - geo.g(PHI)))), 0, atol=1e-13)


def test_g_tends_to_phi_as_R_vanishes():
    errs = [np.max(np.abs(Geometry(Butterfly(), r).g(PHI) - PHI)) for r in (1e-2, 1e-3, 1e-4)]
    assert errs[0] > errs[1] > errs[2]
    assert errs[2] < 2e-3
    # First order in R: halving-by-ten of R divides the error by about ten.
    assert 8 < errs[1] / errs[2] < 12


def test_butterfly_symmetries():
    geo = Geometry(Butterfly(), R)
    np.testing.assert_allclose(geo.g(-PHI), -geo.g(PHI), atol=1e-13)
    np.testing.assert_allclose(geo.g(PHI + np.pi), geo.g(PHI) + np.pi, atol=1e-12)
    np.testing.assert_allclose(geo.g(PHI + 2 * np.pi), geo.g(PHI) + 2 * np.pi, atol=1e-12)
    assert geo.symmetry_period == pytest.approx(np.pi)


def test_inverse_to_machine_precision_over_many_revolutions():
    geo = Geometry(Butterfly(), R)
    phi = np.linspace(-1000.0, 1000.0, 40001)
    back = geo.phi_from_varphi(geo.g(phi))
    assert np.max(np.abs(back - phi)) < 1e-12


def test_inverse_of_many_points_compiled_equals_the_virtual_machine(monkeypatch):
    """Many points go through a compiled point map of g (padded chunks); the result is
    the virtual machine's to the bit, whatever the chunking."""
    from butterfly_robot.compiled import POINT_MAP_MIN, compiler, point_map

    if compiler() is None:
        pytest.skip("needs a C compiler")
    # Two chunks and a padded third; one padded chunk (the smallest size mapped).
    sizes = (1300, POINT_MAP_MIN)
    geo = Geometry(Butterfly(), R)
    assert point_map(geo._f_g) is not None
    compiled = [geo.phi_from_varphi(np.linspace(-20.0, 20.0, n)) for n in sizes]
    monkeypatch.setattr("butterfly_robot.compiled.point_map", lambda fn: None)
    for n, got in zip(sizes, compiled, strict=True):
        np.testing.assert_array_equal(got, geo.phi_from_varphi(np.linspace(-20.0, 20.0, n)))


def test_arc_length_rate_matches_finite_difference_of_position():
    geo = Geometry(Butterfly(), R)
    phi = np.linspace(0.1, 6.0, 40)
    h = 1e-6
    drho = (geo.ball_centre(phi + h) - geo.ball_centre(phi - h)) / (2 * h)
    dvarphi = (geo.g(phi + h) - geo.g(phi - h)) / (2 * h)
    np.testing.assert_allclose(np.linalg.norm(drho, axis=-1) / dvarphi, geo.s_prime(phi), rtol=1e-7)


def test_assumption_error_grows_with_ball_size():
    small = Geometry(Butterfly(), 0.002).compare_with_assumption()
    large = Geometry(Butterfly(), 0.02).compare_with_assumption()
    assert large.max_angle_difference_rad > 5 * small.max_angle_difference_rad
    assert large.max_position_difference_m > small.max_position_difference_m
    circle = Geometry(Circle(0.1), 0.02).compare_with_assumption()
    assert circle.max_angle_difference_rad < 1e-14
    assert circle.max_position_difference_m < 1e-15


def test_fourier_shape_equals_butterfly():
    a, b = 0.1095, 0.0405
    g1 = Geometry(Butterfly(a, b), R)
    g2 = Geometry(FourierShape((a, -b)), R)
    np.testing.assert_allclose(g1.g(PHI), g2.g(PHI), atol=1e-15)


def test_custom_shape_through_casadi():
    geo = Geometry(CustomShape(lambda p: 0.1 + 0.01 * ca.cos(2 * p) ** 2, name="egg"), R)
    assert geo.summary().shape == "egg"


def test_rejects_cusp_with_location():
    # Deep waist: concave radius of curvature at the top is well below R = 0.03 m.
    with pytest.raises(FrameGeometryError, match=r"cusp: at phi = 0\.000 deg"):
        Geometry(Butterfly(0.1095, 0.06), 0.03)


def test_rejects_nonpositive_delta():
    with pytest.raises(FrameGeometryError, match="delta\\(phi\\) must be > 0"):
        Geometry(FourierShape((0.05, 0.08)), R, validate=True)


def test_rejects_open_contour():
    with pytest.raises(FrameGeometryError, match="not closed"):
        Geometry(CustomShape(lambda p: 0.1 + 0.001 * p), R)


def test_g_is_monotone_exactly_where_the_offset_has_no_cusp():
    # rho x tau = -(delta^2 / L + R) never vanishes for delta > 0, so g' has the sign
    # of 1 + R kappa_f: a non-monotone g always comes with a cusp, and is rejected as one.
    geo = Geometry(CustomShape(lambda p: 0.1 - 0.07 * ca.cos(p)), 0.03, validate=False)
    phi = np.linspace(0, 2 * np.pi, 4001)
    margin = 1 + geo.rolling_radius * geo.curvature(phi)
    gp = geo.g_prime(phi)
    assert np.min(gp) < 0
    keep = np.abs(margin) > 1e-6
    np.testing.assert_array_equal(np.sign(gp[keep]), np.sign(margin[keep]))
    with pytest.raises(FrameGeometryError, match="cusp"):
        geo.validate()


def test_summary_margin_matches_curvature():
    geo = Geometry(Butterfly(), R)
    s = geo.summary()
    assert s.cusp_margin == pytest.approx(1 - R / s.concave_radius_min_m, rel=1e-9)
    assert s.ball_centre_radius_min_m < s.ball_centre_radius_max_m


def test_every_evaluation_keeps_the_shape_of_its_angles_even_empty():
    """A scalar, an array of any shape and an empty array of angles give values of that
    shape (and a trailing 2 for the points): an empty array once failed on a reshape."""
    geo = Geometry(Butterfly(), R)
    grid = PHI[:12].reshape(3, 4)
    for phi in (np.array([]), np.empty((0, 3)), 0.3, grid):
        shape = np.shape(phi)
        assert geo.delta(phi).shape == shape
        assert geo.g(phi).shape == shape
        assert geo.contour(phi).shape == (*shape, 2)
    np.testing.assert_array_equal(geo.g(grid), geo.g(grid.ravel()).reshape(3, 4))
    np.testing.assert_array_equal(geo.contour(grid)[1, 2], geo.contour(grid[1, 2]))


# -- closed forms of the butterfly delta = a - b cos(2 phi), by hand (no Geometry) -------
A, B = 0.1095, 0.0405


def _butterfly_closed_form(phi, a=A, b=B, r=R):
    """delta, delta', L, kappa_f, |rho|, g, g' of the butterfly from the polar-curve formulas."""
    d = a - b * np.cos(2 * phi)
    d1 = 2 * b * np.sin(2 * phi)
    d2 = 4 * b * np.cos(2 * phi)
    length = np.hypot(d, d1)
    kappa = (d**2 + 2 * d1**2 - d * d2) / length**3
    # rho = delta xi + R n, n = (delta xi - delta' e) / L, with xi and e orthonormal.
    radius = np.hypot(d + r * d / length, r * d1 / length)
    y, x = r * d1, d * (length + r)
    dy, dx = r * d2, d1 * (length + r) + d * (d * d1 + d1 * d2) / length
    g = phi - np.arctan2(y, x)
    g_prime = 1 - (x * dy - y * dx) / (x**2 + y**2)
    return d, length, kappa, radius, g, g_prime


@pytest.fixture(scope="module")
def butterfly():
    return Geometry(Butterfly(A, B), R)


def test_s_second_is_the_varphi_derivative_of_s_prime(butterfly):
    geo = butterfly
    phi = np.linspace(0.05, 6.2, 37)
    h = 1e-5
    fd = (geo.s_prime(phi + h) - geo.s_prime(phi - h)) / (geo.g(phi + h) - geo.g(phi - h))
    got = geo.s_second(phi)
    assert got.shape == phi.shape
    np.testing.assert_allclose(got, fd, rtol=0, atol=1e-7 * np.max(np.abs(fd)))
    # Any shape of angles; on a circle s' = R_f + R is constant, so s'' = 0.
    assert geo.s_second(phi[:12].reshape(3, 4)).shape == (3, 4)
    assert np.shape(geo.s_second(0.7)) == ()
    assert geo.s_second(0.7) == geo.s_second(np.array([0.7]))[0]
    np.testing.assert_allclose(Geometry(Circle(0.1), R).s_second(PHI), 0.0, atol=1e-12)


def test_assumed_ball_centre_is_the_contour_pushed_out_by_r_along_the_radius(butterfly):
    # delta_vec + R xi = (delta(varphi) + R) xi(varphi), for angles of any shape.
    for varphi in (0.4, np.linspace(-3.0, 9.0, 12).reshape(3, 4), [0, 1, 2]):
        v = np.asarray(varphi, dtype=float)
        d = A - B * np.cos(2 * v)
        expected = (d + R)[..., None] * np.stack([np.sin(v), np.cos(v)], axis=-1)
        got = butterfly.assumed_ball_centre(varphi)
        assert got.shape == (*v.shape, 2)
        np.testing.assert_allclose(got, expected, rtol=0, atol=1e-15)


def test_assumption_comparison_is_the_closed_form_over_one_revolution(butterfly):
    n = 64
    phi = np.linspace(0.0, 2 * np.pi, n, endpoint=False)
    _, _, _, radius, g, _ = _butterfly_closed_form(phi)
    # Both centres lie on the ray of polar angle varphi = g(phi): the assumed one at
    # delta(varphi) + R, the exact one at |rho(phi)|.
    expected_dpos = np.abs(A - B * np.cos(2 * g) + R - radius)
    cmp = butterfly.compare_with_assumption(n)
    for arr in (cmp.varphi, cmp.angle_difference, cmp.position_difference):
        assert arr.shape == (n,)
    np.testing.assert_allclose(cmp.varphi, g, rtol=0, atol=1e-13)
    np.testing.assert_allclose(cmp.angle_difference, phi - g, rtol=0, atol=1e-13)
    np.testing.assert_allclose(cmp.position_difference, expected_dpos, rtol=0, atol=1e-15)
    assert cmp.max_angle_difference_rad == pytest.approx(np.max(np.abs(phi - g)), abs=1e-13)
    assert cmp.max_position_difference_m == pytest.approx(np.max(expected_dpos), abs=1e-15)
    # On a circle phi = varphi exactly: no difference at any of the n points.
    exact = Geometry(Circle(0.1), 0.02).compare_with_assumption(n)
    assert exact.position_difference.shape == (n,)
    np.testing.assert_allclose(exact.varphi, phi, rtol=0, atol=1e-14)
    np.testing.assert_allclose(exact.position_difference, 0.0, atol=1e-15)


@pytest.mark.parametrize("points", [6, 7])
def test_summary_is_the_closed_form_on_points_angles_over_one_revolution(butterfly, points):
    phi = np.linspace(0.0, 2 * np.pi, points, endpoint=False)
    _, _, kappa, radius, g, gp = _butterfly_closed_form(phi)
    assert np.min(np.abs(kappa)) > 1.0  # every point clearly convex or concave
    s = butterfly.summary(points)
    assert s.shape == "butterfly"
    assert s.rolling_radius_m == R
    assert s.symmetry_period_rad == pytest.approx(np.pi)
    assert s.ball_centre_radius_min_m == pytest.approx(np.min(radius), rel=1e-12)
    assert s.ball_centre_radius_max_m == pytest.approx(np.max(radius), rel=1e-12)
    assert s.concave_radius_min_m == pytest.approx(np.min(-1 / kappa[kappa < 0]), rel=1e-12)
    assert s.convex_radius_min_m == pytest.approx(np.min(1 / kappa[kappa > 0]), rel=1e-12)
    assert s.cusp_margin == pytest.approx(np.min(1 + R * kappa), rel=1e-12)
    assert s.g_prime_min == pytest.approx(np.min(gp), rel=1e-12)
    assert s.g_prime_max == pytest.approx(np.max(gp), rel=1e-12)
    assert s.max_angle_difference_deg == pytest.approx(
        np.degrees(np.max(np.abs(phi - g))), rel=1e-12
    )


def test_summary_says_none_only_where_its_angles_see_no_convex_or_concave_part():
    # The two waists (points = 2: phi = 0, pi) are concave, radius (a - b)^2 / (5 b - a).
    waists = Geometry(Butterfly(A, B), R).summary(points=2)
    assert waists.convex_radius_min_m is None
    assert waists.concave_radius_min_m == pytest.approx((A - B) ** 2 / (5 * B - A), rel=1e-12)
    # A circle of 2 m is convex with radius 2 m, however large.
    big = Geometry(Circle(2.0), R).summary(points=64)
    assert big.concave_radius_min_m is None
    assert big.convex_radius_min_m == pytest.approx(2.0, rel=1e-12)
    # A waist of radius 12.8 m is concave, however gentle; at a = 5 b it is flat
    # (kappa_f = (a - 5 b) / (a - b)^2 = 0), not concave.
    a, b = 0.1, 0.0201
    gentle = Geometry(Butterfly(a, b), R).summary(points=64)
    assert gentle.concave_radius_min_m == pytest.approx((a - b) ** 2 / (5 * b - a), rel=1e-9)
    flat = Geometry(Butterfly(0.1, 0.02), R).summary(points=64)
    assert flat.concave_radius_min_m is None
    assert flat.convex_radius_min_m is not None


def test_geometry_summary_to_dict_is_its_fields_and_round_trips_through_json(butterfly):
    import dataclasses
    import json

    from butterfly_robot.model import GeometrySummary

    s = butterfly.summary(points=16)
    d = s.to_dict()
    assert list(d) == [f.name for f in dataclasses.fields(GeometrySummary)]
    assert all(d[k] == getattr(s, k) for k in d)
    back = json.loads(json.dumps(d))
    assert GeometrySummary(**back) == s


# ----------------------------------------------------- the butterfly's rules (0 <= b < a)


@pytest.mark.parametrize("a", [5e-5, 0.0, -0.1, math.nan, math.inf, 10.5])
def test_a_butterfly_mean_radius_outside_its_range_is_refused_by_its_name(a):
    """``a`` is a length of the contour in [1e-4, 10] m (``bounds.LENGTH_MIN/MAX``)."""
    from butterfly_robot import ConfigError

    # b = 0 so that the rule b < a cannot be the one that refuses a <= 0.
    with pytest.raises(
        ConfigError, match=r"^`frame\.a` must be a finite number >= 0\.0001 and <= 10 \(m\), got "
    ):
        Butterfly(a, 0.0)


@pytest.mark.parametrize(
    ("shape", "key"),
    [
        (lambda: Circle(5e-5), "frame.radius"),
        (lambda: Ellipse(0.1, 0.0), "frame.semi_axis_y"),
        (lambda: FourierShape((-0.1, 0.0)), r"frame.coefficients\[0\]"),
    ],
)
def test_a_contour_length_below_the_smallest_is_refused_by_the_argument_s_name(shape, key):
    from butterfly_robot import ConfigError

    with pytest.raises(ConfigError, match=rf"^`{key}` must be a finite number >= 0\.0001 .* \(m\)"):
        shape()


@pytest.mark.parametrize("b", [-0.01, -1e-300, math.nan, math.inf, -math.inf])
def test_a_butterfly_modulation_below_zero_or_not_finite_is_refused_by_its_name(b):
    from butterfly_robot import ConfigError

    with pytest.raises(
        ConfigError, match=r"^`frame\.b` must be a finite number >= 0 and <= 10 \(m\), got "
    ):
        Butterfly(0.1, b)


@pytest.mark.parametrize(("a", "b"), [(0.1, 0.1), (0.1, 0.2), (1e-4, 1e-4)])
def test_a_butterfly_with_b_not_below_a_is_refused_with_the_rule(a, b):
    """At ``b = a`` the contour ``a - b cos 2 phi`` reaches the axle at phi = 0."""
    from butterfly_robot import ConfigError

    with pytest.raises(ConfigError) as info:
        Butterfly(a, b)
    text = str(info.value)
    assert text.startswith(f"`frame.b` = {b!r} must be smaller than `frame.a` = {a!r}")
    assert "delta = a - b cos(2 phi) is not positive" in text


def test_a_butterfly_accepts_the_ends_of_its_docstring_s_ranges():
    """``0 <= b < a`` with ``a`` in [1e-4, 10] m: b = 0 is the circle of radius a."""
    phi = np.linspace(-np.pi, np.pi, 13)
    for a in (1e-4, 10.0):
        shape = Butterfly(a, 0.0)
        np.testing.assert_array_equal([float(shape.delta(p)) for p in phi], a)
    # just below b = a: delta(0) = a - b > 0, the smallest radius.
    near = Butterfly(0.1, math.nextafter(0.1, 0.0))
    # (exact: b is within a factor 2 of a, so a - b has no rounding)
    assert float(near.delta(0.0)) == 0.1 - math.nextafter(0.1, 0.0) > 0


def test_a_butterfly_keeps_plain_floats_of_numpy_and_integer_inputs():
    """The validated floats are stored, not the caller's types, so the config writes as JSON."""
    import json

    from butterfly_robot.model.shapes import shape_from_config

    for a, b in [(np.float32(0.25), np.array(0.125)), (1, 0), (np.int64(2), np.float16(0.5))]:
        shape = Butterfly(a, b)
        assert type(shape.a) is float and type(shape.b) is float
        assert (shape.a, shape.b) == (float(a), float(b))
        back = shape_from_config(json.loads(json.dumps(shape.to_config())))
        assert back == shape


# --- invert_g on functions with a known root -------------------------------------------
# g(phi) = phi + A sin(2 phi) with |2 A| < 1 is increasing (g' >= 1 - 2|A| > 0) and
# |g - phi| <= |A| < pi/2, the two facts `invert_g` relies on; its root is checked by
# evaluating g here, not by the code under test.

_A_SIN = 0.45  # g' = 1 + 0.9 cos(2 phi) in [0.1, 1.9]
_TARGETS = np.array([0.0, 0.3, 1.0, np.pi / 2 + 1.0, 3.0, 4.4, 5.9, math.nextafter(2 * np.pi, 0)])


def _sin_g(phi):
    return phi + _A_SIN * np.sin(2 * phi)


def _sin_g_and_slope(phi):
    phi = np.asarray(phi, dtype=float)
    return _sin_g(phi), 1 + 2 * _A_SIN * np.cos(2 * phi)


def _assert_is_root(phi, target):
    target = np.asarray(target, dtype=float)
    assert phi.shape == target.reshape(-1).shape
    # |g'| <= 1.9 and a few ulp of the root: the residual is at most ~1e-15.
    np.testing.assert_allclose(_sin_g(phi), target.reshape(-1), rtol=0, atol=5e-15)
    assert np.all(np.abs(phi - target.reshape(-1)) <= _A_SIN + 1e-12)


def test_invert_g_newton_reaches_the_root_from_phi_equal_varphi():
    from butterfly_robot.model.geometry import invert_g

    _assert_is_root(invert_g(_sin_g_and_slope, _TARGETS, _TARGETS.copy()), _TARGETS)
    # one target, as a (1,) array, and a start off by a quarter radian
    one = np.array([2.0])
    _assert_is_root(invert_g(_sin_g_and_slope, one, one - 0.25), one)


def test_invert_g_bisects_where_the_slope_is_not_finite():
    """NaN slopes make every Newton step NaN: the safeguard's bisection alone finds the
    root (about 52 halvings of the bracket of width pi, within the 60 iterations)."""
    from butterfly_robot.model.geometry import invert_g

    def nan_slope(phi):
        phi = np.asarray(phi, dtype=float)
        return _sin_g(phi), np.full_like(phi, np.nan)

    _assert_is_root(invert_g(nan_slope, _TARGETS, _TARGETS.copy()), _TARGETS)


def test_invert_g_safeguard_catches_newton_steps_that_leave_the_bracket():
    """From phi = pi/2 (g' = 0.1) a plain Newton step to a target 1 rad away jumps 10 rad
    out of the bracket ``target -+ pi/2``; the safeguard brings it back."""
    from butterfly_robot.model.geometry import invert_g

    for target in (np.pi / 2 + 1.0, np.pi / 2 - 1.0, 3 * np.pi / 2 + 1.2, 0.0):
        t = np.array([target])
        start = np.array([np.pi / 2 if target < 4 else 3 * np.pi / 2 + 0.0])
        _assert_is_root(invert_g(_sin_g_and_slope, t, start), t)

    # g = t + arctan(phi - t) (increasing, root t): plain Newton from 1.5 rad away
    # oscillates outwards (|x_k - t| grows for |x_0 - t| > 1.39); bisected, it converges.
    def arctan_g(phi, t):
        phi = np.asarray(phi, dtype=float)
        return t + np.arctan(phi - t), 1 / (1 + (phi - t) ** 2)

    for target in (1.0, 4.0):
        for start in (target + 1.5, target - 1.5):
            got = invert_g(
                lambda x, t=target: arctan_g(x, t), np.array([target]), np.array([start])
            )
            np.testing.assert_allclose(got, [target], rtol=0, atol=1e-15)


@pytest.mark.parametrize("shift", [1.3, -1.3])
def test_invert_g_finds_a_root_up_to_a_quarter_turn_from_the_target(shift):
    """``g = phi + c`` with ``|c| = 1.3 < pi/2``: the root ``target - c`` lies inside the
    documented bracket ``target -+ pi/2`` but outside ``target -+ pi/3``."""
    from butterfly_robot.model.geometry import invert_g

    def shifted(phi):
        phi = np.asarray(phi, dtype=float)
        return phi + shift, np.ones_like(phi)

    for start in (_TARGETS.copy(), _TARGETS + 1.0):
        got = invert_g(shifted, _TARGETS, start)
        np.testing.assert_allclose(got, _TARGETS - shift, rtol=0, atol=1e-14)


def test_invert_g_newton_converges_quadratically_from_a_close_start():
    """The tabled start of ``phi_from_varphi`` is ~1e-6 rad off: Newton (error squared
    each step) needs three steps and one to see that it has stopped; a start exactly on
    the root returns it unchanged after one evaluation."""
    from butterfly_robot.model.geometry import invert_g

    calls = []

    def counted(phi):
        calls.append(1)
        return _sin_g_and_slope(phi)

    root = invert_g(_sin_g_and_slope, _TARGETS, _TARGETS.copy())
    calls.clear()
    _assert_is_root(invert_g(counted, _TARGETS, root + 1e-6), _TARGETS)
    assert len(calls) <= 5
    exact = np.array([0.0, np.pi / 2 + 0.75])  # g(0) = 0 exactly; g(pi/2 + 0.75)
    target = _sin_g(exact)
    calls.clear()
    got = invert_g(counted, target, exact.copy())
    assert len(calls) <= 2
    np.testing.assert_allclose(got, exact, rtol=0, atol=4 * np.spacing(exact.max()))


def test_invert_g_that_cannot_converge_names_the_frame_check():
    """``g = 1 + sign(phi - 1) sqrt|phi - 1|`` is increasing but Newton cycles between
    0.75 and 1.25 (``x - f/f' = 2 - x``), both on the bracket's ends: no convergence, and
    the error names the check that rules out such frames."""
    from butterfly_robot import ConvergenceError
    from butterfly_robot.model.geometry import invert_g

    def cusp(phi):
        phi = np.asarray(phi, dtype=float)
        d = phi - 1.0
        with np.errstate(divide="ignore"):
            return 1.0 + np.sign(d) * np.sqrt(np.abs(d)), 0.5 / np.sqrt(np.abs(d))

    with pytest.raises(ConvergenceError, match=r"Geometry\.validate\(\)"):
        invert_g(cusp, np.array([1.0]), np.array([1.25]))


@pytest.mark.parametrize("side", [+1, -1])
def test_invert_g_keeps_a_converged_start_that_sits_on_its_own_bracket_end(side):
    """``g = 1 + 3 (phi - 1)`` and a target one ulp off 1: at ``phi = 1`` the residual is
    one ulp, so ``phi = 1`` becomes a bracket end, and the Newton step (a third of an ulp)
    rounds to zero. 1.0 is the float nearest the root ``1 + (target - 1) / 3``; it is
    returned at once, not sent to the middle of the bracket."""
    from butterfly_robot.model.geometry import invert_g

    calls = []

    def steep(phi):
        calls.append(1)
        phi = np.asarray(phi, dtype=float)
        return 1.0 + 3.0 * (phi - 1.0), np.full_like(phi, 3.0)

    target = np.array([math.nextafter(1.0, 1.0 + side)])
    got = invert_g(steep, target, np.array([1.0]))
    assert got.tolist() == [1.0]
    assert len(calls) == 1


# -- phi_from_varphi and the (g, g') evaluation behind it ----------------------------
_PHI_SHAPES = [(), (5,), (2, 3), (3, 1, 2)]


@pytest.mark.parametrize("shape", _PHI_SHAPES)
def test_phi_from_varphi_inverts_g_on_any_shape_over_revolutions_both_ways(butterfly, shape):
    """``phi_from_varphi(g(phi)) = phi`` for angles from -5 to +4 revolutions in arrays of
    several shapes and a scalar; the result has the input's shape, and ``varphi + 2 pi k``
    gives ``phi + 2 pi k`` (``g(phi + 2 pi) = g(phi) + 2 pi``)."""
    n = math.prod(shape)
    phi = np.linspace(-31.0, 26.0, n).reshape(shape) if n > 1 else np.array(-17.3)
    varphi = butterfly.g(phi)
    back = butterfly.phi_from_varphi(varphi)
    assert back.shape == shape
    np.testing.assert_allclose(back, phi, rtol=0, atol=1e-12)
    for k in (-3, 2):
        shifted = butterfly.phi_from_varphi(varphi + 2 * np.pi * k)
        np.testing.assert_allclose(shifted, phi + 2 * np.pi * k, rtol=0, atol=1e-12)


def test_phi_from_varphi_of_float32_and_integer_angles_is_that_of_their_float64_values(
    butterfly,
):
    """Single-precision angles (e.g. read from a log) and integers are taken at their
    exact values: the inverse is to machine precision of double, not of single."""
    single = np.array([100.0, -75.5, 3.25, 1000.0], dtype=np.float32)
    got = butterfly.phi_from_varphi(single)
    assert got.dtype == np.float64
    np.testing.assert_allclose(butterfly.g(got), single.astype(float), rtol=0, atol=1e-12)
    ints = [-40, 0, 7, 300]
    np.testing.assert_allclose(
        butterfly.g(butterfly.phi_from_varphi(ints)), np.array(ints, float), rtol=0, atol=1e-12
    )


@pytest.mark.parametrize("bad", [math.nan, math.inf, [0.5, -math.inf], [[1.0], [math.nan]]])
def test_phi_from_varphi_refuses_an_angle_that_is_not_finite_by_its_name(butterfly, bad):
    with pytest.raises(ValueError, match=r"^`varphi` must be finite$"):
        butterfly.phi_from_varphi(bad)


def test_phi_from_varphi_needs_a_few_newton_steps_on_any_revolution(butterfly, monkeypatch):
    """The whole turns are split off first, so every target is in ``[0, 2 pi)`` where the
    tabled start is ~1e-6 rad off: a handful of evaluations of ``(g, g')`` however many
    revolutions away the angles are (as for one revolution)."""
    calls = []
    real = butterfly._g_and_slope

    def counted(x):
        calls.append(1)
        return real(x)

    monkeypatch.setattr(butterfly, "_g_and_slope", counted)
    for varphi in (np.array([0.3, 2.0, 5.9]), np.array([-60.0, -33.3, 41.0, 95.0, 400.0])):
        calls.clear()
        back = butterfly.phi_from_varphi(varphi)
        np.testing.assert_allclose(butterfly.g(back), varphi, rtol=0, atol=1e-12)
        assert len(calls) <= 5


@pytest.mark.parametrize("n", [1, 2, 7, 127, 128, 300])
def test_g_and_slope_is_g_and_g_prime_at_the_points(butterfly, n):
    """``(g, g')`` at ``n`` points, one value each in order, below and above the point-map
    size: ``g`` and ``g_prime`` of the geometry, and ``g'`` the central difference of
    ``g``."""
    x = np.linspace(-7.0, 9.0, n) + 0.01
    gv, gp = butterfly._g_and_slope(x)
    assert np.shape(gv) == (n,) and np.shape(gp) == (n,)
    np.testing.assert_allclose(gv, butterfly.g(x), rtol=0, atol=1e-14)
    np.testing.assert_allclose(gp, butterfly.g_prime(x), rtol=1e-13, atol=0)
    h = 1e-5
    fd = (butterfly.g(x + h) - butterfly.g(x - h)) / (2 * h)
    np.testing.assert_allclose(gp, fd, rtol=0, atol=1e-8)


def test_g_and_slope_takes_the_point_map_from_point_map_min_points_on(butterfly, monkeypatch):
    """The docstring's route: ``POINT_MAP_MIN`` points or more through the compiled point
    map (same numbers as the virtual machine), fewer through the virtual machine."""
    from butterfly_robot import compiled

    if compiled.compiler() is None or compiled.point_map(butterfly._f_g) is None:
        pytest.skip("needs a C compiler")
    real = compiled.point_map
    mapped_sizes = []

    def spy(fn):
        pm = real(fn)

        def call(points, *fixed):
            mapped_sizes.append(np.size(points))
            return pm(points, *fixed)

        return call

    monkeypatch.setattr(compiled, "point_map", spy)
    n_min = compiled.POINT_MAP_MIN
    for n, expected in ((n_min - 1, []), (n_min, [n_min]), (3 * n_min, [3 * n_min])):
        mapped_sizes.clear()
        x = np.linspace(0.0, 6.0, n)
        gv, gp = butterfly._g_and_slope(x)
        assert mapped_sizes == expected
        vm = butterfly._f_g(x.reshape(1, -1))
        np.testing.assert_array_equal(gv, np.asarray(vm[0]).reshape(-1))
        np.testing.assert_array_equal(gp, np.asarray(vm[1]).reshape(-1))
