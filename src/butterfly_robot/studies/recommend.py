"""The recommended motion for a robot: the robust design under its hardware margins.

:func:`recommend_motion` is ``butterfly-robot design-vhc --robust`` with its defaults,
as a function: the VHC family and the launch speed that keep every plant of a
mismatch set (nominal, the 16 corners of +-``mismatch`` in ball mass, ball radius,
ball inertia and frame inertia, and ``samples`` random plants) within the config's
``[hardware]`` table: friction need <= ``friction_coefficient - friction_margin``,
``|u| <= torque_fraction * torque_limit``, ``varphi_dot >= 1 rad/s`` on the orbit,
and of those the one whose planned orbit is nearest the orbits of the same ball 5 %
larger and smaller (objective ``hold``, :func:`~butterfly_robot.planning.design.design_vhc`;
docs/stabilization.md, "The ball radius").
Its controller keeps the torque within the same friction allowance on its model
(``[control] friction_limit``, :mod:`butterfly_robot.control.friction`), and its
observer trusts the model as the design does, within a few per cent
(``[loop] observer_sigma_acc`` =
:data:`~butterfly_robot.loop.SIGMA_ACC_RADIUS`) and estimates the
ball radius (``[loop] observer_radius_std`` =
:data:`~butterfly_robot.loop.RADIUS_STD`), unless the config sets its
own; with the package's default weights it weights I more (:data:`RECOMMENDED_Q`), and
its feedback on a ball too fast is bounded (:data:`RECOMMENDED_I_SATURATION`).
``reproduce`` runs it and then stabilizes, simulates and Monte-Carlos the result.

With ``candidates=True`` the design also lists a few other admissible motions of its
grid (:attr:`~butterfly_robot.planning.design.DesignResult.candidates`), each with the
same recipe (:meth:`RecommendedMotion.screen`): the design is then the cheap screen of
a stage that keeps, of those, the motion whose realistic Monte-Carlo holds best
(:func:`select_motion`, :mod:`butterfly_robot.studies.candidates`).
"""

from __future__ import annotations

from collections.abc import Callable
from concurrent.futures import Executor
from dataclasses import dataclass, replace
from typing import Any

from butterfly_robot.config import ControlSettings, LaunchState, RobotConfig
from butterfly_robot.planning.design import DesignConstraints, DesignResult, design_vhc
from butterfly_robot.planning.robust import MismatchSet
from butterfly_robot.planning.vhc import VHC
from butterfly_robot.studies.candidates import HoldSelection, MotionCandidate, select_by_hold
from butterfly_robot.studies.robustness import RobustnessSpec, run_paired

__all__ = [
    "RECOMMENDED_I_SATURATION",
    "RECOMMENDED_Q",
    "RECOMMEND_DEFAULTS",
    "MotionCandidate",
    "RecommendedMotion",
    "motion_config",
    "recommend_motion",
    "select_motion",
]

#: Seconds of the few ticks that build a candidate's loop library before the pool forks.
WARM_UP_S = 0.05

#: The defaults of ``design-vhc --robust`` that :func:`recommend_motion` shares.
RECOMMEND_DEFAULTS: dict[str, Any] = {
    "family": "sine",
    "objective": "hold",
    "mismatch": 0.05,
    "samples": 4,
    "launch_error": 0.0,
    "torque_fraction": 0.5,
    "max_evaluations": 300,
}


#: Riccati weights of ``(y, y_dot, I)`` of the recommended motion's controller, when the
#: config keeps the package's (``[control] q = [10, 1, 1]``, ``r = 1``). With the
#: observer's radius state the target is an orbit the plant can follow, and a heavier
#: weight on I holds more runs: on the default robot's least-friction design 579 of 600
#: with q_I = 1, 591 with 5 and with 10, 581 with 30 (``python
#: examples/radius_estimation.py --q-i Q --motions recommended_defaults.toml``;
#: docs/stabilization.md, "The ball radius").
RECOMMENDED_Q = (10.0, 1.0, 5.0)
#: ``[control] i_saturation`` of the recommended motion: the feedback on a ball too fast
#: is bounded at 8 % of the orbit's largest varphi_dot^2 (5.8 rad^2/s^2 on the default
#: robot, where a launch 10 % fast starts at I = 15). Over 1200 of the README's realistic
#: runs it takes the slips and roll-backs from 1 to 0 on the default robot, 2 to 0 on
#: the second, and 18 to 0 on examples/mid_ball_hold.toml (1164 to 1178 held)
#: (``python examples/radius_estimation.py --q-i 5 --sigma-acc 0.005 --seeds 0 1 2 3 4 5
#: --i-saturation 0`` against ``0.08``; docs/stabilization.md, "A ball launched too
#: fast").
RECOMMENDED_I_SATURATION = 0.08


