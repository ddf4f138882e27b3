"""The hold factor k99 of a study (``simulation/hold.py``), on runs whose last-period
maxima are constructed, so every quantile is computed by hand."""

from __future__ import annotations

import math

import pytest

from butterfly_robot.simulation.hold import empirical_quantile, hold_factor, run_ratios
from butterfly_robot.studies.robustness import RobustnessResult, RobustnessRun, RobustnessSpec

LIMITS = (0.01, 0.1, 1.44)


def _run(i: int, verdict: str, maxima: tuple[float, float, float] | None) -> RobustnessRun:
    return RobustnessRun(
        index=i,
        theta_error=0.0,
        speed_error=0.0,
        mismatch=(0.0, 0.0, 0.0),
        status="completed",
        rolled_one_way=True,
        t_end=20.0,
        transverse_error_final=(0.0, 0.0, 0.0),
        mu_required=0.2,
        verdict=verdict,
        last_period_max=maxima,
        hold_limits=LIMITS,
    )


def test_quantile_is_the_order_statistic():
    # 100 values 1..100: the 99 % quantile is the 99th smallest, the median the 50th.
    vals = [float(v) for v in range(100, 0, -1)]
    assert empirical_quantile(vals, 0.99) == 99.0
    assert empirical_quantile(vals, 0.5) == 50.0
    assert empirical_quantile(vals, 1.0) == 100.0
    # 200 values: ceil(0.99 * 200) = 198.
    assert empirical_quantile([float(v) for v in range(1, 201)], 0.99) == 198.0
    # 7 values: ceil(0.99 * 7) = 7, the largest; ceil(0.5 * 7) = 4.
    assert empirical_quantile([5, 1, 7, 3, 2, 6, 4], 0.99) == 7.0
    assert empirical_quantile([5, 1, 7, 3, 2, 6, 4], 0.5) == 4.0
    for bad in (0.0, -0.1, 1.5):
        with pytest.raises(ValueError, match="`q`"):
            empirical_quantile([1.0], bad)
    with pytest.raises(ValueError, match="empty"):
        empirical_quantile([], 0.5)


def test_k99_of_constructed_runs_and_a_slip_counts_as_outside():
    """100 runs: 97 held with |y| = 0.001 j (j = 1..97, ratio 0.1 j / 1 ... up to 0.97),
    two completed_not_held with I at 1.5 and 3 times its tolerance, one slipped. The
    99th smallest k is the second of the misses: 3.0; the slip sorts last (inf)."""
    runs = [_run(j, "held", (0.01 * j / 100, 0.0, 0.0)) for j in range(1, 98)]
    runs.append(_run(97, "completed_not_held", (0.001, 0.01, 1.5 * 1.44)))
    runs.append(_run(98, "completed_not_held", (0.002, 0.02, 3.0 * 1.44)))
    runs.append(_run(99, "slipped", (0.0, 0.0, 0.0)))
    res = RobustnessResult(RobustnessSpec(runs=100), tuple(runs))
    hf = res.hold_factor()
    assert hf.runs == 100 and hf.within == 97
    assert hf.k99 == pytest.approx(3.0, rel=1e-12)
    # Median: the 50th smallest k among 0.01 .. 0.97 (step 0.01): 0.50.
    assert hf.k50 == pytest.approx(0.50, rel=1e-12)
    # Parts: |y| ratio 99th smallest = the 97 held ones (max 0.97) then 0.1, 0.2 of the
    # misses sort below; the slip (inf) is the 100th, so the 99th is 0.97.
    assert hf.p99["y"] == pytest.approx(0.97, rel=1e-12)
    assert hf.p99["I"] == pytest.approx(3.0, rel=1e-12)
    assert hf.p99["y_dot"] == pytest.approx(0.2, rel=1e-12)
    d = res.summary()["hold_factor"]
    assert d["k99"] == pytest.approx(3.0) and d["within_tolerance"] == 97


def test_k99_is_inf_when_more_than_one_percent_never_get_there():
    runs = [_run(j, "held", (0.005, 0.05, 0.7)) for j in range(98)]
    runs += [_run(98, "rolled_back", None), _run(99, "contact_lost", (0.0, 0.0, 0.0))]
    hf = RobustnessResult(RobustnessSpec(runs=100), tuple(runs)).hold_factor()
    assert math.isinf(hf.k99) and hf.to_dict()["k99"] is None
    assert hf.k50 == pytest.approx(0.5, rel=1e-12)


def test_k99_at_most_one_exactly_when_99_percent_are_held():
    """The claim of the module doc, on the boundary: 99 held and one miss gives k99 <= 1;
    98 held and two misses, however small, give k99 > 1."""
    held = [_run(j, "held", (0.01, 0.1, 1.44)) for j in range(98)]  # exactly at tolerance
    miss = _run(98, "completed_not_held", (0.0100001, 0.0, 0.0))
    one_more = _run(99, "held", (0.0, 0.0, 0.0))
    hf = RobustnessResult(RobustnessSpec(runs=100), (*held, one_more, miss)).hold_factor()
    assert hf.k99 == 1.0 and hf.within == 99
    hf2 = RobustnessResult(
        RobustnessSpec(runs=100), (*held, miss, _run(99, "slipped", None))
    ).hold_factor()
    assert hf2.k99 > 1.0 and hf2.within == 98


def test_a_miss_whose_quotient_rounds_to_one_stays_outside():
    # The verdict said not held, so the run is outside even if max/tol rounds to 1.
    r = run_ratios("completed_not_held", (0.01, 0.0, 0.0), LIMITS)
    assert max(r) > 1.0
    assert run_ratios("torque_saturated", (0.0, 0.0, 0.0), LIMITS) == (math.inf,) * 3


def test_lost_runs_count_as_never_within():
    from butterfly_robot.cluster import LostTask

    runs = tuple(_run(j, "held", (0.001, 0.01, 0.1)) for j in range(9))
    lost = (LostTask(index=9, attempts=3, reason="worker died"),)
    hf = RobustnessResult(RobustnessSpec(runs=10), runs, lost).hold_factor()
    assert hf.runs == 10 and math.isinf(hf.k99) and hf.k50 == pytest.approx(0.1)


def test_hold_factor_of_no_run_is_an_error():
    with pytest.raises(ValueError, match="empty"):
        hold_factor([])
