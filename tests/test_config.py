"""Configuration files: defaults, round trip, and every rejection with its message."""

from __future__ import annotations

import pytest

from butterfly_robot import (
    Circle,
    ConfigError,
    FrameGeometryError,
    Robot,
    RobotConfig,
    load_config,
    save_config,
)


def write(tmp_path, text):
    p = tmp_path / "robot.toml"
    p.write_text(text)
    return p


def test_defaults_are_thesis_table_4_1():
    cfg = load_config(None)
    p = cfg.params
    assert (p.ball.mass, p.ball.radius, p.ball.half_gap, p.ball.inertia) == (
        3.0e-3,
        16.55e-3,
        12.5e-3,
        5.48e-7,
    )
    assert p.frame_inertia == 1.581e-3 and p.gravity == 9.81
    assert (p.shape.a, p.shape.b) == (0.1095, 0.0405)
    assert cfg.vhc.c == 0.49
    assert (cfg.launch.varphi, cfg.launch.varphi_dot) == (0.0, 4.3)


def test_round_trip(tmp_path):
    cfg = load_config(write(tmp_path, '[frame]\nshape = "circle"\nradius = 0.09\n[vhc]\nc = 0.3\n'))
    assert isinstance(cfg.params.shape, Circle)
    out = tmp_path / "again.toml"
    save_config(cfg, out)
    again = load_config(out)
    assert again.to_dict() == cfg.to_dict()


def test_thin_shell_inertia_when_not_given(tmp_path):
    cfg = load_config(write(tmp_path, "[ball]\nmass = 0.006\n"))
    assert cfg.params.ball.inertia == pytest.approx(2 / 3 * 0.006 * 16.55e-3**2)
    assert cfg.params.ball.inertia_from_shell
    assert any("thin shell" in n for n in cfg.notes)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("[ball]\nmass = -1.0\n", r"`ball.mass` must be finite and > 0 \(kg\), got -1.0"),
        ("[ball]\nmass = nan\n", r"`ball.mass` must be finite"),
        ('[ball]\nmass = "heavy"\n', r"`ball.mass` must be a number"),
        ("[ball]\nradius = 0.01\n", r"`ball.radius` = 0.01 m must be larger than `ball.half_gap`"),
        ("[ball]\ncolour = 1\n", r"unknown key `ball.colour`"),
        ("[motor]\nlimit = 1\n", r"unknown table `\[motor\]`"),
        ("[frame]\nb = 0.2\n", r"`frame.b` = 0.2 must be smaller than `frame.a` = 0.1095"),
        ('[frame]\nshape = "square"\n', r"`frame.shape` = 'square' is not known"),
        ('[frame]\nshape = "circle"\na = 0.1\n', r"`frame.a` is not a key of shape 'circle'"),
        ("[frame]\ninertia = 0\n", r"`frame.inertia` must be finite and > 0"),
        ("[environment]\ngravity = inf\n", r"`environment.gravity` must be finite"),
        ('[vhc]\nfamily = "poly"\n', r"`vhc.family` = 'poly' is not known"),
        ("[launch]\nvarphi_dot = true\n", r"`launch.varphi_dot` must be a finite number"),
        ("[ball\n", r"is not valid TOML"),
    ],
)
def test_rejections_name_key_value_and_rule(tmp_path, text, message):
    with pytest.raises(ConfigError, match=message):
        load_config(write(tmp_path, text))


def test_missing_file_is_a_config_error(tmp_path):
    with pytest.raises(ConfigError, match="cannot read configuration file"):
        load_config(tmp_path / "nope.toml")


def test_frame_that_cannot_carry_the_ball(tmp_path):
    cfg = load_config(write(tmp_path, "[frame]\nb = 0.07\n"))
    with pytest.raises(FrameGeometryError, match="cusp"):
        Robot(cfg.params)


def test_config_error_is_value_error():
    assert issubclass(ConfigError, ValueError)
    assert isinstance(RobotConfig(), RobotConfig)
