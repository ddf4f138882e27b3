"""VHC planning: reduced dynamics, equilibria, integral of motion, orbit, launch speed."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from butterfly_robot import (
    AtanVHC,
    BallParameters,
    Butterfly,
    ConvergenceError,
    CustomVHC,
    FourierVHC,
    Robot,
    RobotParameters,
    SineVHC,
    VHCError,
)
from butterfly_robot.planning import (
    ReducedDynamics,
    analyze,
    find_equilibria,
    minimal_launch_speed,
    nominal_orbit,
    on_constraint,
    plan,
    sine_admissible_interval,
    symmetric_point_threshold,
)


def classify_at_symmetric_points(rd):
    """Kinds of the equilibria lying exactly at n pi and at odd multiples of pi/2."""
    eqs = find_equilibria(rd)
    kinds = {}
    for e in eqs:
        k = round(e.varphi / (math.pi / 2))
        if abs(e.varphi - k * math.pi / 2) < 1e-9:
            kinds[k % 2] = e.kind
    return kinds.get(0), kinds.get(1), len(eqs)


def test_alpha_positive_for_defaults(reduced):
    rep = analyze(reduced, 0.0, 4.3)
    assert rep.alpha_min > 0 and rep.singular_points == ()


@pytest.mark.parametrize("c", [0.1, 0.3, 0.45])
def test_thesis_pattern_inside_admissible_interval(robot, c):
    rd = ReducedDynamics(robot.dynamics, SineVHC(c))
    eqs = find_equilibria(rd)
    assert len(eqs) == 2
    for e in eqs:
        k = round(e.varphi / (math.pi / 2))
        assert e.varphi == pytest.approx(k * math.pi / 2, abs=1e-9)
        assert e.kind == ("centre" if k % 2 == 0 else "saddle")
    assert analyze(rd, 0.0, 4.3).thesis_pattern


def test_default_c_is_past_the_pitchfork_with_exact_geometry(reduced, robot):
    """With R = 10.8 mm the point pi/2 is a centre for c = 0.49, flanked by two saddles
    placed symmetrically (the shape and VHC are symmetric about pi/2)."""
    eqs = find_equilibria(reduced)
    kinds = {round(e.varphi, 6): e.kind for e in eqs}
    assert kinds[round(math.pi / 2, 6)] == "centre"
    saddles = sorted(e.varphi for e in eqs if e.kind == "saddle")
    assert len(saddles) == 2
    assert saddles[0] + saddles[1] == pytest.approx(math.pi, abs=1e-9)
    # ... and the closed form says why: Theta'(pi/2) = 1 + 2c > r kappa at pi/2.
    assert 1 + 2 * 0.49 > symmetric_point_threshold(robot.dynamics, math.pi / 2)


CASES = [
    (0.1095, 0.0405, 0.2),
    (0.1095, 0.0405, 0.52),
    (0.12, 0.02, 0.1),
    (0.12, 0.02, 0.2),
    (0.10, 0.03, 0.3),
    (0.10, 0.03, 0.5),
]


@pytest.mark.parametrize(("a", "b", "c"), CASES)
def test_thesis_4_29_agrees_with_numerics_for_a_point_ball(a, b, c):
    """As R -> 0 the exact classification tends to the thesis' analytic eq. 4.29."""
    # A thin shell of that radius: no ball of its mass and size can have more inertia.
    ball = BallParameters(
        radius=12.5e-3 + 1e-9, half_gap=12.5e-3, inertia=2 / 3 * 3e-3 * 12.5e-3**2
    )
    robot = Robot(RobotParameters(ball=ball, shape=Butterfly(a, b)))
    rd = ReducedDynamics(robot.dynamics, SineVHC(c))
    at0, at_half, _ = classify_at_symmetric_points(rd)
    assert at0 == ("centre" if 1 - 2 * c > (a - 5 * b) / (a - b) else "saddle")
    assert at_half == ("saddle" if 1 + 2 * c < (a + 5 * b) / (a + b) else "centre")


