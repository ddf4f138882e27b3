"""The hold stage: of the screen's candidate motions, keep the one that holds best.

The robust design with the objective ``hold`` is a cheap screen: it ranks motions by
how far the orbit of a ball of the wrong radius lies from the planned one, within the
friction, torque and speed margins of the mismatch set. What holds in the realistic
loop (camera, latency, observer, friction, launch errors) it does not see. So the
screen yields a few admissible motions of its grid
(:meth:`~butterfly_robot.studies.recommend.RecommendedMotion.screen`, in its order):

1. its optimum (the ``hold`` optimum);
2. the end of its other COBYLA start, refined on the grid as the optimum is, when it
   is another grid point;
3. the least-friction admissible point the search evaluated, rounded to its grid
   point (near the least-friction design, the motion recommended before the ``hold``
   objective, without a second design);

and :func:`~butterfly_robot.studies.recommend.select_motion` runs the same realistic
Monte-Carlo of each (the same draws and noise seeds run by run: a paired comparison,
:func:`~butterfly_robot.studies.robustness.run_paired`), then keeps
(:func:`select_by_hold`)

* a candidate every run of which stayed on the orbit (held or completed over a
  tolerance) over one with a run that slipped, lost contact, rolled back, sat on the
  torque limit or lost its worker: a motion that loses the ball is kept only if every
  candidate loses it;
* among those, the lowest hold factor ``k99``
  (:func:`~butterfly_robot.simulation.hold.hold_factor`), where ``k99`` within
  :data:`K99_MARGIN` of the lowest counts as equal;
* on equal ``k99``, the first in the screen's order.

The margin keeps the choice off the noise of a small study. With 50 runs ``k99`` is
the factor of the single worst run; the sample paths follow the machine's last bits
(the default robot's candidates moved by up to 0.03 when only the rounding of the
gains changed), and the worst of 50 runs ranks close motions badly: on the second
robot the screen's optimum had 1.00 over 50 runs against another candidate's 0.914,
and 0.87 against 1.05 over 200 (docs/stabilization.md, "Keeping what holds"). The
screen's order is a deterministic grid computation.

With ``N`` runs a candidate, ``k99`` is the ``ceil(0.99 N)``-th smallest run factor:
for ``N < 100`` the largest, so one run off the orbit makes it ``inf``. Every candidate
is deterministic on the design's grid, and so is the choice for a given ``N`` and seed.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

from butterfly_robot.config import RobotConfig
from butterfly_robot.simulation.hold import HoldFactor
from butterfly_robot.studies.robustness import RobustnessResult, RobustnessSpec

__all__ = [
    "CANDIDATE_RUNS",
    "K99_MARGIN",
    "CandidateResult",
    "HoldSelection",
    "MotionCandidate",
    "select_by_hold",
]

#: Realistic runs of each candidate's Monte-Carlo in ``reproduce`` (full, quick mode).
#: 50 runs of 20 s cost about 1.2 s on two cores; ``reproduce --candidate-runs 0``
#: skips the stage.
CANDIDATE_RUNS = (50, 2)
#: Hold factors within this of the lowest count as equal (the module doc), so a motion
#: later in the screen's order replaces an earlier one only when its k99 is lower by
#: more than the worst of 50 runs can rank.
K99_MARGIN = 0.1


@dataclass(frozen=True)
class MotionCandidate:
    """One motion of the screen, with the config that runs it.

    Attributes
    ----------
    source : str
        ``"<objective> optimum"`` for the design's optimum, else the
        :attr:`~butterfly_robot.planning.design.DesignCandidate.source`.
    config : RobotConfig
        :func:`~butterfly_robot.studies.recommend.motion_config` of the motion.
    value : float
        The design's objective there (``hold_gap`` over the largest varphi_dot^2, -).
    metrics : dict
        The design's metrics there (the worst plant's).
    """

    source: str
    config: RobotConfig
    value: float
    metrics: dict[str, float]


@dataclass(frozen=True)
class CandidateResult:
    """One candidate of the stage and its Monte-Carlo.

    Attributes
    ----------
    source : str
        Where the screen found it (:attr:`MotionCandidate.source`).
    config : RobotConfig
        The config that runs it.
    screen_value : float
        The screen's objective there (``hold_gap`` over the largest varphi_dot^2, -).
    hold : HoldFactor
        ``k99``, ``k50``, the parts and the held count (``within``) of its runs.
    verdicts : dict
        Its runs per verdict.
    off_orbit : int
        Runs that did not end on the orbit (slipped, contact lost, rolled back, torque
        saturated, failed or lost): their factor is ``inf``.
    kept : bool
        The stage's choice.
    reason : str
        Why it was kept or dropped, with the numbers.
    """

    source: str
    config: RobotConfig
    screen_value: float
    hold: HoldFactor
    verdicts: dict[str, int]
    off_orbit: int
    kept: bool
    reason: str

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready (``inf`` as ``None``)."""
        return {
            "source": self.source,
            "vhc": self.config.vhc.to_config(),
            "launch_speed_rad_s": self.config.launch.varphi_dot,
            "screen_value": self.screen_value,
            "held": self.hold.within,
            "runs": self.hold.runs,
            "off_orbit": self.off_orbit,
            "verdicts": dict(self.verdicts),
            "hold_factor": self.hold.to_dict(),
            "kept": self.kept,
            "reason": self.reason,
        }


