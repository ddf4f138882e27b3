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

__all__ = ["GRID", "MismatchSet", "plant_margins", "worst_case"]

FloatArray = NDArray[np.float64]

#: Grid points per period (in the contact angle) of the fast plant evaluation: the
#: minimal launch speed to 1e-5 and the friction need to 1e-4 (relative) on the defaults.
GRID = 512
#: Largest relative error of one parameter in a mismatch set.
MISMATCH_MAX = 0.3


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
    geo = reduced.dynamics.geometry
    phi0 = float(geo.phi_from_varphi(0.0))
    phi_end = float(geo.phi_from_varphi(reduced.period))
    phi = np.linspace(phi0, phi_end, points + 1)
    c = reduced.coefficients_phi(phi)
    alpha = c["alpha"]
    base = {"alpha_min": float(np.min(alpha))}
    if not base["alpha_min"] > 0:
        return [dict(base) for _ in speeds]
    dphi = np.diff(phi)

    def cumtrapz(y: FloatArray) -> FloatArray:
        return np.concatenate([[0.0], np.cumsum(0.5 * (y[1:] + y[:-1]) * dphi)])

    dpsi = 2 * c["beta"] / alpha * c["g_prime"]
    psi = cumtrapz(dpsi)
    f = cumtrapz(np.exp(psi) * 2 * c["gamma"] / alpha * c["g_prime"])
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
            out[key] = float(pick(vals))
        elif len(vals) == len(metrics):
            out[key] = float(pick(vals))
    if "friction" in out and "period" in metrics[0]:
        out["period"] = metrics[0]["period"]
    else:
        for key in ("speed_min", "peak_speed", "friction", "torque", "normal_force_min"):
            out.pop(key, None)
    return out
