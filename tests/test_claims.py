"""The README's claims at the README's precision, against values computed independently.

Each test says where its expected value comes from: the README's own figure, a closed
form, or the hand-written reference model (``butterfly_robot/perf/reference.py``, which
shares no code with the package).
"""

from __future__ import annotations

import itertools
import json
import math
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from butterfly_robot import SineVHC
from butterfly_robot.perf import load_reference
from butterfly_robot.planning import ReducedDynamics, nominal_orbit

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "examples" / "recommended_defaults.toml"


# -- identification ---------------------------------------------------------------------


def test_the_readme_identification_is_as_accurate_as_it_says():
    """README, "Calibrating the model from logs": on the synthetic log set of
    `python examples/identify_synthetic.py logs` (two 20 s rolling runs, one each way, and
    a 16 s frame-only run of a robot with frame inertia +20 %, ball inertia -20 %,
    2.5/3.5 mN m Coulomb, 6e-5 N m s viscous, 8 ms latency), every parameter is
    identified and every truth lies inside its +-3 standard-error interval, the ball's
    mass within 5 % (measured 3.8 %), the latency within 1 ms (its scan's resolution;
    measured 0.2 ms) and the ratio J_b / (m r^2) within its interval. The truth is
    :class:`SyntheticTruth`, the same numbers.

    The README's percentages are one machine's run: the realistic loop that makes the
    logs amplifies last-digit differences, so another CPU's logs differ by noise and
    its estimates by about a standard error; the test holds the interval, not the digits.
    """
    from butterfly_robot.config import load_config
    from butterfly_robot.identification import identify
    from butterfly_robot.identification.synthetic import SyntheticTruth, synthetic_log_set

    cfg = load_config(CONFIG)
    truth = SyntheticTruth()
    runs = synthetic_log_set(cfg, truth)
    res = identify(runs, cfg)
    t = truth.values(cfg)
    for name in (
        "frame_inertia",
        "ball_mass",
        "ball_inertia",
        "coulomb_forward",
        "coulomb_backward",
        "viscous",
    ):
        e = res.estimates[name]
        assert e.identified and e.interval is not None, (name, e.reason)
        lo, hi = e.interval
        assert lo <= t[name] <= hi, (name, e.estimate, e.stderr, t[name])
    assert abs(res.estimates["ball_mass"].value / t["ball_mass"] - 1) <= 0.05
    assert abs(res.estimates["camera_latency"].value - t["camera_latency"]) <= 1e-3
    r = cfg.params.rolling_radius
    ratio = t["ball_inertia"] / (t["ball_mass"] * r**2)
    k = res.ratio
    assert k is not None and k.interval is not None
    assert k.interval[0] <= ratio <= k.interval[1], (k.estimate, k.stderr, ratio)


# -- the reference model ------------------------------------------------------------------


