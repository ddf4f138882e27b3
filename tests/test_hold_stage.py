"""The hold stage (``studies/candidates.py``, ``studies.recommend.select_motion``): of
the screen's admissible motions, the one whose realistic Monte-Carlo holds best.

The selection is tested on candidate studies whose runs are constructed (known
last-period maxima and verdicts), so every k99 is known by hand; the default set also
checks the parts the stage is made of (the design's candidates on its grid, the paired
studies, a study continued from its first runs). The slow set runs the stage on the
default robot."""

from __future__ import annotations

import math
from concurrent.futures import Executor, Future
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from butterfly_robot.config import LaunchState, RobotConfig, load_config
from butterfly_robot.planning.vhc import SineVHC
from butterfly_robot.studies.candidates import MotionCandidate, select_by_hold
from butterfly_robot.studies.robustness import (
    RobustnessResult,
    RobustnessRun,
    RobustnessSpec,
    run_paired,
    run_robustness,
)

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
LIMITS = (0.01, 0.1, 1.0)


def _run(i: int, verdict: str, k: float) -> RobustnessRun:
    """A run whose largest last-period ratio is ``k`` (on |y|; the others half of it)."""
    return RobustnessRun(
        index=i,
        theta_error=0.0,
        speed_error=0.0,
        mismatch=(0.0, 0.0, 0.0),
        status="completed" if verdict in ("held", "completed_not_held") else verdict,
        rolled_one_way=verdict != "rolled_back",
        t_end=20.0,
        transverse_error_final=(0.0, 0.0, 0.0),
        mu_required=0.2,
        verdict=verdict,
        last_period_max=(k * LIMITS[0], 0.5 * k * LIMITS[1], 0.5 * k * LIMITS[2]),
        hold_limits=LIMITS,
    )


def _study(factors: list[float], off: dict[int, str] | None = None) -> RobustnessResult:
    """Runs with the factors ``factors`` (held when <= 1); the runs of ``off`` end with
    that verdict instead (off the orbit)."""
    off = off or {}
    runs = []
    for i, k in enumerate(factors):
        verdict = off.get(i, "held" if k <= 1.0 else "completed_not_held")
        runs.append(_run(i, verdict, k))
    return RobustnessResult(RobustnessSpec(runs=len(factors), seed=3), tuple(runs))


def _candidate(name: str, c: float) -> MotionCandidate:
    cfg = replace(RobotConfig(), vhc=SineVHC(c), launch=LaunchState(0.0, 8.5))
    return MotionCandidate(name, cfg, 0.01, {})


def _spread(top: float, n: int = 100) -> list[float]:
    """``n`` factors ``top * j / n``, j = 1..n: the 99th smallest (n = 100) is
    ``0.99 top``, the median ``0.5 top``."""
    return [top * j / n for j in range(1, n + 1)]


def test_the_lowest_k99_is_kept():
    """Three candidates of 100 runs: k99 is the 99th smallest factor, 0.99 times the
    largest of each spread: 0.891, 0.693, 1.188. The second is kept, whatever the
    screen's order; each dropped one says by how much."""
    cands = [_candidate("a", 0.26), _candidate("b", 0.27), _candidate("c", 0.28)]
    studies = [_study(_spread(0.9)), _study(_spread(0.7)), _study(_spread(1.2))]
    sel = select_by_hold(cands, studies)
    assert sel.kept_index == 1 and sel.kept.source == "b"
    assert sel.kept.config.vhc == SineVHC(0.27)
    k = [c.hold.k99 for c in sel.candidates]
    assert k == pytest.approx([0.891, 0.693, 1.188], rel=1e-12)
    assert [c.hold.within for c in sel.candidates] == [100, 100, 83]
    assert sel.kept.reason.startswith("kept: the lowest k99 (0.693) of the 3")
    assert "above the kept candidate's 0.693" in sel.candidates[2].reason
    assert sel.kept_study() is studies[1]
    # The screen's order does not matter when the factors differ.
    rev = select_by_hold(cands[::-1], studies[::-1])
    assert rev.kept.source == "b"
    d = sel.to_dict()
    assert d["kept"] == 1 and [c["kept"] for c in d["candidates"]] == [False, True, False]
    assert d["candidates"][2]["held"] == 83 and d["candidates"][2]["runs"] == 100


