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
import operator
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import Executor
from dataclasses import asdict, dataclass, replace
from typing import Any, cast, overload

import numpy as np
from numpy.typing import NDArray

from butterfly_robot._checks import integer, real
from butterfly_robot.cluster import LostTask, run_tasks
from butterfly_robot.simulation.hold import HoldFactor, hold_factor, run_ratios

__all__ = [
    "LOOPS",
    "MAX_RUNS",
    "RobustnessResult",
    "RobustnessRun",
    "RobustnessSpec",
    "RunTable",
    "check_study",
    "run_paired",
    "run_robustness",
    "run_seed",
    "run_seeds",
]

FloatArray = NDArray[np.float64]

#: The loops a study can run (see the module doc).
LOOPS = ("realistic", "sampled", "continuous")
#: Most runs of one study. The runs are drawn, submitted and collected a window at a
#: time (:func:`butterfly_robot.cluster.run_tasks`), and each run that comes back keeps
#: :data:`RunTable.BYTES_PER_RUN` bytes of columns: about 0.17 GB at the bound. At the
#: 6.7 s that ``butterfly-robot bench`` measured for 200 realistic runs of 20 s on 2
#: cores, the bound is about 9 hours.
MAX_RUNS = 10**6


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

        # The CLI flags are the fields' names with dashes.
        def flag(key: str) -> str:
            return f"`{key}` (--{key.replace('_', '-')})"

        runs = integer("runs", self.runs, lo=1, hi=MAX_RUNS, error=ValueError, label=flag("runs"))
        object.__setattr__(self, "runs", runs)
        seed = integer("seed", self.seed, lo=0, error=ValueError, label=flag("seed"))
        object.__setattr__(self, "seed", seed)
        dur = real(
            "duration",
            self.duration,
            "s",
            lo=0.0,
            lo_open=True,
            error=ValueError,
            label=flag("duration"),
        )
        object.__setattr__(self, "duration", dur)
        for key in ("theta_error", "speed_error", "mismatch"):
            v = real(key, getattr(self, key), lo=0.0, error=ValueError, label=flag(key))
            object.__setattr__(self, key, v)
        if self.mu is not None:
            mu = real("mu", self.mu, lo=0.0, error=ValueError, label=flag("mu"))
            object.__setattr__(self, "mu", mu)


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