@pytest.mark.parametrize(("a", "b", "c"), CASES)
def test_exact_closed_form_agrees_with_numerics(a, b, c):
    robot = Robot(RobotParameters(shape=Butterfly(a, b)))
    rd = ReducedDynamics(robot.dynamics, SineVHC(c))
    at0, at_half, _ = classify_at_symmetric_points(rd)
    t0 = symmetric_point_threshold(robot.dynamics, 0.0)
    t1 = symmetric_point_threshold(robot.dynamics, math.pi / 2)
    assert at0 == ("centre" if 1 - 2 * c > t0 else "saddle")
    assert at_half == ("centre" if 1 + 2 * c > t1 else "saddle")


def test_admissible_interval_matches_closed_form(robot):
    res = sine_admissible_interval(robot.dynamics, (0.0, 0.6), points=13)
    assert len(res.intervals) == 1
    lo, hi = res.intervals[0]
    assert lo == 0.0
    assert hi == pytest.approx(res.exact_bounds[1], abs=2e-6)
    assert hi < 0.49 < res.thesis_bounds[1]


def test_integral_of_motion_constant_over_ten_periods(reduced):
    v0, vd0 = 0.0, 4.3
    iom = reduced.integral_of_motion(v0, vd0)
    geo = reduced.dynamics.geometry
    p = reduced.parameter_values

    def rhs(t, y):
        return np.asarray(reduced.f_reduced_rhs(y[0], y[1], p)).ravel()

    sol = solve_ivp(rhs, (0, 10 * 1.9482), [0.0, vd0], method="DOP853", rtol=1e-12, atol=1e-12)
    varphi = geo.g(sol.y[0])
    assert varphi[-1] > 9.9 * math.pi
    err = iom(varphi, sol.y[1])
    assert np.max(np.abs(err)) <= 1e-8 * vd0**2


def test_stacked_dense_output_is_scipys_polynomial(reduced):
    """The vectorized quadrature table evaluates SciPy's own interpolant, bit for bit,
    inside the period and at its ends. The quadrature is the 8th-order method's (the
    module doc), so on this SciPy the table is the stacked one, not SciPy's own
    evaluation (which would make the comparison below compare SciPy with itself)."""
    from butterfly_robot.planning.reduced import _StackedDop853

    q = reduced.period_quadrature(0.0)
    assert isinstance(q.table, _StackedDop853)
    phi = np.concatenate(
        [np.linspace(q.phi0, q.phi_end, 5001), [q.phi0, q.phi_end], q.sol.sol.ts[1:-1]]
    )
    np.testing.assert_array_equal(q.table(phi), q.sol.sol(phi))


def test_integral_of_motion_with_asymmetric_vhc(robot):
    """A VHC without the varphi -> -varphi symmetry still has I0 = 0 along solutions."""
    rd = ReducedDynamics(robot.dynamics, FourierVHC((-0.3, 0.05)))
    vd0 = 5.0
    iom = rd.integral_of_motion(0.4, vd0)
    geo = robot.geometry
    p = rd.parameter_values
    sol = solve_ivp(
        lambda t, y: np.asarray(rd.f_reduced_rhs(y[0], y[1], p)).ravel(),
        (0, 6.0),
        [float(geo.phi_from_varphi(0.4)), vd0],
        method="DOP853",
        rtol=1e-12,
        atol=1e-12,
    )
    err = iom(geo.g(sol.y[0]), sol.y[1])
    assert np.max(np.abs(err)) <= 1e-8 * vd0**2