def test_a_candidate_whose_runs_slip_is_never_kept_over_one_that_holds():
    """200 runs each: the first candidate's factors are tiny but one run slipped (its
    k99, the 198th smallest, is 0.198 all the same); the second holds every run with
    k99 0.99 * 0.95. The second is kept: a motion that loses the ball in a run is kept
    only if every candidate loses it in some run."""
    first = _study(_spread(0.2, 200), off={7: "slipped"})
    second = _study(_spread(0.96, 200))
    cands = [_candidate("screen first", 0.26), _candidate("screen second", 0.27)]
    sel = select_by_hold(cands, [first, second])
    assert sel.candidates[0].hold.k99 < sel.candidates[1].hold.k99
    assert sel.kept.source == "screen second"
    assert sel.candidates[0].off_orbit == 1
    assert "1 of 200 runs left the orbit (slipped 1)" in sel.candidates[0].reason
    # Rolled back, lost contact, lost worker: the same.
    for verdict in ("rolled_back", "contact_lost", "torque_saturated"):
        bad = _study(_spread(0.2, 200), off={0: verdict})
        assert select_by_hold(cands, [bad, second]).kept_index == 1
    lost = RobustnessResult(first.spec, tuple(_study(_spread(0.2, 199)).runs), ())
    from butterfly_robot.cluster import LostTask

    lost = replace(lost, lost=(LostTask(199, 3, "BrokenProcessPool"),))
    assert select_by_hold(cands, [lost, second]).kept_index == 1
    # When both lose the ball, the lower k99 of the two is kept.
    worse = _study(_spread(0.5, 200), off={3: "slipped", 4: "slipped"})
    both = select_by_hold(cands, [worse, first])
    assert both.kept_index == 1 and "every candidate had runs off the orbit" in both.kept.reason
    # With fewer than 100 runs a run off the orbit makes k99 infinite by itself.
    short = select_by_hold(
        cands, [_study(_spread(0.2, 50), {0: "slipped"}), _study(_spread(0.9, 50))]
    )
    assert math.isinf(short.candidates[0].hold.k99) and short.kept_index == 1


def test_ties_go_to_the_screens_order():
    """Equal k99 (the same factors, or the same 99th smallest): the first candidate in
    the screen's order is kept, and the other says why it was dropped."""
    cands = [_candidate("x", 0.26), _candidate("y", 0.27), _candidate("z", 0.28)]
    same = _spread(0.8)
    # z has the same 99th smallest factor (0.792) and a larger largest one.
    z = _spread(0.8)
    z[-1] = 5.0
    studies = [_study(same), _study(same), _study(z)]
    sel = select_by_hold(cands, studies)
    assert [c.hold.k99 for c in sel.candidates] == [sel.candidates[0].hold.k99] * 3
    assert sel.kept.source == "x"
    assert "tied (within 0.1) with y, z, first in the screen's order" in sel.kept.reason
    assert "within 0.1 of the kept candidate's" in sel.candidates[1].reason
    assert select_by_hold(cands[::-1], studies[::-1]).kept.source == "z"
    assert select_by_hold(cands[1:], studies[1:]).kept.source == "y"