class RunTable(Sequence[RobustnessRun]):
    """The runs of a study as columns: a sequence of :class:`RobustnessRun`, each made
    when it is read, in the order of the runs' indices.

    A million runs as objects would take about 0.8 GB; as columns they take
    :data:`BYTES_PER_RUN` bytes each. Rows are added as runs finish, in any order
    (:meth:`add`); the table grows by doubling, never to more rows than have come back.
    """

    #: Bytes a run keeps: 19 float64 columns, one int64 index, 5 one-byte columns.
    BYTES_PER_RUN = 19 * 8 + 8 + 5
    _FLOATS = ("theta_error", "speed_error", "t_end", "mu_required")
    _TRIPLES = ("mismatch", "transverse_error_final", "last_period_max", "hold_limits")
    #: The triples that may be None (a flag column says which rows have one).
    _OPTIONAL = ("last_period_max", "hold_limits")

    def __init__(self, capacity: int = 64) -> None:
        cap = max(1, int(capacity))
        self._n = 0
        self._sorted = True
        self._index = np.zeros(cap, dtype=np.int64)
        self._f = {k: np.zeros(cap) for k in self._FLOATS}
        self._t = {k: np.zeros((cap, 3)) for k in self._TRIPLES}
        self._rolled = np.zeros(cap, dtype=np.bool_)
        self._has = {k: np.zeros(cap, dtype=np.bool_) for k in self._OPTIONAL}
        self._status = np.zeros(cap, dtype=np.uint8)
        self._verdict = np.zeros(cap, dtype=np.uint8)
        # Codes of the status and verdict strings, in the order first seen.
        self._names: list[str] = []

    @classmethod
    def from_runs(cls, runs: Any) -> RunTable:
        """A table of the :class:`RobustnessRun` objects ``runs`` (any iterable)."""
        rows = list(runs)
        table = cls(len(rows))
        for r in rows:
            table.add(r)
        return table

    def _code(self, name: str) -> int:
        try:
            return self._names.index(name)
        except ValueError:
            self._names.append(name)
            return len(self._names) - 1

    def _grow(self) -> None:
        cap = 2 * len(self._index)

        def bigger(a: NDArray[Any]) -> NDArray[Any]:
            out = np.zeros((cap, *a.shape[1:]), dtype=a.dtype)
            out[: len(a)] = a
            return out

        self._index = bigger(self._index)
        self._f = {k: bigger(v) for k, v in self._f.items()}
        self._t = {k: bigger(v) for k, v in self._t.items()}
        self._rolled = bigger(self._rolled)
        self._has = {k: bigger(v) for k, v in self._has.items()}
        self._status, self._verdict = bigger(self._status), bigger(self._verdict)

    def add(self, run: RobustnessRun) -> None:
        """Append one run (rows are kept in index order when read)."""
        if self._n == len(self._index):
            self._grow()
        i = self._n
        if i and run.index < self._index[i - 1]:
            self._sorted = False
        self._index[i] = run.index
        for k in self._FLOATS:
            self._f[k][i] = getattr(run, k)
        self._t["mismatch"][i] = run.mismatch
        self._t["transverse_error_final"][i] = run.transverse_error_final
        for k in self._OPTIONAL:
            value = getattr(run, k)
            self._has[k][i] = value is not None
            self._t[k][i] = value if value is not None else (math.nan,) * 3
        self._rolled[i] = run.rolled_one_way
        self._status[i] = self._code(run.status)
        self._verdict[i] = self._code(run.verdict)
        self._n += 1

    def _order(self) -> None:
        if self._sorted:
            return
        o = np.argsort(self._index[: self._n], kind="stable")
        n = self._n
        self._index[:n] = self._index[:n][o]
        for d in (self._f, self._t, self._has):
            for v in d.values():
                v[:n] = v[:n][o]
        for name in ("_rolled", "_status", "_verdict"):
            a = getattr(self, name)
            a[:n] = a[:n][o]
        self._sorted = True

    def __len__(self) -> int:
        return self._n

    def _row(self, i: int) -> RobustnessRun:
        def triple(k: str) -> tuple[float, float, float]:
            a = self._t[k][i]
            return (float(a[0]), float(a[1]), float(a[2]))

        return RobustnessRun(
            index=int(self._index[i]),
            theta_error=float(self._f["theta_error"][i]),
            speed_error=float(self._f["speed_error"][i]),
            mismatch=triple("mismatch"),
            status=self._names[self._status[i]],
            rolled_one_way=bool(self._rolled[i]),
            t_end=float(self._f["t_end"][i]),
            transverse_error_final=triple("transverse_error_final"),
            mu_required=float(self._f["mu_required"][i]),
            verdict=self._names[self._verdict[i]],
            last_period_max=triple("last_period_max") if self._has["last_period_max"][i] else None,
            hold_limits=triple("hold_limits") if self._has["hold_limits"][i] else None,
        )

    @overload
    def __getitem__(self, i: int) -> RobustnessRun: ...

    @overload
    def __getitem__(self, i: slice) -> tuple[RobustnessRun, ...]: ...

    def __getitem__(self, i: int | slice) -> RobustnessRun | tuple[RobustnessRun, ...]:
        self._order()
        if isinstance(i, slice):
            return tuple(self._row(j) for j in range(*i.indices(self._n)))
        j = operator.index(i)
        if j < 0:
            j += self._n
        if not 0 <= j < self._n:
            raise IndexError(f"run {i} of a table of {self._n}")
        return self._row(j)

    def __iter__(self) -> Iterator[RobustnessRun]:
        self._order()
        for j in range(self._n):
            yield self._row(j)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Sequence) or len(other) != len(self):
            return False
        return all(a == b for a, b in zip(self, other, strict=True))

    __hash__ = None  # type: ignore[assignment]

    def __repr__(self) -> str:
        return f"RunTable({self._n} runs)"

    # Columns for the statistics (views in index order; do not modify).
    def column(self, key: str) -> NDArray[Any]:
        """One column in run order: a float field, a triple field (shape ``(n, 3)``),
        ``"status"`` or ``"verdict"`` (arrays of str), ``"rolled_one_way"``."""
        self._order()
        n = self._n
        if key in self._f:
            return self._f[key][:n]
        if key in self._t:
            return self._t[key][:n]
        if key in ("status", "verdict"):
            codes = (self._status if key == "status" else self._verdict)[:n]
            names = np.array(self._names or [""], dtype=object)
            return names[codes]
        if key == "rolled_one_way":
            return self._rolled[:n]
        raise KeyError(key)

    def count(self, value: Any, key: str = "verdict") -> int:
        """Runs whose ``key`` (``verdict`` or ``status``) is ``value``; a run object
        gives its number of occurrences, as for any sequence."""
        if isinstance(value, RobustnessRun):
            return sum(r == value for r in self)
        if value not in self._names:
            return 0
        codes = (self._verdict if key == "verdict" else self._status)[: self._n]
        return int(np.count_nonzero(codes == self._names.index(value)))