def test_integral_of_motion_over_periods_when_psi_does_not_close(robot):
    """A VHC with an even part, ``Theta = varphi + 0.05 cos(2 varphi)``, is still one-
    directional, but ``psi`` gains ``psi_P != 0`` per period (sine-only VHCs on the
    symmetric frame give 0 by symmetry): the ball loses speed every turn forwards and
    gains it backwards. ``I0`` must stay zero along solutions of the reduced dynamics
    (integrated here from alpha, beta, gamma, not from the quadrature) two periods
    forwards and three backwards, which only the extension ``psi(v + kP) = k psi_P +
    psi(v)``, ``F(v + kP) = F_P sum_{j<k} e^{j psi_P} + e^{k psi_P} F(v)`` gives."""
    import casadi as ca

    rd = ReducedDynamics(robot.dynamics, CustomVHC(lambda v: v + 0.05 * ca.cos(2 * v)))
    vd0 = 20.0
    iom = rd.integral_of_motion(0.0, vd0)
    assert abs(iom.psi_period) > 0.05
    geo = robot.geometry
    p = rd.parameter_values
    for t_end in (1.0, -1.0):
        sol = solve_ivp(
            lambda t, y: np.asarray(rd.f_reduced_rhs(y[0], y[1], p)).ravel(),
            (0, t_end),
            [0.0, vd0],
            method="DOP853",
            rtol=1e-12,
            atol=1e-12,
        )
        varphi = geo.g(sol.y[0])
        assert abs(varphi[-1]) > 2 * math.pi
        err = iom(varphi, sol.y[1])
        assert np.max(np.abs(err)) <= 1e-8 * vd0**2
        # The same with the contact angles passed (the inversion skipped), and the
        # level set's speed is the solution's.
        assert np.max(np.abs(iom(varphi, sol.y[1], sol.y[0]))) <= 1e-8 * vd0**2
        np.testing.assert_allclose(iom.speed_squared(varphi), sol.y[1] ** 2, atol=1e-8 * vd0**2)
    # psi and F keep the shape of varphi: a scalar gives scalars, a table a table.
    grid = np.linspace(-7.0, 9.0, 6).reshape(2, 3)
    psi, f = iom.psi_and_f(grid)
    assert psi.shape == f.shape == (2, 3)
    psi0, f0 = iom.psi_and_f(grid[1, 2])
    assert psi0.shape == f0.shape == ()
    assert (float(psi0), float(f0)) == pytest.approx((psi[1, 2], f[1, 2]), rel=1e-12, abs=1e-12)


def test_nominal_orbit_is_periodic(reduced):
    orbit = nominal_orbit(reduced, 0.0, 4.3)
    assert orbit.end_state[0] == pytest.approx(math.pi, abs=1e-9)
    assert orbit.end_state[1] == pytest.approx(4.3, abs=1e-9)
    assert orbit.theta[-1] == pytest.approx(orbit.theta[0] + math.pi, abs=1e-9)
    # Along the orbit I0 = 0 (an independent route to varphi_dot).
    iom = reduced.integral_of_motion(0.0, 4.3)
    np.testing.assert_allclose(iom(orbit.varphi, orbit.varphi_dot), 0, atol=1e-8 * 4.3**2)


def test_minimal_launch_speed_separates_rolling_from_oscillation(reduced):
    vmin = minimal_launch_speed(reduced, 0.0)
    nominal_orbit(reduced, 0.0, vmin + 1e-3)  # rolls: no error
    with pytest.raises(ConvergenceError, match="does not roll one way"):
        nominal_orbit(reduced, 0.0, vmin - 1e-3)
    assert analyze(reduced, 0.0, vmin + 1e-3).rolls_one_way
    assert not analyze(reduced, 0.0, vmin - 1e-3).rolls_one_way


def test_singular_vhc_reports_where_alpha_vanishes(robot):
    rd = ReducedDynamics(robot.dynamics, SineVHC(1.0))
    rep = analyze(rd, 0.0, 4.3)
    assert not rep.alpha_positive
    assert len(rep.singular_points) == 2
    for v in rep.singular_points:
        assert abs(float(rd.coefficients(v)["alpha"])) < 1e-12 * rep.alpha_max
    assert "alpha = 0 at varphi" in str(rep)
    assert plan_message(robot, 1.0).startswith("alpha vanishes")


def plan_message(robot, c):
    from butterfly_robot import RobotConfig

    return plan(RobotConfig(params=robot.params, vhc=SineVHC(c))).message