def test_the_reference_model_agrees_to_the_integrators_error():
    """The package and the hand-written reference model follow the same trajectory.

    docs/performance.md and the README say the two agree to 6.0e-12 rad over the first
    period (`butterfly-robot bench`, ``first_period_agreement_rad``: both DOP853 at
    rtol = atol = 1e-9; 1.1e-11 measured on this machine, 1.03e-11 on another). That
    figure is not a bound on the models' agreement: each of the two integrations errs
    by 2.1e-6 rad over that period (against the same integration at rtol 1e-13), and
    they agree far better only because the package's integrator is a port of SciPy's and
    takes the same steps, so both make the same truncation error. A different step
    anywhere would leave only the 2e-6.

    What the integrators guarantee is tested here, tighter: both at rtol = atol = 1e-12,
    where each one's error is estimated against itself at 1e-13 (about 3e-9 rad), the
    two must agree to the sum of the two estimates. They do to about 3e-12.
    """
    from butterfly_robot import Robot
    from butterfly_robot.simulation import FeedForward, SimulationOptions, on_constraint, simulate

    robot = Robot()
    ref = load_reference()
    rd = ReducedDynamics(robot.dynamics, SineVHC(ref.C_VHC))
    x0 = on_constraint(rd, 0.0, 4.3)
    xi0 = robot.dynamics.to_internal(x0)
    # The first period of the orbit (the bench's window; before the open-loop error grows).
    period = nominal_orbit(rd, 0.0, 4.3, points=51).period

    def package(rtol: float):
        opts = SimulationOptions(duration=period, rtol=rtol, atol=rtol, compiled=True)
        res = simulate(robot, FeedForward(rd), x0, opts, reduced=rd)
        return res.t, robot.dynamics.to_internal(res.states)[:, 1]

    def reference(rtol: float):
        return solve_ivp(
            ref.rhs, (0.0, period), xi0, method="DOP853", rtol=rtol, atol=rtol, dense_output=True
        )

    t, phi_pkg = package(1e-12)
    t_fine, phi_pkg_fine = package(1e-13)
    np.testing.assert_array_equal(t, t_fine)  # the same stored sample times
    ref_12, ref_13 = reference(1e-12), reference(1e-13)
    err_pkg = np.max(np.abs(phi_pkg - phi_pkg_fine))
    err_ref = np.max(np.abs(ref_12.sol(t)[1] - ref_13.sol(t)[1]))
    agreement = np.max(np.abs(phi_pkg - ref_12.sol(t)[1]))
    # The estimates are the integrators' (1e-9 here), not zero by accident.
    assert 0 < err_pkg < 1e-7 and 0 < err_ref < 1e-7
    assert agreement <= err_pkg + err_ref, (agreement, err_pkg, err_ref)


# -- a design optimum -----------------------------------------------------------------------


@pytest.mark.parametrize(
    ("objective", "c", "launch", "value", "resolution"),
    [
        # README, "Designing a better VHC": "the least friction is 0.137 (c = 0.4449,
        # launch 4.989 rad/s)"; "the least torque is 6.6 mN m, at c = 0.3398 (launch
        # 6.647 rad/s)". The resolution is half the last printed digit of the value.
        ("friction", 0.4449, 4.989, 0.137, 5e-4),
        ("torque", 0.3398, 6.647, 6.6e-3, 5e-5),
    ],
)
def test_the_readme_design_optima_are_optima(objective, c, launch, value, resolution):
    """At the README's design the objective is the README's value, to its printed
    digits, and no feasible design on the stencil c +- 2e-3, launch +- 0.01 rad/s around
    it (the precision the design's slow test holds the optimizer to) is better by more
    than that resolution. Evaluated directly (``evaluate_design``, 4001 samples of the
    orbit), not by the optimizer, so the check does not depend on its budget or start.

    The README's digits round the design: at c = 0.3398, 6.646 rad/s the torque design's
    active constraint (the smallest varphi_dot, >= 1 rad/s) is off by 1.4e-3 rad/s, what
    rounding c to 1e-4 moves it by; feasibility of the neighbours allows the same.
    """
    from butterfly_robot import Robot
    from butterfly_robot.planning.design import REPORT_POINTS, DesignConstraints, evaluate_design

    robot = Robot()
    cons = DesignConstraints()
    slack = 2e-3  # rad/s on the speed margin: the rounding of the printed design

    def at(cc: float, vv: float) -> tuple[float, bool]:
        m, orbit = evaluate_design(ReducedDynamics(robot.dynamics, SineVHC(cc)), vv, REPORT_POINTS)
        if orbit is None:
            return math.inf, False
        feasible = (
            m["pattern"] > 0
            and m["speed_min"] >= cons.speed_margin - slack
            and m["normal_force_min"] >= cons.normal_force_margin
            and m["torque"] <= cons.torque_limit
        )
        return m[objective], feasible

    best, feasible = at(c, launch)
    assert feasible
    assert best == pytest.approx(value, abs=resolution)
    for dc, dv in itertools.product((-2e-3, 0.0, 2e-3), (-1e-2, 0.0, 1e-2)):
        if dc == dv == 0.0:
            continue
        other, ok = at(c + dc, launch + dv)
        if ok:
            assert other >= best - resolution, (dc, dv, other, best)