@dataclass(frozen=True)
class RobustnessResult:
    """All runs and their statistics.

    ``runs`` holds the runs that came back; ``lost`` the runs whose worker died every
    time they were submitted (:mod:`butterfly_robot.cluster`). A lost run counts as not
    held: the success rate is over ``spec.runs``.
    """

    spec: RobustnessSpec
    runs: Sequence[RobustnessRun]
    lost: tuple[LostTask, ...] = ()

    def __post_init__(self) -> None:
        # One representation for the statistics, whatever sequence was given.
        if not isinstance(self.runs, RunTable):
            object.__setattr__(self, "runs", RunTable.from_runs(self.runs))

    @property
    def table(self) -> RunTable:
        """The runs as columns."""
        return cast(RunTable, self.runs)  # made so by __post_init__

    @property
    def success_rate(self) -> float:
        return self.table.count("held") / (len(self.runs) + len(self.lost))

    def final_error_percentiles(self, q: tuple[float, ...] = (50, 90, 99)) -> dict[str, Any]:
        """Percentiles of ``|y|``, ``|y_dot|``, ``|I|`` at the end of the completed runs."""
        t = self.table
        ok = np.abs(t.column("transverse_error_final")[t.column("status") == "completed"])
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

        counts = {v: self.table.count(v) for v in VERDICTS}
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
            "mu_required_p99": float(np.percentile(self.table.column("mu_required"), 99))
            if len(self.runs)
            else math.nan,
            "spec": asdict(self.spec),
        }


def _stabilizer(config_json: str, control_rate: float | None) -> Any:
    from butterfly_robot.config import RobotConfig
    from butterfly_robot.control import stabilizer_from_config

    # Memoized per process: a worker forked after its parent designed it finds it there.
    cfg = RobotConfig.from_dict(json.loads(config_json))
    return stabilizer_from_config(cfg, control_rate=control_rate)


def run_seed(spec: RobustnessSpec, index: int) -> tuple[list[float], int]:
    """Run ``index``'s draws ``(theta error, speed error, 3 mismatches)`` and its loop's
    seed, made alone (nothing is drawn for the other runs).

    Run ``i`` takes child ``i`` of ``SeedSequence(spec.seed)`` (the ``i``-th of its
    ``spawn``, built directly from its spawn key); that child's two children give the
    draws and the seed of the loop's noise.
    """
    scale = np.array(
        [spec.theta_error, spec.speed_error, spec.mismatch, spec.mismatch, spec.mismatch]
    )
    child = np.random.SeedSequence(spec.seed, spawn_key=(index,))
    draw_seq, noise_seq = child.spawn(2)
    draws = np.random.default_rng(draw_seq).uniform(-1.0, 1.0, 5) * scale
    return draws.tolist(), int(noise_seq.generate_state(1, np.uint64)[0])


def run_seeds(spec: RobustnessSpec) -> list[tuple[list[float], int]]:
    """:func:`run_seed` of every run, as a list (for small studies)."""
    return [run_seed(spec, i) for i in range(spec.runs)]