@dataclass(frozen=True)
class HoldSelection:
    """Every candidate of the stage in the screen's order, and the one kept.

    ``studies`` are the candidates' Monte-Carlos, in the same order.
    """

    spec: RobustnessSpec
    candidates: tuple[CandidateResult, ...]
    studies: tuple[RobustnessResult, ...] = field(default=(), repr=False, compare=False)

    def __post_init__(self) -> None:
        if sum(c.kept for c in self.candidates) != 1:
            raise ValueError("a hold selection keeps exactly one of its candidates")

    @property
    def kept_index(self) -> int:
        return next(i for i, c in enumerate(self.candidates) if c.kept)

    @property
    def kept(self) -> CandidateResult:
        return self.candidates[self.kept_index]

    def kept_study(self) -> RobustnessResult | None:
        """The kept candidate's Monte-Carlo (``None`` if the studies were not kept)."""
        return self.studies[self.kept_index] if self.studies else None

    def to_dict(self) -> dict[str, Any]:
        from dataclasses import asdict

        return {
            "spec": asdict(self.spec),
            "kept": self.kept_index,
            "candidates": [c.to_dict() for c in self.candidates],
        }


def _num(v: float) -> str:
    return f"{v:.3g}" if math.isfinite(v) else "inf"


def _off_orbit(study: RobustnessResult) -> int:
    """Runs of ``study`` whose factor is ``inf``: not ended on the orbit, or lost."""
    return sum(not math.isfinite(max(r.hold_ratios())) for r in study.runs) + len(study.lost)


def _off_text(study: RobustnessResult, off: int) -> str:
    bad = ", ".join(
        f"{v} {n}" for v, n in study.verdicts().items() if v not in ("held", "completed_not_held")
    )
    return f"{off} of {study.spec.runs} runs left the orbit ({bad})"


def select_by_hold(
    candidates: Sequence[MotionCandidate], studies: Sequence[RobustnessResult]
) -> HoldSelection:
    """Keep one of ``candidates`` (in the screen's order) by their Monte-Carlos
    ``studies`` (the same order and spec): the rule of the module doc.

    Raises
    ------
    ValueError
        No candidates, not one study per candidate, or studies of different specs (the
        comparison must be paired).
    """
    if not candidates:
        raise ValueError("`candidates` is empty: the stage needs at least one motion")
    if len(studies) != len(candidates):
        raise ValueError(
            f"`studies` must hold one Monte-Carlo per candidate: {len(studies)} for "
            f"{len(candidates)} candidates"
        )
    spec = studies[0].spec
    if any(s.spec != spec for s in studies):
        raise ValueError(
            "`studies` must share one spec (the same runs, seed and errors: a paired "
            "comparison); run them with run_paired"
        )
    factors = [s.hold_factor() for s in studies]
    off = [_off_orbit(s) for s in studies]
    n = len(candidates)
    # Who may be kept: every candidate on the orbit, or all when none is.
    group = [i for i in range(n) if off[i] == 0] or list(range(n))
    k_low = min(factors[i].k99 for i in group)

    def equal(i: int) -> bool:
        return factors[i].k99 <= k_low + K99_MARGIN

    best = next(i for i in group if equal(i))
    kb = factors[best].k99
    results = []
    for i, (cand, study) in enumerate(zip(candidates, studies, strict=True)):
        k = factors[i].k99
        if i == best:
            ties = [candidates[j].source for j in group if j != i and equal(j)]
            if k == k_low:
                why = f"kept: the lowest k99 ({_num(k)}) of the {n} candidates"
            else:
                why = (
                    f"kept: k99 {_num(k)}, within {K99_MARGIN:g} of the lowest "
                    f"({_num(k_low)}) of the {n} candidates"
                )
            if off[i] > 0:
                why = (
                    f"kept: every candidate had runs off the orbit; of them the lowest "
                    f"k99 ({_num(k)}), {_off_text(study, off[i])}"
                )
            if ties:
                why += (
                    f"; tied (within {K99_MARGIN:g}) with {', '.join(ties)}, first in the "
                    "screen's order"
                )
        elif off[i] > 0 and off[best] == 0:
            why = (
                f"dropped: {_off_text(study, off[i])}, where every run of the kept "
                f"candidate stayed on it"
            )
        elif not equal(i):
            why = (
                f"dropped: k99 {_num(k)} above the kept candidate's {_num(kb)} by more "
                f"than {K99_MARGIN:g}"
            )
        else:
            why = (
                f"dropped: k99 {_num(k)} within {K99_MARGIN:g} of the kept candidate's "
                f"{_num(kb)}, which comes first in the screen's order"
            )
        results.append(
            CandidateResult(
                cand.source,
                cand.config,
                cand.value,
                factors[i],
                study.verdicts(),
                off[i],
                i == best,
                why,
            )
        )
    return HoldSelection(spec, tuple(results), tuple(studies))
