r"""Robust motion design: margins that hold on every plant of a mismatch set.

The real robot is not the model: its ball mass, ball radius, ball inertia and frame
inertia are known to a few per cent, and the launch speed is off by up to 10 %. A
motion is only as good as its worst plant. :class:`MismatchSet` lists the plants
(the nominal one, the corners of the box of relative errors and random samples inside
it); :func:`plant_margins` evaluates one plant under the VHC, cheaply, on its own
reduced dynamics:

* along the orbit ``Y(varphi) = varphi_dot^2 = e^{-psi}(varphi_dot_0^2 - F)``, with
  ``psi`` and ``F`` the quadratures of the integral of motion, by the trapezoidal rule
  on a uniform grid in the contact angle ``phi`` (:data:`GRID` points per period);
* the minimal launch speed ``sqrt(max F)`` (the separatrix through the saddle);
* on the orbit: the feed-forward torque, ``F_n`` and ``F_s`` of that plant.

The worst plant and the worst launch (nominal and ``1 +- launch_error``) give the
margins of the robust design (:func:`~butterfly_robot.planning.design.design_vhc` with
``robust=``).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace
from itertools import product
from typing import Any

import numpy as np
from numpy.typing import NDArray

from butterfly_robot._checks import integer, real
from butterfly_robot.model.parameters import INERTIA_SLACK, RobotParameters, thin_shell_inertia
from butterfly_robot.planning.reduced import ReducedDynamics

__all__ = [
    "GRID",
    "MismatchSet",
    "hold_gap",
    "minimax_shift",
    "plant_margins",
    "plant_orbit",
    "worst_case",
]

FloatArray = NDArray[np.float64]

#: Grid points per period (in the contact angle) of the fast plant evaluation: the
#: minimal launch speed to 1e-5 and the friction need to 1e-4 (relative) on the defaults.
GRID = 512
#: Largest relative error of one parameter in a mismatch set.
MISMATCH_MAX = 0.3
#: Relative tolerance of :func:`minimax_shift`'s bisection.
SHIFT_RTOL = 1e-12


@dataclass(frozen=True)
class MismatchSet:
    """The plants a robust motion must work on.

    Parameters
    ----------
    ball_mass, ball_radius, ball_inertia, frame_inertia : float
        Largest relative error of each parameter (0.05 = +-5 %).
    samples : int
        Random plants drawn uniformly in the box, besides the nominal one and the
        ``2^4`` corners.
    seed : int
        Seed of those draws.
    launch_error : float
        Largest relative error of the launch speed each plant must absorb unaided
        (default 0: the feedback absorbs it). On the default robot no sine VHC takes
        +-10 % with +-5 % plants (``docs/decisions.md``).

    Notes
    -----
    A ball inertia above the thin-shell bound ``2/3 m R_b^2`` is not physical; such a
    corner is moved onto the bound.
    """

    ball_mass: float = 0.05
    ball_radius: float = 0.05
    ball_inertia: float = 0.05
    frame_inertia: float = 0.05
    samples: int = 4
    seed: int = 0
    launch_error: float = 0.0

    def __post_init__(self) -> None:
        for key in ("ball_mass", "ball_radius", "ball_inertia", "frame_inertia"):
            v = real(key, getattr(self, key), lo=0.0, hi=MISMATCH_MAX, error=ValueError)
            object.__setattr__(self, key, v)
        le = real("launch_error", self.launch_error, lo=0.0, hi=0.5, error=ValueError)
        object.__setattr__(self, "launch_error", le)
        object.__setattr__(
            self, "samples", integer("samples", self.samples, lo=0, error=ValueError)
        )
        object.__setattr__(self, "seed", integer("seed", self.seed, lo=0, error=ValueError))

    def errors(self) -> FloatArray:
        """Relative errors ``(ball_mass, ball_radius, ball_inertia, frame_inertia)`` of
        each plant, shape ``(1 + 16 + samples, 4)``; the first row is the nominal plant."""
        box = np.array([self.ball_mass, self.ball_radius, self.ball_inertia, self.frame_inertia])
        corners = np.array(list(product((-1.0, 1.0), repeat=4))) * box
        rng = np.random.default_rng(self.seed)
        draws = rng.uniform(-1.0, 1.0, size=(self.samples, 4)) * box
        rows = np.vstack([np.zeros((1, 4)), corners, draws])
        # Corners of a box with a zero side coincide: keep each plant once.
        _, first = np.unique(rows, axis=0, return_index=True)
        return np.asarray(rows[np.sort(first)], dtype=float)

    def plants(self, params: RobotParameters) -> list[RobotParameters]:
        """The plants' parameters, nominal first."""
        out = []
        for dm, dr, dj, df in self.errors():
            if dm == dr == dj == df == 0.0:
                out.append(params)
                continue
            mass = params.ball.mass * (1 + dm)
            radius = params.ball.radius * (1 + dr)
            # The thin-shell bound, with the slack the parameters themselves are allowed.
            bound = thin_shell_inertia(mass, radius) * (1 + INERTIA_SLACK)
            inertia = min(params.ball.inertia * (1 + dj), bound)
            ball = replace(params.ball, mass=mass, radius=radius, inertia=inertia)
            out.append(replace(params, ball=ball, frame_inertia=params.frame_inertia * (1 + df)))
        return out

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def _quadrature(
    reduced: ReducedDynamics, points: int
) -> tuple[FloatArray, dict[str, FloatArray], tuple[FloatArray, FloatArray] | None]:
    """``(phi, c, (psi, F))`` over one period from ``varphi = 0``: the grid of
    ``points + 1`` contact angles, the reduced dynamics' coefficients there, and the
    integral of motion's quadratures by the trapezoidal rule (``None`` where ``alpha``
    is not positive throughout: the VHC is singular on this plant)."""
    geo = reduced.dynamics.geometry
    phi0 = float(geo.phi_from_varphi(0.0))
    phi_end = float(geo.phi_from_varphi(reduced.period))
    phi = np.linspace(phi0, phi_end, points + 1)
    c = reduced.coefficients_phi(phi)
    alpha = c["alpha"]
    if not float(np.min(alpha)) > 0:
        return phi, c, None
    dphi = np.diff(phi)

    def cumtrapz(y: FloatArray) -> FloatArray:
        return np.concatenate([[0.0], np.cumsum(0.5 * (y[1:] + y[:-1]) * dphi)])

    dpsi = 2 * c["beta"] / alpha * c["g_prime"]
    psi = cumtrapz(dpsi)
    f = cumtrapz(np.exp(psi) * 2 * c["gamma"] / alpha * c["g_prime"])
    return phi, c, (psi, f)