@dataclass(frozen=True)
class RecommendedMotion:
    """The design and, if it found one, the config that runs it.

    Attributes
    ----------
    design : DesignResult
        The robust design (its metrics are those of the worst plant).
    config : RobotConfig or None
        The recommended motion: :func:`motion_config` of the design's optimum, or of the
        candidate the hold stage kept (``selection``); ``None`` when no design keeps
        the margins (``design.message`` names the violated ones).
    selection : HoldSelection or None
        The candidate stage (:func:`select_motion`),
        if it ran: every candidate with its Monte-Carlo and why it was kept or dropped.
    """

    design: DesignResult
    config: RobotConfig | None
    selection: HoldSelection | None = None

    @property
    def found(self) -> bool:
        return self.config is not None

    def screen(self) -> tuple[MotionCandidate, ...]:
        """The screen's motions in its order: the design's optimum, then its
        :attr:`~butterfly_robot.planning.design.DesignResult.candidates` (ascending
        objective); empty when nothing was found."""
        base, d = self.config, self.design
        if base is None or d.vhc is None:
            return ()
        first = MotionCandidate(
            f"{d.objective} optimum", _with_motion(base, d.vhc, d.launch_speed), d.value, d.metrics
        )
        return (
            first,
            *(
                MotionCandidate(
                    c.source, _with_motion(base, c.vhc, c.launch_speed), c.value, c.metrics
                )
                for c in d.candidates
            ),
        )


def _with_motion(config: RobotConfig, vhc: VHC, launch_speed: float) -> RobotConfig:
    return replace(config, vhc=vhc, launch=LaunchState(0.0, float(launch_speed)))


def motion_config(config: RobotConfig, vhc: VHC, launch_speed: float) -> RobotConfig:
    """``config`` running the motion ``vhc`` launched at ``varphi = 0`` with
    ``launch_speed`` (rad/s), with the recommended motion's settings unless the config
    has its own: ``control.q = RECOMMENDED_Q`` (when ``q`` and ``r`` are the package's
    defaults), ``control.friction_limit = friction_coefficient - friction_margin``,
    ``control.i_saturation = RECOMMENDED_I_SATURATION``,
    ``loop.observer_sigma_acc = SIGMA_ACC_RADIUS`` and
    ``loop.observer_radius_std = RADIUS_STD``."""
    hw = config.hardware
    control = config.control
    if control.friction_limit is None:
        # The controller never asks its model for more friction than the design
        # allowed the orbit: the launch errors are what would (all the slips of the
        # README's study happen in the first 0.3 s of the fastest launches).
        control = replace(control, friction_limit=hw.friction_coefficient - hw.friction_margin)
    default = ControlSettings()
    if (tuple(control.q), control.r) == (tuple(default.q), default.r):
        control = replace(control, q=RECOMMENDED_Q)
    if control.i_saturation is None:
        # A launch too fast is slowed within the torque the design leaves, not by a
        # jerk that throws the ball (docs/stabilization.md, "A ball launched too
        # fast").
        control = replace(control, i_saturation=RECOMMENDED_I_SATURATION)
    from butterfly_robot.loop import RADIUS_STD, SIGMA_ACC_RADIUS

    # The design assumes the model within +-5 % (a calibrated one), and the observer
    # estimates the ball radius, the error the disturbance torque cannot absorb: it
    # may trust the rest of the model that much (docs/decisions.md, the observer).
    # The controller holds the estimated ball's orbit nearest the planned one.
    loop = {
        "observer_sigma_acc": SIGMA_ACC_RADIUS,
        "observer_radius_std": RADIUS_STD,
        **config.loop,
    }
    return _with_motion(replace(config, control=control, loop=loop), vhc, launch_speed)