def test_a_k99_lower_by_less_than_the_margin_does_not_displace_the_screens_order():
    """A later candidate replaces an earlier one only when its k99 is lower by more
    than K99_MARGIN (the worst of 50 runs ranks close motions badly): 0.792 against
    0.792 - 0.0792 keeps the first; against 0.792 - 0.1188 the second."""
    from butterfly_robot.studies.candidates import K99_MARGIN

    assert K99_MARGIN == 0.1
    cands = [_candidate("first", 0.26), _candidate("second", 0.27)]
    near = select_by_hold(cands, [_study(_spread(0.8)), _study(_spread(0.72))])
    assert near.candidates[1].hold.k99 < near.candidates[0].hold.k99
    assert near.kept.source == "first"
    assert "within 0.1 of the lowest (0.713)" in near.kept.reason
    assert "within 0.1 of the kept candidate's 0.792" in near.candidates[1].reason
    far = select_by_hold(cands, [_study(_spread(0.8)), _study(_spread(0.68))])
    assert far.kept.source == "second"
    assert "above the kept candidate's 0.673 by more than 0.1" in far.candidates[0].reason


def test_the_selection_refuses_what_is_not_a_paired_comparison():
    cands = [_candidate("a", 0.26), _candidate("b", 0.27)]
    with pytest.raises(ValueError, match="one Monte-Carlo per candidate"):
        select_by_hold(cands, [_study(_spread(0.5))])
    with pytest.raises(ValueError, match="one spec"):
        select_by_hold(cands, [_study(_spread(0.5)), _study(_spread(0.5, 50))])
    with pytest.raises(ValueError, match="empty"):
        select_by_hold([], [])


def test_the_designs_candidates_are_other_admissible_grid_points(robot):
    """With ``candidates=True`` the design is the same search (optimum, value,
    evaluations, message) and lists other motions: each a grid point (multiples of
    1e-4 in c and 1e-3 rad/s), admissible on every plant, none the optimum, in ascending
    objective."""
    from butterfly_robot.planning.design import (
        GRID_STEP_COEFFICIENT,
        GRID_STEP_LAUNCH,
        DesignConstraints,
        design_vhc,
    )
    from butterfly_robot.planning.robust import MismatchSet

    cons = DesignConstraints(mu_max=0.5, torque_limit=0.05)
    kw = {
        "starts": [np.array([0.25]), np.array([0.4])],
        "max_evaluations": 20,
        "robust": MismatchSet(0.05, 0.0, 0.0, 0.0, samples=0),
    }
    plain = design_vhc(robot.dynamics, "sine", "friction", cons, **kw)
    res = design_vhc(robot.dynamics, "sine", "friction", cons, candidates=True, **kw)
    assert plain.success and res.success
    assert (res.vhc, res.launch_speed, res.value) == (plain.vhc, plain.launch_speed, plain.value)
    assert (res.evaluations, res.message) == (plain.evaluations, plain.message)
    assert plain.candidates == () and res.candidates
    points = [(res.vhc.c, res.launch_speed)]
    for cand in res.candidates:
        c, v = cand.vhc.c, cand.launch_speed
        for x, step in ((c, GRID_STEP_COEFFICIENT), (v, GRID_STEP_LAUNCH)):
            assert abs(x / step - round(x / step)) < 1e-6
        m = cand.metrics
        assert m["friction"] <= 0.5 + 1e-6 and m["torque"] <= 0.05 + 1e-7
        assert m["speed_min"] >= 1.0 - 1e-6
        assert cand.value == m["friction"]
        points.append((c, v))
    assert len(set(points)) == len(points)
    values = [cand.value for cand in res.candidates]
    assert values == sorted(values)
    assert res.to_dict()["candidates"][0]["source"] == res.candidates[0].source


class _Inline(Executor):
    """Each task at once, in this process (its stabilizers memoized here)."""

    def submit(self, fn, /, *args, **kwargs):  # type: ignore[override]
        fut: Future = Future()
        fut.set_result(fn(*args, **kwargs))
        return fut


@pytest.fixture(scope="module")
def two_motions():
    """The motion of examples/robust_orbit.toml and the same at c + 0.01."""
    cfg = load_config(EXAMPLES / "robust_orbit.toml")
    return [cfg, replace(cfg, vhc=SineVHC(cfg.vhc.c + 0.01))]


