"""Monte-Carlo robustness of the stabilized orbit.

Each run draws, from its own seed (``numpy.random.SeedSequence(seed).spawn(runs)``: one
child per run, so a run's draws and its loop's noise do not depend on how many workers
there are, nor on the order runs finish in): an initial error
``theta - Theta(varphi0)`` uniform in ``+-theta_error`` (rad), a relative error of
``varphi_dot0`` uniform in ``+-speed_error``, and a relative plant mismatch of ball mass,
frame inertia and ball radius, each uniform in ``+-mismatch``. Each run lasts ``duration``
in one of three loops (``loop``):

* ``"realistic"``: the realistic loop of :mod:`butterfly_robot.simulation.closed_loop`
  (camera, observer, encoder, friction, torque limit, 1 kHz control);
* ``"sampled"``: the same sampled loop with only the mismatch (and the ``[loop]`` table);
* ``"continuous"``: the ideal continuous-time loop in the native simulator
  (``simulate(..., compiled=True)``), on the nominal plant (``mismatch`` must be 0:
  every plant would be a separately compiled model). This is the fast one (batch
  studies of initial errors: about 100 runs of 20 s per second and core).

A run succeeds if its verdict is ``held`` (:mod:`butterfly_robot.simulation.verdict`):
it completes without losing contact or slipping, the ball rolls one way throughout,
the torque does not sit on its limit, and over the last period the transverse error
is within the config's ``[hold]`` tolerances. ``verdicts()`` counts the runs per verdict.

Runs go through :func:`butterfly_robot.cluster.run_tasks`: a process pool on the local
cores by default, or any :class:`concurrent.futures.Executor` (a Dask cluster through
:func:`butterfly_robot.cluster.study_executor`); the work items are plain strings,
dictionaries and floats, so they pickle anywhere. A run whose worker died is submitted
again; one lost every time is in :attr:`RobustnessResult.lost` and counts as not held.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from concurrent.futures import Executor
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from butterfly_robot.cluster import LostTask, run_tasks
from butterfly_robot.simulation.hold import HoldFactor, hold_factor, run_ratios

__all__ = [
    "LOOPS",
    "RobustnessResult",
    "RobustnessRun",
    "RobustnessSpec",
    "run_robustness",
    "run_seeds",
]

FloatArray = NDArray[np.float64]

#: The loops a study can run (see the module doc).
LOOPS = ("realistic", "sampled", "continuous")


@dataclass(frozen=True)
class RobustnessSpec:
    """What the study draws (see the module doc). ``loop`` is a ``[loop]`` table."""

    runs: int = 200
    seed: int = 0
    duration: float = 20.0
    theta_error: float = 0.02
    speed_error: float = 0.02
    mismatch: float = 0.05
    mu: float | None = 0.6
    loop: str = "realistic"

    def __post_init__(self) -> None:
        if self.loop not in LOOPS:
            raise ValueError(f"`loop` must be one of {LOOPS}, got {self.loop!r}")
        if self.loop == "continuous" and self.mismatch != 0:
            raise ValueError(
                "`mismatch` must be 0 with loop='continuous' (the native simulator compiles "
                "one plant); use loop='sampled' or 'realistic' to study model mismatch"
            )
        if not isinstance(self.runs, int) or self.runs < 1:
            raise ValueError(f"`runs` must be an integer >= 1, got {self.runs!r}")
        for key in ("duration",):
            if not getattr(self, key) > 0:
                raise ValueError(f"`{key}` must be > 0, got {getattr(self, key)!r}")
        for key in ("theta_error", "speed_error", "mismatch"):
            v = getattr(self, key)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"`{key}` must be a finite number >= 0, got {v!r}")


@dataclass(frozen=True)
class RobustnessRun:
    """One run: what was drawn and how it ended."""

    index: int
    theta_error: float
    speed_error: float
    mismatch: tuple[float, float, float]
    status: str
    rolled_one_way: bool
    t_end: float
    transverse_error_final: tuple[float, float, float]
    mu_required: float
    verdict: str
    #: Largest ``(|y|, |y_dot|, |I|)`` over the judged window (the verdict's basis).
    last_period_max: tuple[float, float, float] | None = None
    #: The ``[hold]`` tolerances those maxima were judged against, same units.
    hold_limits: tuple[float, float, float] | None = None

    @property
    def success(self) -> bool:
        """The run held the orbit (:mod:`butterfly_robot.simulation.verdict`)."""
        return self.verdict == "held"

    def hold_ratios(self) -> tuple[float, float, float]:
        """Last-period maxima over their tolerances; ``inf`` for a run off the orbit
        (:func:`butterfly_robot.simulation.hold.run_ratios`)."""
        if self.hold_limits is None:
            return (math.inf, math.inf, math.inf)
        return run_ratios(self.verdict, self.last_period_max, self.hold_limits)


@dataclass(frozen=True)
class RobustnessResult:
    """All runs and their statistics.

    ``runs`` holds the runs that came back; ``lost`` the runs whose worker died every
    time they were submitted (:mod:`butterfly_robot.cluster`). A lost run counts as not
    held: the success rate is over ``spec.runs``.
    """

    spec: RobustnessSpec
    runs: tuple[RobustnessRun, ...]
    lost: tuple[LostTask, ...] = ()

    @property
    def success_rate(self) -> float:
        return sum(r.success for r in self.runs) / (len(self.runs) + len(self.lost))

    def final_error_percentiles(self, q: tuple[float, ...] = (50, 90, 99)) -> dict[str, Any]:
        """Percentiles of ``|y|``, ``|y_dot|``, ``|I|`` at the end of the completed runs."""
        ok = np.array(
            [np.abs(r.transverse_error_final) for r in self.runs if r.status == "completed"]
        )
        if ok.size == 0:
            return {}
        return {
            f"p{int(p)}": dict(
                zip(
                    ("y_rad", "y_dot_rad_s", "I_rad2_s2"),
                    np.percentile(ok, p, axis=0).tolist(),
                    strict=True,
                )
            )
            for p in q
        }

    def verdicts(self) -> dict[str, int]:
        """Runs per verdict (the order of :data:`butterfly_robot.simulation.verdict.VERDICTS`)."""
        from butterfly_robot.simulation.verdict import VERDICTS

        counts = {v: sum(r.verdict == v for r in self.runs) for v in VERDICTS}
        out = {v: n for v, n in counts.items() if n}
        if self.lost:
            out["lost"] = len(self.lost)
        return out

    def hold_factor(self) -> HoldFactor:
        """``k99``, ``k50`` and their parts (:mod:`butterfly_robot.simulation.hold`);
        lost runs count as never within the tolerances."""
        never = [(math.inf, math.inf, math.inf)] * len(self.lost)
        return hold_factor([r.hold_ratios() for r in self.runs] + never)

    def failures(self) -> dict[str, int]:
        """Runs that did not hold the orbit, by verdict."""
        return {v: n for v, n in self.verdicts().items() if v != "held"}

    def summary(self) -> dict[str, Any]:
        return {
            "runs": len(self.runs) + len(self.lost),
            "success_rate": self.success_rate,
            "lost": [asdict(t) for t in self.lost],
            "verdicts": self.verdicts(),
            "failures": self.failures(),
            "hold_factor": self.hold_factor().to_dict(),
            "final_transverse_error_percentiles": self.final_error_percentiles(),
            "mu_required_p99": float(np.percentile([r.mu_required for r in self.runs], 99)),
            "spec": asdict(self.spec),
        }


def _stabilizer(config_json: str, control_rate: float | None) -> Any:
    from butterfly_robot.config import RobotConfig
    from butterfly_robot.control import stabilizer_from_config

    # Memoized per process: a worker forked after its parent designed it finds it there.
    cfg = RobotConfig.from_dict(json.loads(config_json))
    return stabilizer_from_config(cfg, control_rate=control_rate)


def run_seeds(spec: RobustnessSpec) -> list[tuple[list[float], int]]:
    """Each run's draws ``(theta error, speed error, 3 mismatches)`` and its loop's seed.

    Run ``i`` takes child ``i`` of ``SeedSequence(spec.seed)``; that child's two children
    give the draws and the seed of the loop's noise.
    """
    scale = np.array(
        [spec.theta_error, spec.speed_error, spec.mismatch, spec.mismatch, spec.mismatch]
    )
    out = []
    for child in np.random.SeedSequence(spec.seed).spawn(spec.runs):
        draw_seq, noise_seq = child.spawn(2)
        draws = np.random.default_rng(draw_seq).uniform(-1.0, 1.0, 5) * scale
        out.append((draws.tolist(), int(noise_seq.generate_state(1, np.uint64)[0])))
    return out


def _one_run(
    config_json: str, spec_dict: dict[str, Any], index: int, draws: list[float], seed: int
) -> RobustnessRun:
    from butterfly_robot.config import RobotConfig
    from butterfly_robot.loop import Mismatch, loop_options
    from butterfly_robot.planning.reduced import on_constraint
    from butterfly_robot.simulation.closed_loop import simulate_closed_loop
    from butterfly_robot.simulation.simulator import SimulationOptions, simulate

    spec = RobustnessSpec(**spec_dict)
    cfg = RobotConfig.from_dict(json.loads(config_json))
    d_theta, d_speed, m1, m2, m3 = draws
    opts = (
        None
        if spec.loop == "continuous"
        else loop_options(
            cfg.loop,
            realistic=spec.loop == "realistic",
            duration=spec.duration,
            mu=spec.mu,
            seed=seed,
            mismatch=Mismatch(m1, m2, m3),
        )
    )
    # The gains are designed for the loop that runs: held at the control rate, or not.
    stab = _stabilizer(config_json, None if opts is None else opts.control_rate)
    x0 = on_constraint(stab.reduced, cfg.launch.varphi, cfg.launch.varphi_dot * (1 + d_speed))
    x0[0] += d_theta
    if opts is None:
        res = simulate(
            stab.robot,
            stab.controller,
            x0,
            SimulationOptions(duration=spec.duration, mu=spec.mu, compiled=True),
            reduced=stab.reduced,
        )
        direction = 1.0 if x0[3] >= 0 else -1.0
        rolled = bool(np.all(res.states[:, 3] * direction > 0))
        xi_end = stab.robot.dynamics.to_internal(res.states[-1])
        x_perp_end = stab.controller.transverse_internal(xi_end)
    else:
        res = simulate_closed_loop(stab.robot, stab.controller, x0, opts)
        rolled = bool(res.metadata["rolled_one_way"])
        x_perp_end = res.metadata["transverse_error_final"]
    from butterfly_robot.simulation.verdict import judge

    limit = None if opts is None else opts.torque_limit
    verdict = judge(
        res, stab.reduced, (cfg.launch.varphi, cfg.launch.varphi_dot), cfg.hold, torque_limit=limit
    )
    y, y_dot, big_i = (float(v) for v in x_perp_end)
    mu_req = _friction_need(res)
    return RobustnessRun(
        index=index,
        theta_error=d_theta,
        speed_error=d_speed,
        mismatch=(m1, m2, m3),
        status=res.status,
        rolled_one_way=rolled,
        t_end=res.t_end,
        transverse_error_final=(y, y_dot, big_i),
        mu_required=mu_req,
        verdict=verdict.verdict,
        last_period_max=verdict.last_period_max,
        hold_limits=verdict.limits,
    )


def _friction_need(res: Any) -> float:
    """Largest ``|F_s| / F_n`` of the run: over every control tick where the loop kept
    it (the sampled loops), else over the stored samples; ``inf`` once ``F_n <= 0``."""
    if res.ticks is not None:
        return float(res.ticks.friction_need)
    if not res.normal_force.min() > 0:
        return math.inf
    return float(np.max(np.abs(res.friction_force) / res.normal_force))


def run_robustness(
    config: Any,
    spec: RobustnessSpec | None = None,
    *,
    executor: Executor | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> RobustnessResult:
    """Run the study; ``config`` is a :class:`~butterfly_robot.config.RobotConfig`.

    Parameters
    ----------
    executor : concurrent.futures.Executor, optional
        Where the runs go (e.g. :func:`butterfly_robot.cluster.study_executor`); default
        a process pool with one worker per core. The result does not depend on it.
    progress : callable, optional
        ``progress(done, total)`` each time a run finishes.
    """
    sp = spec if spec is not None else RobustnessSpec()
    config_json = json.dumps(config.to_dict())
    spec_dict = asdict(sp)
    tasks = [
        (config_json, spec_dict, i, draws, seed) for i, (draws, seed) in enumerate(run_seeds(sp))
    ]
    out = run_tasks(_one_run, tasks, executor=executor, progress=progress)
    runs = tuple(r for r in out.results if r is not None)
    return RobustnessResult(sp, runs, out.lost)
