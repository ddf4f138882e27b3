r"""Feasibility of a VHC: the thesis' "guide to a valid solution" (4.2.2) as code.

* ``alpha`` over a period: its extrema and the points where it vanishes (there the
  reduced dynamics are singular and ``beta/alpha``, ``gamma/alpha`` are unbounded).
* Equilibria: every zero of ``gamma`` over a period, found by bracketing and Brent's
  method, classified by the linearization ``delta_dd = -(gamma'/alpha) delta``:
  a centre (eigenvalues ``+-i sqrt(gamma'/alpha)``) if ``gamma'/alpha > 0``, a saddle
  (``+-sqrt(-gamma'/alpha)``) otherwise.
* Minimal launch speed for one-directional rolling: on the level set through
  ``(varphi0, varphi_dot0)``, ``varphi_dot^2 = exp(-psi)(varphi_dot0^2 - F)``; it stays
  positive over a period iff ``varphi_dot0^2 > max F``, the maximum being reached at a
  saddle (``dF/dvarphi = 0`` where ``gamma = 0``): the separatrix.

Closed form at symmetric equilibria. Where the ball is on top of the world
(``Theta(varphi) = varphi``) and the path is perpendicular to the radius,
``gamma' = m g r (Theta' - r kappa)`` with ``r = |rho|`` and ``kappa`` the signed
curvature of the ball-centre path: a centre iff ``Theta' > r kappa``. As ``R -> 0`` on the
butterfly this is the thesis' eq. 4.29 (``r kappa = (a - 5b)/(a - b)`` at ``n pi``,
``(a + 5b)/(a + b)`` at odd multiples of ``pi/2``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import NDArray
from scipy.optimize import brentq, minimize_scalar

from butterfly_robot._checks import integer
from butterfly_robot.model.dynamics import Dynamics
from butterfly_robot.model.shapes import Butterfly
from butterfly_robot.planning.reduced import ReducedDynamics
from butterfly_robot.planning.vhc import CustomVHC

__all__ = [
    "Equilibrium",
    "FeasibilityReport",
    "SineInterval",
    "analyze",
    "find_equilibria",
    "minimal_launch_speed",
    "sine_admissible_interval",
    "symmetric_point_threshold",
]

FloatArray = NDArray[np.float64]

#: Grid points per period for bracketing zeros of alpha and gamma.
SCAN_POINTS = 4096


@dataclass(frozen=True)
class Equilibrium:
    """An equilibrium of the reduced dynamics.

    ``kind`` is ``"centre"`` or ``"saddle"``; ``eigenvalues`` of the linearization (1/s).
    """

    varphi: float
    kind: str
    eigenvalues: tuple[complex, complex]
    alpha: float
    gamma_prime: float

    def to_dict(self) -> dict[str, Any]:
        return {
            "varphi_rad": self.varphi,
            "kind": self.kind,
            "eigenvalues": [[e.real, e.imag] for e in self.eigenvalues],
        }


@dataclass(frozen=True)
class FeasibilityReport:
    """Answer of the feasibility analysis of one VHC at one launch (see module doc).

    Attributes
    ----------
    period_varphi : float
        Period of alpha, beta, gamma in varphi (rad): pi for symmetric frames.
    alpha_min, alpha_max : float
        Over one period (kg m^2).
    singular_points : tuple of float
        varphi (rad) where alpha vanishes.
    equilibria : tuple of Equilibrium
    thesis_pattern : bool
        Exactly a centre at ``n pi`` and a saddle at odd multiples of ``pi/2`` per period
        (the pattern of thesis eq. 4.29 and Fig. 4.9).
    min_launch_speed : float
        Smallest ``|varphi_dot0|`` (rad/s) at ``varphi0`` that rolls one way.
    rolls_one_way : bool
        Whether the given launch rolls one way (``varphi_dot`` never vanishes).
    psi_period : float
        ``int 2 beta/alpha`` over a period; 0 when every rolling orbit is periodic.
    """

    varphi0: float
    varphi_dot0: float
    period_varphi: float
    alpha_min: float
    alpha_max: float
    singular_points: tuple[float, ...]
    equilibria: tuple[Equilibrium, ...]
    thesis_pattern: bool
    min_launch_speed: float
    rolls_one_way: bool
    psi_period: float
    notes: tuple[str, ...] = field(default=())

    @property
    def alpha_positive(self) -> bool:
        return self.alpha_min > 0 and not self.singular_points

    def to_dict(self) -> dict[str, Any]:
        return {
            "alpha_min": self.alpha_min,
            "alpha_max": self.alpha_max,
            "singular_points_rad": list(self.singular_points),
            "equilibria": [e.to_dict() for e in self.equilibria],
            "thesis_pattern": self.thesis_pattern,
            "min_launch_speed_rad_s": self.min_launch_speed,
            "rolls_one_way": self.rolls_one_way,
            "psi_period": self.psi_period,
        }

    def __str__(self) -> str:
        lines = [
            f"alpha over a period: [{self.alpha_min:.4g}, {self.alpha_max:.4g}] kg m^2"
            + ("" if self.alpha_positive else "  (SINGULAR)"),
        ]
        for v in self.singular_points:
            lines.append(f"  alpha = 0 at varphi = {v:.6f} rad")
        lines.append(f"equilibria per period ({len(self.equilibria)}):")
        for e in self.equilibria:
            ev = ", ".join(f"{z.real:+.4g}{z.imag:+.4g}j" for z in e.eigenvalues)
            lines.append(f"  varphi = {e.varphi:+.6f} rad  {e.kind:<6}  eigenvalues {ev} 1/s")
        lines.append(
            f"thesis pattern (centres at n pi, saddles at odd pi/2): {self.thesis_pattern}"
        )
        lines.append(
            f"minimal launch speed at varphi0 = {self.varphi0:g} rad: "
            f"{self.min_launch_speed:.9g} rad/s; launch {self.varphi_dot0:g} rad/s "
            + ("rolls one way" if self.rolls_one_way else "oscillates")
        )
        lines.extend(f"note: {n}" for n in self.notes)
        return "\n".join(lines)


def _scan(reduced: ReducedDynamics, varphi0: float, points: int) -> dict[str, FloatArray]:
    geo = reduced.dynamics.geometry
    phi0 = float(geo.phi_from_varphi(varphi0))
    phi1 = float(geo.phi_from_varphi(varphi0 + reduced.period))
    # Half-step offset so that symmetric roots (often at varphi0) do not sit on grid points.
    h = (phi1 - phi0) / points
    phi: FloatArray = phi0 + h * (np.arange(points + 1, dtype=float) + 0.5)
    out = reduced.coefficients_phi(phi)
    out["phi"] = phi
    return out


def _roots(reduced: ReducedDynamics, key: str, scan: dict[str, FloatArray]) -> list[float]:
    vals = scan[key]
    phi = scan["phi"]
    roots = []
    for i in np.nonzero(np.sign(vals[:-1]) * np.sign(vals[1:]) < 0)[0]:

        def f(p: float) -> float:
            return float(reduced.coefficients_phi(np.array(p))[key])

        roots.append(brentq(f, phi[i], phi[i + 1], xtol=1e-15, rtol=1e-15, maxiter=200))
    return roots


def find_equilibria(
    reduced: ReducedDynamics, varphi0: float = 0.0, scan: dict[str, FloatArray] | None = None
) -> tuple[Equilibrium, ...]:
    """All zeros of gamma in one period starting near ``varphi0``, classified.

    ``scan`` is the coefficient scan of that period when the caller has it already.
    """
    if scan is None:
        scan = _scan(reduced, varphi0, SCAN_POINTS)
    eqs = []
    for phi in _roots(reduced, "gamma", scan):
        c = reduced.coefficients_phi(np.array(phi))
        a, gp = float(c["alpha"]), float(c["gamma_prime"])
        lam2 = -gp / a
        if lam2 < 0:
            w = math.sqrt(-lam2)
            kind, ev = "centre", (complex(0, w), complex(0, -w))
        else:
            w = math.sqrt(lam2)
            kind, ev = "saddle", (complex(w, 0), complex(-w, 0))
        eqs.append(Equilibrium(float(c["varphi"]), kind, ev, a, gp))
    return tuple(sorted(eqs, key=lambda e: e.varphi))


def _thesis_pattern(eqs: tuple[Equilibrium, ...]) -> bool:
    if len(eqs) != 2:
        return False
    ok = True
    for e in eqs:
        k = round(e.varphi / (math.pi / 2))
        on_grid = abs(e.varphi - k * math.pi / 2) < 1e-7
        expected = "centre" if k % 2 == 0 else "saddle"
        ok = ok and on_grid and e.kind == expected and e.alpha > 0
    return ok


def minimal_launch_speed(reduced: ReducedDynamics, varphi0: float, direction: int = 1) -> float:
    """Smallest ``|varphi_dot0|`` (rad/s) at ``varphi0`` for rolling one way.

    ``direction`` is +1 (``varphi`` increasing) or -1. Computed from the maximum of
    ``F`` over a period (the separatrix through the saddle), not by trial.
    """
    if direction not in (1, -1):
        raise ValueError(f"`direction` must be +1 or -1, got {direction!r}")
    iom = reduced.integral_of_motion(varphi0, 0.0)
    per = reduced.period
    v = varphi0 + direction * np.linspace(0.0, per, 2049)
    _, f = iom.psi_and_f(v)
    # Moving backwards, Y(v) = exp(-psi)(Y0 - F(v)) holds with the same F.
    i = int(np.argmax(f))
    lo, hi = v[max(i - 1, 0)], v[min(i + 1, len(v) - 1)]
    res = minimize_scalar(
        lambda x: -float(iom.psi_and_f(np.array(x))[1]),
        bounds=(min(lo, hi), max(lo, hi)),
        method="bounded",
        options={"xatol": 1e-12},
    )
    fmax = max(float(f[i]), -float(res.fun))
    return math.sqrt(fmax) if fmax > 0 else 0.0


def analyze(reduced: ReducedDynamics, varphi0: float, varphi_dot0: float) -> FeasibilityReport:
    """Feasibility report of ``reduced`` (one VHC on one robot) for a launch."""
    scan = _scan(reduced, varphi0, SCAN_POINTS)
    alpha = scan["alpha"]
    singular = tuple(float(reduced.dynamics.geometry.g(p)) for p in _roots(reduced, "alpha", scan))
    eqs = find_equilibria(reduced, varphi0, scan)
    notes: list[str] = []
    if singular:
        notes.append("alpha vanishes: beta/alpha and gamma/alpha are unbounded there")
        return FeasibilityReport(
            varphi0,
            varphi_dot0,
            reduced.period,
            float(np.min(alpha)),
            float(np.max(alpha)),
            singular,
            eqs,
            False,
            math.nan,
            False,
            math.nan,
            tuple(notes),
        )
    direction = 1 if varphi_dot0 >= 0 else -1
    vmin = minimal_launch_speed(reduced, varphi0, direction)
    iom = reduced.integral_of_motion(varphi0, varphi_dot0)
    if abs(iom.psi_period) > 1e-9:
        notes.append(
            f"psi over a period is {iom.psi_period:.3g}: rolling orbits are not all periodic"
        )
    return FeasibilityReport(
        varphi0=varphi0,
        varphi_dot0=varphi_dot0,
        period_varphi=reduced.period,
        alpha_min=float(np.min(alpha)),
        alpha_max=float(np.max(alpha)),
        singular_points=singular,
        equilibria=eqs,
        thesis_pattern=_thesis_pattern(eqs),
        min_launch_speed=vmin,
        rolls_one_way=abs(varphi_dot0) > vmin,
        psi_period=iom.psi_period,
        notes=tuple(notes),
    )


def symmetric_point_threshold(dynamics: Dynamics, varphi: float) -> float:
    """``r kappa`` of the ball-centre path at ``varphi`` (see the module doc).

    An equilibrium at a symmetric point with the ball on top is a centre iff
    ``Theta'(varphi) > r kappa``. ``kappa`` is signed: negative where the path is concave.
    """
    geo = dynamics.geometry
    phi = geo.phi_from_varphi(varphi)
    rho = geo.ball_centre(phi)
    kvec = geo.path_curvature(phi)
    # Positive curvature bends towards the frame centre, i.e. against rho.
    return float(-np.dot(kvec, rho))


@dataclass(frozen=True)
class SineInterval:
    """Admissible ``c`` of the sine family ``Theta = varphi - c sin(2 varphi)``.

    Attributes
    ----------
    intervals : tuple of (float, float)
        Sub-intervals of the scanned range where alpha > 0 at the equilibria and the
        thesis pattern holds (boundaries refined to ``tol``).
    exact_bounds : (float, float)
        Closed form with the exact geometry: ``(1 - r kappa(0))/2 > c`` and
        ``c < (r kappa(pi/2) - 1)/2``, given as ``(lower, upper)`` of the pattern condition
        (the lower bound comes from the centre condition at 0 and is ``-inf`` if none).
    thesis_bounds : (float, float) or None
        Thesis eq. 4.29 (``R -> 0``), for butterfly frames only.
    """

    c_range: tuple[float, float]
    intervals: tuple[tuple[float, float], ...]
    exact_bounds: tuple[float, float]
    thesis_bounds: tuple[float, float] | None
    c_grid: FloatArray
    admissible: NDArray[np.bool_]

    def to_dict(self) -> dict[str, Any]:
        return {
            "c_range": list(self.c_range),
            "admissible_intervals": [list(iv) for iv in self.intervals],
            "exact_closed_form_bounds": list(self.exact_bounds),
            "thesis_eq_4_29_bounds": (
                list(self.thesis_bounds) if self.thesis_bounds is not None else None
            ),
        }


#: Largest number of scan points of :func:`sine_admissible_interval` (about 0.1 s each;
#: the closed form gives the bound exactly, the scan only confirms it).
SCAN_POINTS_MAX = 401


def sine_admissible_interval(
    dynamics: Dynamics,
    c_range: tuple[float, float] = (0.0, 0.6),
    points: int = 61,
    tol: float = 1e-6,
) -> SineInterval:
    """Scan the sine family over ``c_range`` (thesis Fig. 4.4) for the actual shape.

    The model is built once with a symbolic ``c``; each ``c`` costs one scan of the period.
    """
    lo, hi = (float(c) for c in c_range)
    if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
        raise ValueError(f"`c_range` must be two finite numbers lo < hi, got {c_range!r}")
    points = integer("points", points, lo=2, hi=SCAN_POINTS_MAX, error=ValueError)
    c_sym = ca.SX.sym("c")
    base = ReducedDynamics(
        dynamics, CustomVHC(lambda v: v - c_sym * ca.sin(2 * v), name="sine"), parameters=c_sym
    )

    def ok(c: float) -> bool:
        rd = base.with_parameters([c])
        eqs = find_equilibria(rd, 0.0)
        return _thesis_pattern(eqs)

    grid = np.linspace(lo, hi, points)
    flags = np.array([ok(c) for c in grid])
    intervals = []
    i = 0
    while i < len(grid):
        if flags[i]:
            j = i
            while j + 1 < len(grid) and flags[j + 1]:
                j += 1
            left = grid[i] if i == 0 else _bisect(ok, grid[i - 1], grid[i], tol)
            right = grid[j] if j == len(grid) - 1 else _bisect(ok, grid[j + 1], grid[j], tol)
            intervals.append((float(left), float(right)))
            i = j + 1
        else:
            i += 1
    t0 = symmetric_point_threshold(dynamics, 0.0)
    t1 = symmetric_point_threshold(dynamics, math.pi / 2)
    # centre at 0: 1 - 2c > t0  -> c < (1 - t0)/2 ; saddle at pi/2: 1 + 2c < t1 -> c < (t1 - 1)/2
    upper = min((1 - t0) / 2, (t1 - 1) / 2)
    shape = dynamics.params.shape
    thesis = None
    if isinstance(shape, Butterfly):
        a, b = shape.a, shape.b
        thesis = (-math.inf, min((1 - (a - 5 * b) / (a - b)) / 2, ((a + 5 * b) / (a + b) - 1) / 2))
    return SineInterval((lo, hi), tuple(intervals), (-math.inf, upper), thesis, grid, flags)


def _bisect(pred: Any, bad: float, good: float, tol: float) -> float:
    while abs(good - bad) > tol:
        mid = 0.5 * (bad + good)
        if pred(mid):
            good = mid
        else:
            bad = mid
    return good