def recommend_motion(
    config: RobotConfig,
    *,
    family: str = RECOMMEND_DEFAULTS["family"],
    objective: str = RECOMMEND_DEFAULTS["objective"],
    mismatch: float = RECOMMEND_DEFAULTS["mismatch"],
    samples: int = RECOMMEND_DEFAULTS["samples"],
    launch_error: float = RECOMMEND_DEFAULTS["launch_error"],
    torque_fraction: float = RECOMMEND_DEFAULTS["torque_fraction"],
    max_evaluations: int = RECOMMEND_DEFAULTS["max_evaluations"],
    starts: list[Any] | None = None,
    progress: Callable[[int], None] | None = None,
    parallel: bool = False,
    executor: Executor | None = None,
    candidates: bool = False,
) -> RecommendedMotion:
    """Design the motion the package recommends for ``config``'s robot (module doc).

    Parameters
    ----------
    mismatch : float
        Relative error of each of the four parameters in the mismatch set (0.05: +-5 %).
    torque_fraction : float
        ``|u|`` on every plant's orbit at most this fraction of
        ``config.hardware.torque_limit``: the rest is left to the feedback.
    max_evaluations : int
        COBYLA iterations per start; a design that stops on it is ``converged=False``.
    starts : list of ndarray, optional
        Start points of the family's coefficients (default: ``design_vhc``'s scan).
    parallel, executor
        Run the COBYLA starts as parallel tasks (``design_vhc``); the same result.
    candidates : bool
        Also list the design's other admissible motions (``design_vhc(...,
        candidates=True)``; :meth:`RecommendedMotion.screen`): the candidates of the
        hold stage (:func:`select_motion`).
    """
    if not 0.0 < torque_fraction <= 1.0:
        raise ValueError(f"`torque_fraction` must be in (0, 1], got {torque_fraction!r}")
    from butterfly_robot.model.robot import Robot

    hw = config.hardware
    robust = MismatchSet(
        mismatch, mismatch, mismatch, mismatch, samples=samples, launch_error=launch_error
    )
    cons = DesignConstraints(
        mu_max=hw.friction_coefficient - hw.friction_margin,
        torque_limit=hw.torque_limit * torque_fraction,
    )
    res = design_vhc(
        Robot(config.params).dynamics,
        family,
        objective,
        cons,
        max_evaluations=max_evaluations,
        starts=starts,
        robust=robust,
        progress=progress,
        parallel=parallel,
        executor=executor,
        candidates=candidates,
    )
    found = None
    if res.success and res.vhc is not None:
        found = motion_config(config, res.vhc, res.launch_speed)
    return RecommendedMotion(res, found)


def _warm_up(config: RobotConfig, spec: RobustnessSpec) -> None:
    """Design ``config``'s stabilizer for the loop of ``spec`` and build its loop
    library here, so that the pool's workers, forked from this process, find both."""
    from butterfly_robot.control import stabilizer_from_config
    from butterfly_robot.loop import loop_options
    from butterfly_robot.planning.reduced import on_constraint
    from butterfly_robot.simulation.closed_loop import simulate_closed_loop

    if spec.loop == "continuous":
        return
    opts = loop_options(
        config.loop, realistic=spec.loop == "realistic", duration=WARM_UP_S, mu=spec.mu
    )
    stab = stabilizer_from_config(config, control_rate=opts.control_rate)
    x0 = on_constraint(stab.reduced, config.launch.varphi, config.launch.varphi_dot)
    simulate_closed_loop(stab.robot, stab.controller, x0, opts)


def select_motion(
    rec: RecommendedMotion,
    spec: RobustnessSpec,
    *,
    executor: Executor | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> RecommendedMotion:
    """The hold stage (:mod:`butterfly_robot.studies.candidates`): the Monte-Carlo
    ``spec`` of every motion of ``rec.screen()`` with the same draws, and ``rec`` with
    ``config`` the kept one's and ``selection`` the record.

    Parameters
    ----------
    rec : RecommendedMotion
        A design with its candidates (``recommend_motion(..., candidates=True)``); one
        that found nothing is returned as it is.
    spec : RobustnessSpec
        The Monte-Carlo of each candidate (e.g. the study ``reproduce`` runs of the
        recommended motion with
        :data:`~butterfly_robot.studies.candidates.CANDIDATE_RUNS` runs: its runs are then that
        study's first ones, ``run_robustness(..., prior=...)``).
    executor : concurrent.futures.Executor, optional
        Where the runs go (a Dask cluster through
        :func:`butterfly_robot.cluster.study_executor`); default a local process pool,
        for which each candidate's controller and loop library are built here first.
    progress : callable, optional
        ``progress(done, total)`` over the runs of every candidate.
    """
    screen = rec.screen()
    if not screen:
        return rec
    configs = [c.config for c in screen]
    if executor is None:
        for cfg in configs:
            _warm_up(cfg, spec)
    studies = run_paired(configs, spec, executor=executor, progress=progress)
    selection = select_by_hold(screen, studies)
    return replace(rec, config=selection.kept.config, selection=selection)
