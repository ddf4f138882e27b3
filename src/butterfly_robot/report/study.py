"""The whole study of one configuration, computed once and kept as data.

Steps (each reported to ``progress``): geometry of three shapes for a small and a
large ball; the ``phi = varphi`` assumption; dynamics validation (circle vs general
model, energy with the exact and with the thesis' Coriolis matrix); VHC feasibility
and the admissible ``c``; the nominal orbit and phase portrait; the open-loop
feed-forward run; the stabilized runs (ideal and realistic); a robustness sample.
Then the motion the package recommends for this robot (``studies.recommend``: the
robust design under the config's ``[hardware]`` margins, the screen; then the hold
stage, ``studies.candidates``: of the screen's few admissible motions, the one whose
realistic Monte-Carlo of ``candidate_runs`` runs has the lowest ``k99``), stabilized
for the held torque, run for 600 s in the realistic loop and in a 200-run realistic
Monte-Carlo (|y0| <= 0.05 rad, +-10 % launch speed, +-5 % mismatch), whose first runs
are the kept candidate's (the same draws).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from concurrent.futures import Executor
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.integrate import solve_ivp

from butterfly_robot._background import Background
from butterfly_robot._checks import integer
from butterfly_robot._interrupt import check as check_interrupt
from butterfly_robot.config import RobotConfig
from butterfly_robot.control import Stabilizer, stabilizer_from_config
from butterfly_robot.loop import loop_options
from butterfly_robot.model import (
    Butterfly,
    Circle,
    CircleModel,
    Ellipse,
    Geometry,
    Robot,
    RobotParameters,
)
from butterfly_robot.model.dynamics import thesis_coriolis_rhs
from butterfly_robot.planning import (
    FeasibilityReport,
    NominalOrbit,
    PhasePortrait,
    SineInterval,
    analyze,
    nominal_orbit,
    phase_portrait,
    plan,
    sine_admissible_interval,
)
from butterfly_robot.planning.vhc import SineVHC
from butterfly_robot.simulation import (
    FeedForward,
    SimulationOptions,
    SimulationResult,
    ZeroTorque,
    on_constraint,
    simulate,
)
from butterfly_robot.simulation.closed_loop import simulate_closed_loop
from butterfly_robot.simulation.verdict import judge, with_verdict
from butterfly_robot.studies.candidates import CANDIDATE_RUNS
from butterfly_robot.studies.recommend import (
    RecommendedMotion,
    recommend_motion,
    select_motion,
)
from butterfly_robot.studies.robustness import RobustnessResult, RobustnessSpec, run_robustness

__all__ = ["STEPS", "Study", "run_study"]

FloatArray = NDArray[np.float64]

#: Names of the steps, in order (for progress).
STEPS = (
    "geometry",
    "assumption",
    "validation",
    "feasibility",
    "orbit",
    "open_loop",
    "stabilized",
    "realistic",
    "robustness",
    "recommended_design",
    "recommended_candidates",
    "recommended_runs",
)
#: The recommended motion's realistic run and Monte-Carlo (full mode, quick mode).
RECOMMENDED_RUN_S = (600.0, 5.0)
RECOMMENDED_RUNS = (200, 4)
#: Most runs ``reproduce --runs`` takes for the recommended motion's Monte-Carlo, and
#: ``--candidate-runs`` for each candidate's.
RECOMMENDED_RUNS_MAX = 10_000
RECOMMENDED_RUN_DURATION_S = (20.0, 2.0)
#: The Monte-Carlo spread of the recommended motion (as the hold-the-orbit issue asks).
RECOMMENDED_THETA_ERROR = 0.05
RECOMMENDED_SPEED_ERROR = 0.1
#: Design budget in quick mode: COBYLA iterations per start, from one start of the sine
#: family (the design is then reported not converged).
QUICK_DESIGN_EVALUATIONS = 10
QUICK_DESIGN_START = 0.3

#: Duration (s) of the few ticks that build a realistic loop's library before a fork.
WARM_UP_S = 0.05

#: Ball radii (m) of the "small" and "large" ball of the geometry study (thesis Fig. 3.9-3.17).
SMALL_BALL_R = 2e-3
LARGE_BALL_R = 25e-3


@dataclass(frozen=True)
class ShapeCurves:
    """One frame shape with two ball sizes: contour and ball-centre paths, g(phi)."""

    name: str
    phi: FloatArray
    contour: FloatArray
    centre_small: FloatArray
    centre_large: FloatArray
    g_small: FloatArray
    g_large: FloatArray


@dataclass(frozen=True)
class Study:
    """Everything the report shows (see the module doc)."""

    config: RobotConfig
    quick: bool
    geometry_summary: dict[str, Any]
    shapes: tuple[ShapeCurves, ...]
    assumption_varphi: FloatArray
    assumption_angle: FloatArray
    assumption_position: FloatArray
    circle_general: SimulationResult
    circle_closed_form_states: FloatArray
    energy_t: FloatArray
    energy_exact: FloatArray
    energy_thesis: FloatArray
    interval: SineInterval | None
    feasibility: FeasibilityReport
    alpha_curve: dict[str, FloatArray]
    orbit: NominalOrbit | None
    portrait: PhasePortrait | None
    open_loop: SimulationResult | None
    stabilizer: Stabilizer | None
    stabilized: SimulationResult | None
    realistic: SimulationResult | None
    robustness: RobustnessResult | None
    timings: dict[str, float] = field(default_factory=dict)
    #: The motion the package recommends for this robot (``studies.recommend``), its
    #: held-torque stabilizer, its long realistic run and its Monte-Carlo.
    recommended: RecommendedMotion | None = None
    recommended_orbit: NominalOrbit | None = None
    recommended_stabilizer: Stabilizer | None = None
    recommended_realistic: SimulationResult | None = None
    recommended_robustness: RobustnessResult | None = None
    #: The recommended motion's feasibility report (its equilibria, for the figures).
    recommended_feasibility: FeasibilityReport | None = None


def _shape_curves(shape: Any, phi: FloatArray) -> ShapeCurves:
    small = Geometry(shape, SMALL_BALL_R, validate=False)
    large = Geometry(shape, LARGE_BALL_R, validate=False)
    return ShapeCurves(
        shape.name,
        phi,
        small.contour(phi),
        small.ball_centre(phi),
        large.ball_centre(phi),
        small.g(phi),
        large.g(phi),
    )


def _circle_validation(
    params: RobotParameters, duration: float
) -> tuple[SimulationResult, FloatArray]:
    """Thesis Fig. 2.7/2.8: from (0, pi/2, 0, 0), general model vs the circle closed form."""
    circle_params = RobotParameters(
        ball=params.ball,
        frame_inertia=params.frame_inertia,
        shape=Circle(0.1),
        gravity=params.gravity,
    )
    robot = Robot(circle_params)
    x0 = np.array([0.0, math.pi / 2, 0.0, 0.0])
    opts = SimulationOptions(
        duration=duration, rtol=1e-11, atol=1e-11, check_contact=False, sample_dt=0.005
    )
    general = simulate(robot, ZeroTorque(), x0, opts)
    closed = CircleModel(circle_params)
    minv = np.linalg.inv(closed.mass_matrix(x0))

    def rhs(t: float, x: FloatArray) -> FloatArray:
        return np.concatenate([x[2:], -minv @ closed.gravity_vector(x)])

    sol = solve_ivp(
        rhs, (0, duration), x0, method="DOP853", rtol=1e-11, atol=1e-11, t_eval=general.t
    )
    return general, sol.y.T


def _energy_comparison(robot: Robot, duration: float) -> tuple[FloatArray, FloatArray, FloatArray]:
    d = robot.dynamics
    xi0 = d.to_internal(np.array([0.0, 0.3, 0.0, 2.0]))
    t_eval = np.linspace(0, duration, 401)
    from butterfly_robot.compiled import first_output_function

    out = []
    for fn in (d.f_xi_dot, thesis_coriolis_rhs(d)):
        f = first_output_function(fn)  # the virtual machine's numbers, compiled
        sol = solve_ivp(
            lambda t, y, f=f: f(y, 0.0),
            (0, duration),
            xi0,
            method="DOP853",
            rtol=1e-12,
            atol=1e-12,
            t_eval=t_eval,
        )
        e = d.energy(d.to_public(sol.y.T))
        out.append((e - e[0]) / abs(e[0]))
    return t_eval, out[0], out[1]


def _long_run_beside(
    stab: Stabilizer,
    x0: FloatArray,
    opts: Any,
    many: Callable[[], RobustnessResult],
    between: Callable[[], None] | None = None,
    *,
    fork: bool = True,
) -> tuple[SimulationResult, RobustnessResult]:
    """The realistic run ``opts`` of ``stab`` from ``x0`` in a forked child
    (:class:`~butterfly_robot._background.Background`) while ``many()``, a Monte-Carlo
    on the pool's workers, runs here; ``between()`` is called between the two starts
    (the study's step). The results are those of one after the other (``fork=False``:
    the Monte-Carlo, then the run, both here)."""
    if fork:
        # The loop's library is built here first (a run of a few ticks), so that the
        # child and the pool's workers, all forked from this process, find it.
        simulate_closed_loop(stab.robot, stab.controller, x0, replace(opts, duration=WARM_UP_S))
    with Background(
        lambda: simulate_closed_loop(stab.robot, stab.controller, x0, opts), enabled=fork
    ) as run:
        if between is not None:
            between()
        study = many()
        return run.result(), study


def run_study(
    config: RobotConfig,
    *,
    quick: bool = False,
    progress: Callable[[str, int, int], None] | None = None,
    executor: Executor | None = None,
    on_configured: Callable[[Study], None] | None = None,
    runs: int | None = None,
    candidate_runs: int | None = None,
) -> Study:
    """Run every step of the study for ``config``; ``quick`` shortens the runs.

    ``runs`` is the number of runs of the recommended motion's Monte-Carlo (default
    :data:`RECOMMENDED_RUNS`, 200 or 4 with ``quick``). ``candidate_runs`` is that of
    each candidate of the hold stage (default
    :data:`~butterfly_robot.studies.candidates.CANDIDATE_RUNS`, 50 or 2 with ``quick``;
    0: no stage, the screen's optimum is recommended).

    ``executor`` runs the Monte-Carlos and the design's COBYLA starts (default: a local
    process pool; see
    :func:`butterfly_robot.cluster.study_executor`); the result does not depend on it.
    ``on_configured(study)`` is called once the configured motion's part is done, with
    the study so far (the recommended motion's fields ``None``): ``reproduce`` draws
    its figures from it while the recommended motion is designed and run. The long
    realistic runs go beside their Monte-Carlos, and the recommended motion's design
    beside the configured motion's steps, in forked child processes where the system
    has ``fork`` and the runs go to the local pool (the same results; with an
    ``executor``, a Dask client's threads run in this process, so nothing is forked).
    The step ``recommended_design`` then times the wait for the design.
    """
    fork = executor is None
    timings: dict[str, float] = {}
    current: list[tuple[str, float]] = []

    def step(name: str | None) -> None:
        check_interrupt()
        now = time.perf_counter()
        if current:
            prev, started = current.pop()
            timings[prev] = now - started
        if name is not None:
            current.append((name, now))
            if progress is not None:
                progress(name, STEPS.index(name) + 1, len(STEPS))

    stage = integer(
        "candidate_runs",
        CANDIDATE_RUNS[1 if quick else 0] if candidate_runs is None else candidate_runs,
        lo=0,
        hi=RECOMMENDED_RUNS_MAX,
        label="`candidate_runs` (--candidate-runs)",
    )

    def design() -> RecommendedMotion:
        if quick:
            return recommend_motion(
                config,
                samples=0,
                max_evaluations=QUICK_DESIGN_EVALUATIONS,
                starts=[np.array([QUICK_DESIGN_START])],
                candidates=stage > 0,
            )
        # Forked beside the configured steps, the design runs serially: its pool's
        # workers would rebuild the design problem and its plants, which on the default
        # robot takes 13.3 s of CPU against 6.6 s serially, for 7.5 s of wall time
        # against 6.6 even on an idle machine (the same design).
        return recommend_motion(config, parallel=not fork, executor=executor, candidates=stage > 0)

    # The recommended motion's design needs nothing of the configured motion's steps,
    # which leave a core idle: it starts now, beside them, in a forked child
    # (collected at the step "recommended_design").
    if runs is not None:
        runs = integer("runs", runs, lo=1, hi=RECOMMENDED_RUNS_MAX, label="`runs` (--runs)")
    with Background(design, enabled=fork) as designing:
        return _run_study(
            config,
            quick,
            step,
            timings,
            executor,
            on_configured,
            designing,
            runs,
            stage,
        )


def _run_study(
    config: RobotConfig,
    quick: bool,
    step: Callable[[str | None], None],
    timings: dict[str, float],
    executor: Executor | None,
    on_configured: Callable[[Study], None] | None,
    designing: Background[RecommendedMotion],
    runs: int | None = None,
    candidate_runs: int = 0,
) -> Study:
    fork = executor is None
    params = config.params
    step("geometry")
    robot = Robot(params)
    phi = np.linspace(0, 2 * np.pi, 721)
    shapes = tuple(
        _shape_curves(s, phi) for s in (Circle(0.1), Ellipse(0.12, 0.08), Butterfly(0.1095, 0.0405))
    )
    step("assumption")
    cmp = robot.geometry.compare_with_assumption(1024)
    step("validation")
    circle_general, circle_closed = _circle_validation(params, 2.0 if quick else 4.0)
    e_t, e_exact, e_thesis = _energy_comparison(robot, 5.0 if quick else 20.0)
    step("feasibility")
    from butterfly_robot.planning import ReducedDynamics

    reduced = ReducedDynamics(robot.dynamics, config.vhc)
    interval = (
        sine_admissible_interval(robot.dynamics, (0.0, 0.6), points=13 if quick else 61)
        if isinstance(config.vhc, SineVHC)
        else None
    )
    report = analyze(reduced, config.launch.varphi, config.launch.varphi_dot)
    grid = np.linspace(config.launch.varphi, config.launch.varphi + 2 * reduced.period, 721)
    alpha_curve = {"varphi": grid, **reduced.coefficients(grid)}
    orbit = portrait = open_loop = stabilized = realistic = None
    stab: Stabilizer | None = None
    robust: RobustnessResult | None = None
    rolls = report.alpha_positive and report.rolls_one_way
    step("orbit")
    if rolls:
        orbit = nominal_orbit(reduced, config.launch.varphi, config.launch.varphi_dot)
        portrait = phase_portrait(
            reduced, config.launch.varphi, config.launch.varphi_dot, report.min_launch_speed
        )
    step("open_loop")
    x0 = on_constraint(reduced, config.launch.varphi, config.launch.varphi_dot)
    if rolls:
        open_loop = simulate(
            robot,
            FeedForward(reduced),
            x0,
            SimulationOptions(duration=8.0 if quick else 20.0, sample_dt=0.005),
            reduced=reduced,
        )
    step("stabilized")
    if rolls:
        stab = stabilizer_from_config(config)
        xs = x0.copy()
        xs[0] += 0.05
        xs[3] *= 1.02
        stabilized = simulate(
            robot,
            stab.controller,
            xs,
            SimulationOptions(
                duration=8.0 if quick else 30.0, sample_dt=0.005, rtol=1e-10, atol=1e-10
            ),
            reduced=reduced,
        )
    step("realistic")
    opts = loop_options(
        config.loop, realistic=True, duration=3.0 if quick else 60.0, mu=0.6, sample_dt=0.005
    )
    if stab is not None:
        # The gains of the loop that runs: the torque held at the control rate.
        held = stabilizer_from_config(config, control_rate=opts.control_rate)
        spec = RobustnessSpec(runs=4 if quick else 40, seed=0, duration=2.0 if quick else 20.0)
        realistic, robust = _long_run_beside(
            held,
            x0,
            opts,
            lambda: run_robustness(config, spec, executor=executor),
            lambda: step("robustness"),
            fork=fork,
        )
    else:
        step("robustness")
    # Every run carries its verdict (held, rolled_back, ...) into the summary and files.
    launch = (config.launch.varphi, config.launch.varphi_dot)

    def judged(run: Any, limit: float | None = None) -> Any:
        if run is None:
            return None
        return with_verdict(run, judge(run, reduced, launch, config.hold, torque_limit=limit))

    configured = Study(
        config=config,
        quick=quick,
        geometry_summary=robot.geometry.summary().to_dict(),
        shapes=shapes,
        assumption_varphi=cmp.varphi,
        assumption_angle=cmp.angle_difference,
        assumption_position=cmp.position_difference,
        circle_general=circle_general,
        circle_closed_form_states=circle_closed,
        energy_t=e_t,
        energy_exact=e_exact,
        energy_thesis=e_thesis,
        interval=interval,
        feasibility=report,
        alpha_curve=alpha_curve,
        orbit=orbit,
        portrait=portrait,
        open_loop=judged(open_loop),
        stabilizer=stab,
        stabilized=judged(stabilized),
        realistic=judged(realistic, opts.torque_limit),
        robustness=robust,
    )
    if on_configured is not None:
        on_configured(configured)
    mode = 1 if quick else 0
    step("recommended_design")
    rec = designing.result()
    rec_stab = rec_realistic = rec_orbit = None
    rec_robust = rec_feasibility = None
    step("recommended_candidates")
    if rec.config is not None:
        # The standard study of the recommended motion; the candidates' is its first runs.
        rec_spec = RobustnessSpec(
            runs=RECOMMENDED_RUNS[mode] if runs is None else runs,
            seed=0,
            duration=RECOMMENDED_RUN_DURATION_S[mode],
            theta_error=RECOMMENDED_THETA_ERROR,
            speed_error=RECOMMENDED_SPEED_ERROR,
            mu=rec.config.hardware.friction_coefficient,
        )
        if candidate_runs > 0:
            rec = select_motion(rec, replace(rec_spec, runs=candidate_runs), executor=executor)
        rec_plan = plan(rec.config)
        rec_orbit, rec_feasibility = rec_plan.orbit, rec_plan.report
    step("recommended_runs")
    if rec.config is not None:
        rc = rec.config
        rec_opts = loop_options(
            rc.loop,
            realistic=True,
            duration=RECOMMENDED_RUN_S[mode],
            mu=rc.hardware.friction_coefficient,
            sample_dt=0.02,
        )
        rec_stab = stabilizer_from_config(rc, control_rate=rec_opts.control_rate)
        x0r = on_constraint(rec_stab.reduced, rc.launch.varphi, rc.launch.varphi_dot)
        # The kept candidate's runs are this study's first ones (the same draws).
        prior = rec.selection.kept_study() if rec.selection is not None else None
        if prior is not None and prior.spec.runs > rec_spec.runs:
            prior = None
        rec_realistic, rec_robust = _long_run_beside(
            rec_stab,
            x0r,
            rec_opts,
            lambda: run_robustness(rc, rec_spec, executor=executor, prior=prior),
            fork=fork,
        )
        rec_realistic = with_verdict(
            rec_realistic,
            judge(
                rec_realistic,
                rec_stab.reduced,
                (rc.launch.varphi, rc.launch.varphi_dot),
                rc.hold,
                torque_limit=rec_opts.torque_limit,
            ),
        )
    step(None)
    return replace(
        configured,
        timings=timings,
        recommended=rec,
        recommended_orbit=rec_orbit,
        recommended_stabilizer=rec_stab,
        recommended_realistic=rec_realistic,
        recommended_robustness=rec_robust,
        recommended_feasibility=rec_feasibility,
    )
