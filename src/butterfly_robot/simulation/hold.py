r"""The hold factor of a study: how far its runs are from holding the orbit.

A study's verdict count says how many runs were held; it does not say whether the
others missed by 1 % or by a factor 10. The hold factor does. For each run, the
largest ratio of its last-period maxima to the ``[hold]`` tolerances

.. math::

    k_i = \max\left(\frac{\max|y|}{y_{tol}}, \frac{\max|\dot y|}{\dot y_{tol}},
    \frac{\max|I|}{I_{tol}}\right)

is the smallest multiple of the tolerances within which the run stayed over its last
period; a run that did not complete on the orbit (it failed, lost contact, slipped,
rolled back or sat on the torque limit; or its worker was lost) has ``k_i = inf``: it
is never within. The study's ``k_q`` is the smallest ``k`` such that at least the
fraction ``q`` of the runs have ``k_i <= k``: the order statistic ``k_(ceil(q n))`` of
the ``n`` runs (the inverse of the empirical distribution function, no interpolation).

Since a completed run is held exactly when every ratio is at most 1, ``k99 <= 1`` means
that at least 99 % of the runs were held, and ``k99 = 2`` that 99 % of them stayed
within twice the tolerances.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ["ON_ORBIT_VERDICTS", "HoldFactor", "empirical_quantile", "hold_factor", "run_ratios"]

FloatArray = NDArray[np.float64]

#: Verdicts of runs that ended on the orbit, whose last-period maxima are measured; any
#: other verdict counts as never within the tolerances.
ON_ORBIT_VERDICTS = ("held", "completed_not_held")
#: Names of the three parts, in the order of ``last_period_max``.
PARTS = ("y", "y_dot", "I")


def empirical_quantile(values: Sequence[float] | FloatArray, q: float) -> float:
    """The smallest ``v`` such that at least the fraction ``q`` of ``values`` are ``<= v``.

    That is the order statistic ``v_(ceil(q n))`` (1-based) of the ``n`` values sorted
    ascending; ``inf`` entries sort last. ``q`` must lie in ``(0, 1]``.
    """
    if not 0.0 < q <= 1.0:
        raise ValueError(f"`q` must lie in (0, 1], got {q!r}")
    v = np.sort(np.asarray(values, dtype=float))
    if v.size == 0:
        raise ValueError("`values` is empty: a quantile needs at least one run")
    if np.any(np.isnan(v)):
        raise ValueError("`values` holds NaN; a run that was not measured counts as inf")
    # ceil(q n) with a guard against q n = 98.99999999 for q = 0.99, n = 100.
    rank = max(1, math.ceil(q * v.size - 1e-9))
    return float(v[rank - 1])


def run_ratios(
    verdict: str,
    last_period_max: Sequence[float] | None,
    limits: Sequence[float],
) -> tuple[float, float, float]:
    """``(max|y|/y_tol, max|y_dot|/y_dot_tol, max|I|/I_tol)`` of one run; all ``inf``
    unless its verdict is one of :data:`ON_ORBIT_VERDICTS`."""
    if verdict not in ON_ORBIT_VERDICTS or last_period_max is None:
        return (math.inf, math.inf, math.inf)
    out = []
    for value, tol in zip(last_period_max, limits, strict=True):
        ratio = abs(float(value)) / float(tol)
        out.append(ratio if math.isfinite(ratio) else math.inf)
    if verdict == "completed_not_held" and max(out) <= 1.0:
        # The verdict compared max|y| > tol; a quotient that rounds to 1 stays outside.
        j = int(np.argmax(out))
        out[j] = float(np.nextafter(1.0, 2.0))
    return (out[0], out[1], out[2])


@dataclass(frozen=True)
class HoldFactor:
    """The hold factor of a study (see the module doc).

    Attributes
    ----------
    k99, k50 : float
        Smallest multiple of the tolerances within which 99 % (50 %) of the runs stayed
        over their last period; ``inf`` if more than 1 % (50 %) never got there.
    p99 : dict
        The 99 % quantile of each part on its own, ``{"y", "y_dot", "I"}`` (each ``<=
        k99``): which tolerance the study is farthest from.
    runs : int
        Runs counted (lost runs included, as ``inf``).
    within : int
        Runs with ``k_i <= 1``: the held ones.
    """

    k99: float
    k50: float
    p99: dict[str, float]
    runs: int
    within: int

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: ``inf`` is written as ``None``."""

        def num(v: float) -> float | None:
            return v if math.isfinite(v) else None

        return {
            "k99": num(self.k99),
            "k50": num(self.k50),
            "p99_over_tolerance": {k: num(v) for k, v in self.p99.items()},
            "runs": self.runs,
            "within_tolerance": self.within,
        }


def hold_factor(ratios: Sequence[Sequence[float]] | FloatArray) -> HoldFactor:
    """The hold factor from each run's three ratios (:func:`run_ratios`), shape
    ``(runs, 3)``; a run never within is a row of ``inf``."""
    r = np.asarray(ratios, dtype=float).reshape(-1, 3)
    if r.shape[0] == 0:
        raise ValueError("`ratios` is empty: a study needs at least one run")
    k = np.max(r, axis=1)
    return HoldFactor(
        k99=empirical_quantile(k, 0.99),
        k50=empirical_quantile(k, 0.5),
        p99={name: empirical_quantile(r[:, j], 0.99) for j, name in enumerate(PARTS)},
        runs=int(r.shape[0]),
        within=int(np.sum(k <= 1.0)),
    )
