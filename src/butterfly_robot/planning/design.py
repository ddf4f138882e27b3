"""Designing a VHC: optimize the coefficients of a family and the launch speed together.

Objectives (minimized over one period of the nominal orbit):

* ``peak_speed``: ``max varphi_dot`` (rad/s), a slower ball eases the camera;
* ``friction``: ``max |F_s| / F_n``, the friction coefficient the materials must give;
* ``torque``: ``max |u|`` (N m), what the motor must deliver;
* ``weighted``: ``w_speed * speed / 10 + w_friction * mu + w_torque * u / 0.1`` (each term
  scaled to be of order one on the thesis' robot).

Constraints (all inequalities, checked on the orbit samples):
``F_n >= normal_force_margin``, ``mu <= mu_max``, ``|u| <= torque_limit``,
``alpha >= alpha_margin`` over the period, ``period_min <= T <= period_max``,
``varphi_dot >= speed_margin`` (the ball keeps rolling with margin over the saddles),
and, with ``pattern=True``, the centre/saddle pattern of the planning issue.

The search uses COBYLA, a derivative-free method for inequality constraints. The
objectives are maxima over an orbit (non-smooth where the maximizer jumps) and
undefined where no rolling orbit exists, so a derivative-free method with constraint
values that stay finite everywhere is more robust than a gradient method (see
``docs/decisions.md``). Each evaluation reuses one symbolic model with the VHC
coefficients as parameters.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from concurrent.futures import Executor
from dataclasses import asdict, dataclass, field
from itertools import product
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import NDArray
from scipy.optimize import minimize

from butterfly_robot._checks import integer, real
from butterfly_robot.errors import ConvergenceError, VHCError
from butterfly_robot.model.dynamics import Dynamics
from butterfly_robot.planning.feasibility import (
    _thesis_pattern,
    find_equilibria,
    minimal_launch_speed,
)
from butterfly_robot.planning.orbit import NominalOrbit, nominal_orbit
from butterfly_robot.planning.reduced import ReducedDynamics
from butterfly_robot.planning.robust import (
    MismatchSet,
    hold_gap,
    plant_margins,
    plant_orbit,
    worst_case,
)
from butterfly_robot.planning.vhc import VHC, AtanVHC, CustomVHC, FourierVHC, SineVHC

__all__ = [
    "OBJECTIVES",
    "DesignCandidate",
    "DesignConstraints",
    "DesignResult",
    "design_vhc",
    "evaluate_design",
    "periodic_peak",
]

FloatArray = NDArray[np.float64]

#: What a design minimizes. ``hold`` (robust designs only): ``hold_gap``, the largest
#: distance from the planned orbit of the orbit nearest it of the same ball
#: ``1 +- ball_radius`` times as large (the mismatch set's radius error, the inertia
#: scaling with the radius squared), over the planned orbit's largest varphi_dot^2
#: (:func:`~butterfly_robot.planning.robust.hold_gap`). It is how far the controller of
#: an observer that estimates the radius moves its target (``control/radius.py``), out
#: of the ``held`` tolerance on ``I``, ``hold.i_fraction`` (0.02) of the same peak.
OBJECTIVES = ("peak_speed", "friction", "torque", "weighted", "hold")
#: Samples of the orbit on which objectives and constraints are evaluated.
ORBIT_POINTS = 401
#: Samples for the reported metrics of the optimum (peaks are sharp).
REPORT_POINTS = 4001
#: Launch margins above the minimal launch speed (rad/s) tried by the pre-scan.
LAUNCH_MARGINS = (0.1, 0.4, 0.9)
#: COBYLA runs, from the best points of the pre-scan.
COBYLA_STARTS = 2
#: COBYLA's tolerance (its last trust-region radius, in the coefficients and the launch
#: speed in rad/s).
COBYLA_TOL = 1e-7
#: The same for the ``hold`` objective. Its gap is a minimax over the period, kinked
#: where the largest deviation moves, and COBYLA creeps along the kink: at 1e-5 the
#: default robot's design took 377 evaluations, at 1e-4 116, and the two optima
#: (c = 0.2716 at 8.419 rad/s, c = 0.2690 at 8.484 rad/s, gaps 0.00637 and 0.00636)
#: held 1192 and 1193 of the same 1200 realistic runs (docs/stabilization.md).
COBYLA_TOL_HOLD = 1e-4
#: Resolution of the design's result: the final refinement searches the grid of
#: multiples of these steps (the VHC's coefficients, the launch speed in rad/s), so
#: that the design printed and simulated is a grid point, the same on every machine
#: whatever rounding COBYLA's path met (docs/decisions.md, "Designs on a grid").
GRID_STEP_COEFFICIENT = 1e-4
GRID_STEP_LAUNCH = 1e-3
#: A grid neighbour replaces the current point only if it lowers the objective by more
#: than this fraction of its magnitude: differences at the level of rounding (1e-16
#: relative, 1e-13 after the quadratures) cannot move the design.
GRID_IMPROVEMENT = 1e-9
#: Up to this many design variables the refinement looks at every neighbour of the
#: grid point (3^n - 1, diagonals included: the ``hold`` gap is kinked along a
#: diagonal); with more, at the 2 n neighbours along the axes.
GRID_FULL_NEIGHBOURHOOD = 3
#: Most moves of the refinement: a bound, never reached from a COBYLA end point
#: (COBYLA's tolerance is at most one grid step); reaching it is reported.
GRID_MAX_MOVES = 500
#: Most grid points of the screen's least-friction evaluations tried as a candidate
#: (``design_vhc(..., candidates=True)``): each is one evaluation; the first admissible
#: one is kept.
CANDIDATE_SNAP_TRIES = 4
#: Significant digits of every metric the optimizer sees. Quadratures, exponentials
#: and sums differ between CPUs in their last bits (vectorized kernels chosen at run
#: time), and COBYLA's path amplifies such differences into another end point along
#: the flat valleys of a minimax objective. Rounded to 8 digits (1e-7 relative, far
#: below any tolerance of the design), two machines see the same numbers except when a
#: value falls within 1e-13 of a rounding boundary.
METRIC_DIGITS = 8
#: Penalty value of a constraint where no rolling orbit exists.
NO_ORBIT = -1.0
#: Fewest COBYLA iterations per start that can move off the start point.
MIN_EVALUATIONS = 10


@dataclass(frozen=True)
class DesignConstraints:
    """Inequality constraints of the design (``None`` switches one off)."""

    normal_force_margin: float = 0.0
    mu_max: float | None = None
    torque_limit: float | None = 0.1
    alpha_margin: float = 0.0
    period_min: float | None = None
    period_max: float | None = None
    speed_margin: float = 1.0
    pattern: bool = True
    weights: tuple[float, float, float] = (1.0, 1.0, 1.0)

    def __post_init__(self) -> None:
        def num(key: str, flag: str, **kw: Any) -> None:
            v = getattr(self, key)
            if v is not None:
                label = f"`{key}` ({flag})"
                object.__setattr__(self, key, real(key, v, error=ValueError, label=label, **kw))

        num("normal_force_margin", "--normal-force-margin", lo=0.0)
        num("mu_max", "--mu-max", lo=0.0, lo_open=True)
        num("torque_limit", "--torque-limit", lo=0.0, lo_open=True)
        num("alpha_margin", "--alpha-margin", lo=0.0)
        num("period_min", "--period-min", lo=0.0, lo_open=True)
        num("period_max", "--period-max", lo=0.0, lo_open=True)
        num("speed_margin", "--speed-margin", lo=0.0)
        if (
            self.period_min is not None
            and self.period_max is not None
            and self.period_min >= self.period_max
        ):
            raise ValueError(
                f"`period_min` = {self.period_min:g} s must be below `period_max` = "
                f"{self.period_max:g} s"
            )
        if not isinstance(self.pattern, bool):
            raise ValueError(f"`pattern` must be True or False, got {self.pattern!r}")
        w = self.weights
        if not isinstance(w, tuple | list) or len(w) != 3:
            raise ValueError(f"`weights` (--weights) must be 3 numbers >= 0, got {w!r}")
        ws = tuple(
            real(f"weights[{i}]", x, lo=0.0, error=ValueError, label=f"`weights[{i}]` (--weights)")
            for i, x in enumerate(w)
        )
        if sum(ws) == 0.0:
            raise ValueError("`weights` (--weights) must not all be 0")
        object.__setattr__(self, "weights", ws)


@dataclass(frozen=True)
class DesignCandidate:
    """An admissible motion of the design other than its optimum (``candidates=True``).

    Attributes
    ----------
    source : str
        Where it comes from: ``"COBYLA start k"`` (the end of the k-th COBYLA run that
        did not give the optimum, refined on the grid as the optimum is) or ``"least
        friction"`` (of the admissible candidates the search evaluated, the one with the
        least friction need, rounded to its grid point).
    vhc : VHC
    launch_speed : float
        rad/s.
    value : float
        The design's objective there (the screen's value: ``hold_gap`` for ``hold``).
    metrics : dict
        Its metrics (the worst plant's, if robust), as :attr:`DesignResult.metrics`.
    """

    source: str
    vhc: VHC
    launch_speed: float
    value: float
    metrics: dict[str, float]

    def to_dict(self) -> dict[str, Any]:
        return {
            "source": self.source,
            "vhc": self.vhc.to_config(),
            "launch_speed_rad_s": self.launch_speed,
            "value": self.value,
            "metrics": self.metrics,
        }


@dataclass(frozen=True)
class DesignResult:
    """The optimum (or the reason there is none).

    ``success`` is True when COBYLA ended with every constraint satisfied;
    ``converged`` is False when it stopped on its evaluation budget, not its tolerance
    (the point then depends on the machine's rounding: raise ``max_evaluations``).
    """

    success: bool
    message: str
    family: str
    vhc: VHC | None
    launch_speed: float
    objective: str
    value: float
    metrics: dict[str, float]
    evaluations: int
    constraints: DesignConstraints = field(default_factory=DesignConstraints)
    converged: bool = True
    robust: MismatchSet | None = None
    #: Admissible motions besides the optimum, on the grid, in ascending objective
    #: (``design_vhc(..., candidates=True)``; empty otherwise).
    candidates: tuple[DesignCandidate, ...] = ()

    def to_dict(self) -> dict[str, Any]:
        return {
            "success": self.success,
            "message": self.message,
            "family": self.family,
            "vhc": self.vhc.to_config() if self.vhc is not None else None,
            "launch_speed_rad_s": self.launch_speed,
            "objective": self.objective,
            "value": self.value,
            "metrics": self.metrics,
            "evaluations": self.evaluations,
            "converged": self.converged,
            "constraints": asdict(self.constraints),
            "robust": None if self.robust is None else self.robust.to_dict(),
            "candidates": [c.to_dict() for c in self.candidates],
        }


def _family(family: str, harmonics: int) -> tuple[ca.SX, Any, np.ndarray, Any]:
    """Symbolic parameters, the custom VHC, a start point and a builder of the final VHC."""
    if family == "sine":
        p = ca.SX.sym("c")
        return (
            p,
            CustomVHC(lambda v: v - p * ca.sin(2 * v), name="sine"),
            np.array([0.3]),
            (lambda x: SineVHC(float(x[0]))),
        )
    if family == "fourier":
        p = ca.SX.sym("c", harmonics)
        start = np.zeros(harmonics)
        start[0] = -0.3

        def fourier(v: Any) -> Any:
            return v + sum(p[k] * ca.sin(2 * (k + 1) * v) for k in range(harmonics))

        return (
            p,
            CustomVHC(fourier, name="fourier"),
            start,
            (lambda x: FourierVHC(tuple(float(c) for c in x))),
        )
    if family == "atan":
        p = ca.SX.sym("k", harmonics + 1)
        start = np.zeros(harmonics + 1)
        start[0], start[1] = 1.0, 0.3

        def atan(v: Any) -> Any:
            s = sum(p[i + 1] * ca.sin(2 * (i + 1) * v) for i in range(harmonics))
            return v - p[0] * ca.atan(s)

        return (
            p,
            CustomVHC(atan, name="atan"),
            start,
            (lambda x: AtanVHC(float(x[0]), tuple(float(c) for c in x[1:]))),
        )
    raise ValueError(f"`family` must be one of 'sine', 'fourier', 'atan', got {family!r}")


def evaluate_design(
    reduced: ReducedDynamics, launch_speed: float, points: int = ORBIT_POINTS
) -> tuple[dict[str, float], NominalOrbit | None]:
    """Metrics of one candidate (``reduced`` already at its parameter values).

    Keys: ``alpha_min``, ``min_launch_speed``, ``pattern`` (1/0), and when a rolling orbit
    exists ``peak_speed``, ``speed_min``, ``friction``, ``torque``, ``normal_force_min``,
    ``period``.
    """
    metrics: dict[str, float] = {}
    c = reduced.coefficients_phi(np.linspace(0, reduced.period, 1024, endpoint=False))
    metrics["alpha_min"] = float(np.min(c["alpha"]))
    if metrics["alpha_min"] <= 0:
        return metrics, None
    metrics["pattern"] = float(_thesis_pattern(find_equilibria(reduced, 0.0)))
    try:
        metrics["min_launch_speed"] = minimal_launch_speed(reduced, 0.0)
    except VHCError:
        # alpha dips to zero between the samples above: singular after all.
        metrics["alpha_min"] = min(metrics["alpha_min"], 0.0)
        return metrics, None
    if launch_speed <= metrics["min_launch_speed"]:
        return metrics, None
    try:
        orbit = nominal_orbit(reduced, 0.0, launch_speed, points)
    except ConvergenceError:
        return metrics, None
    fn = orbit.normal_force
    friction = periodic_peak(np.abs(orbit.friction_force) / fn) if np.all(fn > 0) else math.inf
    metrics.update(
        peak_speed=periodic_peak(orbit.varphi_dot),
        speed_min=-periodic_peak(-orbit.varphi_dot),
        friction=friction,
        torque=periodic_peak(np.abs(orbit.u)),
        normal_force_min=-periodic_peak(-fn),
        period=orbit.period,
    )
    return metrics, orbit


def periodic_peak(y: FloatArray) -> float:
    """Maximum of a smooth periodic signal from its samples over one period.

    ``y`` holds ``N`` samples uniform in time with ``y[-1]`` the same phase as ``y[0]``.
    The vertex of the parabola through the largest sample and its two neighbours
    (error O(h^3) against O(h^2) for the sample itself). Unlike the largest sample,
    it moves smoothly with the design parameters, so the optimizer sees a continuous
    objective and stops on its tolerance, not on its budget.
    """
    z = np.asarray(y, dtype=float)[:-1]
    i = int(np.argmax(z))
    y0, y1, y2 = z[i - 1], z[i], z[(i + 1) % z.size]
    curvature = y0 - 2 * y1 + y2
    if not curvature < 0:
        return float(y1)
    return float(y1 - (y0 - y2) ** 2 / (8 * curvature))


def _rounded(v: float) -> float:
    """``v`` to :data:`METRIC_DIGITS` significant digits (correctly rounded decimal)."""
    return float(f"{v:.{METRIC_DIGITS}g}") if math.isfinite(v) else v


def _objective_value(objective: str, m: dict[str, float], w: tuple[float, float, float]) -> float:
    if objective == "weighted":
        return w[0] * m["peak_speed"] / 10 + w[1] * m["friction"] + w[2] * m["torque"] / 0.1
    if objective == "hold":
        return m.get("hold_gap", 10.0)  # no orbit on some plant: far worse than any gap
    key = {"peak_speed": "peak_speed", "friction": "friction", "torque": "torque"}[objective]
    return m[key]


def _constraint_values(m: dict[str, float], cons: DesignConstraints) -> list[float]:
    """Each value >= 0 when satisfied; finite everywhere (NO_ORBIT where no orbit exists)."""
    has_orbit = "friction" in m
    vals = [m["alpha_min"] - cons.alpha_margin if m["alpha_min"] > cons.alpha_margin else -1.0]
    if cons.pattern:
        vals.append(1.0 if m.get("pattern", 0.0) > 0 else -1.0)
    if not has_orbit:
        return [*vals, NO_ORBIT]
    vals.append(m["speed_min"] - cons.speed_margin)
    vals.append((m["normal_force_min"] - cons.normal_force_margin) * 100)
    if cons.mu_max is not None:
        mu = m["friction"] if math.isfinite(m["friction"]) else 10.0
        vals.append(cons.mu_max - mu)
    if cons.torque_limit is not None:
        vals.append((cons.torque_limit - m["torque"]) * 10)
    if cons.period_min is not None:
        vals.append(m["period"] - cons.period_min)
    if cons.period_max is not None:
        vals.append(cons.period_max - m["period"])
    return vals


class _Problem:
    """The design's metrics, objective and constraints at ``z = (coefficients,
    launch speed)``, with a cache of the metrics (explicit state of one search)."""

    def __init__(
        self,
        dynamics: Dynamics,
        family: str,
        harmonics: int,
        objective: str,
        cons: DesignConstraints,
        robust: MismatchSet | None,
        progress: Callable[[int], None] | None = None,
    ) -> None:
        p, custom, x0, build = _family(family, harmonics)
        self.params, self.family, self.harmonics = dynamics.params, family, harmonics
        self.x0, self.build = x0, build
        self.base = ReducedDynamics(dynamics, custom, parameters=p)
        self.n = x0.size
        self.objective, self.cons, self.robust, self.progress = objective, cons, robust, progress
        self.cache: dict[tuple[float, ...], dict[str, float]] = {}
        #: Why a candidate has no rolling orbit (on some plant), by the cache's key.
        self.reasons: dict[tuple[float, ...], str] = {}
        self.plant_bases: list[ReducedDynamics] = []
        self.radius_bases: list[ReducedDynamics] = []
        if robust is not None:
            from butterfly_robot.model.robot import Robot

            self.plant_bases = [
                ReducedDynamics(Robot(pp).dynamics, custom, parameters=p)
                for pp in robust.plants(self.params)
            ]
            # The same ball, larger and smaller (as RobotParameters.perturbed).
            self.radius_bases = [
                ReducedDynamics(
                    Robot(self.params.perturbed(ball_radius=e)).dynamics, custom, parameters=p
                )
                for e in (robust.ball_radius, -robust.ball_radius)
                if robust.ball_radius > 0
            ]
        ncons = len(_constraint_names(cons, True))
        self.cobyla_constraints = [
            {
                "type": "ineq",
                "fun": (
                    lambda z, i=i: _padded(_constraint_values(self.metrics_at(z), cons), ncons)[i]
                ),
            }
            for i in range(ncons)
        ]

    def _robust_metrics(self, z: FloatArray, rset: MismatchSet) -> dict[str, float]:
        n, e = self.n, rset.launch_error
        launches = [float(z[n]), float(z[n]) * (1 - e), float(z[n]) * (1 + e)]
        per_plant = [plant_margins(b.with_parameters(z[:n]), launches) for b in self.plant_bases]
        m = worst_case([mm for pm in per_plant for mm in pm])
        reason = self._no_orbit_reason(z, per_plant, launches, rset)
        if reason is not None:
            self.reasons[tuple(np.round(z, 12))] = reason
        if "friction" in m and self.radius_bases:
            bases = [self.plant_bases[0], *self.radius_bases]
            orbits = [plant_orbit(b.with_parameters(z[:n]), float(z[n])) for b in bases]
            nominal = orbits[0]
            if nominal is not None and all(o is not None for o in orbits):
                gap = max(hold_gap(nominal, o) for o in orbits[1:] if o is not None)
                m["hold_gap"] = gap / float(np.max(nominal[1]))
        if m["alpha_min"] > 0 and self.cons.pattern:
            m["pattern"] = float(
                _thesis_pattern(find_equilibria(self.base.with_parameters(z[:n]), 0.0))
            )
        return m

    def where(self, z: FloatArray) -> str:
        """The candidate ``z`` in words: its coefficients and launch speed."""
        coef = ", ".join(f"{v:.4g}" for v in z[: self.n])
        name = "c" if self.family == "sine" else "coefficients"
        return f"{name} = {coef}, launch {float(z[self.n]):.4g} rad/s"

    def _no_orbit_reason(
        self,
        z: FloatArray,
        per_plant: list[list[dict[str, float]]],
        launches: list[float],
        rset: MismatchSet,
    ) -> str | None:
        """Why the robust candidate ``z`` has no rolling orbit on every plant and launch
        (``None`` if it has one): the first plant that has none, named."""
        errors = rset.errors()
        for i, pm in enumerate(per_plant):
            plant = _plant_name(errors[i], i, len(per_plant))
            for launch, mm in zip(launches, pm, strict=True):
                if mm["alpha_min"] <= 0:
                    return (
                        f"the VHC is singular (alpha_min = {mm['alpha_min']:.3g} <= 0) on "
                        f"{plant} at {self.where(z)}"
                    )
                if "friction" not in mm:
                    need = mm.get("min_launch_speed", math.nan)
                    return (
                        f"the launch {launch:.4g} rad/s does not roll one way on {plant} "
                        f"(it needs more than {need:.4g} rad/s) at {self.where(z)}"
                    )
        return None

    def metrics_at(self, z: FloatArray) -> dict[str, float]:
        key = tuple(np.round(z, 12))
        if key not in self.cache:
            if self.robust is None:
                m = evaluate_design(self.base.with_parameters(z[: self.n]), float(z[self.n]))[0]
                reason = _nominal_no_orbit_reason(m, float(z[self.n]))
                if reason is not None:
                    self.reasons[key] = f"{reason} at {self.where(z)}"
            else:
                m = self._robust_metrics(z, self.robust)
            self.cache[key] = {k: _rounded(float(v)) for k, v in m.items()}
            if self.progress is not None:
                self.progress(len(self.cache))
        return self.cache[key]

    def fun(self, z: FloatArray) -> float:
        # Penalize the objective outside the region with an orbit so COBYLA's merit
        # stays finite.
        m = self.metrics_at(z)
        if "friction" not in m or not math.isfinite(m["friction"]):
            return 10.0
        return _objective_value(self.objective, m, self.cons.weights)

    def scan(self, s: FloatArray) -> list[tuple[bool, float, FloatArray]]:
        """The coarse scan at coefficients ``s``: ``(feasible, value, z)`` at each launch
        margin above the minimal launch speed (``value`` is the objective if feasible,
        the largest violation otherwise)."""
        if self.robust is None:
            try:
                vmin = _rounded(minimal_launch_speed(self.base.with_parameters(s), 0.0))
            except VHCError:
                vmin = 0.0  # singular: no launch rolls (metrics_at records why)
        else:
            # The slowest launch of the slowest-to-start plant must still roll (a launch
            # at rest never rolls: only the plant's own metrics are computed).
            worst = max(
                plant_margins(b.with_parameters(s), [0.0])[0].get("min_launch_speed", 0.0)
                for b in self.plant_bases
            )
            vmin = _rounded(worst / (1 - self.robust.launch_error))
        out = []
        for margin in LAUNCH_MARGINS:
            zc = np.append(s, vmin + margin)
            vals_c = _constraint_values(self.metrics_at(zc), self.cons)
            ok_c = all(v >= 0 for v in vals_c)
            out.append((ok_c, self.fun(zc) if ok_c else -min(vals_c), zc))
        return out

    def feasible(self, z: FloatArray) -> bool:
        m = self.metrics_at(z)
        return "friction" in m and all(v >= -1e-6 for v in _constraint_values(m, self.cons))

    def on_grid(self, z: FloatArray) -> FloatArray:
        """The grid point nearest ``z``, as :meth:`refine_on_grid` writes it (the same
        bits for the same index)."""
        steps = np.array([GRID_STEP_COEFFICIENT] * self.n + [GRID_STEP_LAUNCH])
        per_unit = np.rint(1.0 / steps)
        idx = np.rint(np.asarray(z, dtype=float) / steps).astype(np.int64)
        return np.asarray(idx / per_unit, dtype=float)

    def candidates(
        self, optimum: FloatArray, ends: list[FloatArray]
    ) -> list[tuple[str, FloatArray]]:
        """Admissible grid points besides ``optimum`` (:class:`DesignCandidate`), as
        ``(source, z)``: each feasible COBYLA end of ``ends`` (in start order) refined
        on the grid, then the least-friction admissible point of the evaluations made
        so far rounded to its grid point (the first of :data:`CANDIDATE_SNAP_TRIES`
        that is admissible there). Points already listed are skipped."""
        seen = {tuple(self.on_grid(optimum))}
        out: list[tuple[str, FloatArray]] = []

        def add(source: str, zg: FloatArray) -> bool:
            key = tuple(zg)
            if key in seen or not self.feasible(zg):
                return False
            seen.add(key)
            out.append((source, zg))
            return True

        for k, zs in enumerate(ends):
            if self.feasible(zs):
                add(f"COBYLA start {k + 1}", self.refine_on_grid(zs)[0])
        # The evaluations so far, ordered by friction need, then by the point (a total
        # order: the same choice whatever order the cache was filled in).
        admissible = sorted(
            (m["friction"], key)
            for key, m in list(self.cache.items())
            if "friction" in m and all(v >= -1e-6 for v in _constraint_values(m, self.cons))
        )
        for _, key in admissible[:CANDIDATE_SNAP_TRIES]:
            if add("least friction", self.on_grid(np.asarray(key, dtype=float))):
                break
        return out

    def refine_on_grid(self, z: FloatArray) -> tuple[FloatArray, int]:
        """The grid point (multiples of :data:`GRID_STEP_COEFFICIENT` and
        :data:`GRID_STEP_LAUNCH`) reached from ``z`` by moves to the best feasible
        neighbour that improves the objective by more than :data:`GRID_IMPROVEMENT`,
        and the number of moves. ``z`` itself snaps to its nearest grid point first;
        if that one is infeasible (``z`` on an active constraint), to its best feasible
        neighbour. Grid points are ``index / (1 / step)`` with integer indices, so the same
        index gives the same bits everywhere (the steps must be 1 / an integer)."""
        steps = np.array([GRID_STEP_COEFFICIENT] * self.n + [GRID_STEP_LAUNCH])
        # index / (1 / step), both exact in binary, is the double nearest the decimal
        # grid value (index * step is not: 2910 * 1e-4 = 0.29100000000000004).
        per_unit = np.rint(1.0 / steps)
        dims = steps.size
        if dims <= GRID_FULL_NEIGHBOURHOOD:
            offsets = [np.array(o) for o in product((-1, 0, 1), repeat=dims) if any(o)]
        else:
            eye = np.eye(dims, dtype=np.int64)
            offsets = [sgn * eye[i] for i in range(dims) for sgn in (-1, 1)]

        def at(idx: NDArray[np.int64]) -> FloatArray:
            return np.asarray(idx / per_unit, dtype=float)

        def best_neighbour(idx: NDArray[np.int64], bar: float) -> NDArray[np.int64] | None:
            found: tuple[float, NDArray[np.int64]] | None = None
            for off in offsets:
                cand = idx + off
                zc = at(cand)
                if not self.feasible(zc):
                    continue
                v = self.fun(zc)
                if v < bar and (found is None or v < found[0]):
                    found = (v, cand)
            return None if found is None else found[1]

        idx = np.rint(np.asarray(z, dtype=float) / steps).astype(np.int64)
        if not self.feasible(at(idx)):
            first = best_neighbour(idx, math.inf)
            if first is None:
                return np.asarray(z, dtype=float), 0  # no feasible grid point next to it
            idx = first
        moves = 0
        while moves < GRID_MAX_MOVES:
            v = self.fun(at(idx))
            nxt = best_neighbour(idx, v - GRID_IMPROVEMENT * max(abs(v), 1e-12))
            if nxt is None:
                break
            idx, moves = nxt, moves + 1
        return at(idx), moves

    def cobyla(self, z0: FloatArray, max_evaluations: int) -> tuple[FloatArray, int, str]:
        """COBYLA from ``z0``: its end point, status and message."""
        res = minimize(
            self.fun,
            z0,
            method="COBYLA",
            constraints=self.cobyla_constraints,
            options={
                "maxiter": max_evaluations,
                "rhobeg": 0.05,
                "tol": COBYLA_TOL_HOLD if self.objective == "hold" else COBYLA_TOL,
            },
        )
        return np.asarray(res.x, dtype=float), int(res.status), str(res.message)


# The problem a worker process builds once for the tasks of one design (the plants'
# models take a second or two to build).
_WORKER_PROBLEM: list[tuple[tuple[Any, ...], _Problem]] = []


def _design_task(key: tuple[Any, ...], method: str, args: tuple[Any, ...]) -> tuple[Any, Any]:
    """``problem.<method>(*args)`` in a worker and the metrics it computed (with the
    reasons of those without a rolling orbit)."""
    from butterfly_robot.model.robot import Robot

    if not _WORKER_PROBLEM or _WORKER_PROBLEM[0][0] != key:
        params, family, harmonics, objective, cons, robust = key
        prob = _Problem(Robot(params).dynamics, family, harmonics, objective, cons, robust)
        _WORKER_PROBLEM[:] = [(key, prob)]
    prob = _WORKER_PROBLEM[0][1]
    before = set(prob.cache)
    out = getattr(prob, method)(*args)
    new = {k: v for k, v in prob.cache.items() if k not in before}
    return out, (new, {k: prob.reasons[k] for k in new if k in prob.reasons})


def _in_tasks(
    prob: _Problem,
    method: str,
    calls: list[Any],
    executor: Executor | None,
) -> list[Any]:
    """``prob.<method>`` for each of ``calls`` (one argument or a tuple of them) as tasks
    (:func:`butterfly_robot.cluster.run_tasks`); their metrics join ``prob``'s cache."""
    from butterfly_robot.cluster import run_tasks

    # What a worker needs to build the same problem (_design_task).
    key = (prob.params, prob.family, prob.harmonics, prob.objective, prob.cons, prob.robust)
    tasks = [(key, method, c if isinstance(c, tuple) else (c,)) for c in calls]
    out = run_tasks(_design_task, tasks, executor=executor)
    if out.lost:
        raise RuntimeError(
            f"{len(out.lost)} of the design's {len(tasks)} tasks lost their worker every "
            "time they ran; run the design in one process (parallel=False)"
        )
    results = []
    for res, (new, reasons) in out.results:
        prob.reasons.update({k: v for k, v in reasons.items() if k not in prob.cache})
        prob.cache.update({k: v for k, v in new.items() if k not in prob.cache})
        results.append(res)
    if prob.progress is not None:
        prob.progress(len(prob.cache))
    return results


def design_vhc(
    dynamics: Dynamics,
    family: str = "sine",
    objective: str = "friction",
    constraints: DesignConstraints | None = None,
    *,
    harmonics: int = 2,
    starts: list[NDArray[np.float64]] | None = None,
    max_evaluations: int = 300,
    robust: MismatchSet | None = None,
    progress: Callable[[int], None] | None = None,
    parallel: bool = False,
    executor: Executor | None = None,
    candidates: bool = False,
) -> DesignResult:
    """Optimize a VHC family and the launch speed for ``objective`` under ``constraints``.

    The objectives are maxima over the orbit and have several local optima. A coarse
    pre-scan evaluates ``starts`` (coefficient vectors; default: eight spread over the
    family's usual range), each at three launch margins above its minimal speed. COBYLA
    then runs from the two best feasible points of the scan (or from the least
    infeasible ones), and the best feasible end point is kept.

    With ``robust`` (a :class:`~butterfly_robot.planning.robust.MismatchSet`), every
    metric is the worst over the set's plants, each on its own reduced dynamics, and
    over the launches ``(1 - e, 1, 1 + e)`` times the launch speed (``e`` the set's
    ``launch_error``): the objective is the worst plant's, and each constraint must
    hold on every plant (:func:`~butterfly_robot.planning.robust.plant_margins`).
    ``progress(evaluations)`` is called after each new evaluation.

    With ``parallel=True`` the scan (one task per start) and the COBYLA runs (one task
    each) go to ``executor`` (default a local process pool;
    :func:`butterfly_robot.cluster.run_tasks`). Every task evaluates its own
    candidates; their caches are merged afterwards, so the result, its evaluation count
    included, is the serial one (progress then only counts the merges).

    With ``candidates=True`` the result also lists other admissible motions on the
    grid (:attr:`DesignResult.candidates`, :meth:`_Problem.candidates`): the other
    COBYLA end refined as the optimum is, and the least-friction admissible point the
    search evaluated. They cost a few evaluations more, which ``evaluations`` and the
    message do not count (those describe the search, the same either way).

    Returns a :class:`DesignResult`; an infeasible request ends with ``success=False``
    and a message that names the violated constraints, not with an exception.
    """
    if objective not in OBJECTIVES:
        raise ValueError(f"`objective` must be one of {OBJECTIVES}, got {objective!r}")
    if objective == "hold" and robust is None:
        raise ValueError(
            "`objective` 'hold' compares the plants of a mismatch set: pass `robust` "
            "(design-vhc --robust)"
        )
    max_evaluations = integer(
        "max_evaluations",
        max_evaluations,
        lo=MIN_EVALUATIONS,
        error=ValueError,
        label="`max_evaluations` (--max-evaluations)",
    )
    harmonics = integer(
        "harmonics", harmonics, lo=1, hi=8, error=ValueError, label="`harmonics` (--harmonics)"
    )
    cons = constraints if constraints is not None else DesignConstraints()
    prob = _Problem(dynamics, family, harmonics, objective, cons, robust, progress)
    n, base, build, cache = prob.n, prob.base, prob.build, prob.cache
    metrics_at, fun = prob.metrics_at, prob.fun
    if starts is None:
        starts = [prob.x0 * s for s in np.linspace(0.2, 2.0, 8)]
    starts = [np.asarray(s, dtype=float) for s in starts]
    if parallel and len(starts) > 1:
        scan = [e for part in _in_tasks(prob, "scan", starts, executor) for e in part]
    else:
        scan = [e for s in starts for e in prob.scan(s)]
    scan.sort(key=lambda e: (not e[0], e[1]))
    firsts = [(z0, max_evaluations) for _, _, z0 in scan[:COBYLA_STARTS]]
    if parallel and len(firsts) > 1:
        ends = _in_tasks(prob, "cobyla", firsts, executor)
    else:
        ends = [prob.cobyla(*a) for a in firsts]
    best: tuple[float, FloatArray, str, bool] | None = None
    z = scan[0][2]
    for zs, status, message in ends:
        if prob.feasible(zs) and (best is None or fun(zs) < best[0]):
            # COBYLA's status 2: it used its whole budget before reaching its tolerance.
            best = (fun(zs), zs, message, status != 2)
        z = zs if best is None else best[1]
    grid_note = ""
    if best is not None:
        z, moves = prob.refine_on_grid(best[1])
        if not prob.feasible(z):
            z = best[1]
            grid_note = "; NOT ON THE GRID: no feasible grid point next to COBYLA's end"
        else:
            grid_note = (
                f"; on the grid of {GRID_STEP_COEFFICIENT:g} in the coefficients and "
                f"{GRID_STEP_LAUNCH:g} rad/s in the launch ({moves} moves from COBYLA's end"
                + (", stopped at the bound on moves)" if moves >= GRID_MAX_MOVES else ")")
            )
    m = metrics_at(z)
    vals = _constraint_values(m, cons)
    feasible = best is not None
    names = _constraint_names(cons, "friction" in m)
    if not feasible:
        # Name what blocks the least infeasible candidate that had a rolling orbit.
        with_orbit = [(k, mm) for k, mm in cache.items() if "friction" in mm]
        if with_orbit:
            key, m = max(with_orbit, key=lambda e: min(_constraint_values(e[1], cons)))
            z = np.asarray(key, dtype=float)
            vals = _constraint_values(m, cons)
            names = _constraint_names(cons, True)
            bad = [
                f"{nm} ({_violation(nm, m, cons)})"
                for nm, v in zip(names, vals, strict=False)
                if v < -1e-6
            ]
            why = (
                f"no motion of the {family} family keeps the margins: "
                + "; ".join(bad)
                + f" at the least infeasible candidate ({prob.where(z)})"
            )
        else:
            # No candidate rolls (on every plant): say why, at the scan's best candidate.
            reason = prob.reasons.get(tuple(np.round(z, 12)))
            if reason is None and prob.reasons:
                reason = next(iter(prob.reasons.values()))
            why = (
                f"no motion of the {family} family has a rolling orbit"
                + (" on every plant of the mismatch set" if robust is not None else "")
                + f" among the {len(cache)} candidates"
                + (f"; e.g. {reason}" if reason else "")
            )
        return DesignResult(
            False,
            "no feasible design found: " + why + " (relax the constraints or change the family)",
            family,
            None,
            float(z[n]),
            objective,
            math.nan,
            m,
            len(cache),
            cons,
            robust=robust,
        )
    # Report the optimum on a fine grid: the objectives are peaks over the orbit. A
    # robust design reports its worst plant (the nominal one's exact metrics are in the
    # plan of the design).
    if robust is None:
        m = evaluate_design(base.with_parameters(z[:n]), float(z[n]), REPORT_POINTS)[0]
    else:
        m = metrics_at(z)
    converged = best[3] if best else False
    note = (
        ""
        if converged
        else "; NOT CONVERGED: COBYLA used its evaluation budget before its tolerance "
        "(raise --max-evaluations)"
    )
    evaluations = len(cache)
    others: tuple[DesignCandidate, ...] = ()
    if candidates:
        points = prob.candidates(z, [e[0] for e in ends])
        others = tuple(
            sorted(
                (
                    DesignCandidate(
                        source, build(zc[:n]), float(zc[n]), fun(zc), dict(metrics_at(zc))
                    )
                    for source, zc in points
                ),
                key=lambda c: c.value,
            )
        )
    return DesignResult(
        True,
        f"best of {COBYLA_STARTS} COBYLA runs after {evaluations} evaluations "
        f"({best[2] if best else ''}){grid_note}{note}",
        family,
        build(z[:n]),
        float(z[n]),
        objective,
        _objective_value(objective, m, cons.weights),
        m,
        evaluations,
        cons,
        converged,
        robust,
        others,
    )


def _plant_name(errors: FloatArray, index: int, count: int) -> str:
    """A plant of a mismatch set in words: "the nominal plant" or its relative errors."""
    if not np.any(errors):
        return "the nominal plant"
    names = ("ball mass", "ball radius", "ball inertia", "frame inertia")
    errs = ", ".join(f"{nm} {100 * e:+.3g} %" for nm, e in zip(names, errors, strict=True) if e)
    return f"plant {index + 1} of {count} ({errs})"


def _nominal_no_orbit_reason(m: dict[str, float], launch: float) -> str | None:
    """Why a candidate of a nominal design has no rolling orbit (``None`` if it has one)."""
    if "friction" in m:
        return None
    if m["alpha_min"] <= 0:
        return f"the VHC is singular (alpha_min = {m['alpha_min']:.3g} <= 0)"
    need = m.get("min_launch_speed", math.nan)
    if launch <= need:
        return f"the launch is below the minimal launch speed {need:.4g} rad/s"
    return "the orbit through the launch could not be computed"


def _violation(name: str, m: dict[str, float], cons: DesignConstraints) -> str:
    """One violated constraint with its numbers (the worst plant's, if robust)."""
    if name == "|u| <= torque limit" and cons.torque_limit is not None:
        return (
            f"torque {m['torque']:.3g} N m, {m['torque'] / cons.torque_limit:.2g} times the "
            f"limit {cons.torque_limit:.3g} N m"
        )
    if name == "mu <= mu_max" and cons.mu_max is not None:
        return f"friction need {m['friction']:.3g} above mu_max = {cons.mu_max:.3g}"
    if name == "varphi_dot >= speed margin":
        return (
            f"slowest ball speed {m['speed_min']:.3g} rad/s below the speed margin "
            f"{cons.speed_margin:.3g} rad/s"
        )
    if name == "F_n >= margin":
        return (
            f"smallest normal force {m['normal_force_min']:.3g} N below the margin "
            f"{cons.normal_force_margin:.3g} N"
        )
    if name == "alpha >= margin":
        return f"alpha_min = {m['alpha_min']:.3g} not above the margin {cons.alpha_margin:.3g}"
    if name == "centre/saddle pattern":
        return "no centre/saddle pattern (the ball would not roll over the saddles)"
    if name == "period >= period_min" and cons.period_min is not None:
        return f"period {m['period']:.3g} s below period_min = {cons.period_min:.3g} s"
    if name == "period <= period_max" and cons.period_max is not None:
        return f"period {m['period']:.3g} s above period_max = {cons.period_max:.3g} s"
    return name


def _padded(vals: list[float], n: int) -> list[float]:
    # Without an orbit there are fewer constraints; repeat the no-orbit penalty.
    return vals + [NO_ORBIT] * (n - len(vals)) if len(vals) < n else vals[:n]


def _constraint_names(cons: DesignConstraints, has_orbit: bool) -> list[str]:
    names = ["alpha >= margin"]
    if cons.pattern:
        names.append("centre/saddle pattern")
    if not has_orbit:
        return [*names, "a rolling orbit (launch above the minimal speed)"]
    names += ["varphi_dot >= speed margin", "F_n >= margin"]
    if cons.mu_max is not None:
        names.append("mu <= mu_max")
    if cons.torque_limit is not None:
        names.append("|u| <= torque limit")
    if cons.period_min is not None:
        names.append("period >= period_min")
    if cons.period_max is not None:
        names.append("period <= period_max")
    return names
