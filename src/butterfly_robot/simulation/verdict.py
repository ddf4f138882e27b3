"""One verdict per run: was the orbit held?

A run that "completed" may still have lost the orbit: the ball may have stopped and
rolled back, the torque may have sat on its limit, or the transverse error may never
have returned. :func:`judge` says which, from the run's samples alone (the sampled
loop's run at every control tick where it has them, :attr:`SimulationResult.ticks`, so
a peak between two 10 ms samples counts):

==========================  =============================================================
verdict                     when (checked in this order)
==========================  =============================================================
``failed``                  the integration failed or the state became non-finite
``contact_lost``            ``F_n`` reached 0 (the ball left the frame)
``slipped``                 ``|F_s| > mu F_n``
``rolled_back``             ``varphi_dot`` changed sign: the ball stopped or reversed
``torque_saturated``        ``|u|`` sat on the torque limit for more than
                            ``saturation_fraction`` of the run (or the ideal loop ended
                            at the limit)
``completed_not_held``      over the last period of the orbit (in phase ``varphi``; the
                            whole run if it is shorter) ``|y|``, ``|y_dot|`` or ``|I|``
                            exceeded its tolerance
``held``                    everything else
==========================  =============================================================

The transverse error is ``y = theta - Theta(varphi)``, ``y_dot = theta_dot -
Theta'(varphi) varphi_dot`` and ``I = varphi_dot^2 - Y*(varphi)``, where ``Y*`` is the
nominal orbit's ``varphi_dot^2``. The tolerance on ``I`` is a fraction of the orbit's
largest ``varphi_dot^2``, so it scales with the motion.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from butterfly_robot.config import HoldTolerance
from butterfly_robot.planning.reduced import ReducedDynamics
from butterfly_robot.simulation.results import SimulationResult

__all__ = ["VERDICTS", "HoldTolerance", "Verdict", "judge", "transverse_error", "with_verdict"]

FloatArray = NDArray[np.float64]

#: Every verdict, from the worst kind of failure to success.
VERDICTS = (
    "failed",
    "contact_lost",
    "slipped",
    "rolled_back",
    "torque_saturated",
    "completed_not_held",
    "held",
)
#: Phase samples of one period used to find the orbit's largest ``varphi_dot^2``.
_ORBIT_GRID = 721


@dataclass(frozen=True)
class Verdict:
    """The verdict of one run and what it rests on.

    Attributes
    ----------
    verdict : str
        One of :data:`VERDICTS`.
    reason : str
        One sentence for a human.
    rolled_one_way : bool
        ``varphi_dot`` kept the launch's sign at every sample.
    last_period_max : tuple of float
        Largest ``(|y|, |y_dot|, |I|)`` over the judged window (rad, rad/s, rad^2/s^2).
    limits : tuple of float
        The tolerances they were held to, in the same units.
    saturated_fraction : float
        Fraction of the samples with ``|u|`` on the torque limit (0 without a limit).
    per_tick : bool
        The judged window was seen at every control tick (not only in the stored
        samples).
    """

    verdict: str
    reason: str
    rolled_one_way: bool
    last_period_max: tuple[float, float, float]
    limits: tuple[float, float, float]
    saturated_fraction: float
    per_tick: bool = False

    @property
    def held(self) -> bool:
        return self.verdict == "held"

    def to_dict(self) -> dict[str, Any]:
        return {
            "verdict": self.verdict,
            "verdict_reason": self.reason,
            "rolled_one_way": self.rolled_one_way,
            "last_period_max_abs": dict(
                zip(("y_rad", "y_dot_rad_s", "I_rad2_s2"), self.last_period_max, strict=True)
            ),
            "hold_limits": dict(
                zip(("y_rad", "y_dot_rad_s", "I_rad2_s2"), self.limits, strict=True)
            ),
            "torque_saturated_fraction": self.saturated_fraction,
            "judged_per_tick": self.per_tick,
        }


def transverse_error(
    states: FloatArray, reduced: ReducedDynamics, launch: tuple[float, float]
) -> FloatArray:
    """``(y, y_dot, I)`` at each of ``states`` (shape ``(N, 4)``, public), against the
    orbit of ``reduced``'s VHC launched at ``launch`` (rad, rad/s): shape ``(N, 3)``, in
    rad, rad/s and rad^2/s^2 (the quantities :func:`judge` holds to the tolerances);
    NaN at a state that is not finite."""
    states = np.asarray(states, dtype=float).reshape(-1, 4)
    finite = np.all(np.isfinite(states), axis=1)
    out = np.full((states.shape[0], 3), np.nan)
    if not np.any(finite):
        return out
    x = states[finite]
    iom = reduced.integral_of_motion(float(launch[0]), float(launch[1]))
    c = reduced.coefficients(x[:, 1])
    out[finite, 0] = x[:, 0] - np.asarray(c["Theta"], dtype=float)
    out[finite, 1] = x[:, 2] - np.asarray(c["Theta_prime"], dtype=float) * x[:, 3]
    out[finite, 2] = x[:, 3] ** 2 - iom.speed_squared(x[:, 1])
    return out


def judge(
    result: SimulationResult,
    reduced: ReducedDynamics,
    launch: tuple[float, float],
    tolerance: HoldTolerance | None = None,
    *,
    torque_limit: float | None = None,
) -> Verdict:
    """The verdict of ``result``, a run meant to follow the orbit of ``reduced``'s VHC
    launched at ``launch = (varphi0, varphi_dot0)`` (rad, rad/s; the nominal launch,
    not the perturbed start of the run). See the module doc for the rules."""
    tol = tolerance if tolerance is not None else HoldTolerance()
    varphi0, speed0 = (float(v) for v in launch)
    direction = 1.0 if speed0 > 0 else -1.0
    t, states, first_tick = _judged_samples(result)
    finite = np.all(np.isfinite(states), axis=1)
    rolled = bool(np.all(states[finite, 3] * direction > 0))
    if result.metadata.get("rolled_one_way") is False:
        rolled = False
    u = np.abs(np.asarray(result.u, dtype=float))
    sat = float(np.mean(u >= torque_limit * (1 - 1e-9))) if torque_limit else 0.0

    iom = reduced.integral_of_motion(varphi0, speed0)
    grid = varphi0 + np.linspace(0.0, reduced.period, _ORBIT_GRID)
    i_limit = tol.i_fraction * float(np.max(iom.speed_squared(grid)))
    limits = (tol.y, tol.y_dot, i_limit)

    # The judged window: the last period of the orbit in phase (or the whole run).
    varphi = states[:, 1]
    end = varphi[finite][-1] if np.any(finite) else varphi0
    window = finite & ((varphi - end) * direction >= -reduced.period)
    short = bool(np.all(window == finite))
    worst = (float("nan"),) * 3
    per_tick = bool(np.any(window)) and bool(np.all(t[window] >= first_tick))
    if np.any(window):
        e = np.abs(transverse_error(states[window], reduced, launch))
        worst = (float(np.max(e[:, 0])), float(np.max(e[:, 1])), float(np.max(e[:, 2])))

    def verdict(kind: str, reason: str) -> Verdict:
        return Verdict(kind, reason, rolled, worst, limits, sat, per_tick)

    status = result.status
    if status in ("failed", "singular") or not np.all(finite):
        return verdict("failed", result.message)
    if status in ("contact_lost", "slipped"):
        return verdict(status, result.message)
    if not rolled:
        return verdict("rolled_back", "varphi_dot changed sign: the ball stopped or rolled back")
    if status == "torque_limit" or sat > tol.saturation_fraction:
        return verdict(
            "torque_saturated",
            f"|u| sat on the torque limit for {sat:.1%} of the run "
            f"(more than hold.saturation_fraction = {tol.saturation_fraction:g})"
            if status != "torque_limit"
            else result.message,
        )
    names = ("|y|", "|y_dot|", "|I|")
    over = [
        f"{n} = {v:.3g} > {lim:.3g}"
        for n, v, lim in zip(names, worst, limits, strict=True)
        if not v <= lim
    ]
    where = "the whole run (shorter than one period)" if short else "the last period"
    if over:
        return verdict(
            "completed_not_held", f"the transverse error over {where} exceeds: {', '.join(over)}"
        )
    return verdict("held", f"the transverse error stays within tolerance over {where}")


def _judged_samples(result: SimulationResult) -> tuple[FloatArray, FloatArray, float]:
    """Times (N,) and states (N, 4) the verdict looks at: the stored samples before the
    run's per-tick stretch, then every tick of it; and the first tick's time (``inf``
    without ticks)."""
    t = np.asarray(result.t, dtype=float)
    states = np.asarray(result.states, dtype=float)
    ticks = result.ticks
    if ticks is None or len(ticks.t) == 0:
        return t, states, float("inf")
    first = float(ticks.t[0])
    before = t < first
    return (
        np.concatenate([t[before], np.asarray(ticks.t, dtype=float)]),
        np.concatenate([states[before], np.asarray(ticks.states, dtype=float)]),
        first,
    )


def with_verdict(result: SimulationResult, verdict: Verdict) -> SimulationResult:
    """``result`` with ``verdict`` in its metadata (so in its summary and its JSON file)."""
    return replace(result, metadata={**result.metadata, "verdict": verdict.to_dict()})