# -- the simulate command's numbers ----------------------------------------------------------


def test_simulate_prints_the_reference_model_numbers(tmp_path, capsys):
    """`butterfly-robot simulate --duration 1 --json` (the thesis' feed-forward on the
    defaults): the revolutions, the torque peak, the VHC error and the normal force it
    prints are those of the reference model integrated on its own (DOP853, rtol 1e-12)
    and read at the run's stored sample times. The normal force is taken from Newton's
    law for the ball, ``F_n = (m a + m g_vec) . Pi n`` with ``a`` the 8th-order second
    difference of the reference's world position (tests/test_contact_forces.py).

    Tolerances: the package's run is integrated at rtol 1e-9 and the reference at 1e-12,
    so they differ by the package's error, about 1e-6 rad over 1 s (docs/performance.md:
    2e-6 rad over the 1.95 s period); 1e-5 relative on the torque and forces covers it.
    """
    from butterfly_robot.cli.main import main
    from butterfly_robot.simulation import SimulationResult

    out = tmp_path / "run"
    assert main(["simulate", "--duration", "1", "--json", "--out", str(out)]) == 0
    data = json.loads(capsys.readouterr().out)
    run = SimulationResult.load(out / "run.npz")
    t = run.t
    assert data["status"] == "completed" and data["t_end_s"] == 1.0 == t[-1]

    ref = load_reference()
    sol = solve_ivp(
        ref.rhs,
        (0.0, 1.0),
        ref.launch(4.3),
        method="DOP853",
        rtol=1e-12,
        atol=1e-12,
        dense_output=True,
    )
    xi = sol.sol(t).T
    varphi = np.array([ref.g(p) for p in xi[:, 1]])
    u = np.array([ref.feedforward(x) for x in xi])
    theta_vhc = varphi - ref.C_VHC * np.sin(2 * varphi)
    assert data["revolutions"] == pytest.approx((varphi[-1] - varphi[0]) / (2 * math.pi), abs=1e-6)
    assert data["torque_peak_Nm"] == pytest.approx(np.max(np.abs(u)), rel=1e-5)
    assert data["vhc_error_final_rad"] == pytest.approx(xi[-1, 0] - theta_vhc[-1], abs=1e-5)
    assert (
        data["vhc_error_exceeds_0p1_rad_at_s"] is None
        and np.max(np.abs(xi[:, 0] - theta_vhc)) < 0.1
    )
    assert data["lost_contact_at_s"] is None and data["energy_drift_rel"] is None  # u != 0

    # Newton's law on the reference trajectory.
    from test_contact_forces import D2, OFFSETS, butterfly_frames, rotate

    h = 1e-3
    inner = (t >= 4 * h) & (t <= 1.0 - 4 * h)
    ti = t[inner]
    pos = []
    for k in OFFSETS:
        x = sol.sol(ti + k * h).T
        rho = butterfly_frames(x[:, 1], ref.A, ref.B, ref.R)[0]
        pos.append(rotate(x[:, 0], rho))
    accel = np.tensordot(D2, np.stack(pos), axes=(0, 0)) / h**2
    x = sol.sol(ti).T
    n = rotate(x[:, 0], butterfly_frames(x[:, 1], ref.A, ref.B, ref.R)[2])
    fn = np.sum(ref.M_BALL * (accel + np.array([0.0, ref.GRAV])) * n, axis=1)
    # The smallest F_n over the run's samples (the first and last 4 ms are outside the
    # difference's reach; the package's samples there are compared as well).
    fn_pkg = np.asarray(run.normal_force)
    np.testing.assert_allclose(fn_pkg[inner], fn, rtol=1e-5, atol=1e-9)
    assert data["normal_force_min_N"] == pytest.approx(np.min(fn_pkg), rel=0)
    assert data["normal_force_min_N"] == pytest.approx(
        min(np.min(fn), np.min(fn_pkg[~inner])), rel=1e-5
    )
    assert data["rhs_evaluations"] > 0 and data["wall_time_s"] > 0
