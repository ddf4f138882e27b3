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
def test_plant_substeps_fourth_order_and_the_chosen_counts_are_small(capsys):
    """RK4's local error falls by about 2^5 per halving of the substep (at least 8 times,
    measured 16 on varphi_dot, where the friction's tanh is least smooth), and the
    substeps the loop uses err far below the hold tolerance of 0.1 rad/s even if every
    period of a 20 s run erred the same way."""
    from butterfly_robot.control.observer import FILTER_SUBSTEPS
    from butterfly_robot.simulation.closed_loop import PLANT_SUBSTEPS

    err = load("plant_substeps").main(duration=5.0, every=50)
    for errs, chosen in ((err["plant"], PLANT_SUBSTEPS), (err["observer"], FILTER_SUBSTEPS)):
        assert errs[1][3] > 8 * errs[2][3] > 64 * errs[4][3] > 0
        assert 20_000 * errs[chosen][3] < 0.01 * 0.1