def test_paired_studies_are_the_studies_of_each_config(two_motions):
    """One batch of tasks for two configs gives, run by run, each config's own study:
    the same draws for both (the comparison is paired), other outcomes."""
    spec = RobustnessSpec(runs=3, seed=5, duration=1.0, theta_error=0.05, speed_error=0.1)
    paired = run_paired(two_motions, spec, executor=_Inline())
    alone = [run_robustness(cfg, spec, executor=_Inline()) for cfg in two_motions]
    assert [list(p.runs) for p in paired] == [list(a.runs) for a in alone]
    a, b = paired
    for ra, rb in zip(a.runs, b.runs, strict=True):
        assert (ra.theta_error, ra.speed_error, ra.mismatch) == (
            rb.theta_error,
            rb.speed_error,
            rb.mismatch,
        )
    assert [r.last_period_max for r in a.runs] != [r.last_period_max for r in b.runs]
    with pytest.raises(ValueError, match="empty"):
        run_paired([], spec)


def test_a_study_continued_from_its_first_runs_is_the_whole_study(two_motions):
    """``prior``: a study of 2 runs taken as the first 2 of a study of 4 gives the study
    of 4; a prior of another spec is refused."""
    cfg = two_motions[0]
    spec = RobustnessSpec(runs=4, seed=2, duration=1.0, theta_error=0.05, speed_error=0.1)
    inline = _Inline()
    first = run_robustness(cfg, replace(spec, runs=2), executor=inline)
    whole = run_robustness(cfg, spec, executor=inline)
    assert run_robustness(cfg, spec, prior=first, executor=inline).runs == whole.runs
    other = replace(first, spec=replace(spec, runs=2, seed=3))
    with pytest.raises(ValueError, match="`prior`"):
        run_robustness(cfg, spec, prior=other)
    with pytest.raises(ValueError, match="`prior`"):
        run_robustness(cfg, replace(spec, runs=1), prior=first)


@pytest.mark.slow
def test_the_stage_on_the_defaults_holds_better_than_the_motions_it_replaces():
    """On the default robot, 60 of the README's realistic runs (seed 0, the same draws
    for every motion): the motion the stage keeps has a k99 no greater than the
    ``hold`` optimum's alone and lower than that of examples/recommended_defaults.toml
    (the motion recommended when the hold factor was introduced, run with the same
    recommended settings: radius state, friction window, weights). Each k99 here is
    measured again outside the stage (a run of the same config and spec)."""
    from butterfly_robot.studies.recommend import motion_config, recommend_motion, select_motion

    cfg = RobotConfig()
    spec = RobustnessSpec(
        runs=60,
        seed=0,
        duration=20.0,
        theta_error=0.05,
        speed_error=0.1,
        mu=cfg.hardware.friction_coefficient,
    )
    rec = recommend_motion(cfg, parallel=True, candidates=True)
    assert rec.found and len(rec.screen()) >= 2, rec.design.message
    out = select_motion(rec, spec)
    assert out.selection is not None and out.config == out.selection.kept.config
    kept = run_robustness(out.config, spec).hold_factor()
    assert kept.k99 == out.selection.kept.hold.k99
    hold_alone = run_robustness(rec.config, spec).hold_factor()
    old = load_config(EXAMPLES / "recommended_defaults.toml")
    before = run_robustness(motion_config(cfg, old.vhc, old.launch.varphi_dot), spec)
    assert kept.k99 <= hold_alone.k99
    assert kept.k99 < before.hold_factor().k99, (kept, before.hold_factor())


def test_reproduce_refuses_a_bad_candidate_count_before_the_study(tmp_path, capsys):
    """``--candidate-runs`` is a whole number >= 0 (0: no stage); a bad one is refused
    before any step runs (exit 2, the flag named, no report folder)."""
    from butterfly_robot.cli.main import main

    out = tmp_path / "report"
    assert main(["reproduce", "--quick", "--candidate-runs", "-1", "--out", str(out)]) == 2
    assert "--candidate-runs" in capsys.readouterr().err
    assert not out.exists()