class _Tasks(Sequence[tuple[Any, ...]]):
    """The study's task arguments, each made when it is submitted: for each config of
    ``config_jsons`` in turn, the runs ``indices`` (default every run of ``spec``)."""

    def __init__(
        self,
        config_jsons: str | Sequence[str],
        spec: RobustnessSpec,
        indices: Sequence[int] | None = None,
    ) -> None:
        self._configs = [config_jsons] if isinstance(config_jsons, str) else list(config_jsons)
        self._spec = spec
        self._spec_dict = asdict(spec)
        self._indices = range(spec.runs) if indices is None else list(indices)

    def __len__(self) -> int:
        return len(self._configs) * len(self._indices)

    def locate(self, i: int) -> tuple[int, int]:
        """``(config, run index)`` of task ``i``."""
        k, t = divmod(i, len(self._indices))
        return k, self._indices[t]

    def __getitem__(self, i: Any) -> Any:
        if isinstance(i, slice):
            return [self[j] for j in range(*i.indices(len(self)))]
        j = operator.index(i)
        if not 0 <= j < len(self):
            raise IndexError(j)
        k, index = self.locate(j)
        draws, seed = run_seed(self._spec, index)
        return (self._configs[k], self._spec_dict, index, draws, seed)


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
    prior: RobustnessResult | None = None,
) -> RobustnessResult:
    """Run the study; ``config`` is a :class:`~butterfly_robot.config.RobotConfig`.

    Parameters
    ----------
    executor : concurrent.futures.Executor, optional
        Where the runs go (e.g. :func:`butterfly_robot.cluster.study_executor`); default
        a process pool with one worker per core. The result does not depend on it.
    progress : callable, optional
        ``progress(done, total)`` each time a run finishes.
    prior : RobustnessResult, optional
        A study of the same ``config`` with the same spec but fewer runs: a run's draws
        and noise depend only on the seed and its index, so its runs are this study's
        first ones and are taken as they are (its lost runs are run again). The result
        is the one without ``prior``.
    """
    sp = spec if spec is not None else RobustnessSpec()
    check_study(config, sp)
    config_json = json.dumps(config.to_dict())
    table = RunTable()
    indices: list[int] | None = None
    if prior is not None:
        if replace(prior.spec, runs=sp.runs) != sp or prior.spec.runs > sp.runs:
            raise ValueError(
                f"`prior` is a study of {prior.spec}, not of the first runs of {sp}: "
                "pass a study with the same spec and at most as many runs, or none"
            )
        for run in prior.runs:
            table.add(run)
        done = {run.index for run in prior.runs}
        indices = [i for i in range(sp.runs) if i not in done]
    tasks = _Tasks(config_json, sp, indices)
    out = run_tasks(
        _one_run,
        tasks,
        executor=executor,
        progress=progress,
        collect=lambda i, run: table.add(run),
    )
    lost = tuple(replace(t, index=tasks.locate(t.index)[1]) for t in out.lost)
    return RobustnessResult(sp, table, lost)


def run_paired(
    configs: Sequence[Any],
    spec: RobustnessSpec,
    *,
    executor: Executor | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> list[RobustnessResult]:
    """The study ``spec`` of each of ``configs`` with the same draws: run ``i`` of every
    study has the same initial errors, mismatch and noise seed (:func:`run_seed`), so
    the studies differ only by the configs (a paired comparison). The runs of every
    study go out as one batch of tasks (one pool, or one round on ``executor``); each
    study is the one :func:`run_robustness` would return.

    ``progress(done, total)`` counts the runs of all the studies.
    """
    if not configs:
        raise ValueError("`configs` is empty: a paired study needs at least one config")
    for cfg in configs:
        check_study(cfg, spec)
    tasks = _Tasks([json.dumps(cfg.to_dict()) for cfg in configs], spec)
    tables = [RunTable() for _ in configs]
    out = run_tasks(
        _one_run,
        tasks,
        executor=executor,
        progress=progress,
        collect=lambda i, run: tables[tasks.locate(i)[0]].add(run),
    )
    lost: list[list[LostTask]] = [[] for _ in configs]
    for t in out.lost:
        k, index = tasks.locate(t.index)
        lost[k].append(replace(t, index=index))
    return [
        RobustnessResult(spec, table, tuple(lk)) for table, lk in zip(tables, lost, strict=True)
    ]


def check_study(config: Any, spec: RobustnessSpec) -> None:
    """Refuse, before any run starts, what every run would refuse (a loop too long for
    its ticks or samples, a bad ``[loop]`` table): one message, not one per run."""
    from butterfly_robot.loop import Mismatch, loop_options
    from butterfly_robot.simulation.simulator import SimulationOptions

    if spec.loop == "continuous":
        SimulationOptions(duration=spec.duration, mu=spec.mu, compiled=True)
        return
    m = spec.mismatch
    loop_options(
        config.loop,
        realistic=spec.loop == "realistic",
        duration=spec.duration,
        mu=spec.mu,
        mismatch=Mismatch(m, m, m),
    )