def plant_margins(
    reduced: ReducedDynamics, launch_speeds: FloatArray | list[float], points: int = GRID
) -> list[dict[str, float]]:
    """Orbit metrics of one plant for each launch speed (rad/s, at ``varphi = 0``).

    Returns one dict per launch with the keys of
    :func:`~butterfly_robot.planning.design.evaluate_design` (``alpha_min``,
    ``min_launch_speed`` and, when the launch rolls one way, ``speed_min``,
    ``peak_speed``, ``friction``, ``torque``, ``normal_force_min``, ``period``); the
    peaks are the largest grid values.
    """
    speeds = [float(v) for v in launch_speeds]
    # Equal launches (a zero launch error) have equal metrics: compute each once. The
    # sign is part of the key, so that -0.0 is not 0.0.
    keys = [(v, math.copysign(1.0, v)) for v in speeds]
    unique = list(dict.fromkeys(keys))
    if len(unique) < len(keys):
        once = plant_margins(reduced, [v for v, _ in unique], points)
        return [dict(once[unique.index(k)]) for k in keys]
    phi, c, quad = _quadrature(reduced, points)
    base = {"alpha_min": float(np.min(c["alpha"]))}
    if quad is None:
        return [dict(base) for _ in speeds]
    psi, f = quad
    dphi = np.diff(phi)
    fmax = float(np.max(f))
    base["min_launch_speed"] = math.sqrt(fmax) if fmax > 0 else 0.0
    ys = [np.exp(-psi) * (v0**2 - f) for v0 in speeds]
    rolling = [i for i, y in enumerate(ys) if np.min(y) > 0]
    out = [dict(base) for _ in speeds]
    if not rolling:
        return out
    # All rolling launches in one evaluation of the torque and of the forces.
    vd = np.concatenate([np.sqrt(ys[i]) * math.copysign(1.0, speeds[i]) for i in rolling])
    k = len(rolling)
    theta = np.tile(c["Theta"], k)
    theta_dot = np.tile(c["Theta_prime"], k) * vd
    xi = np.stack([theta, np.tile(phi, k), theta_dot, vd], axis=1)
    u = reduced.feedforward_internal(xi)
    fn, fs = reduced.dynamics.constraint_forces_internal(xi, u)
    n = phi.size
    for j, i in enumerate(rolling):
        sl = slice(j * n, (j + 1) * n)
        a_vd = np.abs(vd[sl])
        fn_j = fn[sl]
        out[i].update(
            speed_min=float(np.min(a_vd)),
            peak_speed=float(np.max(a_vd)),
            friction=float(np.max(np.abs(fs[sl]) / fn_j)) if np.all(fn_j > 0) else math.inf,
            torque=float(np.max(np.abs(u[sl]))),
            normal_force_min=float(np.min(fn_j)),
            period=float(
                np.sum(0.5 * (c["g_prime"][1:] / a_vd[1:] + c["g_prime"][:-1] / a_vd[:-1]) * dphi)
            ),
        )
    return out