def test_orbit_matches_full_model_feedforward_simulation(reduced):
    """u, F_n, F_s on the orbit (the reduced dynamics' quadrature and the package's force
    expressions) equal those of an independent route: the hand-written reference model
    (``perf/reference.py``: its own geometry, dynamics and feed-forward) integrated from
    the launch, its torque from its own feed-forward, and its forces from Newton's law
    for the ball, ``m a + m g_vec = F_n Pi n + F_s Pi tau``, with ``a`` the 8th-order
    second difference of its world position (tests/test_contact_forces.py, whose error
    bound at this step is about 1e-8 N). 1e-6 of the largest value covers the orbit's
    own quadrature."""
    from test_contact_forces import D2, OFFSETS, butterfly_frames, rotate

    from butterfly_robot.perf import load_reference

    ref = load_reference()
    assert reduced.vhc.c == ref.C_VHC
    orbit = nominal_orbit(reduced, 0.0, 4.3)
    # Integrated forwards from the launch and backwards too, so the differences reach around t = 0.
    back = solve_ivp(
        ref.rhs,
        (0.0, -0.01),
        ref.launch(4.3),
        method="DOP853",
        rtol=1e-12,
        atol=1e-12,
        dense_output=True,
    )
    sol = solve_ivp(
        ref.rhs,
        (0.0, orbit.period + 0.01),
        ref.launch(4.3),
        method="DOP853",
        rtol=1e-12,
        atol=1e-12,
        dense_output=True,
    )

    def state(t):
        t = np.asarray(t, dtype=float)
        return np.where(
            (t >= 0)[:, None], sol.sol(np.maximum(t, 0)).T, back.sol(np.minimum(t, 0)).T
        )

    t = orbit.t
    xi = state(t)
    u = np.array([ref.feedforward(x) for x in xi])
    h = 1e-3
    pos = []
    for k in OFFSETS:
        x = state(t + k * h)
        pos.append(rotate(x[:, 0], butterfly_frames(x[:, 1], ref.A, ref.B, ref.R)[0]))
    accel = np.tensordot(D2, np.stack(pos), axes=(0, 0)) / h**2
    contact = ref.M_BALL * (accel + np.array([0.0, ref.GRAV]))
    _, tau, n, _ = butterfly_frames(xi[:, 1], ref.A, ref.B, ref.R)
    fn = np.sum(contact * rotate(xi[:, 0], n), axis=1)
    fs = np.sum(contact * rotate(xi[:, 0], tau), axis=1)
    np.testing.assert_allclose(u, orbit.u, atol=1e-6 * np.max(np.abs(orbit.u)))
    np.testing.assert_allclose(fn, orbit.normal_force, atol=1e-6 * np.max(orbit.normal_force))
    np.testing.assert_allclose(fs, orbit.friction_force, atol=1e-6 * np.max(orbit.normal_force))


def test_other_families_are_one_directional_and_reject_others(robot):
    ReducedDynamics(robot.dynamics, AtanVHC())
    ReducedDynamics(robot.dynamics, FourierVHC((-0.4, 0.02)))
    with pytest.raises(VHCError, match="not one-directional"):
        ReducedDynamics(robot.dynamics, CustomVHC(lambda v: 0.5 * v))
    ReducedDynamics(robot.dynamics, CustomVHC(lambda v: 0.5 * v, one_directional=False))


def test_export_csv_round_trip(reduced, tmp_path):
    orbit = nominal_orbit(reduced, 0.0, 4.3, points=51)
    path = tmp_path / "orbit.csv"
    orbit.to_csv(path)
    header = path.read_text().splitlines()[0].split(",")
    assert header == [
        "t_s",
        "theta_rad",
        "varphi_rad",
        "theta_dot_rad_s",
        "varphi_dot_rad_s",
        "u_Nm",
        "normal_force_N",
        "friction_force_N",
    ]
    data = np.loadtxt(path, delimiter=",", skiprows=1)
    np.testing.assert_array_equal(data[:, 5], orbit.u)
    np.testing.assert_array_equal(data[:, 6], orbit.normal_force)


