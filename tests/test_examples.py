"""The examples a newcomer starts from run (in their fast mode) and do what they say."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest
from PIL import Image

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def load(name: str):
    spec = importlib.util.spec_from_file_location(name, EXAMPLES / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod
    spec.loader.exec_module(mod)
    return mod


def test_thesis_study(capsys):
    out = load("thesis_study").main(fast=True)
    assert out["orbit"]["stays_on_frame"]
    assert "minimal launch speed" in capsys.readouterr().out


def test_custom_shape():
    out = load("custom_shape").main(fast=True)
    assert out["orbit"]["stays_on_frame"]
    assert 0 < out["c"] < 0.6


def test_stabilized_realistic(tmp_path):
    out = load("stabilized_realistic").main(fast=True, out=tmp_path / "run.gif")
    assert out["status"] == "completed" and out["rolled_one_way"]
    with Image.open(tmp_path / "run.gif") as im:
        assert im.n_frames > 10


@pytest.mark.slow
def test_hold_budget_radius_is_unmatched(capsys):
    """With the true state fed back and only the ball radius 5 % off, the standing |I|
    is set by the Riccati weight of I: the radius is mismatch the disturbance torque
    cannot absorb (docs/stabilization.md). A lighter weight leaves a smaller |I|
    (measured 0.47 against 2.05 on examples/recommended_defaults.toml)."""
    mod = load("hold_budget")
    cfg = mod.load_config(mod.CONFIG)
    out = mod.radius_only(cfg, 10.0)
    assert out[0.01][2] < 0.5 * out[1.0][2]
    assert all(v[0] < 0.05 for v in out.values())
    assert "true state, +5 % radius" in capsys.readouterr().out


@pytest.mark.slow
def test_plant_substeps_orders_and_the_chosen_counts_are_small(capsys):
    """Over one period in n substeps, RK4 (the plant) errs as n^-4 and Kutta's
    third-order method (the observer) as n^-3: each halving of the substep divides the
    error by about 16 and 8 (asserted: more than 8 and 4; measured 16 and 8 on
    varphi_dot). The plant's substeps err far below the hold tolerance of 0.1 rad/s even
    if every period of a 20 s run erred the same way; the observer's step errs, as an
    acceleration, less than a tenth of the uncertainty its calibrated filter assumes."""
    from butterfly_robot.control.observer import FILTER_SUBSTEPS
    from butterfly_robot.loop import SIGMA_ACC_CALIBRATED
    from butterfly_robot.simulation.closed_loop import PLANT_SUBSTEPS

    err = load("plant_substeps").main(duration=5.0, every=50)
    for errs, ratio in ((err["plant"], 8), (err["observer"], 4)):
        assert errs[1][3] > ratio * errs[2][3] > ratio**2 * errs[4][3] > 0
    assert 20_000 * err["plant"][PLANT_SUBSTEPS][3] < 0.01 * 0.1
    period = 1e-3
    assert err["observer"][FILTER_SUBSTEPS][3] / period < 0.1 * SIGMA_ACC_CALIBRATED


def test_radius_estimation_configs_and_a_short_study():
    mod = load("radius_estimation")
    path = EXAMPLES / "fast_sine.toml"
    off, on = (mod.as_reproduce_runs_it(path, r, 1.0) for r in (False, True))
    assert "observer_radius_std" not in off.loop and on.loop["observer_radius_std"] == 0.05
    assert off.control.friction_limit == on.control.friction_limit == 0.5
    verdicts = mod.study(on, 4, [0])
    assert sum(verdicts.values()) == 4


def test_radius_gap_scan_one_motion():
    rows = load("radius_gap_scan").scan(EXAMPLES / "fast_sine.toml", [0.2], [1.0])
    (row,) = rows
    # A ball 5 % off has no orbit equal to the planned one, and on this motion its
    # nearest one is inside the tolerance (measured 0.34 at its own launch).
    assert 0.05 < row["gap"] < 1.0 and row["friction"] < 0.6