def minimax_shift(a: FloatArray, b: FloatArray) -> float:
    """``kappa`` that minimizes ``max_i |a_i - kappa b_i|``, for ``b > 0``.

    ``max(a - kappa b)`` falls and ``max(kappa b - a)`` rises with ``kappa``; the
    optimum is where they meet, found by bisection to :data:`SHIFT_RTOL`.

    Raises
    ------
    ValueError
        If ``a`` and ``b`` differ in shape, are not finite, or ``b`` is not positive.
    """
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    if a.shape != b.shape or a.ndim != 1 or a.size == 0:
        raise ValueError(f"`a` and `b` must be 1-D of one length, got {a.shape} and {b.shape}")
    if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b)) and np.all(b > 0)):
        raise ValueError("`a` must be finite and `b` finite and positive")
    ratio = a / b
    lo, hi = float(ratio.min()), float(ratio.max())
    # At lo every a - kappa b >= 0, at hi every one <= 0: the crossing is between.
    while hi - lo > SHIFT_RTOL * max(1.0, abs(lo), abs(hi)):
        mid = 0.5 * (lo + hi)
        if mid in (lo, hi):
            break
        if np.max(a - mid * b) > np.max(mid * b - a):
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def plant_orbit(
    reduced: ReducedDynamics, launch_speed: float, points: int = GRID
) -> tuple[FloatArray, FloatArray, FloatArray] | None:
    """``(varphi, Y, H)`` of one plant over one period from ``varphi = 0``: its orbit
    ``Y = varphi_dot^2`` (rad^2/s^2) through the launch ``(0, launch_speed)`` and the
    direction ``H = exp(-psi)`` in which its other orbits lie (``Y + k H`` is an orbit
    for every ``k``), on its own grid of ``points + 1`` contact angles; ``None`` where
    the VHC is singular on this plant (``alpha`` changes sign)."""
    _, c, quad = _quadrature(reduced, points)
    if quad is None:
        return None
    psi, f = quad
    h = np.exp(-psi)
    return np.asarray(c["varphi"], dtype=float), h * (launch_speed**2 - f), h


def hold_gap(
    nominal: tuple[FloatArray, FloatArray, FloatArray],
    plant: tuple[FloatArray, FloatArray, FloatArray],
) -> float:
    """Largest distance (rad^2/s^2) over the period between the nominal orbit and the
    plant's orbit nearest it (:func:`plant_orbit` of each): what a plant that holds its
    own nearest orbit leaves of ``I`` against the planned one. The plant's orbit is
    interpolated to the nominal's ``varphi`` (both grids span one period from 0)."""
    v0, y0, _ = nominal
    v, y, h = plant
    d = np.interp(v0, v, y) - y0
    hp = np.interp(v0, v, h)
    return float(np.max(np.abs(d - minimax_shift(d, hp) * hp)))


#: How each metric combines over plants and launches: the worst value.
_WORST = {
    "alpha_min": min,
    "min_launch_speed": max,
    "speed_min": min,
    "peak_speed": max,
    "friction": max,
    "torque": max,
    "normal_force_min": min,
}


def worst_case(metrics: list[dict[str, float]]) -> dict[str, float]:
    """The worst value of each metric over plants and launches.

    The orbit metrics are present only when every plant rolls one way at every launch;
    ``period`` is the first entry's (the nominal plant at the nominal launch).
    """
    out: dict[str, float] = {}
    for key, pick in _WORST.items():
        vals = [m[key] for m in metrics if key in m]
        if key in ("alpha_min", "min_launch_speed"):
            # A plant whose VHC is singular has no launch speed at all.
            if vals:
                out[key] = float(pick(vals))
        elif len(vals) == len(metrics):
            out[key] = float(pick(vals))
    if "friction" in out and "period" in metrics[0]:
        out["period"] = metrics[0]["period"]
    else:
        for key in ("speed_min", "peak_speed", "friction", "torque", "normal_force_min"):
            out.pop(key, None)
    return out