def test_plan_names_the_hardware_limit_it_breaks(tmp_path, capsys):
    """The thesis' orbit needs 0.0514 N m and mu 0.362: on a robot with a 0.03 N m motor
    and mu 0.4 (minus the 0.1 margin) both limits are named, with their ratios, and
    `plan` exits 1."""
    import json

    from butterfly_robot.cli.main import main

    cfg = tmp_path / "weak.toml"
    cfg.write_text("[hardware]\ntorque_limit_Nm = 0.03\nfriction_coefficient = 0.4\n")
    assert main(["plan", "--config", str(cfg), "--json"]) == 1
    data = json.loads(capsys.readouterr().out)
    assert data["within_hardware_limits"] is False
    broken = {b["limit"].split()[0]: b for b in data["limits_broken"]}
    assert broken["torque"]["ratio"] == pytest.approx(data["torque_peak_Nm"] / 0.03)
    assert broken["friction"]["allowed"] == pytest.approx(0.3)
    assert "torque (hardware.torque_limit_Nm): needs 0.05147 N m, 1.72 times" in data["message"]
    # The defaults (0.1 N m, mu 0.6 with a 0.1 margin) hold the thesis' orbit.
    assert main(["plan", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["limits_broken"] == []


def test_orbit_extremes_are_exact_not_the_largest_samples(reduced):
    """The refined extremes of 501 samples agree with a 60 001-point sampling to 1e-7
    relative, and no sample of either beats them (a maximum is not below a sample)."""
    coarse = nominal_orbit(reduced, 0.0, 4.3, points=501)
    fine = nominal_orbit(reduced, 0.0, 4.3, points=60_001)
    s = coarse.summary()
    sampled = {
        "friction_coefficient_required": np.max(np.abs(fine.friction_force) / fine.normal_force),
        "torque_peak_Nm": np.max(np.abs(fine.u)),
        "normal_force_min_N": np.min(fine.normal_force),
        "varphi_dot_min_rad_s": np.min(fine.varphi_dot),
        "theta_dot_max_rad_s": np.max(fine.theta_dot),
    }
    for key, value in sampled.items():
        assert s[key] == pytest.approx(value, rel=1e-7, abs=0), key
    fine_max = np.max(np.abs(fine.friction_force) / fine.normal_force)
    coarse_max = np.max(np.abs(coarse.friction_force) / coarse.normal_force)
    # 501 samples miss the friction peak by about 1e-3 (the error the refinement removes).
    assert (fine_max - coarse_max) / fine_max > 1e-4
    for orbit in (coarse, fine):
        ratio = np.abs(orbit.friction_force) / orbit.normal_force
        assert np.max(ratio) <= s["friction_coefficient_required"] * (1 + 1e-12)
        assert np.max(np.abs(orbit.u)) <= s["torque_peak_Nm"] * (1 + 1e-12)
        assert np.min(orbit.normal_force) >= s["normal_force_min_N"] * (1 - 1e-12)
        assert np.min(orbit.varphi_dot) >= s["varphi_dot_min_rad_s"] * (1 - 1e-12)
    assert fine.summary()["friction_coefficient_required"] == pytest.approx(
        s["friction_coefficient_required"], rel=1e-9
    )


def test_planning_loads_on_first_use_and_keeps_its_submodules():
    """`planning` imports its modules lazily; its public names, and its submodules by
    their own names, are still attributes, and an unknown name is an AttributeError."""
    import importlib

    import butterfly_robot.planning as planning

    assert (
        planning.nominal_orbit
        is importlib.import_module("butterfly_robot.planning.orbit").nominal_orbit
    )
    assert planning.design is importlib.import_module("butterfly_robot.planning.design")
    with pytest.raises(AttributeError, match="no attribute 'no_such_name'"):
        planning.no_such_name  # noqa: B018


def test_plan_keeps_its_model_for_equal_parameters():
    """A second plan of an equal config reuses the robot and reduced dynamics (the warm
    process's speed) and gives the same orbit to the bit; another VHC gets its own."""
    from dataclasses import replace

    from butterfly_robot import RobotConfig, SineVHC
    from butterfly_robot.planning import plan

    first, again = plan(RobotConfig()), plan(RobotConfig())
    assert again.robot is first.robot and again.reduced is first.reduced
    assert again.orbit.summary() == first.orbit.summary()
    other = plan(replace(RobotConfig(), vhc=SineVHC(0.3)))
    assert other.reduced is not first.reduced


def test_coefficients_at_many_points_compiled_equal_the_virtual_machine(monkeypatch):
    """The design's reduced dynamics (the VHC's coefficients as inputs) evaluate many
    points through a compiled point map in padded chunks: the virtual machine's numbers
    to the bit, for any parameter value of the copies that share the map."""
    from butterfly_robot.compiled import compiler, point_map
    from butterfly_robot.model import Robot
    from butterfly_robot.planning.design import _family

    if compiler() is None:
        pytest.skip("needs a C compiler")
    p, custom, _, _ = _family("sine", 2)
    base = ReducedDynamics(Robot().dynamics, custom, parameters=p)
    assert point_map(base.f_abg) is not None
    phi = np.linspace(-1.0, 7.0, 1300)  # two chunks and a padded third
    compiled = [base.with_parameters([c]).coefficients_phi(phi) for c in (0.2, 0.44)]
    monkeypatch.setattr("butterfly_robot.compiled.point_map", lambda fn: None)
    for c, a in zip((0.2, 0.44), compiled, strict=True):
        b = base.with_parameters([c]).coefficients_phi(phi)
        for key in a:
            np.testing.assert_array_equal(a[key], b[key])


# -- what the reduced dynamics rest on (docs/testing.md: the mutants these tests kill) ---

FOURIER = (-0.3, 0.05)  # Theta = varphi - 0.3 sin 2 varphi + 0.05 sin 4 varphi


def _fourier_closed_form(v):
    """Theta, Theta', Theta'' of the FOURIER VHC, by hand."""
    (c1, c2) = FOURIER
    th = v + c1 * np.sin(2 * v) + c2 * np.sin(4 * v)
    th1 = 1 + 2 * c1 * np.cos(2 * v) + 4 * c2 * np.cos(4 * v)
    th2 = -4 * c1 * np.sin(2 * v) - 16 * c2 * np.sin(4 * v)
    return th, th1, th2


def _abg_from_matrices(dyn, v):
    """alpha, beta, gamma of the module doc from the model's numeric M, C, G on the
    constraint (``q_dot = Phi'``, i.e. varphi_dot = 1, where C(Phi, Phi') is evaluated)."""
    th, th1, th2 = _fourier_closed_form(v)
    x = np.column_stack([th, v, th1, np.ones_like(v)])
    mass, cor, grav = dyn.mass_matrix(x), dyn.coriolis_matrix(x), dyn.gravity_vector(x)
    phi_p = np.column_stack([th1, np.ones_like(v)])
    phi_pp = np.column_stack([th2, np.zeros_like(v)])
    alpha = np.einsum("nij,nj->ni", mass, phi_p)[:, 1]
    beta = (np.einsum("nij,nj->ni", cor, phi_p) + np.einsum("nij,nj->ni", mass, phi_pp))[:, 1]
    return alpha, beta, grav[:, 1]


def test_coefficients_are_the_unactuated_row_of_the_model_on_the_constraint(robot):
    """alpha = B_perp M Phi', beta = B_perp (C(Phi, Phi') Phi' + M Phi''), gamma = B_perp G
    (the module doc), against the model's own numeric matrices; Theta and its derivatives
    against the VHC's closed form; varphi, g' and gamma' against the geometry and central
    differences (step 1e-5: error about 1e-10 of the value)."""
    vhc = FourierVHC(FOURIER)
    rd = ReducedDynamics(robot.dynamics, vhc)
    assert rd.vhc == vhc  # kept: the runs' metadata and the radius study name it
    assert rd.parameter_values.shape == (0,)  # a fixed VHC has no parameter values
    geo = robot.geometry
    v = np.linspace(-1.0, 4.0, 11)
    c = rd.coefficients(v)
    alpha, beta, gamma = _abg_from_matrices(robot.dynamics, v)
    for key, want in (("alpha", alpha), ("beta", beta), ("gamma", gamma)):
        np.testing.assert_allclose(c[key], want, rtol=0, atol=1e-10 * np.max(np.abs(want)))
    th, th1, th2 = _fourier_closed_form(v)
    np.testing.assert_allclose(c["Theta"], th, rtol=0, atol=1e-12)
    np.testing.assert_allclose(c["Theta_prime"], th1, rtol=0, atol=1e-12)
    np.testing.assert_allclose(c["Theta_second"], th2, rtol=0, atol=1e-11)
    np.testing.assert_allclose(rd.theta_of(v), th, rtol=0, atol=1e-12)
    np.testing.assert_allclose(c["varphi"], v, rtol=0, atol=1e-12)
    phi = geo.phi_from_varphi(v)
    h = 1e-5
    np.testing.assert_allclose(c["g_prime"], (geo.g(phi + h) - geo.g(phi - h)) / (2 * h), rtol=1e-8)
    dgamma = (rd.coefficients(v + h)["gamma"] - rd.coefficients(v - h)["gamma"]) / (2 * h)
    np.testing.assert_allclose(c["gamma_prime"], dgamma, rtol=0, atol=1e-7 * np.max(np.abs(gamma)))
    # The simulator's alpha (its singularity check) is the same alpha.
    p = rd.parameter_values
    np.testing.assert_allclose(
        np.asarray(rd.f_alpha(phi.reshape(1, -1), p)).ravel(), alpha, atol=1e-10 * np.max(alpha)
    )
    # The VHC error is theta - Theta(varphi): zero on the constraint, the offset off it.
    xi = np.column_stack([th, phi, th1, np.ones_like(v)])
    for offset in (0.0, 0.02, -0.03):
        err = np.asarray(rd.f_vhc_error((xi + np.array([offset, 0.0, 0.0, 0.0])).T, p)).ravel()
        np.testing.assert_allclose(err, offset, rtol=0, atol=1e-12)


def test_feedforward_torque_keeps_the_full_model_on_the_constraint(robot):
    """Thesis eq. 4.4: the feed-forward torque at a state on the VHC, put into the full
    model, gives q_dd = Phi' varphi_dd + Phi'' varphi_dot^2 with the reduced dynamics'
    varphi_dd = -(beta varphi_dot^2 + gamma) / alpha: the constraint's second derivative
    vanishes. The torque is checked against eq. 4.4 written with the model's numeric M,
    C, G, and ``feedforward_rhs`` (one function for the closed loop) against the model's
    acceleration under that torque. ``feedforward_internal`` takes one state ``(4,)``
    (a scalar torque) or ``(N, 4)``."""
    rd = ReducedDynamics(robot.dynamics, FourierVHC(FOURIER))
    dyn = robot.dynamics
    v = np.linspace(-1.0, 4.0, 7)
    th, th1, th2 = _fourier_closed_form(v)
    alpha, beta, gamma = _abg_from_matrices(dyn, v)
    ff = rd.feedforward_rhs()
    assert rd.feedforward_rhs() is ff
    u_all = []
    for vd in (3.0, -2.5):
        vdd = -(beta * vd**2 + gamma) / alpha
        qdd = np.column_stack([th1 * vdd + th2 * vd**2, vdd])
        x = np.column_stack([th, v, th1 * vd, np.full_like(v, vd)])
        mass, cor, grav = dyn.mass_matrix(x), dyn.coriolis_matrix(x), dyn.gravity_vector(x)
        u_ref = (
            np.einsum("nij,nj->ni", mass, qdd) + np.einsum("nij,nj->ni", cor, x[:, 2:]) + grav
        )[:, 0]
        xi = dyn.to_internal(x)
        scale = np.max(np.abs(u_ref))
        for k in range(len(v)):
            u = rd.feedforward_internal(xi[k])
            assert np.shape(u) == ()
            assert float(u) == pytest.approx(u_ref[k], abs=1e-9 * scale)
            np.testing.assert_allclose(dyn.acceleration(x[k], float(u)), qdd[k], rtol=1e-8)
            xi_dot = np.asarray(ff(xi[k], rd.parameter_values)).ravel()
            g_prime = float(rd.coefficients_phi(xi[k, 1])["g_prime"])
            want = [th1[k] * vd, vd / g_prime, *qdd[k]]
            np.testing.assert_allclose(xi_dot, want, rtol=1e-8, atol=1e-12)
        u_all.append(rd.feedforward_internal(xi))
        np.testing.assert_allclose(u_all[-1], u_ref, rtol=0, atol=1e-9 * scale)
    assert u_all[0].shape == (len(v),)


def test_on_constraint_is_the_state_on_the_vhc(reduced):
    """``(Theta, varphi, Theta' varphi_dot, varphi_dot)`` with the thesis' VHC
    ``Theta = varphi - c sin 2 varphi`` (c = 0.49) in closed form."""
    c = reduced.vhc.c
    for varphi, vd in ((0.3, 4.3), (2.0, -3.0), (-1.2, 0.5)):
        x = on_constraint(reduced, varphi, vd)
        want = [
            varphi - c * math.sin(2 * varphi),
            varphi,
            (1 - 2 * c * math.cos(2 * varphi)) * vd,
            vd,
        ]
        np.testing.assert_allclose(x, want, rtol=0, atol=1e-12)


def test_a_family_copy_is_the_fixed_vhc_of_its_values(robot):
    """A two-parameter family (the design's Fourier family, the coefficients as inputs),
    copied at some values, gives the coefficients and the integral of motion of the
    fixed VHC with those values; any array of the right size is taken; a wrong count
    is refused with the count it needs."""
    from butterfly_robot.planning.design import _family

    p, custom, _, _ = _family("fourier", 2)
    base = ReducedDynamics(robot.dynamics, custom, parameters=p)
    fixed = ReducedDynamics(robot.dynamics, FourierVHC(FOURIER))
    phi = np.linspace(-1.0, 4.0, 9)
    want = fixed.coefficients_phi(phi)
    for values in (list(FOURIER), np.array([FOURIER]), np.array(FOURIER).reshape(2, 1)):
        copy = base.with_parameters(values)
        got = copy.coefficients_phi(phi)
        for key in ("alpha", "beta", "gamma", "Theta"):
            np.testing.assert_allclose(got[key], want[key], rtol=1e-12, atol=1e-15)
    iom, ref = copy.integral_of_motion(0.4, 5.0), fixed.integral_of_motion(0.4, 5.0)
    assert iom.psi_period == pytest.approx(ref.psi_period, abs=1e-10)
    assert iom.f_period == pytest.approx(ref.f_period, rel=1e-9)
    assert base.quadrature_cache == {}  # the copy integrates its own, not the base's
    with pytest.raises(ValueError, match=r"must have 2 entries \(one per VHC parameter\), got 3"):
        base.with_parameters([0.1, 0.2, 0.3])


def test_the_quadrature_of_a_start_angle_is_integrated_once_over_one_period(reduced):
    """``period_quadrature`` integrates over one symmetry period from the start angle and
    keeps the result: the second call and the integral of motion use the same one."""
    geo = reduced.dynamics.geometry
    from butterfly_robot.planning.reduced import _StackedDop853

    q = reduced.period_quadrature(0.7)
    assert isinstance(q.table, _StackedDop853)  # DOP853's dense output (module doc)
    assert reduced.period_quadrature(0.7) is q
    assert reduced.integral_of_motion(0.7, 5.0)._q is q
    assert float(geo.g(q.phi0)) == pytest.approx(0.7, abs=1e-12)
    assert float(geo.g(q.phi_end)) == pytest.approx(0.7 + reduced.period, abs=1e-12)


def test_a_vhc_singular_on_a_short_stretch_is_refused_at_once(robot):
    """Just past c = 0.6553 (this robot) the sine VHC's alpha dips below zero on a
    stretch of about 0.02 rad around varphi = pi/2, a 150th of the period: the scan of
    the period finds it and the integral of motion is refused with the fix named,
    instead of an integration that creeps towards the pole for ever. (A scan of 50
    points would miss it.)"""
    rd = ReducedDynamics(robot.dynamics, SineVHC(0.6556))
    fine = np.linspace(0.0, math.pi, 20_001)
    alpha = rd.coefficients_phi(fine)["alpha"]
    stretch = fine[alpha <= 0]
    assert stretch.size and stretch[-1] - stretch[0] < 0.03  # the premise: short
    with pytest.raises(VHCError) as err:
        rd.integral_of_motion(0.0, 5.0)
    msg = str(err.value)
    assert "the VHC is singular on this robot" in msg
    assert re.search(r"reaches -[0-9.e-]+ <= 0 over the period", msg)
    assert (
        "choose a VHC with alpha > 0 (`butterfly-robot plan` reports alpha, `analyze-vhc` "
        "the admissible c of the sine family)" in msg
    )


def test_a_failed_quadrature_is_an_error_not_a_table(robot, monkeypatch):
    """If the integrator gives up (SciPy's ``success`` False, its numbers finite) or
    returns non-finite numbers, the integral of motion raises ConvergenceError naming
    SciPy's message and the likely cause, instead of extending a wrong table."""
    import butterfly_robot.planning.reduced as reduced_module

    real = reduced_module.solve_ivp

    def failing(*args, **kwargs):
        sol = real(*args, **kwargs)
        sol.success, sol.message = False, "Required step size is less than spacing"
        return sol

    def non_finite(*args, **kwargs):
        sol = real(*args, **kwargs)
        sol.y[1, -1] = np.inf
        return sol

    for fake, words in ((failing, "(Required step size is less than spacing)"), (non_finite, "(")):
        rd = ReducedDynamics(robot.dynamics, SineVHC(0.3))
        monkeypatch.setattr(reduced_module, "solve_ivp", fake)
        with pytest.raises(ConvergenceError) as err:
            rd.integral_of_motion(0.0, 5.0)
        assert f"integral of motion quadrature failed {words}" in str(err.value)
        assert "alpha may vanish on the period (see the feasibility report)" in str(err.value)
        monkeypatch.setattr(reduced_module, "solve_ivp", real)
